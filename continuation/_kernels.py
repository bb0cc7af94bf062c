"""Compiled Taylor-coefficient recurrences (the innermost loops of flexkin).

Every intermediate of a traced function is a *node* of a tape; the Taylor
coefficients of all nodes live in one array ``T`` of shape ``(n_nodes, K + 1)``.
``node_order`` computes the order-``k`` coefficient of one node from the
lower-order coefficients of itself and the coefficients up to ``k`` of its
arguments, in O(k) operations (the classic recurrences of Taylor-mode automatic
differentiation, see Griewank & Walther, *Evaluating Derivatives*, ch. 13).
``eval_order`` sweeps a whole tape at one order.

The same kernel serves the eager :class:`continuation.Taylor` series (a tape of
one node) and the ANM engine (a traced residual), so each recurrence is written
exactly once.

Error codes returned by the kernels (0 means success):

* ``1``: the operation is not analytic at the expansion point (``sqrt`` or
  ``abs`` at 0, ``log`` or a real power of a non-positive number, division by a
  series with a zero constant term, ``arcsin``/``arccos`` at +-1, ``tan`` at a pole,
  ``arctan2`` at the origin).
* ``3`` (:func:`apply_op` only): a coefficient is not finite (overflow).

:func:`eval_series` and :func:`anm_series` also stop at the first node whose
coefficient is not finite (overflow), so no NaN or infinity ever leaves them
silently; order-0/1 evaluations (:func:`eval_values`, :func:`eval_jacobian`)
keep float semantics (an overflow gives ``inf`` as it would on floats).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --- opcodes -----------------------------------------------------------------
INPUT = 0
CONST = 1
ADD = 2
SUB = 3
NEG = 4
ADDC = 5      # a + p
MULC = 6      # a * p
MUL = 7
SQR = 8
DIV = 9
RDIVC = 10    # p / a
SQRT = 11
EXP = 12
LOG = 13
POW = 14      # a ** p, p real
SIN = 15      # sine; its cosine partner is node ic
SINH = 16     # hyperbolic sine; cosh partner is node ic
TAN = 17      # tangent; auxiliary 1 + tan^2 is node ic
TANH = 18     # hyperbolic tangent; auxiliary 1 - tanh^2 is node ic
ASIN = 19     # arcsin(a), b = sqrt(1 - a^2)
ACOS = 20     # arccos(a), b = sqrt(1 - a^2)
ATAN = 21     # arctan(a), b = 1 + a^2
ATAN2 = 22    # arctan2(a, b), c = a^2 + b^2
ABS = 23
PARTNER = 24  # computed together with another node (cos of SIN, cosh of SINH, ...)
RSUBC = 25    # p - a
EXPM1 = 26    # exp(a) - 1, accurate for small a
LOG1P = 27    # log(1 + a), accurate for small a
CBRT = 28     # real cube root (any sign of a0 != 0); p = 1/3, the POW recurrence

# |cos(a0)| below this times max(1, |a0|) means that a0 is within about one
# rounding of a pole of tan (cos(np.pi / 2) is 6.1e-17, not 0).
_TAN_POLE = 2.220446049250313e-16

OP_NAMES = {
    INPUT: "input", CONST: "constant", ADD: "add", SUB: "subtract", NEG: "negative",
    ADDC: "add", MULC: "multiply", MUL: "multiply", SQR: "square", DIV: "divide",
    RDIVC: "divide", SQRT: "sqrt", EXP: "exp", LOG: "log", POW: "power", SIN: "sin/cos",
    SINH: "sinh/cosh", TAN: "tan", TANH: "tanh", ASIN: "arcsin", ACOS: "arccos",
    ATAN: "arctan", ATAN2: "arctan2", ABS: "abs", PARTNER: "partner", RSUBC: "subtract",
    EXPM1: "expm1", LOG1P: "log1p", CBRT: "cbrt",
}

DOMAIN_MESSAGES = {
    SQRT: "sqrt of a series whose constant term is not positive is not analytic",
    LOG: "log of a series whose constant term is not positive",
    POW: "real power of a series whose constant term is not positive is not analytic",
    DIV: "division by a series whose constant term is 0",
    RDIVC: "division by a series whose constant term is 0",
    ASIN: "arcsin of a series whose constant term is outside (-1, 1)",
    ACOS: "arccos of a series whose constant term is outside (-1, 1)",
    TAN: "tan at a pole",
    ATAN2: "arctan2 of two series whose constant terms are both 0",
    ABS: "abs of a series whose constant term is 0 is not analytic",
    EXP: "exp overflow",
    LOG1P: "log1p of a series whose constant term is not > -1",
    CBRT: "cbrt of a series whose constant term is 0 is not analytic",
}

# Composite functions (decomposed into several nodes in _seriesops): the
# message of a failure inside one of them, named after the function called.
COMPOSITE_MESSAGES = {
    "arcsin": DOMAIN_MESSAGES[ASIN],
    "arccos": DOMAIN_MESSAGES[ACOS],
    "hypot": "hypot of two series whose constant terms are both 0 is not analytic",
    "log10": "log10 of a series whose constant term is not positive",
    "log2": "log2 of a series whose constant term is not positive",
    "log1p": DOMAIN_MESSAGES[LOG1P],
    "power": "power with a series exponent needs a base whose constant term is positive",
}

# ONE_SIGNATURE: numba compiles a jitted function once per distinct tuple of argument
# types, and an integer constant passed from jitted code has its own type
# (``Literal[int](0)``): ``eval_order(..., 0)`` and ``eval_order(..., 1)`` would each
# compile ``eval_order`` and the large ``node_order`` anew (three times in all, about a
# third of the cold compile). The constants below are passed as ``np.int64(...)``, a
# runtime int64, so that every caller shares one compiled ``node_order``/``eval_order``.

OVERFLOW_MESSAGE = "Taylor coefficients are not finite (overflow, or a non-finite constant)"


def composite_message(label: str, name: str, message: str) -> str:
    """Message of a failure of primitive ``name`` inside composite ``label``."""
    if message == OVERFLOW_MESSAGE:
        return message
    head = COMPOSITE_MESSAGES.get(label, f"{label} is not analytic here")
    return head if name == label else f"{head} ({name}: {message})"


@njit(cache=True, fastmath=False)
def node_order(T, i, op, a, b, c, p, k):
    """Compute ``T[i, k]`` (and a partner row where the op has one).

    Returns 0 on success, 1 on a domain error (see module docstring).
    """
    if op == INPUT or op == PARTNER:
        return 0
    if op == CONST:
        T[i, k] = p if k == 0 else 0.0
        return 0
    if op == ADD:
        T[i, k] = T[a, k] + T[b, k]
        return 0
    if op == SUB:
        T[i, k] = T[a, k] - T[b, k]
        return 0
    if op == NEG:
        T[i, k] = -T[a, k]
        return 0
    if op == ADDC:
        T[i, k] = T[a, k] + p if k == 0 else T[a, k]
        return 0
    if op == RSUBC:
        T[i, k] = p - T[a, k] if k == 0 else -T[a, k]
        return 0
    if op == MULC:
        T[i, k] = p * T[a, k]
        return 0
    if op == MUL:
        s = 0.0
        for j in range(k + 1):
            s += T[a, j] * T[b, k - j]
        T[i, k] = s
        return 0
    if op == SQR:
        s = 0.0
        h = (k + 1) // 2
        for j in range(h):
            s += T[a, j] * T[a, k - j]
        s *= 2.0
        if k % 2 == 0:
            s += T[a, k // 2] * T[a, k // 2]
        T[i, k] = s
        return 0
    if op == DIV:
        b0 = T[b, 0]
        if b0 == 0.0:
            return 1
        s = T[a, k]
        for j in range(k):
            s -= T[i, j] * T[b, k - j]
        T[i, k] = s / b0
        return 0
    if op == RDIVC:
        a0 = T[a, 0]
        if a0 == 0.0:
            return 1
        s = p if k == 0 else 0.0
        for j in range(k):
            s -= T[i, j] * T[a, k - j]
        T[i, k] = s / a0
        return 0
    if op == SQRT:
        if k == 0:
            a0 = T[a, 0]
            if not a0 >= 0.0:
                return 1
            T[i, 0] = math.sqrt(a0)
            return 0
        y0 = T[i, 0]
        if y0 == 0.0:
            return 1
        s = T[a, k]
        for j in range(1, k):
            s -= T[i, j] * T[i, k - j]
        T[i, k] = s / (2.0 * y0)
        return 0
    if op == EXP:
        if k == 0:
            v = math.exp(T[a, 0]) if T[a, 0] < 709.78 else math.inf
            if not math.isfinite(v):
                return 1
            T[i, 0] = v
            return 0
        s = 0.0
        for j in range(1, k + 1):
            s += j * T[a, j] * T[i, k - j]
        T[i, k] = s / k
        return 0
    if op == EXPM1:
        # y' = a' (1 + y)
        if k == 0:
            v = math.expm1(T[a, 0]) if T[a, 0] < 709.78 else math.inf
            if not math.isfinite(v):
                return 1
            T[i, 0] = v
            return 0
        s = k * T[a, k]
        for j in range(1, k + 1):
            s += j * T[a, j] * T[i, k - j]
        T[i, k] = s / k
        return 0
    if op == LOG1P:
        # (1 + a) y' = a'
        a0 = T[a, 0]
        if not a0 > -1.0:
            return 1
        if k == 0:
            T[i, 0] = math.log1p(a0)
            return 0
        s = 0.0
        for j in range(1, k):
            s += j * T[i, j] * T[a, k - j]
        T[i, k] = (T[a, k] - s / k) / (1.0 + a0)
        return 0
    if op == LOG:
        a0 = T[a, 0]
        if not a0 > 0.0:
            return 1
        if k == 0:
            T[i, 0] = math.log(a0)
            return 0
        s = 0.0
        for j in range(1, k):
            s += j * T[i, j] * T[a, k - j]
        T[i, k] = (T[a, k] - s / k) / a0
        return 0
    if op == POW or op == CBRT:
        # y = a^p:  a y' = p a' y  (CBRT: p = 1/3 and any sign of a0 != 0)
        a0 = T[a, 0]
        if op == CBRT:
            if k == 0:
                y0 = abs(a0) ** (1.0 / 3.0)
                if y0 > 0.0:
                    y0 = (2.0 * y0 + abs(a0) / (y0 * y0)) / 3.0  # one Newton step
                T[i, 0] = y0 if a0 >= 0.0 else -y0
                return 0
            if a0 == 0.0:
                return 1
        elif k == 0:
            if a0 == 0.0 and p > 0.0:  # the value is defined; higher orders are not
                T[i, 0] = 0.0
                return 0
            if not a0 > 0.0:
                return 1
            T[i, 0] = a0 ** p
            return 0
        elif not a0 > 0.0:
            return 1
        s = 0.0
        for j in range(1, k + 1):
            s += ((p + 1.0) * j - k) * T[a, j] * T[i, k - j]
        T[i, k] = s / (k * a0)
        return 0
    if op == SIN:
        if k == 0:
            T[i, 0] = math.sin(T[a, 0])
            T[c, 0] = math.cos(T[a, 0])
            return 0
        ss = 0.0
        cc = 0.0
        for j in range(1, k + 1):
            ja = j * T[a, j]
            ss += ja * T[c, k - j]
            cc += ja * T[i, k - j]
        T[i, k] = ss / k
        T[c, k] = -cc / k
        return 0
    if op == SINH:
        if k == 0:
            T[i, 0] = math.sinh(T[a, 0])
            T[c, 0] = math.cosh(T[a, 0])
            return 0
        ss = 0.0
        cc = 0.0
        for j in range(1, k + 1):
            ja = j * T[a, j]
            ss += ja * T[c, k - j]
            cc += ja * T[i, k - j]
        T[i, k] = ss / k
        T[c, k] = cc / k
        return 0
    if op == TAN or op == TANH:
        sg = 1.0 if op == TAN else -1.0
        if k == 0:
            if op == TAN:
                a0 = T[a, 0]
                if abs(math.cos(a0)) <= _TAN_POLE * max(1.0, abs(a0)):
                    return 1
                y0 = math.tan(a0)
            else:
                y0 = math.tanh(T[a, 0])
            if not math.isfinite(y0):
                return 1
            T[i, 0] = y0
            if op == TAN:
                T[c, 0] = 1.0 + y0 * y0
            else:
                # sech^2 directly: 1 - tanh^2 cancels (it is exactly 0 from |a0| ~ 19.1)
                ch = math.cosh(T[a, 0])
                T[c, 0] = 1.0 / (ch * ch)
            return 0
        s = 0.0
        for j in range(1, k + 1):
            s += j * T[a, j] * T[c, k - j]
        yk = s / k
        T[i, k] = yk
        w = 0.0
        for j in range(k + 1):
            w += T[i, j] * T[i, k - j]
        T[c, k] = sg * w
        return 0
    if op == ASIN or op == ACOS:
        # y' * s = +-a'  with s = sqrt(1 - a^2) in node b
        if k == 0:
            a0 = T[a, 0]
            if not abs(a0) <= 1.0:
                return 1
            T[i, 0] = math.asin(a0) if op == ASIN else math.acos(a0)
            return 0
        s0 = T[b, 0]
        if not s0 > 0.0:
            return 1
        s = 0.0
        for j in range(1, k):
            s += j * T[i, j] * T[b, k - j]
        ak = T[a, k] if op == ASIN else -T[a, k]
        T[i, k] = (ak - s / k) / s0
        return 0
    if op == ATAN:
        q0 = T[b, 0]
        if k == 0:
            T[i, 0] = math.atan(T[a, 0])
            return 0
        s = 0.0
        for j in range(1, k):
            s += j * T[i, j] * T[b, k - j]
        T[i, k] = (T[a, k] - s / k) / q0
        return 0
    if op == ATAN2:
        q0 = T[c, 0]
        if not q0 > 0.0:
            return 1
        if k == 0:
            T[i, 0] = math.atan2(T[a, 0], T[b, 0])
            return 0
        s = 0.0
        for j in range(1, k + 1):
            s += j * (T[a, j] * T[b, k - j] - T[b, j] * T[a, k - j])
        for j in range(1, k):
            s -= j * T[i, j] * T[c, k - j]
        T[i, k] = s / (k * q0)
        return 0
    if op == ABS:
        a0 = T[a, 0]
        if a0 == 0.0 and k > 0:
            return 1
        T[i, k] = T[a, k] if a0 > 0.0 else -T[a, k]
        return 0
    return 2  # unknown opcode


@njit(cache=True)
def eval_order(T, ops, ia, ib, ic, pc, start, k):
    """Sweep nodes ``start..`` at order ``k``.

    Returns -1 on success, otherwise the index of the node that failed.
    """
    n = ops.shape[0]
    for i in range(start, n):
        if node_order(T, i, ops[i], ia[i], ib[i], ic[i], pc[i], k) != 0:
            return i
    return -1


@njit(cache=True)
def eval_series(T, ops, ia, ib, ic, pc, n_in, K):
    """All orders ``0..K`` of a tape whose input rows ``T[:n_in]`` are filled in.

    Returns -1 on success, else the first node that failed: a domain error, or
    a coefficient that is not finite (overflow; the caller tells them apart by
    the non-finite entry left in ``T``).
    """
    n = ops.shape[0]
    for k in range(K + 1):
        f = eval_order(T, ops, ia, ib, ic, pc, n_in, k)
        if f >= 0:
            return f
        for i in range(n_in, n):
            if not math.isfinite(T[i, k]):
                return i
    return -1


@njit(cache=True)
def eval_values(T, ops, ia, ib, ic, pc, n_in, out, x, r):
    """Order-0 values: inputs ``x`` (n_in,) -> outputs ``r`` (len(out),)."""
    for j in range(n_in):
        T[j, 0] = x[j]
    f = eval_order(T, ops, ia, ib, ic, pc, n_in, np.int64(0))  # not a literal: see ONE_SIGNATURE
    if f >= 0:
        return f
    for j in range(out.shape[0]):
        r[j] = T[out[j], 0]
    return -1


@njit(cache=True)
def node_gradient(T, G, i, op, a, b, c, p, m):
    """Row ``G[i, :m]``: the gradient of node ``i`` from its arguments' rows.

    Forward mode with all ``m`` input directions at once: the order-1
    recurrence of :func:`node_order`, applied to whole gradient rows instead of
    one sweep per direction. Every op's order-1 coefficient is written as
    ``(ca G[a] + cb G[b]) / dv`` (or ``ca G[a] / dv``), with the scalars chosen so
    that the rounded operations are those of :func:`node_order` at order 1
    (products commute, ``x + x = 2 x`` and scaling by +-1 or 2 is exact), so
    ``G[i, d]`` is bit for bit the order-1 coefficient an order-1 sweep in
    direction ``d`` gives; partner rows (cos of SIN, ...) are a multiple of a
    row. One shared loop per form keeps the compiled code small (every entry
    kernel that evaluates a Jacobian is optimised with this function inlined).
    ``T[:, 0]`` holds the order-0 values. Returns 0, or 1 on a domain error
    (the order-1 checks of :func:`node_order`), 2 for an unknown opcode.
    """
    if op == INPUT or op == PARTNER:
        return 0
    binary = False
    ca = 1.0
    cb = 0.0
    dv = 1.0
    part = -1     # partner row c = cp * (row src)
    cp = 0.0
    src = i
    if op == CONST:
        ca = 0.0
    elif op == ADD:
        binary = True
        cb = 1.0
    elif op == SUB:
        binary = True
        cb = -1.0
    elif op == NEG or op == RSUBC:
        ca = -1.0
    elif op == ADDC:
        ca = 1.0
    elif op == MULC:
        ca = p
    elif op == MUL:
        binary = True
        ca = T[b, 0]
        cb = T[a, 0]
    elif op == SQR:
        ca = 2.0 * T[a, 0]
    elif op == DIV:
        b0 = T[b, 0]
        if b0 == 0.0:
            return 1
        binary = True
        cb = -T[i, 0]
        dv = b0
    elif op == RDIVC:
        a0 = T[a, 0]
        if a0 == 0.0:
            return 1
        ca = -T[i, 0]
        dv = a0
    elif op == SQRT:
        y0 = T[i, 0]
        if y0 == 0.0:
            return 1
        dv = 2.0 * y0
    elif op == EXP:
        ca = T[i, 0]
    elif op == EXPM1:  # a' + a' y: the two terms in this order
        binary = True
        cb = T[i, 0]
        b = a
    elif op == LOG1P:
        a0 = T[a, 0]
        if not a0 > -1.0:
            return 1
        dv = 1.0 + a0
    elif op == LOG:
        a0 = T[a, 0]
        if not a0 > 0.0:
            return 1
        dv = a0
    elif op == POW or op == CBRT:
        a0 = T[a, 0]
        if op == CBRT:
            if a0 == 0.0:
                return 1
        elif not a0 > 0.0:
            return 1
        # ((f a') y) / a0 with f = (p + 1) 1 - 1: two products in this order (own loop)
        f = (p + 1.0) * 1 - 1
        v = T[i, 0]
        for d in range(m):
            G[i, d] = (f * G[a, d] * v) / (1 * a0)
        return 0
    elif op == SIN or op == SINH:
        ca = T[c, 0]
        part = c
        cp = -T[i, 0] if op == SIN else T[i, 0]
        src = a
    elif op == TAN or op == TANH:
        ca = T[c, 0]
        part = c
        cp = (2.0 if op == TAN else -2.0) * T[i, 0]  # sg (y0 y' + y' y0)
        src = i
    elif op == ASIN or op == ACOS:
        s0 = T[b, 0]
        if not s0 > 0.0:
            return 1
        ca = 1.0 if op == ASIN else -1.0
        dv = s0
    elif op == ATAN:
        dv = T[b, 0]
    elif op == ATAN2:
        q0 = T[c, 0]
        if not q0 > 0.0:
            return 1
        binary = True
        ca = T[b, 0]
        cb = -T[a, 0]
        dv = q0
    elif op == ABS:
        a0 = T[a, 0]
        if a0 == 0.0:
            return 1
        ca = 1.0 if a0 > 0.0 else -1.0
    else:
        return 2  # unknown opcode
    if op == CONST:
        for d in range(m):
            G[i, d] = 0.0
    elif binary:
        for d in range(m):
            G[i, d] = (ca * G[a, d] + cb * G[b, d]) / dv
    else:
        for d in range(m):
            G[i, d] = (ca * G[a, d]) / dv
    if part >= 0:
        for d in range(m):
            G[part, d] = cp * G[src, d]
    return 0


@njit(cache=True)
def eval_jacobian(T, G, ops, ia, ib, ic, pc, n_in, out, x, r, J):
    """Values and Jacobian of the outputs at ``x``.

    Order 0 is evaluated, then one forward sweep of whole gradient rows
    (:func:`node_gradient`: all ``n_in`` directions at once, the same numbers
    as one order-1 sweep per direction); ``G`` (n_nodes, n_in) receives the
    gradient of every node (used by the ANM engine to update order-k
    coefficients without a second sweep). ``T[:, 1]`` is not used.
    """
    f = eval_values(T, ops, ia, ib, ic, pc, n_in, out, x, r)
    if f >= 0:
        return f
    n = ops.shape[0]
    for j in range(n_in):
        for d in range(n_in):
            G[j, d] = 1.0 if j == d else 0.0
    for i in range(n_in, n):
        if node_gradient(T, G, i, ops[i], ia[i], ib[i], ic[i], pc[i], n_in) != 0:
            return i
    for j in range(out.shape[0]):
        o = out[j]
        for d in range(n_in):
            J[j, d] = G[o, d]
    return -1


# --- small dense linear algebra (bordered systems are tiny: n + 1 ~ 10) -------

@njit(cache=True)
def lu_factor(A, piv):
    """In-place LU with partial pivoting. Returns the smallest |pivot| / max|A|."""
    m = A.shape[0]
    scale = 0.0
    for i in range(m):
        for j in range(m):
            v = abs(A[i, j])
            if v > scale:
                scale = v
    if scale == 0.0:
        return 0.0
    minpiv = math.inf
    for k in range(m):
        p = k
        vmax = abs(A[k, k])
        for i in range(k + 1, m):
            v = abs(A[i, k])
            if v > vmax:
                vmax = v
                p = i
        piv[k] = p
        if p != k:
            for j in range(m):
                t = A[k, j]
                A[k, j] = A[p, j]
                A[p, j] = t
        if vmax < minpiv:
            minpiv = vmax
        if vmax == 0.0:
            return 0.0
        inv = 1.0 / A[k, k]
        for i in range(k + 1, m):
            A[i, k] *= inv
            f = A[i, k]
            if f != 0.0:
                for j in range(k + 1, m):
                    A[i, j] -= f * A[k, j]
    return minpiv / scale


@njit(cache=True)
def lu_solve(LU, piv, b):
    """Solve in place with the factors of :func:`lu_factor`."""
    m = LU.shape[0]
    for k in range(m):
        p = piv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t
    for i in range(m):
        s = b[i]
        for j in range(i):
            s -= LU[i, j] * b[j]
        b[i] = s
    for i in range(m - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, m):
            s -= LU[i, j] * b[j]
        b[i] = s / LU[i, i]


# --- the ANM series of one step ------------------------------------------------

@njit(cache=True)
def anm_series(T, G, ops, ia, ib, ic, pc, out, U0, tprev, K, coeffs, LU, piv, r, J):
    """Taylor series of the branch through ``U0`` (the ANM, order by order).

    Parameters
    ----------
    T : (n_nodes, >= K+1) work array of node coefficients.
    G : (n_nodes, m) work array (node gradients at ``U0``).
    U0 : (m,) expansion point, ``m = n + 1``.
    tprev : (m,) previous unit tangent (orientation and bordering row).
    coeffs : (K+1, m) output, ``U(a) = sum_k coeffs[k] a^k``.
    LU, piv : (m, m), (m,) work arrays receiving the factors of ``[J; tprev^T]``.
    r, J : (n,), (n, m) outputs: residual and Jacobian at ``U0``.

    Returns
    -------
    status : int
        -1 on success; a node index >= 0 on a domain error (or a value or
        gradient at ``U0`` that is not finite); -2 if the bordered matrix is
        numerically singular or the coefficients overflow (radius ~ 0).
    rcond : float
        Smallest pivot of the bordered LU relative to its largest entry.
    """
    m = U0.shape[0]
    n = m - 1
    nn = ops.shape[0]
    f = eval_jacobian(T, G, ops, ia, ib, ic, pc, m, out, U0, r, J)
    if f >= 0:
        return f, 0.0
    # no NaN/inf may enter the series: report the first non-finite node
    for i in range(m, nn):
        if not math.isfinite(T[i, 0]):
            return i, 0.0
        for j in range(m):
            if not math.isfinite(G[i, j]):
                return i, 0.0
    for i in range(n):
        for j in range(m):
            LU[i, j] = J[i, j]
    for j in range(m):
        LU[n, j] = tprev[j]
    rc = lu_factor(LU, piv)
    if rc < 1e-14:
        return -2, rc
    x = np.zeros(m)
    x[n] = 1.0
    lu_solve(LU, piv, x)
    nrm = 0.0
    for j in range(m):
        nrm += x[j] * x[j]
    nrm = math.sqrt(nrm)
    for j in range(m):
        coeffs[0, j] = U0[j]
        coeffs[1, j] = x[j] / nrm
    # the nonzero entries of the node gradients (row by row, CSR): a node depends on a
    # few inputs only, so the linear updates G @ U_k below cost O(nonzeros), not
    # O(n_nodes m) (the skipped terms are exact zeros: the sums are the same)
    nnz = 0
    for i in range(m, nn):
        for j in range(m):
            if G[i, j] != 0.0:
                nnz += 1
    ptr = np.empty(nn + 1, dtype=np.int64)
    col = np.empty(nnz, dtype=np.int64)
    val = np.empty(nnz)
    q = 0
    for i in range(m):
        ptr[i] = 0
    ptr[m] = 0
    for i in range(m, nn):
        ptr[i] = q
        for j in range(m):
            v = G[i, j]
            if v != 0.0:
                col[q] = j
                val[q] = v
                q += 1
    ptr[nn] = q
    # order 1 of every node: G @ U1 (linear)
    for i in range(m, nn):
        s = 0.0
        for q in range(ptr[i], ptr[i + 1]):
            s += val[q] * coeffs[1, col[q]]
        T[i, 1] = s
    for j in range(m):
        T[j, 1] = coeffs[1, j]
    # partner rows of nonlinear pairs need a true sweep at order 1 (their G
    # columns are exact too, since every node is linear in order-1 inputs)
    w = np.zeros(m)
    for k in range(2, K + 1):
        for j in range(m):
            T[j, k] = 0.0
        f = eval_order(T, ops, ia, ib, ic, pc, m, k)
        if f >= 0:
            return f, rc
        for j in range(n):
            w[j] = -T[out[j], k]
        w[n] = 0.0
        lu_solve(LU, piv, w)
        d = 0.0
        for j in range(m):
            d += w[j] * coeffs[1, j]
        for j in range(m):
            uk = w[j] - d * coeffs[1, j]
            if not math.isfinite(uk):
                return -2, rc  # coefficients overflow: the radius is ~0 (singular)
            coeffs[k, j] = uk
            T[j, k] = uk
        for i in range(m, nn):
            s = 0.0
            for q in range(ptr[i], ptr[i + 1]):
                s += val[q] * coeffs[k, col[q]]
            T[i, k] += s
    return -1, rc


@njit(cache=True)
def newton_bordered(T, G, ops, ia, ib, ic, pc, out, U, t, tol, maxit, LU, piv, r, J):
    """Correct ``U`` in place onto ``R = 0`` within the hyperplane ``<dU, t> = 0``.

    Returns (status, iterations, residual max-norm, last step max-norm);
    status -1 converged, -3 not converged, -2 singular, >= 0 domain error node.
    """
    m = U.shape[0]
    n = m - 1
    dx = np.zeros(m)
    step = 0.0
    for it in range(maxit + 1):
        f = eval_jacobian(T, G, ops, ia, ib, ic, pc, m, out, U, r, J)
        if f >= 0:
            return f, it, math.inf, step
        res = 0.0
        for j in range(n):
            v = abs(r[j])
            if v > res:
                res = v
        if not math.isfinite(res):
            return -3, it, res, step
        if res <= tol:
            return -1, it, res, step
        if it == maxit:
            return -3, it, res, step
        for i in range(n):
            for j in range(m):
                LU[i, j] = J[i, j]
        for j in range(m):
            LU[n, j] = t[j]
        rc = lu_factor(LU, piv)
        if rc < 1e-14:
            return -2, it, res, step
        for j in range(n):
            dx[j] = -r[j]
        dx[n] = 0.0
        lu_solve(LU, piv, dx)
        step = 0.0
        for j in range(m):
            U[j] += dx[j]
            v = abs(dx[j])
            if v > step:
                step = v
    return -3, maxit, res, step


@njit(cache=True)
def apply_op(op, p, xa, xb, xc, out, partner):
    """One operation over whole series (the eager :class:`Taylor` path).

    ``xa``, ``xb``, ``xc`` are the argument series (unused ones ignored), ``out``
    receives the result and ``partner`` the partner series of SIN/SINH/TAN/TANH.
    Returns 0 on success, else the kernel error code (3: a coefficient is not
    finite).
    """
    n = out.shape[0]
    T = np.zeros((5, n))
    for k in range(n):
        T[0, k] = xa[k]
        T[1, k] = xb[k]
        T[2, k] = xc[k]
    paired = op == SIN or op == SINH or op == TAN or op == TANH
    c = 4 if paired else 2
    for k in range(n):
        # constants as np.int64, not literals (see ONE_SIGNATURE)
        e = node_order(T, np.int64(3), op, np.int64(0), np.int64(1), c, p, k)
        if e != 0:
            return e
        if not math.isfinite(T[3, k]) or (paired and not math.isfinite(T[4, k])):
            return 3
    for k in range(n):
        out[k] = T[3, k]
        partner[k] = T[4, k]
    return 0


@njit(cache=True)
def horner(c, a, d, out):
    """``out[i] = d-th derivative of sum_k c[k] x^k`` at ``x = a[i]`` (Horner's rule).

    ``c`` is (K+1, m), ``a`` (p,), ``out`` (p, m).
    """
    K = c.shape[0] - 1
    m = c.shape[1]
    for i in range(a.shape[0]):
        x = a[i]
        for j in range(m):
            out[i, j] = 0.0
        for k in range(K, d - 1, -1):
            f = 1.0
            for q in range(d):
                f *= k - q
            for j in range(m):
                out[i, j] = out[i, j] * x + f * c[k, j]


@njit(cache=True)
def bordered_logdets(T, G, ops, ia, ib, ic, pc, out, coeffs, a_arr, res):
    """``log |det [J(U(a)); t(a)^T]|`` at points ``a_arr`` of a segment.

    ``U(a)`` is the segment polynomial ``coeffs`` (K+1, m) and ``t(a)`` its unit
    tangent; ``res`` (p,) receives the values (``-inf`` where singular, ``nan``
    on a domain error). ``T`` needs 2 columns, ``G`` is (n_nodes, m).
    """
    K = coeffs.shape[0] - 1
    m = coeffs.shape[1]
    n = m - 1
    U = np.empty(m)
    t = np.empty(m)
    r = np.empty(n)
    J = np.empty((n, m))
    A = np.empty((m, m))
    piv = np.empty(m, dtype=np.int64)
    for q in range(a_arr.shape[0]):
        a = a_arr[q]
        for j in range(m):
            U[j] = 0.0
            t[j] = 0.0
        for k in range(K, -1, -1):
            for j in range(m):
                U[j] = U[j] * a + coeffs[k, j]
        for k in range(K, 0, -1):
            for j in range(m):
                t[j] = t[j] * a + k * coeffs[k, j]
        nt = 0.0
        for j in range(m):
            nt += t[j] * t[j]
        nt = math.sqrt(nt)
        if nt == 0.0:
            res[q] = math.nan
            continue
        f = eval_jacobian(T, G, ops, ia, ib, ic, pc, m, out, U, r, J)
        if f >= 0:
            res[q] = math.nan
            continue
        for i in range(n):
            for j in range(m):
                A[i, j] = J[i, j]
        for j in range(m):
            A[n, j] = t[j] / nt
        if lu_factor(A, piv) == 0.0:
            res[q] = -math.inf
            continue
        s = 0.0
        for i in range(m):
            s += math.log(abs(A[i, i]))
        res[q] = s


@njit(cache=True)
def _poly_point(coeffs, x, U):
    """``U = sum_k coeffs[k] x^k`` (the operations of :func:`horner` with ``d = 0``)."""
    K_ = coeffs.shape[0] - 1
    m = coeffs.shape[1]
    for j in range(m):
        U[j] = 0.0
    for k in range(K_, -1, -1):
        for j in range(m):
            U[j] = U[j] * x + 1.0 * coeffs[k, j]


@njit(cache=True)
def residual_bounded_step(T, ops, ia, ib, ic, pc, out, coeffs, a, fr, rtol, min_step, kp1,
                          cut_min, cut_max, safety, step_cut, U, r):
    """The residual bound of one ANM step in one compiled loop.

    The longest step ``<= a`` whose polynomial ``coeffs`` has ``max_i |R_i(U(a'))|
    <= rtol`` at the fractions ``fr`` of the step (``fr[-1] = 1``, the end, is
    tried first): while a sample exceeds ``rtol`` the step is multiplied by
    ``clip(safety * min (rtol / |R|)^(1/kp1), cut_min, cut_max)`` (the truncation
    model ``|R| ~ C a^kp1``); a sample outside the residual's domain or not
    finite multiplies it by ``step_cut``. ``T`` needs one column; ``U`` (m,) and
    ``r`` (n,) are work arrays.

    Returns
    -------
    (a, ok, evaluations, shortenings, worst)
        ``ok`` is False when the bound needs a step below ``min_step`` (then ``a``
        is that step); ``worst`` the largest sampled residual of the last trial.
    """
    n_fr = fr.shape[0]
    m = U.shape[0]
    K_ = coeffs.shape[0] - 1
    evals = 0
    short = 0
    worst = math.nan
    e = 1.0 / kp1
    while a >= min_step:
        # the samples in the order end, fr[0], fr[1], ...: one call site of the residual
        # (this kernel is compiled with the tape evaluation inlined once)
        domain = False
        finite = True
        worst = -math.inf
        g = math.inf
        n_done = 0
        for q in range(n_fr):
            x = a if q == 0 else fr[q - 1] * a
            # U = U(x) and v = max_i |R_i(U)| written out here, not by calling
            # _poly_point and a residual helper: every jitted function a kernel calls is
            # compiled (and the tape evaluation below it optimised) once more on its own
            for j in range(m):
                U[j] = 0.0
            for k in range(K_, -1, -1):
                for j in range(m):
                    U[j] = U[j] * x + coeffs[k, j]
            if eval_values(T, ops, ia, ib, ic, pc, m, out, U, r) >= 0:
                domain = True
                break
            v = 0.0
            for j in range(r.shape[0]):
                rj = abs(r[j])
                if rj != rj:
                    v = math.nan
                    break
                if rj > v:
                    v = rj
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
        if domain:  # (the end counted if it was evaluated, the interior only when all ran)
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


@njit(cache=True)
def poly_reach(coeffs, a, out):
    """``out[j] = sum_{k >= 1} |coeffs[k, j]| a^k`` (Horner's rule): the most component
    ``j`` of the polynomial can move from its value at 0 over ``[0, a]``, ``a >= 0``."""
    m = coeffs.shape[1]
    for j in range(m):
        out[j] = 0.0
    for k in range(coeffs.shape[0] - 1, 0, -1):
        for j in range(m):
            out[j] = (out[j] + abs(coeffs[k, j])) * a


@njit(cache=True)
def _polyval(c, x):
    """``sum_k c[k] x^k`` (the operations of ``numpy.polynomial.polynomial.polyval``)."""
    K_ = c.shape[0] - 1
    v = c[K_]
    for k in range(K_ - 1, -1, -1):
        v = c[k] + v * x
    return v


@njit(cache=True)
def poly_bisect(c, lo, hi, rtol, maxit):
    """A root of the polynomial ``c`` in ``[lo, hi]`` by bisection on its sign.

    ``lo`` itself when the polynomial vanishes there or has the same sign at both
    ends; else bisection until the polynomial vanishes at a midpoint, the bracket
    is below ``rtol * max(1, hi)`` or ``maxit`` halvings, and the bracket's midpoint.
    """
    flo = _polyval(c, lo)
    fhi = _polyval(c, hi)
    if flo == 0.0 or flo * fhi > 0:
        return lo
    for _ in range(maxit):
        mid = 0.5 * (lo + hi)
        fm = _polyval(c, mid)
        if fm == 0 or hi - lo < rtol * max(1.0, hi):
            break
        if (fm > 0) == (flo > 0):
            lo = mid
            flo = fm
        else:
            hi = mid
    return 0.5 * (lo + hi)


@njit(cache=True)
def poly_point_tangent(coeffs, a, U, t):
    """``U = U(a)`` and the unit tangent ``t = U'(a) / |U'(a)|`` of the polynomial
    ``coeffs`` (K+1, m) (Horner's rule, the operations of :func:`horner`)."""
    K_ = coeffs.shape[0] - 1
    m = coeffs.shape[1]
    for j in range(m):
        U[j] = 0.0
        t[j] = 0.0
    for k in range(K_, -1, -1):
        for j in range(m):
            U[j] = U[j] * a + 1.0 * coeffs[k, j]
    for k in range(K_, 0, -1):
        f = 1.0 * k
        for j in range(m):
            t[j] = t[j] * a + f * coeffs[k, j]
    s = 0.0
    for j in range(m):
        s += t[j] * t[j]
    s = math.sqrt(s)
    if s == 0.0:  # (no direction: NaN, as numpy's division would give)
        for j in range(m):
            t[j] = math.nan
        return
    for j in range(m):
        t[j] /= s


@njit(cache=True)
def poly_far_from_zero(p, a_max, rtol):
    """Whether ``|p[0]| > (1 + rtol) sum_{k >= 1} |p[k]| a_max^k``: then
    ``|p(a) - p(0)| < |p(0)|`` on ``[0, a_max]`` and the polynomial has no root there."""
    s = 0.0
    x = 1.0
    for k in range(1, p.shape[0]):
        x *= a_max
        s += abs(p[k] * x)
    return abs(p[0]) > (1.0 + rtol) * s



# --- sparse node gradients (the sparse engine, issue 10) -------------------------------
#
# The structure of every node's gradient (which inputs it depends on) is computed once,
# by propagating dependency sets through the tape (:func:`node_pattern`, CSR rows over
# the nodes, column indices sorted); the values at a point then cost O(nonzeros of the
# node gradients) (:func:`eval_jacobian_sparse`), never a dense (n_nodes, n_in) array.
# The entries are the numbers of :func:`node_gradient` (the same scalar expressions; an
# entry absent from a row is the exact zero the dense sweep would have used).

@njit(cache=True)
def _grow(col, need):
    """``col`` with room for ``need`` entries (capacity doubled)."""
    cap = col.shape[0]
    if need <= cap:
        return col
    while cap < need:
        cap *= 2
    new = np.empty(cap, dtype=np.int64)
    new[: col.shape[0]] = col
    return new


@njit(cache=True)
def node_pattern(ops, ia, ib, n_in):
    """Dependency sets of every node: ``(ptr, col)``, CSR rows over the nodes.

    Row ``i`` lists, sorted, the inputs node ``i`` structurally depends on through
    its gradient (:func:`node_gradient`): itself for an input, none for a constant,
    the union of both arguments' sets for the binary forms (``add subtract multiply
    divide arctan2``), the first argument's set otherwise (a partner row: its main
    node's).
    """
    nn = ops.shape[0]
    ptr = np.zeros(nn + 1, dtype=np.int64)
    col = np.empty(max(16, 2 * nn), dtype=np.int64)
    q = 0
    for i in range(nn):
        ptr[i] = q
        op = ops[i]
        if i < n_in:
            col = _grow(col, q + 1)
            col[q] = i
            q += 1
            continue
        if op == CONST:
            continue
        a = ia[i]
        if op == ADD or op == SUB or op == MUL or op == DIV or op == ATAN2:
            b = ib[i]
            pa = ptr[a]
            ea = ptr[a + 1]
            pb = ptr[b]
            eb = ptr[b + 1]
            col = _grow(col, q + (ea - pa) + (eb - pb))
            while pa < ea or pb < eb:
                if pb >= eb or (pa < ea and col[pa] < col[pb]):
                    col[q] = col[pa]
                    pa += 1
                elif pa >= ea or col[pb] < col[pa]:
                    col[q] = col[pb]
                    pb += 1
                else:
                    col[q] = col[pa]
                    pa += 1
                    pb += 1
                q += 1
        else:  # unary in a (a partner row: a is its main node)
            pa = ptr[a]
            ea = ptr[a + 1]
            col = _grow(col, q + (ea - pa))
            for s in range(pa, ea):
                col[q] = col[s]
                q += 1
    ptr[nn] = q
    return ptr, col[:q].copy()


@njit(cache=True)
def node_gradient_sparse(T, ptr, col, val, i, op, a, b, c, p):
    """Values ``val[ptr[i]:ptr[i+1]]`` of the gradient of node ``i`` (pattern of
    :func:`node_pattern`) from its arguments' rows: the expressions of
    :func:`node_gradient` entry by entry. Returns 0, 1 (domain error) or 2."""
    if op == INPUT or op == PARTNER:
        return 0
    binary = False
    ca = 1.0
    cb = 0.0
    dv = 1.0
    part = -1
    cp = 0.0
    src = i
    if op == CONST:
        return 0
    elif op == ADD:
        binary = True
        cb = 1.0
    elif op == SUB:
        binary = True
        cb = -1.0
    elif op == NEG or op == RSUBC:
        ca = -1.0
    elif op == ADDC:
        ca = 1.0
    elif op == MULC:
        ca = p
    elif op == MUL:
        binary = True
        ca = T[b, 0]
        cb = T[a, 0]
    elif op == SQR:
        ca = 2.0 * T[a, 0]
    elif op == DIV:
        b0 = T[b, 0]
        if b0 == 0.0:
            return 1
        binary = True
        cb = -T[i, 0]
        dv = b0
    elif op == RDIVC:
        a0 = T[a, 0]
        if a0 == 0.0:
            return 1
        ca = -T[i, 0]
        dv = a0
    elif op == SQRT:
        y0 = T[i, 0]
        if y0 == 0.0:
            return 1
        dv = 2.0 * y0
    elif op == EXP:
        ca = T[i, 0]
    elif op == EXPM1:  # a' + a' y (unary in a: the two terms of node_gradient)
        v = T[i, 0]
        pa = ptr[a]
        for q in range(ptr[i], ptr[i + 1]):
            g = val[pa + q - ptr[i]]
            val[q] = (1.0 * g + v * g) / 1.0
        return 0
    elif op == LOG1P:
        a0 = T[a, 0]
        if not a0 > -1.0:
            return 1
        dv = 1.0 + a0
    elif op == LOG:
        a0 = T[a, 0]
        if not a0 > 0.0:
            return 1
        dv = a0
    elif op == POW or op == CBRT:
        a0 = T[a, 0]
        if op == CBRT:
            if a0 == 0.0:
                return 1
        elif not a0 > 0.0:
            return 1
        f = (p + 1.0) * 1 - 1
        v = T[i, 0]
        pa = ptr[a]
        for q in range(ptr[i], ptr[i + 1]):
            val[q] = (f * val[pa + q - ptr[i]] * v) / (1 * a0)
        return 0
    elif op == SIN or op == SINH:
        ca = T[c, 0]
        part = c
        cp = -T[i, 0] if op == SIN else T[i, 0]
        src = a
    elif op == TAN or op == TANH:
        ca = T[c, 0]
        part = c
        cp = (2.0 if op == TAN else -2.0) * T[i, 0]
        src = i
    elif op == ASIN or op == ACOS:
        s0 = T[b, 0]
        if not s0 > 0.0:
            return 1
        ca = 1.0 if op == ASIN else -1.0
        dv = s0
    elif op == ATAN:
        dv = T[b, 0]
    elif op == ATAN2:
        q0 = T[c, 0]
        if not q0 > 0.0:
            return 1
        binary = True
        ca = T[b, 0]
        cb = -T[a, 0]
        dv = q0
    elif op == ABS:
        a0 = T[a, 0]
        if a0 == 0.0:
            return 1
        ca = 1.0 if a0 > 0.0 else -1.0
    else:
        return 2
    if binary:
        pa = ptr[a]
        ea = ptr[a + 1]
        pb = ptr[b]
        eb = ptr[b + 1]
        for q in range(ptr[i], ptr[i + 1]):
            cq = col[q]
            ga = 0.0
            if pa < ea and col[pa] == cq:
                ga = val[pa]
                pa += 1
            gb = 0.0
            if pb < eb and col[pb] == cq:
                gb = val[pb]
                pb += 1
            val[q] = (ca * ga + cb * gb) / dv
    else:
        pa = ptr[a]
        for q in range(ptr[i], ptr[i + 1]):
            val[q] = (ca * val[pa + q - ptr[i]]) / dv
    if part >= 0:
        ps = ptr[src]
        for q in range(ptr[part], ptr[part + 1]):
            val[q] = cp * val[ps + q - ptr[part]]
    return 0


@njit(cache=True)
def eval_jacobian_sparse(T, ops, ia, ib, ic, pc, n_in, out, ptr, col, val, optr, x, r, data,
                         check):
    """Outputs ``r`` and the output Jacobian's values ``data`` (aligned with the
    output pattern ``optr``: the rows of the outputs' nodes) at ``x``; ``val``
    receives every node's gradient values. With ``check``, a node whose value or
    gradient is not finite is reported as a failure (as :func:`anm_series` does).
    Returns -1, or the node that failed."""
    f = eval_values(T, ops, ia, ib, ic, pc, n_in, out, x, r)
    if f >= 0:
        return f
    nn = ops.shape[0]
    for j in range(n_in):
        val[ptr[j]] = 1.0
    for i in range(n_in, nn):
        if node_gradient_sparse(T, ptr, col, val, i, ops[i], ia[i], ib[i], ic[i], pc[i]) != 0:
            return i
    if check:
        for i in range(n_in, nn):
            if not math.isfinite(T[i, 0]):
                return i
            for q in range(ptr[i], ptr[i + 1]):
                if not math.isfinite(val[q]):
                    return i
    for j in range(out.shape[0]):
        o = out[j]
        s = optr[j] - ptr[o]
        for q in range(ptr[o], ptr[o + 1]):
            data[q + s] = val[q]
    return -1


@njit(cache=True)
def sweep_rhs(T, ops, ia, ib, ic, pc, n_in, out, k, w):
    """Order ``k`` of every node with the inputs' order-``k`` coefficient zero;
    ``w`` receives the outputs'. Returns -1 or the node that failed."""
    for j in range(n_in):
        T[j, k] = 0.0
    f = eval_order(T, ops, ia, ib, ic, pc, n_in, k)
    if f >= 0:
        return f
    for j in range(out.shape[0]):
        w[j] = T[out[j], k]
    return -1


@njit(cache=True)
def sweep_set_input(T, ptr, col, val, n_in, k, Uk):
    """Set the inputs' order-``k`` coefficient to ``Uk`` and add its linear part
    (the node gradients times ``Uk``, O(nonzeros)) to every node's order ``k``."""
    nn = T.shape[0]
    for j in range(n_in):
        T[j, k] = Uk[j]
    for i in range(n_in, nn):
        s = 0.0
        for q in range(ptr[i], ptr[i + 1]):
            s += val[q] * Uk[col[q]]
        T[i, k] += s


@njit(cache=True)
def perm_parity(p):
    """Sign (+1 or -1) of the permutation ``p`` (cycle decomposition, O(len(p)))."""
    m = p.shape[0]
    seen = np.zeros(m, dtype=np.bool_)
    sign = 1
    for i in range(m):
        if seen[i]:
            continue
        j = i
        length = 0
        while not seen[j]:
            seen[j] = True
            j = p[j]
            length += 1
        if length % 2 == 0:
            sign = -sign
    return sign
