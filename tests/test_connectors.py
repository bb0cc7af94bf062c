"""Connectors from a bifurcation point that is located off ``R = 0``.

A bifurcation point is located on a polynomial of the branch (a step's, a
re-expanded series, or a cleaned series checked only to 1e-6) or at a corrected
step end (residual up to ``tol`` = 1e-10), so its own residual can exceed the bound
``residual_tol / 2`` that every connector piece is held to. A connector starting
there keeps that residual however often it is halved: such connectors were
listed in ``meta["unbounded_connectors"]`` (in the alpha scan of the workspace, 3
connectors at 1.8e-10 and 3 at 2.3e-8 from two points). Here the located points of
the vertical diagram (R = 10, alpha = 90 deg) are moved off ``R = 0`` by 1e-9 in a
fixed direction, as such a location would leave them, and every connector and end
piece must still meet the bound at the defaults, sampled densely inside (201
points per piece), with the diagram unchanged.
"""

import math

import numpy as np
import pytest

from flexkin.continuation import ANMOptions, explore
from flexkin.continuation import _pieces, detectors
from flexkin.continuation.branch import Termination
from flexkin.models import ThreeUS, screw_motion_branches, screw_motion_state, vertical

R, ALPHA = 10.0, np.pi / 2
SAMPLES = 201
BOUND = ANMOptions().residual_tol
OFFSET = 1e-9


def max_residual(problem, seg):
    X = seg(np.linspace(0.0, seg.a_max, SAMPLES))
    return max(float(np.max(np.abs(problem.residual_U(x)))) for x in X)


def non_step_pieces(dg):
    """The segments that are not ANM steps (rcond unknown): the connectors leading
    every branch that leaves a bifurcation point, and the end pieces of every branch
    that arrives at one."""
    out = []
    for b in dg.branches:
        segs = b.branch.segments
        if dg.points[b.start].kind != "start":
            for seg in segs:
                if not math.isnan(seg.rcond):
                    break
                out.append(seg)
        if b.branch.termination is Termination.BIFURCATION:
            for seg in reversed(segs):
                if not math.isnan(seg.rcond):
                    break
                out.append(seg)
    return out


@pytest.fixture(scope="module")
def problem():
    return ThreeUS(R, ALPHA).problem(vertical(0.0, 0.0))


def _direction(m):
    w = np.array([(-1.0) ** j * (1.0 + 0.1 * j) for j in range(m)])
    return w / np.max(np.abs(w))


@pytest.fixture(scope="module")
def offset_diagram(problem):
    """The vertical diagram with every located bifurcation point moved by
    ``OFFSET`` (max-norm) off where it was located."""
    mp = pytest.MonkeyPatch()
    original = detectors.locate_bifurcation
    seen = []

    def located_off(ws, seg, a_lo, a_hi, **kw):
        found = original(ws, seg, a_lo, a_hi, **kw)
        if found is None:
            return None
        U, t, a, near = found
        U = U + OFFSET * _direction(U.shape[0])
        seen.append(float(np.max(np.abs(problem.residual_U(U)))))
        return U, t, a, near

    mp.setattr(detectors, "locate_bifurcation", located_off)
    try:
        u0 = screw_motion_state(*screw_motion_branches(5.0, R, ALPHA)["plus_zero"])
        dg = explore(problem, u0, 5.0, lam_range=(-20.0, 20.0))
    finally:
        mp.undo()
    return dg, seen


def test_the_offset_puts_the_located_points_off_the_bound(offset_diagram):
    """(The premise: the points as located have a residual well above
    ``residual_tol / 2``, so the test below exercises the settling.)"""
    _, seen = offset_diagram
    assert seen and min(seen) > 2.0 * BOUND


def test_connectors_from_points_located_off_the_branch_meet_the_bound(offset_diagram, problem):
    dg, _ = offset_diagram
    assert len(dg.branches) == 17
    assert dg.meta["unbounded_connectors"] == []
    pieces = non_step_pieces(dg)
    assert len(pieces) >= 32  # (16 rays leave, 16 branches arrive)
    worst = max(max_residual(problem, s) for s in pieces)
    assert worst <= BOUND, worst
    for P in dg.points:
        if "bifurcation" in P.kind:
            assert float(np.max(np.abs(problem.residual_U(P.U)))) <= 0.5 * BOUND
    for b in dg.branches:  # (the pieces join)
        segs = b.branch.segments
        for s1, s2 in zip(segs, segs[1:]):
            assert np.max(np.abs(s1.end - s2.start)) <= 1e-8


def test_settle_point_removes_the_residual_of_an_offset_multiple_point(problem):
    """At the planar configuration (z = 0, all joints at 0: ``R = 0`` exactly, a
    multiple point) moved by 1e-8: the settled point has a residual at rounding
    level and moved by no more than the offset."""
    U_star = np.zeros(7)
    assert np.max(np.abs(problem.residual_U(U_star))) <= 1e-14
    d = 1e-8 * _direction(7)
    U = U_star + d
    r0 = float(np.max(np.abs(problem.residual_U(U))))
    assert r0 > 1e-8
    S = _pieces.settle_point(problem, U)
    assert float(np.max(np.abs(problem.residual_U(S)))) <= 1e-14
    assert float(np.max(np.abs(S - U))) <= 1e-8
    assert np.array_equal(U, U_star + d)  # (not modified)


def test_settle_point_does_not_move_a_point_far(problem):
    """A point that is not near a solution is left where it is (no step may move it
    beyond SETTLE_MAX_MOVE), and a point already on ``R = 0`` is returned as is."""
    U = np.array([0.3, -0.2, 0.1, 0.4, -0.5, 0.2, 1.0])
    assert float(np.max(np.abs(problem.residual_U(U)))) > 1e-2
    S = _pieces.settle_point(problem, U)
    assert float(np.max(np.abs(S - U))) <= _pieces.SETTLE_MAX_MOVE
    Z = np.zeros(7)
    assert np.array_equal(_pieces.settle_point(problem, Z), Z)


def test_settle_point_leaves_large_problems_as_located(problem, monkeypatch):
    """Above SETTLE_DENSE_MAX unknowns (400; here lowered below the 3-US's 6) the
    point is returned as located (the dense SVD is not taken)."""
    monkeypatch.setattr(_pieces, "SETTLE_DENSE_MAX", 5)
    U = 1e-8 * _direction(7)
    assert _pieces.settle_point(problem, U) is U
    monkeypatch.setattr(_pieces, "SETTLE_DENSE_MAX", 6)
    assert float(np.max(np.abs(problem.residual_U(_pieces.settle_point(problem, U))))) <= 1e-14
