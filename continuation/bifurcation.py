"""Bifurcation points: detection signals, location, classification, branch switching.

Two independent signals flag a bifurcation on a branch:

* the series themselves (power-series analysis, as in MANLAB): near a simple
  bifurcation the last Taylor coefficients line up along one direction and
  grow geometrically, ``U_k ~ u_b / a_b^k``; the ratio of successive
  coefficients gives the distance ``a_b`` to the point (:func:`series_indicator`);
* the sign of the determinant of the bordered Jacobian ``[J; t^T]``, which
  changes at a bifurcation crossed by the branch and not at a fold
  (:func:`bordered_det_sign`).

A flagged point is located by bisection/secant on the determinant at points
corrected onto ``R = 0`` (:func:`locate_bifurcation`), classified by the rank of
``J = [R_u R_lam]`` (:func:`analyze_point`: kernel dimension 2 is a simple
bifurcation, more a multiple one), and the tangents of every branch through it
are the real solution rays of the algebraic bifurcation equations
``psi_j^T R''[t, t] = 0``, ``t`` in the kernel of ``J`` (:func:`bifurcation_tangents`),
with ``R''`` from the Taylor arithmetic.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from . import _kernels as K
from ._workspace import STATUS_OK
from .errors import SingularJacobianError, TaylorDomainError
from .problem import Problem


# --- compiled helpers ---------------------------------------------------------------
#
# The monitoring of every ANM step (determinant sign) and the location of a flagged
# point (bisection and golden section on the step polynomial) used to be numpy calls on
# arrays of a few entries, dominated by call overhead; they are compiled here, a whole
# bisection or golden search in one call, reusing the compiled Jacobian sweep and LU of
# ``_kernels``. Every probe goes through one compiled entry point, :func:`_probe_kernel`
# (numba compiles each cached entry point with everything it calls: one entry point
# instead of four saves about 0.6 s of a cold-cache first run).

# status codes of the probe kernels (besides a node index >= 0: a domain error there)
_OK = STATUS_OK  # (-1: the success status of every kernel)
_NOT_FINITE_POINT = -5
_NOT_FINITE_JACOBIAN = -6
# what :func:`_probe_kernel` does
_AT_POINT = 0     # det [J(U); t^T] at a given point U with border t
_ON_SEGMENT = 1   # det [J(U(a)); U'(a)^T] at a point a of a segment polynomial
_BISECT = 2       # bisection on the sign of the latter in [lo, hi]
_GOLDEN = 3       # golden-section minimum of its log-modulus on [0, hi]


@njit(cache=True)
def _lu_sign_logdet(LU, piv):
    """Sign of ``det`` and ``sum log(|u_ii| + 1e-300)`` from in-place LU factors."""
    m = LU.shape[0]
    sign = 1
    zero = False
    s = 0.0
    for i in range(m):
        d = LU[i, i]
        if d == 0.0:
            zero = True
        elif d < 0.0:
            sign = -sign
        if piv[i] != i:
            sign = -sign
        s += math.log(abs(d) + 1e-300)
    return (0 if zero else sign), s


@njit
def _seg_bdet(T, G, ops, ia, ib, ic, pc, out, coeffs, a, poly, U, t, r, J, A, piv):
    """``(status, sign, log|det|)`` of the bordered matrix ``[J(U); t^T]``; with
    ``poly``, ``U = U(a)`` and ``t = U'(a)`` of the segment polynomial ``coeffs``
    first (Horner's rule, as :meth:`Segment.__call__` and :meth:`Segment.derivative`),
    else ``U`` and ``t`` as given."""
    m = U.shape[0]
    n = m - 1
    if poly:
        K_ = coeffs.shape[0] - 1
        for j in range(m):
            U[j] = 0.0
            t[j] = 0.0
        for k in range(K_, -1, -1):
            for j in range(m):
                U[j] = U[j] * a + coeffs[k, j]
        for k in range(K_, 0, -1):
            for j in range(m):
                t[j] = t[j] * a + k * coeffs[k, j]
    for j in range(m):
        if not math.isfinite(U[j]):
            return _NOT_FINITE_POINT, 0, math.nan
    f = K.eval_jacobian(T, G, ops, ia, ib, ic, pc, m, out, U, r, J)
    if f >= 0:
        return f, 0, math.nan
    for i in range(n):
        for j in range(m):
            v = J[i, j]
            if not math.isfinite(v):
                return _NOT_FINITE_JACOBIAN, 0, math.nan
            A[i, j] = v
    for j in range(m):
        A[n, j] = t[j]
    if K.lu_factor(A, piv) == 0.0:
        return _OK, 0, -math.inf
    sign, s = _lu_sign_logdet(A, piv)
    return _OK, sign, s


@njit(cache=True)
def _probe_kernel(mode, T, G, ops, ia, ib, ic, pc, out, coeffs, P, lo, hi, s_lo, xtol):
    """The determinant probes, by ``mode``; returns ``(status, sign, value, a)``.

    * ``_AT_POINT``: sign and ``log|det [J(U); t^T]|`` at ``U = P[0]``, ``t = P[1]``;
    * ``_ON_SEGMENT``: the same at ``U(lo)``, ``U'(lo)`` of the polynomial ``coeffs``;
    * ``_BISECT``: bisection on that sign in ``[lo, hi]`` (``s_lo`` the sign at ``lo``)
      until the bracket is at most ``xtol`` or the sign vanishes at a midpoint;
      ``a`` is the midpoint of the last bracket (or that point);
    * ``_GOLDEN``: minimum over ``[0, hi]`` of the log-modulus relative to ``a = 0``:
      9-point grid, then golden section on the bracket of the grid minimum to a
      relative ``xtol``, stopped when a value is ``-inf`` (an exactly singular
      point); ``value`` the least value seen.

    On a status other than ``_OK`` (a domain error at node ``status >= 0``, a
    point or Jacobian not finite) ``a`` is where it happened.
    """
    m = coeffs.shape[1]
    U = np.empty(m)
    t = np.empty(m)
    r = np.empty(m - 1)
    J = np.empty((m - 1, m))
    A = np.empty((m, m))
    piv = np.empty(m, dtype=np.int64)
    # a run-time bool, never a literal: numba would compile _seg_bdet once per literal value
    poly = mode != _AT_POINT
    if mode == _AT_POINT:
        for j in range(m):
            U[j] = P[0, j]
            t[j] = P[1, j]
        st, sg, g = _seg_bdet(T, G, ops, ia, ib, ic, pc, out, coeffs, 0.0, poly, U, t, r, J, A, piv)
        return st, sg, g, 0.0
    if mode == _ON_SEGMENT:
        st, sg, g = _seg_bdet(T, G, ops, ia, ib, ic, pc, out, coeffs, lo, poly, U, t, r, J, A, piv)
        return st, sg, g, lo
    if mode == _BISECT:
        for _ in range(200):
            if hi - lo <= xtol:
                break
            mid = 0.5 * (lo + hi)
            st, sm, _g = _seg_bdet(T, G, ops, ia, ib, ic, pc, out, coeffs, mid, poly, U, t, r, J, A, piv)
            if st != _OK:
                return st, 0, math.nan, mid
            if sm == 0:
                return _OK, 0, math.nan, mid
            if sm == s_lo:
                lo = mid
            else:
                hi = mid
        return _OK, 0, math.nan, 0.5 * (lo + hi)
    # _GOLDEN: f(a) = log|det| at a - log|det| at 0 (-inf where exactly singular)
    st, sg, ref = _seg_bdet(T, G, ops, ia, ib, ic, pc, out, coeffs, 0.0, poly, U, t, r, J, A, piv)
    if st != _OK:
        return st, 0, math.nan, 0.0
    if sg == 0:
        ref = -math.inf
    a_max = hi
    step = a_max / 8.0
    vals = np.empty(9)
    j = 0
    for q in range(9):
        x = a_max if q == 8 else q * step  # (as np.linspace(0, a_max, 9))
        st, sg, g = _seg_bdet(T, G, ops, ia, ib, ic, pc, out, coeffs, x, poly, U, t, r, J, A, piv)
        if st != _OK:
            return st, 0, math.nan, x
        vals[q] = -math.inf if sg == 0 else g - ref
        if vals[q] < vals[j]:
            j = q
    lo = max(j - 1, 0) * step
    hi = a_max if j + 1 >= 8 else (j + 1) * step
    gr = (math.sqrt(5.0) - 1.0) / 2.0
    x1 = hi - gr * (hi - lo)
    x2 = lo + gr * (hi - lo)
    st, sg, g = _seg_bdet(T, G, ops, ia, ib, ic, pc, out, coeffs, x1, poly, U, t, r, J, A, piv)
    if st != _OK:
        return st, 0, math.nan, x1
    f1 = -math.inf if sg == 0 else g - ref
    st, sg, g = _seg_bdet(T, G, ops, ia, ib, ic, pc, out, coeffs, x2, poly, U, t, r, J, A, piv)
    if st != _OK:
        return st, 0, math.nan, x2
    f2 = -math.inf if sg == 0 else g - ref
    while hi - lo > xtol * max(1.0, hi):
        if f1 < f2:
            hi = x2
            x2 = x1
            f2 = f1
            x1 = hi - gr * (hi - lo)
            st, sg, g = _seg_bdet(T, G, ops, ia, ib, ic, pc, out, coeffs, x1, poly, U, t, r, J, A, piv)
            if st != _OK:
                return st, 0, math.nan, x1
            f1 = -math.inf if sg == 0 else g - ref
        else:
            lo = x1
            x1 = x2
            f1 = f2
            x2 = lo + gr * (hi - lo)
            st, sg, g = _seg_bdet(T, G, ops, ia, ib, ic, pc, out, coeffs, x2, poly, U, t, r, J, A, piv)
            if st != _OK:
                return st, 0, math.nan, x2
            f2 = -math.inf if sg == 0 else g - ref
        if min(f1, f2) == -math.inf:
            break
    a = x1 if f1 < f2 else x2
    return _OK, 0, min(f1, min(f2, vals[j])), a


@njit
def _crossing_det(T, G, ops, ia, ib, ic, pc, out, coeffs, psi, c, x, U, r, J, A, piv):
    """``(status, det)`` of ``[[R_u, psi], [c^T, 0]]`` at the point ``a = x`` of the
    extended segment polynomial ``coeffs`` (``u`` its first ``n`` columns, ``lam`` the
    last; ``R_u`` from the original tape with inputs ``(u, lam)``)."""
    mx = coeffs.shape[1]
    n = psi.shape[0]
    m = n + 1
    K_ = coeffs.shape[0] - 1
    for j in range(m):
        U[j] = 0.0
    for k in range(K_, -1, -1):  # Horner's rule, as Segment.__call__
        for j in range(n):
            U[j] = U[j] * x + coeffs[k, j]
        U[n] = U[n] * x + coeffs[k, mx - 1]
    for j in range(m):
        if not math.isfinite(U[j]):
            return _NOT_FINITE_POINT, math.nan
    f = K.eval_jacobian(T, G, ops, ia, ib, ic, pc, m, out, U, r, J)
    if f >= 0:
        return f, math.nan
    for i in range(n):
        for j in range(n):
            v = J[i, j]
            if not math.isfinite(v):
                return _NOT_FINITE_JACOBIAN, math.nan
            A[i, j] = v
        A[i, n] = psi[i]
        A[n, i] = c[i]
    A[n, n] = 0.0
    if K.lu_factor(A, piv) == 0.0:
        return _OK, 0.0
    sg, ld = _lu_sign_logdet(A, piv)
    return _OK, sg * math.exp(min(max(ld, -700.0), 700.0))  # (finite, nonzero)


@njit(cache=True)
def _crossing_kernel(T, G, ops, ia, ib, ic, pc, out, coeffs, psi, c, a_max, per_segment, g0,
                     xtol, roots, ends):
    """Sign changes of ``det [[R_u, psi], [c^T, 0]]`` along one segment of a curve of
    singular points, each located in its bracket, in one call.

    ``coeffs`` is the segment polynomial in the extended unknowns ``(u, v, mu, lam)``
    (``u`` its first ``n`` columns, ``lam`` the last); ``R_u`` is the Jacobian of the
    original tape (``n + 1`` inputs ``(u, lam)``) without its ``lam`` column. The
    determinant is sampled at ``a = q a_max / per_segment``, ``q = 0 .. per_segment``;
    every bracket with a sign change (nonzero at its left end) is narrowed by the
    Illinois variant of regula falsi (a bisection every third step), keeping the sign
    change bracketed, until it is at most ``xtol max(1, |g0 + hi|)`` (``g0`` the global
    arc-length of the segment's start), the determinant vanishes at a point, or no
    point strictly inside it is left. The located points are written to ``roots``;
    ``ends`` receives the signs at ``a = 0`` and ``a = a_max``.

    Returns ``(status, count, a)``: ``status`` ``_OK`` or a domain error at node
    ``status >= 0`` (or a point / Jacobian not finite) at ``a``; ``count`` roots.
    """
    n = psi.shape[0]
    m = n + 1
    U = np.empty(m)
    r = np.empty(n)
    J = np.empty((n, m))
    A = np.empty((m, m))
    piv = np.empty(m, dtype=np.int64)
    vals = np.empty(per_segment + 1)
    locs = np.empty(per_segment + 1)
    step = a_max / per_segment
    for q in range(per_segment + 1):
        x = a_max if q == per_segment else q * step
        locs[q] = x
        st, d = _crossing_det(T, G, ops, ia, ib, ic, pc, out, coeffs, psi, c, x, U, r, J, A, piv)
        if st != _OK:
            return st, 0, x
        vals[q] = d
    count = 0
    for q in range(per_segment):
        f_lo = vals[q]
        f_hi = vals[q + 1]
        if f_lo == 0.0 or (f_lo > 0.0) == (f_hi > 0.0) or f_hi == 0.0:
            continue
        lo = locs[q]
        hi = locs[q + 1]
        side = 0
        root = 0.5 * (lo + hi)
        for it in range(300):
            if hi - lo <= xtol * max(1.0, abs(g0 + hi)):
                root = 0.5 * (lo + hi)
                break
            if it % 3 == 2:
                x = 0.5 * (lo + hi)
            else:
                x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
                if not (lo < x < hi):
                    x = 0.5 * (lo + hi)
            if not (lo < x < hi):  # no float left strictly inside
                root = x
                break
            st, fm = _crossing_det(T, G, ops, ia, ib, ic, pc, out, coeffs, psi, c, x, U, r, J,
                                   A, piv)
            if st != _OK:
                return st, count, x
            if fm == 0.0:
                root = x
                break
            if (fm > 0.0) == (f_lo > 0.0):
                lo = x
                f_lo = fm
                if side == -1:
                    f_hi *= 0.5
                side = -1
            else:
                hi = x
                f_hi = fm
                if side == 1:
                    f_lo *= 0.5
                side = 1
        roots[count] = root
        count += 1
    ends[0] = 0 if vals[0] == 0.0 else (1 if vals[0] > 0.0 else -1)
    ends[1] = 0 if vals[per_segment] == 0.0 else (1 if vals[per_segment] > 0.0 else -1)
    return _OK, count, 0.0


def crossing_test_roots(problem, seg, psi, c, per_segment: int, g0: float, xtol: float):
    """Where ``det [[R_u, psi], [c^T, 0]]`` changes sign on the segment ``seg`` of a curve
    of singular points of ``problem`` (see :func:`_crossing_kernel`).

    Returns
    -------
    roots : (k,) ndarray
        Local arc-lengths of the located sign changes, in increasing order.
    ends : (2,) ndarray of int
        Signs at the segment's start and end.
    None is returned when the problem's Jacobian is not that of its tape.
    """
    args = _probe_args(problem)
    if args is None:
        return None
    roots = np.empty(per_segment)
    ends = np.zeros(2, dtype=np.int64)
    st, count, a = _crossing_kernel(*args, np.ascontiguousarray(seg.coeffs, dtype=float),
                                    np.ascontiguousarray(psi, dtype=float),
                                    np.ascontiguousarray(c, dtype=float), float(seg.a_max),
                                    int(per_segment), float(g0), float(xtol), roots, ends)
    if st != _OK:
        raise _probe_error(problem, st)
    return roots[:count].copy(), ends


def bordered_det_sign(LU: np.ndarray, piv: np.ndarray) -> int:
    """Sign of the determinant from in-place LU factors with row pivots ``piv``
    (as left by :func:`continuation._kernels.lu_factor`); 0 if a pivot vanishes."""
    return int(_lu_sign_logdet(LU, piv)[0])


def bordered_det_sign_logdet(LU: np.ndarray, piv: np.ndarray) -> tuple[int, float]:
    """Sign of the determinant and ``sum_i log(|LU[i, i]| + 1e-300)`` in one call.

    The pair the ANM step monitor computes from the step's own factors (the sign
    for :func:`bordered_det_sign`, the log-modulus for the even-crossing test),
    without rebuilding the diagonal in numpy.
    """
    sign, logdet = _lu_sign_logdet(LU, piv)
    return int(sign), float(logdet)


@njit(cache=True)
def _series_indicator_kernel(coeffs, align_tol, ratio_tol):
    """``(geometric, a_b, |U_K|)`` of :func:`series_indicator` in one compiled call."""
    K_ = coeffs.shape[0] - 1
    m = coeffs.shape[1]
    gram = np.zeros((4, 4))
    for p in range(4):
        for q in range(p, 4):
            s = 0.0
            for j in range(m):
                s += coeffs[K_ - 3 + p, j] * coeffs[K_ - 3 + q, j]
            gram[p, q] = s
    norms = np.empty(4)
    for q in range(4):
        norms[q] = math.sqrt(gram[q, q])
        if norms[q] == 0.0:
            return False, math.nan, 0.0
    aligned = True
    sg0 = 0.0
    rmin = math.inf
    rmax = -math.inf
    for q in range(3):
        c = gram[q, q + 1] / (norms[q] * norms[q + 1])
        sg = math.copysign(1.0, c) if c != 0.0 else 0.0
        if q == 0:
            sg0 = sg
        if not abs(c) > 1.0 - align_tol or sg != sg0:
            aligned = False
        r = norms[q] / norms[q + 1]
        rmin = min(rmin, r)
        rmax = max(rmax, r)
        if q == 2:
            a_b = r * sg
    steady = rmax <= (1.0 + ratio_tol) * rmin
    return aligned and steady, a_b, norms[3]


def series_indicator(coeffs: np.ndarray, *, align_tol: float = 1e-3, ratio_tol: float = 2e-2):
    """Geometric-progression analysis of the last Taylor coefficients.

    Returns
    -------
    (bool, float, np.ndarray)
        Whether the last four coefficients ``U_{K-3} .. U_K`` are aligned and
        decay geometrically; the signed distance ``a_b`` to the singular point
        they point at (``U_{k+1} ~ U_k / a_b``); the unit direction ``u_b``.
    """
    coeffs = np.ascontiguousarray(coeffs, dtype=float)
    K_ = coeffs.shape[0] - 1
    if K_ < 5:
        return False, math.nan, np.zeros(coeffs.shape[1])
    # (compiled: this runs at every step)
    geo, a_b, norm_k = _series_indicator_kernel(coeffs, float(align_tol), float(ratio_tol))
    if norm_k == 0.0:
        return False, math.nan, np.zeros(coeffs.shape[1])
    return bool(geo), float(a_b), coeffs[K_] / norm_k


def clean_series(coeffs: np.ndarray, a_b: float) -> np.ndarray:
    """Remove the geometric part ``U_K a_b^(K-k)`` that a nearby singular point at
    distance ``a_b`` puts into the Taylor coefficients (orders 1..K).

    What is left is the series of the smooth branch, valid past the point: the
    power-series analysis used to step over (and locate) bifurcations.
    """
    K_ = coeffs.shape[0] - 1
    k = np.arange(K_ + 1)
    out = coeffs - np.outer(a_b ** (K_ - k).astype(float), coeffs[K_])
    out[0] = coeffs[0]
    return out


@dataclass(frozen=True)
class PointAnalysis:
    """Rank analysis of ``J = [R_u R_lam]`` at a point.

    Attributes
    ----------
    U : (n+1,) ndarray
    singular_values : (n,) ndarray
        Of ``J``, decreasing.
    rank : int
    kernel : (n+1, d) ndarray
        Orthonormal basis of the right kernel of ``J`` (``d = n + 1 - rank``).
    left_kernel : (n, d - 1) ndarray
        Orthonormal basis of the left kernel of ``J``.
    ru_singular : bool
        Whether ``R_u`` alone is singular (a fold when ``d = 1``).
    """

    U: np.ndarray
    singular_values: np.ndarray
    rank: int
    kernel: np.ndarray
    left_kernel: np.ndarray
    ru_singular: bool

    @property
    def kernel_dim(self) -> int:
        return int(self.kernel.shape[1])

    @property
    def kind(self) -> str:
        d = self.kernel_dim
        if d <= 1:
            return "fold" if self.ru_singular else "regular"
        return "simple bifurcation" if d == 2 else "multiple bifurcation"


def analyze_point(problem, U, rtol: float = 1e-7, scale: float | None = None) -> PointAnalysis:
    """Singular values, rank and kernels of ``J`` at ``U``.

    A singular value counts as zero below ``rtol * scale``; ``scale`` defaults to
    the largest singular value of ``J`` at ``U`` (pass the norm of ``J`` at a
    nearby regular point when ``J`` may vanish entirely, e.g. a scalar problem).

    On a sparse problem (``problem.sparse``) with ``n >= SPARSE_ANALYSIS_MIN_N``
    (200) the analysis is sparse (:func:`_analyze_sparse`): ``singular_values``
    then holds the largest singular value (a power-iteration estimate) followed by
    the :data:`SPARSE_ANALYSIS_K` smallest, decreasing; the rank, kernels and
    ``ru_singular`` have the dense meaning. Below that size the dense SVD is used.
    """
    U = np.asarray(U, dtype=float)
    if getattr(problem, "sparse", False) and problem.n >= SPARSE_ANALYSIS_MIN_N:
        return _analyze_sparse(problem, U, rtol, scale)
    _, J = problem.jacobian_U(U)
    n = problem.n
    W, s, Vt = np.linalg.svd(J, full_matrices=True)
    top = s[0] if s.size else 0.0
    scale = max(top, scale or 0.0) or 1.0
    rank = int(np.count_nonzero(s > rtol * scale))
    kernel = Vt[rank:].T.copy()
    left = W[:, rank:].copy()
    su = np.linalg.svd(J[:, :n], compute_uv=False)
    ru_sing = bool(su[-1] <= rtol * scale)
    return PointAnalysis(U.copy(), s, rank, kernel, left, ru_sing)


#: ``analyze_point`` on a sparse problem uses the dense SVD below this many unknowns
#: (exact, and cheap there), the sparse eigen-analysis from it on.
SPARSE_ANALYSIS_MIN_N = 200
#: Smallest singular values of ``J`` computed by the sparse analysis.
SPARSE_ANALYSIS_K = 6
#: Power iterations of the estimate of ``||R_u^-1||_2`` (the smallest singular value
#: of ``R_u`` in the sparse analysis; a threshold test, not a value reported).
POWER_ITERATIONS = 60


def _sparse_J(problem, U):
    from ._sparse import bordered_pattern
    _, data = problem.tape.jacobian_sparse(np.ascontiguousarray(U, dtype=float))
    return bordered_pattern(problem).jacobian(data)


def _power_norm(matvec, rmatvec, m, iterations=POWER_ITERATIONS):
    """``||A||_2`` by power iteration on ``A^T A`` (fixed start: deterministic)."""
    x = np.random.default_rng(12345).standard_normal(m)
    x /= np.linalg.norm(x)
    s = 0.0
    for _ in range(iterations):
        y = rmatvec(matvec(x))
        ny = float(np.linalg.norm(y))
        if not ny > 0 or not math.isfinite(ny):
            return 0.0 if ny == 0 else math.nan
        s_new = math.sqrt(ny)
        x = y / ny
        if abs(s_new - s) <= 1e-10 * s_new:
            s = s_new
            break
        s = s_new
    return s


def _sparse_norm2(J) -> float:
    """An estimate of ``||J||_2`` for a sparse ``J``: :data:`POWER_ITERATIONS` power
    iterations on ``J^T J`` from a fixed start (O(nnz) each). A lower bound,
    within 1 % of the norm on the Jacobians measured (the beam and Bratu, whose top
    singular values cluster, so that Lanczos to a tight tolerance needs thousands
    of products): a scale for rank thresholds, with singular values orders of
    magnitude on either side of them."""
    return _power_norm(lambda x: J @ x, lambda y: J.T @ y, J.shape[1])


def jacobian_scale(problem, U) -> float:
    """``||J(U)||_2``: the dense SVD's for a dense problem, a power-iteration
    estimate on the sparse Jacobian (:func:`_sparse_norm2`) for a sparse one."""
    U = np.asarray(U, dtype=float)
    if not getattr(problem, "sparse", False):
        _, J = problem.jacobian_U(U)
        return float(np.linalg.norm(J, 2))
    return _sparse_norm2(_sparse_J(problem, U))


def _analyze_sparse(problem, U, rtol, scale):
    """:func:`analyze_point` for a large sparse problem: the smallest singular values
    of ``J`` and their singular vectors from the symmetric augmented matrix
    ``H = [[0, J], [J^T, 0]]`` (eigenvalues ``+-sigma_i`` and one 0), by shift-invert
    Lanczos (``scipy.sparse.linalg.eigsh``, shift ``-1e-9 scale``: ``H`` itself is
    singular) on a sparse LU; ``R_u`` singular from its sparse LU and the power
    iteration on ``R_u^-T R_u^-1``."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    from ._sparse import factorize
    n = problem.n
    m = n + 1
    J = _sparse_J(problem, U)
    top = _sparse_norm2(J)
    scale = max(top, scale or 0.0) or 1.0
    kk = min(SPARSE_ANALYSIS_K, n)
    H = sp.bmat([[None, J], [J.T, None]], format="csc")
    shift = 1e-9 * scale
    Hs = sp.csc_matrix(H + shift * sp.eye(n + m, format="csc"))
    lu, _ = factorize(Hs)
    if lu is None:
        raise SingularJacobianError("analyze_point", math.nan, 0, 0.0,
                                    reason="the shifted augmented matrix is singular")
    opinv = spla.LinearOperator(Hs.shape, matvec=lu.solve, dtype=float)
    v0 = np.random.default_rng(54321).standard_normal(n + m)
    lam, vec = spla.eigsh(H, k=2 * kk + 1, sigma=-shift, which="LM", OPinv=opinv, v0=v0,
                          tol=1e-12)
    order = np.argsort(np.abs(lam))
    lam, vec = lam[order], vec[:, order]
    small = np.abs(lam) <= rtol * scale
    n_small = int(np.count_nonzero(small))
    d = 1 + max(n_small - 1, 0) // 2          # the kernel of J
    # singular values: sigma_i = |lambda| of the pairs (one of each), the structural 0 dropped
    sv_small = np.sort(np.abs(lam[1:]))[::2][:kk] if lam.size > 1 else np.zeros(0)
    s = np.concatenate([[top], np.sort(sv_small)[::-1]])
    rank = n - (d - 1)
    Y = vec[n:, :n_small] if n_small else vec[n:, :1]
    X = vec[:n, :n_small] if n_small else np.zeros((n, 0))
    uy, sy, _ = np.linalg.svd(Y, full_matrices=False)
    kernel = uy[:, :d].copy()
    if d >= 2:
        ux, _, _ = np.linalg.svd(X, full_matrices=False)
        left = ux[:, :d - 1].copy()
    else:
        left = np.zeros((n, 0))
    Ju = sp.csc_matrix(J[:, :n])
    luu, rc = factorize(Ju)
    if luu is None:
        ru_sing = True
    else:
        inv_norm = _power_norm(luu.solve, lambda y: luu.solve(y, trans="T"), n)
        ru_sing = bool(not inv_norm < math.inf or 1.0 / inv_norm <= rtol * scale)
    return PointAnalysis(np.asarray(U, dtype=float).copy(), s, rank, kernel, left, ru_sing)


def _abe_matrices(problem, U, Phi, Psi):
    """``B[j, k, l] = psi_j^T R''(U)[phi_k, phi_l]``.

    By polarisation, ``R''[v, w] = c2(v + w) - c2(v) - c2(w)`` and
    ``R''[v, v] = 2 c2(v)``, ``c2(d)`` the second Taylor coefficient of
    ``R(U + a d)`` (Taylor arithmetic, exact), with ``c2(phi_k)`` computed once
    per column: ``d (d + 1) / 2`` series evaluations in all.
    """
    d = Phi.shape[1]
    U = np.asarray(U, dtype=float)
    B = np.zeros((Psi.shape[1], d, d))
    if type(problem).second_derivative is not Problem.second_derivative:  # a user override
        for k in range(d):
            for l in range(k, d):
                B[:, k, l] = B[:, l, k] = Psi.T @ problem.second_derivative(U, Phi[:, k], Phi[:, l])
        return B
    zero = np.zeros_like(U)

    def c2(v):
        return problem.series(np.stack([U, v, zero]))[2]

    own = [c2(Phi[:, k]) for k in range(d)]
    for k in range(d):
        B[:, k, k] = Psi.T @ (2.0 * own[k])
        for l in range(k + 1, d):
            B[:, k, l] = B[:, l, k] = Psi.T @ (c2(Phi[:, k] + Phi[:, l]) - own[k] - own[l])
    return B


# multistart Newton of the algebraic bifurcation equations: a start that has not halved
# its best residual over this many iterations is stalled (it heads for a complex
# solution); converged starts get at least this many extra Newton steps, and more while
# the steps still shrink (to machine precision, also at a double line)
_ABE_PATIENCE = 10
_ABE_POLISH = 3
_ABE_MAXIT = 60
_ABE_TOL = 1e-10       # residual max-norm, relative to max |B|, of a solution
_ABE_SAME_LINE = 1e-7  # |<x, y>| >= 1 - this: the same line

# --- when the multistart stops (d >= 3) ----------------------------------------------
#
# The starts run in batches, in order; the search stops after a batch when
#   (a) 2^(d-1) lines are found: the most d - 1 quadrics in d unknowns can have (Bezout;
#       a generic system has exactly 2^(d-1) complex lines), so none is left; or
#   (b) (1) the last ABE_QUIET_BATCHES batches found no new line, and
#       (2) every line found was reached by at least ABE_MIN_HITS converged starts (a line
#           whose basin is as large as the smallest one found would have been missed with
#           probability about exp(-ABE_MIN_HITS)), and
#       (3) the number of lines found is even: complex lines come in conjugate pairs and
#           2^(d-1) is even, so an odd count of simple lines means one is still missing
#           (a double line breaks this parity: the search then runs to the cap);
# or when the cap of starts is spent. Without any line found it runs to the cap.
# Measured on the two kernel-6 points of the 3-US vertical diagram over 2000 seeds: no
# line missed (nor by the fixed 1920 starts), 1118 starts on average.

#: Starts per batch: ``ABE_BATCH_FACTOR * 2^(d-1)`` (the number of real lines of ``d - 1``
#: generic quadrics in ``d`` unknowns is at most ``2^(d-1)``), at least :data:`ABE_MIN_BATCH`.
ABE_BATCH_FACTOR = 4
ABE_MIN_BATCH = 16
#: Consecutive batches without a new line before the search may stop.
ABE_QUIET_BATCHES = 2
#: Converged starts every line found must have before the search may stop.
ABE_MIN_HITS = 8
#: Default cap of the starts: ``ABE_STARTS_FACTOR * 2^(d-1)``, at most ``ABE_MAX_STARTS``.
ABE_STARTS_FACTOR = 60
ABE_MAX_STARTS = 4000


@njit(cache=True)
def _abe_multistart_kernel(B, X, first, last, scale, maxit, patience, polish, lines, count,
                           hits, stats):
    """Newton on ``[x^T B_j x = 0 (j < m), |x|^2 = 1]`` from the rows ``first .. last - 1``
    of ``X``.

    Each start runs until it converges (residual ``<= 1e-10 scale``, then at
    least ``polish`` more steps and on while the steps shrink and the residual
    does not grow; the iterate of least residual is kept), stalls (its best
    residual not halved over ``patience`` iterations), hits a singular Newton
    matrix, or ``maxit`` iterations. The steps are damped to length 0.5 and followed by a projection
    onto the sphere (as before compilation). A converged start that is not on one
    of the ``count`` lines already in ``lines`` (``|<x, y>| < 1 - 1e-7``) adds its
    unit vector to ``lines`` (in start order); ``hits[q]`` counts the converged
    starts on line ``q``. ``stats`` accumulates (converged, stalled, Newton steps
    taken). Returns the number of lines.
    """
    m = B.shape[0]
    d = B.shape[1]
    x = np.empty(d)
    Jb = np.empty((m, d))
    F = np.empty(d)
    A = np.empty((d, d))
    piv = np.empty(d, dtype=np.int64)
    dx = np.empty(d)
    xb = np.empty(d)
    best = np.empty(maxit + 1)
    tol = _ABE_TOL * scale
    n_conv = 0
    n_stall = 0
    n_steps = 0
    for s in range(first, last):
        for k in range(d):
            x[k] = X[s, k]
        extra = -1      # >= 0: converged, polishing
        last_step = math.inf  # norms of the last two Newton steps
        prev = math.inf
        rbest = math.inf
        for it in range(maxit + 1):
            res = 0.0
            finite = True
            for j in range(m):
                fj = 0.0
                for k in range(d):
                    acc = 0.0
                    for l in range(d):
                        acc += B[j, k, l] * x[l]
                    Jb[j, k] = acc
                    fj += acc * x[k]
                F[j] = fj
                if not math.isfinite(fj):
                    finite = False
                elif abs(fj) > res:
                    res = abs(fj)
            if not finite:
                break
            nx = 0.0
            for k in range(d):
                nx += x[k] * x[k]
            F[m] = nx - 1.0
            if extra < 0 and res <= tol:
                extra = 0
            if extra >= 0:
                # polish: Newton steps while they shrink (a double line converges only
                # linearly), at least ``polish`` of them, keeping the iterate of least
                # residual (near a double line a step can leave the line again)
                if res < rbest:
                    rbest = res
                    for k in range(d):
                        xb[k] = x[k]
                elif res > rbest:
                    break
                if last_step < 1e-15 or (extra >= polish and last_step >= prev):
                    break
                extra += 1
            else:
                b = res if it == 0 else min(best[it - 1], res)
                best[it] = b
                if it >= patience and b > 0.5 * best[it - patience]:
                    break
            if it == maxit:
                break
            for j in range(m):
                for k in range(d):
                    A[j, k] = 2.0 * Jb[j, k]
            for k in range(d):
                A[m, k] = 2.0 * x[k]
            for k in range(d):
                dx[k] = -F[k]
            if K.lu_factor(A, piv) == 0.0:
                break
            K.lu_solve(A, piv, dx)
            nrm = 0.0
            for k in range(d):
                nrm += dx[k] * dx[k]
            nrm = math.sqrt(nrm)
            if not math.isfinite(nrm):
                break
            f = min(1.0, 0.5 / max(nrm, 1e-300))
            nx = 0.0
            for k in range(d):
                x[k] += dx[k] * f
                nx += x[k] * x[k]
            nx = math.sqrt(nx)
            for k in range(d):
                x[k] /= nx
            prev = last_step
            last_step = nrm
            n_steps += 1
        if extra < 0:
            n_stall += 1
            continue
        for k in range(d):
            x[k] = xb[k]
        n_conv += 1
        new = True
        for q in range(count):
            c = 0.0
            for k in range(d):
                c += x[k] * lines[q, k]
            if abs(c) >= 1.0 - _ABE_SAME_LINE:
                new = False
                hits[q] += 1
                break
        if new:
            nx = 0.0
            for k in range(d):
                nx += x[k] * x[k]
            nx = math.sqrt(nx)
            for k in range(d):
                lines[count, k] = x[k] / nx
            hits[count] = 1
            count += 1
    stats[0] += n_conv
    stats[1] += n_stall
    stats[2] += n_steps
    return count


@dataclass(frozen=True)
class ABESearch:
    """What the multistart search of the tangent lines did.

    Attributes
    ----------
    starts : int
        Starts run.
    cap : int
        Starts allowed.
    converged, stalled, steps : int
        Starts that converged, that stalled; Newton steps taken by all.
    lines : int
        Distinct lines found.
    batches : int
        Batches run (1 for a search that is not adaptive).
    stopped : str
        Why it stopped: ``"all lines"`` (``2^(d-1)`` found), ``"no new line"`` (the
        batches stopped finding lines; the rule of :func:`_abe_search`) or ``"cap"``
        (every start allowed was run).
    last_new : int
        Starts run by the end of the batch in which the last new line turned up (0
        when none did).
    history : tuple of int
        Lines found after each batch.
    """

    starts: int
    cap: int
    converged: int
    stalled: int
    steps: int
    lines: int
    batches: int
    stopped: str
    last_new: int = 0
    history: tuple = ()


def abe_batch_size(d: int) -> int:
    """Starts per batch of the adaptive multistart at kernel dimension ``d``."""
    return max(ABE_MIN_BATCH, ABE_BATCH_FACTOR * 2 ** (d - 1))


def _abe_multistart(B, X):
    """Real unit solutions of ``xi^T B_j xi = 0`` by compiled multistart Newton from
    every row of ``X`` (any ``d >= 2``), one vector per line, in the order of the
    first start reaching each line; and the counters ``(converged, stalled, steps)``."""
    lines, stats, _ = _abe_search(B, X)
    return lines, stats


def _abe_search(B, X, adaptive: bool = False, batch: int | None = None):
    """The multistart of :func:`_abe_multistart` from the rows of ``X``, in order.

    With ``adaptive`` the rows are run in batches of ``batch`` (default
    :func:`abe_batch_size`) and the search stops after a batch when ``2^(d-1)``
    lines are found (the most there can be), or when the last
    :data:`ABE_QUIET_BATCHES` batches found no new line, every line found was
    reached by at least :data:`ABE_MIN_HITS` converged starts and the number of
    lines is even (else it runs every row, also when no line is found). The lines
    found are those of the fixed run over the same first rows (the starts are
    taken in order). Returns
    ``(lines, (converged, stalled, steps), search)``, ``search`` an
    :class:`ABESearch`.
    """
    B = np.ascontiguousarray(B, dtype=float)
    X = np.array(X, dtype=float, order="C")
    X /= np.linalg.norm(X, axis=1, keepdims=True)
    n = X.shape[0]
    scale = max(float(np.max(np.abs(B))), 1e-300) if B.size else 1e-300
    lines = np.empty_like(X)
    hits = np.zeros(n, dtype=np.int64)
    stats = np.zeros(3, dtype=np.int64)
    step = n if not adaptive else max(1, int(batch or abe_batch_size(B.shape[1])))
    most = 2 ** (B.shape[1] - 1)  # (Bezout: the most lines there can be)
    count = 0
    quiet = 0
    done = 0
    batches = 0
    last_new = 0
    history = []
    stopped = "cap"
    while done < n:
        end = min(n, done + step)
        new = _abe_multistart_kernel(B, X, done, end, scale, _ABE_MAXIT, _ABE_PATIENCE,
                                     _ABE_POLISH, lines, count, hits, stats)
        if new > count:
            quiet = 0
            last_new = end
        else:
            quiet += 1
        count = new
        done = end
        batches += 1
        history.append(count)
        if not adaptive or done >= n:
            continue
        if count >= most:
            stopped = "all lines"
            break
        if count > 0 and count % 2 == 0 and quiet >= ABE_QUIET_BATCHES \
                and int(np.min(hits[:count])) >= ABE_MIN_HITS:
            stopped = "no new line"
            break
    st = tuple(int(v) for v in stats)
    search = ABESearch(done, n, st[0], st[1], st[2], count, batches, stopped, last_new,
                        tuple(history))
    return [lines[i].copy() for i in range(count)], st, search


def _solve_abe(B, rng, n_starts, adaptive: bool = True):
    """Real unit solutions of ``xi^T B_j xi = 0`` (j = 1..d-1), one per line, and the
    degeneracy flag (``d = 2`` only)."""
    lines, degenerate, _ = _solve_abe_search(B, rng, n_starts, adaptive)
    return lines, degenerate


def _solve_abe_search(B, rng, n_starts, adaptive: bool = True):
    """:func:`_solve_abe` and the :class:`ABESearch` (``None`` for ``d = 2``)."""
    m, d, _ = B.shape
    if d == 2:
        b = B[0]
        A = 0.5 * (b[0, 0] + b[1, 1])
        Bc = 0.5 * (b[0, 0] - b[1, 1])
        C = b[0, 1]
        rho = math.hypot(Bc, C)
        if rho <= 1e-14 * max(abs(A), 1e-300):
            return [], abs(A) <= 1e-12, None  # no line, or every direction (degenerate)
        x = -A / rho
        if abs(x) > 1.0:
            return [], False, None
        phi = math.atan2(C, Bc)
        out = []
        for sgn in (1.0, -1.0):
            th = 0.5 * (phi + sgn * math.acos(x))
            out.append(np.array([math.cos(th), math.sin(th)]))
        if abs(abs(x) - 1.0) < 1e-12:
            out = out[:1]
        return out, False, None
    # multistart Newton on [xi^T B_j xi = 0, |xi|^2 = 1], compiled, batch by batch
    X = rng.standard_normal((n_starts, d))
    out, _stats, search = _abe_search(B, X, adaptive=adaptive)
    return out, False, search


@dataclass(frozen=True)
class BifurcationDirections:
    """Tangents of the branches through a singular point.

    Attributes
    ----------
    rays : list of (n+1,) ndarray
        Unit tangents, both orientations of every branch (``2 * lines``).
    degenerate : bool
        The algebraic bifurcation equations vanish identically (a continuum of
        directions): second order does not decide.
    abe : (d-1, d, d) ndarray
        The quadratic forms of the bifurcation equations in the kernel basis.
    search : ABESearch or None
        What the multistart did (``d >= 3``; ``None`` for the closed form of ``d = 2``).
    """

    rays: list
    degenerate: bool
    abe: np.ndarray = field(repr=False)
    search: ABESearch | None = None

    def info(self) -> dict:
        """The record of the search for a diagram point's ``info["abe_search"]``:
        starts run and allowed, converged starts, lines and rays found, why it stopped."""
        if self.search is None:
            return {"method": "closed form" if self.abe.shape[1] == 2 else "none",
                    "rays": len(self.rays)}
        s = self.search
        return {"method": "multistart", "starts": s.starts, "cap": s.cap, "batches": s.batches,
                "converged": s.converged, "lines": s.lines, "rays": len(self.rays),
                "stopped": s.stopped, "last_new": s.last_new}


def bifurcation_tangents(problem, analysis: PointAnalysis, *, n_starts: int | None = None,
                         seed: int = 0, adaptive: bool = True) -> BifurcationDirections:
    """All real tangent rays at a bifurcation point from the algebraic bifurcation equations.

    With ``Phi`` an orthonormal basis of ``ker J`` (``d`` columns) and ``Psi`` one of
    the left kernel (``d - 1`` columns), a branch through the point has tangent
    ``t = Phi xi`` with ``psi_j^T R''[t, t] = 0`` for every ``j``: ``d - 1``
    homogeneous quadratics in ``d`` unknowns, solved for every real unit ``xi``
    (closed form for ``d = 2``; compiled multistart Newton on the sphere otherwise).
    ``R''`` is computed by Taylor arithmetic (no finite differences).

    The multistart runs its random starts in batches of ``max(16, 4 * 2^(d-1))``
    and stops after a batch when ``2^(d-1)`` lines are found (the most there can
    be), or when the last two batches found no new line, every line found was
    reached by at least eight converged starts and the number of lines is even
    (complex lines come in pairs), or when ``n_starts`` starts are spent (default
    ``60 * 2^(d-1)``, at most 4000); with no line found it runs all of them.
    The starts are taken in order, so the lines are those the run of all
    ``n_starts`` finds within the same first starts, in the same order (a line
    whose basin is much smaller than those of the lines found may be missed
    where the fixed run would reach it; ``adaptive=False`` runs them all). What
    it did is in ``search`` (:class:`ABESearch`; :meth:`BifurcationDirections.info`).

    Parameters
    ----------
    problem : Problem
    analysis : PointAnalysis
        The rank analysis at the point (:func:`analyze_point`).
    n_starts : int, optional
        Cap of the multistart's starts (``d >= 3``).
    seed : int
        Seed of the random starts.
    adaptive : bool
        Stop when the batches stop finding lines (default); ``False`` runs all
        ``n_starts`` starts (an exhaustive search at a fixed cost).
    """
    from ..errors import InputError
    if n_starts is not None and (isinstance(n_starts, bool) or not isinstance(n_starts, (int, np.integer))
                                 or n_starts < 1):
        raise InputError(f"`n_starts` must be an integer >= 1, got {n_starts!r}")
    Phi = analysis.kernel
    Psi = analysis.left_kernel
    d = Phi.shape[1]
    if d < 2:
        return BifurcationDirections([], False, np.zeros((0, d, d)))
    B = _abe_matrices(problem, analysis.U, Phi, Psi)
    if n_starts is None:
        n_starts = min(ABE_MAX_STARTS, ABE_STARTS_FACTOR * 2 ** (d - 1))
    rng = np.random.default_rng(seed)
    lines, degenerate, search = _solve_abe_search(B, rng, int(n_starts), adaptive=bool(adaptive))
    rays = []
    for xi in lines:
        t = Phi @ xi
        t /= np.linalg.norm(t)
        rays.extend([t, -t])
    return BifurcationDirections(rays, degenerate, B, search)


def _probe_args(problem):
    """Scratch arrays and tape arrays for the compiled probes of ``problem``, or
    ``None`` when its Jacobian is not the one of its tape (a subclass overriding
    :meth:`Problem.jacobian_U`; then the probes go through that method)."""
    if type(problem).jacobian_U is not Problem.jacobian_U or getattr(problem, "sparse", False):
        return None
    tape = problem.tape
    return (np.zeros((tape.n_nodes, 2)), np.empty((tape.n_nodes, problem.n + 1)), *tape.args(),
            tape.out)


def _probe_error(problem, status):
    """The error for a probe kernel status other than success."""
    if status >= 0:
        return problem.tape.domain_error(int(status))
    if status == _NOT_FINITE_POINT:
        return TaylorDomainError("probe", "the polynomial point is not finite")
    return TaylorDomainError("probe", "the Jacobian is not finite at the polynomial point")


_PROBE_WS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # problem -> sparse probe


def _sign_logdet_at(problem, U, t):
    """``(sign, log|det [J(U); t^T]|)`` outside the compiled probes: sparse LU factors
    for a sparse problem, else ``numpy.linalg.slogdet`` of ``problem.jacobian_U``."""
    U = np.asarray(U, dtype=float)
    t = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(U)):
        raise _probe_error(problem, _NOT_FINITE_POINT)
    if getattr(problem, "sparse", False):
        from ._workspace import _Workspace
        ws = _PROBE_WS.get(problem)
        if ws is None:
            ws = _PROBE_WS[problem] = _Workspace(problem, 2)
        return ws.sign_logdet_at(U, t)
    _, J = problem.jacobian_U(U)
    if not np.all(np.isfinite(J)):
        raise _probe_error(problem, _NOT_FINITE_JACOBIAN)
    sign, logdet = np.linalg.slogdet(np.vstack([J, t]))
    return int(sign), float(logdet)


_NO_POINT = np.zeros((2, 1))
_NO_COEFFS = np.zeros((1, 1))


def _probe(problem, args, mode, coeffs=_NO_COEFFS, P=_NO_POINT, lo=0.0, hi=0.0, s_lo=0, xtol=0.0):
    """One call of :func:`_probe_kernel`; raises the domain error of a failed probe."""
    st, sign, value, a = _probe_kernel(mode, *args, coeffs, P, float(lo), float(hi), int(s_lo),
                                       float(xtol))
    if st != _OK:
        raise _probe_error(problem, st)
    return int(sign), float(value), float(a)


def _det_sign_on(problem, seg, a):
    """Sign of ``det [J(U(a)); U'(a)^T]`` at the polynomial point ``U(a)``."""
    args = _probe_args(problem)
    if args is None:
        return _sign_logdet_at(problem, seg(a), seg.derivative(a))[0]
    coeffs = np.ascontiguousarray(seg.coeffs, dtype=float)
    return _probe(problem, args, _ON_SEGMENT, coeffs, lo=a)[0]


def _bisect_sign(problem, seg, lo, hi, s_lo, xtol):
    """Bisection on the sign of ``det [J(U(a)); U'(a)^T]`` in ``[lo, hi]`` (``s_lo`` the
    sign at ``lo``): the midpoint of the last bracket, or a point where it vanishes."""
    args = _probe_args(problem)
    if args is None:
        for _ in range(200):
            if hi - lo <= xtol:
                break
            mid = 0.5 * (lo + hi)
            sm = _det_sign_on(problem, seg, mid)
            if sm == 0:
                return mid
            if sm == s_lo:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)
    coeffs = np.ascontiguousarray(seg.coeffs, dtype=float)
    return _probe(problem, args, _BISECT, coeffs, lo=lo, hi=hi, s_lo=s_lo, xtol=xtol)[2]


def locate_bifurcation(ws, seg, a_lo: float, a_hi: float, *, xtol: float = 1e-14):
    """Locate a sign change of ``det [J; t^T]`` along ``seg`` between ``a_lo`` and ``a_hi``.

    The determinant is evaluated on the Taylor polynomial of the branch (not
    on Newton-corrected points: near a multiple point, where ``J`` may drop
    several ranks, a corrector is ill-posed while the series, being the
    expansion of an analytic curve, stays accurate). A first bisection on the
    step's polynomial brackets the point; the series is then re-expanded at a
    corrected point just before it, and a second bisection on the new,
    locally exact polynomial gives the point to about machine precision.
    Bisection (not a secant) is used because at a multiple point the
    determinant vanishes to a high power.

    Returns
    -------
    (U, t, a, near) or None if the sign change is not confirmed
        The point, its tangent, its approximate parameter on ``seg`` and
        ``near = (a_e, coeffs, b)``: the re-expansion at ``seg(a_e)`` reaches the
        point at its own parameter ``b`` (``None`` if no re-expansion was made).
    """
    problem = ws.problem
    s_lo = _det_sign_on(problem, seg, a_lo)
    s_hi = _det_sign_on(problem, seg, a_hi)
    if s_lo == s_hi or s_lo == 0:
        if s_lo == 0:
            a = a_lo
        elif s_hi == 0:
            a = a_hi
        else:
            return None
    else:
        a = _bisect_sign(problem, seg, a_lo, a_hi, s_lo, 1e-10 * max(1.0, a_hi))
    # re-expand close to the point and bisect again on the fresh series
    h = min(0.25 * seg.a_max, 0.05 * max(1.0, abs(a))) if a > 0 else 0.0
    a_e = max(a - h, 0.0)
    Ue = seg(a_e)
    te = seg.unit_tangent(a_e)
    if a_e > 0:
        ws.correct(Ue, te, 1e-14, 8)
    coeffs = ws.series(Ue, te)
    if coeffs is not None and a_e > 0:
        from .branch import Segment
        near = Segment(coeffs, 2.0 * (a - a_e) + 1e-12, 0.0)
        s0 = _det_sign_on(problem, near, 0.0)
        s1 = _det_sign_on(problem, near, near.a_max)
        if s0 and s1 and s0 != s1:
            b = _bisect_sign(problem, near, 0.0, near.a_max, s0, xtol)
            U = near(b)
            # the re-expansion is kept only where it is on the branch: a fresh series
            # asked to reach far (a step of ``max_step`` on a straight branch) can end
            # off R = 0, while the step's own polynomial is held to the residual bound
            if _residual_max(problem, U) <= max(REEXPANSION_RESIDUAL_FACTOR
                                                * _residual_max(problem, seg(a)),
                                                REEXPANSION_RESIDUAL_FLOOR):
                return U, near.unit_tangent(b), a_e + b, (a_e, coeffs, b)
    U = seg(a)
    return U, seg.unit_tangent(a), a, None


#: A re-expanded location is kept if its residual is at most this factor times the
#: residual of the step's polynomial at the same point ...
REEXPANSION_RESIDUAL_FACTOR = 10.0
#: ... or below this floor (both at the rounding level of a converged point).
REEXPANSION_RESIDUAL_FLOOR = 1e-12


def _residual_max(problem, U) -> float:
    r = np.max(np.abs(problem.residual_U(U)))
    return float(r) if math.isfinite(r) else math.inf


def normalized_logdet(problem, U, t, ref: float = 0.0) -> float:
    """``log |det [J; t^T]| - ref`` (``-inf`` exactly at a singular point)."""
    args = _probe_args(problem)
    if args is None:
        sign, logdet = _sign_logdet_at(problem, U, t)
        return -math.inf if sign == 0 else float(logdet - ref)
    P = np.array([np.asarray(U, dtype=float), np.asarray(t, dtype=float)])
    sign, logdet, _ = _probe(problem, args, _AT_POINT, np.zeros((1, P.shape[1])), P)
    return -math.inf if sign == 0 else float(logdet - ref)


def locate_dip(problem, seg, *, xtol: float = 1e-13):
    """Minimum of the normalised bordered determinant along ``seg`` (golden
    section on the polynomial). Returns ``(a, value)``: a point where the
    determinant nearly vanishes without changing sign (an even crossing, e.g.
    a point where three branches meet) when ``value`` is very negative; the
    value is relative to the determinant at the segment start."""
    args = _probe_args(problem)
    if args is not None:  # the whole search in one compiled call
        _, val, a = _probe(problem, args, _GOLDEN, np.ascontiguousarray(seg.coeffs, dtype=float),
                           hi=seg.a_max, xtol=xtol)
        return a, val
    ref = normalized_logdet(problem, seg(0.0), seg.derivative(0.0))
    f = lambda a: normalized_logdet(problem, seg(a), seg.derivative(a), ref)  # noqa: E731
    grid = np.linspace(0.0, seg.a_max, 9)
    vals = [f(a) for a in grid]
    j = int(np.argmin(vals))
    lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = f(x1), f(x2)
    while hi - lo > xtol * max(1.0, hi):
        if f1 < f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - g * (hi - lo)
            f1 = f(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + g * (hi - lo)
            f2 = f(x2)
        if min(f1, f2) == -math.inf:
            break
    a = x1 if f1 < f2 else x2
    return a, min(f1, f2, vals[j])


def start_on_ray(ws, U_point, ray, delta: float, tol: float = 1e-12):
    """A regular point on the branch leaving ``U_point`` along ``ray``.

    Newton-corrects ``U_point + delta * ray`` within the hyperplane normal to
    ``ray``; returns ``(U, ok)`` where ``ok`` says the point stayed within
    ``delta / 2`` of the ray's predictor and the correction converged.
    """
    U = U_point + delta * ray
    U0 = U.copy()
    status, its, res, step = ws.correct(U, ray, tol, 20)
    ok = status == STATUS_OK and np.linalg.norm(U - U0) <= 0.5 * delta
    return U, ok


__all__ = ["BifurcationDirections", "PointAnalysis", "analyze_point", "bifurcation_tangents",
           "jacobian_scale",
           "bordered_det_sign", "bordered_det_sign_logdet", "clean_series", "locate_bifurcation",
           "locate_dip", "normalized_logdet", "series_indicator", "start_on_ray"]
