"""Compiled kernels of the array-level tape (:mod:`continuation.arraytape`).

The coefficients of an array tape live in one array ``T`` of shape
``(n_rows, K + 1)``: every array node of the tape owns a contiguous block of
rows, one per element. An elementwise row is evaluated by the scalar
recurrence :func:`continuation._kernels.node_order` (the same formulas and the
same domain checks as the scalar tape); a *linear* row (opcode
:data:`LINEAR`, a product with a constant matrix, a sum, a cumulative sum) is
``sum_e lval[e] * T[lidx[e], k]`` over its entries ``lptr[r] .. lptr[r+1]``,
O(nnz) per order.

The Jacobian is sparse forward mode at row level: :func:`row_pattern` builds,
once, the sorted set of input columns every row depends on (CSR ``gptr``,
``gidx``); :func:`row_gradients` fills the values ``gval`` at a point by the
chain rule (elementwise rows: ``(ca G[a] + cb G[b]) / dv`` with the factors of
:func:`continuation._kernels.node_gradient`; linear rows: ``sum_e w_e G[s_e]``),
in O(entries of the row gradients). :func:`add_gradient_order` updates the
order-``k`` coefficients of every row when the inputs' order-``k`` coefficient
is set (each row's order-``k`` coefficient is affine in it, with the row's
gradient as slope).

Return codes: ``-1`` success, otherwise the row that failed (a domain error,
or for :func:`sweep_orders` a coefficient that is not finite).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import _kernels as K

#: Row opcode of a linear combination of rows (not a scalar-kernel opcode).
LINEAR = 64


@njit(cache=True)
def sweep_order(T, ops, ia, ib, ic, pc, lptr, lidx, lval, start, k):
    """Rows ``start..`` at order ``k``; -1 or the first row that failed."""
    n = ops.shape[0]
    for r in range(start, n):
        op = ops[r]
        if op == LINEAR:
            s = 0.0
            for e in range(lptr[r], lptr[r + 1]):
                s += lval[e] * T[lidx[e], k]
            T[r, k] = s
        elif K.node_order(T, r, op, ia[r], ib[r], ic[r], pc[r], k) != 0:
            return r
    return -1


@njit(cache=True)
def first_nonfinite(T, start, k):
    """The first row ``>= start`` whose order-``k`` coefficient is not finite, or -1."""
    for r in range(start, T.shape[0]):
        if not math.isfinite(T[r, k]):
            return r
    return -1


@njit(cache=True)
def sweep_orders(T, ops, ia, ib, ic, pc, lptr, lidx, lval, n_in, k0, k1):
    """Orders ``k0..k1`` (inputs filled in); stops at a domain error or a
    non-finite coefficient (the caller tells them apart from ``T``)."""
    for k in range(k0, k1 + 1):
        f = sweep_order(T, ops, ia, ib, ic, pc, lptr, lidx, lval, n_in, k)
        if f >= 0:
            return f
        f = first_nonfinite(T, n_in, k)
        if f >= 0:
            return f
    return -1


@njit(cache=True)
def _has_b(op):
    # ops whose order-1 coefficient depends on the first-order coefficient of
    # argument b (node_gradient's "binary" ops, EXPM1 aside: its b is a)
    return op == K.ADD or op == K.SUB or op == K.MUL or op == K.DIV or op == K.ATAN2


@njit(cache=True)
def row_pattern(ops, ia, ib, lptr, lidx, n_in):
    """Sorted input columns each row depends on (CSR ``gptr``, ``gidx``)."""
    n = ops.shape[0]
    gptr = np.zeros(n + 1, dtype=np.int64)
    cap = max(16, 4 * n)
    gidx = np.empty(cap, dtype=np.int64)
    stamp = np.full(max(n_in, 1), -1, dtype=np.int64)
    buf = np.empty(max(n_in, 1), dtype=np.int64)
    nnz = 0
    for r in range(n):
        op = ops[r]
        cnt = 0
        if op == K.INPUT:
            buf[0] = r
            cnt = 1
        elif op == K.CONST:
            cnt = 0
        else:
            if op == LINEAR:
                e0 = lptr[r]
                e1 = lptr[r + 1]
            else:
                e0 = 0
                e1 = 2 if _has_b(op) else 1
            for e in range(e0, e1):
                if op == LINEAR:
                    s = lidx[e]
                elif op == K.PARTNER:
                    s = ia[r]  # the primary row: the same columns
                elif e == 0:
                    s = ia[r]
                else:
                    s = ib[r]
                for q in range(gptr[s], gptr[s + 1]):
                    col = gidx[q]
                    if stamp[col] != r:
                        stamp[col] = r
                        buf[cnt] = col
                        cnt += 1
            if cnt > 1:
                buf[:cnt].sort()
        if nnz + cnt > cap:
            cap = max(2 * cap, nnz + cnt)
            grown = np.empty(cap, dtype=np.int64)
            grown[:nnz] = gidx[:nnz]
            gidx = grown
        for q in range(cnt):
            gidx[nnz + q] = buf[q]
        nnz += cnt
        gptr[r + 1] = nnz
    return gptr, gidx[:nnz].copy()


@njit(cache=True)
def _partials(T, i, op, a, b, c, p):
    """(status, ca, cb, dv, cp, src): the order-1 factors of node_gradient.

    The gradient of row ``i`` is ``(ca G[a] + cb G[b]) / dv`` (``cb`` unused
    for unary ops); a partner row ``c`` (cos of SIN, ...) gets ``cp G[src]``
    (``src`` = -1: no partner). status 1: not analytic here.
    """
    ca = 1.0
    cb = 0.0
    dv = 1.0
    cp = 0.0
    src = -1
    if op == K.ADD:
        cb = 1.0
    elif op == K.SUB:
        cb = -1.0
    elif op == K.NEG or op == K.RSUBC:
        ca = -1.0
    elif op == K.ADDC:
        ca = 1.0
    elif op == K.MULC:
        ca = p
    elif op == K.MUL:
        ca = T[b, 0]
        cb = T[a, 0]
    elif op == K.SQR:
        ca = 2.0 * T[a, 0]
    elif op == K.DIV:
        b0 = T[b, 0]
        if b0 == 0.0:
            return 1, ca, cb, dv, cp, src
        cb = -T[i, 0]
        dv = b0
    elif op == K.RDIVC:
        a0 = T[a, 0]
        if a0 == 0.0:
            return 1, ca, cb, dv, cp, src
        ca = -T[i, 0]
        dv = a0
    elif op == K.SQRT:
        y0 = T[i, 0]
        if y0 == 0.0:
            return 1, ca, cb, dv, cp, src
        dv = 2.0 * y0
    elif op == K.EXP:
        ca = T[i, 0]
    elif op == K.EXPM1:
        ca = 1.0 + T[i, 0]
    elif op == K.LOG1P:
        a0 = T[a, 0]
        if not a0 > -1.0:
            return 1, ca, cb, dv, cp, src
        dv = 1.0 + a0
    elif op == K.LOG:
        a0 = T[a, 0]
        if not a0 > 0.0:
            return 1, ca, cb, dv, cp, src
        dv = a0
    elif op == K.POW or op == K.CBRT:
        a0 = T[a, 0]
        if op == K.CBRT:
            if a0 == 0.0:
                return 1, ca, cb, dv, cp, src
        elif not a0 > 0.0:
            return 1, ca, cb, dv, cp, src
        ca = p * T[i, 0]
        dv = a0
    elif op == K.SIN or op == K.SINH:
        ca = T[c, 0]
        cp = -T[i, 0] if op == K.SIN else T[i, 0]
        src = a
    elif op == K.TAN or op == K.TANH:
        ca = T[c, 0]
        cp = (2.0 if op == K.TAN else -2.0) * T[i, 0]
        src = i
    elif op == K.ASIN or op == K.ACOS:
        s0 = T[b, 0]
        if not s0 > 0.0:
            return 1, ca, cb, dv, cp, src
        ca = 1.0 if op == K.ASIN else -1.0
        dv = s0
    elif op == K.ATAN:
        dv = T[b, 0]
    elif op == K.ATAN2:
        q0 = T[c, 0]
        if not q0 > 0.0:
            return 1, ca, cb, dv, cp, src
        ca = T[b, 0]
        cb = -T[a, 0]
        dv = q0
    elif op == K.ABS:
        a0 = T[a, 0]
        if a0 == 0.0:
            return 1, ca, cb, dv, cp, src
        ca = 1.0 if a0 > 0.0 else -1.0
    else:
        return 2, ca, cb, dv, cp, src
    return 0, ca, cb, dv, cp, src


@njit(cache=True)
def _scatter(gptr, gidx, gval, pos, base, s, coef):
    for q in range(gptr[s], gptr[s + 1]):
        gval[base + pos[gidx[q]]] += coef * gval[q]


@njit(cache=True)
def row_gradients(T, ops, ia, ib, ic, pc, lptr, lidx, lval, gptr, gidx, gval, n_in):
    """Values ``gval`` of every row's gradient (pattern ``gptr``, ``gidx``) at
    the point whose order-0 coefficients are in ``T[:, 0]``; -1 or the row
    whose derivative is not defined there."""
    n = ops.shape[0]
    pos = np.zeros(max(n_in, 1), dtype=np.int64)
    for r in range(n):
        op = ops[r]
        base = gptr[r]
        end = gptr[r + 1]
        if op == K.INPUT:
            gval[base] = 1.0
            continue
        if op == K.CONST or op == K.PARTNER:
            continue
        for q in range(base, end):
            pos[gidx[q]] = q - base
            gval[q] = 0.0
        if op == LINEAR:
            for e in range(lptr[r], lptr[r + 1]):
                _scatter(gptr, gidx, gval, pos, base, lidx[e], lval[e])
            continue
        a = ia[r]
        b = ib[r]
        c = ic[r]
        st, ca, cb, dv, cp, src = _partials(T, r, op, a, b, c, pc[r])
        if st != 0:
            return r
        _scatter(gptr, gidx, gval, pos, base, a, ca)
        if _has_b(op):
            _scatter(gptr, gidx, gval, pos, base, b, cb)
        if dv != 1.0:
            for q in range(base, end):
                gval[q] /= dv
        if src >= 0:
            # the partner row has the same columns as row r (and as src)
            cbase = gptr[c]
            sbase = gptr[src]
            for q in range(end - base):
                gval[cbase + q] = cp * gval[sbase + q]
    return -1


@njit(cache=True)
def gather_rows(gptr, gidx, gval, out, data):
    """The gradient values of the rows ``out`` into ``data`` (CSR order)."""
    m = 0
    for j in range(out.shape[0]):
        o = out[j]
        for q in range(gptr[o], gptr[o + 1]):
            data[m] = gval[q]
            m += 1


@njit(cache=True)
def add_gradient_order(T, ops, gptr, gidx, gval, n_in, k, Uk):
    """Inputs' order-``k`` coefficient := ``Uk``; every row's order-``k``
    coefficient += its gradient . ``Uk`` (rows computed with a zero input)."""
    for j in range(n_in):
        T[j, k] = Uk[j]
    for r in range(n_in, ops.shape[0]):
        if ops[r] == K.CONST:
            continue
        s = 0.0
        for q in range(gptr[r], gptr[r + 1]):
            s += gval[q] * Uk[gidx[q]]
        T[r, k] += s
