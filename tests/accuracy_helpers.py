"""Closed-form references of the 3-US vertical diagram (Appendix B) for the accuracy tests."""

import numpy as np

from flexkin.models import screw_motion_branches


def wrapped(x):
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


def _leg_curve(phi, mech, minus, mirror):
    """One leg's screw-motion curve ``(t1, t2, z)`` in the angle ``phi`` in
    [-pi/2, pi/2]: ``zeta = cos phi``, ``z = L zeta``, ``t2 = 2 arcsin(zeta/sqrt 2)``,
    ``S = sin(phi) sqrt(L1^2 + L2^2 zeta^2)`` (= +-sqrt(D) of B.9),
    ``t1 = 2 atan2(L1 - S, z + c)``; ``phi > 0`` is ``plus_zero``, ``phi < 0``
    ``plus_pi``, smooth through the fold at ``phi = 0``. ``minus``: the
    ``minus_*`` families ``(pi - t1, -t2)``; ``mirror``: ``(u, z) -> (-u, -z)``."""
    L, L1, L2 = mech.L, mech.L1, mech.L2
    zeta = np.cos(phi)
    z = L * zeta
    S = np.sin(phi) * np.sqrt(L1 * L1 + L2 * L2 * zeta * zeta)
    c = L2 * zeta * np.sqrt(2.0 - zeta * zeta)
    t2 = 2.0 * np.arcsin(zeta / np.sqrt(2.0))
    # t1 = 2 atan2(L1 - S, z + c) with both arguments divided by zeta > 0, and
    # L1 - S = zeta^2 (L1^2 - sin^2(phi) L2^2) / (L1 + S) where S >= 0: no 0/0 at
    # z = 0 (phi = pi/2), where the family passes through the bifurcation point
    with np.errstate(divide="ignore", invalid="ignore"):
        num = np.where(S >= 0.0,
                       zeta * (L1 * L1 - np.sin(phi) ** 2 * L2 * L2) / (L1 + np.abs(S)),
                       (L1 - S) / zeta)
    t1 = 2.0 * np.arctan2(num, L + L2 * np.sqrt(2.0 - zeta * zeta))
    if minus:
        t1, t2 = np.pi - t1, -t2
    if mirror:
        t1, t2, z = -t1, -t2, -z
    return np.stack([t1, t2, z], axis=-1)


def closed_form_distance(U, mech, iterations=8):
    """Per sample, the largest over legs of the max-norm distance (rad, and length
    units in z) from the leg's ``(t1i, t2i, z)`` to the nearest point of the
    Appendix B curves, the foot point found by Gauss-Newton in ``phi`` started at
    the two angles of the same height, ``phi = +-arccos(|z|/L)`` (well conditioned
    everywhere, the folds included). For ``L1 > 0`` (``alpha < pi``)."""
    U = np.atleast_2d(U)
    lim = np.pi / 2 - 1e-12
    h = 1e-6
    phi_z = np.arccos(np.clip(np.abs(U[:, -1]) / mech.L, 0.0, 1.0))
    worst = np.zeros(U.shape[0])
    for leg in range(3):
        P = np.column_stack([U[:, 2 * leg], U[:, 2 * leg + 1], U[:, -1]])
        best = np.full(U.shape[0], np.inf)
        for minus in (False, True):
            for mirror in (False, True):
                for sign in (1.0, -1.0):
                    phi = np.clip(sign * phi_z, -lim, lim)
                    for _ in range(iterations):
                        C = _leg_curve(phi, mech, minus, mirror)
                        dC = (_leg_curve(phi + h, mech, minus, mirror)
                              - _leg_curve(phi - h, mech, minus, mirror))
                        dC[:, :2] = wrapped(dC[:, :2])
                        dC /= 2 * h
                        D = C - P
                        D[:, :2] = wrapped(D[:, :2])
                        phi = np.clip(phi - np.sum(dC * D, axis=1) / np.sum(dC * dC, axis=1),
                                      -lim, lim)
                    D = _leg_curve(phi, mech, minus, mirror) - P
                    D[:, :2] = wrapped(D[:, :2])
                    best = np.minimum(best, np.max(np.abs(D), axis=1))
        worst = np.maximum(worst, best)
    return worst
