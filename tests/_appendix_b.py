"""Closed-form references of the seed paper's Appendix B shared by the tests."""

import numpy as np

from flexkin.models import screw_motion_branches


def wrapped(x):
    """``x`` reduced to [-pi, pi)."""
    return (x + np.pi) % (2 * np.pi) - np.pi


def same_z_error(U, mech):
    """Per sample, the largest over legs of the distance of (t1i, t2i) to the
    nearest Appendix B family at the same height (z < 0 by the mirror z -> -z).
    Ill-conditioned at the folds z = +-L, where du/dz is unbounded."""
    z = U[:, -1]
    fam = screw_motion_branches(np.clip(np.abs(z), 0.0, mech.L), mech.R, mech.alpha)
    sign = np.where(z < 0, -1.0, 1.0)
    worst = np.zeros(len(z))
    for leg in range(3):
        t1, t2 = U[:, 2 * leg], U[:, 2 * leg + 1]
        d = np.min([np.maximum(np.abs(wrapped(t1 - sign * f1)), np.abs(wrapped(t2 - sign * f2)))
                    for f1, f2 in fam.values()], axis=0)
        worst = np.maximum(worst, d)
    return worst
