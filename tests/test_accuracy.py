"""The accuracy guarantee at the default settings (``residual_tol``), sampled inside
the segments, on the vertical-path diagram of the 3-US (Appendix B closed forms)."""

import numpy as np
import pytest

from flexkin.continuation import ANMOptions, Problem, continue_branch
from flexkin.continuation import explore
from flexkin.errors import InputError
from flexkin.models import ThreeUS, screw_motion_branches, screw_motion_state, vertical

from _appendix_b import same_z_error, wrapped  # noqa: E402  (tests/ is on sys.path)

R, ALPHA = 10.0, np.pi / 2
INSIDE = 30  # samples strictly inside each segment


# --- closed-form references (Appendix B) ---------------------------------------------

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


# --- tests ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def mech():
    return ThreeUS(R, ALPHA)


@pytest.fixture(scope="module")
def problem(mech):
    return mech.problem(vertical(rho=0.0, phi=0.0))


@pytest.fixture(scope="module")
def diagram(problem):
    """The diagram at the DEFAULT engine settings (no order, eps or tol given)."""
    u0 = screw_motion_state(*screw_motion_branches(5.0, R, ALPHA)["plus_zero"])
    return explore(problem, u0, 5.0, lam_range=(-20.0, 20.0))


def inside_samples(diagram):
    """``INSIDE`` points strictly inside every segment of every branch."""
    out = []
    for b in diagram.branches:
        for seg in b.branch.segments:
            a = np.linspace(0.0, seg.a_max, INSIDE + 2)[1:-1]
            out.append(seg(a))
    return np.vstack(out)


def test_defaults_are_documented():
    o = ANMOptions()
    assert (o.order, o.eps, o.tol, o.residual_tol) == (20, 1e-6, 1e-10, 1e-10)


def test_diagram_at_defaults_is_complete(diagram, mech):
    assert len(diagram.branches) == 17
    assert len(diagram.bifurcation_points) == 2
    assert all(abs(p.lam) <= 1e-10 for p in diagram.bifurcation_points)
    assert len(diagram.folds) == 16
    assert all(abs(abs(f.lam) - mech.L) <= 1e-10 for f in diagram.folds)


def test_residual_bound_inside_every_segment(diagram, problem):
    """max |R| at 30 points inside each segment <= residual_tol (default 1e-10)."""
    bound = ANMOptions().residual_tol
    U = inside_samples(diagram)
    res = np.array([np.max(np.abs(problem.residual_U(x))) for x in U])
    assert np.max(res) <= bound, np.max(res)


def test_closed_form_error_inside_segments(diagram, mech):
    """Every sampled state is within 1e-8 (rad; length units for z) of the Appendix B
    curves, both as the distance to the curves (well conditioned, folds included) and
    at the same z against the nearest family."""
    U = inside_samples(diagram)
    assert np.max(closed_form_distance(U, mech)) <= 1e-8
    assert np.max(same_z_error(U, mech)) <= 1e-8


def test_junctions_are_continuous_to_1e_8(diagram):
    """The jump of the piecewise polynomial where a step end was corrected."""
    gaps = [np.max(np.abs(seg(seg.a_max) - seg.end)) for b in diagram.branches
            for seg in b.branch.segments if seg.end is not None]
    assert max(gaps) <= 1e-8


def cubic_problem():
    return Problem(lambda u, lam: [u[0] ** 3 + u[0] - lam, np.sin(u[1]) - u[0] * lam], 2)


@pytest.mark.parametrize("rtol", [1e-6, 1e-9, 1e-12])
def test_residual_bound_holds_for_any_value(rtol):
    p = cubic_problem()
    b = continue_branch(p, [0.0, 0.0], 0.0, lam_range=(-1.0, 3.0), residual_tol=rtol, eps=1e-2)
    assert b.termination.name == "LAM_RANGE"
    for seg in b.segments:
        for a in np.linspace(0.0, seg.a_max, 23)[1:-1]:
            assert np.max(np.abs(p.residual_U(seg(a)))) <= rtol


def test_a_looser_bound_takes_fewer_steps():
    p = cubic_problem()
    n = [len(continue_branch(p, [0.0, 0.0], 0.0, lam_range=(-1.0, 3.0), residual_tol=r, eps=1e-2))
         for r in (1e-4, 1e-8, 1e-12)]
    assert n[0] < n[1] < n[2]


@pytest.mark.parametrize("bad", [0.0, -1e-9, float("nan"), float("inf"), "1e-9", True])
def test_residual_tol_is_validated(bad):
    with pytest.raises(InputError, match="residual_tol"):
        ANMOptions(residual_tol=bad)


def test_residual_tol_none_switches_the_bound_off():
    p = cubic_problem()
    on = continue_branch(p, [0.0, 0.0], 0.0, lam_range=(-1.0, 3.0))
    off = continue_branch(p, [0.0, 0.0], 0.0, lam_range=(-1.0, 3.0), residual_tol=None)
    assert off.counters.residual_shortenings == 0 and on.counters.residual_shortenings > 0
    assert len(off) < len(on)


def test_the_closed_form_measures_see_an_error(mech):
    """The reference: exact Appendix B states (all four families, z of both signs,
    through the folds) are at distance < 1e-10; a 1e-7 normal offset is seen."""
    z = np.linspace(-mech.L, mech.L, 401)
    sign = np.where(z < 0, -1.0, 1.0)
    fam = screw_motion_branches(np.abs(z), R, ALPHA)
    U = np.vstack([np.column_stack([sign * t1, sign * t2] * 3 + [z]) for t1, t2 in fam.values()])
    assert np.max(closed_form_distance(U, mech)) <= 1e-10
    assert np.max(same_z_error(U, mech)) <= 1e-12
    V = U.copy()
    V[:, 1] += 1e-7  # t2 of leg 1 off the curves (z unchanged)
    d = closed_form_distance(V, mech)
    mid = np.abs(np.abs(V[:, -1]) - mech.L / 2) < 1.0
    assert np.all(d[mid] > 5e-8)


@pytest.mark.parametrize("order", [2, 40])
def test_the_ends_of_the_order_range_are_accurate(problem, mech, order):
    """K = 40 (the largest accepted) and K = 2 trace the screw-motion branch with the
    same guarantee: fold at z = L, residual bound inside every segment."""
    u0 = screw_motion_state(*screw_motion_branches(5.0, R, ALPHA)["plus_zero"])
    lam_range = (0.0, 20.0) if order == 40 else (5.0, 5.5)
    b = continue_branch(problem, u0, 5.0, lam_range=lam_range, order=order, max_steps=5000)
    assert b.termination.name == "LAM_RANGE", b.message
    if order == 40:
        assert abs(b.folds[0].lam - mech.L) <= 1e-10
    for seg in b.segments:
        U = seg(np.linspace(0.0, seg.a_max, 7)[1:-1])
        assert np.max(np.abs([problem.residual_U(x) for x in U])) <= 1e-10
    assert np.max(closed_form_distance(b(np.linspace(0, b.length, 301)), mech)) <= 1e-8
