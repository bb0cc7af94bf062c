"""Tracing a function written with numpy operations into a tape.

A function ``f(x_0, ..., x_{m-1}) -> (y_0, ..., y_{p-1})`` written with numpy
ufuncs and operators is run once on :class:`Tracer` objects; each operation
appends a node to a :class:`Tape`. The tape is plain data (integer opcodes,
argument indices, constants) that the compiled kernels of
:mod:`continuation._kernels` evaluate at any Taylor order, so the Python
interpreter never runs per coefficient.

Array code
----------
The inputs reach the function as a :class:`SeriesArray` (an object array of
tracers), so a residual may be written as numpy array code; it then runs
unchanged on float arrays, on arrays of :class:`~continuation.taylor.Taylor`
series (:meth:`Taylor.array`) and on tracers. Supported:

* indexing, slicing, slice assignment (``r[1:] += u[:-1]``) into an object
  array: ``np.zeros_like(u)``, ``u.copy()``, ``np.empty(n, dtype=object)``,
  ``np.zeros(n, dtype=object)`` (not ``np.zeros(n)``: a float array cannot
  hold series);
* operators and the ufuncs ``add subtract multiply divide power negative
  positive square reciprocal absolute sqrt cbrt exp expm1 log log1p log2 log10
  sin cos tan arcsin arccos arctan arctan2 hypot sinh cosh tanh deg2rad radians
  rad2deg degrees`` (with
  ``out=``, and ``.sum()``/``np.add.reduce``-style reductions of ``+``, ``*``);
* ``A @ u``, ``u @ A``, ``np.dot(A, u)``, ``np.matmul`` with a constant float
  matrix ``A`` (zero entries cost nothing, unit entries no product); a
  ``scipy.sparse`` matrix as ``u @ A.T`` (scipy's own ``A @ u`` rejects object
  arrays);
* ``np.concatenate stack hstack vstack column_stack append insert delete pad``
  (modes ``constant edge wrap reflect symmetric``) ``roll flip fliplr flipud
  reshape ravel transpose swapaxes moveaxis squeeze expand_dims atleast_1d
  atleast_2d copy take split array_split tile repeat broadcast_to diag diagonal
  block triu tril zeros_like ones_like empty_like full_like shape ndim size``;
* ``np.diff sum cumsum mean average trace dot inner outer tensordot kron einsum
  convolve correlate`` (linear) and ``np.prod cumprod cross polyval``;
* ``np.where(mask, a, b)`` with a constant mask (from indices or parameters);
* ``np.linalg.norm(x)`` (Euclidean/Frobenius: ``sqrt(sum(x * x))``, not
  analytic at ``x = 0``).

Any other numpy function met with a series raises
:class:`UnsupportedFunctionError` (an
:class:`~flexkin.errors.InputTypeError`) naming the function and what to
write instead: functions that compare values (``np.sort``, ``np.argmax``,
``np.max``, ``np.maximum``, ``np.clip``, ``np.floor``, ``<`` ...) have no
place in an analytic residual; ``np.linalg.solve``/``inv`` run on float
matrices only (precompute with a constant matrix, or add the solution to the
unknowns). Under the hood every array operation records scalar nodes, one per
element (a product with a constant matrix, one per nonzero).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _kernels as K
from ._seriesops import (SUPPORTED_NAMES, SeriesArray, SeriesOps,  # noqa: F401
                         UnsupportedFunctionError, series_array)
from .errors import TaylorDomainError
from ..errors import FlexkinError, InputError, InputTypeError


class _Builder:
    def __init__(self):
        self.ops: list[int] = []
        self.ia: list[int] = []
        self.ib: list[int] = []
        self.ic: list[int] = []
        self.pc: list[float] = []
        self.consts: dict[float, int] = {}
        self.memo: dict[tuple, int] = {}
        self.label: str | None = None       # composite function being traced
        self.labels: dict[int, str] = {}    # node -> composite function it belongs to

    def add(self, op, a=0, b=0, c=0, p=0.0) -> int:
        if self.label is not None:
            self.labels[len(self.ops)] = self.label
        self.ops.append(op)
        self.ia.append(a)
        self.ib.append(b)
        self.ic.append(c)
        self.pc.append(float(p))
        return len(self.ops) - 1


class Tracer(SeriesOps):
    """A value being traced: an index into the tape under construction."""

    __slots__ = ("_b", "i")
    _kernel_primitives = True

    def __init__(self, builder: _Builder, index: int):
        self._b = builder
        self.i = index

    def _new(self, op, a=0, b=0, c=0, p=0.0):
        key = (op, a, b, c, p)
        memo = self._b.memo
        j = memo.get(key)
        if j is None:
            j = self._b.add(op, a, b, c, p)
            memo[key] = j
        return Tracer(self._b, j)

    def _lift(self, value):
        b = self._b
        j = b.consts.get(value)
        if j is None:
            j = b.add(K.CONST, p=value)
            b.consts[value] = j
        return Tracer(b, j)

    def _composite(self, name, build):
        b = self._b
        if b.label is not None:  # the outermost composite names the error
            return build()
        b.label = name
        try:
            return build()
        finally:
            b.label = None

    def _check(self, other):
        if other._b is not self._b:
            raise InputError("cannot combine values from two different traces")

    def _unary(self, op, p=0.0):
        return self._new(op, self.i, p=p)

    def _binary(self, op, other):
        self._check(other)
        return self._new(op, self.i, other.i)

    def _ternary(self, op, b, c):
        self._check(b)
        self._check(c)
        return self._new(op, self.i, b.i, c.i)

    def _pair(self, op):
        key = ("pair", op, self.i)
        memo = self._b.memo
        j = memo.get(key)
        if j is None:
            j = self._b.add(op, self.i)
            partner = self._b.add(K.PARTNER, j)
            self._b.ic[j] = partner
            memo[key] = j
        return Tracer(self._b, j), Tracer(self._b, self._b.ic[j])

    def __repr__(self):
        return f"Tracer(node {self.i})"


@dataclass(frozen=True)
class Tape:
    """A traced function: nodes in evaluation order, inputs first.

    Attributes
    ----------
    ops, ia, ib, ic : (n_nodes,) int64 arrays
        Opcode and argument node indices of every node.
    pc : (n_nodes,) float64 array
        Constant operand of every node.
    n_in : int
        Number of inputs (nodes ``0 .. n_in - 1``).
    out : (n_out,) int64 array
        Node index of each output.
    labels : tuple of (node, name) pairs
        Nodes that belong to a composite function (``arcsin``, ``hypot``, ...),
        so that a failure there names the function the user called.
    """

    ops: np.ndarray
    ia: np.ndarray
    ib: np.ndarray
    ic: np.ndarray
    pc: np.ndarray
    n_in: int
    out: np.ndarray
    names: tuple = field(default=())
    labels: tuple = field(default=())

    @property
    def n_nodes(self) -> int:
        return int(self.ops.shape[0])

    @property
    def n_out(self) -> int:
        return int(self.out.shape[0])

    def args(self):
        """The arrays passed to the kernels, in kernel order."""
        return self.ops, self.ia, self.ib, self.ic, self.pc

    def domain_error(self, node: int, T=None) -> TaylorDomainError:
        """The typed error for a kernel failure at ``node``.

        ``T``, the kernel's coefficient array, tells an overflow (a non-finite
        coefficient left at ``node``) from a domain error.
        """
        op = int(self.ops[node])
        if op == K.PARTNER:
            op = int(self.ops[self.ia[node]])
        name = K.OP_NAMES.get(op, str(op))
        label = dict(self.labels).get(int(node))
        if T is not None and not np.all(np.isfinite(T[node])):
            msg = K.OVERFLOW_MESSAGE
        else:
            msg = K.DOMAIN_MESSAGES.get(op, f"{name} is not analytic here")
        if label is not None:
            return TaylorDomainError(label, K.composite_message(label, name, msg))
        return TaylorDomainError(name, msg)

    def _inputs(self, x):
        x = np.ascontiguousarray(x, dtype=float)
        if x.shape != (self.n_in,):
            raise InputError(f"`x` must have shape ({self.n_in},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise InputError(f"`x` must be finite, got {x}")
        return x

    def values(self, x) -> np.ndarray:
        """Outputs at inputs ``x`` (order 0)."""
        x = self._inputs(x)
        T = np.zeros((self.n_nodes, 1))
        r = np.empty(self.n_out)
        f = K.eval_values(T, *self.args(), self.n_in, self.out, x, r)
        if f >= 0:
            raise self.domain_error(f)
        return r

    def jacobian(self, x):
        """Outputs and their Jacobian ``(n_out, n_in)`` at ``x``."""
        x = self._inputs(x)
        T = np.zeros((self.n_nodes, 2))
        G = np.empty((self.n_nodes, self.n_in))
        r = np.empty(self.n_out)
        J = np.empty((self.n_out, self.n_in))
        f = K.eval_jacobian(T, G, *self.args(), self.n_in, self.out, x, r, J)
        if f >= 0:
            raise self.domain_error(f)
        return r, J

    # --- sparse Jacobians (the protocol of the sparse engine, continuation._sparse) ---------
    def _node_pattern(self):
        """``(ptr, col)``: the dependency set of every node (computed once, cached)."""
        cached = self.__dict__.get("_node_pattern_cache")
        if cached is None:
            cached = K.node_pattern(self.ops, self.ia, self.ib, np.int64(self.n_in))
            object.__setattr__(self, "_node_pattern_cache", cached)
        return cached

    def jac_pattern(self):
        """CSR structure ``(indptr, indices)`` of ``d out / d in``, shape ``(n_out, n_in)``.

        Structural: an entry is present when the output depends on the input
        through the operations of the tape (entries that vanish at some point,
        e.g. ``x * y`` at ``y = 0``, are kept). Column indices are sorted per row.
        Computed once by propagating dependency sets through the nodes (cost the
        number of nonzeros of all node gradients) and cached.
        """
        cached = self.__dict__.get("_jac_pattern_cache")
        if cached is None:
            ptr, col = self._node_pattern()
            lens = ptr[self.out + 1] - ptr[self.out]
            indptr = np.zeros(self.n_out + 1, dtype=np.int64)
            np.cumsum(lens, out=indptr[1:])
            idx = np.concatenate([col[ptr[o]:ptr[o + 1]] for o in self.out]) if self.n_out \
                else np.zeros(0, dtype=np.int64)
            cached = (indptr, np.ascontiguousarray(idx, dtype=np.int64))
            object.__setattr__(self, "_jac_pattern_cache", cached)
        return cached

    def jacobian_sparse(self, x):
        """Outputs and the Jacobian's values aligned with :meth:`jac_pattern` at ``x``.

        Cost: the nonzeros of the node gradients (no dense ``(n_nodes, n_in)``
        array). Raises :class:`TaylorDomainError` outside the domain.

        Returns
        -------
        r : (n_out,) ndarray
        data : (nnz,) ndarray
            ``scipy.sparse.csr_array((data, indices, indptr), (n_out, n_in))``
            is the Jacobian.
        """
        x = self._inputs(x)
        ptr, col = self._node_pattern()
        optr, _ = self.jac_pattern()
        T = np.zeros((self.n_nodes, 1))
        val = np.empty(col.shape[0])
        r = np.empty(self.n_out)
        data = np.empty(int(optr[-1]))
        f = K.eval_jacobian_sparse(T, *self.args(), np.int64(self.n_in), self.out, ptr, col, val,
                                   optr, x, r, data, False)
        if f >= 0:
            raise self.domain_error(f)
        return r, data

    def sweep(self, order: int) -> "TapeSweep":
        """A reusable :class:`TapeSweep` for the ANM recurrence up to ``order``."""
        return TapeSweep(self, order)

    def series(self, coeffs) -> np.ndarray:
        """Output Taylor coefficients for input coefficients ``coeffs`` (K+1, n_in).

        Raises :class:`TaylorDomainError` where an operation is not analytic or
        a coefficient overflows (no NaN or infinity is returned).
        """
        coeffs = checked_coeffs(coeffs, self.n_in)
        order = coeffs.shape[0] - 1
        T = np.zeros((self.n_nodes, order + 1))
        T[: self.n_in] = coeffs.T
        f = K.eval_series(T, *self.args(), self.n_in, order)
        if f >= 0:
            raise self.domain_error(f, T)
        return T[self.out].T.copy()


class TapeSweep:
    """The ANM recurrence on a :class:`Tape`, order by order (compiled; no dense arrays).

    ``begin(U0)`` evaluates order 0 and the sparse node gradients at ``U0``;
    ``rhs(k)`` the outputs' order-``k`` coefficients with the inputs' order-``k``
    coefficient zero (the right-hand side of the ANM at order ``k``);
    ``set_input(k, Uk)`` sets that coefficient and adds its linear part (the node
    gradients times ``Uk``, O(nonzeros)) to every node. The protocol of
    :mod:`continuation._sparse`.

    Parameters
    ----------
    tape : Tape
    order : int
        Highest order ``K`` (the coefficient array is ``(n_nodes, K + 1)``).
    """

    def __init__(self, tape: Tape, order: int):
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
            raise InputError(f"`order` must be an integer >= 1, got {order!r}")
        self.tape = tape
        self.order = int(order)
        self._args = tape.args()
        self.ptr, self.col = tape._node_pattern()
        self.optr, _ = tape.jac_pattern()
        self.T = np.zeros((tape.n_nodes, self.order + 1))
        self.val = np.empty(self.col.shape[0])
        self.r = np.empty(tape.n_out)
        self.data = np.empty(int(self.optr[-1]))
        self._w = np.empty(tape.n_out)
        self._rhs_done = 0

    def domain_error(self, node: int) -> TaylorDomainError:
        """The typed error of a failure at ``node`` (a status ``>= 0``)."""
        return self.tape.domain_error(int(node), self.T)

    def _fail(self, node):
        err = self.tape.domain_error(int(node))
        err.node = int(node)
        return err

    def begin(self, U0):
        """Order 0 and the Jacobian values at ``U0``: ``(r, data)`` (views reused by the
        next call). Raises :class:`TaylorDomainError` (attribute ``node``) where the
        residual or a gradient is not defined or not finite."""
        x = self.tape._inputs(U0)
        f = K.eval_jacobian_sparse(self.T, *self._args, np.int64(self.tape.n_in), self.tape.out,
                                   self.ptr, self.col, self.val, self.optr, x, self.r, self.data,
                                   True)
        if f >= 0:
            raise self._fail(f)
        self._rhs_done = 0
        return self.r, self.data

    def rhs(self, k: int) -> np.ndarray:
        """``(n_out,)`` outputs' order-``k`` coefficients with the order-``k`` input zero."""
        f = K.sweep_rhs(self.T, *self._args, np.int64(self.tape.n_in), self.tape.out,
                        np.int64(k), self._w)
        if f >= 0:
            raise self._fail(f)
        self._rhs_done = k
        return self._w

    def set_input(self, k: int, Uk):
        """Set the inputs' order-``k`` coefficient and make every node's consistent."""
        if self._rhs_done != k:
            self.rhs(k)
        K.sweep_set_input(self.T, self.ptr, self.col, self.val, np.int64(self.tape.n_in),
                          np.int64(k), np.ascontiguousarray(Uk, dtype=float))
        self._rhs_done = 0


def checked_coeffs(coeffs, n_in: int) -> np.ndarray:
    """``coeffs`` as a float array of shape ``(K+1, n_in)`` of finite input Taylor
    coefficients (``InputError`` otherwise): the check of every tape's ``series``."""
    coeffs = np.asarray(coeffs, dtype=float)
    if coeffs.ndim != 2 or coeffs.shape[1] != n_in or coeffs.shape[0] < 1:
        raise InputError(f"`coeffs` must have shape (K+1, {n_in}), got {coeffs.shape}")
    if not np.all(np.isfinite(coeffs)):
        raise InputError("`coeffs` must be finite")
    return coeffs


def trace(func, n_in: int, *, call=None) -> Tape:
    """Trace ``func`` into a :class:`Tape`.

    Parameters
    ----------
    func : callable
        Called as ``call(inputs)`` (default ``func(*inputs)``) with ``inputs``
        a :class:`SeriesArray` of ``n_in`` :class:`Tracer` objects; must return
        a scalar or a sequence/array of them (plain numbers are allowed and
        become constants). See the module docstring for the numpy functions
        it may use.
    n_in : int
        Number of inputs.
    call : callable, optional
        How to call ``func`` with the array of tracers.

    Raises
    ------
    UnsupportedFunctionError
        ``func`` called a numpy function that cannot run on series (the
        message names it and what to write instead).
    InputTypeError
        A value cannot become a tracer operation (``float(x)``, ``math.*``,
        storing a tracer into a float array, a library routine that accepts
        float arrays only).
    """
    b = _Builder()
    tracers = [Tracer(b, b.add(K.INPUT)) for _ in range(n_in)]
    inputs = series_array(tracers)  # the caller may write into it: `tracers` stays intact
    try:
        result = call(inputs) if call is not None else func(*inputs)
    except FlexkinError:
        raise
    except (TypeError, ValueError) as e:
        if "dtype('O')" in str(e) or "dtype=object" in str(e) or "type object" in str(e):
            raise InputTypeError(
                f"a function called by the traced function does not accept an array of "
                f"traced values (an object array): {e}. Use the numpy functions listed in "
                f"continuation.tape (a scipy.sparse matrix A: write u @ A.T, which scipy "
                f"leaves to the array of traced values, not A @ u)") from e
        raise
    if isinstance(result, SeriesOps) or np.isscalar(result):
        result = [result]
    outs = []
    for k, y in enumerate(list(np.ravel(np.asarray(result, dtype=object)))):
        if isinstance(y, Tracer):
            if y._b is not b:
                raise InputError(f"output {k} comes from another trace")
            outs.append(y.i)
        elif isinstance(y, (int, float, np.floating, np.integer)) and not isinstance(y, bool):
            outs.append(tracers[0]._lift(float(y)).i if n_in else b.add(K.CONST, p=float(y)))
        else:
            raise InputTypeError(f"output {k} of the traced function is {type(y).__name__}, "
                            "expected a number or a value computed from the inputs")
    as_arr = lambda v, t: np.asarray(v, dtype=t)  # noqa: E731
    return Tape(as_arr(b.ops, np.int64), as_arr(b.ia, np.int64), as_arr(b.ib, np.int64),
                as_arr(b.ic, np.int64), as_arr(b.pc, np.float64), n_in,
                as_arr(outs, np.int64), labels=tuple(sorted(b.labels.items())))
