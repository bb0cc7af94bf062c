"""Acceptance: the 3-US screw-motion branch against Appendix B's closed forms."""

import numpy as np
import pytest

from flexkin.continuation import Termination, continue_branch
from flexkin.models import ThreeUS, screw_motion_branches, screw_motion_state, vertical

R = 10.0


def trace(alpha, **kw):
    m = ThreeUS(R, alpha)
    p = m.problem(vertical(0.0, 0.0))
    t1, t2 = screw_motion_branches(5.0, R, alpha)["plus_zero"]
    u0 = screw_motion_state(t1, t2)
    return m, continue_branch(p, u0, 5.0, lam_range=(0.0, 20.0), **kw)


def wrapped(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


@pytest.mark.parametrize("alpha", [np.pi / 2, 2 * np.pi / 3, np.pi / 3])
def test_branch_matches_appendix_b(alpha):
    """Up through the fold and back down to z = 0+: 200 points from the segments
    match (B.5-B.9) to 1e-8 rad; the fold is at z = L with t2 = pi/2 to 1e-10."""
    m, b = trace(alpha, eps=1e-10)
    assert b.termination is Termination.LAM_RANGE
    assert abs(b.end[-1]) < 1e-12  # down to z = 0
    folds = b.folds
    assert len(folds) == 1
    f = folds[0]
    assert abs(f.lam - m.L) <= 1e-10
    assert np.max(np.abs(f.u[1::2] - np.pi / 2)) <= 1e-10
    # 200 points spread along the branch, inside the segments (not only step ends)
    s = np.linspace(0.0, b.length, 203)[1:-1]
    s = s[np.abs(s - f.s) > 1e-9]
    U = b(s)
    assert not np.any(np.isin(s, [seg.s0 for seg in b.segments]))
    z = U[:, -1]
    fam = screw_motion_branches(np.clip(z, 0.0, m.L), R, alpha)
    before = s < f.s
    t1_ref = np.where(before, fam["plus_zero"][0], fam["plus_pi"][0])
    t2_ref = fam["plus_zero"][1]
    for leg in range(3):
        assert np.max(np.abs(wrapped(U[:, 2 * leg] - t1_ref))) <= 1e-8
        assert np.max(np.abs(wrapped(U[:, 2 * leg + 1] - t2_ref))) <= 1e-8


@pytest.mark.parametrize("alpha", [np.pi / 2, 2 * np.pi / 3, np.pi / 3])
def test_default_options_take_few_steps(alpha):
    """At the defaults (K = 20, residual bound 1e-10 along every segment) the branch
    up through the fold and down to z = 0 takes at most 30 steps."""
    m, b = trace(alpha)
    assert b.counters.steps <= 30
    p = b.problem
    for seg in b.segments:
        assert np.max(np.abs(p.residual_U(seg.start))) <= 1e-10
    assert np.max(np.abs(p.residual_U(b.end))) <= 1e-10
    assert abs(b.folds[0].lam - m.L) <= 1e-10


def test_at_lam_returns_both_leg_configurations():
    m, b = trace(np.pi / 2, eps=1e-10)
    u = b.at_lam(8.0, refine=True)
    fam = screw_motion_branches(8.0, R, np.pi / 2)
    assert u.shape == (2, 6)
    assert np.allclose(wrapped(u[0, 0] - fam["plus_zero"][0]), 0, atol=1e-12)
    assert np.allclose(wrapped(u[1, 0] - fam["plus_pi"][0]), 0, atol=1e-12)


def test_series_signal_finds_the_multiple_point():
    """At K = 10, eps = 1e-10 the steps shrink geometrically towards the planar
    configuration (the series radius collapses onto it): the geometric
    progression of the last coefficients points at it, the cleaned series
    crosses it, and it is located there (before any determinant sign change).
    The residual bound is off: it shortens the steps in another pattern."""
    m, b = trace(np.pi / 2, order=10, eps=1e-10, max_steps=500, bifurcations="stop",
                 residual_tol=None)
    assert b.termination is Termination.BIFURCATION
    (bp,) = b.bifurcations
    assert bp.info["detected_by"].startswith("series")
    assert bp.info["kernel_dim"] == 6
    assert abs(bp.lam) <= 1e-10 and np.max(np.abs(wrapped(bp.U[1:6:2]))) <= 1e-10
