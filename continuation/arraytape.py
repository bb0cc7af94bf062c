"""Array-level tapes: a residual traced one numpy operation at a time.

:func:`trace_array` runs a function once on an :class:`ArrayTracer`, an object
that stands for a whole array of traced values (shape ``(m,)``, ``()`` or a
2-D grid) and records every numpy operation as ONE node of an
:class:`ArrayTape`:

* an elementwise operation (``u * v``, ``lam * np.exp(u)``, ``np.sin(u)``,
  with numpy broadcasting of scalars such as ``lam`` and of constant arrays)
  is one node of ``size`` rows, evaluated at every Taylor order by one
  compiled loop over its elements (:func:`continuation._array_kernels.node_block`,
  the opcode dispatched once per node, the coefficients of an order contiguous
  over the elements): O(size * k) per order, with the scalar tape's formulas
  (bit-identical values) and domain checks;
* a product with a constant matrix (``A @ u``, ``np.dot(A, u)``, ``u @ A.T``
  with ``A`` a float array or any ``scipy.sparse`` matrix, also ``A_sparse @
  u``), ``np.sum``/``mean``/``trace``/``cumsum`` and ``np.linalg.norm``'s sum
  are one *linear* node (rows of a constant sparse matrix): O(nnz) per order;
* indexing, slicing, slice assignment (``r[1:-1] = ...``, ``r[1:] += u[:-1]``),
  ``reshape``/``ravel``/``transpose``, ``np.concatenate``, ``stack``,
  ``pad`` (every mode), ``roll``, ``flip``, ``where`` (constant mask) and the
  other shape functions create no node at all: a tracer is an integer array of
  row indices, and these functions rearrange it. ``np.diff`` is subtraction of
  shifted slices.

The Jacobian is computed by sparse forward mode over the rows
(:mod:`continuation._array_kernels`): its structure
(:meth:`ArrayTape.jac_pattern`) once from the graph, its values at a point in
O(nonzeros of the row gradients) (:meth:`ArrayTape.jacobian_sparse`). The tape
implements the tape protocol of the sparse engine (``n_in``, ``n_out``,
``jac_pattern``, ``values``, ``jacobian_sparse``, ``series``, ``sweep``) and
the dense methods of :class:`continuation.tape.Tape` (``jacobian``), and
converts to a scalar :class:`~continuation.tape.Tape` (:meth:`ArrayTape.to_tape`).

Supported: the operators and the ufuncs of the scalar tape (``add subtract
multiply divide power negative positive square reciprocal absolute sqrt cbrt
exp expm1 log log1p log2 log10 sin cos tan arcsin arccos arctan arctan2 hypot
sinh cosh tanh deg2rad radians rad2deg degrees``, ``matmul``, ``np.add.reduce``,
``out=`` into a traced array), with constant operands (numbers, float arrays;
a power's exponent one number); the numpy functions ``concatenate stack hstack
vstack column_stack block append insert delete pad (constant with one value,
edge, wrap, reflect, symmetric) roll flip fliplr flipud reshape ravel transpose
swapaxes moveaxis squeeze expand_dims atleast_1d atleast_2d copy take split
array_split tile repeat broadcast_to diag diagonal triu tril where zeros_like
ones_like empty_like (zeros) full_like shape ndim size sum mean average cumsum
diff trace dot inner outer linalg.norm`` (:data:`ARRAY_FUNCTIONS`) and the
methods ``reshape ravel flatten transpose T squeeze sum mean cumsum dot trace
copy``. Zero entries of a constant operand (a dense matrix, a vector in
``u.dot(c)``) are skipped, stored entries of a ``scipy.sparse`` matrix are
kept (a structural entry of the Jacobian, as in the scalar tape).

Scalar code (``x, y = u``, ``u[i]`` in a Python loop) works: ``u[i]`` is a
tracer of shape ``()`` and its operations are nodes of one row, so a loop
costs Python time per element at tracing but evaluates like the array form.

Anything else (``np.prod``, ``np.convolve``, ``np.einsum``, comparisons, ...)
raises :class:`~continuation.tape.UnsupportedFunctionError` naming the
function; :class:`~continuation.problem.Problem` with ``tape="auto"`` then
traces the residual into the scalar tape instead, which supports more
functions.
"""

from __future__ import annotations

import numbers
from bisect import bisect_right

import numpy as np

from . import _array_kernels as AK
from . import _kernels as K
from ._seriesops import (_BRANCHING, _HINTS, SeriesOps, UnsupportedFunctionError, _issparse,
                         _np_name, _ufunc_hint, _ufunc_name)
from .errors import TaylorDomainError
from .tape import Tape, checked_coeffs
from ..errors import FlexkinError, InputError, InputTypeError

__all__ = ["ArrayTape", "ArraySweep", "ArrayTracer", "trace_array", "ARRAY_FUNCTIONS"]

_I64 = np.int64


class _Builder:
    """Rows of the tape under construction, appended one node (block) at a time."""

    def __init__(self, n_in: int):
        self.n_rows = n_in
        self.chunks = []          # (ops, ia, ib, ic, pc) arrays per node, in row order
        self.lin = []             # (first row, counts per row, lidx, lval) of linear nodes
        self.nodes = [(0, n_in, None)]  # (start row, op, label) per node; the inputs first
        self.label: str | None = None
        self.labels: list[tuple[int, str]] = []  # (start row of a node, composite label)
        self.consts: dict[float, int] = {}
        self.pairs: dict[tuple, tuple] = {}
        self.pending = ([], [], [], [], [])  # rows of one element, not yet in a chunk

    def scalar(self, op, a, b=0, c=0, p=0.0) -> int:
        """Append one row (the fast path of scalar code: ``u[i]`` in a loop)."""
        r = self.n_rows
        ops, ia, ib, ic, pc = self.pending
        ops.append(op)
        ia.append(a)
        ib.append(b)
        ic.append(c)
        pc.append(p)
        self._node(r, op)
        self.n_rows += 1
        return r

    def flush(self):
        if self.pending[0]:
            ops, ia, ib, ic, pc = self.pending
            self.chunks.append((np.asarray(ops, _I64), np.asarray(ia, _I64),
                                np.asarray(ib, _I64), np.asarray(ic, _I64),
                                np.asarray(pc, dtype=float)))
            self.pending = ([], [], [], [], [])

    def block(self, op, ia, ib=None, ic=None, pc=0.0):
        """Append ``size`` rows of opcode ``op`` (arrays of argument rows); first row."""
        # copies: the argument arrays may be views of a tracer's rows, which slice
        # assignment changes later
        self.flush()
        ia = np.array(ia, dtype=_I64)
        m = ia.shape[0]
        start = self.n_rows
        ops = np.full(m, op, dtype=_I64)
        ib = np.zeros(m, _I64) if ib is None else np.array(ib, dtype=_I64)
        ic = np.zeros(m, _I64) if ic is None else np.array(ic, dtype=_I64)
        pc = np.broadcast_to(np.asarray(pc, dtype=float), (m,))
        self.chunks.append((ops, ia, ib, ic, pc))
        self._node(start, op)
        self.n_rows += m
        return start

    def linear(self, counts, lidx, lval):
        """Append ``len(counts)`` linear rows; row r takes ``counts[r]`` entries."""
        self.flush()
        m = counts.shape[0]
        start = self.n_rows
        z = np.zeros(m, _I64)
        self.chunks.append((np.full(m, AK.LINEAR, _I64), z, z, z, np.zeros(m)))
        self.lin.append((start, np.array(counts, dtype=_I64), np.array(lidx, dtype=_I64),
                         np.array(lval, dtype=float)))
        self._node(start, AK.LINEAR)
        self.n_rows += m
        return start

    def _node(self, start, op):
        self.nodes.append((start, op, self.label))
        if self.label is not None:
            self.labels.append((start, self.label))

    def const(self, value: float) -> int:
        value = float(value)
        j = self.consts.get(value)
        if j is None:
            j = self.scalar(K.CONST, 0, p=value)
            self.consts[value] = j
        return j

    def const_rows(self, values) -> np.ndarray:
        """Rows holding the constants ``values`` (any shape), one node."""
        v = np.asarray(values, dtype=float)
        if v.size == 1:
            return np.full(v.shape, self.const(v.flat[0]), dtype=_I64)
        start = self.block(K.CONST, np.zeros(v.size, _I64), pc=v.ravel())
        return np.arange(start, start + v.size, dtype=_I64).reshape(v.shape)


def _is_const_array(x) -> bool:
    return isinstance(x, np.ndarray) and x.dtype.kind in "biuf"


def _fresh(method):
    """Operators that may return ``self`` (``u + 0``, ``u * 1``) return a copy:
    a tracer is mutable (slice assignment), like the array it stands for."""
    def wrapped(self, *args):
        r = method(self, *args)
        return r.copy() if r is self else r
    wrapped.__name__ = method.__name__
    wrapped.__doc__ = method.__doc__
    return wrapped


class ArrayTracer(SeriesOps):
    """An array of traced values: an integer array of tape rows.

    Behaves like a float numpy array of shape :attr:`shape` under operators,
    ufuncs, indexing, slice assignment and the numpy functions listed in
    :data:`ARRAY_FUNCTIONS`.
    """

    __slots__ = ("_b", "rows")
    __array_priority__ = 1000.0
    _kernel_primitives = True

    def __init__(self, builder: _Builder, rows: np.ndarray):
        self._b = builder
        self.rows = rows

    # --- array protocol ------------------------------------------------------------
    @property
    def shape(self):
        return self.rows.shape

    @property
    def ndim(self):
        return self.rows.ndim

    @property
    def size(self):
        return self.rows.size

    @property
    def dtype(self):
        return np.dtype(object)

    @property
    def T(self):
        return self._new_rows(self.rows.T)

    def __len__(self):
        if self.rows.ndim == 0:
            raise TypeError("len() of a 0-d traced value")
        return self.rows.shape[0]

    def __iter__(self):
        if self.rows.ndim == 0:
            raise TypeError("iteration over a 0-d traced value")
        for i in range(self.rows.shape[0]):
            yield self[i]

    def __repr__(self):
        return f"ArrayTracer(shape={self.shape})"

    def _new_rows(self, rows) -> "ArrayTracer":
        return ArrayTracer(self._b, np.asarray(rows, dtype=_I64))

    def __getitem__(self, key):
        if type(key) is int:  # the fast path of scalar code
            return ArrayTracer(self._b, np.asarray(self.rows[key]))
        if isinstance(key, ArrayTracer) or (isinstance(key, tuple) and any(
                isinstance(k, ArrayTracer) for k in key)):
            raise InputTypeError("a traced value cannot be used as an index: " + _BRANCHING)
        r = self.rows[key]
        return ArrayTracer(self._b, r if isinstance(r, np.ndarray) else np.asarray(r, _I64))

    def __setitem__(self, key, value):
        self.rows[key] = self._b_rows(value)

    def copy(self):
        return ArrayTracer(self._b, self.rows.copy())

    def reshape(self, *shape, order="C"):
        if len(shape) == 1 and isinstance(shape[0], (tuple, list)):
            shape = tuple(shape[0])
        return ArrayTracer(self._b, self.rows.reshape(shape, order=order))

    def ravel(self, order="C"):
        return ArrayTracer(self._b, self.rows.ravel(order=order))

    flatten = ravel

    def transpose(self, *axes):
        return ArrayTracer(self._b, self.rows.transpose(*axes))

    def squeeze(self, axis=None):
        return ArrayTracer(self._b, self.rows.squeeze(axis))

    def sum(self, axis=None, keepdims=False):
        return _sum(self, axis, keepdims)

    def mean(self, axis=None, keepdims=False):
        return _mean(self, axis, keepdims)

    def dot(self, other):
        return _matmul(self, other)

    def cumsum(self, axis=None):
        return _cumsum(self, axis)

    def trace(self):
        return _sum(ArrayTracer(self._b, np.diagonal(self.rows)), None, False)

    def tolist(self):
        if self.rows.ndim == 0:
            return self
        return [e.tolist() for e in self]

    def item(self):
        if self.rows.size != 1:
            raise InputError("only a traced value of size 1 converts to a scalar")
        return ArrayTracer(self._b, self.rows.reshape(()))

    # --- conversion of operands ------------------------------------------------------
    def _b_rows(self, x) -> np.ndarray:
        """Rows standing for ``x``: a tracer, a number, a constant or object array."""
        if isinstance(x, ArrayTracer):
            self._check(x)
            return x.rows
        if isinstance(x, SeriesOps):
            raise InputTypeError(f"cannot combine a {type(x).__name__} with an array-tape "
                                 "traced value")
        if isinstance(x, np.ndarray) and x.dtype == object or isinstance(x, (list, tuple)):
            arr = x if isinstance(x, np.ndarray) else np.asarray(x, dtype=object)
            flat = arr.ravel()
            if any(isinstance(e, ArrayTracer) and e.ndim > 0 for e in flat):
                parts = [self._b_rows(e) for e in flat]
                return np.stack(parts).reshape(arr.shape + parts[0].shape)
            rows = np.empty(arr.size, _I64)
            for j, e in enumerate(flat):
                rows[j] = self._b_rows(e).reshape(())
            return rows.reshape(arr.shape)
        if _is_real_like(x):
            return np.asarray(self._b.const(float(np.asarray(x))), _I64)
        raise InputTypeError(f"cannot use a {type(x).__name__} as an array of traced values")

    def _as(self, x) -> "ArrayTracer":
        return x if isinstance(x, ArrayTracer) else ArrayTracer(self._b, self._b_rows(x))

    def _check(self, other):
        if other._b is not self._b:
            raise InputError("cannot combine values from two different traces")

    # --- SeriesOps primitives --------------------------------------------------------
    def _lift(self, value):
        return ArrayTracer(self._b, np.asarray(self._b.const(value), _I64))

    def _composite(self, name, build):
        b = self._b
        if b.label is not None:
            return build()
        b.label = name
        try:
            return build()
        finally:
            b.label = None

    def _coerce(self, other):
        if type(other) is float or type(other) is int:
            return None
        if isinstance(other, ArrayTracer):
            self._check(other)
            return other
        if isinstance(other, SeriesOps):
            return NotImplemented
        if isinstance(other, np.ndarray) and other.ndim == 0 and other.dtype.kind in "biuf":
            return None
        if isinstance(other, numbers.Real) and not isinstance(other, bool):
            return None
        if isinstance(other, np.ndarray) and other.dtype == object:
            return self._as(other)
        return NotImplemented

    def _unary(self, op, p=0.0):
        rows = self.rows
        if rows.ndim == 0 and isinstance(p, float):
            return ArrayTracer(self._b, np.array(self._b.scalar(op, int(rows), p=p)))
        shape = rows.shape
        if not np.isscalar(p):
            p = np.asarray(p, dtype=float)
            shape = np.broadcast_shapes(shape, p.shape)
            rows = np.broadcast_to(rows, shape)
            p = np.broadcast_to(p, shape).ravel()
        start = self._b.block(op, np.ascontiguousarray(rows).ravel(), pc=p)
        return ArrayTracer(self._b, np.arange(start, start + rows.size, dtype=_I64).reshape(shape))

    def _broadcast(self, *others):
        rows = [self.rows] + [o.rows for o in others]
        if all(r.size == 1 and r.ndim == rows[0].ndim for r in rows):
            return rows[0].shape, [r.ravel() for r in rows]
        try:
            bs = np.broadcast_arrays(*rows)
        except ValueError as e:
            raise InputError(f"operands could not be broadcast together with shapes "
                             f"{[r.shape for r in rows]}") from e
        return bs[0].shape, [np.ascontiguousarray(r).ravel() for r in bs]

    def _binary(self, op, other):
        self._check(other)
        if self.rows.ndim == 0 and other.rows.ndim == 0:
            return ArrayTracer(self._b, np.array(self._b.scalar(op, int(self.rows),
                                                                int(other.rows))))
        shape, (a, b) = self._broadcast(other)
        start = self._b.block(op, a, b)
        return ArrayTracer(self._b, np.arange(start, start + a.size, dtype=_I64).reshape(shape))

    def _ternary(self, op, b, c):
        self._check(b)
        self._check(c)
        shape, (ra, rb, rc) = self._broadcast(b, c)
        start = self._b.block(op, ra, rb, rc)
        return ArrayTracer(self._b, np.arange(start, start + ra.size, dtype=_I64).reshape(shape))

    def _pair(self, op):
        key = (op, self.rows.shape, self.rows.tobytes())
        hit = self._b.pairs.get(key)
        if hit is None:
            m = self.rows.size
            start = self._b.n_rows
            prim = np.arange(start, start + m, dtype=_I64)
            self._b.block(op, np.ascontiguousarray(self.rows).ravel(), ic=prim + m)
            self._b.block(K.PARTNER, prim)
            hit = self._b.pairs[key] = (prim.reshape(self.rows.shape),
                                        (prim + m).reshape(self.rows.shape))
        return ArrayTracer(self._b, hit[0].copy()), ArrayTracer(self._b, hit[1].copy())

    def _constant_term(self):
        raise InputTypeError("the constant term of a traced value is not known at tracing")

    # --- operators with constant arrays -------------------------------------------------
    def _with_array(self, other, kind):
        c = np.asarray(other, dtype=float)
        if kind == "add":
            return self._unary(K.ADDC, c)
        if kind == "sub":
            return self._unary(K.ADDC, -c)
        if kind == "rsub":
            return self._unary(K.RSUBC, c)
        if kind == "mul":
            return self._unary(K.MULC, c)
        if kind == "div":
            if np.any(c == 0):
                raise ZeroDivisionError("division of a series by the number 0")
            return self._unary(K.MULC, 1.0 / c)
        if kind == "rdiv":
            return self._unary(K.RDIVC, c)
        if kind == "pow":
            flat = c.ravel()
            if flat.size and np.all(flat == flat[0]):
                shape = np.broadcast_shapes(self.shape, c.shape)
                return ArrayTracer(self._b, np.broadcast_to(self.rows, shape).copy()) ** float(
                    flat[0])
            raise UnsupportedFunctionError(
                "np.power", "an array of different constant exponents is not supported by the "
                "array tape: write one power per exponent, or use tape='scalar'")
        # rpow: a constant base array > 0
        if not np.all(c > 0):
            raise TaylorDomainError(
                "power", f"the base of a power with a series exponent must be > 0, got {c}")
        return (self * np.log(c)).exp()

    def _op(kind, base):  # noqa: N805 - a class-body helper
        def method(self, other):
            if type(other) is float or type(other) is ArrayTracer:
                return base(self, other)
            if _is_const_array(other) and other.ndim > 0:
                return self._with_array(other, kind)
            if isinstance(other, (list, tuple)):
                other = np.asarray(other, dtype=object)
                if all(_is_real_like(e) for e in other.flat):
                    return self._with_array(other.astype(float), kind)
                return getattr(self, base.__name__)(self._as(other))
            return base(self, other)
        method.__name__ = base.__name__
        return _fresh(method)

    __add__ = _op("add", SeriesOps.__add__)
    __radd__ = _op("add", SeriesOps.__radd__)
    __sub__ = _op("sub", SeriesOps.__sub__)
    __rsub__ = _op("rsub", SeriesOps.__rsub__)
    __mul__ = _op("mul", SeriesOps.__mul__)
    __rmul__ = _op("mul", SeriesOps.__rmul__)
    __truediv__ = _op("div", SeriesOps.__truediv__)
    __rtruediv__ = _op("rdiv", SeriesOps.__rtruediv__)
    __pow__ = _op("pow", SeriesOps.__pow__)
    __rpow__ = _op("rpow", SeriesOps.__rpow__)
    del _op
    __pos__ = _fresh(SeriesOps.__pos__)

    def arctan2(self, x):
        if not isinstance(x, SeriesOps):
            x = self._as(x)
        return SeriesOps.arctan2(self, x)

    def _rarctan2(self, y):
        return self._as(y).arctan2(self)

    def hypot(self, other):
        if not isinstance(other, SeriesOps) and not _is_real_like(other):
            other = self._as(other)
        return SeriesOps.hypot(self, other)

    def __matmul__(self, other):
        return _matmul(self, other)

    def __rmatmul__(self, other):
        return _matmul(other, self)

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        out = kwargs.pop("out", None)
        name = ufunc.__name__
        if method == "reduce" and name == "add" and not {*kwargs} - {"axis", "keepdims"}:
            result = _sum(self._as(inputs[0]), kwargs.get("axis", 0),
                          kwargs.get("keepdims", False))
        elif method != "__call__" or kwargs:
            raise UnsupportedFunctionError(
                f"{_ufunc_name(ufunc)}.{method}" if method != "__call__" else _ufunc_name(ufunc),
                "only plain calls of the supported ufuncs (and np.add.reduce) run on the array "
                "tape" + (f"; keyword arguments {sorted(kwargs)} are not supported" if kwargs
                          else ""))
        elif name == "matmul":
            result = _matmul(*inputs)
        else:
            attr = SeriesOps._UFUNCS.get(name)
            if attr is None:
                raise UnsupportedFunctionError(_ufunc_name(ufunc), _ufunc_hint(name))
            if len(inputs) == 1:
                result = getattr(self._as(inputs[0]), attr)()
            else:
                a, b = inputs
                if isinstance(a, ArrayTracer):
                    result = getattr(a, attr)(b)
                elif isinstance(b, ArrayTracer) and not (isinstance(a, np.ndarray)
                                                         and a.dtype == object):
                    result = getattr(b, SeriesOps._REFLECTED[name])(a)
                else:  # an object array of traced values on the left
                    result = getattr(self._as(a), attr)(b)
        if out is not None:
            target = out[0] if isinstance(out, tuple) else out
            if not isinstance(target, ArrayTracer):
                raise InputTypeError("out= of a ufunc on traced values must be a traced array "
                                     "(create it with np.zeros_like(u))")
            target[...] = result
            return target
        return result

    def __array_function__(self, func, types, args, kwargs):
        impl = ARRAY_FUNCTIONS.get(func)
        if impl is None:
            name = getattr(func, "__name__", "")
            raise UnsupportedFunctionError(
                _np_name(func), (_HINTS.get(name) or "it is not supported by the array tape")
                + "; the array tape supports " + ", ".join(sorted(_names())) + " (Problem's "
                "tape='scalar' supports more)")
        return impl(self._b, *args, **kwargs)


def _is_real_like(x) -> bool:
    if isinstance(x, bool):
        return False
    if isinstance(x, numbers.Real):
        return True
    return isinstance(x, np.ndarray) and x.ndim == 0 and x.dtype.kind in "biuf"


# =====================================================================================
# numpy functions on tracers
# =====================================================================================
def _tracer_in(*xs):
    for x in xs:
        if isinstance(x, ArrayTracer):
            return x
        if isinstance(x, (list, tuple)) or (isinstance(x, np.ndarray) and x.dtype == object):
            t = _tracer_in(*list(np.asarray(x, dtype=object).flat) if isinstance(
                x, np.ndarray) else x)
            if t is not None:
                return t
    return None


def _R(b, x) -> np.ndarray:
    """Rows of ``x`` (a tracer, a number, a constant array, a nested sequence)."""
    if isinstance(x, ArrayTracer):
        return x.rows
    if _is_const_array(x) or _is_real_like(x):
        return b.const_rows(x)
    if isinstance(x, (list, tuple)):
        parts = [_R(b, e) for e in x]
        if not parts:
            return np.zeros(0, _I64)
        return np.stack(np.broadcast_arrays(*parts)) if len({p.shape for p in parts}) > 1 \
            else np.stack(parts)
    if isinstance(x, np.ndarray) and x.dtype == object:
        return _R(b, x.tolist()) if x.ndim else _R(b, x[()])
    raise InputTypeError(f"cannot use a {type(x).__name__} as an array of traced values")


def _W(b, rows):
    if isinstance(rows, (list, tuple)):
        return [_W(b, r) for r in rows]
    return ArrayTracer(b, np.asarray(rows, dtype=_I64))


def _seq(b, xs):
    return [_R(b, x) for x in xs]


def _f_concatenate(b, arrays, axis=0, out=None, dtype=None, casting="same_kind"):
    _no(out is not None or dtype is not None, "np.concatenate", "out=/dtype=")
    return _W(b, np.concatenate(_seq(b, arrays), axis=axis))


def _simple_seq(np_func):
    def impl(b, arrays, *args, **kwargs):
        return _W(b, np_func(_seq(b, arrays), *args, **kwargs))
    return impl


def _simple(np_func):
    def impl(b, a, *args, **kwargs):
        return _W(b, np_func(_R(b, a), *args, **kwargs))
    return impl


def _info(np_func):
    def impl(b, a, *args, **kwargs):
        return np_func(_R(b, a), *args, **kwargs)
    return impl


def _no(cond, name, what):
    if cond:
        raise UnsupportedFunctionError(name, f"{what} is not supported on traced values")


def _f_append(b, arr, values, axis=None):
    return _W(b, np.append(_R(b, arr), _R(b, values), axis=axis))


def _f_insert(b, arr, obj, values, axis=None):
    return _W(b, np.insert(_R(b, arr), obj, _R(b, values), axis=axis))


def _f_pad(b, array, pad_width, mode="constant", **kwargs):
    rows = _R(b, array)
    if mode == "constant":
        cv = kwargs.pop("constant_values", 0.0)
        _no(bool(kwargs), "np.pad", f"keyword arguments {sorted(kwargs)}")
        cvs = np.asarray(cv, dtype=float)
        if cvs.size != 1:
            raise UnsupportedFunctionError(
                "np.pad", "constant_values must be one number on the array tape (pad twice "
                "for different values)")
        marked = np.pad(rows + 1, pad_width, mode="constant", constant_values=0)
        marked -= 1
        marked[marked < 0] = b.const(cvs.ravel()[0])
        return _W(b, marked)
    if mode in ("edge", "wrap", "reflect", "symmetric"):
        return _W(b, np.pad(rows, pad_width, mode=mode, **kwargs))
    raise UnsupportedFunctionError(
        "np.pad", f"mode={mode!r} is not supported on traced values; the supported modes are: "
        "constant, edge, wrap, reflect, symmetric")


def _fill_zero(b, rows_marked):
    rows_marked -= 1
    rows_marked[rows_marked < 0] = b.const(0.0)
    return _W(b, rows_marked)


def _f_diag(b, v, k=0):
    rows = _R(b, v)
    if rows.ndim == 1:
        return _fill_zero(b, np.diag(rows + 1, k))
    return _W(b, np.diag(rows, k))


def _f_triu(b, m, k=0):
    return _fill_zero(b, np.triu(_R(b, m) + 1, k))


def _f_tril(b, m, k=0):
    return _fill_zero(b, np.tril(_R(b, m) + 1, k))


def _f_where(b, condition, x=None, y=None):
    if x is None or y is None:
        raise UnsupportedFunctionError(
            "np.where", "only np.where(mask, a, b) with a constant mask is supported; "
            "np.where(x) finds nonzeros, which " + _BRANCHING)
    if _tracer_in(condition) is not None:
        raise UnsupportedFunctionError("np.where", "the mask must be a constant array of "
                                       "booleans, not computed from series: " + _BRANCHING)
    return _W(b, np.where(np.asarray(condition, dtype=bool), _R(b, x), _R(b, y)))


def _f_like(value):
    def impl(b, a, dtype=None, order="K", subok=True, shape=None, **kw):
        rows = _R(b, a)
        return _W(b, np.full(rows.shape if shape is None else shape, b.const(value), _I64))
    return impl


def _f_full_like(b, a, fill_value, dtype=None, order="K", subok=True, shape=None):
    rows = _R(b, a)
    shape = rows.shape if shape is None else shape
    if isinstance(fill_value, ArrayTracer):
        return _W(b, np.broadcast_to(fill_value.rows, shape).copy())
    return _W(b, np.full(shape, b.const(float(fill_value)), _I64))


def _lin_rows(b, groups_idx, groups_val=None):
    """A linear node whose row ``i`` sums ``groups_idx[i, :]`` (2-D: equal counts)."""
    m, L = groups_idx.shape
    counts = np.full(m, L, _I64)
    vals = np.ones(m * L) if groups_val is None else np.ascontiguousarray(groups_val).ravel()
    start = b.linear(counts, np.ascontiguousarray(groups_idx).ravel(), vals)
    return np.arange(start, start + m, dtype=_I64)


def _norm_axis(axis, ndim, name):
    if axis is None:
        return None
    if isinstance(axis, (tuple, list)):
        raise UnsupportedFunctionError(name, "a tuple of axes is not supported on the array "
                                       "tape (reduce one axis at a time)")
    ax = int(axis)
    if not -ndim <= ax < ndim:
        raise InputError(f"axis {axis} is out of bounds for an array of dimension {ndim}")
    return ax % ndim


def _sum(x, axis=None, keepdims=False, **kw):
    _no(any(v is not None for v in kw.values()), "np.sum", f"keyword arguments {sorted(kw)}")
    b = x._b
    rows = x.rows
    ax = _norm_axis(axis, rows.ndim, "np.sum")
    if ax is None:
        out = _lin_rows(b, rows.reshape(1, -1)).reshape(())
        if keepdims:
            out = out.reshape((1,) * rows.ndim)
        return ArrayTracer(b, out)
    moved = np.moveaxis(rows, ax, -1)
    out = _lin_rows(b, moved.reshape(-1, moved.shape[-1])).reshape(moved.shape[:-1])
    if keepdims:
        out = np.expand_dims(out, ax)
    return ArrayTracer(b, out)


def _mean(x, axis=None, keepdims=False):
    ax = _norm_axis(axis, x.ndim, "np.mean")
    count = x.size if ax is None else x.shape[ax]
    if count == 0:
        raise InputError("mean of an empty array of traced values")
    return _sum(x, axis, keepdims) / float(count)


def _f_sum(b, a, axis=None, dtype=None, out=None, keepdims=False, initial=None, where=None):
    _no(dtype is not None or out is not None or initial is not None or where is not None,
        "np.sum", "dtype=/out=/initial=/where=")
    return _sum(_W(b, _R(b, a)), axis, keepdims)


def _f_mean(b, a, axis=None, dtype=None, out=None, keepdims=False, where=None):
    _no(dtype is not None or out is not None or where is not None, "np.mean",
        "dtype=/out=/where=")
    return _mean(_W(b, _R(b, a)), axis, keepdims)


def _cumsum(x, axis=None):
    b = x._b
    rows = x.rows.ravel() if axis is None else x.rows
    ax = 0 if axis is None else _norm_axis(axis, rows.ndim, "np.cumsum")
    moved = np.moveaxis(rows, ax, -1)
    flat = moved.reshape(-1, moved.shape[-1])
    M, L = flat.shape
    if L == 0:
        return ArrayTracer(b, rows.copy())
    # row (i, j) = row (i, j - 1) + x[i, j]: two entries a row, rows in order (i, j)
    start = b.n_rows
    out = np.arange(start, start + M * L, dtype=_I64).reshape(M, L)
    counts = np.full((M, L), 2, _I64)
    counts[:, 0] = 1
    idx = np.empty((M, L, 2), _I64)
    idx[:, :, 0] = np.concatenate([np.zeros((M, 1), _I64), out[:, :-1]], axis=1)
    idx[:, :, 1] = flat
    keep = np.ones((M, L, 2), bool)
    keep[:, 0, 0] = False
    b.linear(counts.ravel(), idx[keep], np.ones(int(keep.sum())))
    res = np.moveaxis(out.reshape(moved.shape), -1, ax)
    return ArrayTracer(b, res)


def _f_cumsum(b, a, axis=None, dtype=None, out=None):
    _no(dtype is not None or out is not None, "np.cumsum", "dtype=/out=")
    return _cumsum(_W(b, _R(b, a)), axis)


def _f_diff(b, a, n=1, axis=-1, prepend=np._NoValue, append=np._NoValue):
    x = _W(b, _R(b, a))
    ax = _norm_axis(axis, x.ndim, "np.diff")
    parts = []
    if prepend is not np._NoValue:
        p = _R(b, prepend)
        shape = list(x.shape)
        shape[ax] = 1
        parts.append(np.broadcast_to(p, shape) if p.ndim == 0 else p)
    parts.append(x.rows)
    if append is not np._NoValue:
        p = _R(b, append)
        shape = list(x.shape)
        shape[ax] = 1
        parts.append(np.broadcast_to(p, shape) if p.ndim == 0 else p)
    if len(parts) > 1:
        x = _W(b, np.concatenate(parts, axis=ax))
    if n < 0:
        raise InputError(f"order of np.diff must be non-negative, got {n}")
    for _ in range(int(n)):
        hi = [slice(None)] * x.ndim
        lo = [slice(None)] * x.ndim
        hi[ax] = slice(1, None)
        lo[ax] = slice(None, -1)
        x = x[tuple(hi)] - x[tuple(lo)]
    return x


def _f_trace(b, a, offset=0, axis1=0, axis2=1, dtype=None, out=None):
    _no(dtype is not None or out is not None, "np.trace", "dtype=/out=")
    return _sum(_W(b, np.diagonal(_R(b, a), offset, axis1, axis2)), -1, False)


def _f_norm(b, x, ord=None, axis=None, keepdims=False):
    if ord not in (None, 2, "fro"):
        raise UnsupportedFunctionError(
            "np.linalg.norm", f"only the Euclidean/Frobenius norm (ord=None) is supported "
            f"on series, got ord={ord!r}; write other norms with np.sum and np.sqrt")
    t = _W(b, _R(b, x))
    return np.sqrt(_sum(t * t, axis, keepdims))


def _f_dot(b, a, bb, out=None):
    _no(out is not None, "np.dot", "out=")
    return _matmul(a, bb)


def _f_inner(b, a, bb):
    ta, tb = _as_any(b, a), _as_any(b, bb)
    if isinstance(ta, ArrayTracer) and ta.ndim == 1 and np.ndim(tb) == 1:
        return _matmul(ta, tb)
    if isinstance(tb, ArrayTracer) and tb.ndim == 1 and np.ndim(ta) == 1:
        return _matmul(ta, tb)
    raise UnsupportedFunctionError("np.inner", "only 1-D operands are supported on the array "
                                   "tape")


def _f_outer(b, a, bb, out=None):
    _no(out is not None, "np.outer", "out=")
    ta = _as_any(b, a)
    tb = _as_any(b, bb)
    ra = ta.ravel() if isinstance(ta, ArrayTracer) else np.ravel(ta)
    rb = tb.ravel() if isinstance(tb, ArrayTracer) else np.ravel(tb)
    return ra[:, None] * rb[None, :] if isinstance(ra, ArrayTracer) else \
        rb[None, :] * ra[:, None]


def _as_any(b, x):
    if isinstance(x, ArrayTracer) or _is_const_array(x) or _is_real_like(x):
        return x
    if _tracer_in(x) is not None:
        return _W(b, _R(b, x))
    return np.asarray(x, dtype=float)


def _f_average(b, a, axis=None, weights=None, returned=False, keepdims=False):
    _no(returned, "np.average", "returned=True")
    x = _W(b, _R(b, a))
    if weights is None:
        return _mean(x, axis, keepdims)
    w = np.asarray(weights, dtype=float)
    if _tracer_in(weights) is not None:
        raise UnsupportedFunctionError("np.average", "weights must be constants")
    if axis is None:
        return _sum(x * w, None, keepdims) / float(w.sum())
    ax = _norm_axis(axis, x.ndim, "np.average")
    shape = [1] * x.ndim
    shape[ax] = -1
    return _sum(x * w.reshape(shape), ax, keepdims) / float(w.sum())


# --- products with constant matrices ----------------------------------------------------
def _csr(A):
    from scipy import sparse
    if _issparse(A):
        M = sparse.csr_matrix(A, copy=True)
        M.sum_duplicates()  # stored zeros stay: a structural entry, as in the scalar tape
        if M.dtype.kind not in "biuf":
            raise InputTypeError(f"a sparse matrix of dtype {M.dtype} cannot multiply traced "
                                 "values (a float matrix is expected)")
        return M.astype(float)
    A = np.asarray(A, dtype=float)
    return sparse.csr_matrix(A)  # zero entries are not stored


def _linear(A, X: ArrayTracer) -> ArrayTracer:
    """``A @ X``, ``A`` a constant 2-D matrix, ``X`` a 1-D or 2-D tracer: one linear node."""
    b = X._b
    M = _csr(A)
    m, k = M.shape
    rows = X.rows
    if rows.ndim not in (1, 2) or rows.shape[0] != k:
        raise InputError(f"matmul: the constant matrix has {k} columns and the traced array "
                         f"{rows.shape[0] if rows.ndim else 0} rows (shapes {M.shape} and "
                         f"{rows.shape})")
    counts = np.diff(M.indptr).astype(_I64)
    if rows.ndim == 1:
        start = b.linear(counts, rows[M.indices], M.data)
        return ArrayTracer(b, np.arange(start, start + m, dtype=_I64))
    c = rows.shape[1]
    # output (i, col) = sum_j A[i, j] X[j, col]; entries grouped by (i, col), j ascending
    ent_row = np.repeat(np.arange(m, dtype=_I64), counts)
    key = (ent_row[None, :] * c + np.arange(c, dtype=_I64)[:, None]).ravel()
    idx = rows[M.indices][:, :].T.ravel()           # (c, nnz) -> col-major groups
    val = np.broadcast_to(M.data, (c, M.nnz)).ravel()
    order = np.argsort(key, kind="stable")
    start = b.linear(np.repeat(counts, c), idx[order], val[order])
    return ArrayTracer(b, np.arange(start, start + m * c, dtype=_I64).reshape(m, c))


def _is_matrix_const(x) -> bool:
    return _is_const_array(x) or _issparse(x)


def _matmul(a, b_):
    ta = isinstance(a, ArrayTracer)
    tb = isinstance(b_, ArrayTracer)
    if not ta and not tb:
        t = _tracer_in(a, b_)
        if t is None:
            return np.matmul(a, b_)
        a = t._as(a) if _tracer_in(a) is not None else a
        b_ = t._as(b_) if _tracer_in(b_) is not None else b_
        return _matmul(a, b_)
    if isinstance(a, (list, tuple)) or (isinstance(a, np.ndarray) and a.dtype == object):
        a = (b_ if tb else None)._as(a) if _tracer_in(a) is not None else np.asarray(a, float)
        ta = isinstance(a, ArrayTracer)
    if isinstance(b_, (list, tuple)) or (isinstance(b_, np.ndarray) and b_.dtype == object):
        b_ = a._as(b_) if _tracer_in(b_) is not None else np.asarray(b_, float)
        tb = isinstance(b_, ArrayTracer)
    if ta and tb:
        a._check(b_)
        if a.ndim == 0 or b_.ndim == 0:
            raise InputError("matmul: input operand does not have enough dimensions")
        if a.ndim == 1 and b_.ndim == 1:
            return _sum(a * b_)
        if a.ndim == 2 and b_.ndim == 1:
            return _sum(a * b_[None, :], 1)
        if a.ndim == 1 and b_.ndim == 2:
            return _sum(a[:, None] * b_, 0)
        if a.ndim == 2 and b_.ndim == 2:
            return _sum(a[:, :, None] * b_[None, :, :], 1)
        raise UnsupportedFunctionError("np.matmul", "only 1-D and 2-D operands are supported "
                                       "on the array tape")
    if tb:  # constant @ tracer
        if not _is_matrix_const(a):
            raise InputTypeError(f"cannot multiply a {type(a).__name__} by traced values")
        nd = len(a.shape)
        if nd == 2 and b_.ndim in (1, 2):
            return _linear(a, b_)
        if nd == 1 and b_.ndim in (1, 2):
            r = _linear(np.asarray(a, float)[None, :], b_)
            return r.reshape(()) if b_.ndim == 1 else r.reshape(-1)
        raise UnsupportedFunctionError("np.matmul", "only 1-D and 2-D operands are supported "
                                       "on the array tape")
    # tracer @ constant
    if not _is_matrix_const(b_):
        raise InputTypeError(f"cannot multiply traced values by a {type(b_).__name__}")
    nd = len(b_.shape)
    bt = b_.T if _issparse(b_) else np.asarray(b_, float).T
    if nd == 2 and a.ndim == 1:
        return _linear(bt, a)
    if nd == 2 and a.ndim == 2:
        return _linear(bt, a.T).T
    if nd == 1 and a.ndim in (1, 2):
        r = _linear(np.asarray(b_, float)[None, :], a.T if a.ndim == 2 else a)
        return r.reshape(()) if a.ndim == 1 else r.reshape(-1)
    raise UnsupportedFunctionError("np.matmul", "only 1-D and 2-D operands are supported on "
                                   "the array tape")


_STRUCT_ONE = ("reshape", "ravel", "transpose", "squeeze", "expand_dims", "atleast_1d",
               "atleast_2d", "copy", "take", "split", "array_split", "tile", "repeat",
               "broadcast_to", "delete", "roll", "flip", "fliplr", "flipud", "moveaxis",
               "swapaxes", "diagonal")
_STRUCT_SEQ = ("stack", "hstack", "vstack", "column_stack", "block")

#: numpy function -> implementation ``(builder, *args, **kwargs)`` on the array tape.
ARRAY_FUNCTIONS = {
    **{getattr(np, n): _simple(getattr(np, n)) for n in _STRUCT_ONE},
    **{getattr(np, n): _simple_seq(getattr(np, n)) for n in _STRUCT_SEQ},
    **{getattr(np, n): _info(getattr(np, n)) for n in ("shape", "ndim", "size")},
    np.concatenate: _f_concatenate, np.append: _f_append, np.insert: _f_insert,
    np.pad: _f_pad, np.diag: _f_diag, np.triu: _f_triu, np.tril: _f_tril, np.where: _f_where,
    np.zeros_like: _f_like(0.0), np.empty_like: _f_like(0.0), np.ones_like: _f_like(1.0),
    np.full_like: _f_full_like, np.sum: _f_sum, np.mean: _f_mean, np.cumsum: _f_cumsum,
    np.diff: _f_diff, np.trace: _f_trace, np.dot: _f_dot, np.inner: _f_inner,
    np.outer: _f_outer, np.average: _f_average, np.linalg.norm: _f_norm,
}


def _names():
    return {("linalg." if f is np.linalg.norm else "") + f.__name__ for f in ARRAY_FUNCTIONS}


# =====================================================================================
# the tape
# =====================================================================================
class ArrayTape:
    """A function traced by :func:`trace_array`: rows in evaluation order, inputs first.

    Attributes
    ----------
    ops, ia, ib, ic : (n_rows,) int64 arrays
        Opcode (a scalar-kernel opcode, or ``LINEAR``) and argument rows of every row.
    pc : (n_rows,) float64 array
        Constant operand of every row.
    lptr, lidx, lval : int64, int64, float64 arrays
        The entries of the linear rows (CSR over all rows: row ``r`` sums
        ``lval[e] * row lidx[e]`` for ``e`` in ``lptr[r] .. lptr[r+1]``).
    n_in : int
        Number of inputs (rows ``0 .. n_in - 1``).
    out : (n_out,) int64 array
        Row of each output.
    node_start, node_op : int64 arrays
        First row and opcode of every array node (one per traced operation).
    """

    def __init__(self, ops, ia, ib, ic, pc, lptr, lidx, lval, n_in, out, node_start,
                 node_op, labels=()):
        self.ops, self.ia, self.ib, self.ic, self.pc = ops, ia, ib, ic, pc
        self.lptr, self.lidx, self.lval = lptr, lidx, lval
        self.n_in = int(n_in)
        self.out = out
        self.node_start = node_start
        self.node_op = node_op
        self.labels = tuple(labels)
        self._label_starts = [s for s, _ in self.labels]
        self._pattern = None
        self._plan = None

    # --- sizes ---------------------------------------------------------------------
    @property
    def n_rows(self) -> int:
        """Number of rows (scalar coefficients per order)."""
        return int(self.ops.shape[0])

    n_nodes = n_rows  # the size of a coefficient array, as Tape.n_nodes

    @property
    def n_array_nodes(self) -> int:
        """Number of array nodes (traced operations, inputs as one)."""
        return int(self.node_start.shape[0])

    @property
    def n_out(self) -> int:
        return int(self.out.shape[0])

    @property
    def n_linear_entries(self) -> int:
        return int(self.lidx.shape[0])

    def __repr__(self):
        return (f"ArrayTape(n_in={self.n_in}, n_out={self.n_out}, nodes={self.n_array_nodes}, "
                f"rows={self.n_rows}, linear entries={self.n_linear_entries})")

    def _kargs(self):
        return (self.ops, self.ia, self.ib, self.ic, self.pc, self.lptr, self.lidx, self.lval)

    def _nodes(self):
        """The node program of :func:`_array_kernels.sweep_nodes` (built once):
        ``(nop, nst, nsz, na, nb, nc, xptr, xsrc, n_rows, pc, lptr, lidx, lval)``."""
        if self._plan is None:
            nop = np.ascontiguousarray(self.node_op, dtype=_I64)
            nst = np.ascontiguousarray(self.node_start, dtype=_I64)
            nsz, na, nb, nc, xptr, xsrc, status = AK.plan_nodes(nop, nst, self.ia, self.ib,
                                                                self.ic, _I64(self.n_rows))
            if status >= 0:
                raise FlexkinError(f"array node {status}: its partner rows are not a "
                                   "contiguous run (an inconsistent tape)")
            self._plan = (nop, nst, nsz, na, nb, nc, xptr, xsrc, _I64(self.n_rows), self.pc,
                          self.lptr, self.lidx, self.lval)
        return self._plan

    @property
    def n_cols(self) -> int:
        """Columns of a coefficient array ``(K + 1, n_cols)``: the rows, then the
        gather columns of operands that are not contiguous runs."""
        return self.n_rows + int(self._nodes()[7].shape[0])

    # --- errors ----------------------------------------------------------------------
    def domain_error(self, row: int, T=None) -> TaylorDomainError:
        """The typed error for a failure at ``row`` (as :meth:`Tape.domain_error`);
        ``T``, if given, holds coefficients as ``(orders, n_cols)``: a row with a
        non-finite one is reported as an overflow."""
        row = int(row)
        op = int(self.ops[row])
        if op == K.PARTNER:
            op = int(self.ops[self.ia[row]])
        name = K.OP_NAMES.get(op, "linear combination" if op == AK.LINEAR else str(op))
        label = None
        j = bisect_right(self._label_starts, row) - 1
        if j >= 0:
            node = int(np.searchsorted(self.node_start, row, side="right") - 1)
            if self._label_starts[j] == int(self.node_start[node]):
                label = self.labels[j][1]
        if T is not None and not np.all(np.isfinite(T[:, row])):
            msg = K.OVERFLOW_MESSAGE
        else:
            msg = K.DOMAIN_MESSAGES.get(op, f"{name} is not analytic here")
        if label is not None:
            err = TaylorDomainError(label, K.composite_message(label, name, msg))
        else:
            err = TaylorDomainError(name, msg)
        err.node = row  # the failing row, as the scalar tape reports its node
        return err

    def _inputs(self, x):
        x = np.ascontiguousarray(x, dtype=float)
        if x.shape != (self.n_in,):
            raise InputError(f"`x` must have shape ({self.n_in},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise InputError(f"`x` must be finite, got {x}")
        return x

    # --- evaluation ------------------------------------------------------------------
    def _order0(self, x, C):
        C[0, : self.n_in] = x
        f = AK.sweep_nodes(C, *self._nodes(), _I64(0))
        if f >= 0:
            raise self.domain_error(f)

    def values(self, x) -> np.ndarray:
        """Outputs at inputs ``x`` (order 0)."""
        x = self._inputs(x)
        C = np.empty((1, self.n_cols))
        self._order0(x, C)
        return C[0, self.out]

    def series(self, coeffs) -> np.ndarray:
        """Output Taylor coefficients for input coefficients ``coeffs`` (K+1, n_in).

        Raises :class:`TaylorDomainError` where an operation is not analytic or
        a coefficient overflows (no NaN or infinity is returned).
        """
        coeffs = checked_coeffs(coeffs, self.n_in)
        order = coeffs.shape[0] - 1
        C = np.zeros((order + 1, self.n_cols))
        C[:, : self.n_in] = coeffs
        nodes = self._nodes()
        n_in, n_rows = _I64(self.n_in), _I64(self.n_rows)
        for k in range(order + 1):
            f = AK.sweep_nodes(C, *nodes, _I64(k))
            if f < 0:
                f = AK.first_nonfinite(C, n_in, n_rows, _I64(k))
            if f >= 0:
                raise self.domain_error(f, C[k:k + 1])
        return C[:, self.out]

    def _row_pattern(self):
        if self._pattern is None:
            gptr, gidx = AK.row_pattern(self.ops, self.ia, self.ib, self.lptr, self.lidx,
                                        self.n_in)
            counts = gptr[self.out + 1] - gptr[self.out]
            indptr = np.zeros(self.n_out + 1, _I64)
            np.cumsum(counts, out=indptr[1:])
            indices = np.empty(int(indptr[-1]), _I64)
            AK.gather_rows(gptr, gidx, gidx, self.out, indices)
            self._pattern = (gptr, gidx, indptr, indices)
        return self._pattern

    def jac_pattern(self):
        """CSR structure ``(indptr, indices)`` of d out / d in, shape (n_out, n_in).

        Structural (from the graph: an entry that is zero at some point is still
        there), column indices sorted per row; computed once and cached.
        """
        _, _, indptr, indices = self._row_pattern()
        return indptr, indices

    def _gradients(self, C):
        gptr, gidx, _, _ = self._row_pattern()
        gval = np.zeros(gidx.shape[0])
        f = AK.row_gradients(C[0], *self._kargs(), gptr, gidx, gval, self.n_in)
        if f >= 0:
            raise self.domain_error(f)
        return gval

    def _out_data(self, gval):
        gptr, gidx, indptr, _ = self._row_pattern()
        data = np.empty(int(indptr[-1]))
        AK.gather_rows(gptr, gidx, gval, self.out, data)
        return data

    def jacobian_sparse(self, x):
        """Outputs and the Jacobian's values aligned with :meth:`jac_pattern` at ``x``.

        Raises :class:`TaylorDomainError` off the domain (also where the value
        exists but the derivative does not: ``sqrt`` at 0).
        """
        x = self._inputs(x)
        C = np.empty((1, self.n_cols))
        self._order0(x, C)
        gval = self._gradients(C)
        return C[0, self.out], self._out_data(gval)

    def jacobian_csr(self, x):
        """Outputs and the Jacobian as a ``scipy.sparse.csr_matrix`` (n_out, n_in)."""
        from scipy import sparse
        r, data = self.jacobian_sparse(x)
        indptr, indices = self.jac_pattern()
        return r, sparse.csr_matrix((data, indices, indptr), shape=(self.n_out, self.n_in))

    def jacobian(self, x):
        """Outputs and the dense Jacobian ``(n_out, n_in)`` at ``x`` (as :meth:`Tape.jacobian`)."""
        r, J = self.jacobian_csr(x)
        return r, J.toarray()

    def sweep(self, K_: int) -> "ArraySweep":
        """A reusable :class:`ArraySweep` for the ANM recurrence up to order ``K_``."""
        return ArraySweep(self, K_)

    # --- conversion --------------------------------------------------------------------
    def to_tape(self) -> Tape:
        """The same function as a scalar :class:`~continuation.tape.Tape`.

        Elementwise rows become nodes as they are; a linear row becomes one
        ``MULC`` per entry (none for a unit coefficient, ``NEG`` for -1)
        summed left to right, the nodes the scalar tracer records for a product
        with a constant matrix. For the dense compiled engine (small problems).
        """
        n = self.n_rows
        ops, ia, ib, ic, pc = [], [], [], [], []
        node = np.empty(n, _I64)

        def add(op, a=0, b=0, c=0, p=0.0):
            ops.append(op)
            ia.append(a)
            ib.append(b)
            ic.append(c)
            pc.append(p)
            return len(ops) - 1

        # rows of composite functions (arcsin, hypot, ...): their nodes keep the label
        row_label = {}
        ends = list(self.node_start[1:]) + [n]
        for start, label in self.labels:
            j = int(np.searchsorted(self.node_start, start))
            for r in range(start, int(ends[j])):
                row_label[r] = label
        labels = {}
        deferred_partner = {}
        for r in range(n):
            first = len(ops)
            op = int(self.ops[r])
            if op == AK.LINEAR:
                acc = None
                for e in range(self.lptr[r], self.lptr[r + 1]):
                    s, w = int(node[self.lidx[e]]), float(self.lval[e])
                    t = s if w == 1.0 else add(K.NEG, s) if w == -1.0 else add(K.MULC, s, p=w)
                    acc = t if acc is None else add(K.ADD, acc, t)
                node[r] = add(K.CONST, p=0.0) if acc is None else acc
            elif op == K.PARTNER:
                node[r] = deferred_partner.pop(r)
            elif op in (K.SIN, K.SINH, K.TAN, K.TANH):
                j = add(op, int(node[self.ia[r]]))
                node[r] = j
                partner = add(K.PARTNER, j)
                ic[j] = partner
                deferred_partner[int(self.ic[r])] = partner
            elif r < self.n_in:
                node[r] = add(K.INPUT)
            else:
                node[r] = add(op, int(node[self.ia[r]]), int(node[self.ib[r]]),
                              int(node[self.ic[r]]), float(self.pc[r]))
            label = row_label.get(r)
            if label is not None:
                labels.update(dict.fromkeys(range(first, len(ops)), label))
                if op == K.PARTNER:
                    labels[int(node[r])] = label
        as_arr = lambda v, t: np.asarray(v, dtype=t)  # noqa: E731
        return Tape(as_arr(ops, _I64), as_arr(ia, _I64), as_arr(ib, _I64), as_arr(ic, _I64),
                    as_arr(pc, np.float64), self.n_in, node[self.out].astype(_I64),
                    labels=tuple(sorted(labels.items())))


class ArraySweep:
    """The ANM recurrence of an :class:`ArrayTape`, order by order (tape protocol).

    ``begin(U0)`` evaluates order 0 and the row gradients at ``U0``;
    ``rhs(k)`` the order-``k`` outputs with the inputs' order-``k``
    coefficient zero; ``set_input(k, Uk)`` sets it and updates every row's
    order-``k`` coefficient by its gradient (no second sweep; called without
    ``rhs(k)`` before it, or twice, it sweeps order ``k`` itself first).
    """

    def __init__(self, tape: ArrayTape, K_: int):
        if isinstance(K_, bool) or not isinstance(K_, (int, np.integer)) or K_ < 0:
            raise InputError(f"`K` must be an integer >= 0, got {K_!r}")
        self.tape = tape
        self.K = int(K_)
        #: the coefficients, one row per order: ``C[k, r]`` (see :mod:`._array_kernels`)
        self.C = np.zeros((self.K + 1, tape.n_cols))
        self.gval = None
        self._k_set = -1
        self._base_k = -1  # the order whose column holds the zero-input coefficients

    @property
    def T(self) -> np.ndarray:
        """The coefficients as ``(n_cols, K + 1)`` (a transposed view of :attr:`C`)."""
        return self.C.T

    def begin(self, U0):
        """Order 0 and the Jacobian values at ``U0``: ``(r, data)`` as
        :meth:`ArrayTape.jacobian_sparse`; raises :class:`TaylorDomainError`."""
        tape = self.tape
        U0 = tape._inputs(U0)
        self._base_k = -1
        C = self.C
        tape._order0(U0, C)
        f = AK.first_nonfinite(C, _I64(tape.n_in), _I64(tape.n_rows), _I64(0))
        if f >= 0:
            raise tape.domain_error(f, C[:1])
        self.gval = tape._gradients(C)
        if not np.all(np.isfinite(self.gval)):
            raise TaylorDomainError("jacobian", K.OVERFLOW_MESSAGE)
        self._k_set = 0
        if self.K >= 1:  # order 1 with a zero order-1 input is 0 in every row
            C[1] = 0.0
            self._base_k = 1
        return C[0, tape.out], tape._out_data(self.gval)

    def _check_k(self, k, need):
        if self.gval is None:
            raise InputError("call begin(U0) before rhs/set_input")
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= self.K:
            raise InputError(f"`k` must be an integer in [1, {self.K}], got {k!r}")
        if k - 1 > self._k_set:
            raise InputError(f"order {k} needs the inputs' coefficients up to {k - 1} set "
                             f"(set up to {self._k_set})")

    def rhs(self, k) -> np.ndarray:
        """The order-``k`` output coefficients with the order-``k`` input zero."""
        self._check_k(k, 1)
        tape = self.tape
        k = int(k)
        C = self.C
        C[k, : tape.n_in] = 0.0
        f = AK.sweep_nodes(C, *tape._nodes(), _I64(k))
        if f < 0:
            f = AK.first_nonfinite(C, _I64(tape.n_in), _I64(tape.n_rows), _I64(k))
        if f >= 0:
            raise tape.domain_error(f, C[k:k + 1])
        self._k_set = k - 1
        self._base_k = k
        return C[k, tape.out]

    def set_input(self, k, Uk):
        """Set the inputs' order-``k`` coefficient to ``Uk`` and every row's with it."""
        self._check_k(k, 1)
        tape = self.tape
        Uk = np.ascontiguousarray(Uk, dtype=float)
        if Uk.shape != (tape.n_in,):
            raise InputError(f"`Uk` must have shape ({tape.n_in},), got {Uk.shape}")
        k = int(k)
        if self._base_k != k:  # the zero-input coefficients of order k first
            self.rhs(k)
        gptr, gidx, _, _ = tape._row_pattern()
        AK.add_gradient_order(self.C, tape.ops, gptr, gidx, self.gval, tape.n_in, k, Uk,
                              tape._nodes()[7])
        self._k_set = k
        self._base_k = -1

    def domain_error(self, status) -> TaylorDomainError:
        """The error for a failing row ``status`` (begin and rhs raise it themselves)."""
        return self.tape.domain_error(int(status))


def trace_array(func, n_in: int, *, call=None) -> ArrayTape:
    """Trace ``func`` into an :class:`ArrayTape`.

    Parameters
    ----------
    func : callable
        Called as ``call(x)`` with ``x`` an :class:`ArrayTracer` of shape
        ``(n_in,)`` (default ``func(*x)``, one 0-d tracer per input); returns
        a traced value, a number or a (nested) sequence/array of them, ravelled
        to the outputs.
    n_in : int
        Number of inputs.
    call : callable, optional
        How to call ``func`` with the traced input array.

    Raises
    ------
    UnsupportedFunctionError
        ``func`` called a numpy function that the array tape does not support.
    InputTypeError
        A value cannot become a traced operation (``float(x)``, ``math.*``,
        storing a traced value into a float array).
    """
    if isinstance(n_in, bool) or not isinstance(n_in, (int, np.integer)) or n_in < 0:
        raise InputError(f"`n_in` must be an integer >= 0, got {n_in!r}")
    n_in = int(n_in)
    b = _Builder(n_in)
    x = ArrayTracer(b, np.arange(n_in, dtype=_I64))
    try:
        result = call(x) if call is not None else func(*x)
    except FlexkinError:
        raise
    except (TypeError, ValueError) as e:
        raise InputTypeError(
            f"the traced function does not run on array-tape traced values: {e}. Use the "
            f"numpy functions listed in continuation.arraytape") from e
    rows = _output_rows(b, result)
    return _finish(b, n_in, rows)


def _output_rows(b, y) -> np.ndarray:
    if isinstance(y, ArrayTracer):
        if y._b is not b:
            raise InputError("an output comes from another trace")
        return y.rows.ravel()
    if isinstance(y, SeriesOps):
        raise InputTypeError(f"an output of the traced function is a {type(y).__name__}, "
                             "not a value of this trace")
    if _is_real_like(y):
        return np.asarray([b.const(float(np.asarray(y)))], _I64)
    if _is_const_array(y):
        return b.const_rows(y).ravel()
    if isinstance(y, (list, tuple)) or (isinstance(y, np.ndarray) and y.dtype == object):
        items = list(y) if not isinstance(y, np.ndarray) else list(y.ravel())
        parts = [_output_rows(b, e) for e in items]
        return np.concatenate(parts) if parts else np.zeros(0, _I64)
    raise InputTypeError(f"an output of the traced function is {type(y).__name__}, expected "
                         "a number or a value computed from the inputs")


def _finish(b: _Builder, n_in: int, out_rows) -> ArrayTape:
    b.flush()
    n = b.n_rows
    ops = np.zeros(n, _I64)
    ia = np.zeros(n, _I64)
    ib = np.zeros(n, _I64)
    ic = np.zeros(n, _I64)
    pc = np.zeros(n)
    ops[:n_in] = K.INPUT
    r = n_in
    for cops, cia, cib, cic, cpc in b.chunks:
        m = cops.shape[0]
        ops[r:r + m] = cops
        ia[r:r + m] = cia
        ib[r:r + m] = cib
        ic[r:r + m] = cic
        pc[r:r + m] = cpc
        r += m
    counts = np.zeros(n, _I64)
    lidx_parts, lval_parts = [], []
    for start, cnt, lidx, lval in b.lin:
        counts[start:start + cnt.shape[0]] = cnt
        lidx_parts.append(lidx)
        lval_parts.append(lval)
    lptr = np.zeros(n + 1, _I64)
    np.cumsum(counts, out=lptr[1:])
    lidx = np.concatenate(lidx_parts) if lidx_parts else np.zeros(0, _I64)
    lval = np.concatenate(lval_parts) if lval_parts else np.zeros(0)
    node_start = np.asarray([s for s, _, _ in b.nodes], _I64)
    node_op = np.asarray([K.INPUT if i == 0 else op for i, (_, op, _) in enumerate(b.nodes)],
                         _I64)
    return ArrayTape(ops, ia, ib, ic, pc, lptr, lidx, lval, n_in,
                     np.ascontiguousarray(out_rows, dtype=_I64), node_start, node_op,
                     labels=b.labels)
