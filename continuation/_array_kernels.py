"""Compiled kernels of the array-level tape (:mod:`continuation.arraytape`).

Layout: the Taylor coefficients of an array tape live in one array ``C`` of
shape ``(K + 1, n_cols)``, one ROW PER ORDER: ``C[k, r]`` is the order-``k``
coefficient of tape row ``r`` (one tape row per element of an array node), so
the order-``k`` coefficients of a node's elements are contiguous. Columns
``0 .. n_rows - 1`` are the tape rows; the columns after them are *gather
columns*: copies of operand rows that an elementwise node reads in an order
that is not a contiguous run (``lam`` broadcast to every element, ``u[::2]``,
``u[perm]``), filled order by order just before the node that reads them
(:func:`plan_nodes`, numpy, builds them once per tape).

Evaluation is node by node (:func:`sweep_nodes`): the opcode of an array node
is dispatched once, and :func:`node_block` runs the recurrence of the scalar
kernel (:func:`continuation._kernels.node_order`: the same formulas, the same
order of the floating-point operations, hence bit-identical values, and the
same domain checks) as loops over the node's elements, whose operands are
contiguous runs of columns, in blocks of :data:`BLOCK` elements. A node of one
row (scalar code, ``u[i]`` in a loop) is evaluated by ``node_order`` itself, on
the transposed view ``C.T`` (the scalar kernel's layout), which costs less per
node than the loops' set-up. A *linear* node (opcode :data:`LINEAR`, a product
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


def plan_nodes(nop, nst, ia, ib, ic, n_rows):
    """Per array node: its size and the base columns of its operands a, b, c (numpy).

    Returns ``(nsz, na, nb, nc, xptr, xsrc, status)``: node ``d`` has ``nsz[d]``
    rows from ``nst[d]`` and reads operand a at columns ``na[d] .. na[d] + nsz[d]``
    (the same for b and c): its first row when the operand's rows are a contiguous
    run, else gather columns ``n_rows + xptr[d] ..`` (``xptr[d] .. xptr[d + 1]``
    for all the node's gathered operands, a then b then c), filled before the node
    is evaluated with the rows ``xsrc[...]``. ``status`` is -1, or a node whose
    partner rows (written by SIN, SINH, TAN, TANH) are not a contiguous run (the
    builder never makes one).
    """
    nn = nst.shape[0]
    nsz = np.diff(np.append(nst, n_rows)).astype(np.int64)
    live = (nsz > 0) & ~np.isin(nop, (K.INPUT, K.CONST, K.PARTNER, LINEAR))
    first = np.minimum(nst, max(n_rows - 1, 0))
    node_of_row = np.repeat(np.arange(nn), nsz)
    inner = np.ones(n_rows, dtype=bool)  # rows that are not the first of their node
    inner[nst[nsz > 0]] = False

    def is_run(idx):
        brk = np.zeros(n_rows, dtype=bool)
        brk[1:] = idx[1:] != idx[:-1] + 1
        return np.bincount(node_of_row, weights=brk & inner, minlength=nn) == 0

    slots = (ia, ib, ic)
    uses = (live, live & np.isin(nop, (K.ADD, K.SUB, K.MUL, K.DIV, K.ASIN, K.ACOS, K.ATAN,
                                       K.ATAN2)), live & (nop == K.ATAN2))
    runs = [is_run(idx) for idx in slots]
    writes_c = live & np.isin(nop, (K.SIN, K.SINH, K.TAN, K.TANH))
    bad = np.flatnonzero(writes_c & ~runs[2])
    status = int(bad[0]) if bad.size else -1
    gathered = np.stack([u & ~r for u, r in zip(uses, runs)], axis=1)  # (nn, 3)
    seg_size = np.where(gathered, nsz[:, None], 0)
    seg_off = np.cumsum(seg_size.ravel()).reshape(nn, 3) - seg_size  # node-major order
    xptr = np.zeros(nn + 1, dtype=np.int64)
    np.cumsum(seg_size.sum(axis=1), out=xptr[1:])
    bases = []
    for s, (idx, u) in enumerate(zip(slots, uses)):
        base = np.where(u, idx[first], 0) if n_rows else np.zeros(nn, np.int64)
        if s == 2:
            base = np.where(writes_c, idx[first] if n_rows else 0, base)
        bases.append(np.where(gathered[:, s], n_rows + seg_off[:, s], base).astype(np.int64))
    d, s = np.nonzero(gathered)  # the segments, node-major, a b c within a node
    m = nsz[d]
    rows = np.repeat(nst[d] - np.cumsum(m) + m, m) + np.arange(int(m.sum()))
    which = np.repeat(s, m)
    xsrc = np.select([which == 0, which == 1], [ia[rows], ib[rows]], ic[rows]) if rows.size \
        else np.zeros(0, np.int64)
    return nsz, bases[0], bases[1], bases[2], xptr, xsrc.astype(np.int64), status


@njit(cache=True)
def _conv(C, k, Y, X, Z, M, j0, j1, jw, sgn):
    """``C[k, Y + e] += (c_j C[j, X + e]) C[k - j, Z + e]`` for ``j`` in ``j0 .. j1 - 1``
    and the ``M`` elements ``e``, ``c_j = sgn * j`` (``jw``) or ``sgn``: every sum of
    the scalar recurrences (``c_j = 1``: ``X Z``; ``-1``: a subtraction, exactly).
    Column offsets are unsigned (no negative-index wraparound: the loop vectorises)."""
    for j in range(j0, j1):
        c = sgn * j if jw else sgn
        for e in range(M):
            C[k, Y + e] += (c * C[j, X + e]) * C[k - j, Z + e]


@njit(cache=True)
def node_block(C, op, i0, m, a0, b0, c0, pc, k):
    """Order ``k`` of the ``m`` elements of one array node (rows ``i0 ..``).

    Operand ``x`` of element ``e`` is column ``x0 + e``. The recurrences of
    :func:`continuation._kernels.node_order`, evaluated in the same order, with
    its domain checks; returns -1 or the first row that failed.
    """
    # unsigned column offsets: no negative-index wraparound, so the loops vectorise
    I = np.uint64(i0)
    Ia = np.uint64(a0)
    Ib = np.uint64(b0)
    Ic = np.uint64(c0)
    M = np.uint64(m)
    if op == K.CONST:
        if k == 0:
            for e in range(M):
                C[k, I + e] = pc[I + e]
        else:
            for e in range(M):
                C[k, I + e] = 0.0
        return -1
    if op == K.ADD or op == K.SUB:
        if op == K.ADD:
            for e in range(M):
                C[k, I + e] = C[k, Ia + e] + C[k, Ib + e]
        else:
            for e in range(M):
                C[k, I + e] = C[k, Ia + e] - C[k, Ib + e]
        return -1
    if op == K.NEG:
        for e in range(M):
            C[k, I + e] = -C[k, Ia + e]
        return -1
    if op == K.ADDC:
        if k == 0:
            for e in range(M):
                C[k, I + e] = C[k, Ia + e] + pc[I + e]
        else:
            for e in range(M):
                C[k, I + e] = C[k, Ia + e]
        return -1
    if op == K.RSUBC:
        if k == 0:
            for e in range(M):
                C[k, I + e] = pc[I + e] - C[k, Ia + e]
        else:
            for e in range(M):
                C[k, I + e] = -C[k, Ia + e]
        return -1
    if op == K.MULC:
        for e in range(M):
            C[k, I + e] = pc[I + e] * C[k, Ia + e]
        return -1
    if op == K.MUL:
        for e in range(M):
            C[k, I + e] = 0.0
        _conv(C, k, I, Ia, Ib, M, 0, k + 1, False, 1.0)
        return -1
    if op == K.SQR:
        for e in range(M):
            C[k, I + e] = 0.0
        h = (k + 1) // 2
        _conv(C, k, I, Ia, Ia, M, 0, h, False, 1.0)
        if k % 2 == 0:
            for e in range(M):
                C[k, I + e] = C[k, I + e] * 2.0 + C[k // 2, Ia + e] * C[k // 2, Ia + e]
        else:
            for e in range(M):
                C[k, I + e] *= 2.0
        return -1
    if op == K.DIV or op == K.RDIVC:
        # y = a / b (b the divisor); RDIVC: y = p / a
        Id = Ib if op == K.DIV else Ia
        for e in range(M):
            if C[0, Id + e] == 0.0:
                return i0 + np.int64(e)
        if op == K.DIV:
            for e in range(M):
                C[k, I + e] = C[k, Ia + e]
        elif k == 0:
            for e in range(M):
                C[k, I + e] = pc[I + e]
        else:
            for e in range(M):
                C[k, I + e] = 0.0
        _conv(C, k, I, I, Id, M, 0, k, False, -1.0)
        for e in range(M):
            C[k, I + e] /= C[0, Id + e]
        return -1
    if op == K.SQRT:
        if k == 0:
            for e in range(M):
                if not C[0, Ia + e] >= 0.0:
                    return i0 + np.int64(e)
                C[k, I + e] = math.sqrt(C[0, Ia + e])
            return -1
        for e in range(M):
            if C[0, I + e] == 0.0:
                return i0 + np.int64(e)
        for e in range(M):
            C[k, I + e] = C[k, Ia + e]
        _conv(C, k, I, I, I, M, 1, k, False, -1.0)
        for e in range(M):
            C[k, I + e] /= 2.0 * C[0, I + e]
        return -1
    if op == K.EXP or op == K.EXPM1:
        if k == 0:
            for e in range(M):
                a = C[0, Ia + e]
                if op == K.EXP:
                    v = math.exp(a) if a < 709.78 else math.inf
                else:
                    v = math.expm1(a) if a < 709.78 else math.inf
                if not math.isfinite(v):
                    return i0 + np.int64(e)
                C[k, I + e] = v
            return -1
        if op == K.EXP:
            for e in range(M):
                C[k, I + e] = 0.0
        else:
            for e in range(M):
                C[k, I + e] = k * C[k, Ia + e]
        _conv(C, k, I, Ia, I, M, 1, k + 1, True, 1.0)
        for e in range(M):
            C[k, I + e] /= k
        return -1
    if op == K.LOG or op == K.LOG1P:
        lo = 0.0 if op == K.LOG else -1.0
        for e in range(M):
            if not C[0, Ia + e] > lo:
                return i0 + np.int64(e)
        if k == 0:
            if op == K.LOG:
                for e in range(M):
                    C[k, I + e] = math.log(C[0, Ia + e])
            else:
                for e in range(M):
                    C[k, I + e] = math.log1p(C[0, Ia + e])
            return -1
        for e in range(M):
            C[k, I + e] = 0.0
        _conv(C, k, I, I, Ia, M, 1, k, True, 1.0)
        if op == K.LOG:
            for e in range(M):
                C[k, I + e] = (C[k, Ia + e] - C[k, I + e] / k) / C[0, Ia + e]
        else:
            for e in range(M):
                C[k, I + e] = (C[k, Ia + e] - C[k, I + e] / k) / (1.0 + C[0, Ia + e])
        return -1
    if op == K.POW or op == K.CBRT:
        if k == 0:
            for e in range(M):
                a = C[0, Ia + e]
                if op == K.CBRT:
                    v = abs(a) ** (1.0 / 3.0)
                    if v > 0.0:
                        v = (2.0 * v + abs(a) / (v * v)) / 3.0  # one Newton step
                    C[k, I + e] = v if a >= 0.0 else -v
                elif a == 0.0 and pc[I + e] > 0.0:
                    C[k, I + e] = 0.0  # the value is defined; higher orders are not
                elif not a > 0.0:
                    return i0 + np.int64(e)
                else:
                    C[k, I + e] = a ** pc[I + e]
            return -1
        for e in range(M):
            if (C[0, Ia + e] == 0.0) if op == K.CBRT else (not C[0, Ia + e] > 0.0):
                return i0 + np.int64(e)
        for e in range(M):
            C[k, I + e] = 0.0
        for j in range(1, k + 1):
            for e in range(M):
                C[k, I + e] += ((pc[I + e] + 1.0) * j - k) * C[j, Ia + e] * C[k - j, I + e]
        for e in range(M):
            C[k, I + e] /= k * C[0, Ia + e]
        return -1
    if op == K.SIN or op == K.SINH:
        if k == 0:
            if op == K.SIN:
                for e in range(M):
                    C[k, I + e] = math.sin(C[0, Ia + e])
                    C[k, Ic + e] = math.cos(C[0, Ia + e])
            else:
                for e in range(M):
                    C[k, I + e] = math.sinh(C[0, Ia + e])
                    C[k, Ic + e] = math.cosh(C[0, Ia + e])
            return -1
        for e in range(M):
            C[k, I + e] = 0.0
            C[k, Ic + e] = 0.0
        _conv(C, k, I, Ia, Ic, M, 1, k + 1, True, 1.0)
        _conv(C, k, Ic, Ia, I, M, 1, k + 1, True, 1.0)
        if op == K.SIN:
            for e in range(M):
                C[k, I + e] /= k
                C[k, Ic + e] = -C[k, Ic + e] / k
        else:
            for e in range(M):
                C[k, I + e] /= k
                C[k, Ic + e] /= k
        return -1
    if op == K.TAN or op == K.TANH:
        if k == 0:
            for e in range(M):
                a = C[0, Ia + e]
                if op == K.TAN:
                    if abs(math.cos(a)) <= K._TAN_POLE * max(1.0, abs(a)):
                        return i0 + np.int64(e)
                    v = math.tan(a)
                else:
                    v = math.tanh(a)
                if not math.isfinite(v):
                    return i0 + np.int64(e)
                C[k, I + e] = v
                if op == K.TAN:
                    C[k, Ic + e] = 1.0 + v * v
                else:
                    # sech^2 directly: 1 - tanh^2 cancels (it is exactly 0 from |a0| ~ 19.1)
                    ch = math.cosh(a)
                    C[k, Ic + e] = 1.0 / (ch * ch)
            return -1
        sg = 1.0 if op == K.TAN else -1.0
        for e in range(M):
            C[k, I + e] = 0.0
            C[k, Ic + e] = 0.0
        _conv(C, k, I, Ia, Ic, M, 1, k + 1, True, 1.0)
        for e in range(M):
            C[k, I + e] /= k
        _conv(C, k, Ic, I, I, M, 0, k + 1, False, 1.0)
        for e in range(M):
            C[k, Ic + e] = sg * C[k, Ic + e]
        return -1
    if op == K.ASIN or op == K.ACOS or op == K.ATAN:
        # y' * s = +-a' with s = sqrt(1 - a^2) (ATAN: y' * q = a', q = 1 + a^2) in node b
        if k == 0:
            for e in range(M):
                a = C[0, Ia + e]
                if op == K.ATAN:
                    C[k, I + e] = math.atan(a)
                elif not abs(a) <= 1.0:
                    return i0 + np.int64(e)
                else:
                    C[k, I + e] = math.asin(a) if op == K.ASIN else math.acos(a)
            return -1
        if op != K.ATAN:
            for e in range(M):
                if not C[0, Ib + e] > 0.0:
                    return i0 + np.int64(e)
        for e in range(M):
            C[k, I + e] = 0.0
        _conv(C, k, I, I, Ib, M, 1, k, True, 1.0)
        if op == K.ACOS:
            for e in range(M):
                C[k, I + e] = (-C[k, Ia + e] - C[k, I + e] / k) / C[0, Ib + e]
        else:
            for e in range(M):
                C[k, I + e] = (C[k, Ia + e] - C[k, I + e] / k) / C[0, Ib + e]
        return -1
    if op == K.ATAN2:
        for e in range(M):
            if not C[0, Ic + e] > 0.0:
                return i0 + np.int64(e)
        if k == 0:
            for e in range(M):
                C[k, I + e] = math.atan2(C[0, Ia + e], C[0, Ib + e])
            return -1
        for e in range(M):
            C[k, I + e] = 0.0
        for j in range(1, k + 1):
            for e in range(M):
                C[k, I + e] += j * (C[j, Ia + e] * C[k - j, Ib + e]
                                    - C[j, Ib + e] * C[k - j, Ia + e])
        _conv(C, k, I, I, Ic, M, 1, k, True, -1.0)
        for e in range(M):
            C[k, I + e] /= k * C[0, Ic + e]
        return -1
    if op == K.ABS:
        for e in range(M):
            if C[0, Ia + e] == 0.0 and k > 0:
                return i0 + np.int64(e)
            C[k, I + e] = C[k, Ia + e] if C[0, Ia + e] > 0.0 else -C[k, Ia + e]
        return -1
    return i0  # an opcode without a recurrence


@njit(cache=True)
def sweep_nodes(C, nop, nst, nsz, na, nb, nc, xptr, xsrc, n_rows, pc, lptr, lidx, lval, k):
    """Every node after the inputs at order ``k``; -1 or the first row that failed."""
    y = C[k]
    CT = C.T  # (n_cols, K + 1): the layout of the scalar kernel, for nodes of one row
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
            a0 = na[d]
            b0 = nb[d]
            c0 = nc[d]
            if m == 1:
                # a node of one row (scalar code, ``u[i]`` in a loop): the scalar kernel
                # itself on the transposed view, without the loops' set-up per node
                if K.node_order(CT, i0, op, a0, b0, c0, pc[i0], k) != 0:
                    return i0
                continue
            # in blocks of BLOCK elements: the order-k coefficients being accumulated
            # stay in the L1 cache while the lower orders stream past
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
