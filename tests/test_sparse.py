"""The sparse engine (issue 10) against the dense engine and independent computations.

* ``Tape.jac_pattern`` / ``Tape.jacobian_sparse`` against the dense forward-mode
  ``Tape.jacobian`` on a list of residuals (loops, ``np.diff(np.pad(...))``, ``A @ u``
  with a dense and a ``scipy.sparse`` matrix, a 2-D stencil, every elementwise
  function): the values equal (the same scalar expressions), the pattern holds every
  nonzero and nothing that is structurally zero (at a generic point every structural
  entry is nonzero).
* ``Tape.sweep`` (the ANM recurrence order by order) against ``Tape.series`` (all
  orders at once, an independent code path) on a random polynomial input.
* The determinant sign and ``log |det|`` from the SuperLU factors against
  ``numpy.linalg.slogdet`` of the dense bordered matrix.
* Branches and diagrams: dense and sparse engine on the 1-D Bratu problem (n = 10, 50)
  and the beam (N = 40, explore: the pitchfork and both post-buckled branches): the same
  folds and bifurcation points to 1e-10 and the same branch structure.
* The 1-D Bratu problem at n = 10,000 through its fold on the sparse engine, the fold
  against Newton's method on the extended system ``[R; J v; l^T v - 1]`` solved here
  with ``scipy.sparse.linalg.spsolve`` (about 5 s).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from flexkin.continuation import Problem, continue_branch, explore, solve
from flexkin.continuation._sparse import lu_sign_logdet
from flexkin.continuation._workspace import STATUS_OK, STATUS_SINGULAR, _Workspace
from flexkin.continuation.anm import initial_tangent
from flexkin.continuation.tape import trace
from flexkin.errors import InputError
from flexkin.models import Beam

RNG = np.random.default_rng(7)


def bratu(n):
    h = 1.0 / (n + 1)

    def res(u, lam):
        return np.diff(np.pad(u, 1), 2) / h ** 2 + lam * np.exp(u)
    return res


def bratu_problem(n, jacobian):
    return Problem(bratu(n), n, jacobian=jacobian)


# --- residuals for the pattern tests: (name, function of x (n_in,), n_in) ------------------

_A = RNG.standard_normal((7, 8))
_A[np.abs(_A) < 0.7] = 0.0
_S = sp.random(9, 10, density=0.3, random_state=3, format="csr")


def _loops(x):
    out = []
    for i in range(len(x) - 1):
        out.append(x[i] * x[i + 1] - np.sin(x[i]) + x[-1])
    return out


def _stencil2d(x):
    N = 4
    u = x[:-1].reshape(N, N)
    p = np.pad(u, 1)
    lap = p[:-2, 1:-1] + p[2:, 1:-1] + p[1:-1, :-2] + p[1:-1, 2:] - 4.0 * u
    return (lap + x[-1] * np.exp(u)).ravel()


def _elementwise(x):
    u, lam = x[:-1], x[-1]
    return [np.sin(u[0]) * np.cos(u[1]), np.tan(u[2]) + np.tanh(u[3]), np.arcsin(0.3 * u[4]),
            np.arccos(0.2 * u[5]), np.arctan(u[0] * u[6]), np.arctan2(u[1], 2.0 + u[2]),
            np.sqrt(2.0 + u[3]) / (3.0 + u[4]), (1.5 + u[5]) ** 2.5, np.expm1(u[6]) * lam,
            np.log1p(0.5 + u[0]), np.abs(u[1] - 3.0), np.hypot(u[2], u[3]), np.cbrt(u[4] - 2.0),
            np.sinh(u[5]) + np.cosh(u[6]), np.log(2.0 + u[0] ** 2) - 1.0 / (1.0 + u[1] ** 2),
            u[2] - u[2] + lam * 0.0]


RESIDUALS = [
    ("loops", _loops, 8),
    ("diff_pad", lambda x: np.diff(np.pad(x[:-1], 1), 2) + x[-1] * np.exp(x[:-1]), 9),
    ("dense_matvec", lambda x: _A @ x + np.sin(x[:7]), 8),
    ("scipy_sparse_matvec", lambda x: x @ _S.T - x[-1] * x[:9] ** 3, 10),
    ("stencil_2d", _stencil2d, 17),
    ("elementwise", _elementwise, 8),
    ("sums", lambda x: [np.sum(x[:-1] ** 2) - x[-1], np.prod(x[:3]), np.cumsum(x)[-2]], 6),
]


@pytest.mark.parametrize("name,f,n_in", RESIDUALS, ids=[r[0] for r in RESIDUALS])
def test_jac_pattern_and_values_against_dense(name, f, n_in):
    tape = trace(lambda x: f(x), n_in, call=lambda x: f(x))
    indptr, indices = tape.jac_pattern()
    assert indptr.dtype == np.int64 and indices.dtype == np.int64
    assert indptr.shape == (tape.n_out + 1,)
    for i in range(tape.n_out):  # sorted, unique columns per row
        row = indices[indptr[i]:indptr[i + 1]]
        assert np.all(np.diff(row) > 0)
    for _ in range(3):
        x = 0.3 * RNG.standard_normal(n_in) + 0.1
        r, J = tape.jacobian(x)
        rs, data = tape.jacobian_sparse(x)
        Js = sp.csr_array((data, indices, indptr), shape=J.shape).toarray()
        assert np.array_equal(r, rs)
        assert np.array_equal(J, Js)  # the same scalar expressions: equal, not just close
        # structural: every nonzero is in the pattern, and at a generic point every
        # pattern entry except the intentional structural zero (u2 - u2 + lam * 0) is nonzero
        mask = np.zeros(J.shape, dtype=bool)
        mask[np.repeat(np.arange(tape.n_out), np.diff(indptr)), indices] = True
        assert not np.any((J != 0) & ~mask)
        if name != "elementwise":
            assert np.all(J[mask] != 0)


def test_jac_pattern_keeps_structural_zeros_and_is_cached():
    tape = trace(lambda x, y: [x * y, x - x], 2)
    indptr, indices = tape.jac_pattern()
    assert indptr.tolist() == [0, 2, 3] and indices.tolist() == [0, 1, 0]
    _, data = tape.jacobian_sparse(np.array([2.0, 0.0]))
    assert data.tolist() == [0.0, 2.0, 0.0]
    assert tape.jac_pattern()[1] is indices  # computed once


@pytest.mark.parametrize("name,f,n_in", RESIDUALS, ids=[r[0] for r in RESIDUALS])
def test_sweep_against_series(name, f, n_in):
    """The order-by-order sweep gives the Taylor coefficients of ``tape.series``."""
    tape = trace(lambda x: f(x), n_in, call=lambda x: f(x))
    K_ = 6
    C = 0.2 * RNG.standard_normal((K_ + 1, n_in))
    C[0] += 0.1
    ref = tape.series(C)
    sw = tape.sweep(K_)
    r, data = sw.begin(C[0])
    assert np.array_equal(r, tape.values(C[0]))
    assert np.array_equal(data, tape.jacobian_sparse(C[0])[1])
    for k in range(1, K_ + 1):
        w = sw.rhs(k).copy()
        # w is the order-k output with U_k = 0: adding J U_k gives the series coefficient
        Jk = sp.csr_array((data, *tape.jac_pattern()[::-1]), shape=(tape.n_out, n_in))
        np.testing.assert_allclose(w + Jk @ C[k], ref[k], rtol=1e-12, atol=1e-13)
        sw.set_input(k, C[k])


def test_sweep_domain_error_is_typed():
    from flexkin.continuation.errors import TaylorDomainError
    tape = trace(lambda x, y: [np.sqrt(x) + y, y], 2)
    sw = tape.sweep(3)
    with pytest.raises(TaylorDomainError, match="sqrt"):
        sw.begin(np.array([-1.0, 0.0]))
    with pytest.raises(TaylorDomainError):
        tape.jacobian_sparse(np.array([-1.0, 0.0]))


# --- the workspace -----------------------------------------------------------------------

@pytest.mark.parametrize("n", [10, 50])
def test_series_and_determinant_dense_vs_sparse(n):
    pd, ps = bratu_problem(n, "dense"), bratu_problem(n, "sparse")
    wd, ws = _Workspace(pd, 20), _Workspace(ps, 20)
    assert not wd.sparse and ws.sparse
    U = np.append(0.3 * np.sin(np.linspace(0, np.pi, n)), 2.5)
    t = RNG.standard_normal(n + 1)
    t /= np.linalg.norm(t)
    cd, cs = wd.series(U, t), ws.series(U, t)
    assert wd.status == ws.status == STATUS_OK
    for k in range(21):
        np.testing.assert_allclose(cs[k], cd[k], rtol=1e-10, atol=1e-12 * np.abs(cd[k]).max())
    _, J = pd.jacobian_U(U)
    sign, logdet = np.linalg.slogdet(np.vstack([J, t]))
    s2, g2 = ws.sign_logdet()
    assert s2 == int(sign)
    assert abs(g2 - logdet) <= 1e-10 * max(1.0, abs(logdet))
    # the same at another point through a fresh factorisation, and the other sign
    s3, g3 = ws.sign_logdet_at(U, -t)
    assert s3 == -int(sign) and abs(g3 - logdet) <= 1e-10 * max(1.0, abs(logdet))


def test_lu_sign_logdet_random_sparse_matrices():
    for seed in range(6):
        A = sp.random(40, 40, density=0.1, random_state=seed) + sp.eye(40) * (seed - 2.5)
        A = sp.csc_matrix(A)
        lu = spla.splu(A)
        s, g = lu_sign_logdet(lu)
        s_ref, g_ref = np.linalg.slogdet(A.toarray())
        assert s == int(s_ref) and abs(g - g_ref) < 1e-10 * max(1.0, abs(g_ref))


def test_singular_bordered_matrix_gives_singular_status():
    # R = [u0^2 - lam, u1]: at U = 0 the bordered matrix with t = e_u0 is singular
    p = Problem(lambda u, lam: [u[0] ** 2 - lam, u[1]], 2, jacobian="sparse")
    d = Problem(lambda u, lam: [u[0] ** 2 - lam, u[1]], 2, jacobian="dense")
    U = np.zeros(3)
    t = np.array([0.0, 0.0, 1.0])
    for q in (p, d):
        ws = _Workspace(q, 10)
        assert ws.series(U, t) is None
        assert ws.status == STATUS_SINGULAR
        st, its, res, step = ws.correct(U + np.array([0.0, 0.1, 0.0]), t, 1e-12, 5)
        assert st == STATUS_SINGULAR


def test_correct_dense_vs_sparse():
    n = 30
    pd, ps = bratu_problem(n, "dense"), bratu_problem(n, "sparse")
    U0 = np.append(np.zeros(n), 1.0)
    U0[:n] = solve(pd, 1.0, np.zeros(n))
    t = initial_tangent(pd, U0)
    ts = initial_tangent(ps, U0)
    np.testing.assert_allclose(ts, t, atol=1e-12)
    Ud, Us = U0 + 0.01 * t, U0 + 0.01 * t
    Ud[:n] += 1e-3
    Us[:n] += 1e-3
    rd = _Workspace(pd, 2).correct(Ud, t, 1e-13, 10)
    rs = _Workspace(ps, 2).correct(Us, t, 1e-13, 10)
    assert rd[0] == rs[0] == STATUS_OK and rd[1] == rs[1]
    np.testing.assert_allclose(Us, Ud, atol=1e-12)
    np.testing.assert_allclose(solve(ps, 1.0, np.zeros(n)), U0[:n], atol=1e-13)


# --- the API -------------------------------------------------------------------------

def test_problem_jacobian_option():
    with pytest.raises(InputError, match="`jacobian` must be one of"):
        Problem(bratu(5), 5, jacobian="banded")
    assert not bratu_problem(199, "auto").sparse          # below the size of the rule
    assert bratu_problem(200, "auto").sparse              # tridiagonal + a dense column
    assert bratu_problem(5, "sparse").sparse
    assert not bratu_problem(300, "dense").sparse
    A = RNG.standard_normal((250, 250))                   # a dense Jacobian stays dense
    assert not Problem(lambda u, lam: A @ u + lam, 250).sparse
    from flexkin.models import ThreeUS, vertical
    assert not ThreeUS(R=10.0, alpha=math.pi / 2).problem(vertical()).sparse


def test_problem_jacobian_sparse_matches_dense():
    n = 12
    p = bratu_problem(n, "auto")
    u = np.linspace(0.1, 0.4, n)
    Js = p.jacobian_sparse(u, 1.5)
    assert sp.issparse(Js) and Js.shape == (n, n + 1)
    assert np.array_equal(Js.toarray(), p.jacobian(u, 1.5))
    assert Js.nnz == 3 * n - 2 + n


# --- branches and diagrams ------------------------------------------------------------

@pytest.mark.parametrize("n", [10, 50])
def test_bratu_branch_dense_vs_sparse(n):
    kw = dict(lam_range=(0.5, 4.0), max_steps=300)
    bd = continue_branch(bratu_problem(n, "dense"), np.zeros(n), 0.5, **kw)
    bs = continue_branch(bratu_problem(n, "sparse"), np.zeros(n), 0.5, **kw)
    assert bd.termination == bs.termination
    assert len(bd.folds) == len(bs.folds) == 1
    assert abs(bd.folds[0].lam - bs.folds[0].lam) <= 1e-10
    np.testing.assert_allclose(bs.folds[0].U, bd.folds[0].U, atol=1e-8)
    assert len(bd.bifurcations) == len(bs.bifurcations) == 0
    np.testing.assert_allclose(bs.segments[-1].end, bd.segments[-1].end, atol=1e-8)


def test_beam_explore_dense_vs_sparse():
    """The pitchfork of the beam and both post-buckled branches, on both engines."""
    N = 40
    p = Beam(N=N).problem()
    dgs = [explore(p.with_jacobian(mode), np.zeros(N), 0.0, lam_range=(0.0, 4.0))
           for mode in ("dense", "sparse")]
    pts = [[q for q in dg.points if "bifurcation" in q.kind] for dg in dgs]
    assert len(pts[0]) == len(pts[1]) == 1
    assert pts[0][0].kind == pts[1][0].kind == "simple bifurcation"
    assert abs(pts[0][0].U[-1] - pts[1][0].U[-1]) <= 1e-10
    assert len(dgs[0].branches) == len(dgs[1].branches) == 4

    def ends(dg):
        return sorted((round(float(b.branch.segments[-1].end[-1]), 8),
                       round(float(b.branch.segments[-1].end[-2]), 6)) for b in dg.branches)
    assert ends(dgs[0]) == ends(dgs[1])


def test_branch_starting_on_a_singular_point_stops_singular_on_both_engines():
    """A pitchfork at the origin: the first bordered matrix is singular on both engines."""
    from flexkin.continuation import ANMContinuer, ANMOptions
    from flexkin.continuation.branch import Termination

    def f(u, lam):
        return [u[0] * lam - u[0] ** 3, u[1]]
    out = []
    for mode in ("dense", "sparse"):
        cont = ANMContinuer(Problem(f, 2, jacobian=mode), [0.0, 0.0], 0.0,
                            options=ANMOptions(max_steps=5), tangent=[0.0, 0.0, 1.0])
        cont.run()
        out.append((cont.state.termination, cont.state.message.split(" (rcond")[0]))
    assert out[0] == out[1] and out[0][0] is Termination.SINGULAR


# --- the sparse point analysis --------------------------------------------------------

def test_sparse_analysis_at_the_beam_buckling_point():
    """At (theta = 0, P_cr) (P_cr from the generalised eigenproblem S v = P l v, scipy's
    eigh here) the kernel of [R_u R_P] is spanned by e_P and the buckling mode: the sparse
    analysis (N >= 200) against the dense SVD, and against that mode."""
    import scipy.linalg
    from flexkin.continuation.bifurcation import analyze_point, jacobian_scale
    N = 240
    l = 1.0 / N
    k = np.full(N, 1.0 / l)
    k[0] = 2.0 / l
    D = np.eye(N) - np.eye(N, k=-1)
    w, V = scipy.linalg.eigh(D.T @ np.diag(k) @ D, subset_by_index=[0, 0])
    P_cr = float(w[0]) / l
    p = Beam(N).problem()
    assert p.sparse
    U = np.append(np.zeros(N), P_cr)
    scale = jacobian_scale(p, U)
    assert abs(scale / jacobian_scale(p.with_jacobian("dense"), U) - 1) < 1e-2
    a = analyze_point(p, U, scale=scale)
    d = analyze_point(p.with_jacobian("dense"), U, scale=scale)
    assert a.kind == d.kind == "simple bifurcation" and a.rank == d.rank == N - 1
    assert a.ru_singular and d.ru_singular
    for A, B in ((a.kernel, d.kernel), (a.left_kernel, d.left_kernel)):
        assert np.abs(A @ A.T - B @ B.T).max() < 1e-8
    mode = np.append(V[:, 0], 0.0)
    mode /= np.linalg.norm(mode)
    assert np.linalg.norm(a.kernel.T @ mode) > 1 - 1e-10  # the mode is in the kernel
    assert abs(a.singular_values[-1]) < 1e-10 * scale
    np.testing.assert_allclose(a.singular_values[1:-1], d.singular_values[-6:-1], rtol=1e-6)


def test_sparse_analysis_at_a_bratu_fold():
    from flexkin.continuation.bifurcation import analyze_point, jacobian_scale
    n = 300
    p = Problem(lambda u, lam: np.diff(np.pad(u, 1), 2) + lam * np.exp(u) / (n + 1) ** 2, n)
    assert p.sparse
    b = continue_branch(p, np.zeros(n), 0.0, lam_range=(0.0, 4.0), box=(np.full(n, -1.0),
                        np.full(n, 2.0)), max_steps=40)
    (fold,) = b.folds
    a = analyze_point(p, fold.U, scale=jacobian_scale(p, fold.U))
    d = analyze_point(p.with_jacobian("dense"), fold.U, scale=jacobian_scale(p, fold.U))
    assert a.kind == d.kind == "fold" and a.rank == d.rank == n
    assert abs(abs(float(a.kernel[:, 0] @ d.kernel[:, 0])) - 1) < 1e-10


# --- the 1-D Bratu problem at n = 10,000 ---------------------------------------------------

def _bratu_fold_extended(n):
    """The fold of the h^2-scaled 1-D Bratu problem by Newton on the extended system
    ``[R(u, lam); R_u v; l^T v - 1]`` (derivatives written out by hand, sparse solves),
    from the continuum's fold (theta = 4.798714560, u = -2 log(cosh((x - 1/2) theta / 2) /
    cosh(theta / 4))) as the start: independent of the continuation engine."""
    h = 1.0 / (n + 1)
    x = h * np.arange(1, n + 1)
    th = 4.798714560
    u = -2.0 * np.log(np.cosh((x - 0.5) * th / 2) / np.cosh(th / 4))
    v = np.sin(np.pi * x)
    lam = 3.5138
    l = np.full(n, 1.0 / n)
    v /= l @ v
    D2 = sp.diags([np.ones(n - 1), -2.0 * np.ones(n), np.ones(n - 1)], [-1, 0, 1], format="csr")
    for _ in range(30):
        e = np.exp(u)
        R = D2 @ u + h * h * lam * e
        Ru = D2 + sp.diags(h * h * lam * e)
        F = np.concatenate([R, Ru @ v, [l @ v - 1.0]])
        if np.max(np.abs(F)) < 1e-13:
            break
        Jx = sp.bmat([[Ru, None, sp.csr_matrix((h * h * e)[:, None])],
                      [sp.diags(h * h * lam * e * v), Ru, sp.csr_matrix((h * h * e * v)[:, None])],
                      [None, sp.csr_matrix(l[None, :]), None]], format="csc")
        d = spla.spsolve(Jx, -F)
        u, v, lam = u + d[:n], v + d[n:2 * n], lam + d[-1]
    assert np.max(np.abs(F)) < 1e-12
    return lam, u


def test_bratu_10000_through_its_fold_on_the_sparse_engine():
    n = 10000
    h = 1.0 / (n + 1)
    p = Problem(lambda u, lam: np.diff(np.pad(u, 1), 2) + (h * h) * lam * np.exp(u), n)
    assert p.sparse
    b = continue_branch(p, np.zeros(n), 0.0, lam_range=(0.0, 4.0),
                        box=(np.full(n, -1.0), np.full(n, 2.0)), max_steps=60)
    (fold,) = b.folds
    lam_x, u_x = _bratu_fold_extended(n)
    assert abs(fold.lam - lam_x) < 1e-10
    assert np.max(np.abs(fold.U[:n] - u_x)) < 1e-6
    # and the continuum's fold 3.513830719125161 within 10 h^2 (the scheme is second order)
    assert abs(lam_x - 3.513830719125161) < 10 * h * h


class _ProtocolTape:
    """A tape exposing only the protocol of the sparse engine (continuation._sparse):
    the engine must run on it (as on the array-level tape)."""

    def __init__(self, tape):
        self._t = tape
        self.n_in, self.n_out = tape.n_in, tape.n_out

    def jac_pattern(self):
        return self._t.jac_pattern()

    def values(self, x):
        return self._t.values(x)

    def jacobian_sparse(self, x):
        return self._t.jacobian_sparse(x)

    def series(self, coeffs):
        return self._t.series(coeffs)

    def sweep(self, K):
        return self._t.sweep(K)


def test_sparse_engine_uses_only_the_tape_protocol():
    n = 30
    ref = bratu_problem(n, "dense")
    p = Problem(bratu(n), n, jacobian="sparse", _tape=_ProtocolTape(ref.tape))
    kw = dict(lam_range=(0.5, 4.0), max_steps=300)
    bd = continue_branch(ref, np.zeros(n), 0.5, **kw)
    bp = continue_branch(p, np.zeros(n), 0.5, **kw)
    assert bd.termination == bp.termination
    assert abs(bd.folds[0].lam - bp.folds[0].lam) <= 1e-10


def test_with_jacobian_and_sweep_validate():
    p = bratu_problem(20, "auto")
    with pytest.raises(InputError, match="`jacobian` must be one of"):
        p.with_jacobian("fast")
    q = p.with_jacobian("sparse")
    assert q.sparse and not p.sparse and q.tape is p.tape
    with pytest.raises(InputError, match="`order` must be an integer >= 1"):
        p.tape.sweep(0)
