"""Compiled kernels of the array-level tape (:mod:`continuation.arraytape`).

Layout: the Taylor coefficients of an array tape live in one array ``C`` of
shape ``(K + 1, n_cols)``, one ROW PER ORDER: ``C[k, r]`` is the order-``k``
coefficient of tape row ``r`` (one tape row per element of an array node), so
the order-``k`` coefficients of a node's elements are contiguous. Columns
``0 .. n_rows - 1`` are the tape rows; the columns after them are *gather
columns*: copies of operand rows that an elementwise node reads in an order
that is not a contiguous run (``lam`` broadcast to every element, ``u[::2]``,
``u[perm]``), filled order by order just before the node that reads them
(:func:`plan_nodes` builds them once per tape).

Evaluation is node by node (:func:`sweep_nodes`): the opcode of an array node
is dispatched once, and :func:`node_block` runs the recurrence of the scalar
kernel (:func:`continuation._kernels.node_order`: the same formulas, the same
order of the floating-point operations, hence bit-identical values, and the
same domain checks) as loops over the node's elements, whose operands are
contiguous runs of columns. A *linear* node (opcode :data:`LINEAR`, a product
with a constant matrix, a sum, a cumulative sum) computes each of its rows as
``sum_e lval[e] * C[k, lidx[e]]`` over its entries ``lptr[r] .. lptr[r+1]``,
O(nnz) per order.

The Jacobian is sparse forward mode at row level: :func:`row_pattern` builds,
once, the sorted set of input columns every row depends on (CSR ``gptr``,
``gidx``); :func:`row_gradients` fills the values ``gval`` at a point by the
chain rule (elementwise rows: ``(ca G[a] + cb G[b]) / dv`` with the factors of
:func:`continuation._kernels.node_gradient`; linear rows: ``sum_e w_e G[s_e]``),
in O(entries of the row gradients), from the order-0 coefficients ``C[0]``.
:func:`add_gradient_order` updates the order-``k`` coefficients of every row
when the inputs' order-``k`` coefficient is set (each row's order-``k``
coefficient is affine in it, with the row's gradient as slope), and refreshes
the gather columns.

Return codes: ``-1`` success, otherwise the tape row that failed (a domain
error; :func:`first_nonfinite`: a coefficient that is not finite).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import _kernels as K

#: Row opcode of a linear combination of rows (not a scalar-kernel opcode).
LINEAR = 64
#: Elements of a node evaluated together (a block's order-k coefficients, 8 KiB,
#: stay in the L1 cache while the lower orders of the operands stream past).
BLOCK = 1024


@njit(cache=True)
def _reads_b(op):
    return (op == K.ADD or op == K.SUB or op == K.MUL or op == K.DIV or op == K.ASIN
            or op == K.ACOS or op == K.ATAN or op == K.ATAN2)


@njit(cache=True)
def _writes_c(op):
    # the partner column (cos of SIN, cosh of SINH, 1 +- tan^2 of TAN/TANH) is written
    return op == K.SIN or op == K.SINH or op == K.TAN or op == K.TANH


@njit(cache=True)
def _operand(idx, s, m, n_rows, xsrc, nx):
    """Base column of the operand rows ``idx[s:s+m]``: their first row when they are
    a contiguous run, else new gather columns (appended to ``xsrc``)."""
    if m == 0:
        return 0, nx
    b0 = idx[s]
    run = True
    for e in range(1, m):
        if idx[s + e] != b0 + e:
            run = False
            break
    if run:
        return b0, nx
    for e in range(m):
        xsrc[nx + e] = idx[s + e]
    return n_rows + nx, nx + m


@njit(cache=True)
def plan_nodes(nop, nst, ia, ib, ic, n_rows):
    """Per array node: its size and the base columns of its operands a, b, c.

    Returns ``(nsz, na, nb, nc, xptr, xsrc, status)``: node ``d`` has ``nsz[d]``
    rows from ``nst[d]``, reads operand a at columns ``na[d] .. na[d] + nsz[d]``
    (the same for b and c), and fills, before it is evaluated, the gather columns
    ``n_rows + xptr[d] .. n_rows + xptr[d + 1]`` with the rows ``xsrc[...]``.
    ``status`` is -1, or a node whose partner rows are not a contiguous run (the
    builder never makes one).
    """
    nn = nst.shape[0]
    nsz = np.zeros(nn, dtype=np.int64)
    na = np.zeros(nn, dtype=np.int64)
    nb = np.zeros(nn, dtype=np.int64)
    nc = np.zeros(nn, dtype=np.int64)
    xptr = np.zeros(nn + 1, dtype=np.int64)
    xsrc = np.empty(max(3 * n_rows, 1), dtype=np.int64)
    nx = 0
    status = -1
    for d in range(nn):
        s = nst[d]
        e = nst[d + 1] if d + 1 < nn else n_rows
        m = e - s
        nsz[d] = m
        op = nop[d]
        if m > 0 and not (op == K.INPUT or op == K.CONST or op == K.PARTNER or op == LINEAR):
            na[d], nx = _operand(ia, s, m, n_rows, xsrc, nx)
            if _reads_b(op):
                nb[d], nx = _operand(ib, s, m, n_rows, xsrc, nx)
            if op == K.ATAN2:
                nc[d], nx = _operand(ic, s, m, n_rows, xsrc, nx)
            elif _writes_c(op):
                c0 = ic[s]
                for q in range(1, m):
                    if ic[s + q] != c0 + q:
                        status = d
                nc[d] = c0
        xptr[d + 1] = nx
    return nsz, na, nb, nc, xptr, xsrc[:nx].copy(), status


@njit(cache=True)
def _conv(C, y, k, x0, z0, m, j0, j1, jw, sgn):
    """``y[e] += (c_j X_j[e]) Z_{k-j}[e]`` for ``j`` in ``j0 .. j1 - 1``, ``X_j`` and
    ``Z_j`` the order-``j`` coefficients of the columns ``x0 ..`` and ``z0 ..``,
    ``c_j = sgn * j`` (``jw``) or ``sgn``: every sum of the scalar recurrences
    (``c_j = 1``: ``X Z``; ``-1``: a subtraction, exactly)."""
    for j in range(j0, j1):
        c = sgn * j if jw else sgn
        X = C[j, x0:x0 + m]
        Z = C[k - j, z0:z0 + m]
        for e in range(m):
            y[e] += (c * X[e]) * Z[e]


@njit(cache=True)
def node_block(C, op, i0, m, a0, b0, c0, pc, k):
    """Order ``k`` of the ``m`` elements of one array node (rows ``i0 ..``).

    Operand ``x`` of element ``e`` is column ``x0 + e``. The recurrences of
    :func:`continuation._kernels.node_order`, evaluated in the same order, with
    its domain checks; returns -1 or the first row that failed. The loops run
    over 1-D views of contiguous columns (so that they vectorise).
    """
    y = C[k, i0:i0 + m]
    p = pc[i0:i0 + m]
    if op == K.CONST:
        if k == 0:
            for e in range(m):
                y[e] = p[e]
        else:
            for e in range(m):
                y[e] = 0.0
        return -1
    A = C[k, a0:a0 + m]
    if op == K.ADD or op == K.SUB:
        B = C[k, b0:b0 + m]
        if op == K.ADD:
            for e in range(m):
                y[e] = A[e] + B[e]
        else:
            for e in range(m):
                y[e] = A[e] - B[e]
        return -1
    if op == K.NEG:
        for e in range(m):
            y[e] = -A[e]
        return -1
    if op == K.ADDC:
        if k == 0:
            for e in range(m):
                y[e] = A[e] + p[e]
        else:
            for e in range(m):
                y[e] = A[e]
        return -1
    if op == K.RSUBC:
        if k == 0:
            for e in range(m):
                y[e] = p[e] - A[e]
        else:
            for e in range(m):
                y[e] = -A[e]
        return -1
    if op == K.MULC:
        for e in range(m):
            y[e] = p[e] * A[e]
        return -1
    A0 = C[0, a0:a0 + m]
    if op == K.MUL:
        for e in range(m):
            y[e] = 0.0
        _conv(C, y, k, a0, b0, m, 0, k + 1, False, 1.0)
        return -1
    if op == K.SQR:
        for e in range(m):
            y[e] = 0.0
        h = (k + 1) // 2
        _conv(C, y, k, a0, a0, m, 0, h, False, 1.0)
        if k % 2 == 0:
            Ah = C[k // 2, a0:a0 + m]
            for e in range(m):
                y[e] = y[e] * 2.0 + Ah[e] * Ah[e]
        else:
            for e in range(m):
                y[e] *= 2.0
        return -1
    if op == K.DIV or op == K.RDIVC:
        # y = a / b (b the divisor); RDIVC: y = p / a
        d0 = b0 if op == K.DIV else a0
        D0 = C[0, d0:d0 + m]
        for e in range(m):
            if D0[e] == 0.0:
                return i0 + e
        if op == K.DIV:
            for e in range(m):
                y[e] = A[e]
        elif k == 0:
            for e in range(m):
                y[e] = p[e]
        else:
            for e in range(m):
                y[e] = 0.0
        _conv(C, y, k, i0, d0, m, 0, k, False, -1.0)
        for e in range(m):
            y[e] /= D0[e]
        return -1
    Y0 = C[0, i0:i0 + m]
    if op == K.SQRT:
        if k == 0:
            for e in range(m):
                if not A0[e] >= 0.0:
                    return i0 + e
                y[e] = math.sqrt(A0[e])
            return -1
        for e in range(m):
            if Y0[e] == 0.0:
                return i0 + e
        for e in range(m):
            y[e] = A[e]
        _conv(C, y, k, i0, i0, m, 1, k, False, -1.0)
        for e in range(m):
            y[e] /= 2.0 * Y0[e]
        return -1
    if op == K.EXP or op == K.EXPM1:
        if k == 0:
            for e in range(m):
                a = A0[e]
                if op == K.EXP:
                    v = math.exp(a) if a < 709.78 else math.inf
                else:
                    v = math.expm1(a) if a < 709.78 else math.inf
                if not math.isfinite(v):
                    return i0 + e
                y[e] = v
            return -1
        if op == K.EXP:
            for e in range(m):
                y[e] = 0.0
        else:
            for e in range(m):
                y[e] = k * A[e]
        _conv(C, y, k, a0, i0, m, 1, k + 1, True, 1.0)
        for e in range(m):
            y[e] /= k
        return -1
    if op == K.LOG or op == K.LOG1P:
        lo = 0.0 if op == K.LOG else -1.0
        for e in range(m):
            if not A0[e] > lo:
                return i0 + e
        if k == 0:
            if op == K.LOG:
                for e in range(m):
                    y[e] = math.log(A0[e])
            else:
                for e in range(m):
                    y[e] = math.log1p(A0[e])
            return -1
        for e in range(m):
            y[e] = 0.0
        _conv(C, y, k, i0, a0, m, 1, k, True, 1.0)
        if op == K.LOG:
            for e in range(m):
                y[e] = (A[e] - y[e] / k) / A0[e]
        else:
            for e in range(m):
                y[e] = (A[e] - y[e] / k) / (1.0 + A0[e])
        return -1
    if op == K.POW or op == K.CBRT:
        if k == 0:
            for e in range(m):
                a = A0[e]
                if op == K.CBRT:
                    v = abs(a) ** (1.0 / 3.0)
                    if v > 0.0:
                        v = (2.0 * v + abs(a) / (v * v)) / 3.0  # one Newton step
                    y[e] = v if a >= 0.0 else -v
                elif a == 0.0 and p[e] > 0.0:
                    y[e] = 0.0  # the value is defined; higher orders are not
                elif not a > 0.0:
                    return i0 + e
                else:
                    y[e] = a ** p[e]
            return -1
        for e in range(m):
            if (A0[e] == 0.0) if op == K.CBRT else (not A0[e] > 0.0):
                return i0 + e
        for e in range(m):
            y[e] = 0.0
        for j in range(1, k + 1):
            Aj = C[j, a0:a0 + m]
            Yj = C[k - j, i0:i0 + m]
            for e in range(m):
                y[e] += ((p[e] + 1.0) * j - k) * Aj[e] * Yj[e]
        for e in range(m):
            y[e] /= k * A0[e]
        return -1
    yc = C[k, c0:c0 + m]
    if op == K.SIN or op == K.SINH:
        if k == 0:
            if op == K.SIN:
                for e in range(m):
                    y[e] = math.sin(A0[e])
                    yc[e] = math.cos(A0[e])
            else:
                for e in range(m):
                    y[e] = math.sinh(A0[e])
                    yc[e] = math.cosh(A0[e])
            return -1
        for e in range(m):
            y[e] = 0.0
            yc[e] = 0.0
        _conv(C, y, k, a0, c0, m, 1, k + 1, True, 1.0)
        _conv(C, yc, k, a0, i0, m, 1, k + 1, True, 1.0)
        if op == K.SIN:
            for e in range(m):
                y[e] /= k
                yc[e] = -yc[e] / k
        else:
            for e in range(m):
                y[e] /= k
                yc[e] /= k
        return -1
    if op == K.TAN or op == K.TANH:
        if k == 0:
            for e in range(m):
                a = A0[e]
                if op == K.TAN:
                    if abs(math.cos(a)) <= K._TAN_POLE * max(1.0, abs(a)):
                        return i0 + e
                    v = math.tan(a)
                else:
                    v = math.tanh(a)
                if not math.isfinite(v):
                    return i0 + e
                y[e] = v
                if op == K.TAN:
                    yc[e] = 1.0 + v * v
                else:
                    # sech^2 directly: 1 - tanh^2 cancels (it is exactly 0 from |a0| ~ 19.1)
                    ch = math.cosh(a)
                    yc[e] = 1.0 / (ch * ch)
            return -1
        sg = 1.0 if op == K.TAN else -1.0
        for e in range(m):
            y[e] = 0.0
            yc[e] = 0.0
        _conv(C, y, k, a0, c0, m, 1, k + 1, True, 1.0)
        for e in range(m):
            y[e] /= k
        _conv(C, yc, k, i0, i0, m, 0, k + 1, False, 1.0)
        for e in range(m):
            yc[e] = sg * yc[e]
        return -1
    B0 = C[0, b0:b0 + m]
    if op == K.ASIN or op == K.ACOS or op == K.ATAN:
        # y' * s = +-a' with s = sqrt(1 - a^2) (ATAN: y' * q = a', q = 1 + a^2) in node b
        if k == 0:
            for e in range(m):
                a = A0[e]
                if op == K.ATAN:
                    y[e] = math.atan(a)
                elif not abs(a) <= 1.0:
                    return i0 + e
                else:
                    y[e] = math.asin(a) if op == K.ASIN else math.acos(a)
            return -1
        if op != K.ATAN:
            for e in range(m):
                if not B0[e] > 0.0:
                    return i0 + e
        for e in range(m):
            y[e] = 0.0
        _conv(C, y, k, i0, b0, m, 1, k, True, 1.0)
        if op == K.ACOS:
            for e in range(m):
                y[e] = (-A[e] - y[e] / k) / B0[e]
        else:
            for e in range(m):
                y[e] = (A[e] - y[e] / k) / B0[e]
        return -1
    if op == K.ATAN2:
        Q0 = C[0, c0:c0 + m]
        for e in range(m):
            if not Q0[e] > 0.0:
                return i0 + e
        if k == 0:
            for e in range(m):
                y[e] = math.atan2(A0[e], B0[e])
            return -1
        for e in range(m):
            y[e] = 0.0
        for j in range(1, k + 1):
            Aj = C[j, a0:a0 + m]
            Bj = C[j, b0:b0 + m]
            Ak = C[k - j, a0:a0 + m]
            Bk = C[k - j, b0:b0 + m]
            for e in range(m):
                y[e] += j * (Aj[e] * Bk[e] - Bj[e] * Ak[e])
        _conv(C, y, k, i0, c0, m, 1, k, True, -1.0)
        for e in range(m):
            y[e] /= k * Q0[e]
        return -1
    if op == K.ABS:
        for e in range(m):
            if A0[e] == 0.0 and k > 0:
                return i0 + e
            y[e] = A[e] if A0[e] > 0.0 else -A[e]
        return -1
    return i0  # an opcode without a recurrence


@njit(cache=True)
def sweep_nodes(C, nop, nst, nsz, na, nb, nc, xptr, xsrc, n_rows, pc, lptr, lidx, lval, k):
    """Every node after the inputs at order ``k``; -1 or the first row that failed."""
    y = C[k]
    for d in range(1, nop.shape[0]):
        for q in range(xptr[d], xptr[d + 1]):
            y[n_rows + q] = y[xsrc[q]]
        op = nop[d]
        i0 = nst[d]
        m = nsz[d]
        if op == LINEAR:
            for r in range(i0, i0 + m):
                s = 0.0
                for e in range(lptr[r], lptr[r + 1]):
                    s += lval[e] * y[lidx[e]]
                y[r] = s
        elif op != K.PARTNER and op != K.INPUT:
            # in blocks of BLOCK elements: the order-k coefficients being accumulated
            # stay in the L1 cache while the lower orders stream past
            a0 = na[d]
            b0 = nb[d]
            c0 = nc[d]
            for e0 in range(0, m, BLOCK):
                f = node_block(C, op, i0 + e0, min(BLOCK, m - e0), a0 + e0, b0 + e0,
                               c0 + e0, pc, k)
                if f >= 0:
                    return f
    return -1


@njit(cache=True)
def first_nonfinite(C, start, stop, k):
    """The first row in ``start .. stop - 1`` whose order-``k`` coefficient is not
    finite, or -1."""
    y = C[k]
    for r in range(start, stop):
        if not math.isfinite(y[r]):
            return r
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
def _partials(T0, i, op, a, b, c, p):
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
        ca = T0[b]
        cb = T0[a]
    elif op == K.SQR:
        ca = 2.0 * T0[a]
    elif op == K.DIV:
        b0 = T0[b]
        if b0 == 0.0:
            return 1, ca, cb, dv, cp, src
        cb = -T0[i]
        dv = b0
    elif op == K.RDIVC:
        a0 = T0[a]
        if a0 == 0.0:
            return 1, ca, cb, dv, cp, src
        ca = -T0[i]
        dv = a0
    elif op == K.SQRT:
        y0 = T0[i]
        if y0 == 0.0:
            return 1, ca, cb, dv, cp, src
        dv = 2.0 * y0
    elif op == K.EXP:
        ca = T0[i]
    elif op == K.EXPM1:
        ca = 1.0 + T0[i]
    elif op == K.LOG1P:
        a0 = T0[a]
        if not a0 > -1.0:
            return 1, ca, cb, dv, cp, src
        dv = 1.0 + a0
    elif op == K.LOG:
        a0 = T0[a]
        if not a0 > 0.0:
            return 1, ca, cb, dv, cp, src
        dv = a0
    elif op == K.POW or op == K.CBRT:
        a0 = T0[a]
        if op == K.CBRT:
            if a0 == 0.0:
                return 1, ca, cb, dv, cp, src
        elif not a0 > 0.0:
            return 1, ca, cb, dv, cp, src
        ca = p * T0[i]
        dv = a0
    elif op == K.SIN or op == K.SINH:
        ca = T0[c]
        cp = -T0[i] if op == K.SIN else T0[i]
        src = a
    elif op == K.TAN or op == K.TANH:
        ca = T0[c]
        cp = (2.0 if op == K.TAN else -2.0) * T0[i]
        src = i
    elif op == K.ASIN or op == K.ACOS:
        s0 = T0[b]
        if not s0 > 0.0:
            return 1, ca, cb, dv, cp, src
        ca = 1.0 if op == K.ASIN else -1.0
        dv = s0
    elif op == K.ATAN:
        dv = T0[b]
    elif op == K.ATAN2:
        q0 = T0[c]
        if not q0 > 0.0:
            return 1, ca, cb, dv, cp, src
        ca = T0[b]
        cb = -T0[a]
        dv = q0
    elif op == K.ABS:
        a0 = T0[a]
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
def row_gradients(T0, ops, ia, ib, ic, pc, lptr, lidx, lval, gptr, gidx, gval, n_in):
    """Values ``gval`` of every row's gradient (pattern ``gptr``, ``gidx``) at
    the point whose order-0 coefficients are ``T0`` (``C[0]``); -1 or the row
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
        st, ca, cb, dv, cp, src = _partials(T0, r, op, a, b, c, pc[r])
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
def add_gradient_order(C, ops, gptr, gidx, gval, n_in, k, Uk, xsrc):
    """Inputs' order-``k`` coefficient := ``Uk``; every row's order-``k``
    coefficient += its gradient . ``Uk`` (rows computed with a zero input);
    the gather columns copied anew."""
    y = C[k]
    for j in range(n_in):
        y[j] = Uk[j]
    n = ops.shape[0]
    for r in range(n_in, n):
        if ops[r] == K.CONST:
            continue
        s = 0.0
        for q in range(gptr[r], gptr[r + 1]):
            s += gval[q] * Uk[gidx[q]]
        y[r] += s
    for q in range(xsrc.shape[0]):
        y[n + q] = y[xsrc[q]]
