"""Continuation along curves of singular points: toy problems with exact curves and
the self-motion of the 3-US on the circle (rho, z) = (10, 10) (seed paper, Sec. 4.3)."""

import numpy as np
import pytest

from flexkin.continuation import ConvergenceError, Problem, Termination
from flexkin.continuation.singular import (SingularCurveProblem, continue_singular, kernel_analysis,
                                   least_squares_corrector, project, singular_curve_problem,
                                   solve_singular)
from flexkin.models import ThreeUS, circle

TWO_PI = 2.0 * np.pi


# --- toy problems ----------------------------------------------------------------------
def axis_toy(u, lam):
    """Double roots on u = (sin lam, lam): R_u = [[0, 1], [0, 1]] there, psi^T R = (u0 - sin lam)^2."""
    return [(u[0] - np.sin(lam)) ** 2 + (u[1] - lam), u[1] - lam]


def rotating_toy(u, lam):
    """Double roots on the ellipse u = (2 cos lam, sin lam), with a kernel k = (cos lam, sin lam)
    and a left kernel Q(lam) (1, -1)/sqrt(2) that both turn once per period: R = Q(lam)
    [(k.w)^2 + k_perp.w, k_perp.w], w = u - g(lam), quadratic along k."""
    c, s = np.cos(lam), np.sin(lam)
    w0 = u[0] - 2.0 * c
    w1 = u[1] - s
    kw = c * w0 + s * w1
    pw = -s * w0 + c * w1
    a = kw * kw + pw
    return [c * a - s * pw, s * a + c * pw]


def rotating_exact(lam):
    lam = np.asarray(lam, dtype=float)
    return np.stack([2.0 * np.cos(lam), np.sin(lam)], axis=-1)


@pytest.fixture(scope="module")
def rot():
    return Problem(rotating_toy, 2, name="rotating toy")


def test_kernel_analysis_on_a_curve_of_double_roots(rot):
    for lam in (0.0, 0.7, 2.5):
        U = np.append(rotating_exact(lam), lam)
        ka = kernel_analysis(rot, U)
        assert ka.rank == 1 and ka.rank_u == 1 and ka.singular and not ka.fold
        assert ka.right_kernel.shape == (2, 3) and ka.left_kernel.shape == (1, 2)
        k = np.array([np.cos(lam), np.sin(lam)])
        assert abs(abs(ka.null_u @ k) - 1.0) < 1e-12
        psi = np.array([np.cos(lam) + np.sin(lam), np.sin(lam) - np.cos(lam)]) / np.sqrt(2.0)
        assert abs(abs(ka.left_null_u @ psi) - 1.0) < 1e-12
        # J has a 2-dimensional kernel: (k, 0) and the curve tangent
        t = np.array([-2.0 * np.sin(lam), np.cos(lam), 1.0])
        t /= np.linalg.norm(t)
        assert np.linalg.norm(ka.right_kernel @ t) > 1 - 1e-12
        # the residual grows quadratically along the kernel
        r1 = np.linalg.norm(rot.residual(U[:2] + 1e-3 * k, lam))
        r2 = np.linalg.norm(rot.residual(U[:2] + 5e-4 * k, lam))
        assert abs(r1 / r2 - 4.0) < 1e-6
    # a regular point: full rank
    ka = kernel_analysis(rot, [0.3, -0.2, 0.1])
    assert ka.rank == 2 and not ka.singular


def test_the_extended_jacobian_is_regular_on_the_curve(rot):
    lam0 = 0.4
    ext, X0 = singular_curve_problem(rot, np.append(rotating_exact(lam0), lam0))
    assert isinstance(ext, SingularCurveProblem) and ext.n == 5
    assert ext.base_problem is rot and ext.lam_column == 5 and ext.mu_column == 4
    for lam in (0.2, 0.4, 0.6):  # the anchors of lam0 stay valid nearby
        u = rotating_exact(lam)
        k = np.array([np.cos(lam), np.sin(lam)])
        X = np.append(ext.lift(u, k), lam)
        r, J = ext.jacobian_U(X)
        assert np.max(np.abs(r)) < 1e-14  # (u, v, mu = 0) solves F
        sv = np.linalg.svd(J, compute_uv=False)
        assert sv[-1] > 0.1  # rank 2n+1 = 5
        t = np.array([-2.0 * np.sin(lam), np.cos(lam), 1.0])
        Jb = rot.jacobian(u, lam)
        assert np.linalg.cond(np.vstack([Jb, t / np.linalg.norm(t)])) > 1e12  # singular


def test_newton_on_the_extended_system_is_quadratic_least_squares_is_linear(rot):
    lam = 0.3
    exact = rotating_exact(lam)
    guess = exact + np.array([0.1, 0.05])
    _, gn = least_squares_corrector(rot, lam, guess, maxiter=60)
    e = gn.errors(exact)
    assert len(e) > 12
    assert np.all(np.abs(e[2:] / e[1:-1] - 0.5) < 0.02)  # linear, the error halves
    # stopped by max|R| <= 1e-12 with an error ~ sqrt(1e-12): a double root
    assert gn.residual[-1] <= 1e-12 and e[-1] > 1e-8
    sol = solve_singular(rot, lam, guess)
    e2 = sol.history.errors(exact)
    assert e2[-1] < 1e-14 and len(e2) <= 6
    for a, b in zip(e2[:-1], e2[1:]):
        if a > 1e-12:
            assert b <= 10.0 * a * a  # quadratic
    assert abs(sol.mu) < 1e-14
    assert abs(abs(sol.v @ [np.cos(lam), np.sin(lam)]) - 1.0) < 1e-12


def test_rotating_toy_closed_curve_with_reanchoring(rot):
    curve = continue_singular(rot, rotating_exact(0.0) + [1e-3, 0.0], 0.0,
                              period=[0.0, 0.0, TWO_PI], eps=1e-10, tol=1e-12)
    assert curve.termination is Termination.CLOSED
    assert np.allclose(curve.period_shift, [0.0, 0.0, TWO_PI])
    assert curve.n_anchors >= 3  # the kernel turns once: c and psi must be refreshed
    S = curve.states(20)
    assert S[:, -1].min() >= -1e-12 and S[:, -1].max() <= TWO_PI + 1e-9
    assert np.max(np.abs(S[:, :2] - rotating_exact(S[:, 2]))) <= 1e-10
    E = curve.step_ends()
    assert np.max(np.abs(E[:, :2] - rotating_exact(E[:, 2]))) <= 1e-12
    df = curve.steps_frame()
    assert df["mu"].abs().max() <= 1e-12
    assert df["cond_ext"].max() < 1e3 and df["cond_base"].min() > 1e10
    assert df["cos_c"].min() > 0.3 and df["cos_psi"].min() > 0.3
    # every piece is a branch of its own extended problem; project() gives (u, lam)
    b = curve.branches[1]
    P = project(b)
    assert P.shape == (len(b.segments) + 1, 3)
    assert np.allclose(P[0], curve(curve.branches[0].length), atol=1e-12)


def test_without_reanchoring_the_anchors_degrade(rot):
    curve = continue_singular(rot, rotating_exact(0.0), 0.0, period=[0.0, 0.0, TWO_PI],
                              reanchor=False, max_steps=200)
    df = curve.steps_frame()
    assert curve.n_anchors == 1
    # at a quarter turn c is orthogonal to the kernel: the extended system is singular there
    assert df["cos_c"].min() < 0.2
    assert curve.termination is not Termination.CLOSED or df["cond_ext"].max() > 1e3


def test_axis_toy_lam_range():
    p = Problem(axis_toy, 2)
    curve = continue_singular(p, [0.0, 0.0], 0.0, lam_range=(-1.0, 1.0), eps=1e-10, tol=1e-12)
    assert curve.termination is Termination.LAM_RANGE
    S = curve.states(20)
    assert np.max(np.abs(S[:, 0] - np.sin(S[:, 2]))) <= 1e-10
    assert np.max(np.abs(S[:, 1] - S[:, 2])) <= 1e-10
    assert abs(curve.end[-1] - 1.0) < 1e-14
    back = continue_singular(p, [0.0, 0.0], 0.0, -1, lam_range=(-1.0, 1.0))
    assert abs(back.end[-1] + 1.0) < 1e-14


def test_argument_errors(rot):
    with pytest.raises(ValueError, match="direction"):
        continue_singular(rot, rotating_exact(0.0), 0.0, 0)
    with pytest.raises(ValueError, match="anchor_min"):
        continue_singular(rot, rotating_exact(0.0), 0.0, anchor_min=1.5)
    with pytest.raises(ValueError, match="psi"):
        SingularCurveProblem(rot, [0.0, 0.0], [1.0, 0.0])
    with pytest.raises(ValueError, match="shape"):
        kernel_analysis(rot, [0.0, 1.0])


# --- the 3-US on the circle (rho, z) = (10, 10) --------------------------------------------
@pytest.fixture(scope="module")
def mech():
    return ThreeUS(R=10.0, alpha=np.pi / 2)


@pytest.fixture(scope="module")
def three_us(mech):
    return mech.problem(circle(rho=10.0, z=10.0))


def wrap(x):
    return np.mod(np.asarray(x) + np.pi, TWO_PI) - np.pi


def other_mode(mech, phi):
    """The second leg mode reaching the same tips as the self-motion (per leg):
    t1 = pi/2 + 2 arctan((L2/L1) sin th), t2 = -th, th = t2 of the self-motion."""
    th = mech.self_motion(phi)[..., 1::2]
    out = np.empty(np.shape(phi) + (6,))
    out[..., 0::2] = np.pi / 2 + 2.0 * np.arctan(mech.L2 / mech.L1 * np.sin(th))
    out[..., 1::2] = -th
    return out


def test_three_us_rank_is_5_on_the_self_motion(mech, three_us):
    for phi in (np.arange(12) + 0.37) * np.pi / 6:  # away from the crossings k pi / 3
        u = mech.self_motion(phi)
        U = np.append(u, phi)
        assert np.max(np.abs(three_us.residual_U(U))) < 1e-13
        ka = kernel_analysis(three_us, U)
        assert ka.rank == 5 and ka.rank_u == 5
        # the kernel of R_u: the three first joints turn together
        assert abs(abs(ka.null_u @ np.array([1, 0, 1, 0, 1, 0]) / np.sqrt(3)) - 1) < 1e-10
    # at phi = 0 the self-motion crosses another singular curve: corank 2, no minimal extension
    with pytest.raises(ValueError, match="corank"):
        singular_curve_problem(three_us, np.append(mech.self_motion(0.0), 0.0))


def test_three_us_newton_convergence(mech, three_us):
    phi = 0.3
    exact = mech.self_motion(phi)
    guess = exact + 0.05 * np.array([1.0, -0.5, 0.3, 0.8, -0.6, 0.2])
    _, gn = least_squares_corrector(three_us, phi, guess, maxiter=60)
    e = gn.errors(exact)
    assert len(e) > 12 and gn.residual[-1] <= 1e-12 and e[-1] > 1e-8
    assert np.all(np.abs(e[6:] / e[5:-1] - 0.5) < 0.05)  # linear
    sol = solve_singular(three_us, phi, guess)
    e2 = sol.history.errors(exact)
    assert e2[-1] < 1e-13 and len(e2) <= 8 and abs(sol.mu) < 1e-13


@pytest.fixture(scope="module")
def self_motion_curve(mech, three_us):
    phi0 = 0.3
    return continue_singular(three_us, mech.self_motion(phi0), phi0, period=TWO_PI, eps=1e-10)


def test_three_us_self_motion_full_circle(mech, three_us, self_motion_curve):
    curve = self_motion_curve
    assert curve.termination is Termination.CLOSED
    assert np.allclose(curve.period_shift, [0, TWO_PI, 0, TWO_PI, 0, TWO_PI, TWO_PI])
    E = curve.step_ends()
    assert max(np.max(np.abs(three_us.residual_U(U))) for U in E) <= 1e-10
    S = curve.states(20)
    assert S[:, -1].min() >= 0.3 - 1e-12 and S[:, -1].max() <= 0.3 + TWO_PI + 1e-9
    assert np.max(np.abs(S[:, 0:6:2] - np.pi / 2)) <= 1e-8
    assert np.max(np.abs(S[:, :6] - mech.self_motion(S[:, 6]))) <= 1e-8
    df = curve.steps_frame()
    assert df["mu"].abs().max() <= 1e-10
    assert df["cond_ext"].max() < 1e3 and df["cond_base"].min() > 1e10
    assert (df["sv_min"] / df["sv_max"]).max() < 1e-10  # rank 5 all along
    # six crossings with the other singular curves, at phi = k pi / 3
    cr = [c["lam"] for c in curve.crossings()]
    assert len(cr) == 6
    assert np.allclose(np.sort(cr), np.arange(1, 7) * np.pi / 3, atol=1e-8)


def test_three_us_self_motion_jumps_over_crossings_with_tiny_eps(mech, three_us):
    """With eps = 1e-12 the steps pile up at the crossings (the series is limited by
    rounding amplified near the corank-2 point): the wrapper jumps over them."""
    curve = continue_singular(three_us, mech.self_motion(0.3), 0.3, period=TWO_PI, eps=1e-12,
                              max_steps=400)
    assert curve.termination is Termination.CLOSED
    assert len(curve.jumps) >= 1
    S = curve.states(10)
    assert np.max(np.abs(S[:, :6] - mech.self_motion(S[:, 6]))) <= 1e-7


def test_three_us_other_branch_from_a_random_guess(mech, three_us):
    """Random guesses -> 20 least-squares iterations on R -> Newton on the extended
    system; keep the solutions of R = 0 (mu = 0) with no leg on the self-motion."""
    phi0 = 0.3
    rng = np.random.default_rng(0)
    sol = None
    for _ in range(300):
        g = rng.uniform(-np.pi, np.pi, 6)
        try:
            s = solve_singular(three_us, phi0, g, presolve=20)
        except (ConvergenceError, ArithmeticError):
            continue
        if abs(s.mu) < 1e-10 and np.all(np.abs(wrap(s.u[0::2] - np.pi / 2)) > 1e-3):
            sol = s
            break
    assert sol is not None
    assert np.max(np.abs(wrap(sol.u - other_mode(mech, phi0)))) < 1e-12
    curve = continue_singular(three_us, sol.u, phi0, period=TWO_PI, eps=1e-10)
    assert curve.termination is Termination.CLOSED
    # t2 decreases by one turn, t1 returns (sinusoidal)
    assert np.allclose(curve.period_shift, [0, -TWO_PI, 0, -TWO_PI, 0, -TWO_PI, TWO_PI])
    E = curve.step_ends()
    assert max(np.max(np.abs(three_us.residual_U(U))) for U in E) <= 1e-10
    S = curve.states(20)
    assert np.max(np.abs(wrap(S[:, :6] - other_mode(mech, S[:, 6])))) <= 1e-8
    t1 = wrap(S[:, 0:6:2] - np.pi / 2)
    assert np.all(np.abs(np.abs(t1).max(axis=0) - np.pi / 2) < 1e-3)  # t1 sweeps [0, pi]
    df = curve.steps_frame()
    assert df["mu"].abs().max() <= 1e-10 and df["cond_ext"].max() < 1e3
    cr = [c["lam"] for c in curve.crossings()]
    assert np.allclose(np.sort(cr), np.arange(1, 7) * np.pi / 3, atol=1e-8)


def test_box_stops_the_singular_curve():
    """``box`` bounds the state u of the original problem (it was passed on with the
    original size to the extended system and rejected)."""
    p = Problem(axis_toy, 2)
    curve = continue_singular(p, [0.0, 0.0], 0.0, box=([-np.inf, -np.inf], [np.inf, 0.5]),
                              lam_range=(-1.0, 1.0))
    assert curve.termination is Termination.BOX
    end = curve.end
    assert abs(end[1] - 0.5) < 1e-12 and abs(end[0] - np.sin(0.5)) < 1e-10
    with pytest.raises(ValueError, match="box"):
        continue_singular(p, [0.0, 0.0], 0.0, box=([0.0], [1.0]))


def test_explore_singular_toy_graph_in_a_window():
    """One open curve of double roots: traced both ways from the start, two branches from
    the start to the window's ends (end None, LAM_RANGE), exact to the series accuracy."""
    from flexkin.continuation import explore_singular
    p = Problem(axis_toy, 2)
    dg = explore_singular(p, [0.3, 0.3], 0.3, lam_range=(-1.0, 1.0))
    assert len(dg.branches) == 2 and not dg.bifurcation_points
    ends = sorted(float(b.states(b.branch.length)[-1]) for b in dg.branches)
    assert ends == pytest.approx([-1.0, 1.0], abs=1e-12)
    for b in dg.branches:
        assert (b.start, b.end) == (0, None)
        assert b.branch.termination is Termination.LAM_RANGE
        s, U = b.sample(30)
        assert np.max(np.abs(U[:, 0] - np.sin(U[:, -1]))) < 1e-6
