"""Periodic parameters and windows (issue 6).

On the circle ``(rho, z) = (10, 10)`` of the 3-US (every solution singular,
Section 4.3 of the paper) ``phi`` is an angle: the diagram must not depend on
the window as long as it covers a period. The reference is the closed form of
the eight curves (:meth:`ThreeUS.gyration`, each leg in one of two modes): two
curves cross where a leg's two modes meet, ``sin(phi + pi - c_i) = 0``, i.e. at
``phi = k pi / 3``, in 4 distinct states per such ``phi`` (24 per period).
"""

import itertools

import numpy as np
import pytest

from flexkin.continuation import explore
from flexkin.continuation.branch import Termination
from flexkin.models import ThreeUS, circle, vertical
from flexkin.studies.registry import three_us_start

TWO_PI = 2 * np.pi
M = ThreeUS(10.0, np.pi / 2)
WINDOWS = {"-pi:pi": (-np.pi, np.pi), "0:2pi": (0.0, TWO_PI),
           "-0.3:2pi-0.3": (-0.3, TWO_PI - 0.3), "unbounded": None}


def wrapped(x):
    return (np.asarray(x) + np.pi) % TWO_PI - np.pi


def closed_form_crossings(phis):
    """The distinct states (mod 2 pi) where two of the eight gyration curves meet."""
    out = []
    for phi in phis:
        states = []
        for modes in itertools.product((0, 1), repeat=3):
            u = np.append(M.gyration(phi, modes), phi)
            if not any(np.max(np.abs(wrapped(u - v))) < 1e-9 for v in states):
                states.append(u)
        # a state is a crossing when two mode combinations give it
        for v in states:
            hits = sum(np.max(np.abs(wrapped(np.append(M.gyration(phi, m), phi) - v))) < 1e-9
                       for m in itertools.product((0, 1), repeat=3))
            if hits >= 2:
                out.append(v)
    return out


@pytest.fixture(scope="module")
def problem():
    return M.problem(circle(10.0, 10.0))


@pytest.fixture(scope="module", params=list(WINDOWS))
def windowed(request, problem):
    rng = WINDOWS[request.param]
    phi0 = 0.3
    return rng, explore(problem, M.gyration(phi0, (1, 1, 1)), phi0, lam_range=rng)


def test_closed_form_reference():
    """The reference itself: 4 crossing states per phi = k pi / 3, none elsewhere."""
    assert len(closed_form_crossings([k * np.pi / 3 for k in range(6)])) == 24
    assert closed_form_crossings([0.3, 1.2]) == []


def test_crossings_identical_for_every_window(windowed):
    """24 crossings, each matching one closed-form state mod 2 pi to 1e-10, all distinct."""
    rng, dg = windowed
    ref = closed_form_crossings([k * np.pi / 3 for k in range(6)])
    pts = dg.bifurcation_points
    assert len(pts) == 24, rng
    matched = set()
    for P in pts:
        d = [np.max(np.abs(wrapped(P.U - v))) for v in ref]
        j = int(np.argmin(d))
        assert d[j] <= 1e-10, (rng, P.U)
        matched.add(j)
    assert len(matched) == 24


def test_eight_closed_loops_and_the_self_motion(windowed):
    rng, dg = windowed
    curves = dg.meta["curves"]
    assert len(curves) == 8 and all(c["closed"] for c in curves), rng
    # the self-motion t1i = pi/2, t2i = phi + pi - c_i, over a whole period
    covered = []
    for b in dg.branches:
        s, U = b.sample(60)
        # (at the default eps = 1e-8 of explore_singular the arcs are accurate to ~2e-8)
        if np.max(np.abs(U[:, 0:6:2] - np.pi / 2)) <= 1e-7:
            for leg in range(3):
                ref = U[:, -1] + np.pi - TWO_PI * leg / 3
                assert np.max(np.abs(wrapped(U[:, 2 * leg + 1] - ref))) <= 1e-7
            covered.append(np.mod(U[:, -1], TWO_PI))
    grid = np.linspace(0.0, TWO_PI, 200, endpoint=False)
    cov = np.concatenate(covered)
    assert np.max(np.min(np.abs(wrapped(grid[:, None] - cov[None, :])), axis=1)) < 0.1


def test_points_are_listed_modulo_the_period(windowed):
    """Every point's phi lies in the window's reference period [ref, ref + 2 pi)."""
    rng, dg = windowed
    ref = rng[0] if rng is not None else 0.0
    lams = np.array([p.lam for p in dg.points])
    assert np.all(lams >= ref - 1e-9) and np.all(lams < ref + TWO_PI)
    assert dg.meta["lam_period"] == pytest.approx(TWO_PI)
    assert dg.periods[-1] == pytest.approx(TWO_PI)
    # no two points are the same modulo the periods
    for a, b in itertools.combinations(dg.points, 2):
        assert np.max(np.abs(dg.wrap(a.U - b.U))) > 1e-6


def test_singular_diagram_is_a_graph(windowed):
    """Every branch runs between two points; a crossing has 4 branch ends (two curves),
    the start 2; every ray is explored by a branch that leaves or enters its point along
    it; a walk from the start reaches every point."""
    rng, dg = windowed
    degree = {p.id: 0 for p in dg.points}
    for b in dg.branches:
        assert b.start is not None and b.end is not None, (rng, b.id)
        assert len(b.branch.segments) >= 1 and b.branch.length > 0
        degree[b.start] += 1
        degree[b.end] += 1
        for pid, s in ((b.start, 0.0), (b.end, b.branch.length)):
            # the branch end lies on its point (mod 2 pi)
            assert np.max(np.abs(wrapped(b.states(s) - dg.points[pid].U))) < 1e-8
    for p in dg.points:
        assert degree[p.id] == (2 if p.kind == "start" else 4), (rng, p.id, p.kind)
        for j, e in enumerate(p.explored):
            assert e is not None and e >= 0
            assert p.id in (dg.branches[e].start, dg.branches[e].end)
    seen, todo = {0}, [0]
    while todo:
        pid = todo.pop()
        for b in dg.branches:
            for a, c in ((b.start, b.end), (b.end, b.start)):
                if a == pid and c not in seen:
                    seen.add(c)
                    todo.append(c)
    assert seen == {p.id for p in dg.points}


def test_crossings_classified_by_computation(problem, windowed):
    """The kind and ranks of a crossing come from the Jacobians there, in both systems."""
    rng, dg = windowed
    n = problem.n
    for P in dg.bifurcation_points:
        _, J = problem.jacobian_U(P.U)
        sv = np.linalg.svd(J, compute_uv=False)
        svu = np.linalg.svd(J[:, :n], compute_uv=False)
        kernel = n + 1 - int(np.sum(sv > 1e-7 * sv[0]))
        corank_u = n - int(np.sum(svu > 1e-7 * sv[0]))
        assert (kernel, corank_u) == (3, 2)  # independent of the code under test
        assert P.kind == "crossing of singular curves"
        orig = P.info["original"]
        assert (P.kernel_dim, orig["kernel_dim_J"], orig["corank_Ru"]) == (kernel, kernel, corank_u)
        assert orig["classification"] == "multiple bifurcation"  # kernel dim 3 of [R_u R_lam]
        ext = P.info["extended"]
        assert ext["kernel_dim"] + ext["rank"] == 2 * n + 2 and ext["kernel_dim"] >= 2
        assert "corank_u" not in P.info


@pytest.mark.parametrize("phi0", [0.3, np.pi / 6])
def test_short_window_explores_both_directions_and_its_ends(problem, phi0):
    """A window shorter than a period bounds the curves, each traced both ways from its
    start; crossings exactly on the window's ends (phi = 0 and pi) are found."""
    dg = explore(problem, M.gyration(phi0, (1, 1, 1)), phi0, lam_range=(0.0, np.pi))
    ref = closed_form_crossings([0.0, np.pi / 3, 2 * np.pi / 3, np.pi])
    assert len(ref) == 16
    assert len(dg.bifurcation_points) == 16
    for v in ref:
        assert min(np.max(np.abs(wrapped(P.U - v))) for P in dg.bifurcation_points) <= 1e-10
    for b in dg.branches:
        lam = b.sample(50)[1][:, -1]
        assert lam.min() >= -1e-9 and lam.max() <= np.pi + 1e-9
        assert b.start is not None
        if b.end is None:
            assert b.branch.termination is Termination.LAM_RANGE
    # both directions from the start: one branch down to the crossing at phi = 0, one up
    # to the next crossing at pi / 3
    ends = sorted(dg.points[b.end].lam for b in dg.branches if b.start == 0)
    assert ends == pytest.approx([0.0, np.pi / 3], abs=1e-10)
    assert dg.meta["failed_rays"] == 0 and dg.meta["pending"] == 0
    # every curve reaching an end of [0, pi] ends there on a crossing (phi = 0 or pi)
    assert all(b.end is not None for b in dg.branches) and dg.meta["bounds"] == {}
    # in [0.2, 2.5] the curves end inside no crossing: open ends, counted in meta
    dg = explore(problem, M.gyration(0.3, (1, 1, 1)), 0.3, lam_range=(0.2, 2.5))
    assert len(dg.bifurcation_points) == 4  # phi = pi/3, 2 pi/3 on the curves reachable
    n_open = sum(b.end is None for b in dg.branches)
    assert n_open > 0 and dg.meta["bounds"] == {"LAM_RANGE": n_open}
    for b in dg.branches:
        if b.end is None:
            assert b.branch.termination is Termination.LAM_RANGE
            lam_end = b.states(b.branch.length)[-1]
            assert min(abs(lam_end - 0.2), abs(lam_end - 2.5)) < 1e-12


def test_box_is_honoured_on_the_singular_path(problem):
    hi = [2.5] + [np.inf] * 5
    dg = explore(problem, M.gyration(0.3, (1, 1, 1)), 0.3, box=([-np.inf] * 6, hi))
    assert dg.meta["singular_curves"]
    t11 = np.concatenate([b.sample(80)[1][:, 0] for b in dg.branches])
    assert t11.max() <= 2.5 + 1e-9
    assert any(b.branch.termination is Termination.BOX for b in dg.branches)
    n_open = sum(b.end is None for b in dg.branches)
    assert dg.meta["bounds"] == {"BOX": n_open} and dg.meta["failed_rays"] == 0
    for b in dg.branches:
        if b.end is None:  # stopped on the box face
            assert abs(b.states(b.branch.length)[0] - 2.5) < 1e-12


def test_regular_periodic_path_same_for_every_window():
    """A regular circle (rho, z) = (5, 10): one closed loop from the start, whatever the
    window covering a period (a window cut it into two open branches before)."""
    path = circle(5.0, 10.0)
    p = M.problem(path)
    u0, _ = three_us_start(M, path, 0.0)
    for rng in WINDOWS.values():
        dg = explore(p, u0, 0.0, lam_range=rng)
        assert len(dg.branches) == 1, rng
        b = dg.branches[0]
        assert b.branch.termination is Termination.CLOSED and (b.start, b.end) == (0, 0)
        lam = b.sample(100)[1][:, -1]
        assert lam.max() - lam.min() == pytest.approx(TWO_PI, abs=1e-6)


def test_lam_window_and_reduction():
    from flexkin.continuation.exploration_singular import lam_window, reduce_lam
    assert lam_window((0.0, 1.0), TWO_PI) == ((0.0, 1.0), None)
    assert lam_window((-np.pi, np.pi), TWO_PI) == (None, -np.pi)
    assert lam_window(None, TWO_PI) == (None, 0.0)
    assert lam_window((-np.inf, 1.0), TWO_PI) == (None, 1.0 - TWO_PI)
    assert lam_window((-5.0, 5.0), 0.0) == ((-5.0, 5.0), None)
    # a window wider than a period: the period that holds the start
    assert lam_window((-4 * np.pi, 4 * np.pi), TWO_PI, np.pi / 6) == (None, pytest.approx(0.0))
    assert lam_window((0.0, TWO_PI), TWO_PI, TWO_PI) == (None, 0.0)  # lam0 on the upper end
    assert lam_window(None, TWO_PI, -1.0) == (None, -TWO_PI)
    assert lam_window((-np.inf, 1.0), TWO_PI, -20.0)[1] == pytest.approx(1.0 - 4 * TWO_PI)
    U = reduce_lam([1.0, 7.5], -np.pi, TWO_PI)
    assert U[-1] == pytest.approx(7.5 - TWO_PI) and U[0] == 1.0
    # a point on the upper end of the window is listed at its lower end
    assert reduce_lam([0.0, np.pi + 1e-12], -np.pi, TWO_PI)[-1] == pytest.approx(-np.pi)


def test_explore_rejects_lam0_outside_the_window(problem):
    from flexkin.errors import InputError
    with pytest.raises(InputError, match="lam0"):
        explore(problem, M.gyration(0.3, (1, 1, 1)), 0.3, lam_range=(1.0, 2.0))
    with pytest.raises(InputError, match="lam0"):
        explore(M.problem(vertical()), np.zeros(6), 5.0, lam_range=(-1.0, 1.0))


def test_bifurcation_points_on_the_window_end_regular_path():
    """Vertical path, window [0, 20]: the two kernel-6 points at z = 0 lie on its end. Both
    are found, the rays into the window followed, those leaving it marked (not failures)."""
    from flexkin.models import screw_motion_branches, screw_motion_state
    p = M.problem(vertical())
    t1, t2 = screw_motion_branches(5.0)["plus_zero"]
    dg = explore(p, screw_motion_state(t1, t2), 5.0, lam_range=(0.0, 20.0))
    bps = dg.bifurcation_points
    assert len(bps) == 2 and all(abs(P.lam) < 1e-9 for P in bps)
    assert dg.meta["failed_rays"] == 0 and dg.meta["pending"] == 0
    for P in bps:
        up = [j for j, r in enumerate(P.rays) if r[-1] > 1e-9]
        out = sorted(P.info.get("rays_outside_window", []))
        assert out == [j for j, r in enumerate(P.rays) if r[-1] < -1e-9]
        assert all(P.explored[j] >= 0 for j in up) and len(up) == 8
    for b in dg.branches:
        lam = b.sample(50)[1][:, -1]
        assert lam.min() >= -1e-9 and lam.max() <= 20.0 + 1e-9


def test_singular_graph_survives_a_json_round_trip(windowed, tmp_path):
    from flexkin.continuation.diagram import Diagram
    rng, dg = windowed
    f = tmp_path / "d.json"
    dg.save(f)
    back = Diagram.load(f)
    assert [(b.start, b.end, b.kind) for b in back.branches] == \
        [(b.start, b.end, b.kind) for b in dg.branches]
    for a, b in zip(dg.branches, back.branches):
        s = np.linspace(0.0, a.branch.length, 7)
        np.testing.assert_array_equal(a.states(s), b.states(s))
    assert back.meta["lam_period"] == pytest.approx(TWO_PI)
    np.testing.assert_array_equal(back.periods, dg.periods)


def test_start_on_an_isolated_bifurcation_point_is_a_regular_diagram():
    """The planar configuration (z = 0) is a bifurcation point, not a curve of singular
    points: the regular diagram is built from it along its tangent rays (it was sent to
    the singular-curve explorer, singular at one point only)."""
    p = M.problem(vertical())
    dg = explore(p, np.zeros(6), 0.0, lam_range=(-20.0, 20.0))
    assert not dg.meta.get("singular_curves")
    assert len(dg.bifurcation_points) == 2 and len(dg.branches) == 16
    L = 10 * np.sqrt(2)
    folds = np.array([f.lam for f in dg.folds])
    assert len(folds) == 16 and np.max(np.abs(np.abs(folds) - L)) < 1e-8
    assert dg.points[0].kind == "start" and dg.points[0].info["bifurcation_point"] == 1
    assert dg.meta["failed_rays"] == 0 and dg.meta["pending"] == 0


def test_cut_segments_evaluate_as_the_original():
    """Cutting a segment re-expands its polynomial at the cut (Ruffini-Horner shift):
    the part evaluates as the original on its range, to rounding."""
    from flexkin.continuation.branch import Segment
    from flexkin.continuation.exploration_singular import _segment_part, _taylor_shift
    rng = np.random.default_rng(3)
    c = rng.standard_normal((21, 3)) / 2.0 ** np.arange(21)[:, None]  # radius ~2
    seg = Segment(c, 1.5, 0.0, end=None)
    q = _taylor_shift(c, 0.4)
    x = np.linspace(0.0, 1.1, 23)
    ref = np.array([[np.polynomial.polynomial.polyval(0.4 + t, c[:, j]) for j in range(3)]
                    for t in x])
    np.testing.assert_allclose(Segment(q, 1.1, 0.0)(x), ref, rtol=0, atol=1e-13)
    part = _segment_part(seg, 0.4, 1.2, s0=2.0, shift=np.array([0.0, 1.0, 0.0]))
    assert part.a_max == pytest.approx(0.8) and part.s0 == 2.0 and part.end is None
    y = np.linspace(0.0, 0.8, 9)
    np.testing.assert_allclose(part(y), seg(0.4 + y) + [0.0, 1.0, 0.0], rtol=0, atol=1e-13)
