"""The node-level kernels of the array tape (continuation._array_kernels.node_block).

Each array node is evaluated as loops over its elements, in blocks of
``_array_kernels.BLOCK`` elements, on a coefficient array with one row per order
(``C[k, r]``), with operands that are not contiguous runs copied into gather
columns. The reference is the scalar tape (one node per scalar operation, the
compiled ``_kernels.node_order``): the node kernels are written to perform the
same floating-point operations in the same order, so the comparisons here are
EXACT (tolerance 0), on nodes longer than one block, with strided, reversed,
permuted and broadcast operands.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexkin.continuation import TaylorDomainError, trace
from flexkin.continuation import _array_kernels as AK
from flexkin.continuation.arraytape import trace_array

M = AK.BLOCK + 77           # every node spans two blocks, the second one partial
N = 2 * M
PERM = np.random.default_rng(5).permutation(M)


def every_op(u, lam):
    """Every elementwise recurrence, each on operands of a different access pattern."""
    a = u[:M]                   # a contiguous run
    b = u[M:]                   # another one
    s = u[::2]                  # strided: gather columns
    r = np.flip(u[M:])          # reversed: gather columns
    q = np.take(u[:M], PERM)    # permuted: gather columns
    parts = [
        a + b, a - s, -r, a + 1.5, 2.0 - q, 3.0 * s, a * b, s * r, s ** 2, a / (b + 1.0),
        1.0 / (q + 0.5), np.sqrt(s + 0.1), np.exp(r), np.expm1(a), np.log(q + 0.2),
        np.log1p(s), a ** 2.5, np.cbrt(r - 0.3), np.sin(s), np.cos(q), np.sinh(r),
        np.cosh(a), np.tan(a), np.tanh(s), np.arcsin(0.9 * r), np.arccos(0.8 * q),
        np.arctan(b), np.arctan2(s, r + 0.1), np.abs(q - 0.35), np.hypot(a, r),
        lam * np.exp(a), lam * s + lam ** 2, np.sin(lam) * b, a / lam,
    ]
    return np.concatenate(parts)


def _point(rng):
    x = rng.uniform(0.1, 0.6, N + 1)
    x[-1] = 0.7  # lam
    return x


@pytest.fixture(scope="module")
def tapes():
    call = lambda x: every_op(x[:-1], x[-1])  # noqa: E731
    return trace_array(every_op, N + 1, call=call), trace(every_op, N + 1, call=call)


def test_operands_of_every_access_pattern_are_exercised(tapes):
    at, _ = tapes
    # the strided, reversed and permuted operands and the broadcast lam are gathered
    assert at.n_cols > at.n_rows + 3 * M
    # nodes longer than one block
    sizes = np.diff(np.append(at.node_start, at.n_rows))
    assert np.sum(sizes > AK.BLOCK) >= 30


def test_values_and_series_are_bit_identical_to_the_scalar_tape(tapes):
    at, st_ = tapes
    rng = np.random.default_rng(1)
    x = _point(rng)
    np.testing.assert_array_equal(at.values(x), st_.values(x))
    K = 12
    C = rng.normal(size=(K + 1, N + 1)) * 0.2
    C[0] = x
    np.testing.assert_array_equal(at.series(C), st_.series(C))


def _close(a, ref):
    """Normwise per order, 1e-12 relative (set_input adds gradient . U_k to the
    zero-input coefficients: the same value as a direct sweep up to rounding)."""
    a, ref = np.atleast_2d(a), np.atleast_2d(ref)
    scale = np.maximum(np.max(np.abs(ref), axis=1), 1.0)
    return np.all(np.max(np.abs(a - ref), axis=1) <= 1e-12 * scale)


def test_sweep_matches_the_scalar_series(tapes):
    """rhs / set_input order by order (the gather columns refreshed after every
    set_input) against scalar series of the same input coefficients."""
    at, st_ = tapes
    rng = np.random.default_rng(2)
    K = 6
    C = rng.normal(size=(K + 1, N + 1)) * 0.2
    C[0] = _point(rng)
    sw = at.sweep(K)
    sw.begin(C[0])
    for k in range(1, K + 1):
        w = sw.rhs(k)
        Z = C[:k + 1].copy()
        Z[k] = 0.0
        ref = st_.series(Z)[k]
        if k == 1:  # no set_input before it: the same operations
            np.testing.assert_array_equal(w, ref)
        assert _close(w, ref)
        sw.set_input(k, C[k])
    assert _close(sw.T[at.out].T, st_.series(C))


@pytest.mark.parametrize("where", [3, AK.BLOCK + 40])
def test_a_domain_error_reports_the_first_failing_element(where):
    """log of a node whose elements ``where`` and ``where + 9`` are negative: the
    failing row is the first of them, in the first or in the second block."""
    def f(x):
        return np.log(x - 0.5)

    at = trace_array(f, M, call=f)
    st_ = trace(f, M, call=f)
    x = np.ones(M)
    x[where] = x[where + 9] = 0.25
    with pytest.raises(TaylorDomainError) as ea:
        at.values(x)
    with pytest.raises(TaylorDomainError) as es:
        st_.values(x)
    assert str(ea.value) == str(es.value)
    log_start = int(at.node_start[at.node_op.tolist().index(AK.K.LOG)])
    assert ea.value.node == log_start + where
    C = np.zeros((3, M))
    C[0] = 1.0
    C[0, where] = 0.5          # log(0): fails at every order
    with pytest.raises(TaylorDomainError) as ea:
        at.series(C)
    assert ea.value.node == log_start + where


def scalar_ops(u, lam):
    """The same recurrences as scalar code: every node has one row (the path through
    the scalar kernel on the transposed coefficients)."""
    a, b, s, r = u[0], u[1], u[2], u[3]
    return [a + b, a - s, -r, a + 1.5, 2.0 - b, 3.0 * s, a * b, s * r, s ** 2, a / (b + 1.0),
            1.0 / (b + 0.5), np.sqrt(s + 0.1), np.exp(r), np.expm1(a), np.log(b + 0.2),
            np.log1p(s), a ** 2.5, np.cbrt(r - 0.3), np.sin(s), np.cos(b), np.sinh(r),
            np.cosh(a), np.tan(a), np.tanh(s), np.arcsin(0.9 * r), np.arccos(0.8 * b),
            np.arctan(b), np.arctan2(s, r + 0.1), np.abs(b - 0.35), np.hypot(a, r),
            lam * np.exp(a), lam * s + lam ** 2, np.sin(lam) * b, a / lam]


def test_nodes_of_one_row_are_bit_identical_to_the_scalar_tape():
    call = lambda x: scalar_ops(x[:-1], x[-1])  # noqa: E731
    at, st_ = trace_array(scalar_ops, 5, call=call), trace(scalar_ops, 5, call=call)
    sizes = np.diff(np.append(at.node_start, at.n_rows))
    assert np.all(sizes[1:] == 1)
    rng = np.random.default_rng(3)
    C = rng.normal(size=(13, 5)) * 0.2
    C[0] = [0.3, 0.45, 0.2, 0.55, 0.7]
    np.testing.assert_array_equal(at.values(C[0]), st_.values(C[0]))
    np.testing.assert_array_equal(at.series(C), st_.series(C))
    x = C[0].copy()
    x[1] = -0.4                # log(b + 0.2) of a negative number
    with pytest.raises(TaylorDomainError) as ea:
        at.values(x)
    with pytest.raises(TaylorDomainError) as es:
        st_.values(x)
    assert str(ea.value) == str(es.value)
