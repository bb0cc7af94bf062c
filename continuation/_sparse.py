"""The sparse engine: one ANM step with sparse Jacobians and a sparse bordered LU.

:class:`_SparseWorkspace` has the interface of
:class:`~continuation._workspace._Workspace` (``series``, ``correct``,
``residual``, ``status``, ``rcond``) and the determinant monitoring of the
step, for problems with many unknowns and a sparse Jacobian (``Problem(...,
jacobian="sparse")``, or ``"auto"`` on a large sparse problem). The bordered
matrix ``B = [[J_u, J_lam], [t^T]]`` is assembled as a ``scipy.sparse`` CSC
matrix (fixed structure: the tape's Jacobian pattern and a dense last row) and
factorised once per step by SuperLU (:func:`scipy.sparse.linalg.splu`); the
same factors serve every order of the series, the determinant's sign and
``log |det|`` (from ``diag(U)`` and the parities of the row and column
permutations: O(n), no second factorisation), and the estimates of the
determinant inside a segment that the dip detector needs
(:meth:`_SparseWorkspace.estimated_logdets`: Arnoldi iterations with the factors
at the segment's two ends, no factorisation).

The tape protocol
-----------------
The workspace uses only these methods of the tape (``problem.tape``), so that
it runs on any tape kind implementing them (the scalar
:class:`~continuation.tape.Tape`; the array-level tape):

``n_in, n_out``, ``jac_pattern() -> (indptr, indices)`` (CSR of ``d out / d
in``, sorted columns, cached), ``values(x)``, ``jacobian_sparse(x) -> (r,
data)``, ``series(coeffs)`` and ``sweep(K)`` with ``begin(U0) -> (r, data)``,
``rhs(k) -> w``, ``set_input(k, Uk)`` (the protocol of issue 10). The workspace
expects ``begin`` and ``rhs`` to *raise*
:class:`~continuation.errors.TaylorDomainError` on a domain error (it never
calls ``sweep.domain_error``); the error may carry the failing node as
attribute ``node`` (then reported as the status ``>= 0``, as the dense kernels
do; else the status is 0 and :meth:`_SparseWorkspace.domain_error` returns
the error itself). ``begin`` must also report a value or gradient that is not
finite (the scalar tape's does, as the dense ``anm_series``). No further
method is needed; the workspace caches its :class:`BorderedPattern` in the
tape's ``__dict__`` when it has one.

Column ordering and the border row
----------------------------------
``permc_spec`` of SuperLU: :data:`PERMC_SPEC` (``"COLAMD"``), measured against
``"MMD_AT_PLUS_A"`` and ``"NATURAL"`` on the bordered Bratu matrix in
``bench/bench_sparse.py`` (n = 10,000: the same fill, MMD_AT_PLUS_A 13 to 15
times slower, NATURAL 0.6 to 0.8 times COLAMD's time on that naturally ordered
band, in two runs; COLAMD kept as the general choice). ``MMD_ATA`` is unusable here: the dense border
row makes ``A^T A`` dense. The border row enters the factorisation scaled
(:class:`BorderedLU`): at full size partial pivoting picks it early and the
factors fill (27 million entries instead of 60,000 at n = 10,000, 290 times
the time, same bench).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit

from . import _kernels as K
from ._workspace import STATUS_NOT_CONVERGED, STATUS_OK, STATUS_SINGULAR, _Workspace
from .errors import TaylorDomainError

#: Column ordering of the bordered LU (``scipy.sparse.linalg.splu(permc_spec=...)``).
PERMC_SPEC = "COLAMD"
#: SuperLU's threshold for accepting the diagonal entry as the pivot.
DIAG_PIVOT_THRESH = 0.1
#: A bordered matrix whose smallest pivot relative to its largest entry is below this
#: is numerically singular (the threshold of the dense kernels).
RCOND_SINGULAR = 1e-14


def factorize(A):
    """SuperLU factors of the CSC matrix ``A`` and ``min |U_ii| / max |A_ij|``;
    ``(None, 0.0)`` if it is exactly singular or not finite."""
    data = A.data
    if data.size == 0 or not np.all(np.isfinite(data)):
        return None, 0.0
    scale = float(np.max(np.abs(data)))
    if scale == 0.0:
        return None, 0.0
    try:
        lu = spla.splu(A, permc_spec=PERMC_SPEC, diag_pivot_thresh=DIAG_PIVOT_THRESH,
                       options={"SymmetricMode": False})
    except RuntimeError:  # "Factor is exactly singular"
        return None, 0.0
    d = lu.U.diagonal()
    rc = float(np.min(np.abs(d))) / scale
    return lu, rc


def lu_sign_logdet(lu, diag=None) -> tuple[int, float]:
    """Sign of ``det A`` and ``sum_i log(|U_ii| + 1e-300)`` from SuperLU factors
    ``Pr A Pc = L U`` (``L`` unit lower): the parities of both permutations and the
    signs of ``diag(U)`` (``diag``, if already extracted), O(n). The sign is 0 if a
    pivot vanishes."""
    d = lu.U.diagonal() if diag is None else diag
    if np.any(d == 0.0):
        sign = 0
    else:
        sign = int(K.perm_parity(lu.perm_r.astype(np.int64)) *
                   K.perm_parity(lu.perm_c.astype(np.int64)))
        if np.count_nonzero(d < 0.0) % 2:
            sign = -sign
    return sign, float(np.sum(np.log(np.abs(d) + 1e-300)))


#: The border row ``t^T`` enters the factorised matrix scaled by a power of 2 near this
#: times ``max |J| / max |t|`` (:class:`BorderedLU`).
BORDER_SCALE = 1e-8


class BorderedLU:
    """SuperLU factors of ``[J; t^T]`` factorised with its border row scaled by ``sigma``.

    With the border row at full size, partial pivoting picks it as the pivot row
    early (its updated entries grow like the entries of ``J_u^-1``), and the dense
    row then fills the factors: O(n^2) on the 1-D Bratu problem. Scaled by
    ``sigma`` (a power of 2 near :data:`BORDER_SCALE` ``max |J| / max |t|``:
    exact), it is pivoted last unless ``J_u`` is singular to about ``sigma`` (a
    fold), where it is the right pivot; the factors then have the fill of ``J``'s
    own. Row scaling does not change the solution: ``B x = b`` is
    ``B_sigma x = D b`` with ``D = diag(1, .., 1, sigma)``; ``det B = det B_sigma /
    sigma``; the pivot of the border row is measured unscaled in :attr:`rcond`.
    """

    def __init__(self, lu, sigma: float, scale: float):
        self.lu = lu
        self.data = self.t = None  # (set by factor_bordered: the values of J and t)
        self.sigma = sigma
        m = lu.shape[0]
        self.m = m
        self.diag = lu.U.diagonal()  # (lu.U builds a matrix: once)
        d = np.abs(self.diag)
        pos = int(lu.perm_r[m - 1])  # where the border row was pivoted
        self.border_pos = pos
        d_unscaled = d.copy()
        d_unscaled[pos] /= sigma
        #: smallest pivot (the border row's unscaled) over the largest entry of [J; t^T]
        self.rcond = float(np.min(d_unscaled)) / scale

    def solve(self, b):
        """``x`` with ``[J; t^T] x = b``."""
        b = np.array(b, dtype=float)
        b[-1] *= self.sigma
        return self.lu.solve(b)

    def sign_logdet(self) -> tuple[int, float]:
        """Sign of ``det [J; t^T]`` and ``sum log(|U_ii| + 1e-300)`` of its (unscaled)
        factors: O(n) from the factors."""
        sign, g = lu_sign_logdet(self.lu, self.diag)
        return sign, g - math.log(self.sigma)


def factor_bordered(pattern, data, t):
    """:class:`BorderedLU` of ``[J; t^T]`` (``J`` the values ``data`` on the tape's
    pattern) and its rcond; ``(None, 0.0)`` if it is exactly singular or not finite."""
    data = np.asarray(data, dtype=float)
    t = np.asarray(t, dtype=float)
    if not (np.all(np.isfinite(data)) and np.all(np.isfinite(t))):
        return None, 0.0
    jmax = float(np.max(np.abs(data))) if data.size else 0.0
    tmax = float(np.max(np.abs(t)))
    scale = max(jmax, tmax)
    if tmax == 0.0 or scale == 0.0:
        return None, 0.0
    sigma = 2.0 ** round(math.log2(BORDER_SCALE * max(jmax, TINY_SCALE) / tmax))
    sigma = min(sigma, 1.0)
    A = pattern.matrix(data, sigma * t)
    try:
        lu = spla.splu(A, permc_spec=PERMC_SPEC, diag_pivot_thresh=DIAG_PIVOT_THRESH,
                       options={"SymmetricMode": False})
    except RuntimeError:  # "Factor is exactly singular"
        return None, 0.0
    blu = BorderedLU(lu, sigma, scale)
    # (the matrix factorised, unscaled, for the dip estimates; copies: the caller's arrays
    # may be reused)
    blu.data, blu.t = data.copy(), t.copy()
    return blu, blu.rcond


#: (floor of ``max |J|`` in the border scale: a Jacobian that vanishes entirely)
TINY_SCALE = 1e-300


class BorderedPattern:
    """The fixed structure of ``[J; t^T]`` (J from the tape's pattern, a dense last row)
    as CSC, with the map from the CSR data ``(J data, t)`` to the CSC data."""

    def __init__(self, tape):
        indptr, indices = tape.jac_pattern()
        n, m = tape.n_out, tape.n_in
        nnz = int(indptr[-1])
        self.n, self.m, self.nnz_J = n, m, nnz
        self.J_indptr = np.asarray(indptr, dtype=np.int64)
        self.J_indices = np.asarray(indices, dtype=np.int64)
        ptr = np.append(self.J_indptr, nnz + m)
        idx = np.concatenate([self.J_indices, np.arange(m, dtype=np.int64)])
        tag = sp.csr_matrix((np.arange(1, nnz + m + 1, dtype=float), idx, ptr), shape=(n + 1, m))
        csc = tag.tocsc()
        csc.sort_indices()
        self.perm = (csc.data.astype(np.int64) - 1)
        self.indices = csc.indices.astype(np.int32)
        self.indptr = csc.indptr.astype(np.int32)
        self._buf = np.empty(nnz + m)

    def matrix(self, data, t):
        """``[J; t^T]`` as a CSC matrix, ``data`` the values of ``J`` (tape pattern)."""
        buf = self._buf
        buf[: self.nnz_J] = data
        buf[self.nnz_J:] = t
        return sp.csc_matrix((buf[self.perm], self.indices, self.indptr), shape=(self.m, self.m))

    def jacobian(self, data):
        """``J`` as a CSR matrix ``(n, n + 1)``."""
        return sp.csr_matrix((np.array(data, dtype=float), self.J_indices, self.J_indptr),
                             shape=(self.n, self.m))


def bordered_pattern(problem) -> BorderedPattern:
    """The cached :class:`BorderedPattern` of ``problem``'s tape."""
    tape = problem.tape
    bp = tape.__dict__.get("_bordered_pattern_cache") if hasattr(tape, "__dict__") else None
    if bp is None:
        bp = BorderedPattern(tape)
        try:
            object.__setattr__(tape, "_bordered_pattern_cache", bp)
        except (AttributeError, TypeError):
            pass
    return bp


def _status_of(err: TaylorDomainError) -> int:
    return int(getattr(err, "node", 0))


class _SparseWorkspace(_Workspace):
    """Work state of one sparse problem at one order: the series of a step by the
    ANM with a sparse bordered LU, the bordered Newton correction, the residual,
    and the determinant of the step's factors. Interface of :class:`_Workspace`
    (it is what ``_Workspace(problem, order)`` returns for a sparse problem)."""

    sparse = True

    def __init__(self, problem, order: int):
        tape = problem.tape
        self.problem = problem
        self.tape = tape
        m = problem.n + 1
        self.m = m
        self.K = order
        self.pattern = bordered_pattern(problem)
        self._sweep = None
        self.coeffs = np.zeros((order + 1, m))
        self.status = STATUS_OK
        self.rcond = math.nan
        self.error: TaylorDomainError | None = None
        self.lu = None        # the factors of the last bordered matrix (series)
        self.lu_prev = None   # ...and of the one before (the previous step start)
        self.lu_at = None     # the factors of the last :meth:`sign_logdet_at`
        self._start_vector = None
        self.r = np.zeros(m - 1)
        self.data = None      # the Jacobian's values at the last series point
        self.border = None

    @property
    def sweep(self):
        if self._sweep is None:
            self._sweep = self.tape.sweep(self.K)
        return self._sweep

    def domain_error(self) -> TaylorDomainError:
        """The error of the last failure with a status ``>= 0``."""
        if self.error is not None:
            return self.error
        return TaylorDomainError("residual", "not analytic here")

    def _domain(self, err):
        self.error = err
        self.status = _status_of(err)
        return self.status

    # --- the step ---------------------------------------------------------------
    def series(self, U, t):
        """Series at ``U`` (bordering ``t``); ``None`` if singular/domain error
        (then :attr:`status` says which: :data:`STATUS_SINGULAR` or a node index)."""
        U = np.ascontiguousarray(U, dtype=float)
        t = np.ascontiguousarray(t, dtype=float)
        sw = self.sweep
        self.lu_prev = self.lu
        self.lu = None
        try:
            r, data = sw.begin(U)
        except TaylorDomainError as e:
            self._domain(e)
            self.rcond = 0.0
            return None
        self.r = np.array(r)
        self.data = np.array(data)
        self.border = t.copy()
        lu, rc = factor_bordered(self.pattern, self.data, t)
        self.rcond = rc
        if lu is None or rc < RCOND_SINGULAR:
            self.status = STATUS_SINGULAR
            return None
        self.lu = lu
        m = self.m
        n = m - 1
        e = np.zeros(m)
        e[n] = 1.0
        x = lu.solve(e)
        nrm = math.sqrt(float(np.dot(x, x)))
        c = self.coeffs
        c[0] = U
        c[1] = x / nrm
        u1 = c[1]
        try:
            sw.set_input(1, u1)
            rhs = np.zeros(m)
            for k in range(2, self.K + 1):
                w = sw.rhs(k)
                rhs[:n] = -w
                rhs[n] = 0.0
                sol = lu.solve(rhs)
                d = float(np.dot(sol, u1))
                uk = sol - d * u1
                if not np.all(np.isfinite(uk)):
                    self.status = STATUS_SINGULAR  # coefficients overflow: radius ~ 0
                    return None
                c[k] = uk
                sw.set_input(k, uk)
        except TaylorDomainError as e:
            self._domain(e)
            return None
        self.status = STATUS_OK
        return c.copy()

    def sign_logdet(self) -> tuple[int, float]:
        """Sign and ``log |det|`` of the bordered matrix of the last :meth:`series`."""
        return self.lu.sign_logdet()

    def row_norms_logsum(self) -> float:
        """``sum_i log max(|row_i|, 1e-300)`` of the bordered matrix of the last series."""
        ptr = self.pattern.J_indptr
        n = self.m - 1
        sq = np.bincount(np.repeat(np.arange(n), np.diff(ptr)), weights=self.data * self.data,
                         minlength=n)
        rows = np.sqrt(np.append(sq, float(np.dot(self.border, self.border))))
        return float(np.sum(np.log(np.maximum(rows, 1e-300))))

    def correct(self, U, t, tol, maxit):
        """Newton correction of ``U`` in place within ``<dU, t> = 0``; returns
        (status, its, res, step) as the dense kernel ``newton_bordered``."""
        tape = self.tape
        t = np.ascontiguousarray(t, dtype=float)
        n = self.m - 1
        step = 0.0
        res = math.inf
        for it in range(maxit + 1):
            if not np.all(np.isfinite(U)):
                return STATUS_NOT_CONVERGED, it, math.nan, step
            try:
                r, data = tape.jacobian_sparse(U)
            except TaylorDomainError as e:
                return self._domain(e), it, math.inf, step
            res = float(np.max(np.abs(r))) if n else 0.0
            if not math.isfinite(res):
                return STATUS_NOT_CONVERGED, it, res, step
            if res <= tol:
                return STATUS_OK, it, res, step
            if it == maxit:
                return STATUS_NOT_CONVERGED, it, res, step
            lu, rc = factor_bordered(self.pattern, data, t)
            if lu is None or rc < RCOND_SINGULAR:
                return STATUS_SINGULAR, it, res, step
            rhs = np.zeros(self.m)
            rhs[:n] = -r
            dx = lu.solve(rhs)
            U += dx
            step = float(np.max(np.abs(dx)))
        return STATUS_NOT_CONVERGED, maxit, res, step

    def residual(self, U):
        """Residual max-norm ``max_i |R_i(U)|``; raises
        :class:`~continuation.errors.TaylorDomainError` outside the domain (NaN
        for a point that is not finite)."""
        U = np.asarray(U, dtype=float)
        if not np.all(np.isfinite(U)):
            return math.nan
        r = self.tape.values(U)
        return float(np.max(np.abs(r))) if r.size else 0.0

    def _residual_or_flag(self, U):
        """:meth:`residual`, ``-1.0`` on a domain error (the kernel convention)."""
        try:
            return self.residual(U)
        except TaylorDomainError:
            return -1.0

    def residual_bounded_step(self, coeffs, a, fr, rtol, min_step, kp1, cut_min, cut_max,
                              safety, step_cut):
        """The residual bound of one step: the algorithm of
        :func:`continuation._kernels.residual_bounded_step` (same samples, same
        shortening rule, same counts) on the protocol's ``values``."""
        n_fr = fr.shape[0]
        evals = 0
        short = 0
        worst = math.nan
        e = 1.0 / kp1
        cc = np.ascontiguousarray(coeffs, dtype=float)
        U = np.empty(cc.shape[1])
        while a >= min_step:
            domain = False
            finite = True
            worst = -math.inf
            g = math.inf
            n_done = 0
            for q in range(n_fr):
                x = a if q == 0 else fr[q - 1] * a
                K._poly_point(cc, x, U)
                v = self._residual_or_flag(U)
                if v == -1.0:
                    domain = True
                    break
                n_done += 1
                if not math.isfinite(v):
                    finite = False
                    if q == 0:
                        break
                    continue
                if q > 0 and v > worst:
                    worst = v
                if v > rtol:
                    gq = (rtol / v) ** e
                    if q == 0:
                        worst = v
                        g = gq
                        break
                    if gq < g:
                        g = gq
            if domain:
                evals += min(n_done, 1)
                a *= step_cut
                continue
            evals += n_done if n_done <= 1 else n_fr
            if not finite:
                a *= step_cut
                continue
            if worst <= rtol:
                return a, True, evals, short, worst
            a *= min(cut_max, max(cut_min, safety * g))
            short += 1
        return a, False, evals, short, worst

    # --- determinants at other points -------------------------------------------
    def sign_logdet_at(self, U, t):
        """``(sign, log|det [J(U); t^T]|)`` by a fresh sparse LU (sign 0, ``-inf``
        where singular). Raises :class:`TaylorDomainError` off the domain."""
        _, data = self.tape.jacobian_sparse(np.ascontiguousarray(U, dtype=float))
        if not np.all(np.isfinite(data)):
            raise TaylorDomainError("probe", "the Jacobian is not finite at the polynomial point")
        lu, _ = factor_bordered(self.pattern, data, np.ascontiguousarray(t, dtype=float))
        self.lu_at = lu
        if lu is None:
            return 0, -math.inf
        return lu.sign_logdet()

    def bordered_logdets(self, coeffs, a_arr, vals):
        """``log |det [J(U(a)); t(a)^T]|`` at the points ``a_arr`` of the polynomial
        ``coeffs``, ``t`` its unit tangent (as the kernel ``bordered_logdets``:
        ``-inf`` where singular, ``nan`` on a domain error)."""
        cc = np.ascontiguousarray(coeffs, dtype=float)
        m = cc.shape[1]
        U = np.empty(m)
        t = np.empty(m)
        for q, a in enumerate(np.asarray(a_arr, dtype=float)):
            K.poly_point_tangent(cc, float(a), U, t)
            if not np.all(np.isfinite(t)) or not np.all(np.isfinite(U)):
                vals[q] = math.nan
                continue
            try:
                sign, g = self.sign_logdet_at(U, t)
            except TaylorDomainError:
                vals[q] = math.nan
                continue
            vals[q] = -math.inf if sign == 0 else g

    def estimated_logdets(self, coeffs, a_arr, refs, vals) -> np.ndarray:
        """Estimates of ``log |det [J(U(a)); t(a)^T]|`` at the points ``a_arr`` of the
        polynomial ``coeffs`` without a factorisation (the values
        :meth:`bordered_logdets` computes by a sparse LU at each point).

        ``refs`` are two ``(a, lu)`` pairs: :class:`BorderedLU` factors the step
        already made, of the bordered matrices ``B_0`` at the segment's start (``a =
        0``) and ``B_1`` at its end (``a = a_1``), whose log-determinants ``g_0, g_1``
        the factors give exactly. At a point ``a`` the nearer one, ``B_r``, gives
        ``log |det B(a)| = g_r + log |det (I - E)|``, ``E = I - B_r^-1 B(a)``, and
        :func:`krylov_logdet` estimates the second term from the few extreme
        eigenvalues of ``E`` (Arnoldi: per iteration one solve with ``B_r``'s factors and
        one product with ``B(a)``, O(fill); ``B(a)`` is assembled from the tape's sparse
        Jacobian, O(nnz)). That is where a dip shows: ``B(a)`` nearly singular is an
        eigenvalue of ``E`` near 1. The rest of the spectrum (many small eigenvalues:
        the smooth drift of the determinant, e.g. a lower-order term of a discretised
        operator changing along the branch) is not resolved; its share of the whole
        segment's change, ``bulk = g_1 - g_0 - (estimate from B_0 at a_1)``, is
        distributed linearly in ``a`` (its first-order Taylor model: ``E`` is linear in
        ``a - a_r`` to first order). Each sample is estimated from the nearer end, and
        from the other one too at the middle sample and where the nearer end sees an
        eigenvalue below the outlier limit (the value kept is the nearer end's); at the
        middle sample the two must agree to
        :data:`KRYLOV_CHECK_TOL` (an a posteriori check of the model: it fails where the
        factors are too ill-conditioned for the solves, or the segment too long for the
        linear model), and the lower is kept.

        An eigenvalue below :data:`KRYLOV_OUTLIER` in modulus of both ``B_0^-1 B(a)``
        and ``B_1^-1 B(a)`` (``B(a)`` lost more than half its size in one direction
        against both ends: on the way to a dip) makes the estimates inconclusive too:
        one Krylov vector resolves one copy of a repeated eigenvalue only (two symmetric
        modes going singular together, as on the 2-D Bratu square, show half their
        dip), and a dip of ``INTERIOR_DIP_DROP`` shared by up to three such directions
        needs one of them below this against any regular reference. (Against one end
        only it is no sign of a dip: the determinant growing along the segment is,
        seen from its end, such an eigenvalue.)

        Returns whether each estimate is conclusive (every Arnoldi estimate settled
        within :data:`KRYLOV_MAX_ITER` iterations, no eigenvalue below the outlier
        limit, the check passed); ``vals`` gets ``nan`` where the point leaves the
        domain or nothing is conclusive.
        """
        cc = np.ascontiguousarray(coeffs, dtype=float)
        m = cc.shape[1]
        a_arr = np.asarray(a_arr, dtype=float)
        ok = np.zeros(a_arr.size, dtype=bool)
        vals[:] = math.nan
        if len(refs) != 2 or any(lu is None or lu.data is None for _, lu in refs):
            return ok
        (_, lu0), (a1, lu1) = refs
        a1 = float(a1)
        if not a1 > 0.0:
            return ok
        if self._start_vector is None:
            v0 = np.random.default_rng(KRYLOV_SEED).standard_normal(m)
            self._start_vector = v0 / np.linalg.norm(v0)
        v0 = self._start_vector
        g0, g1 = lu0.sign_logdet()[1], lu1.sign_logdet()[1]
        d01, settled, _, _ = krylov_logdet(lu0, _BorderedOperator(self.pattern, lu1.data, lu1.t),
                                           v0)
        if not (settled and math.isfinite(d01)):
            return ok
        bulk = (g1 - g0) - d01  # (the part of the segment's change Arnoldi does not see)
        mid = int(np.argmin(np.abs(a_arr - 0.5 * a1)))
        U = np.empty(m)
        t = np.empty(m)
        est = np.full(a_arr.size, math.nan)
        for q, a in enumerate(a_arr):
            K.poly_point_tangent(cc, float(a), U, t)
            if not (np.all(np.isfinite(t)) and np.all(np.isfinite(U))):
                return ok
            try:
                _, data = self.tape.jacobian_sparse(U)
            except TaylorDomainError:
                return ok
            if not np.all(np.isfinite(data)):
                return ok
            B = _BorderedOperator(self.pattern, data, t.copy())
            # the nearer end first; the other one at the middle sample (the check) and
            # where the nearer end sees an eigenvalue below the outlier limit
            sides = (0, 1) if a <= 0.5 * a1 else (1, 0)
            found = {}
            for side in sides:
                lu, g, w = (lu0, g0, a / a1) if side == 0 else (lu1, g1, (a - a1) / a1)
                d, settled, _, mu = krylov_logdet(lu, B, v0)
                e = g + d + w * bulk
                if not (settled and math.isfinite(e)):
                    return ok
                found[side] = (e, mu)
                if q != mid and mu >= KRYLOV_OUTLIER:
                    break
            if max(mu for _, mu in found.values()) < KRYLOV_OUTLIER:
                return ok  # (small from both ends: on the way to a dip)
            if q == mid:
                if abs(found[0][0] - found[1][0]) > KRYLOV_CHECK_TOL:
                    return ok
                est[q] = min(found[0][0], found[1][0])
            else:
                est[q] = found[sides[0]][0]
        vals[:] = est
        ok[:] = True
        return ok


@njit(cache=True)
def _bordered_matvec(indptr, indices, data, t, x, out):
    """``out = [J; t^T] x`` (``J`` in CSR: ``indptr, indices, data``)."""
    n = indptr.size - 1
    for i in range(n):
        s = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            s += data[p] * x[indices[p]]
        out[i] = s
    s = 0.0
    for j in range(x.size):
        s += t[j] * x[j]
    out[n] = s


class _BorderedOperator:
    """``[J; t^T]`` as an operator (``B @ x``), ``J`` the values ``data`` on the tape's
    pattern: a compiled product, no matrix assembled."""

    def __init__(self, pattern, data, t):
        self.pattern = pattern
        self.data = np.ascontiguousarray(data, dtype=float)
        self.t = np.ascontiguousarray(t, dtype=float)
        self.shape = (pattern.m, pattern.m)

    def __matmul__(self, x):
        out = np.empty(self.shape[0])
        _bordered_matvec(self.pattern.J_indptr, self.pattern.J_indices, self.data, self.t,
                         np.ascontiguousarray(x, dtype=float), out)
        return out


#: :func:`krylov_logdet`: at least this many and at most this many Arnoldi iterations...
KRYLOV_MIN_ITER = 3
KRYLOV_MAX_ITER = 12
#: ...the estimate has settled when two successive ones differ by at most this (in log).
KRYLOV_TOL = 0.05
#: The Krylov space is invariant (the estimate exact on it) when the next Arnoldi
#: vector's norm after orthogonalisation is below this times its norm before.
KRYLOV_BREAKDOWN = 1e-10
#: :meth:`_SparseWorkspace.estimated_logdets`: an eigenvalue of ``B_ref^-1 B(a)`` below this
#: in modulus makes the estimates inconclusive (a factorisation decides).
KRYLOV_OUTLIER = 0.5
#: :meth:`_SparseWorkspace.estimated_logdets`: largest difference (in log) between the
#: two estimates of the middle sample, from the segment's start and from its end.
KRYLOV_CHECK_TOL = 0.5
#: Seed of the fixed pseudo-random start vector of the Arnoldi iterations.
KRYLOV_SEED = 20261215


def krylov_logdet(ref, B, v0, *, min_iter: int | None = None, max_iter: int | None = None,
                  tol: float | None = None):
    """Estimate ``log |det (ref^-1 B)|`` with Arnoldi iterations, no factorisation of ``B``.

    With ``E = I - ref^-1 B`` (``ref`` the factors of a nearby matrix, with a
    ``solve`` method), ``det (ref^-1 B) = det (I - E)``. After ``k`` Arnoldi
    iterations on ``E`` from ``v0`` (``E V_k = V_k H_k + h v_(k+1) e_k^T``, each
    iteration one solve with ``ref`` and one product with ``B``, twice-orthogonalised)
    the estimate is ``log |det (I_k - H_k)|``, the sum of ``log |1 - theta|`` over the
    Ritz values ``theta`` of ``E``.

    What it guarantees: the estimate is exact (to rounding) when the Krylov space
    becomes invariant (``h`` negligible: e.g. ``B`` differs from ``ref``'s matrix in
    fewer than ``k`` columns, or not at all). Otherwise it is the log-determinant of
    ``I - E`` on the Krylov space; eigenvalues of ``E`` near 1 (``B`` nearly singular:
    a determinant dip) are isolated extreme eigenvalues, which Arnoldi resolves first.
    What it misses is the part of the spectrum of ``E`` the space has not reached, small
    when ``B`` is close to ``ref``'s matrix or ``E`` is compact-like (a lower-order change
    of a discretised elliptic operator, as on the Bratu problems and the beam). The
    estimate is declared settled when two successive ones differ by at most ``tol``
    after ``min_iter`` iterations (or on breakdown); else it is not conclusive (defaults:
    :data:`KRYLOV_MIN_ITER`, :data:`KRYLOV_MAX_ITER`, :data:`KRYLOV_TOL`).

    Returns
    -------
    (estimate, settled, iterations, mu_min)
        ``mu_min`` is the smallest ``|1 - theta|``: the smallest eigenvalue modulus of
        ``ref^-1 B`` the space resolved (1 when ``B`` is ``ref``'s matrix).
    """
    min_iter = KRYLOV_MIN_ITER if min_iter is None else min_iter
    max_iter = KRYLOV_MAX_ITER if max_iter is None else max_iter
    tol = KRYLOV_TOL if tol is None else tol
    m = B.shape[0]
    k_max = min(max_iter, m)
    V = np.empty((k_max + 1, m))
    H = np.zeros((k_max + 1, k_max))
    V[0] = v0
    prev = math.nan
    est = 0.0
    k = 0
    settled = False
    for j in range(k_max):
        v = V[j]
        w = v - ref.solve(B @ v)
        w_norm = float(np.linalg.norm(w))
        Vj = V[: j + 1]
        h = Vj @ w
        w -= h @ Vj
        h2 = Vj @ w  # (the second orthogonalisation)
        w -= h2 @ Vj
        H[: j + 1, j] = h + h2
        beta = float(np.linalg.norm(w))
        H[j + 1, j] = beta
        k = j + 1
        sign, est = np.linalg.slogdet(np.eye(k) - H[:k, :k])
        est = float(est)
        if sign == 0 or not math.isfinite(est):
            return (est if sign != 0 else -math.inf), False, k, 0.0
        if beta <= KRYLOV_BREAKDOWN * w_norm or (k >= min_iter and abs(est - prev) <= tol):
            settled = True
            break
        prev = est
        V[k] = w / beta
    mu = np.abs(np.linalg.eigvals(np.eye(k) - H[:k, :k]))
    return est, settled, k, float(np.min(mu))


#: Pseudo-random bordering rows tried by :func:`null_vector` after ``e_lam`` (fixed seed).
NULL_VECTOR_TRIES = 3
NULL_VECTOR_SEED = 20261215
#: ...until a bordered matrix has an rcond (smallest pivot over largest entry) of at
#: least this; else the best conditioned one tried is used.
NULL_VECTOR_RCOND = 1e-8


def null_vector(problem, U) -> np.ndarray:
    """Unit null vector of the ``n x (n+1)`` Jacobian at ``U`` by a sparse LU.

    Solves ``[J; c^T] t = e_(n+1)`` (then ``J t = 0``) with ``c = e_lam`` (the
    bordered matrix is then ``R_u`` bordered: regular away from folds) or, where
    that matrix is ill-conditioned (a fold), fixed pseudo-random unit ``c``
    (regular unless ``c`` is orthogonal to the null vector or ``J`` loses rank), the
    best conditioned of them; one step of iterative refinement. Not oriented.

    Raises
    ------
    SingularJacobianError
        ``J`` has no one-dimensional kernel there (every bordered matrix tried is
        singular: a bifurcation point).
    """
    from .errors import SingularJacobianError
    tape = problem.tape
    bp = bordered_pattern(problem)
    U = np.ascontiguousarray(U, dtype=float)
    r, data = tape.jacobian_sparse(U)
    m = bp.m
    e = np.zeros(m)
    e[-1] = 1.0
    rng = np.random.default_rng(NULL_VECTOR_SEED)
    c = e.copy()
    best = None
    for attempt in range(NULL_VECTOR_TRIES + 1):
        if attempt:
            c = rng.standard_normal(m)
            c /= np.linalg.norm(c)
        lu, rc = factor_bordered(bp, data, c)
        if lu is None or rc < RCOND_SINGULAR:
            continue
        if best is None or rc > best[1]:
            best = (lu, rc, c)
        if rc >= NULL_VECTOR_RCOND:
            break
    if best is not None:
        lu, rc, c = best
        x = lu.solve(e)
        J = bp.jacobian(data)
        x -= lu.solve(np.append(J @ x, c @ x - 1.0))  # one step of iterative refinement
        nrm = float(np.linalg.norm(x))
        if np.isfinite(nrm) and nrm > 0:
            return x / nrm
    res = float(np.max(np.abs(r))) if r.size else 0.0
    raise SingularJacobianError("null vector of the Jacobian", res, 0, 0.0,
                                reason="stopped: every bordered matrix [J; c^T] is singular "
                                       "(the kernel of J is not one-dimensional)")


def equilibrated_rcond(problem, U, t, sweeps: int):
    """Reciprocal condition estimate of ``[J(U); t^T]`` after ``sweeps`` Ruiz
    equilibrations by row and column max-norms, and its column 2-norms.

    The estimate is ``1 / (||S||_1 ||S^-1||_1)`` (``scipy.sparse.linalg.onenormest``
    on the SuperLU factors of the equilibrated ``S``): the sparse counterpart of the
    dense ``sv_min / sv_max`` (equal within a factor of ``n``); 0 if ``S`` is singular.
    """
    bp = bordered_pattern(problem)
    _, data = problem.tape.jacobian_sparse(np.ascontiguousarray(U, dtype=float))
    B = bp.matrix(data, np.ascontiguousarray(t, dtype=float))
    if not np.all(np.isfinite(B.data)):
        return math.nan, np.zeros(1)
    cols = np.sqrt(np.asarray(B.multiply(B).sum(axis=0)).ravel())
    return scaled_rcond(B, sweeps), cols


def scaled_rcond(B, sweeps: int) -> float:
    """Reciprocal condition estimate ``1 / (||S||_1 ||S^-1||_1)`` of the square sparse
    matrix ``B`` after ``sweeps`` Ruiz equilibrations (``S``); 0 if ``S`` is singular, NaN
    where the estimate fails."""
    S = sp.csr_matrix(B)
    for _ in range(sweeps):
        A = abs(S)
        r = np.sqrt(np.asarray(A.max(axis=1).todense()).ravel())
        c = np.sqrt(np.asarray(A.max(axis=0).todense()).ravel())
        r = np.where(r > 0, r, 1.0)
        c = np.where(c > 0, c, 1.0)
        S = sp.diags(1.0 / r) @ S @ sp.diags(1.0 / c)
    S = sp.csc_matrix(S)
    lu, _ = factorize(S)
    if lu is None:
        return 0.0
    m = S.shape[0]
    inv = spla.LinearOperator((m, m), matvec=lu.solve, rmatvec=lambda y: lu.solve(y, trans="T"),
                              dtype=float)
    try:
        est = float(spla.onenormest(inv))
    except (ValueError, RuntimeError):
        return math.nan
    norm1 = float(abs(S).sum(axis=0).max())
    if not (est > 0 and norm1 > 0 and math.isfinite(est)):
        return 0.0
    return 1.0 / (norm1 * est)


__all__ = ["DIAG_PIVOT_THRESH", "PERMC_SPEC", "equilibrated_rcond", "factorize", "krylov_logdet",
           "lu_sign_logdet",
           "null_vector", "scaled_rcond"]
