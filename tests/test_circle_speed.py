"""Results of the faster circle diagram (issue 6, "Speed where it is lost"), not timings.

The crossings of the singular curves are located by a compiled kernel and the
point-on-curve test only solves ``lam(a) = lam`` on the segments that can reach
``lam``; the results must be those of the plain computations. The point-on-curve
tolerance follows the accuracy the curves were traced to (not ``eps``), so the
circle diagram has its 8 closed loops and 24 crossings for every ``eps``.
"""

import sys

import numpy as np
import pytest

import flexkin.continuation  # noqa: F401  (the module objects below)
from flexkin.continuation import bifurcation as bif
from flexkin.continuation import explore
from flexkin.continuation.singular import continue_singular, solve_singular
from flexkin.models import ThreeUS, circle

es = sys.modules["flexkin.continuation.exploration_singular"]

R, ALPHA = 10.0, np.pi / 2


@pytest.fixture(scope="module")
def problem():
    return ThreeUS(R, ALPHA).problem(circle(10.0, 10.0))


@pytest.fixture(scope="module")
def start():
    m = ThreeUS(R, ALPHA)
    return m.gyration(np.pi / 6, (1, 1, 1)), np.pi / 6


@pytest.fixture(scope="module")
def curve(problem, start):
    return continue_singular(problem, start[0], start[1], eps=1e-6)


def test_compiled_crossings_equal_the_python_test(problem, curve, monkeypatch):
    """The compiled test function (sampling and bisection in one call a segment) finds
    the same crossings as ``np.linalg.det`` of the bordered ``R_u`` evaluated in Python
    (the path taken for problems with their own Jacobian), and they lie at
    phi = k pi / 3 (Section 4.3)."""
    fast = curve.crossings(per_segment=4)
    monkeypatch.setattr(bif, "_probe_args", lambda p: None)
    slow = curve.crossings(per_segment=4)
    assert len(fast) == len(slow) == 6
    for a, b in zip(fast, slow):
        assert abs(a["s"] - b["s"]) <= 1e-12
        assert np.max(np.abs(a["U"] - b["U"])) <= 1e-10
        k = np.round(a["lam"] / (np.pi / 3))
        assert abs(a["lam"] - k * np.pi / 3) <= 1e-10


def test_on_curve_tolerance_follows_the_traced_accuracy(problem, start):
    """An exact point of a coarsely traced curve (no residual bound, eps = 1e-6: the
    polynomial is off by more than 1e-6 at some step ends, the old fixed tolerance) is
    on it, within that segment's measured error; a point 1e-7 off an accurately traced
    curve (the residual bound: ~1e-10) is not, though 1e-7 is below every tolerance
    given."""
    wrap = problem.wrap
    coarse = continue_singular(problem, start[0], start[1], eps=1e-6, residual_tol=None)
    cases = [(b, seg) for b in coarse.branches for seg in b.segments
             if seg.end is not None and 1e-6 < seg.correction < 4e-6]
    assert cases
    for b, seg in cases:
        # the exact point of the curve at the lam of the polynomial near the step end
        P = b.problem.project(seg(0.99 * seg.a_max))
        s = solve_singular(problem, float(P[-1]), P[:-1], tol=1e-14)
        assert abs(s.mu) <= 1e-12
        # the polynomial at that lam is off by about the step end's correction
        us = coarse.at_lam(P[-1])
        off = np.min(np.max(np.abs(wrap(np.column_stack([us - s.U[:-1], np.zeros(len(us))]))),
                            axis=1))
        assert 1e-6 < off < 1e-5
        assert es._on_curves([coarse], s.U, 5e-5, wrap) == 0
    fine = continue_singular(problem, start[0], start[1], eps=1e-6)
    seg = fine.branches[0].segments[3]
    P = fine.branches[0].problem.project(seg.end)
    assert es._on_curves([fine], P, 5e-5, wrap) == 0
    Q = P.copy()
    Q[:-1] += 1e-7 * np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0])
    assert es._on_curves([fine], Q, 5e-5, wrap) is None


def test_on_curves_segment_filter_matches_at_lam(problem, curve):
    """The cached per-segment bound only skips segments without a root: the states
    found equal those of ``SingularCurve.at_lam`` (all segments solved)."""
    wrap = problem.wrap
    for lam in np.linspace(0.1, 2 * np.pi - 0.1, 13):
        us = curve.at_lam(lam)
        for u in us:
            assert es._on_curves([curve], np.append(u, lam), 1e-6, wrap, {}) == 0
        # a state of the curve at another lam is not on it at this lam
        other = curve.at_lam(lam + 0.05)
        for u in other:
            assert es._on_curves([curve], np.append(u, lam), 1e-6, wrap, {}) is None


@pytest.mark.parametrize("eps", [1e-4, 1e-6, 1e-8, 1e-10])
def test_circle_diagram_for_every_eps(problem, start, eps):
    """8 closed loops (2^3 leg modes), each traced once, and 24 crossings, 4 at each
    phi = k pi / 3, k = 0..5, with no ray failed or left, whatever eps."""
    dg = explore(problem, start[0], start[1], eps=eps)
    curves = dg.meta["curves"]
    assert len(curves) == 8
    assert all(c["closed"] for c in curves)
    pts = [p for p in dg.points if p.kind != "start"]
    assert len(pts) == 24
    lam = np.array([p.lam for p in pts])
    k = np.round(lam / (np.pi / 3))
    assert np.max(np.abs(lam - k * np.pi / 3)) <= 1e-9
    assert np.bincount(k.astype(int) % 6, minlength=6).tolist() == [4] * 6
    assert dg.meta["failed_rays"] == 0 and dg.meta["pending"] == 0
