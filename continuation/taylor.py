"""Truncated Taylor series with coefficient-by-coefficient arithmetic.

A :class:`Taylor` holds the coefficients ``c_0 .. c_K`` of
``x(t) = sum_k c_k t^k``. Operators and numpy ufuncs (``np.sin(x)``, ``x ** 2.5``,
``np.arctan2(y, x)``, ...) return new series, computed by the O(k)-per-order
recurrences of :mod:`continuation._kernels` — the very kernels that the ANM
engine runs on traced residuals. A function written once with numpy functions
therefore runs unchanged on floats and on series.

Examples
--------
>>> import numpy as np
>>> from flexkin.continuation import Taylor
>>> t = Taylor.variable(0.0, order=5)          # t
>>> s = np.sin(t) ** 2 + np.cos(t) ** 2
>>> np.allclose(s.coeffs, [1, 0, 0, 0, 0, 0])
True
"""

from __future__ import annotations

import math

import numpy as np

from . import _kernels as K
from ._seriesops import SeriesArray, SeriesOps, _is_real, series_array
from .errors import TaylorDomainError
from ..errors import InputError, InputTypeError

_EMPTY = {}


def _zeros(n):
    z = _EMPTY.get(n)
    if z is None:
        z = _EMPTY[n] = np.zeros(n)
    return z


def _check_order(order) -> int:
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 0:
        raise InputError(f"`order` must be an integer >= 0, got {order!r}")
    return int(order)


class Taylor(SeriesOps):
    """A truncated power series ``sum_{k=0}^{K} c_k t^k``.

    Parameters
    ----------
    coeffs : array_like, shape (K + 1,)
        Coefficients, constant term first. Must be finite.
    """

    __slots__ = ("coeffs",)
    _kernel_primitives = True

    def __init__(self, coeffs):
        c = np.array(coeffs, dtype=float, copy=True).reshape(-1)
        if c.size == 0:
            raise InputError("`coeffs` must hold at least the constant term, got an empty array")
        if not np.all(np.isfinite(c)):
            raise InputError(f"`coeffs` must be finite, got {c}")
        self.coeffs = c

    # --- constructors ---------------------------------------------------------
    @classmethod
    def variable(cls, x0: float, order: int, slope: float = 1.0) -> "Taylor":
        """The series ``x0 + slope * t`` truncated at ``order``."""
        order = _check_order(order)
        c = np.zeros(order + 1)
        c[0] = float(x0)
        if order >= 1:
            c[1] = float(slope)
        return cls(c)

    @classmethod
    def constant(cls, value: float, order: int) -> "Taylor":
        """The constant series ``value``."""
        order = _check_order(order)
        c = np.zeros(order + 1)
        c[0] = float(value)
        return cls(c)

    @classmethod
    def array(cls, coeffs) -> SeriesArray:
        """An array of series from their coefficients.

        Parameters
        ----------
        coeffs : array_like, shape (K + 1, *shape)
            ``coeffs[k]`` holds the order-k coefficients of every element.

        Returns
        -------
        SeriesArray, shape ``shape``
            An object array of :class:`Taylor` (what a residual receives as
            ``u``); :func:`coefficients` is the inverse.
        """
        c = np.asarray(coeffs, dtype=float)
        if c.ndim < 1 or c.shape[0] < 1:
            raise InputError(f"`coeffs` must have shape (K+1, ...), got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise InputError("`coeffs` must be finite")
        flat = c.reshape(c.shape[0], -1)
        out = series_array([_wrap(flat[:, j].copy()) for j in range(flat.shape[1])])
        return out.reshape(c.shape[1:])

    @property
    def order(self) -> int:
        """Truncation order ``K``."""
        return self.coeffs.size - 1

    def _constant_term(self) -> float:
        return float(self.coeffs[0])

    def _lift(self, value):
        # unvalidated: a non-finite constant operand fails in the kernel as a
        # TaylorDomainError like every other non-finite coefficient
        c = np.zeros(self.order + 1)
        c[0] = value
        return _wrap(c)

    # --- primitives --------------------------------------------------------------
    def _run(self, op, p, b=None, c=None):
        n = self.coeffs.size
        if b is not None:
            n = min(n, b.coeffs.size)
        if c is not None:
            n = min(n, c.coeffs.size)
        xa = self.coeffs[:n]
        xb = b.coeffs[:n] if b is not None else _zeros(n)
        xc = c.coeffs[:n] if c is not None else _zeros(n)
        out = np.empty(n)
        partner = np.empty(n)
        e = K.apply_op(op, float(p), xa, xb, xc, out, partner)
        if e != 0:
            name = K.OP_NAMES.get(op, str(op))
            if e == 3:
                raise TaylorDomainError(name, K.OVERFLOW_MESSAGE)
            raise TaylorDomainError(name, K.DOMAIN_MESSAGES.get(op, f"{name} is not analytic here"))
        return out, partner

    def _composite(self, name, build):
        try:
            return build()
        except TaylorDomainError as e:
            if e.operation == name:
                raise
            raise TaylorDomainError(name, K.composite_message(name, e.operation, e.detail)) from e

    def _unary(self, op, p=0.0):
        return _wrap(self._run(op, p)[0])

    def _binary(self, op, other):
        return _wrap(self._run(op, 0.0, other)[0])

    def _ternary(self, op, b, c):
        return _wrap(self._run(op, 0.0, b, c)[0])

    def _pair(self, op):
        out, partner = self._run(op, 0.0)
        return _wrap(out), _wrap(partner)

    # --- evaluation -----------------------------------------------------------------
    def __call__(self, t):
        """Evaluate the polynomial at ``t`` (scalar or array) by Horner's rule."""
        t = np.asarray(t, dtype=float)
        y = np.full(t.shape, self.coeffs[-1])
        for c in self.coeffs[-2::-1]:
            y = y * t + c
        return y if y.ndim else float(y)

    def derivative(self, k: int = 1) -> float:
        """The k-th derivative at ``t = 0``: ``k! c_k``."""
        k = _check_order(k)
        if k > self.order:
            raise InputError(f"`k` must be <= the order {self.order}, got {k}")
        return math.factorial(k) * float(self.coeffs[k])

    def truncate(self, order: int) -> "Taylor":
        """The same series truncated at a lower ``order``."""
        order = _check_order(order)
        return Taylor(self.coeffs[: order + 1])

    def __getitem__(self, k):
        return self.coeffs[k]

    def __len__(self):
        return self.coeffs.size

    def __eq__(self, other):
        if isinstance(other, Taylor):
            return self.coeffs.shape == other.coeffs.shape and bool(np.all(self.coeffs == other.coeffs))
        return NotImplemented

    __hash__ = None

    def __repr__(self):
        return f"Taylor({np.array2string(self.coeffs, precision=6, separator=', ')})"


def coefficients(values, order: int | None = None) -> np.ndarray:
    """The coefficients of an array of series (the inverse of :meth:`Taylor.array`).

    Parameters
    ----------
    values : array_like of Taylor or numbers, shape ``shape``
        Numbers are constant series.
    order : int, optional
        Truncation order ``K`` (default: the highest order among the series).

    Returns
    -------
    (K + 1, *shape) ndarray
    """
    a = np.asarray(values, dtype=object) if not isinstance(values, np.ndarray) else values
    items = list(a.flat)
    orders = [x.order for x in items if isinstance(x, Taylor)]
    if order is None:
        if not orders:
            raise InputError("`order` is needed when no element of `values` is a Taylor series")
        order = max(orders)
    order = _check_order(order)
    out = np.zeros((order + 1, len(items)))
    for j, x in enumerate(items):
        if isinstance(x, Taylor):
            m = min(x.coeffs.size, order + 1)
            out[:m, j] = x.coeffs[:m]
        elif _is_real(x) or isinstance(x, (int, float, np.number)):
            out[0, j] = float(x)
        else:
            raise InputTypeError(f"element {j} of `values` is {type(x).__name__}, expected a "
                                 "Taylor series or a number")
    return out.reshape((order + 1,) + a.shape)


def _wrap(c):
    t = object.__new__(Taylor)
    t.coeffs = c
    return t


__all__ = ["Taylor", "coefficients", "_is_real"]
