"""``eps`` does not change the vertical diagram of the 3-US in kind (the residual
bound shortens every step the series estimate makes too long); values that cannot
be made so are rejected."""

import numpy as np
import pytest

from flexkin.continuation import ANMOptions, continue_branch
from flexkin.continuation import explore
from flexkin.errors import InputError
from flexkin.models import ThreeUS, screw_motion_branches, screw_motion_state, vertical

R, ALPHA = 10.0, np.pi / 2
MECH = ThreeUS(R, ALPHA)


def vertical_diagram(**kw):
    p = MECH.problem(vertical(rho=0.0, phi=0.0))
    u0 = screw_motion_state(*screw_motion_branches(5.0, R, ALPHA)["plus_zero"])
    return explore(p, u0, 5.0, lam_range=(-20.0, 20.0), **kw)


def wrapped(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


SLOW = pytest.mark.slow


@pytest.mark.parametrize("eps", [pytest.param(1e-12, marks=SLOW), pytest.param(1e-10, marks=SLOW),
                                 pytest.param(1e-8, marks=SLOW), pytest.param(1e-4, marks=SLOW),
                                 1e-3, 1e-2, 1.0])
def test_vertical_diagram_is_the_same_for_every_eps(eps):
    """17 branches, the 2 multiple points at z = 0 in the planar configurations
    (t2i = 0, t1i all 0 or all pi), 16 folds at z = +-L with t2i = +-pi/2."""
    dg = vertical_diagram(eps=eps)
    assert len(dg.branches) == 17
    bps = dg.bifurcation_points
    assert len(bps) == 2
    t1 = set()
    for bp in bps:
        assert bp.kind == "multiple bifurcation" and bp.kernel_dim == 6
        assert abs(bp.lam) <= 1e-10
        assert np.max(np.abs(wrapped(bp.U[1:6:2]))) <= 1e-10
        t1.add(int(round(abs(wrapped(bp.U[0])) / np.pi)))
        assert len(bp.rays) == 16 and all(e is not None and e >= 0 for e in bp.explored)
    assert t1 == {0, 1}
    folds = dg.folds
    assert len(folds) == 16
    assert sum(f.lam > 0 for f in folds) == 8
    for f in folds:
        assert abs(abs(f.lam) - MECH.L) <= 1e-10
        assert np.max(np.abs(np.abs(f.U[1:6:2]) - np.pi / 2)) <= 1e-10
    assert all(b.branch.termination.name == "BIFURCATION" for b in dg.branches[1:])


@pytest.mark.parametrize("eps", [2.0, 1e3])
def test_eps_above_one_is_rejected(eps):
    with pytest.raises(InputError, match=r"`eps` must be in \(0, 1\]"):
        ANMOptions(eps=eps)


def test_large_eps_without_the_residual_bound_is_rejected_with_the_reason():
    with pytest.raises(InputError, match="residual_tol.*truncation error"):
        ANMOptions(eps=1e-3, residual_tol=None)
    with pytest.raises(InputError, match="residual_tol"):
        continue_branch(MECH.problem(vertical(0.0, 0.0)), np.zeros(6), 0.0, eps=1e-2,
                        residual_tol=None)
    ANMOptions(eps=1e-4, residual_tol=None)  # the largest accepted
