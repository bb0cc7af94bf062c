"""The traced tape (trace + Tape.series / Tape.jacobian) against the eager Taylor class.

Both run the same recurrences (``continuation._kernels.node_order``): the tape
order by order over all its nodes, the eager class op by op over whole series.
On random expression trees the coefficients must agree to rounding: normwise
relative difference <= 1e-13 per output (in practice they are bit-identical),
and where one raises a TaylorDomainError so does the other. Jacobians are
compared with central finite differences (h = 1e-6 max(1, |x|), stated
tolerance 1e-6 (1 + max|J|)) and with order-1 series (exact, 1e-14).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from flexkin.continuation import Taylor, TaylorDomainError, trace
from flexkin.continuation import _kernels as KN

ORDER = 16
N_IN = 3
# what a non-analytic or overflowing composition may raise (ZeroDivisionError:
# a series divided by the number 0, as for Python floats)
ERRORS = (TaylorDomainError, ZeroDivisionError)

UNARY = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log,
    "sqrt": np.sqrt, "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh,
    "arcsin": np.arcsin, "arccos": np.arccos, "arctan": np.arctan, "abs": np.abs,
    "log10": np.log10, "log2": np.log2, "expm1": np.expm1, "log1p": np.log1p,
    "cbrt": np.cbrt, "square": np.square, "reciprocal": np.reciprocal,
    "neg": lambda a: -a, "sq": lambda a: a * a, "pow3": lambda a: a ** 3,
    "pow-2": lambda a: a ** -2, "pow0": lambda a: a ** 0, "pow2.5": lambda a: a ** 2.5,
    "pow-1.5": lambda a: a ** -1.5, "addc": lambda a: a + 1.5, "rsubc": lambda a: 2.0 - a,
    "mulc": lambda a: 0.7 * a, "divc": lambda a: a / 4.0, "rdivc": lambda a: 3.0 / a,
    "2**a": lambda a: 2.0 ** a,
}
BINARY = {
    "+": lambda a, b: a + b, "-": lambda a, b: a - b, "*": lambda a, b: a * b,
    "/": lambda a, b: a / b, "arctan2": np.arctan2, "hypot": np.hypot,
    "**": lambda a, b: a ** b,
}

leaves = st.one_of(st.tuples(st.just("x"), st.integers(0, N_IN - 1)),
                   st.tuples(st.just("c"), st.sampled_from([0.5, -1.25, 2.0, 3.0])))


def _extend(children):
    return st.one_of(
        st.tuples(st.just("u"), st.sampled_from(sorted(UNARY)), children),
        st.tuples(st.just("b"), st.sampled_from(sorted(BINARY)), children, children))


trees = st.recursive(leaves, _extend, max_leaves=8)


def ev(tree, xs):
    """Evaluate an expression tree on floats, Taylor series or tracers."""
    kind = tree[0]
    if kind == "x":
        return xs[tree[1]]
    if kind == "c":
        return np.float64(tree[1])  # float semantics (nan, not complex) for constant subtrees
    if kind == "u":
        return UNARY[tree[1]](ev(tree[2], xs))
    return BINARY[tree[1]](ev(tree[2], xs), ev(tree[3], xs))


def as_series(y, order):
    if isinstance(y, Taylor):
        return y.coeffs
    c = np.zeros(order + 1)
    c[0] = float(y)
    return c


def eager(trees_, X):
    """Coefficients (K+1, n_out) by the eager class, or the TaylorDomainError."""
    xs = [Taylor(X[:, j]) for j in range(X.shape[1])]
    cols = []
    for t in trees_:
        y = ev(t, xs)
        c = as_series(y, X.shape[0] - 1)
        if not np.all(np.isfinite(c)):  # a NaN/inf float constant output
            raise TaylorDomainError("constant", "not finite")
        cols.append(c)
    return np.stack(cols, axis=1)


inputs = st.lists(st.tuples(st.floats(-2, 2), st.floats(-1.5, 1.5), st.floats(-0.5, 0.5)),
                  min_size=N_IN, max_size=N_IN)


def input_coeffs(rows, order=ORDER):
    X = np.zeros((order + 1, N_IN))
    for j, (x0, s, c) in enumerate(rows):
        X[:3, j] = (x0, s, c)
    return X


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ts=st.lists(trees, min_size=1, max_size=3), rows=inputs)
def test_tape_series_equals_eager_taylor(ts, rows):
    X = input_coeffs(rows)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            ref = eager(ts, X)
        except ERRORS:
            ref = None
        if ref is None:  # raised when tracing (a constant operand) or evaluating
            event("domain error")
            with pytest.raises(ERRORS):
                trace(lambda *xs: [ev(t, xs) for t in ts], N_IN).series(X)
            return
        tape = trace(lambda *xs: [ev(t, xs) for t in ts], N_IN)
        assert tape.n_out == len(ts)
        got = tape.series(X)
    assert got.shape == (ORDER + 1, len(ts))
    assert np.all(np.isfinite(got))
    event("bit-identical" if np.array_equal(got, ref) else "equal to rounding")
    for j in range(len(ts)):
        scale = max(np.max(np.abs(ref[:, j])), 1e-300)
        assert np.max(np.abs(got[:, j] - ref[:, j])) <= 1e-13 * scale
    # order 0 is the function on floats, to rounding: rtol 1e-12 (a series power
    # x ** y is exp(y log x), whose rounding is |y log x| eps, up to ~700 eps) and
    # atol 1e-12 (cancellations of values that differ by an ulp, e.g. cbrt)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        floats = [float(np.asarray(ev(t, [r[0] for r in rows]), dtype=float)) for t in ts]
    np.testing.assert_allclose(tape.values(X[0]), floats, rtol=1e-12, atol=1e-12)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ts=st.lists(trees, min_size=1, max_size=3), rows=inputs)
def test_jacobian_columns_are_order_one_series(ts, rows):
    """Column d of Tape.jacobian is the order-1 coefficient along e_d (bit for bit)."""
    x = np.array([r[0] for r in rows])
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            tape = trace(lambda *xs: [ev(t, xs) for t in ts], N_IN)
            r, J = tape.jacobian(x)
            cols = [tape.series(np.stack([x, e])) for e in np.eye(N_IN)]
        except ERRORS:
            return
    assert J.shape == (len(ts), N_IN) and r.shape == (len(ts),)
    for d, c in enumerate(cols):
        np.testing.assert_array_equal(r, c[0])
        np.testing.assert_array_equal(J[:, d], c[1])
    # and the eager class along e_0
    xs = [Taylor([x[j], 1.0 if j == 0 else 0.0]) for j in range(N_IN)]
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        col0 = [as_series(ev(t, xs), 1)[1] for t in ts]
    np.testing.assert_array_equal(J[:, 0], col0)


def F(x, y, z):
    """A map R^3 -> R^3 using every kind of operation; analytic on the box below."""
    return [
        np.sin(x) * np.exp(-y * y) + np.arctan2(z, x + 3.0) - np.sqrt(2.0 + y ** 2) / (1.0 + z * z),
        np.log(3.0 + x) ** 2.5 + np.tanh(y * z) - np.hypot(x, 1.0 + z * z) + np.arcsin(x / 3.0)
        + np.cbrt(y - 4.0),
        np.cosh(z) * np.arccos(y / 3.0) + 2.0 ** (x * y) + (x + 4.0) ** (y / 2.0)
        - np.log1p(z * z) + np.expm1(x / 2.0) + 5.0 / (x - 4.0) + np.abs(z - 5.0),
    ]


_F_TAPE = trace(F, 3)


@settings(max_examples=40, deadline=None)
@given(x=st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3))
def test_jacobian_against_central_differences(x):
    """Box [-1.5, 1.5]^3; h = 1e-6 max(1, |x_j|); tolerance 1e-6 (1 + max|J|)."""
    x = np.array(x)
    r, J = _F_TAPE.jacobian(x)
    np.testing.assert_allclose(r, F(*x), rtol=1e-14, atol=1e-14)
    Jfd = np.empty((3, 3))
    for j in range(3):
        h = 1e-6 * max(1.0, abs(x[j]))
        e = np.zeros(3)
        e[j] = h
        Jfd[:, j] = (np.array(F(*(x + e))) - np.array(F(*(x - e)))) / (2 * h)
    assert np.max(np.abs(J - Jfd)) <= 1e-6 * (1.0 + np.max(np.abs(J)))


def test_series_matches_eager_on_the_fixed_map_at_order_30():
    X = np.zeros((31, 3))
    X[:3] = [[0.3, -0.7, 1.1], [1.0, 0.5, -0.25], [0.2, 0.0, 0.1]]
    got = _F_TAPE.series(X)
    ref = np.stack([y.coeffs for y in F(*[Taylor(X[:, j]) for j in range(3)])], axis=1)
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13 * np.max(np.abs(ref)))


# --- memoisation -------------------------------------------------------------------

def _count(tape, op):
    return int(np.sum(tape.ops == op))


def test_same_subexpression_is_traced_once():
    t = trace(lambda x: np.sin(x) + np.sin(x), 1)
    assert t.n_nodes == 4  # input, sin, its cos partner, add
    t = trace(lambda x: np.cos(x) * np.sin(x) + np.sin(x), 1)
    assert _count(t, KN.SIN) == 1 and _count(t, KN.PARTNER) == 1
    t = trace(lambda x, y: x * y + x * y + np.exp(x * y), 2)
    assert _count(t, KN.MUL) == 1 and _count(t, KN.EXP) == 1 and _count(t, KN.ADD) == 2
    t = trace(lambda x, y: [np.arctan2(y, 2.0), np.arctan2(x, 2.0) + 2.0 * x], 2)
    assert _count(t, KN.CONST) == 1 and _count(t, KN.MULC) == 1
    t = trace(lambda x: [np.arcsin(x), np.arcsin(x), np.arccos(x)], 1)
    assert _count(t, KN.SQRT) == 1 and _count(t, KN.ASIN) == 1
    np.testing.assert_array_equal(t.out[:2], [t.out[0]] * 2)


def test_memoisation_keeps_distinct_operations_apart():
    t = trace(lambda x: [x + 1.0, x + 2.0, x * 1.5, np.sin(x), np.sinh(x), x ** 2.5, x ** 3.5], 1)
    assert len(set(t.out.tolist())) == 7
    c = t.series([[0.5], [1.0], [0.0]])
    np.testing.assert_allclose(c[0], [1.5, 2.5, 0.75, math.sin(0.5), math.sinh(0.5),
                                      0.5 ** 2.5, 0.5 ** 3.5], rtol=1e-15)


# --- tracer misuse -----------------------------------------------------------------------

@pytest.mark.parametrize("bad, match", [
    (lambda x: math.sin(x), "numpy functions"),
    (lambda x: float(x), "numpy functions"),
    (lambda x: x if x else -x, "truth value"),
    (lambda x: x if x > 0 else -x, "compared"),
    (lambda x: np.floor(x), "floor"),
    (lambda x: np.asarray(x, dtype=float), "numpy functions"),
])
def test_tracer_misuse_raises_typeerror_with_help(bad, match):
    with pytest.raises(TypeError, match=match):
        trace(bad, 1)


def test_outputs_that_are_constants():
    t = trace(lambda x, y: [x * y, 3.0, 0, np.float64(-2.5), np.sin(1.0)], 2)
    assert t.n_out == 5
    c = t.series([[2.0, 3.0], [1.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(c[:, 0], [6.0, 3.0, 0.0])
    np.testing.assert_array_equal(c[:, 1:4], [[3.0, 0.0, -2.5], [0, 0, 0], [0, 0, 0]])
    assert c[0, 4] == math.sin(1.0)
    r, J = t.jacobian([2.0, 3.0])
    np.testing.assert_array_equal(r[1:4], [3.0, 0.0, -2.5])
    np.testing.assert_array_equal(J[1:], 0.0)
    np.testing.assert_array_equal(J[0], [3.0, 2.0])
    only = trace(lambda x: 2.5, 1)
    np.testing.assert_array_equal(only.values([7.0]), [2.5])


def test_multiple_outputs_and_array_results():
    def f(x, y):
        return np.array([x, y]) * 2.0 + np.array([1.0, -1.0]) * np.sin(np.array([y, x]))

    t = trace(f, 2)
    assert t.n_out == 2
    X = np.array([[0.4, -0.3], [1.0, 0.5], [0.0, 0.25], [0.0, 0.0]])
    got = t.series(X)
    xs = [Taylor(X[:, 0]), Taylor(X[:, 1])]
    ref = np.stack([e.coeffs for e in f(*xs)], axis=1)
    np.testing.assert_allclose(got, ref, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(t.values(X[0]), f(0.4, -0.3), rtol=1e-15)


def test_bad_outputs_and_inputs():
    other = []
    trace(lambda x: other.append(x) or x, 1)
    with pytest.raises(ValueError, match="another trace"):
        trace(lambda x: other[0], 1)
    with pytest.raises(ValueError, match="two different traces"):
        trace(lambda x: x + other[0], 1)
    with pytest.raises(TypeError, match="output 1"):
        trace(lambda x: [x, "x"], 1)
    t = trace(lambda x, y: x * y, 2)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        t.values([1.0])
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        t.jacobian([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="finite"):
        t.values([1.0, np.nan])
    with pytest.raises(ValueError, match=r"\(K\+1, 2\)"):
        t.series(np.zeros((3, 3)))


# --- domain errors through the tape ----------------------------------------------------------

TAPE_DOMAIN = [
    (np.sqrt, 0.0, "sqrt"), (np.log, -1.0, "log"), (lambda x: 1.0 / x, 0.0, "divide"),
    (np.arcsin, 1.0, "arcsin"), (np.arccos, -1.0, "arccos"), (np.tan, np.pi / 2, "tan"),
    (lambda x: np.arctan2(x, 0.0), 0.0, "arctan2"), (np.abs, 0.0, "abs"),
    (lambda x: x ** 2.5, 0.0, "power"), (np.cbrt, 0.0, "cbrt"),
    (lambda x: np.hypot(x, 0.0), 0.0, "hypot"), (np.log1p, -1.0, "log1p"),
    (np.log10, 0.0, "log10"), (lambda x: x ** x, 0.0, "power"), (np.exp, 800.0, "exp"),
]


@pytest.mark.parametrize("f, x0, op", TAPE_DOMAIN)
def test_tape_domain_errors_name_the_operation_like_the_eager_class(f, x0, op):
    t = trace(f, 1)
    with pytest.raises(TaylorDomainError) as info:
        t.series([[x0], [1.0], [0.0]])
    assert info.value.operation == op and str(info.value).startswith(op + ":")
    with pytest.raises(TaylorDomainError) as eager_info:
        f(Taylor.variable(x0, 2))
    assert eager_info.value.operation == op


def test_tape_order_zero_is_float_like():
    t = trace(lambda x: [np.sqrt(x), np.abs(x), x ** 2.5, np.cbrt(x), np.arcsin(x + 1.0)], 1)
    np.testing.assert_allclose(t.values([0.0]), [0.0, 0.0, 0.0, 0.0, math.pi / 2])
    with pytest.raises(TaylorDomainError, match="sqrt"):
        t.jacobian([0.0])


def test_tape_series_overflow_raises_instead_of_nan():
    t = trace(lambda x: x * x * x * x, 1)
    with pytest.raises(TaylorDomainError, match="overflow"):
        t.series([[1e100], [1.0], [0.0]])
    t = trace(lambda x: np.exp(x * 1e20), 1)
    with pytest.raises(TaylorDomainError, match="overflow"):
        t.series(np.eye(31, 1) * 0 + np.r_[[[7.0]], np.ones((30, 1))])
