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
from ..errors import InputTypeError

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
        "reciprocal": "reciprocal", "cbrt": "cbrt",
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
        if method != "__call__" or kwargs.get("out") is not None:
            return NotImplemented
        name = self._UFUNCS.get(ufunc.__name__)
        if name is None:
            raise InputTypeError(
                f"numpy function `{ufunc.__name__}` is not supported on Taylor series "
                f"(supported: {', '.join(sorted(self._UFUNCS))})")
        if any(isinstance(x, np.ndarray) and x.ndim > 0 for x in inputs):
            # broadcast over the array(s), one series operation per element
            return _elementwise(ufunc)(*[_as_object_array(x) for x in inputs])
        if len(inputs) == 1:
            return getattr(inputs[0], name)()
        a, b = inputs
        if isinstance(a, SeriesOps):
            return getattr(a, name)(b)
        return getattr(b, self._REFLECTED[ufunc.__name__])(a)

    def __float__(self):
        raise InputTypeError(
            "a Taylor series/traced value cannot be converted to float: write the function "
            "with numpy functions (np.sin, np.sqrt, ...) and operators, not math.* or float()")

    def _unordered(self, other):
        raise InputTypeError(
            "Taylor series/traced values cannot be compared with <, <=, >, >=: a residual "
            "must not branch on its inputs (write it with analytic numpy functions)")

    __lt__ = __le__ = __gt__ = __ge__ = _unordered

    def __bool__(self):
        raise InputTypeError(
            "a Taylor series/traced value has no truth value: a residual must not branch on "
            "its inputs (write it with analytic numpy functions)")


def _as_object_array(x):
    if isinstance(x, np.ndarray):
        return x.astype(object)
    a = np.empty((), dtype=object)
    a[()] = x
    return a


_ELEMENTWISE = {}


def _elementwise(ufunc):
    f = _ELEMENTWISE.get(ufunc)
    if f is None:
        f = _ELEMENTWISE[ufunc] = np.frompyfunc(ufunc, ufunc.nin, ufunc.nout)
    return f
