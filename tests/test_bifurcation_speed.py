"""The compiled bifurcation helpers give the results of independent computations.

The multistart Newton of the algebraic bifurcation equations (ABE) stops each
start when it converges or stalls; these tests check that it still finds every
tangent line, against enumerations that do not use it: the leg modes of the 3-US
at its planar configurations (Appendix B closed forms), products of linear forms
(every choice of one factor per equation is a line), and the closed form of the
code for ``d = 2``, and the numpy multistart it replaces. The compiled determinant
probes and the rewritten series indicator are compared with numpy/LAPACK evaluations of
the same formulas.
"""

import itertools
import math

import numpy as np
import pytest

from flexkin.continuation import Problem
from flexkin.continuation import _kernels as K
from flexkin.continuation import bifurcation as bif
from flexkin.continuation.bifurcation import (analyze_point, bifurcation_tangents, bordered_det_sign,
                                              bordered_det_sign_logdet, locate_dip, normalized_logdet,
                                              series_indicator)
from flexkin.continuation.branch import Segment
from flexkin.models import ThreeUS, screw_motion_branches, vertical

R, ALPHA = 10.0, np.pi / 2


def same_lines(rays, lines, tol):
    """Every ray lies on one of ``lines`` and every line carries exactly two rays
    (both orientations); the largest angle defect is below ``tol``."""
    rays = np.array([r / np.linalg.norm(r) for r in rays])
    lines = np.array([v / np.linalg.norm(v) for v in lines])
    C = rays @ lines.T
    best = np.argmax(np.abs(C), axis=1)
    assert np.max(1.0 - np.abs(C[np.arange(len(rays)), best])) < tol
    for j in range(len(lines)):
        signs = np.sign(C[best == j, j])
        assert sorted(signs.tolist()) == [-1.0, 1.0], j


def wrapped(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


@pytest.mark.parametrize("t1, families", [(0.0, ("plus_zero", "minus_zero")),
                                          (np.pi, ("plus_pi", "minus_pi"))])
def test_kernel6_point_rays_are_the_leg_modes(t1, families):
    """At the planar configurations of the 3-US on the vertical path each leg
    leaves z = 0 on one of the two Appendix B families through its joint angles,
    independently of the others: 2^3 = 8 lines, 16 rays. Their slopes come from
    the closed forms (central difference of the odd continuation, h = 1e-6,
    error O(h^2))."""
    p = ThreeUS(R, ALPHA).problem(vertical(0.0, 0.0))
    U = np.array([t1, 0.0, t1, 0.0, t1, 0.0, 0.0])
    assert np.max(np.abs(p.residual_U(U))) < 1e-12
    an = analyze_point(p, U)
    assert an.kernel_dim == 6
    h = 1e-6
    fam = screw_motion_branches(h, R, ALPHA)
    slope = {k: (wrapped(fam[k][0] - t1) / h, fam[k][1] / h) for k in families}
    lines = [np.concatenate([slope[c] for c in choice] + [(1.0,)])
             for choice in itertools.product(families, repeat=3)]
    dirs = bifurcation_tangents(p, an)
    assert len(dirs.rays) == 16 and not dirs.degenerate
    same_lines(dirs.rays, lines, 1e-9)


def product_problem(n, seed):
    """``R_j(U) = (a_j . U) (b_j . U)``, ``U = (u, lam)`` in R^(n+1): J = 0 at the
    origin (kernel dimension d = n + 1, left kernel R^n) and, for generic forms,
    2^n real lines, one per choice of a factor in each equation."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n + 1))
    Bf = rng.standard_normal((n, n + 1))

    def residual(u, lam):
        U = [*u, lam]
        return [sum(A[j, k] * U[k] for k in range(n + 1)) * sum(Bf[j, k] * U[k] for k in range(n + 1))
                for j in range(n)]

    lines = []
    for choice in itertools.product((0, 1), repeat=n):
        M = np.array([A[j] if c == 0 else Bf[j] for j, c in enumerate(choice)])
        lines.append(np.linalg.svd(M)[2][-1])  # its null vector
    return Problem(residual, n), lines


@pytest.mark.parametrize("n, seed", [(2, 0), (3, 1), (4, 2)])
def test_abe_finds_every_line_of_products_of_linear_forms(n, seed):
    p, lines = product_problem(n, seed)
    an = analyze_point(p, np.zeros(n + 1), scale=1.0)
    assert an.kernel_dim == n + 1
    dirs = bifurcation_tangents(p, an)
    assert len(dirs.rays) == 2 ** (n + 1)
    same_lines(dirs.rays, lines, 1e-10)


def test_multistart_stops_when_starts_converge_or_stall():
    """On the kernel-6 point every start ends converged or stalled, the converged
    ones on 8 lines, in far fewer Newton steps than 60 per start."""
    p = ThreeUS(R, ALPHA).problem(vertical(0.0, 0.0))
    an = analyze_point(p, np.array([0, 0, 0, 0, 0, 0, 0.0]))
    B = bif._abe_matrices(p, an.U, an.kernel, an.left_kernel)
    n_starts = 60 * 2 ** 5
    X = np.random.default_rng(0).standard_normal((n_starts, 6))
    lines, (conv, stalled, steps) = bif._abe_multistart(B, X)
    assert len(lines) == 8
    assert conv + stalled == n_starts and conv >= 8 * 5
    assert steps < 0.3 * 60 * n_starts
    # the converged vectors solve the equations
    scale = np.max(np.abs(B))
    for x in lines:
        assert abs(np.linalg.norm(x) - 1.0) < 1e-14
        assert np.max(np.abs(np.einsum("jkl,k,l->j", B, x, x))) < 1e-12 * scale


def test_multistart_agrees_with_the_closed_form_for_d2():
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(40):
        b = rng.standard_normal((2, 2))
        b = b + b.T
        B = b[None]
        closed, degenerate = bif._solve_abe(B, rng, 0)
        assert not degenerate
        multi, _ = bif._abe_multistart(B, rng.standard_normal((200, 2)))
        assert len(multi) == len(closed)
        if closed:
            same_lines([s * x for x in multi for s in (1, -1)], closed, 1e-12)
            checked += 1
    assert checked >= 10  # (indefinite forms: two real lines)


# --- compiled probes against numpy ------------------------------------------------

class _PythonJacobian(Problem):
    """The same problem with :meth:`jacobian_U` overridden: the probes take the
    numpy/LAPACK path."""

    def jacobian_U(self, U):
        return super().jacobian_U(U)


def _two_problems():
    res = lambda u, lam: [u[0] * u[1] + np.sin(lam) * u[0] - 0.3, u[0] + u[1] ** 2 - np.cos(lam)]  # noqa: E731
    return Problem(res, 2), _PythonJacobian(res, 2)


def _random_segment(rng, m=3, order=6):
    c = rng.standard_normal((order + 1, m)) * 0.5 ** np.arange(order + 1)[:, None]
    return Segment(c, 1.5, 0.0)


def test_compiled_determinant_probes_match_numpy():
    fast, slow = _two_problems()
    assert bif._probe_args(slow) is None and bif._probe_args(fast) is not None
    rng = np.random.default_rng(7)
    dips = 0
    for _ in range(10):
        seg = _random_segment(rng)
        for a in np.linspace(0.0, seg.a_max, 7):
            _, J = fast.jacobian_U(seg(a))
            M = np.vstack([J, seg.derivative(a)])
            d = np.linalg.det(M)
            if abs(d) > 1e-10:
                assert bif._det_sign_on(fast, seg, a) == int(np.sign(d))
                assert bif._det_sign_on(slow, seg, a) == int(np.sign(d))
            U, t = seg(a), seg.unit_tangent(a)
            ref = np.linalg.slogdet(np.vstack([J, t]))[1]
            assert abs(normalized_logdet(fast, U, t, 0.5) - (ref - 0.5)) < 1e-12
        s0 = bif._det_sign_on(fast, seg, 0.0)
        s1 = bif._det_sign_on(fast, seg, seg.a_max)
        if s0 and s1 and s0 != s1:
            a_fast = bif._bisect_sign(fast, seg, 0.0, seg.a_max, s0, 1e-14)
            a_slow = bif._bisect_sign(slow, seg, 0.0, seg.a_max, s0, 1e-14)
            assert abs(a_fast - a_slow) < 1e-12
        a_f, v_f = locate_dip(fast, seg)
        a_s, v_s = locate_dip(slow, seg)
        if v_s > -20.0:  # (deeper, the two LU roundings differ by exp(-v) * 1e-16 relative)
            assert abs(a_f - a_s) < 1e-6 * seg.a_max and abs(v_f - v_s) < 1e-8
        else:
            assert v_f < -15.0 and abs(a_f - a_s) < 1e-3 * seg.a_max
        dips += v_s < -10.0
    assert dips >= 1  # (one at least of the random segments passes near a singular point)


def test_probe_outside_the_domain_raises_a_domain_error():
    from flexkin.errors import TaylorDomainError
    p = Problem(lambda u, lam: [np.sqrt(u[0]) - lam], 1)
    seg = Segment(np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]]), 2.0, 0.0)  # u = 1 - a
    with pytest.raises(TaylorDomainError):
        bif._det_sign_on(p, seg, 1.5)
    with pytest.raises(TaylorDomainError):
        bif._bisect_sign(p, seg, 0.0, 2.0, 1, 1e-14)


def test_lu_sign_and_logdet_match_numpy():
    rng = np.random.default_rng(3)
    for m in (1, 3, 7, 12):
        for _ in range(10):
            A = rng.standard_normal((m, m))
            LU = A.copy()
            piv = np.zeros(m, dtype=np.int64)
            K.lu_factor(LU, piv)
            sign, logdet = bordered_det_sign_logdet(LU, piv)
            s_ref, l_ref = np.linalg.slogdet(A)
            assert sign == int(s_ref) == bordered_det_sign(LU, piv)
            assert abs(logdet - l_ref) < 1e-12 * max(1.0, abs(l_ref))
    LU = np.array([[1.0, 2.0], [0.0, 0.0]])
    assert bordered_det_sign(LU, np.array([0, 1])) == 0


def _series_indicator_numpy(coeffs, align_tol=1e-3, ratio_tol=2e-2):
    """The numpy formula (the implementation before compilation)."""
    K_ = coeffs.shape[0] - 1
    last = coeffs[K_ - 3:]
    norms = np.linalg.norm(last, axis=1)
    if np.any(norms == 0):
        return False, math.nan
    unit = last / norms[:, None]
    cos = np.sum(unit[:-1] * unit[1:], axis=1)
    ratios = norms[:-1] / norms[1:]
    aligned = np.all(np.abs(cos) > 1.0 - align_tol) and np.all(np.sign(cos) == np.sign(cos[0]))
    steady = np.max(ratios) <= (1.0 + ratio_tol) * np.min(ratios)
    return bool(aligned and steady), float(ratios[-1] * np.sign(cos[-1]))


def test_series_indicator_matches_the_numpy_formula():
    rng = np.random.default_rng(11)
    K_ = 20
    k = np.arange(K_ + 1)[:, None]
    hits = 0
    for trial in range(200):
        a_b = rng.uniform(0.1, 2.0) * rng.choice([-1, 1])
        u_b = rng.standard_normal(5)
        radius = 10.0 ** rng.uniform(-1.0, 1.5)  # of the regular part
        coeffs = rng.standard_normal((K_ + 1, 5)) / radius ** k + u_b / a_b ** k
        ok, dist, direction = series_indicator(coeffs)
        ok_ref, dist_ref = _series_indicator_numpy(coeffs)
        assert ok == ok_ref
        assert abs(dist - dist_ref) <= 1e-12 * abs(dist_ref)
        unit = coeffs[-1] / np.linalg.norm(coeffs[-1])
        assert np.max(np.abs(direction - unit)) < 1e-14
        hits += ok
    assert 20 <= hits < 200
    zero = np.zeros((K_ + 1, 3))
    ok, dist, direction = series_indicator(zero)
    assert not ok and math.isnan(dist) and not direction.any()


@pytest.mark.parametrize("eps", [1e-14, 1e-12, 0.0])
def test_multistart_near_a_double_line_returns_only_solutions(eps):
    """x1 x3 = 0 and x1 x3 + x2^2 - eps x3^2 = 0: a simple line e1 and, near e3, two
    lines at angle ~ 2 sqrt(eps) (one double line at eps = 0), in random
    orthonormal coordinates. Newton converges only linearly near e3 and its steps
    can leave it again: every returned vector must solve the equations, and the
    lines are the two of the closed form (e1, and e3 within the merge angle)."""
    rng = np.random.default_rng(17)
    b1 = np.zeros((3, 3))
    b1[0, 2] = b1[2, 0] = 0.5
    b2 = b1.copy()
    b2[1, 1] = 1.0
    b2[2, 2] = -eps
    for _ in range(10):
        Q = np.linalg.qr(rng.standard_normal((3, 3)))[0]
        M = rng.standard_normal((2, 2))  # any invertible mix of the equations
        B = np.einsum("ij,jkl->ikl", M, np.stack([Q @ b1 @ Q.T, Q @ b2 @ Q.T]))
        lines, _ = bif._abe_multistart(B, rng.standard_normal((240, 3)))
        scale = np.max(np.abs(B))
        for x in lines:
            assert np.max(np.abs(np.einsum("jkl,k,l->j", B, x, x))) <= 1e-10 * scale
        same_lines([s * x for x in lines for s in (1, -1)], [Q[:, 0], Q[:, 2]], 1e-6)


def _abe_numpy_reference(B, X, iterations=60):
    """The multistart as it was before compilation: every start for all
    ``iterations`` damped Newton steps (LAPACK solves), then the solutions kept."""
    X = X / np.linalg.norm(X, axis=1, keepdims=True)
    for _ in range(iterations):
        BX = np.einsum("jkl,sl->sjk", B, X)
        F = np.concatenate([np.einsum("sjk,sk->sj", BX, X), (np.sum(X * X, 1) - 1.0)[:, None]], 1)
        Jm = np.concatenate([2.0 * BX, 2.0 * X[:, None, :]], 1)
        dx = np.linalg.solve(Jm, -F[..., None])[..., 0]
        nrm = np.linalg.norm(dx, axis=1, keepdims=True)
        X = X + dx * np.minimum(1.0, 0.5 / np.maximum(nrm, 1e-300))
        X /= np.linalg.norm(X, axis=1, keepdims=True)
    F = np.einsum("jkl,sk,sl->sj", B, X, X)
    out = []
    for x in X[np.max(np.abs(F), axis=1) <= 1e-10 * np.max(np.abs(B))]:
        if all(abs(x @ y) < 1.0 - 1e-7 for y in out):
            out.append(x)
    return out


# the ABE of a crossing of singular curves of the 3-US on the circle (rho, z) = (10, 10)
# (eps = 1e-6): two real lines, one of them nearly double (smallest singular value of
# the Newton matrix there ~1e-7 relative); a first compiled version returned a third,
# spurious line (a polishing step left the double line, residual 3e-7)
CIRCLE_CROSSING_ABE = np.array([
    [[-4.34266180019361, 2.190197292958285, -3.985023073840751],
     [2.190197292958285, -0.9751747057804155, -0.07680600940388455],
     [-3.985023073840751, -0.07680600940388455, -0.2311733646716508]],
    [[-0.4088926992517283, 1.227717166929366, 0.16678388597017973],
     [1.227717166929366, -3.771323802945947, -0.5524790938987962],
     [0.16678388597017973, -0.5524790938987962, -0.08163570292439827]]])


@pytest.mark.parametrize("case", ["circle crossing", "kernel-6 point"])
def test_multistart_finds_the_lines_of_the_numpy_reference(case):
    if case == "circle crossing":
        B = CIRCLE_CROSSING_ABE
    else:
        p = ThreeUS(R, ALPHA).problem(vertical(0.0, 0.0))
        an = analyze_point(p, np.array([np.pi, 0, np.pi, 0, np.pi, 0, 0.0]))
        B = bif._abe_matrices(p, an.U, an.kernel, an.left_kernel)
    d = B.shape[1]
    X = np.random.default_rng(0).standard_normal((60 * 2 ** (d - 1), d))
    lines, _ = bif._abe_multistart(B, X)
    scale = np.max(np.abs(B))
    for x in lines:
        assert np.max(np.abs(np.einsum("jkl,k,l->j", B, x, x))) <= 1e-10 * scale
    ref = _abe_numpy_reference(B, X)
    assert len(lines) == len(ref) == (2 if d == 3 else 8)
    same_lines([s * x for x in lines for s in (1, -1)], ref, 1e-10)
