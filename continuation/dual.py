r"""First-order dual numbers over any series-like type (directional derivatives).

A :class:`Dual` ``x + eps dx`` (``eps^2 = 0``) carries a value part ``x`` and a
derivative part ``dx`` that may each be a float, a :class:`~continuation.tape.Tracer`,
a :class:`~continuation.taylor.Taylor` series or another :class:`Dual`. Every
primitive of :class:`~continuation._seriesops.SeriesOps` is implemented with its
derivative rule, so a residual written once with numpy functions runs unchanged
on duals and returns ``R(u) + eps R_u(u) du``:

=========================  ==========================================================
primitive                  derivative part
=========================  ==========================================================
``a + p``, ``p - a``       ``da``, ``-da``
``p a``, ``-a``            ``p da``, ``-da``
``a^2``                    ``2 a da``
``p / a`` (``y``)          ``-y da / a``
``a +- b``, ``a b``        ``da +- db``, ``da b + a db``
``a / b`` (``q``)          ``(da - q db) / b``
``sqrt a`` (``y``)         ``da / (2 y)``
``exp a`` (``y``)          ``y da``
``log a``                  ``da / a``
``a^p`` (``y``)            ``p y da / a``
``|a|`` (``y``)            ``(a / y) da``
``expm1 a`` (``y``)        ``(1 + y) da``
``log1p a``                ``da / (1 + a)``
``cbrt a`` (``y``)         ``y da / (3 a)``
``sin, cos``               ``cos a da``, ``-sin a da``
``sinh, cosh``             ``cosh a da``, ``sinh a da``
``tan`` (``t, q=1+t^2``)   ``q da`` and ``2 t q da`` for the auxiliary ``q``
``tanh`` (``q=1-t^2``)     ``q da`` and ``-2 t q da``
``ASIN(a, s)``             ``da / s``   (``s = sqrt(1 - a^2)`` computed by the caller)
``ACOS(a, s)``             ``-da / s``
``ATAN(a, q)``             ``da / q``   (``q = 1 + a^2``)
``ATAN2(y, x, q)``         ``(x dy - y dx) / q``   (``q = x^2 + y^2``)
=========================  ==========================================================

The composite functions (``arcsin``, ``hypot``, integer powers, ...) are
decomposed by :class:`SeriesOps` into these primitives, exactly as for Taylor
series and tracers. The value part is computed with the *same primitive* as
without duals (``a._binary(ASIN, s)`` when ``a`` is a series), so tracing
``R`` on duals of tracers records the tape of ``R`` plus the tape of its
linearisation.

Arrays of duals (a :class:`~continuation.tape.SeriesArray`, as a residual
receives ``u``) support the same numpy array functions as arrays of tracers
or Taylor series (see :mod:`continuation.tape`).

The main use: the directional derivative ``R_u(u, lam) v`` of a user residual as
a new tape (see :func:`jvp_tape`), from which the extended systems of
:mod:`continuation.singular` are built.

Examples
--------
>>> import numpy as np
>>> from flexkin.continuation.dual import Dual
>>> y = np.sin(Dual(0.5, 1.0)) * 2.0 + Dual(3.0, 0.0) ** 2   # d/dx at x = 0.5
>>> round(y.value, 12), round(y.deriv, 12)
(9.958851077208, 1.755165123781)
"""

from __future__ import annotations

import math

import numpy as np

from . import _kernels as K
from ._seriesops import SeriesOps, _is_real, series_array
from .errors import TaylorDomainError
from .tape import Tape, trace
from ..errors import InputTypeError

__all__ = ["Dual", "jvp_tape", "value_part", "deriv_part"]


# primitives added to the kernels later (absent: never emitted, see _kernel_primitives)
_EXPM1 = getattr(K, "EXPM1", -1)
_LOG1P = getattr(K, "LOG1P", -2)
_CBRT = getattr(K, "CBRT", -3)


def _domain(op):
    name = K.OP_NAMES.get(op, str(op))
    return TaylorDomainError(name, K.DOMAIN_MESSAGES.get(op, f"{name} is not analytic here"))


def _zero(x) -> bool:
    """``x`` is the literal number 0 (a structurally zero derivative part)."""
    return _is_real(x) and x == 0


# --- sparse-aware arithmetic on parts (floats or series-like objects) -----------------
def _add(x, y):
    if _zero(x):
        return y
    if _zero(y):
        return x
    return x + y


def _sub(x, y):
    if _zero(y):
        return x
    if _zero(x):
        return -y
    return x - y


def _mul(x, y):
    if _zero(x) or _zero(y):
        return 0.0
    return x * y


def _div(x, y):
    if _zero(x):
        return 0.0
    return x / y


def _scale(x, p):
    if _zero(x) or p == 0:
        return 0.0
    return x * p


def _neg(x):
    return 0.0 if _zero(x) else -x


def _const(x):
    """Constant term of a part (for float domain checks)."""
    return float(x) if _is_real(x) else None


# --- primitives applied to a value part -------------------------------------------------
def _v_unary(op, x, p=0.0):
    if isinstance(x, SeriesOps):
        return x._unary(op, p)
    x = float(x)
    if op == K.ADDC:
        return x + p
    if op == K.RSUBC:
        return p - x
    if op == K.MULC:
        return p * x
    if op == K.NEG:
        return -x
    if op == K.SQR:
        return x * x
    if op == K.RDIVC:
        if x == 0.0:
            raise _domain(op)
        return p / x
    if op == K.SQRT:
        if not x > 0.0:
            raise _domain(op)
        return math.sqrt(x)
    if op == K.EXP:
        if not x < 709.0:
            raise _domain(op)
        return math.exp(x)
    if op == K.LOG:
        if not x > 0.0:
            raise _domain(op)
        return math.log(x)
    if op == K.POW:
        if not x > 0.0:
            raise _domain(op)
        return x ** p
    if op == K.ABS:
        if x == 0.0:
            raise _domain(op)
        return abs(x)
    if op == _EXPM1:
        if not x < 709.78:
            raise _domain(op)
        return math.expm1(x)
    if op == _LOG1P:
        if not x > -1.0:
            raise _domain(op)
        return math.log1p(x)
    if op == _CBRT:
        if x == 0.0:
            raise _domain(op)
        return math.copysign(abs(x) ** (1.0 / 3.0), x)
    raise InputTypeError(f"unary opcode {op} ({K.OP_NAMES.get(op, '?')}) is not a dual primitive")


def _v_binary(op, x, y):
    if isinstance(x, SeriesOps) or isinstance(y, SeriesOps):
        if not isinstance(x, SeriesOps):
            x = y._lift(float(x))
        elif not isinstance(y, SeriesOps):
            y = x._lift(float(y))
        return x._binary(op, y)
    x, y = float(x), float(y)
    if op == K.ADD:
        return x + y
    if op == K.SUB:
        return x - y
    if op == K.MUL:
        return x * y
    if op == K.DIV:
        if y == 0.0:
            raise _domain(op)
        return x / y
    if op in (K.ASIN, K.ACOS):
        if not abs(x) < 1.0:
            raise _domain(op)
        return math.asin(x) if op == K.ASIN else math.acos(x)
    if op == K.ATAN:
        return math.atan(x)
    raise InputTypeError(f"binary opcode {op} ({K.OP_NAMES.get(op, '?')}) is not a dual primitive")


def _v_atan2(y, x, q):
    if isinstance(y, SeriesOps) or isinstance(x, SeriesOps) or isinstance(q, SeriesOps):
        ref = next(t for t in (y, x, q) if isinstance(t, SeriesOps))
        y, x, q = (t if isinstance(t, SeriesOps) else ref._lift(float(t)) for t in (y, x, q))
        return y._ternary(K.ATAN2, x, q)
    y, x = float(y), float(x)
    if x == 0.0 and y == 0.0:
        raise _domain(K.ATAN2)
    return math.atan2(y, x)


def _v_pair(op, x):
    if isinstance(x, SeriesOps):
        return x._pair(op)
    x = float(x)
    if op == K.SIN:
        return math.sin(x), math.cos(x)
    if op == K.SINH:
        return math.sinh(x), math.cosh(x)
    if op == K.TAN:
        if math.cos(x) == 0.0:
            raise _domain(op)
        t = math.tan(x)
        return t, 1.0 + t * t
    if op == K.TANH:
        t = math.tanh(x)
        return t, 1.0 - t * t
    raise InputTypeError(f"pair opcode {op} ({K.OP_NAMES.get(op, '?')}) is not a dual primitive")


class Dual(SeriesOps):
    """The dual number ``value + eps * deriv`` with ``eps^2 = 0``.

    Parameters
    ----------
    value : float or series-like
        Value part (a float, :class:`Tracer`, :class:`Taylor`, :class:`Dual`).
    deriv : float or series-like, default 0
        Derivative part (the directional derivative carried along). The
        number ``0`` is kept as a structural zero and costs nothing.

    Notes
    -----
    Mix duals with plain numbers freely; a bare tracer or Taylor series met in
    an operation with a dual is treated as a constant (``deriv = 0``) when the
    dual is the left operand. ``tracer + dual`` (a tracer on the left) is not
    supported: the tracer does not know duals.
    """

    __slots__ = ("value", "deriv")
    # expm1, log1p and cbrt are primitives here too (derivative rules below),
    # so a dual of tracers records the same nodes as the plain trace
    _kernel_primitives = hasattr(K, "EXPM1") and hasattr(K, "LOG1P") and hasattr(K, "CBRT")

    def __init__(self, value, deriv=0.0):
        self.value = value
        self.deriv = deriv

    def __repr__(self):
        return f"Dual({self.value!r}, {self.deriv!r})"

    # --- SeriesOps protocol ------------------------------------------------------------
    def _coerce(self, other):
        if isinstance(other, Dual):
            return other
        if isinstance(other, SeriesOps):
            return Dual(other, 0.0)
        if _is_real(other):
            return None
        return NotImplemented

    def _lift(self, value):
        return Dual(float(value), 0.0)

    def _constant_term(self) -> float:
        v = self.value
        return v._constant_term() if isinstance(v, SeriesOps) else float(v)

    def _unary(self, op, p=0.0):
        x, dx = self.value, self.deriv
        y = _v_unary(op, x, p)
        if op in (K.ADDC,):
            dy = dx
        elif op == K.RSUBC or op == K.NEG:
            dy = _neg(dx)
        elif op == K.MULC:
            dy = _scale(dx, p)
        elif op == K.SQR:
            dy = _scale(_mul(x, dx), 2.0)
        elif op == K.RDIVC:
            dy = _neg(_div(_mul(y, dx), x))
        elif op == K.SQRT:
            dy = _div(dx, _scale(y, 2.0))
        elif op == K.EXP:
            dy = _mul(y, dx)
        elif op == K.LOG:
            dy = _div(dx, x)
        elif op == K.POW:
            dy = _scale(_div(_mul(y, dx), x), p)
        elif op == K.ABS:
            dy = _mul(dx, _div(x, y)) if not _zero(dx) else 0.0
        elif op == _EXPM1:  # y' = (1 + y) dx
            dy = _mul(_add(y, 1.0), dx)
        elif op == _LOG1P:  # y' = dx / (1 + x)
            dy = _div(dx, _add(x, 1.0))
        elif op == _CBRT:   # y' = y dx / (3 x)
            dy = _scale(_div(_mul(y, dx), x), 1.0 / 3.0)
        else:  # pragma: no cover - _v_unary already rejected it
            raise InputTypeError(op)
        return Dual(y, dy)

    def _binary(self, op, other):
        if not isinstance(other, Dual):
            other = Dual(other, 0.0)
        x, dx = self.value, self.deriv
        z, dz = other.value, other.deriv
        y = _v_binary(op, x, z)
        if op == K.ADD:
            dy = _add(dx, dz)
        elif op == K.SUB:
            dy = _sub(dx, dz)
        elif op == K.MUL:
            dy = _add(_mul(dx, z), _mul(x, dz))
        elif op == K.DIV:
            dy = _div(_sub(dx, _mul(y, dz)), z)
        elif op == K.ASIN:   # other = sqrt(1 - x^2)
            dy = _div(dx, z)
        elif op == K.ACOS:
            dy = _neg(_div(dx, z))
        elif op == K.ATAN:   # other = 1 + x^2
            dy = _div(dx, z)
        else:  # pragma: no cover
            raise InputTypeError(op)
        return Dual(y, dy)

    def _ternary(self, op, b, c):
        if op != K.ATAN2:
            raise InputTypeError(f"ternary opcode {op} is not a dual primitive")
        b = b if isinstance(b, Dual) else Dual(b, 0.0)
        c = c if isinstance(c, Dual) else Dual(c, 0.0)
        yv, dyv = self.value, self.deriv
        xv, dxv = b.value, b.deriv
        out = _v_atan2(yv, xv, c.value)
        d = _div(_sub(_mul(xv, dyv), _mul(yv, dxv)), c.value)
        return Dual(out, d)

    def _pair(self, op):
        x, dx = self.value, self.deriv
        a, b = _v_pair(op, x)
        if op == K.SIN:
            return Dual(a, _mul(b, dx)), Dual(b, _neg(_mul(a, dx)))
        if op == K.SINH:
            return Dual(a, _mul(b, dx)), Dual(b, _mul(a, dx))
        if op == K.TAN:   # b = 1 + a^2, a' = b dx, b' = 2 a a'
            da = _mul(b, dx)
            return Dual(a, da), Dual(b, _scale(_mul(a, da), 2.0))
        if op == K.TANH:  # b = 1 - a^2, a' = b dx, b' = -2 a a'
            da = _mul(b, dx)
            return Dual(a, da), Dual(b, _scale(_mul(a, da), -2.0))
        raise InputTypeError(op)  # pragma: no cover


def value_part(y):
    """Value part of a dual (a non-dual is its own value)."""
    return y.value if isinstance(y, Dual) else y


def deriv_part(y):
    """Derivative part of a dual (``0.0`` for a non-dual: a constant)."""
    return y.deriv if isinstance(y, Dual) else 0.0


def jvp_tape(problem) -> Tape:
    r"""The tape of ``(R(u, lam), R_u v + R_lam dlam)`` traced through duals.

    Parameters
    ----------
    problem : continuation.Problem
        Its user residual ``problem.func(u, lam)`` is re-traced on duals.

    Returns
    -------
    Tape
        Inputs ``(u (n), lam, v (n), dlam)`` (``2 n + 2``), outputs
        ``(R (n), dR (n))`` with ``dR = [R_u R_lam] (v, dlam)``.
    """
    n = problem.n
    func = problem.func

    def call(x):
        u = series_array([Dual(x[i], x[n + 1 + i]) for i in range(n)])  # array code works
        lam = Dual(x[n], x[2 * n + 1])
        out = func(u, lam)
        out = list(np.ravel(np.asarray(out, dtype=object)))
        return [value_part(y) for y in out] + [deriv_part(y) for y in out]

    return trace(func, 2 * n + 2, call=call)
