"""Taylor arithmetic (continuation.Taylor) against independent references.

Every rule is checked to order ``K = 30`` on inputs that are polynomials in
``t`` (``x(t) = x0 + s t + c t^2``), against ``mpmath.taylor`` of the composed
function of ``t`` at ``t = 0`` with ``mp.dps = 50`` (mpmath differentiates
numerically at high precision: an independent computation).

Tolerance
---------
Coefficients of ``f(x(t))`` grow like ``r^-k`` where ``r`` is the distance from
``t = 0`` to the nearest (complex) singularity of ``f(x(t))``. We compare
``c_k rho^k`` with ``rho`` inside the disc of convergence:

    max_k |c_k - ref_k| rho^k  <=  TOL * max_k |ref_k| rho^k,   TOL = 1e-12,

    rho = min(0.9 r, Cauchy-Hadamard estimate from ref_{K-4..K}),

so that every order 0..30 carries weight (for entire functions the estimate
from the coefficients keeps c_30 visible). The singularities of each
composition are computed exactly (roots of polynomials in ``t``), see
:func:`radius`. The domains of each rule are stated in the tables ``UNARY`` /
``BINARY`` / ``FLOAT_MIXED`` below. Measured errors are ~1e-16 to 1e-15.
"""

from __future__ import annotations

import math
import pickle

import mpmath as mp
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st


def floats(lo, hi):
    """Normal floats (or 0) in [lo, hi]: subnormal coefficients only make the
    singularity radius of the reference meaningless."""
    return st.floats(lo, hi, allow_subnormal=False)

from flexkin.continuation import Taylor, TaylorDomainError
from flexkin.errors import NumericalError

K = 30
TOL = 1e-12
MP_DPS = 50

# mpmath at order 30 costs ~0.1 s per reference: keep the examples few per rule
REF = settings(max_examples=4, deadline=None, derandomize=True,
               suppress_health_check=[HealthCheck.too_slow])
FAST = settings(max_examples=25, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])


# --- references and tolerance ----------------------------------------------------

def mp_taylor(g, rho=1.0):
    """``ref_k rho^k``, k = 0..K, for ``g(t)`` at ``t = 0``: mpmath (dps = 50) on
    ``tau -> g(rho tau)``, so that every returned number has full accuracy
    (mpmath's accuracy is absolute, relative to the size of ``g``)."""
    with mp.workdps(MP_DPS):
        r = mp.mpf(float(rho))
        return np.array([float(c) for c in mp.taylor(lambda tau: g(r * tau), 0, K)])


def poly(c):
    """The input series ``c[0] + c[1] t + c[2] t^2`` truncated at order K."""
    a = np.zeros(K + 1)
    a[: len(c)] = c
    return Taylor(a)


def mp_poly(c):
    c = [mp.mpf(float(v)) for v in c]
    return lambda t: c[0] + c[1] * t + c[2] * t * t


def roots_in_t(coeffs_t):
    """Roots of the polynomial ``sum_j coeffs_t[j] t^j`` (complex ok)."""
    c = np.asarray(coeffs_t, dtype=complex)
    # leading coefficients negligible next to the others only push roots to infinity
    big = np.max(np.abs(c)) if c.size else 0.0
    while c.size and abs(c[-1]) <= 1e-14 * big:
        c = c[:-1]
    if c.size <= 1:
        return np.array([])
    return np.roots(c[::-1])


def radius(*polys_in_t):
    """Distance from t = 0 to the nearest root of any of the given polynomials."""
    r = [np.abs(roots_in_t(p)) for p in polys_in_t]
    r = np.concatenate(r) if r else np.array([])
    return float(r.min()) if r.size else math.inf


def shifted(c, z):
    """Coefficients (in t) of ``x(t) - z``."""
    c = np.array(c, dtype=complex)
    c[0] -= z
    return c


def pmul(a, b):
    return np.polynomial.polynomial.polymul(np.asarray(a, complex), np.asarray(b, complex))


def padd(a, b):
    return np.polynomial.polynomial.polyadd(np.asarray(a, complex), np.asarray(b, complex))


def coefficient_radius(c):
    """Cauchy-Hadamard estimate of the radius from the last coefficients of ``c``.

    For an entire function (coefficients decaying like 1/k!) this is what keeps
    the high orders visible: with rho = 1 the order-30 coefficient would weigh
    1e-32 of the constant term. Coefficients below 1e-30 of the largest (exact
    zeros of a polynomial) are ignored.
    """
    a = np.abs(np.asarray(c, dtype=float))
    m = a.max()
    nz = [k for k in range(1, K + 1) if a[k] > 1e-30 * m]
    if not nz:
        return math.inf
    return min((m / a[k]) ** (1.0 / k) for k in nz[-5:])


def weights(r, *parts):
    """The radii at which coefficients are compared: ``rho_small = min(1, 0.9 r)``
    (low orders) and ``rho_big = min(0.9 r, coefficient radius)`` (high orders),
    both inside the disc of convergence (``r`` = distance to the nearest
    singularity)."""
    big = min([0.9 * r] + [coefficient_radius(p) for p in parts])
    small = min(1.0, 0.9 * r)
    if not math.isfinite(big):
        big = small
    return small, big


def scaled_errors(got, g, r):
    """Normwise scaled errors of ``got`` against mpmath at both radii.

    ``max_k |got_k - ref_k| rho^k / max_k |ref_k| rho^k`` for rho in
    :func:`weights`; the reference is computed once, at the larger radius.
    """
    got = np.asarray(got, dtype=float)
    small, big = weights(r, got)
    top = max(small, big)
    d = mp_taylor(g, top)
    k = np.arange(K + 1)
    out = []
    for rho in sorted({small, big}):
        ref = d * (rho / top) ** k
        scale = max(np.max(np.abs(ref)), 1e-300)  # ref = 0: absolute error
        out.append((float(np.max(np.abs(got * rho ** k - ref)) / scale), rho))
    return out


def assert_matches(got, g, r, tol=TOL):
    """``got`` (K+1 coefficients) against mpmath's coefficients of ``g`` at 0."""
    assert np.all(np.isfinite(got))
    for err, rho in scaled_errors(got, g, r):
        assert err <= tol, f"scaled error {err:.3e} > {tol:.1e} (rho = {rho:.3g})"


# --- the unary rules ----------------------------------------------------------------
# name: (Taylor function, mpmath function of an mpf, x0 strategy, singular points z
#        of f as a function of x0 (the composition is singular where x(t) = z))

def _mp_cbrt(x):
    return mp.cbrt(x) if x >= 0 else -mp.cbrt(-x)


def away_from_zero(lo, hi, gap=0.05):
    return st.one_of(floats(lo, -gap), floats(gap, hi))


def _tan_x0():
    return floats(-4.5, 4.5).filter(
        lambda x: min(abs(x - (math.pi / 2 + k * math.pi)) for k in range(-3, 3)) > 0.1)


_TAN_POLES = [math.pi / 2 + k * math.pi for k in range(-4, 4)]
_TANH_POLES = [1j * (math.pi / 2 + k * math.pi) for k in range(-4, 4)]

UNARY = {
    # domain: x0 in [0.05, 10]; singular at 0
    "sqrt": (np.sqrt, mp.sqrt, floats(0.05, 10), [0]),
    # entire, x0 in [-5, 5]
    "exp": (np.exp, mp.exp, floats(-5, 5), []),
    "log": (np.log, mp.log, floats(0.05, 10), [0]),
    "log10": (np.log10, mp.log10, floats(0.05, 10), [0]),
    "log2": (np.log2, lambda x: mp.log(x, 2), floats(0.05, 10), [0]),
    # small x0 included: the constant term must be as accurate as np.expm1/np.log1p
    "expm1": (np.expm1, mp.expm1, st.one_of(floats(-5, 5), floats(-1e-8, 1e-8)), []),
    "log1p": (np.log1p, mp.log1p, st.one_of(floats(-0.95, 10), floats(-1e-8, 1e-8)), [-1]),
    "sin": (np.sin, mp.sin, floats(-7, 7), []),
    "cos": (np.cos, mp.cos, floats(-7, 7), []),
    # x0 in [-4.5, 4.5] at least 0.1 from a pole (several branches)
    "tan": (np.tan, mp.tan, _tan_x0(), _TAN_POLES),
    "sinh": (np.sinh, mp.sinh, floats(-5, 5), []),
    "cosh": (np.cosh, mp.cosh, floats(-5, 5), []),
    # tanh: poles at i (pi/2 + k pi)
    "tanh": (np.tanh, mp.tanh, floats(-5, 5), _TANH_POLES),
    # x0 in [-0.95, 0.95]; branch points +-1
    "arcsin": (np.arcsin, mp.asin, floats(-0.95, 0.95), [-1, 1]),
    "arccos": (np.arccos, mp.acos, floats(-0.95, 0.95), [-1, 1]),
    # x0 in [-5, 5]; branch points +-i
    "arctan": (np.arctan, mp.atan, floats(-5, 5), [1j, -1j]),
    # x0 in [-5, -0.05] U [0.05, 5]; abs(x(t)) = sign(x0) x(t) near t = 0
    "abs": (np.abs, mp.fabs, away_from_zero(-5, 5), []),
    # real cube root, both signs: x0 in [-10, -0.05] U [0.05, 10]
    "cbrt": (np.cbrt, _mp_cbrt, away_from_zero(-10, 10), [0]),
    "square": (np.square, lambda x: x * x, floats(-5, 5), []),
    "reciprocal": (np.reciprocal, lambda x: 1 / x, away_from_zero(-5, 5), [0]),
    "negative": (np.negative, lambda x: -x, floats(-5, 5), []),
}

input_shape = st.tuples(floats(0.5, 1.5) | floats(-1.5, -0.5), floats(-0.5, 0.5))


def check_unary(name, x0, s, c2):
    f, fm, _, sing = UNARY[name]
    c = [x0, s, c2]
    got = f(poly(c))
    assert isinstance(got, Taylor) and got.order == K
    xm = mp_poly(c)
    r = radius(*[shifted(c, z) for z in sing])
    assert_matches(got.coeffs, lambda t: fm(xm(t)), r)


@pytest.mark.parametrize("name", sorted(UNARY))
@REF
@given(data=st.data())
def test_unary_rule_matches_mpmath(name, data):
    """Each unary rule on its stated domain (see ``UNARY``) to order 30."""
    x0 = data.draw(UNARY[name][2], label="x0")
    s, c2 = data.draw(input_shape, label="(s, c2)")
    check_unary(name, x0, s, c2)


@pytest.mark.parametrize("name, x0", [
    ("sqrt", 1e-3), ("log", 1e-3), ("log", 1e3), ("arcsin", 0.999), ("arccos", -0.999),
    ("tan", 1.5), ("tan", -1.6), ("tanh", 20.0), ("exp", -30.0), ("expm1", 1e-12),
    ("log1p", -1e-12), ("log1p", -0.999), ("cbrt", -1e-3), ("arctan", 50.0),
])
def test_unary_rule_near_edges(name, x0):
    """Near a singularity the scaled comparison still holds (rho = r / 2)."""
    check_unary(name, x0, 1.0, 0.0)


def test_constant_terms_are_correctly_rounded_where_numpy_is():
    """expm1/log1p/cbrt at tiny or negative x0: constant term as np.expm1, ..."""
    for x0 in [1e-10, -3e-9, 1e-300, 0.3]:
        x = Taylor.variable(x0, 3)
        assert np.expm1(x).coeffs[0] == pytest.approx(np.expm1(x0), rel=4e-16, abs=0)
        assert np.log1p(x).coeffs[0] == pytest.approx(np.log1p(x0), rel=4e-16, abs=0)
    for x0 in [-27.0, -1e-6, 8.0, 2.0, -1e200]:
        c0 = np.cbrt(Taylor.variable(x0, 3)).coeffs[0]
        assert c0 == pytest.approx(np.cbrt(x0), rel=4e-16, abs=0)


@pytest.mark.parametrize("x0", [5.0, 10.0, 20.0, -30.0, 300.0])
def test_tanh_derivatives_do_not_cancel_at_large_x(x0):
    """d tanh = sech^2, not 1 - tanh^2 (which is exactly 0 in floats from |x| ~ 19)."""
    c = np.tanh(Taylor.variable(x0, 3)).coeffs
    with mp.workdps(30):
        s2 = float(mp.sech(x0) ** 2)
        c3 = float(mp.sech(x0) ** 2 * (2 * mp.tanh(x0) ** 2 - mp.sech(x0) ** 2) / 3)
    assert c[1] == pytest.approx(s2, rel=1e-14, abs=0)
    assert c[3] == pytest.approx(c3, rel=1e-13, abs=0)


# --- powers -------------------------------------------------------------------------

@REF
@given(n=st.integers(-12, 12), x0=away_from_zero(-5, 5), shape=input_shape)
@example(n=0, x0=-2.0, shape=(1.0, 0.3))
@example(n=1, x0=0.7, shape=(1.0, 0.3))
@example(n=-1, x0=-0.7, shape=(1.0, 0.3))
@example(n=12, x0=-3.0, shape=(-1.0, 0.5))
def test_integer_power(n, x0, shape):
    """``x ** n`` for n in [-12, 12] (any sign of x0; |x0| >= 0.05 for n < 0)."""
    c = [x0, *shape]
    got = poly(c) ** n
    xm = mp_poly(c)
    r = radius(shifted(c, 0)) if n < 0 else math.inf
    assert_matches(got.coeffs, lambda t: xm(t) ** n, r)
    if n == 0:
        np.testing.assert_array_equal(got.coeffs, np.eye(K + 1)[0])


def test_integer_power_beyond_64_keeps_negative_bases():
    """Large integer exponents are still integer powers (base may be negative)."""
    c = [-1.01, 0.02, 0.0]
    got = poly(c) ** 101
    xm = mp_poly(c)
    assert_matches(got.coeffs, lambda t: xm(t) ** 101, math.inf)


@REF
@given(p=floats(-3.5, 3.5).filter(lambda p: not float(p).is_integer()),
       x0=floats(0.05, 10), shape=input_shape)
@example(p=0.5, x0=2.0, shape=(1.0, 0.0))
@example(p=-0.5, x0=2.0, shape=(1.0, 0.0))
@example(p=1 / 3, x0=0.2, shape=(1.0, 0.2))
def test_real_power(p, x0, shape):
    """``x ** p`` for real p in [-3.5, 3.5], x0 in [0.05, 10]; branch point at 0."""
    c = [x0, *shape]
    got = poly(c) ** p
    xm = mp_poly(c)
    pm = mp.mpf(p)
    assert_matches(got.coeffs, lambda t: xm(t) ** pm, radius(shifted(c, 0)))


# --- binary rules -------------------------------------------------------------------

def _two_inputs(draw_x0, draw_y0):
    return st.tuples(draw_x0, floats(-1.5, 1.5), floats(-0.5, 0.5),
                     draw_y0, floats(-1.5, 1.5), floats(-0.5, 0.5))


def _arctan2_inputs():
    """A point (x0, y0) = R (cos th, sin th) in each quadrant, |th| <= 3."""
    return st.tuples(st.integers(0, 3), floats(0.05, 0.95), floats(0.2, 5)).map(
        lambda q: (q[2] * math.cos(-math.pi + (q[0] + q[1]) * math.pi / 2),
                   q[2] * math.sin(-math.pi + (q[0] + q[1]) * math.pi / 2))).filter(
        lambda p: abs(math.atan2(p[1], p[0])) <= 3.0)


def _sumsq(cx, cy):
    return padd(pmul(cx, cx), pmul(cy, cy))


BINARY = {
    # name: (Taylor op, mpmath op, singular polynomials in t of (cx, cy))
    "add": (lambda x, y: x + y, lambda x, y: x + y, lambda cx, cy: []),
    "sub": (lambda x, y: x - y, lambda x, y: x - y, lambda cx, cy: []),
    "mul": (lambda x, y: x * y, lambda x, y: x * y, lambda cx, cy: []),
    "div": (lambda x, y: y / x, lambda x, y: y / x, lambda cx, cy: [cx]),
    "arctan2": (lambda x, y: np.arctan2(y, x), lambda x, y: mp.atan2(y, x),
                lambda cx, cy: [_sumsq(cx, cy)]),
    "hypot": (np.hypot, mp.hypot, lambda cx, cy: [_sumsq(cx, cy)]),
    # x0 > 0: x ** y = exp(y log x)
    "pow": (lambda x, y: x ** y, lambda x, y: x ** y, lambda cx, cy: [cx]),
}


def check_binary(name, v):
    f, fm, sing = BINARY[name]
    cx, cy = list(v[:3]), list(v[3:])
    got = f(poly(cx), poly(cy))
    xm, ym = mp_poly(cx), mp_poly(cy)
    assert_matches(got.coeffs, lambda t: fm(xm(t), ym(t)), radius(*sing(cx, cy)))


@pytest.mark.parametrize("name", ["add", "sub", "mul", "div", "hypot"])
@REF
@given(v=_two_inputs(away_from_zero(-5, 5, 0.1), floats(-5, 5)))
def test_binary_rule(name, v):
    """Series op series; x0 in [-5, -0.1] U [0.1, 5] (the divisor), y0 in [-5, 5]."""
    check_binary(name, v)


@REF
@given(p=_arctan2_inputs(), rest=st.tuples(floats(-1.5, 1.5), floats(-0.5, 0.5),
                                           floats(-1.5, 1.5), floats(-0.5, 0.5)))
@example(p=(-1.0, 0.5), rest=(1.0, 0.1, -1.0, 0.2))
@example(p=(-1.0, -0.5), rest=(1.0, 0.1, -1.0, 0.2))
@example(p=(1.0, -0.5), rest=(1.0, 0.1, -1.0, 0.2))
@example(p=(1.0, 0.5), rest=(1.0, 0.1, -1.0, 0.2))
@example(p=(0.0, 2.0), rest=(1.0, 0.0, 0.0, 0.0))
def test_arctan2_all_quadrants(p, rest):
    """arctan2(y, x) for (x0, y0) in all four quadrants, |angle| <= 3 (off the cut)."""
    x0, y0 = p
    check_binary("arctan2", (x0, rest[0], rest[1], y0, rest[2], rest[3]))


@REF
@given(v=_two_inputs(floats(0.1, 5), floats(-3, 3)))
def test_series_power_series(v):
    """``x ** y`` with x0 in [0.1, 5]: exp(y log x)."""
    check_binary("pow", v)


FLOAT_MIXED = {
    # name: (Taylor op, mpmath op, singular points z of x(t)); x0 in [-5,-0.1] U [0.1, 5]
    "series/float": (lambda x: x / 3.7, lambda x: x / mp.mpf(3.7), []),
    "float/series": (lambda x: 3.7 / x, lambda x: mp.mpf(3.7) / x, [0]),
    "float-series": (lambda x: 3.7 - x, lambda x: mp.mpf(3.7) - x, []),
    "series+float": (lambda x: x + 3.7, lambda x: x + mp.mpf(3.7), []),
    "float*series": (lambda x: 3.7 * x, lambda x: mp.mpf(3.7) * x, []),
    "float**series": (lambda x: 2.0 ** x, lambda x: mp.mpf(2) ** x, []),
    "arctan2(series, float)": (lambda x: np.arctan2(x, -1.5),
                               lambda x: mp.atan2(x, mp.mpf(-1.5)), [1.5j, -1.5j]),
    "arctan2(float, series)": (lambda x: np.arctan2(-1.5, x),
                               lambda x: mp.atan2(mp.mpf(-1.5), x), [1.5j, -1.5j]),
    "hypot(series, float)": (lambda x: np.hypot(x, 0.8), lambda x: mp.hypot(x, mp.mpf(0.8)),
                             [0.8j, -0.8j]),
    "hypot(float, series)": (lambda x: np.hypot(0.8, x), lambda x: mp.hypot(mp.mpf(0.8), x),
                             [0.8j, -0.8j]),
}


@pytest.mark.parametrize("name", sorted(FLOAT_MIXED))
@settings(max_examples=2, deadline=None, derandomize=True)
@given(x0=away_from_zero(-5, 5, 0.1), shape=input_shape)
def test_series_and_float(name, x0, shape):
    """Mixed series/float operations, x0 in [-5, -0.1] U [0.1, 5]."""
    f, fm, sing = FLOAT_MIXED[name]
    c = [x0, *shape]
    got = f(poly(c))
    assert isinstance(got, Taylor)
    xm = mp_poly(c)
    assert_matches(got.coeffs, lambda t: fm(xm(t)), radius(*[shifted(c, z) for z in sing]))


# --- identities at every order ---------------------------------------------------------

def assert_identity(lhs, rhs, r, *parts, tol=1e-12):
    """``lhs == rhs`` coefficientwise at both radii of :func:`weights`.

    The scale is the largest weighted coefficient of ``rhs`` and of the
    intermediate series ``parts`` (a cancellation cannot hide an error).
    """
    lhs = lhs.coeffs if isinstance(lhs, Taylor) else np.asarray(lhs)
    rhs = rhs.coeffs if isinstance(rhs, Taylor) else np.asarray(rhs)
    parts = [p.coeffs if isinstance(p, Taylor) else np.asarray(p) for p in parts]
    assert np.all(np.isfinite(lhs))
    for rho in set(weights(r, rhs, *parts)):
        # rho^k, divided by rho^K when rho > 1 (the ratio below is unchanged, nothing overflows)
        k = np.arange(K + 1)
        w = rho ** k if rho <= 1 else (1.0 / rho) ** (K - k)
        scale = max([1e-300] + [np.max(np.abs(p) * w) for p in [rhs, *parts]])
        err = np.max(np.abs(lhs - rhs) * w) / scale
        assert err <= tol, f"identity violated: scaled error {err:.3e} (rho = {rho:.3g})"


ONE = np.eye(K + 1)[0]


@FAST
@given(x0=floats(-10, 10), shape=input_shape)
def test_sin2_plus_cos2(x0, shape):
    x = poly([x0, *shape])
    s, c = np.sin(x), np.cos(x)
    assert_identity(s ** 2 + c ** 2, ONE, math.inf, s, c, s ** 2, c ** 2)


@FAST
@given(x0=floats(-5, 5), shape=input_shape)
def test_cosh2_minus_sinh2(x0, shape):
    x = poly([x0, *shape])
    # a cancellation of two terms of size cosh(x0)^2: the scale includes them
    c, s = np.cosh(x), np.sinh(x)
    assert_identity(c * c - s * s, ONE, math.inf, c * c, s * s)


@FAST
@given(x0=floats(0.05, 10), shape=input_shape)
def test_exp_log_and_sqrt_square(x0, shape):
    c = [x0, *shape]
    x = poly(c)
    r = radius(shifted(c, 0))
    lg, sq = np.log(x), np.sqrt(x)
    assert_identity(np.exp(lg), x, r, lg)
    assert_identity(sq ** 2, x, r, sq)
    assert_identity(sq * np.sqrt(x), x, r, sq)


@FAST
@given(x0=floats(-5, 5), shape=input_shape)
@example(x0=-5.0, shape=(0.5, 0.08203125))  # found once: error 1.7e-12 from the conditioning
def test_log_exp(x0, shape):
    x = poly([x0, *shape])
    e, em = np.exp(x), np.expm1(x)
    assert_identity(np.log(e), x, math.inf, e)
    # log1p at em0 = expm1(x0) amplifies relative errors by 1/(1 + em0) = exp(-x0)
    assert_identity(np.log1p(em), x, math.inf, em, tol=1e-12 * max(1.0, math.exp(-x0)))


@FAST
@given(x0=_tan_x0(), shape=input_shape)
def test_tan_is_sin_over_cos(x0, shape):
    c = [x0, *shape]
    x = poly(c)
    r = radius(*[shifted(c, z) for z in _TAN_POLES])
    assert_identity(np.tan(x), np.sin(x) / np.cos(x), r, np.sin(x), np.cos(x))


@FAST
@given(x0=floats(-1.4, 1.4), shape=input_shape)
def test_arcsin_of_sin(x0, shape):
    """arcsin(sin x) = x on (-pi/2, pi/2): singular where x(t) = +-pi/2."""
    c = [x0, *shape]
    x = poly(c)
    r = radius(shifted(c, math.pi / 2), shifted(c, -math.pi / 2))
    assert_identity(np.arcsin(np.sin(x)), x, r, np.sin(x))


@FAST
@given(x0=away_from_zero(-3.0, 3.0), shape=input_shape)
def test_arccos_of_cos(x0, shape):
    """arccos(cos x) = |x| on (-pi, pi) minus 0: singular where x(t) = 0, +-pi."""
    c = [x0, *shape]
    x = poly(c)
    r = radius(*[shifted(c, z) for z in (0.0, math.pi, -math.pi)])
    assert_identity(np.arccos(np.cos(x)), np.abs(x), r, np.cos(x))


@FAST
@given(x0=floats(-3.0, 3.0), shape=input_shape)
def test_arctan2_of_sin_cos(x0, shape):
    """arctan2(sin x, cos x) = x for x0 in [-3, 3] (entire: sin^2 + cos^2 = 1)."""
    x = poly([x0, *shape])
    assert_identity(np.arctan2(np.sin(x), np.cos(x)), x, math.inf, np.sin(x), np.cos(x))


@FAST
@given(v=_two_inputs(floats(-5, 5), away_from_zero(-5, 5, 0.1)))
@example(v=(0.0, 0.0, 0.0, -1.0, 0.0, 4.1279328898892676e-29))  # rho = 1.6e14: weights overflowed
@example(v=(1.0, 2.8359006392363975e-27, 0.0, -1.0, 0.0, 0.0))
def test_product_over_factor(v):
    """(x * y) / y = x, y0 in [-5, -0.1] U [0.1, 5]."""
    cx, cy = list(v[:3]), list(v[3:])
    x, y = poly(cx), poly(cy)
    assert_identity((x * y) / y, x, radius(cy), x * y, y)


# --- numpy interoperability -----------------------------------------------------------------

def test_numpy_ufuncs_dispatch_to_the_rules():
    t = Taylor.variable(0.3, 8)
    y = Taylor.variable(-0.4, 8, slope=0.5)
    assert np.sin(t) == t.sin()
    assert np.arctan2(y, t) == y.arctan2(t)
    assert np.arctan2(y, 2.0) == y.arctan2(Taylor.constant(2.0, 8))
    assert np.arctan2(2.0, t) == Taylor.constant(2.0, 8).arctan2(t)
    assert np.hypot(3.0, t) == t.hypot(3.0)
    for ufunc in (np.sqrt, np.exp, np.log, np.cos, np.tan, np.tanh, np.arctan, np.cbrt):
        r = ufunc(t + 1.0)
        assert isinstance(r, Taylor)
        assert r.coeffs[0] == pytest.approx(ufunc(1.3), rel=1e-15, abs=0)


def test_numpy_scalars_and_powers():
    t = Taylor.variable(0.3, 6)
    for two in (2, 2.0, np.float64(2), np.int64(2), np.float32(2)):
        for r in (two * t, t * two):
            assert isinstance(r, Taylor)
            np.testing.assert_array_equal(r.coeffs, 2 * t.coeffs)
        assert isinstance(two + t, Taylor) and (two + t).coeffs[0] == 2.3
        assert isinstance(two - t, Taylor) and (two - t).coeffs[1] == -1.0
        assert isinstance(two / t, Taylor)
    # 2 ** t = 2^0.3 ln(2)^k / k!
    exact = 2 ** 0.3 * np.array([math.log(2) ** k / math.factorial(k) for k in range(7)])
    for r in (2.0 ** t, np.float64(2) ** t, np.power(2.0, t)):
        assert isinstance(r, Taylor)
        np.testing.assert_allclose(r.coeffs, exact, rtol=1e-14)


def test_object_arrays():
    t = Taylor.variable(0.3, 5)
    a = np.array([t, t])
    assert a.dtype == object and a.shape == (2,)
    for r in (a * 2, 2 * a, np.array([2.0, 2.0]) * t, t * np.array([2.0, 2.0])):
        assert r.dtype == object and r.shape == (2,)
        for e in r:
            assert isinstance(e, Taylor)
            np.testing.assert_array_equal(e.coeffs, 2 * t.coeffs)
    s = np.sin(a)
    assert s.shape == (2,) and all(e == t.sin() for e in s)
    m = np.arctan2(np.array([1.0, -1.0]), t)
    assert m[1] == Taylor.constant(-1.0, 5).arctan2(t)
    np.testing.assert_allclose((np.array([[1.0, 2.0], [3.0, 4.0]]) @ a)[1].coeffs,
                               7 * t.coeffs, rtol=1e-15)
    with pytest.raises(TypeError, match="numpy functions"):
        np.array([t, t], dtype=float)


def _written_once(x):
    return (np.sin(x) ** 2 + np.exp(-x) / (1 + x ** 2) + np.arctan2(x, 2.0) + np.sqrt(x + 3)
            - np.log1p(x * x) + np.hypot(x, 1.5) * np.tanh(x) + 2.0 ** x + np.cbrt(x - 4)
            + np.abs(x - 7) + x ** 2.5 + np.arccos(x / 4) - np.cosh(x) / 3)


@FAST
@given(x0=floats(0.1, 3.5))
def test_function_written_once_runs_on_floats_and_series(x0):
    """The same function on a float and on a series: equal constant terms."""
    f0 = _written_once(x0)
    s = _written_once(Taylor.variable(x0, 12))
    assert isinstance(s, Taylor) and s.order == 12
    assert s.coeffs[0] == pytest.approx(f0, rel=1e-14, abs=1e-14)
    # first derivative against central differences (h = 1e-5: error ~ 1e-9)
    h = 1e-5
    fd = (_written_once(x0 + h) - _written_once(x0 - h)) / (2 * h)
    assert s.coeffs[1] == pytest.approx(fd, rel=1e-7, abs=1e-7)


def test_conversion_and_unsupported_ufuncs_fail_helpfully():
    t = Taylor.variable(0.3, 3)
    with pytest.raises(TypeError, match="numpy functions"):
        float(t)
    with pytest.raises(TypeError, match="numpy functions"):
        math.sin(t)
    with pytest.raises(TypeError, match="truth value"):
        bool(t)
    with pytest.raises(TypeError, match="compared"):
        t < 1.0  # noqa: B015
    with pytest.raises(TypeError, match="floor"):
        np.floor(t)
    with pytest.raises(TaylorDomainError, match="finite"):
        t ** float("nan")
    with pytest.raises(ZeroDivisionError):
        t / 0.0


def test_taylor_class_basics():
    c = np.array([1.0, -2.0, 0.5, 3.0])
    t = Taylor(c)
    assert t.order == 3 and len(t) == 4 and t[1] == -2.0
    assert t(0.5) == pytest.approx(1 - 1 + 0.125 + 0.375)
    np.testing.assert_allclose(t(np.array([0.0, 1.0])), [1.0, 2.5])
    assert t.derivative(3) == 18.0
    assert t.truncate(1) == Taylor([1.0, -2.0])
    with pytest.raises(ValueError, match="finite"):
        Taylor([1.0, np.nan])
    with pytest.raises(ValueError, match="empty"):
        Taylor([])
    with pytest.raises(ValueError, match="order"):
        Taylor.variable(0.0, -1)
    with pytest.raises(ValueError, match="order"):
        Taylor.variable(0.0, 2.5)
    # mixed orders: the result is truncated at the lower order
    assert (Taylor.variable(1.0, 5) * Taylor.variable(2.0, 2)).order == 2


# --- domain errors ----------------------------------------------------------------------------

def _var(x0, order=3):
    return Taylor.variable(x0, order)


DOMAIN_CASES = [
    # (label, callable, the operation named in the error)
    ("sqrt at 0", lambda: np.sqrt(_var(0.0)), "sqrt"),
    ("sqrt of negative", lambda: np.sqrt(Taylor([-1.0])), "sqrt"),
    ("log at 0", lambda: np.log(_var(0.0)), "log"),
    ("log at 0, order 0", lambda: np.log(Taylor([0.0])), "log"),
    ("log of negative", lambda: np.log(_var(-2.0)), "log"),
    ("log10 of negative", lambda: np.log10(_var(-2.0)), "log10"),
    ("log2 at 0", lambda: np.log2(_var(0.0)), "log2"),
    ("log1p at -1", lambda: np.log1p(_var(-1.0)), "log1p"),
    ("series / series(0)", lambda: _var(1.0) / _var(0.0), "divide"),
    ("float / series(0)", lambda: 2.0 / _var(0.0), "divide"),
    ("series(0) ** -2", lambda: _var(0.0) ** -2, "divide"),
    ("arcsin at 1", lambda: np.arcsin(_var(1.0)), "arcsin"),
    ("arcsin at -1", lambda: np.arcsin(_var(-1.0)), "arcsin"),
    ("arcsin at 1.5, order 0", lambda: np.arcsin(Taylor([1.5])), "arcsin"),
    ("arccos at 1", lambda: np.arccos(_var(1.0)), "arccos"),
    ("tan at pi/2", lambda: np.tan(_var(np.pi / 2)), "tan"),
    ("tan at -pi/2", lambda: np.tan(_var(-np.pi / 2)), "tan"),
    ("tan at 3pi/2, order 0", lambda: np.tan(Taylor([3 * np.pi / 2])), "tan"),
    ("arctan2(0, 0)", lambda: np.arctan2(_var(0.0), _var(0.0)), "arctan2"),
    ("arctan2(0, 0.0)", lambda: np.arctan2(_var(0.0), 0.0), "arctan2"),
    ("abs at 0", lambda: np.abs(_var(0.0)), "abs"),
    ("real power of 0", lambda: _var(0.0) ** 2.5, "power"),
    ("real power of negative", lambda: _var(-1.0) ** 2.5, "power"),
    ("negative real power of 0, order 0", lambda: Taylor([0.0]) ** -0.5, "power"),
    ("cbrt at 0", lambda: np.cbrt(_var(0.0)), "cbrt"),
    ("hypot at (0, 0)", lambda: np.hypot(_var(0.0), 0.0), "hypot"),
    ("series ** series, base 0", lambda: _var(0.0) ** _var(1.0), "power"),
    ("float ** series, base < 0", lambda: (-2.0) ** _var(1.0), "power"),
    ("exp overflow", lambda: np.exp(_var(800.0)), "exp"),
]


@pytest.mark.parametrize("label, fn, op", DOMAIN_CASES, ids=[c[0] for c in DOMAIN_CASES])
def test_domain_errors_name_the_operation(label, fn, op):
    with pytest.raises(TaylorDomainError) as info:
        fn()
    e = info.value
    assert e.operation == op
    assert str(e).startswith(op + ":")
    assert isinstance(e, NumericalError) and isinstance(e, ArithmeticError)
    assert not isinstance(e, ValueError)  # a numerical failure, not bad input


def test_domain_error_is_picklable():
    with pytest.raises(TaylorDomainError) as info:
        np.sqrt(_var(0.0))
    e = pickle.loads(pickle.dumps(info.value))
    assert isinstance(e, TaylorDomainError)
    assert e.operation == "sqrt" and str(e) == str(info.value)


@pytest.mark.parametrize("fn, value", [
    (lambda: np.sqrt(Taylor([0.0])), 0.0),
    (lambda: np.abs(Taylor([0.0])), 0.0),
    (lambda: np.abs(Taylor([-2.0])), 2.0),
    (lambda: np.arcsin(Taylor([1.0])), math.pi / 2),
    (lambda: np.arccos(Taylor([-1.0])), math.pi),
    (lambda: Taylor([0.0]) ** 2.5, 0.0),
    (lambda: np.cbrt(Taylor([0.0])), 0.0),
    (lambda: np.cbrt(Taylor([-8.0])), -2.0),
    (lambda: np.hypot(Taylor([0.0]), 0.0), 0.0),
    (lambda: Taylor([0.0]) ** 0, 1.0),
    (lambda: np.tan(Taylor([1.5])), math.tan(1.5)),
])
def test_order_zero_is_float_like_where_the_value_exists(fn, value):
    r = fn()
    assert r.order == 0
    assert r.coeffs[0] == pytest.approx(value, rel=1e-15, abs=0)


def test_tan_close_to_but_not_at_a_pole_is_fine():
    x0 = np.pi / 2 - 1e-6
    r = np.tan(Taylor.variable(x0, 3))
    assert r.coeffs[0] == pytest.approx(math.tan(x0), rel=1e-9, abs=0)


def test_overflow_raises_instead_of_nan():
    big = Taylor.variable(1e200, 3)
    with pytest.raises(TaylorDomainError, match="overflow"):
        big * 1e200 - big * 1e200
    with pytest.raises(TaylorDomainError, match="overflow"):
        np.exp(Taylor.variable(700.0, 30, slope=1e20))


_ALL_UNARY = [np.sqrt, np.exp, np.log, np.log10, np.log2, np.expm1, np.log1p, np.sin, np.cos,
              np.tan, np.sinh, np.cosh, np.tanh, np.arcsin, np.arccos, np.arctan, np.abs,
              np.cbrt, np.square, np.reciprocal, lambda x: x ** 2.5, lambda x: x ** -3,
              lambda x: x ** 7, lambda x: 1.0 / x]
_ALL_BINARY = [np.add, np.subtract, np.multiply, np.divide, np.arctan2, np.hypot, np.power]

special_points = st.sampled_from([0.0, 1.0, -1.0, np.pi / 2, -np.pi / 2, 700.0, -700.0, 1e-300,
                                  1e200, -1e200, 710.0])


@settings(max_examples=300, deadline=None)
@given(x0=floats(-1e3, 1e3) | special_points,
       y0=floats(-1e3, 1e3) | special_points,
       hi=st.lists(floats(-1e3, 1e3), min_size=3, max_size=3),
       program=st.lists(st.tuples(st.booleans(), st.integers(0, 100)), min_size=1, max_size=4))
def test_results_are_finite_or_raise(x0, y0, hi, program):
    """Random chains of operations anywhere: a finite series or a TaylorDomainError."""
    x = Taylor([x0, *hi])
    y = Taylor([y0, hi[2], hi[0], hi[1]])
    try:
        for binary, j in program:
            if binary:
                x = _ALL_BINARY[j % len(_ALL_BINARY)](x, y)
            else:
                x = _ALL_UNARY[j % len(_ALL_UNARY)](x)
            assert isinstance(x, Taylor)
            assert np.all(np.isfinite(x.coeffs)), x
    except TaylorDomainError as e:
        assert e.operation in str(e)
    except ZeroDivisionError:  # only division by the number 0
        pass
