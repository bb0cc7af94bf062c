"""The residual bound ``residual_tol`` on the pieces of a branch that are not ANM steps.

* the connector from a bifurcation point to the first corrected point of a branch
  leaving it (``explore``);
* the end piece of a branch cut at a located bifurcation point, on the series
  re-expanded close to it (the bifurcation detectors);
* on the circle (curves of singular points): the bridges over crossings and the
  pieces snapped onto the crossing points.

The residual is sampled densely (``SAMPLES`` points per piece, ends included) and
compared with the bound itself, ``ANMOptions().residual_tol``; the reference is the
residual of the problem, evaluated independently of the engine's samples.
"""

import math

import numpy as np
import pytest

from flexkin.continuation import ANMContinuer, ANMOptions, Problem, explore
from flexkin.continuation import _pieces
from flexkin.continuation.branch import Segment, Termination
from flexkin.models import ThreeUS, circle, screw_motion_branches, screw_motion_state, vertical

R, ALPHA = 10.0, np.pi / 2
SAMPLES = 201
BOUND = ANMOptions().residual_tol


def max_residual(problem, seg, cols=None):
    X = seg(np.linspace(0.0, seg.a_max, SAMPLES))
    if cols is not None:
        X = X[:, cols]
    return max(float(np.max(np.abs(problem.residual_U(x)))) for x in X)


def connector_pieces(dg):
    """The leading segments of every branch leaving a bifurcation point, up to its
    first ANM step (rcond known)."""
    out = []
    for b in dg.branches:
        if dg.points[b.start].kind == "start":
            continue
        for seg in b.branch.segments:
            if not math.isnan(seg.rcond):
                break
            out.append(seg)
    return out


def end_pieces(dg):
    """The trailing segments that are not ANM steps of every branch ending at a
    bifurcation point (the re-expansion and its connector)."""
    out = []
    for b in dg.branches:
        if b.branch.termination is not Termination.BIFURCATION:
            continue
        for seg in reversed(b.branch.segments):
            if not math.isnan(seg.rcond):
                break
            out.append(seg)
    return out


@pytest.fixture(scope="module")
def vertical_problem():
    return ThreeUS(R, ALPHA).problem(vertical(0.0, 0.0))


def vertical_diagram(problem, **kw):
    u0 = screw_motion_state(*screw_motion_branches(5.0, R, ALPHA)["plus_zero"])
    return explore(problem, u0, 5.0, lam_range=(-20.0, 20.0), **kw)


@pytest.fixture(scope="module")
def vertical_defaults(vertical_problem):
    return vertical_diagram(vertical_problem)


def test_vertical_connectors_and_end_pieces_at_the_defaults(vertical_defaults, vertical_problem):
    dg = vertical_defaults
    conn = connector_pieces(dg)
    ends = end_pieces(dg)
    n_rays = sum(1 for b in dg.branches if dg.points[b.start].kind != "start")
    n_arrivals = sum(1 for b in dg.branches if b.branch.termination is Termination.BIFURCATION)
    assert n_rays >= 15 and n_arrivals >= 15
    assert len(conn) >= n_rays and len(ends) >= n_arrivals
    worst = max(max_residual(vertical_problem, s) for s in conn + ends)
    assert worst <= BOUND, worst
    assert dg.meta["unbounded_connectors"] == []


def test_connectors_are_held_to_the_bound_with_a_long_delta(vertical_problem):
    """``delta = 0.2``: a single cubic Hermite connector from the kernel-6 points to
    the first corrected point has a residual of 1.9e-9 inside; the connector is
    refined through corrected points until every piece is within 1e-10 (and the
    curve is continuous, with matching tangents, where pieces join)."""
    dg = vertical_diagram(vertical_problem, delta=0.2)
    assert len(dg.branches) == 17
    conn = connector_pieces(dg)
    worst = max(max_residual(vertical_problem, s) for s in conn)
    assert worst <= BOUND, worst
    assert dg.meta["unbounded_connectors"] == []
    assert len(conn) > 16  # (refined: more than one piece per ray)
    for b in dg.branches:
        segs = b.branch.segments
        for s1, s2 in zip(segs, segs[1:]):
            assert np.max(np.abs(s1.end - s2.start)) <= 1e-8
            assert abs(s2.s0 - s1.s1) <= 1e-12 * max(1.0, s1.s1)
            if math.isnan(s1.rcond) and math.isnan(s2.rcond):  # two connector pieces
                assert np.max(np.abs(s1.unit_tangent(s1.a_max) - s2.unit_tangent(0.0))) <= 1e-12


def test_a_connector_that_cannot_meet_the_bound_is_reported(vertical_problem, monkeypatch):
    """Without halvings (MAX_HALVINGS = 0) the long connectors keep their single
    Hermite piece: each is listed in ``meta["unbounded_connectors"]`` with its
    sampled residual, which exceeds the bound; the diagram is otherwise the same."""
    monkeypatch.setattr(_pieces, "MAX_HALVINGS", 0)
    dg = vertical_diagram(vertical_problem, delta=0.2)
    assert len(dg.branches) == 17
    rec = dg.meta["unbounded_connectors"]
    assert rec and all(r["residual"] > BOUND for r in rec)
    by_ray = {(b.start, j): b for b in dg.branches for j, e in enumerate(dg.points[b.start].explored)
              if e == b.id}
    for r in rec:
        seg = by_ray[(r["point"], r["ray"])].branch.segments[0]
        sampled = _pieces.sampled_residual(_Ws(vertical_problem), seg)
        assert sampled == pytest.approx(r["residual"], rel=1e-12)
        assert max_residual(vertical_problem, seg) >= sampled


class _Ws:
    """The residual max-norm of a problem, as :func:`_pieces.sampled_residual` needs it."""

    def __init__(self, problem):
        self.problem = problem

    def residual(self, U):
        return float(np.max(np.abs(self.problem.residual_U(U))))


def test_circle_pieces_at_the_defaults():
    """The circle diagram (curves of singular points): the bridges over crossings
    and the first and last pieces of every arc at a crossing (snapped onto it)."""
    m = ThreeUS(R, ALPHA)
    p = m.problem(circle(10.0, 10.0))
    dg = explore(p, m.gyration(np.pi / 6, (1, 1, 1)), np.pi / 6)
    pieces = []
    for b in dg.branches:
        segs = b.branch.segments
        pieces += [(s, b.columns) for s in segs if math.isnan(s.rcond)]
        if b.start is not None and dg.points[b.start].kind != "start":
            pieces.append((segs[0], b.columns))
        if b.end is not None and dg.points[b.end].kind != "start":
            pieces.append((segs[-1], b.columns))
    assert len(pieces) >= 2 * 24
    worst = max(max_residual(p, s, cols) for s, cols in pieces)
    assert worst <= BOUND, worst


def test_singular_curve_bridges_record_their_residual(monkeypatch):
    """The Hermite bridges of a singular curve over the crossings (corank 2, where the
    extended system is singular): the residual of the extended system sampled inside
    each is recorded and, densely sampled here, within the bound."""
    from flexkin.continuation import exploration_singular as es
    curves = []
    add = es._Explorer.add_curve

    def record(self, curve, *args, **kw):
        curves.append(curve)
        return add(self, curve, *args, **kw)

    monkeypatch.setattr(es._Explorer, "add_curve", record)
    m = ThreeUS(R, ALPHA)
    p = m.problem(circle(10.0, 10.0))
    explore(p, m.gyration(np.pi / 6, (1, 1, 1)), np.pi / 6)
    n = 0
    for curve in curves:
        bridges = [(br.problem, s) for br in curve.branches for s in br.segments
                   if math.isnan(s.rcond)]
        assert len(bridges) == len(curve.jumps)
        for (ext, seg), rec in zip(bridges, curve.jumps):
            dense = max_residual(ext, seg)
            assert rec["bridge_residual"] <= dense * (1 + 1e-12) and dense <= BOUND
            n += 1
    assert n >= 1


# --- the end piece on a series, directly --------------------------------------------

def _circle_problem():
    """``u0^2 + lam^2 = 1``, ``u1 = u0 lam``: a smooth branch (the unit circle)."""
    return Problem(lambda u, lam: [u[0] ** 2 + lam ** 2 - 1.0, u[1] - u[0] * lam], 2)


def test_an_end_piece_beyond_the_series_accuracy_is_replaced_within_the_bound():
    """An order-4 series used up to ``b = 0.4`` (residual ~1e-4 at its end) towards an
    exact point of the branch: the piece is kept up to the longest step that passes
    the compiled check, then a connector through corrected points goes to the point;
    every piece is within the bound and the last ends exactly at the point."""
    p = _circle_problem()
    cont = ANMContinuer(p, [1.0, 0.0], 0.0, options=ANMOptions(order=4))
    ws = cont.ws
    U0 = cont.state.U.copy()
    coeffs = ws.series(U0, cont.state.tangent)
    b = 0.4
    whole = Segment(coeffs, b, 0.0)
    assert max_residual(p, whole) > 1e-6
    # a point of the branch (u0, u1, lam) = (cos th, cos th sin th, sin th) near the
    # series' end, and the branch tangent there
    th = float(math.atan2(whole(b)[2], whole(b)[0]))
    U = np.array([math.cos(th), math.cos(th) * math.sin(th), math.sin(th)])
    t = np.array([-math.sin(th), math.cos(2.0 * th), math.cos(th)])
    t /= np.linalg.norm(t)
    assert float(t @ whole.unit_tangent(b)) > 0.99
    pieces, worst = _pieces.bounded_end_pieces(cont, coeffs, b, 0.0, U, t)
    assert len(pieces) >= 2
    assert 0.0 < pieces[0].a_max < b and pieces[0].coeffs is coeffs or \
        np.array_equal(pieces[0].coeffs, coeffs)
    assert worst <= BOUND
    for seg in pieces:
        assert max_residual(p, seg) <= BOUND
    assert np.array_equal(pieces[-1].end, U)
    assert np.max(np.abs(pieces[-1](pieces[-1].a_max) - U)) <= 1e-14
    for s1, s2 in zip(pieces, pieces[1:]):
        assert np.max(np.abs(s1(s1.a_max) - s2.start)) <= 1e-14
        assert s2.s0 == pytest.approx(s1.s1, abs=1e-15)


def test_an_end_piece_within_the_bound_is_kept_as_it_is():
    p = _circle_problem()
    cont = ANMContinuer(p, [1.0, 0.0], 0.0)
    coeffs = cont.ws.series(cont.state.U.copy(), cont.state.tangent)
    seg = Segment(coeffs, 0.05, 0.0)
    pieces, worst = _pieces.bounded_end_pieces(cont, coeffs, 0.05, 0.0, seg(0.05),
                                               seg.unit_tangent(0.05))
    assert len(pieces) == 1 and worst == 0.0 and pieces[0].a_max == 0.05
    assert max_residual(p, pieces[0]) <= BOUND
