"""Elementary functions written once for every series-like type.

:class:`SeriesOps` maps Python operators and numpy ufuncs onto a handful of
primitives (``_unary``, ``_binary``, ``_const_op``, ``_pair``) that the concrete
classes implement: :class:`continuation.taylor.Taylor` computes coefficients
eagerly, :class:`continuation.tape.Tracer` records a tape. Composite functions
(``arcsin``, ``hypot``, integer powers, ...) are decomposed here, so both types
use the same formulas.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from . import _kernels as K
from .errors import TaylorDomainError
from ..errors import InputError, InputTypeError

# integer exponents up to this size use repeated squaring (valid for any sign
# of the base, O(log n) nodes); larger ones use the real power
_MAX_IPOW = 2 ** 31


def _is_real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) or (
        isinstance(x, np.ndarray) and x.ndim == 0 and np.issubdtype(x.dtype, np.floating)
    )


class SeriesOps:
    """Operators, numpy ufuncs and elementary functions for series-like objects."""

    __array_priority__ = 1000

    #: True for the types evaluated by the compiled kernels (Taylor, Tracer),
    #: which have the EXPM1, LOG1P and CBRT primitives; other subclasses get the
    #: composite formulas (exp - 1, log(1 + x), a sign-split real power).
    _kernel_primitives = False

    # --- primitives (implemented by subclasses) -----------------------------
    def _unary(self, op, p=0.0):  # pragma: no cover - abstract
        raise TypeError

    def _binary(self, op, other):  # pragma: no cover - abstract
        raise TypeError

    def _ternary(self, op, b, c):  # pragma: no cover - abstract
        raise TypeError

    def _pair(self, op):  # pragma: no cover - abstract
        """Return (primary, partner) for SIN/SINH/TAN/TANH."""
        raise TypeError

    def _lift(self, value):  # pragma: no cover - abstract
        """A constant of the same kind as ``self``."""
        raise TypeError

    def _composite(self, name, build):
        """Run ``build()``, which composes primitives; domain errors name ``name``.

        Subclasses make a failure inside a decomposed function (the ``sqrt`` of
        ``arcsin``, ...) report the function that was called.
        """
        return build()

    def _coerce(self, other):
        if isinstance(other, SeriesOps):
            return other
        if _is_real(other):
            return None
        return NotImplemented

    # --- arithmetic ----------------------------------------------------------
    def __add__(self, other):
        o = self._coerce(other)
        if o is NotImplemented:
            return NotImplemented
        if o is None:
            return self if other == 0 else self._unary(K.ADDC, float(other))
        return self._binary(K.ADD, o)

    __radd__ = __add__

    def __sub__(self, other):
        o = self._coerce(other)
        if o is NotImplemented:
            return NotImplemented
        if o is None:
            return self if other == 0 else self._unary(K.ADDC, -float(other))
        return self._binary(K.SUB, o)

    def __rsub__(self, other):
        o = self._coerce(other)
        if o is NotImplemented:
            return NotImplemented
        if o is None:
            return self._unary(K.RSUBC, float(other))
        return o._binary(K.SUB, self)

    def __neg__(self):
        return self._unary(K.NEG)

    def __pos__(self):
        return self

    def __mul__(self, other):
        o = self._coerce(other)
        if o is NotImplemented:
            return NotImplemented
        if o is None:
            if other == 1:
                return self
            return self._unary(K.MULC, float(other))
        if o is self:
            return self._unary(K.SQR)
        return self._binary(K.MUL, o)

    __rmul__ = __mul__

    def __truediv__(self, other):
        o = self._coerce(other)
        if o is NotImplemented:
            return NotImplemented
        if o is None:
            if other == 0:
                raise ZeroDivisionError("division of a series by the number 0")
            return self._unary(K.MULC, 1.0 / float(other))
        return self._binary(K.DIV, o)

    def __rtruediv__(self, other):
        o = self._coerce(other)
        if o is NotImplemented:
            return NotImplemented
        if o is None:
            return self._unary(K.RDIVC, float(other))
        return o._binary(K.DIV, self)

    def __pow__(self, other):
        o = self._coerce(other)
        if o is NotImplemented:
            return NotImplemented
        if o is not None:  # series ** series
            return self._composite("power", lambda: (o * self.log()).exp())
        p = float(other)
        if not math.isfinite(p):
            raise TaylorDomainError("power", f"the exponent must be finite, got {p}")
        if p.is_integer() and abs(p) <= _MAX_IPOW:
            return self._ipow(int(p))
        if p == 0.5:
            return self.sqrt()
        return self._unary(K.POW, p)

    def __rpow__(self, other):
        o = self._coerce(other)
        if o is NotImplemented:
            return NotImplemented
        if o is not None:
            return self._composite("power", lambda: (self * o.log()).exp())
        base = float(other)
        if not base > 0:
            raise TaylorDomainError(
                "power", f"the base of a power with a series exponent must be > 0, got {base}")
        return (self * float(np.log(base))).exp()

    def _ipow(self, n: int):
        if n == 0:
            return self._lift(1.0)
        if n < 0:
            # (1/x)^n, not 1/x^n: dividing by a high power amplifies rounding by up
            # to 2^n in the division recurrence; powers of 1/x do not cancel
            return (1.0 / self)._ipow(-n)
        result = None
        base = self
        while n:
            if n & 1:
                result = base if result is None else result * base
            n >>= 1
            if n:
                base = base._unary(K.SQR)
        return result

    # --- elementary functions --------------------------------------------------
    def sqrt(self):
        return self._unary(K.SQRT)

    def exp(self):
        return self._unary(K.EXP)

    def log(self):
        return self._unary(K.LOG)

    def log10(self):
        return self._composite("log10", lambda: self.log() * (1.0 / math.log(10.0)))

    def log2(self):
        return self._composite("log2", lambda: self.log() * (1.0 / math.log(2.0)))

    def expm1(self):
        if self._kernel_primitives:
            return self._unary(K.EXPM1)
        return self.exp() - 1.0

    def log1p(self):
        if self._kernel_primitives:
            return self._unary(K.LOG1P)
        return self._composite("log1p", lambda: (self + 1.0).log())

    def sin(self):
        return self._pair(K.SIN)[0]

    def cos(self):
        return self._pair(K.SIN)[1]

    def tan(self):
        return self._pair(K.TAN)[0]

    def sinh(self):
        return self._pair(K.SINH)[0]

    def cosh(self):
        return self._pair(K.SINH)[1]

    def tanh(self):
        return self._pair(K.TANH)[0]

    def _sqrt_one_minus_square(self):
        # sqrt(1 - x^2) as sqrt((1 - x)(1 + x)): no cancellation near |x| = 1
        return ((1.0 - self) * (1.0 + self)).sqrt()

    def arcsin(self):
        return self._composite(
            "arcsin", lambda: self._binary(K.ASIN, self._sqrt_one_minus_square()))

    def arccos(self):
        return self._composite(
            "arccos", lambda: self._binary(K.ACOS, self._sqrt_one_minus_square()))

    def arctan(self):
        q = self._unary(K.SQR) + 1.0
        return self._binary(K.ATAN, q)

    def arctan2(self, x):
        """``arctan2(self, x)``: the angle of the point ``(x, self)``."""
        if not isinstance(x, SeriesOps):
            x = self._lift(float(x))
        q = self._unary(K.SQR) + x._unary(K.SQR)
        return self._ternary(K.ATAN2, x, q)

    def _rarctan2(self, y):
        return self._lift(float(y)).arctan2(self)

    def hypot(self, other):
        if not isinstance(other, SeriesOps):
            other = float(other)
            return self._composite("hypot", lambda: (self._unary(K.SQR) + other * other).sqrt())
        return self._composite(
            "hypot", lambda: (self._unary(K.SQR) + other._unary(K.SQR)).sqrt())

    def square(self):
        return self._unary(K.SQR)

    def deg2rad(self):
        return self * (math.pi / 180.0)

    def rad2deg(self):
        return self * (180.0 / math.pi)

    def reciprocal(self):
        return self._unary(K.RDIVC, 1.0)

    def __abs__(self):
        return self._unary(K.ABS)

    absolute = __abs__

    def cbrt(self):
        """Real cube root (any sign; not analytic at 0)."""
        if self._kernel_primitives:
            return self._unary(K.CBRT, 1.0 / 3.0)
        p = 1.0 / 3.0
        return self._unary(K.POW, p) if self._constant_term() > 0 else -((-self)._unary(K.POW, p))

    def _constant_term(self) -> float:  # pragma: no cover - abstract
        raise InputTypeError("the constant term of this object is not known")

    # --- numpy interoperability -------------------------------------------------
    _UFUNCS = {
        "add": "__add__", "subtract": "__sub__", "multiply": "__mul__",
        "true_divide": "__truediv__", "divide": "__truediv__", "power": "__pow__",
        "negative": "__neg__", "positive": "__pos__", "sqrt": "sqrt", "exp": "exp",
        "log": "log", "log10": "log10", "log2": "log2", "expm1": "expm1", "log1p": "log1p",
        "sin": "sin", "cos": "cos", "tan": "tan", "sinh": "sinh", "cosh": "cosh",
        "tanh": "tanh", "arcsin": "arcsin", "arccos": "arccos", "arctan": "arctan",
        "arctan2": "arctan2", "hypot": "hypot", "square": "square", "absolute": "__abs__",
        "reciprocal": "reciprocal", "cbrt": "cbrt", "deg2rad": "deg2rad", "radians": "deg2rad",
        "rad2deg": "rad2deg", "degrees": "rad2deg",
    }
    _REFLECTED = {"add": "__radd__", "subtract": "__rsub__", "multiply": "__rmul__",
                  "true_divide": "__rtruediv__", "divide": "__rtruediv__",
                  "power": "__rpow__", "arctan2": "_rarctan2", "hypot": "hypot"}

    def __array__(self, dtype=None, copy=None):
        # A series is one (object) scalar to numpy: ``np.array([x, y])`` is an
        # object array of two series, never an array of coefficients.
        if dtype is not None and np.dtype(dtype) != np.dtype(object):
            self.__float__()  # raises the helpful TypeError
        a = np.empty((), dtype=object)
        a[()] = self
        return a

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if kwargs.get("out") is not None or method != "__call__" or any(
                isinstance(x, np.ndarray) and (x.ndim > 0 or x.dtype == object)
                for x in inputs):
            # an array among the operands (or out=, reduce, ...): one series
            # operation per element, the result an array of series
            return _array_ufunc(ufunc, method, inputs, kwargs)
        name = self._UFUNCS.get(ufunc.__name__)
        if name is None:
            raise UnsupportedFunctionError(_ufunc_name(ufunc), _ufunc_hint(ufunc.__name__))
        if len(inputs) == 1:
            return getattr(inputs[0], name)()
        a, b = inputs
        if isinstance(a, SeriesOps):
            return getattr(a, name)(b)
        return getattr(b, self._REFLECTED[ufunc.__name__])(a)

    def __array_function__(self, func, types, args, kwargs):
        # numpy functions met with a series among their arguments (np.stack of
        # scalars, np.sort(x), ...): the supported ones run on object arrays
        return _array_function(func, args, kwargs)

    def __float__(self):
        raise InputTypeError(
            "a Taylor series/traced value cannot be converted to float: write the function "
            "with numpy functions (np.sin, np.sqrt, ...) and operators, not math.* or float(); "
            "an array that receives such values must be an object array: create it with "
            "np.zeros_like(u), u.copy() or np.zeros(n, dtype=object), not np.zeros(n)")

    def _unordered(self, other):
        raise InputTypeError(
            "Taylor series/traced values cannot be compared with <, <=, >, >= (nor by max, "
            "min, sorted, np.sort, np.argmax, np.maximum, ...): a residual must not branch on "
            "its inputs (write it with analytic numpy functions; a mask built from constants "
            "such as indices, in np.where(mask, a, b), is fine)")

    __lt__ = __le__ = __gt__ = __ge__ = _unordered

    def __bool__(self):
        raise InputTypeError(
            "a Taylor series/traced value has no truth value: a residual must not branch on "
            "its inputs (write it with analytic numpy functions)")


# =====================================================================================
# arrays of series
# =====================================================================================
class UnsupportedFunctionError(InputTypeError):
    """A numpy function that cannot run on series (Taylor, traced values, duals).

    Attributes
    ----------
    function : str
        The function as the user called it (``"np.linalg.solve"``, ``"np.maximum"``).
    hint : str
        What to write instead.
    """

    def __init__(self, function: str, hint: str):
        self.function = function
        self.hint = hint
        super().__init__(f"numpy function `{function}` is not supported on arrays of Taylor "
                         f"series/traced values: {hint}")

    def __reduce__(self):
        return (type(self), (self.function, self.hint))


class SeriesArray(np.ndarray):
    """An object array of series, as a residual receives its state ``u``.

    Indexing, slicing, slice assignment (``r[1:] += u[:-1]``), arithmetic and
    the numpy ufuncs of :class:`SeriesOps` work element by element. The numpy
    functions listed in :data:`SUPPORTED_FUNCTIONS` (``np.concatenate``,
    ``np.pad``, ``np.diff``, ``np.dot``, ...) run on it and return a
    :class:`SeriesArray` again; any other numpy function raises
    :class:`UnsupportedFunctionError`, naming the function and what to write
    instead. Products with constant matrices (``A @ u``, ``np.dot(A, u)``,
    ``u @ A``; ``A`` a float array, or a scipy.sparse matrix in ``u @ A``)
    skip the zero entries of ``A``.
    """

    # above scipy.sparse (10.1): ``u @ A_sparse`` reaches this class, not scipy
    __array_priority__ = 1000.0

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        return _array_ufunc(ufunc, method, inputs, kwargs)

    def __array_function__(self, func, types, args, kwargs):
        return _array_function(func, args, kwargs)


def series_array(values) -> SeriesArray:
    """``values`` (a sequence of series or numbers, or an array) as a :class:`SeriesArray`."""
    if isinstance(values, SeriesArray):
        return values
    if isinstance(values, np.ndarray):
        return values.astype(object).view(SeriesArray)
    values = list(values)
    a = np.empty(len(values), dtype=object)
    for i, v in enumerate(values):  # element by element: a Taylor is also a sequence
        a[i] = v
    return a.view(SeriesArray)


def _holds_series(*xs) -> bool:
    for x in xs:
        if isinstance(x, SeriesOps):
            return True
        if isinstance(x, np.ndarray) and x.dtype == object:
            if any(isinstance(e, SeriesOps) for e in x.flat):
                return True
        elif isinstance(x, (list, tuple)) and _holds_series(*x):
            return True
    return False


def _plain(x):
    """``x`` with every :class:`SeriesArray` (also inside lists/tuples/dicts) viewed as
    a plain ndarray, so that numpy's implementations do not dispatch back here."""
    if isinstance(x, SeriesArray):
        return x.view(np.ndarray)
    if isinstance(x, list):
        return [_plain(e) for e in x]
    if isinstance(x, tuple):
        return tuple(_plain(e) for e in x)
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    return x


def _wrap_result(r):
    if isinstance(r, np.ndarray) and r.dtype == object and not isinstance(r, SeriesArray):
        return r.view(SeriesArray)
    if isinstance(r, tuple):
        return tuple(_wrap_result(e) for e in r)
    if isinstance(r, list):
        return [_wrap_result(e) for e in r]
    return r


_STORE_MESSAGE = (
    "cannot store Taylor series/traced values into a {dtype} array: the array that "
    "receives them must be an object array; create it with np.zeros_like(u), u.copy() or "
    "np.zeros(n, dtype=object), not np.zeros(n)")


def _store(out, result):
    if out.dtype != object and _holds_series(result):
        raise InputTypeError(_STORE_MESSAGE.format(dtype=out.dtype))
    out[...] = result


def _np_name(func) -> str:
    mod = getattr(func, "__module__", None) or "numpy"
    parts = [p for p in mod.split(".")[1:] if not p.startswith("_")] if mod.startswith(
        "numpy") else [mod]
    return ".".join(["np", *parts, getattr(func, "__name__", repr(func))])


_BRANCHING = ("it compares values, and a residual must be analytic and must not branch on its "
              "inputs; a fixed order, or a mask built from constants (indices, parameters) "
              "used as np.where(mask, a, b), is fine")
_LINALG = ("np.linalg works on float matrices only: factor or invert a constant matrix before "
           "the residual (A_inv = np.linalg.inv(A), then A_inv @ u), or make the solution x "
           "of A(u) x = b unknowns and add A(u) @ x - b to the residual")
_HINTS = {
    **dict.fromkeys(("sort", "argsort", "lexsort", "partition", "argpartition", "argmax",
                     "argmin", "max", "min", "amax", "amin", "nanmax", "nanmin", "ptp",
                     "median", "percentile", "quantile", "unique", "nonzero", "argwhere",
                     "flatnonzero", "count_nonzero", "searchsorted", "clip", "sign", "heaviside",
                     "maximum", "minimum", "fmax", "fmin", "floor", "ceil", "rint", "round",
                     "around", "trunc", "fix", "greater", "greater_equal", "less", "less_equal",
                     "equal", "not_equal", "isclose", "allclose", "array_equal", "any", "all",
                     "logical_and", "logical_or", "logical_not", "logical_xor", "isfinite",
                     "isnan", "isinf", "signbit", "mod", "remainder", "fmod", "floor_divide",
                     "histogram", "interp", "piecewise", "select"), _BRANCHING),
    **dict.fromkeys(("solve", "inv", "pinv", "lstsq", "det", "slogdet", "eig", "eigh",
                     "eigvals", "eigvalsh", "svd", "cholesky", "qr", "matrix_power",
                     "matrix_rank", "cond", "tensorsolve", "tensorinv"), _LINALG),
    "matrix_norm": "write np.sqrt(np.sum(A * A)) (not analytic where A = 0)",
    "vector_norm": "write np.sqrt(np.sum(u * u)) (not analytic where u = 0)",
    "gradient": "write the differences with slices or np.diff (np.gradient's edge formulas "
                "are u[1] - u[0] and u[-1] - u[-2])",
    "linspace": "write lo + (hi - lo) * np.linspace(0.0, 1.0, n) (a constant grid times series)",
    "var": "write np.mean((x - np.mean(x)) ** 2)",
    "std": "write np.sqrt(np.mean((x - np.mean(x)) ** 2)) (not analytic where x is constant)",
    "vdot": "write np.dot(a, b) (the series are real)",
    "conjugate": "the series are real: drop the conjugate",
    "real": "the series are real: drop np.real",
    "imag": "the series are real: np.imag is 0",
}


def _fallback_hint() -> str:
    return ("use the supported numpy functions (" + ", ".join(sorted(SUPPORTED_NAMES))
            + "), the ufuncs (" + ", ".join(sorted(SeriesOps._UFUNCS)) + ", matmul)"
            ", slices and elementwise arithmetic")


def _ufunc_name(ufunc) -> str:
    """``np.exp`` for a numpy ufunc; the bare name (``expit (a ufunc)``) for others
    (scipy.special, np.frompyfunc), whose module numpy does not record."""
    name = ufunc.__name__
    return f"np.{name}" if getattr(np, name, None) is ufunc else f"{name} (a ufunc)"


def _ufunc_hint(name: str) -> str:
    return _HINTS.get(name) or ("supported ufuncs: " + ", ".join(sorted(SeriesOps._UFUNCS))
                                + ", matmul (the @ operator)")


# --- ufuncs ------------------------------------------------------------------------------
_ELEMENTWISE = {}


def _elementwise(ufunc):
    f = _ELEMENTWISE.get(ufunc)
    if f is None:
        f = _ELEMENTWISE[ufunc] = np.frompyfunc(ufunc, ufunc.nin, ufunc.nout)
    return f


def _object_scalar(x):
    a = np.empty((), dtype=object)
    a[()] = x
    return a


def _is_object(x) -> bool:
    return isinstance(x, SeriesOps) or (isinstance(x, np.ndarray) and x.dtype == object)


def _array_ufunc(ufunc, method, inputs, kwargs):
    name = ufunc.__name__
    out = kwargs.pop("out", None)
    if isinstance(out, tuple):
        if len(out) != 1:
            raise UnsupportedFunctionError(
                _ufunc_name(ufunc), "ufuncs with several outputs are not supported on series")
        out = out[0]
    # series scalars as 0-d object arrays: the elementwise ufunc must not dispatch
    # back to their __array_ufunc__
    plain = tuple(_object_scalar(x) if isinstance(x, SeriesOps) else x for x in _plain(inputs))
    supported = name in SeriesOps._UFUNCS or name == "matmul"
    if not supported and _holds_series(*plain):
        raise UnsupportedFunctionError(_ufunc_name(ufunc) if method == "__call__"
                                       else f"{_ufunc_name(ufunc)}.{method}", _ufunc_hint(name))
    if name == "matmul" and method == "__call__":
        if kwargs:
            raise UnsupportedFunctionError(
                "np.matmul", f"keyword arguments {sorted(kwargs)} are not supported on series")
        result = _matmul(*plain)
    elif method == "__call__" and any(_is_object(x) for x in plain):
        result = _elementwise(ufunc)(*plain, **kwargs)
    else:  # reduce / accumulate / outer / at (Python operators on the elements)
        result = getattr(ufunc, method)(*plain, **kwargs)
    if out is not None:
        _store(out.view(np.ndarray) if isinstance(out, SeriesArray) else out, result)
        return out
    return _wrap_result(result)


# --- products with constant matrices ------------------------------------------------------
def _is_constant_matrix(a) -> bool:
    if isinstance(a, np.ndarray):
        return a.dtype.kind in "biuf"
    return _issparse(a)


def _issparse(a) -> bool:
    mod = type(a).__module__ or ""
    if not mod.startswith("scipy.sparse"):
        return False
    from scipy.sparse import issparse
    return issparse(a)


def _rows(A):
    """Nonzero pattern of a constant 2-D matrix: per row (column indices, values)."""
    if _issparse(A):
        A = A.tocsr()
        A.sum_duplicates()
        return A.shape, [(A.indices[A.indptr[i]:A.indptr[i + 1]],
                          A.data[A.indptr[i]:A.indptr[i + 1]]) for i in range(A.shape[0])]
    A = np.asarray(A, dtype=float)
    rows = []
    for i in range(A.shape[0]):
        nz = np.flatnonzero(A[i])
        rows.append((nz, A[i, nz]))
    return A.shape, rows


def _combination(idx, vals, column):
    """``sum_j vals[j] * column[idx[j]]`` over the stored nonzeros, in index order.

    Equal, in floating point, to numpy's dense object matmul (adding ``0 * x``
    changes nothing for a finite ``x``); unit coefficients cost no multiplication.
    This is the one place where a product with a constant matrix becomes tape
    nodes (one per nonzero): an array-level node would replace it.
    """
    acc = None
    for j, a in zip(idx.tolist(), vals.tolist()):
        x = column[j]
        if a == 1.0:
            term = x
        elif a == -1.0:
            term = -x
        else:
            term = x * a
        acc = term if acc is None else acc + term
    return 0.0 if acc is None else acc


def _linear(A, X):
    """``A @ X`` for a constant 2-D matrix ``A`` and an object array ``X`` (1-D or 2-D)."""
    if X.ndim not in (1, 2):
        return None
    shape, rows = _rows(A)
    if X.shape[0] != shape[1]:
        raise InputError(f"matmul: the constant matrix has {shape[1]} columns and the array of "
                         f"series {X.shape[0]} rows (shapes {shape} and {X.shape})")
    cols = [X] if X.ndim == 1 else [X[:, c] for c in range(X.shape[1])]
    out = np.empty((shape[0], len(cols)), dtype=object)
    for c, col in enumerate(cols):
        for i, (idx, vals) in enumerate(rows):
            out[i, c] = _combination(idx, vals, col)
    return out[:, 0] if X.ndim == 1 else out


def _matmul(a, b):
    """``a @ b``: products with a constant matrix skip its zeros; anything else is
    numpy's object matmul."""
    a_obj, b_obj = _is_object(a), _is_object(b)
    if b_obj and not a_obj and _is_constant_matrix(a) and len(a.shape) == 2:
        r = _linear(a, b)
        if r is not None:
            return r
    if a_obj and not b_obj and _is_constant_matrix(b) and len(b.shape) == 2 \
            and a.ndim in (1, 2):
        bt = b.T if _issparse(b) else np.asarray(b).T
        r = _linear(bt, a if a.ndim == 1 else a.T)
        return r if a.ndim == 1 else r.T
    if _issparse(a) or _issparse(b):
        return _matmul_sparse_other(a, b)
    return np.matmul(a, b)


def _matmul_sparse_other(a, b):
    # a sparse matrix with an operand that is not a 1-D/2-D array of series
    # (a 3-D array, another sparse matrix): densify, then numpy
    a = a.toarray() if _issparse(a) else a
    b = b.toarray() if _issparse(b) else b
    return _matmul(a, b)


# --- numpy functions ------------------------------------------------------------------------
def _default(func, args, kwargs):
    return func._implementation(*_plain(args), **_plain(kwargs))


def _dot(func, args, kwargs):
    if len(args) != 2 or kwargs:
        return _default(func, args, kwargs)
    a, b = _plain(args)
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.ndim in (1, 2) \
            and b.ndim in (1, 2) and (a.ndim == 2 or b.ndim == 2):
        return _matmul(a, b)  # np.dot is matmul for 1-D and 2-D operands
    return func._implementation(a, b)


_PAD_MODES = ("constant", "edge", "wrap", "reflect", "symmetric", "empty")


def _pad(func, args, kwargs):
    mode = kwargs.get("mode", args[2] if len(args) > 2 else "constant")
    if not isinstance(mode, str) or mode not in _PAD_MODES:
        raise UnsupportedFunctionError(
            "np.pad", f"mode={mode!r} is not supported on series; the modes that copy "
            f"values are: {', '.join(_PAD_MODES)}")
    return _default(func, args, kwargs)


def _where(func, args, kwargs):
    if len(args) + len(kwargs) != 3:
        raise UnsupportedFunctionError(
            "np.where", "only np.where(mask, a, b) with a constant mask is supported; "
            "np.where(x) finds nonzeros, which " + _BRANCHING)
    cond = _plain(args[0] if args else kwargs["condition"])
    if _holds_series(cond):
        raise UnsupportedFunctionError("np.where", "the mask must be a constant array of "
                                       "booleans, not computed from series: " + _BRANCHING)
    return _default(func, args, kwargs)


def _norm(func, args, kwargs):
    names = ("x", "ord", "axis", "keepdims")
    bound = dict(zip(names, args))
    bound.update(kwargs)
    x = _plain(bound["x"])
    if not isinstance(x, np.ndarray):
        x = series_array(x).view(np.ndarray) if isinstance(x, (list, tuple)) \
            else np.asarray(x, dtype=object)
    ord_, axis = bound.get("ord"), bound.get("axis")
    vector = x.ndim == 1 or isinstance(axis, (int, np.integer))
    if not (ord_ is None or (ord_ == 2 and vector) or (ord_ == "fro" and not vector)):
        raise UnsupportedFunctionError(
            "np.linalg.norm", f"only the Euclidean/Frobenius norm (ord=None) is supported "
            f"on series, got ord={ord_!r}; write other norms with np.sum and np.sqrt")
    if axis is not None and not isinstance(axis, (int, np.integer)):
        raise UnsupportedFunctionError(
            "np.linalg.norm", f"axis={axis!r}: only axis=None or one integer axis is "
            "supported on series")
    squares = np.sum(x * x, axis=axis, keepdims=bool(bound.get("keepdims", False)))
    # sqrt of the sum of squares: analytic except where x = 0 (TaylorDomainError there)
    return np.sqrt(squares)


_STRUCTURAL = ("concatenate", "stack", "hstack", "vstack", "column_stack", "append", "pad",
               "roll", "flip", "fliplr", "flipud", "reshape", "ravel", "transpose", "squeeze",
               "expand_dims", "atleast_1d", "atleast_2d", "copy", "zeros_like", "ones_like",
               "empty_like", "full_like", "take", "split", "array_split", "tile", "repeat",
               "broadcast_to", "insert", "delete", "where", "shape", "ndim", "size",
               "moveaxis", "swapaxes", "diag", "diagonal", "block", "triu", "tril")
_LINEAR = ("diff", "sum", "cumsum", "mean", "average", "dot", "inner", "outer", "trace",
           "tensordot", "kron", "einsum", "convolve", "correlate")
_NONLINEAR = ("prod", "cumprod", "cross", "polyval")

#: Names of the numpy functions (``np.<name>``) that run on arrays of series.
SUPPORTED_NAMES = frozenset(_STRUCTURAL + _LINEAR + _NONLINEAR + ("linalg.norm",))
_SPECIAL = {"dot": _dot, "pad": _pad, "where": _where}
#: numpy function -> implementation ``(func, args, kwargs) -> result``
SUPPORTED_FUNCTIONS = {getattr(np, name): _SPECIAL.get(name, _default)
                       for name in sorted(SUPPORTED_NAMES) if "." not in name}
SUPPORTED_FUNCTIONS[np.linalg.norm] = _norm


def _array_function(func, args, kwargs):
    impl = SUPPORTED_FUNCTIONS.get(func)
    if impl is None:
        name = getattr(func, "__name__", "")
        raise UnsupportedFunctionError(_np_name(func), _HINTS.get(name) or _fallback_hint())
    return _wrap_result(impl(func, args, kwargs))
