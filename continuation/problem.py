"""The continuation problem ``R(u, lam) = 0`` and Newton's method for a start point."""

from __future__ import annotations

import numbers
from types import MappingProxyType

import numpy as np

from . import _kernels as K
from .errors import ConvergenceError, SingularJacobianError
from ._seriesops import SeriesOps, series_array
from .arraytape import ArrayTape, ArrayTracer, trace_array
from .tape import Tape, trace
from ..errors import InputError, InputTypeError


def _check_int(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"`{name}` must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_positive(name, value):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not np.isfinite(value) \
            or value <= 0:
        raise InputError(f"`{name}` must be a finite number > 0, got {value!r}")
    return float(value)


#: ``Problem(jacobian=...)`` values.
JACOBIAN_MODES = ("auto", "dense", "sparse")
#: ``jacobian="auto"`` picks the sparse engine from this many unknowns...
AUTO_SPARSE_MIN_N = 200
#: ...when at most this fraction of the Jacobian's ``n (n + 1)`` entries are structural nonzeros.
AUTO_SPARSE_MAX_DENSITY = 0.1
#: ``Problem(tape=...)`` values.
TAPE_KINDS = ("auto", "scalar", "array")


class ArrayResidual:
    """A user residual called with its state as an array (picklable wrapper).

    ``ArrayResidual(f)(u, lam)`` calls ``f(u, lam)`` with ``u`` a numpy array
    whatever sequence the caller passes: a :class:`SeriesArray` (object array)
    when ``u`` holds series (tracers, Taylor series, duals), a float array
    otherwise; an :class:`~continuation.arraytape.ArrayTracer` (the array
    tape's traced array) is passed as it is. A residual written with numpy
    array code (``u[1:] - u[:-1]``,
    ``np.concatenate``, slice assignment) then behaves the same on every
    caller, including those that build ``u`` as a list (the extended systems of
    :mod:`continuation.singular`).

    Attributes
    ----------
    residual : callable
        The user's function.
    """

    def __init__(self, residual):
        self.residual = residual
        self.__name__ = getattr(residual, "__name__", type(residual).__name__)

    def __call__(self, u, lam):
        if isinstance(u, ArrayTracer):  # the array tape traces the array as it is
            return self.residual(u, lam)
        if isinstance(u, np.ndarray):
            if u.dtype == object:
                u = series_array(u)
        elif any(isinstance(x, SeriesOps) for x in u):
            u = series_array(u)
        else:
            u = np.asarray(u, dtype=float)
        return self.residual(u, lam)

    def __repr__(self):
        return f"ArrayResidual({self.residual!r})"


class Problem:
    """A one-parameter nonlinear problem ``R(u, lam) = 0``, ``u`` in R^n.

    The residual is written once with numpy functions and operators; it is
    traced into a tape at construction and every derivative (Jacobian, Taylor
    coefficients of any order) is computed from that tape by automatic
    differentiation. Nobody writes a Jacobian.

    Parameters
    ----------
    residual : callable
        ``residual(u, lam) -> n values`` (a list, tuple or array); ``u`` is a
        numpy array of shape ``(n,)`` (of tracers while the residual is
        traced, of floats or Taylor series when you call it yourself) and
        ``lam`` a scalar. Write it with operators, numpy ufuncs and the array
        functions listed below; no ``math.*``, no branching on the inputs.
    n : int
        State size.
    lam_name : str
        Name of the continuation parameter.
    state_names : sequence of str, optional
        Names of the state components (default ``u0 .. u{n-1}``).
    params : mapping, optional
        Fixed parameters, for the record.
    name : str, optional
        A label.
    periods : sequence of (float or None), optional
        Period of each component of ``U = (u, lam)`` (e.g. ``2 pi`` for an
        angle), ``None`` for a non-periodic one. Used to recognise closed
        branches and identical points modulo the periods.
    jacobian : {"auto", "dense", "sparse"}
        The engine's linear algebra. ``"dense"``: dense Jacobians and the
        compiled dense bordered LU (best for small problems, e.g. the 3-US).
        ``"sparse"``: Jacobians with the structure detected from the tape
        (:meth:`~continuation.tape.Tape.jac_pattern`) and a sparse bordered LU
        (SuperLU) for every step, correction, determinant and null vector
        (:mod:`continuation._sparse`). ``"auto"`` (default) picks ``"sparse"``
        when ``n >= 200`` (:data:`AUTO_SPARSE_MIN_N`) and the Jacobian's pattern
        has at most 10 % nonzeros (:data:`AUTO_SPARSE_MAX_DENSITY`), else
        ``"dense"``; the choice is :attr:`sparse`. Results do not depend on it
        beyond rounding.
    tape : {"auto", "scalar", "array"}
        How the residual is traced. ``"scalar"``: one node per scalar
        operation (:func:`~continuation.tape.trace`). ``"array"``: one node per
        numpy operation (:func:`~continuation.arraytape.trace_array`: a product
        with a constant matrix is one linear node, and array code is traced in
        a number of Python calls that does not grow with ``n``; scalar code,
        ``u[i]`` in a loop, is traced too, one row per operation); the sparse
        engine runs it as it is, the compiled dense engine converted to a
        scalar tape (:meth:`~continuation.arraytape.ArrayTape.to_tape`, the
        same function).
        ``"auto"`` (default): ``"array"`` where the sparse engine may run
        (``jacobian="sparse"``, or ``"auto"`` with ``n >= 200``), falling back
        to ``"scalar"`` when the residual uses a function the array tape does
        not support; else ``"scalar"`` (small problems such as the 3-US are
        traced as before). :attr:`tape_kind` records the choice.

    Notes
    -----
    The unknown of the continuation is ``U = (u, lam)`` in R^(n+1); Jacobians
    returned here are ``dR/dU`` of shape ``(n, n + 1)``, the last column being
    ``dR/dlam``.

    **Writing the residual.** Scalar code (``x, y = u``; ``u[0] * u[1]``) and
    numpy array code both work, and the same function runs on floats, on
    :class:`~continuation.taylor.Taylor` arrays and on tracers. Supported on
    the state array: slicing and slice assignment into an object array
    (``r = np.zeros_like(u)``, ``np.empty(n, dtype=object)``; not
    ``np.zeros(n)``), the elementwise ufuncs, ``A @ u`` / ``np.dot(A, u)``
    with a constant float matrix (``u @ A.T`` for ``scipy.sparse``),
    ``np.concatenate``, ``stack``, ``hstack``, ``vstack``, ``pad``, ``roll``,
    ``diff``, ``sum``, ``cumsum``, ``mean``, ``where`` (constant mask),
    ``linalg.norm`` and the shape functions; the complete list is in
    :mod:`continuation.tape`. Anything else raises
    :class:`~continuation.tape.UnsupportedFunctionError` naming the
    function and what to write instead.

    Examples
    --------
    The 1-D Bratu problem ``u'' + lam exp(u) = 0``, ``u(0) = u(1) = 0``, by
    second differences; the same function evaluates on floats:

    >>> import numpy as np
    >>> n = 10; h = 1.0 / (n + 1)
    >>> def bratu(u, lam):
    ...     return np.diff(np.pad(u, 1), 2) / h**2 + lam * np.exp(u)
    >>> p = Problem(bratu, n)
    >>> u = np.linspace(0.1, 0.2, n)
    >>> bool(np.allclose(p.residual(u, 2.0), bratu(u, 2.0)))
    True
    """

    def __init__(self, residual, n, *, lam_name="lam", state_names=None, params=None, name=None,
                 periods=None, jacobian="auto", tape="auto", _tape=None):
        if jacobian not in JACOBIAN_MODES:
            raise InputError(f"`jacobian` must be one of {', '.join(map(repr, JACOBIAN_MODES))}, "
                             f"got {jacobian!r}")
        if not isinstance(tape, str) or tape not in TAPE_KINDS:
            raise InputError(f"`tape` must be one of {', '.join(map(repr, TAPE_KINDS))}, "
                             f"got {tape!r}")
        if not callable(residual):
            raise InputTypeError(f"`residual` must be callable, got {type(residual).__name__}")
        self.n = _check_int("n", n, 1)
        self.lam_name = str(lam_name)
        if state_names is None:
            state_names = tuple(f"u{i}" for i in range(self.n))
        state_names = tuple(str(s) for s in state_names)
        if len(state_names) != self.n:
            raise InputError(f"`state_names` must have n = {self.n} names, got {len(state_names)}")
        self.state_names = state_names
        self.params = MappingProxyType(dict(params or {}))
        self.name = name or getattr(residual, "__name__", "problem")
        self.func = residual if isinstance(residual, ArrayResidual) else ArrayResidual(residual)
        if periods is None:
            periods = [None] * (self.n + 1)
        periods = list(periods)
        if len(periods) != self.n + 1:
            raise InputError(f"`periods` must have n + 1 = {self.n + 1} entries, got {len(periods)}")
        per = np.zeros(self.n + 1)
        for j, p in enumerate(periods):
            if p is None or p == 0:
                continue
            if isinstance(p, bool) or not isinstance(p, numbers.Real) or not np.isfinite(p) or p <= 0:
                raise InputError(f"`periods[{j}]` must be None or a finite number > 0, got {p!r}")
            per[j] = float(p)
        self.periods = per
        if _tape is None:  # (a ready tape is passed by derived problems that patch constants)
            kind = tape
            if kind == "auto":
                kind = "array" if jacobian == "sparse" or (
                    jacobian == "auto" and self.n >= AUTO_SPARSE_MIN_N) else "scalar"
            tape, kind = self._trace(kind, fallback=tape == "auto")
        else:
            tape = _tape
            kind = "array" if isinstance(tape, ArrayTape) else "scalar"
        if tape.n_out != self.n:
            raise InputError(f"`residual` must return n = {self.n} values, got {tape.n_out}")
        self.tape: Tape = tape
        self.tape_kind = kind
        self.jacobian_mode = jacobian
        self.sparse = self._choose_sparse(jacobian)
        self._dense_tape()

    def _choose_sparse(self, mode) -> bool:
        """Whether the sparse engine runs this problem (the rule of ``jacobian``)."""
        if mode == "dense":
            return False
        if type(self).jacobian_U is not Problem.jacobian_U:
            if mode == "sparse":
                raise InputError("`jacobian` = 'sparse' needs the Jacobian of the tape; this "
                                 f"problem ({type(self).__name__}) overrides jacobian_U")
            return False
        if mode == "sparse":
            return True
        if self.n < AUTO_SPARSE_MIN_N:
            return False
        indptr, _ = self.tape.jac_pattern()
        return int(indptr[-1]) <= AUTO_SPARSE_MAX_DENSITY * self.n * (self.n + 1)

    def with_jacobian(self, jacobian: str) -> "Problem":
        """A copy of this problem (sharing its tape) on the engine ``jacobian``
        (``"auto"``, ``"dense"`` or ``"sparse"``, see the class docstring)."""
        import copy
        if jacobian not in JACOBIAN_MODES:
            raise InputError(f"`jacobian` must be one of {', '.join(map(repr, JACOBIAN_MODES))}, "
                             f"got {jacobian!r}")
        new = copy.copy(self)
        new.jacobian_mode = jacobian
        new.sparse = new._choose_sparse(jacobian)
        new._dense_tape()
        return new

    def _dense_tape(self):
        """The dense compiled engine runs scalar tapes: an array tape is converted
        (:meth:`~continuation.arraytape.ArrayTape.to_tape`, the same function)."""
        if not self.sparse and isinstance(self.tape, ArrayTape):
            self.tape = self.tape.to_tape()

    def _trace(self, kind: str, fallback: bool = False):
        """``(tape, kind)``: the residual traced as ``kind`` (``"scalar"`` or
        ``"array"``); with ``fallback``, into the scalar tape where the array tape
        does not support the residual (an :class:`InputTypeError`, e.g.
        :class:`~continuation.tape.UnsupportedFunctionError`, or outputs of
        another size than on the scalar tape)."""
        func = self.func
        if kind == "array":
            try:
                tape = trace_array(func, self.n + 1, call=lambda x: func(x[:-1], x[-1]))
            except InputTypeError:
                if not fallback:
                    raise
            else:
                if tape.n_out == self.n or not fallback:
                    return tape, kind
        return trace(func, self.n + 1, call=lambda x: func(x[:-1], x[-1])), "scalar"

    def wrap(self, dU) -> np.ndarray:
        """Differences of ``U`` reduced to ``(-P/2, P/2]`` on periodic components."""
        dU = np.array(dU, dtype=float, copy=True)
        per = self.periods
        if not per.any():  # (no periodic component: the common case, at every step)
            return dU
        m = per > 0
        dU[..., m] -= per[m] * np.round(dU[..., m] / per[m])
        return dU

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the components of ``U = (u, lam)``."""
        return self.state_names + (self.lam_name,)

    def __repr__(self):
        nodes = getattr(self.tape, "n_nodes", "?")
        return f"Problem({self.name!r}, n={self.n}, lam={self.lam_name!r}, nodes={nodes})"

    # --- evaluation ---------------------------------------------------------------
    def _U(self, u, lam):
        u = np.asarray(u, dtype=float).reshape(-1)
        if u.shape != (self.n,):
            raise InputError(f"`u` must have shape ({self.n},), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise InputError(f"`u` must be finite, got {u}")
        lam = float(lam)
        if not np.isfinite(lam):
            raise InputError(f"`lam` must be finite, got {lam}")
        return np.append(u, lam)

    def residual(self, u, lam) -> np.ndarray:
        """``R(u, lam)``, shape (n,)."""
        return self.tape.values(self._U(u, lam))

    def residual_U(self, U) -> np.ndarray:
        """``R(U)`` for ``U = (u, lam)`` of shape (n+1,)."""
        return self.tape.values(U)

    def jacobian(self, u, lam) -> np.ndarray:
        """``dR/dU = [R_u  R_lam]``, shape (n, n + 1)."""
        if self.sparse:
            return self.jacobian_sparse_U(self._U(u, lam))[1].toarray()
        return self.tape.jacobian(self._U(u, lam))[1]

    def jacobian_U(self, U, *, sparse: bool = False):
        """``(R(U), dR/dU)`` for ``U`` of shape (n+1,).

        Parameters
        ----------
        U : (n + 1,) array
        sparse : bool, optional
            ``False`` (default): ``dR/dU`` as a dense ``(n, n + 1)`` array (on the sparse
            engine assembled from the sparse values: O(nonzeros) work, but the
            ``n (n + 1)`` array itself, O(n^2) memory). ``True``: as a
            ``scipy.sparse.csr_array`` with the tape's structure (as
            :meth:`jacobian_sparse_U`; O(nonzeros) memory), on either engine.
        """
        if not isinstance(sparse, (bool, np.bool_)):
            raise InputTypeError(f"`sparse` must be a bool, got {sparse!r}")
        if sparse:
            return self.jacobian_sparse_U(U)
        if self.sparse:
            r, J = self.jacobian_sparse_U(U)
            return r, J.toarray()
        return self.tape.jacobian(U)

    def jacobian_sparse(self, u, lam):
        """``dR/dU = [R_u  R_lam]`` as a ``scipy.sparse.csr_array`` of shape (n, n + 1),
        with the structure of the tape (:meth:`~continuation.tape.Tape.jac_pattern`:
        structural nonzeros, some of which may be 0 at this point)."""
        return self.jacobian_sparse_U(self._U(u, lam))[1]

    def jacobian_sparse_U(self, U):
        """``(R(U), dR/dU)`` for ``U`` of shape (n+1,), the Jacobian a
        ``scipy.sparse.csr_array``."""
        import scipy.sparse as sp
        r, data = self.tape.jacobian_sparse(U)
        indptr, indices = self.tape.jac_pattern()
        return r, sp.csr_array((data, indices.copy(), indptr.copy()), shape=(self.n, self.n + 1))

    def series(self, coeffs) -> np.ndarray:
        """Taylor coefficients of ``R(U(a))`` for ``U(a) = sum_k coeffs[k] a^k``.

        Parameters
        ----------
        coeffs : (K + 1, n + 1) array

        Returns
        -------
        (K + 1, n) array
        """
        coeffs = np.asarray(coeffs, dtype=float)
        if coeffs.ndim != 2 or coeffs.shape[1] != self.n + 1:
            raise InputError(f"`coeffs` must have shape (K+1, {self.n + 1}), got {coeffs.shape}")
        return self.tape.series(coeffs)

    def second_derivative(self, U, v, w) -> np.ndarray:
        """The bilinear form ``R''(U)[v, w]`` (shape (n,)) by Taylor arithmetic.

        Uses ``R''[v, w] = c2(v + w) - c2(v) - c2(w)`` where ``c2(d)`` is the
        second Taylor coefficient of ``R(U + t d)`` (exact, no finite
        differences).
        """
        U = np.asarray(U, dtype=float)
        v = np.asarray(v, dtype=float)
        w = np.asarray(w, dtype=float)

        def c2(d):
            return self.tape.series(np.stack([U, d, np.zeros_like(U)]))[2]

        return c2(v + w) - c2(v) - c2(w)


def solve(problem: Problem, lam: float, guess, *, tol: float = 1e-12, maxiter: int = 30):
    """Newton's method for ``R(u, lam) = 0`` at fixed ``lam``.

    Parameters
    ----------
    problem : Problem
    lam : float
        Value of the continuation parameter.
    guess : (n,) array_like
        Starting guess for ``u``.
    tol : float
        Convergence threshold on the residual max-norm.
    maxiter : int
        Maximum number of Newton iterations.

    Returns
    -------
    u : (n,) ndarray

    Raises
    ------
    ConvergenceError
        With the residual norm, the iterations and the last step.
    SingularJacobianError
        If ``R_u`` is singular at an iterate.
    """
    tol = _check_positive("tol", tol)
    maxiter = _check_int("maxiter", maxiter, 1)
    U = problem._U(guess, lam)
    if getattr(problem, "sparse", False):
        return _solve_sparse(problem, lam, U, tol, maxiter)
    n = problem.n
    step = 0.0  # no step taken yet
    res = float("inf")
    for it in range(maxiter + 1):
        r, J = problem.jacobian_U(U)
        res = float(np.max(np.abs(r)))
        if not np.isfinite(res):
            break
        if res <= tol:
            return U[:n].copy()
        if it == maxiter:
            break
        Ju = J[:, :n]
        try:
            lu_ok = np.linalg.cond(Ju) < 1e14
        except np.linalg.LinAlgError:
            lu_ok = False
        if not lu_ok:
            raise SingularJacobianError(f"solve at {problem.lam_name} = {lam:g}", res, it,
                                        step, reason="stopped: R_u is singular")
        du = np.linalg.solve(Ju, -r)
        step = float(np.max(np.abs(du)))
        U[:n] += du
        if not np.all(np.isfinite(U)):
            break
    raise ConvergenceError(f"solve at {problem.lam_name} = {lam:g}", res, min(it, maxiter), step)


def _solve_sparse(problem: Problem, lam, U, tol, maxiter):
    """:func:`solve` on the sparse engine: ``R_u`` from the tape's sparse Jacobian,
    factorised by SuperLU at every iterate (singular: a pivot below 1e-14 times the
    largest entry, the threshold of the bordered kernels)."""
    import scipy.sparse as sp
    from ._sparse import RCOND_SINGULAR, factorize
    n = problem.n
    indptr, indices = problem.tape.jac_pattern()
    keep = indices < n
    rows = np.repeat(np.arange(n), np.diff(indptr))[keep]
    cols = indices[keep]
    step = 0.0
    res = float("inf")
    it = 0
    for it in range(maxiter + 1):
        r, data = problem.tape.jacobian_sparse(U)
        res = float(np.max(np.abs(r)))
        if not np.isfinite(res):
            break
        if res <= tol:
            return U[:n].copy()
        if it == maxiter:
            break
        Ju = sp.csc_matrix((data[keep], (rows, cols)), shape=(n, n))
        lu, rc = factorize(Ju)
        if lu is None or rc < RCOND_SINGULAR:
            raise SingularJacobianError(f"solve at {problem.lam_name} = {lam:g}", res, it,
                                        step, reason="stopped: R_u is singular")
        du = lu.solve(-r)
        step = float(np.max(np.abs(du)))
        U[:n] += du
        if not np.all(np.isfinite(U)):
            break
    raise ConvergenceError(f"solve at {problem.lam_name} = {lam:g}", res, min(it, maxiter), step)
