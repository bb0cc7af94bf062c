"""Bifurcations on textbook problems with exact answers."""

import numpy as np
import pytest

from flexkin.continuation import Problem, Termination, continue_branch
from flexkin.continuation.bifurcation import (analyze_point, bifurcation_tangents, bordered_det_sign,
                                      series_indicator)
from flexkin.continuation import explore


def lines_of(rays):
    """Unit direction lines (sign-normalised) of a list of rays, rounded."""
    out = set()
    for r in rays:
        r = r / np.linalg.norm(r)
        j = int(np.argmax(np.abs(r) > 1e-8))
        r = r * np.sign(r[j])
        out.add(tuple(np.round(r, 8) + 0.0))
    return out


def test_pitchfork_located_classified_and_switched():
    p = Problem(lambda u, lam: [lam * u[0] - u[0] ** 3], 1)
    b = continue_branch(p, [0.0], -1.0, lam_range=(-1, 1))
    (pt,) = b.bifurcations
    assert pt.kind == "simple bifurcation" and pt.info["kernel_dim"] == 2
    assert abs(pt.lam) <= 1e-10 and abs(pt.u[0]) <= 1e-10
    an = analyze_point(p, pt.U, scale=1.0)
    dirs = bifurcation_tangents(p, an)
    assert lines_of(dirs.rays) == {(1.0, 0.0), (0.0, 1.0)}
    dg = explore(p, [0.0], -1.0, lam_range=(-1, 1), eps=1e-10)
    assert len(dg.bifurcation_points) == 1
    # trivial branch on both sides, and the two halves u = +-sqrt(lam)
    assert len(dg.branches) == 4
    nontrivial = [br for br in dg.branches if np.max(np.abs(br.sample(50)[1][:, 0])) > 0.5]
    assert len(nontrivial) == 2
    for br in nontrivial:
        s, U = br.sample(200)
        assert np.max(np.abs(U[:, 0] ** 2 - U[:, 1])) < 1e-8
        assert abs(abs(U[-1, 0]) - 1.0) < 1e-10  # reached lam = 1


def test_transcritical():
    p = Problem(lambda u, lam: [lam * u[0] - u[0] ** 2], 1)
    dg = explore(p, [0.0], -1.0, lam_range=(-1, 1), eps=1e-10)
    (bp,) = dg.bifurcation_points
    assert np.max(np.abs(bp.U)) <= 1e-10 and bp.kind == "simple bifurcation"
    assert len(bp.rays) == 4 and all(e is not None and e >= 0 for e in bp.explored)
    diag = [br for br in dg.branches if np.max(np.abs(br.sample(50)[1][:, 0])) > 0.5]
    assert len(diag) == 2
    for br in diag:
        s, U = br.sample(100)
        assert np.max(np.abs(U[:, 0] - U[:, 1])) < 1e-9


def test_fold_is_not_a_bifurcation():
    p = Problem(lambda u, lam: [u[0] ** 2 + lam], 1)
    b = continue_branch(p, [-1.0], -1.0, lam_range=(-2, 1))
    assert b.bifurcations == []
    (f,) = b.folds
    assert abs(f.lam) <= 1e-12 and abs(f.u[0]) <= 1e-6
    assert analyze_point(p, f.U, scale=2.0).kind == "fold"


def test_two_dimensional_crossing():
    """u0 u1 = 0, u0 + u1 = sin(lam): the branches (0, sin lam) and (sin lam, 0)
    cross at lam = k pi."""
    p = Problem(lambda u, lam: [u[0] * u[1], u[0] + u[1] - np.sin(lam)], 2)
    dg = explore(p, [0.0, np.sin(1.0)], 1.0, lam_range=(-1.0, 4.0), eps=1e-10)
    lams = sorted(bp.lam for bp in dg.bifurcation_points)
    assert len(lams) == 2
    assert abs(lams[0]) <= 1e-10 and abs(lams[1] - np.pi) <= 1e-10
    for bp in dg.bifurcation_points:
        assert bp.kernel_dim == 2 and len(bp.rays) == 4
        assert all(e is not None and e >= 0 for e in bp.explored)
    # every branch lies on one of the two exact curves
    for br in dg.branches:
        s, U = br.sample(100)
        err = np.minimum(np.abs(U[:, 0]) + np.abs(U[:, 1] - np.sin(U[:, 2])),
                         np.abs(U[:, 1]) + np.abs(U[:, 0] - np.sin(U[:, 2])))
        assert np.max(err) < 1e-8
    # both curves are covered over the whole range
    covered = {int(np.argmax(np.max(np.abs(br.sample(50)[1][:, :2]), axis=0))) for br in dg.branches}
    assert covered == {0, 1}


def test_bifurcation_not_stepped_over_for_any_step_length():
    p = Problem(lambda u, lam: [u[0] * u[1], u[0] + u[1] - np.sin(lam)], 2)
    for max_step in (0.05, 0.3, 1.0, 3.0, 10.0):
        b = continue_branch(p, [0.0, np.sin(-0.5)], -0.5, lam_range=(-0.5, 3.5), max_step=max_step)
        lams = sorted(x.lam for x in b.bifurcations)
        assert len(lams) == 2, (max_step, lams)
        assert abs(lams[0]) < 1e-10 and abs(lams[1] - np.pi) < 1e-10


def test_series_indicator_reads_the_distance_of_a_geometric_series():
    rng = np.random.default_rng(1)
    a_b = 0.37
    u_b = rng.standard_normal(4)
    K = 20
    k = np.arange(K + 1)[:, None]
    regular = rng.standard_normal((K + 1, 4)) * 0.1 ** k  # radius 10: negligible at the end
    coeffs = regular + u_b / a_b ** k * 1e-9
    ok, dist, direction = series_indicator(coeffs)
    assert ok and abs(dist - a_b) < 1e-6
    assert abs(abs(direction @ u_b) / np.linalg.norm(u_b) - 1) < 1e-9
    ok, _, _ = series_indicator(rng.standard_normal((K + 1, 4)))
    assert not ok


def test_det_sign_from_lu():
    from scipy.linalg import lu_factor
    rng = np.random.default_rng(3)
    for _ in range(20):
        A = rng.standard_normal((5, 5))
        from flexkin.continuation import _kernels as K
        LU = A.copy()
        piv = np.zeros(5, dtype=np.int64)
        K.lu_factor(LU, piv)
        assert bordered_det_sign(LU, piv) == int(np.sign(np.linalg.det(A)))
    del lu_factor


def test_multiple_point_abe_finds_every_line():
    """x y = 0 and z (x + y - z) = 0 (z the parameter): four lines cross at 0,
    the y and x axes and the diagonals (0, 1, 1), (1, 0, 1); J = 0 there."""
    p = Problem(lambda u, lam: [u[0] * u[1], lam * (u[0] + u[1] - lam)], 2)
    an = analyze_point(p, np.zeros(3), scale=1.0)
    assert an.kernel_dim == 3 and an.kind == "multiple bifurcation"
    dirs = bifurcation_tangents(p, an)
    r2 = 1 / np.sqrt(2)
    expected = {(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (round(r2, 8), 0.0, round(r2, 8)),
                (0.0, round(r2, 8), round(r2, 8))}
    assert lines_of(dirs.rays) == expected
    assert len(dirs.rays) == 8
    # explore from a point on the y axis finds the point and all four lines
    # (the determinant does not change sign there: the even crossing is found from
    # its minimum, inside a step or at a step start, whatever the step length)
    for max_step in (1000.0, 0.7, 0.2):
        b = continue_branch(p, [0.0, 0.5], 0.0, -1, box=([-1, -1], [1, 1]), eps=1e-10,
                            max_step=max_step)
        (bp,) = b.bifurcations
        assert bp.info["kernel_dim"] == 3 and np.max(np.abs(bp.U)) < 1e-10
    dg = explore(p, [0.0, 0.5], 0.0, lam_range=(-1, 1), box=([-1, -1], [1, 1]), eps=1e-10)
    (bp,) = dg.bifurcation_points
    assert bp.kernel_dim == 3 and np.max(np.abs(bp.U)) < 1e-10
    assert all(e is not None and e >= 0 for e in bp.explored)
    assert len(dg.branches) == 9  # 2 from the start (one to the box) + 7 new rays
