"""The multistart of the algebraic bifurcation equations stops when it stops finding rays.

The adaptive search (:func:`continuation.bifurcation._abe_search`, the default of
:func:`bifurcation_tangents`) runs its starts in batches and stops when the batches
stop finding lines. The references are independent of that rule: the fixed run of
4000 starts (the largest cap; computed here), and, for products of linear forms,
the closed-form lines (one per choice of a factor in each equation).
"""

import itertools

import numpy as np
import pytest

from flexkin.continuation import bifurcation as bif
from flexkin.continuation import Diagram, explore
from flexkin.continuation.bifurcation import analyze_point, bifurcation_tangents
from flexkin.continuation.exploration_singular import CROSSING, CROSSING_RTOL
from flexkin.errors import InputError
from flexkin.models import ThreeUS, circle, vertical

R, ALPHA = 10.0, np.pi / 2
LINE_TOL = 1e-8


def same_lines(rays_a, rays_b, tol=LINE_TOL):
    """The two ray sets have the same number of rays and lie on the same lines
    (modulo sign) to ``tol`` in ``1 - |cos|``, both ways."""
    A = np.array(rays_a)
    B = np.array(rays_b)
    assert A.shape == B.shape
    C = np.abs(A @ B.T)
    assert np.max(1.0 - np.max(C, axis=1)) < tol
    assert np.max(1.0 - np.max(C, axis=0)) < tol


@pytest.fixture(scope="module")
def vertical_problem():
    return ThreeUS(R, ALPHA).problem(vertical(0.0, 0.0))


@pytest.mark.parametrize("t1", [0.0, np.pi])
def test_kernel6_points_same_rays_as_4000_fixed_starts_and_stops_early(vertical_problem, t1):
    p = vertical_problem
    an = analyze_point(p, np.array([t1, 0.0, t1, 0.0, t1, 0.0, 0.0]))
    assert an.kernel_dim == 6
    ref = bifurcation_tangents(p, an, n_starts=4000, adaptive=False)
    assert ref.search.starts == 4000 and len(ref.rays) == 16
    dirs = bifurcation_tangents(p, an)
    same_lines(dirs.rays, ref.rays)
    s = dirs.search
    cap = 60 * 2 ** 5
    assert s.cap == cap and s.starts < cap and s.stopped == "no new line"
    assert s.lines == 8 and s.starts % bif.abe_batch_size(6) == 0
    # the rule: two quiet batches at the end
    assert s.history[-1] == s.history[-1 - bif.ABE_QUIET_BATCHES] == 8
    info = dirs.info()
    assert (info["starts"], info["cap"], info["rays"], info["lines"]) == (s.starts, cap, 16, 8)


def test_the_vertical_diagram_records_the_search(vertical_problem, tmp_path):
    """The two kernel-6 points of the vertical diagram: the rays the diagram stored
    are those of 4000 fixed starts; their info records starts used and rays found,
    and a JSON round trip keeps the record."""
    from flexkin.models import screw_motion_branches, screw_motion_state
    u0 = screw_motion_state(*screw_motion_branches(5.0, R, ALPHA)["plus_zero"])
    dg = explore(vertical_problem, u0, 5.0, lam_range=(-20.0, 20.0))
    pts = [P for P in dg.points if P.kernel_dim == 6]
    assert len(pts) == 2
    scale = float(np.linalg.norm(vertical_problem.jacobian_U(dg.points[0].U)[1], 2))
    for P in pts:
        rec = P.info["abe_search"]
        assert rec["method"] == "multistart" and rec["rays"] == len(P.rays) == 16
        assert rec["starts"] < rec["cap"] == 1920 and rec["stopped"] == "no new line"
        an = analyze_point(vertical_problem, P.U, scale=scale)
        ref = bifurcation_tangents(vertical_problem, an, n_starts=4000, adaptive=False)
        same_lines(P.rays, ref.rays)
    dg.save(tmp_path / "d.json")
    back = Diagram.load(tmp_path / "d.json")
    assert [back.points[P.id].info["abe_search"] for P in pts] == [P.info["abe_search"] for P in pts]


def test_circle_crossings_same_rays_as_4000_fixed_starts():
    m = ThreeUS(R, ALPHA)
    p = m.problem(circle(10.0, 10.0))
    dg = explore(p, m.gyration(np.pi / 6, (1, 1, 1)), np.pi / 6)
    pts = [P for P in dg.points if P.kind == CROSSING]
    assert len(pts) == 24
    for P in pts:
        rec = P.info["abe_search"]
        assert rec["starts"] < rec["cap"] == 240 and rec["rays"] == len(P.rays) == 4
        an = analyze_point(p, P.U, rtol=CROSSING_RTOL)
        ref = bifurcation_tangents(p, an, n_starts=4000, adaptive=False)
        same_lines(P.rays, ref.rays)
        same_lines(bifurcation_tangents(p, an).rays, ref.rays)


def product_B(seed, d):
    """``x^T B_j x = (a_j . x)(b_j . x)``, ``j < d - 1``, and its ``2^(d-1)`` lines
    (the null vector of each choice of one factor per equation)."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((d - 1, d))
    Bf = rng.standard_normal((d - 1, d))
    B = np.array([0.5 * (np.outer(A[j], Bf[j]) + np.outer(Bf[j], A[j])) for j in range(d - 1)])
    lines = [np.linalg.svd(np.array([A[j] if c == 0 else Bf[j] for j, c in enumerate(ch)]))[2][-1]
             for ch in itertools.product((0, 1), repeat=d - 1)]
    return B, lines


def test_it_keeps_going_while_new_rays_turn_up():
    """A synthetic B (product of linear forms, seed 130) with a line that is hard to
    hit: 138 of 4000 converged starts reach it, against 348 to 941 for the others.
    The other seven lines are found early and then two batches pass with no new
    line; the search goes on (seven is odd: a line is missing) until the eighth
    turns up, then stops with all 2^3 lines (the most there can be), well before
    the cap."""
    B, exact = product_B(130, 4)
    X = np.random.default_rng(0).standard_normal((4000, 4))
    lines, _, s = bif._abe_search(B, X, adaptive=True)
    same_lines([s_ * x for x in lines for s_ in (1, -1)], [s_ * x for x in exact for s_ in (1, -1)],
               1e-12)
    h = s.history
    first7 = h.index(7)
    assert h[first7:first7 + 3] == (7, 7, 7)  # two quiet batches after the seventh line
    assert s.last_new > (first7 + 3) * bif.abe_batch_size(4)  # ... and it went on
    assert s.stopped == "all lines" and s.starts == s.last_new < 4000
    fixed, _, sf = bif._abe_search(B, X)
    assert sf.starts == 4000 and len(fixed) == 8


def test_no_real_line_runs_to_the_cap():
    """``x^T B x = 0`` with ``B`` positive definite has no real solution: nothing to
    stop on, every start allowed is run."""
    B = np.array([np.diag([1.0, 2.0, 3.0]), np.diag([1.0, -1.0, 0.5])])
    X = np.random.default_rng(0).standard_normal((240, 3))
    lines, (conv, stalled, _), s = bif._abe_search(B, X, adaptive=True)
    assert lines == [] and conv == 0 and stalled == 240
    assert s.starts == 240 and s.stopped == "cap"


def test_the_adaptive_lines_are_those_of_the_same_first_starts(vertical_problem):
    """The starts are taken in order: the adaptive run's lines are, bit for bit, the
    lines the fixed run over the same rows finds first."""
    an = analyze_point(vertical_problem, np.zeros(7))
    B = bif._abe_matrices(vertical_problem, an.U, an.kernel, an.left_kernel)
    X = np.random.default_rng(3).standard_normal((1920, 6))
    la, _, s = bif._abe_search(B, X, adaptive=True)
    lf, _ = bif._abe_multistart(B, X[:s.starts])
    assert len(la) == len(lf) and all(np.array_equal(a, b) for a, b in zip(la, lf))


@pytest.mark.parametrize("bad", [0, -5, 2.5, True, "100"])
def test_n_starts_is_validated(vertical_problem, bad):
    an = analyze_point(vertical_problem, np.zeros(7))
    with pytest.raises(InputError, match="n_starts"):
        bifurcation_tangents(vertical_problem, an, n_starts=bad)
