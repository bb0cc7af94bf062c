"""First-order dual numbers: every derivative rule against finite differences and
against the tape's automatic differentiation."""

import numpy as np
import pytest

from flexkin.continuation import Problem, Taylor, TaylorDomainError, trace
from flexkin.continuation.dual import Dual, deriv_part, jvp_tape, value_part

# (name, f, x0 values): every primitive of SeriesOps and the composites built on them,
# at points inside their domains (both signs where the rule depends on the sign)
UNARY = [
    ("add_const", lambda x: x + 3.5, [0.7, -1.2]),
    ("radd_const", lambda x: 3.5 + x, [0.7]),
    ("sub_const", lambda x: x - 2.0, [0.7]),
    ("rsub_const", lambda x: 2.0 - x, [0.7]),
    ("mul_const", lambda x: 3.0 * x, [0.7]),
    ("div_const", lambda x: x / 4.0, [0.7]),
    ("rdiv_const", lambda x: 2.0 / x, [0.7, -1.3]),
    ("neg", lambda x: -x, [0.7]),
    ("square", lambda x: x * x, [0.7, -1.3]),
    ("np_square", np.square, [0.7]),
    ("reciprocal", np.reciprocal, [0.7, -2.0]),
    ("ipow3", lambda x: x ** 3, [0.7, -1.3]),
    ("ipow_neg", lambda x: x ** -2, [0.7, -1.3]),
    ("ipow0", lambda x: x ** 0 + x, [0.7]),
    ("pow_real", lambda x: x ** 2.5, [0.7, 1.9]),
    ("pow_half", lambda x: x ** 0.5, [0.7]),
    ("sqrt", np.sqrt, [0.7, 4.0]),
    ("exp", np.exp, [0.7, -2.0]),
    ("expm1", np.expm1, [1e-3, 0.7]),
    ("log", np.log, [0.7, 3.0]),
    ("log1p", np.log1p, [0.7, -0.5]),
    ("log10", np.log10, [0.7]),
    ("log2", np.log2, [0.7]),
    ("abs", np.abs, [0.7, -1.3]),
    ("sin", np.sin, [0.7, -2.5]),
    ("cos", np.cos, [0.7, -2.5]),
    ("tan", np.tan, [0.7, -1.2]),
    ("sinh", np.sinh, [0.7, -1.5]),
    ("cosh", np.cosh, [0.7, -1.5]),
    ("tanh", np.tanh, [0.7, -1.5]),
    ("tan_partner", lambda x: np.tan(x) * np.tan(x) + np.tan(x), [0.4]),
    ("arcsin", np.arcsin, [0.3, -0.8]),
    ("arccos", np.arccos, [0.3, -0.8]),
    ("arctan", np.arctan, [0.3, -4.0]),
    ("arctan2_y", lambda x: np.arctan2(x, 0.7), [0.3, -4.0]),
    ("arctan2_x", lambda x: np.arctan2(0.7, x), [0.3, -4.0]),
    ("arctan2_both", lambda x: np.arctan2(np.sin(x), np.cos(2 * x)), [0.3, 2.0]),
    ("hypot_const", lambda x: np.hypot(x, 0.5), [0.3, -4.0]),
    ("hypot", lambda x: np.hypot(x, np.exp(x)), [0.3]),
    ("cbrt", np.cbrt, [0.7, -2.0]),
    ("rpow", lambda x: 2.0 ** x, [0.7]),
    ("series_pow", lambda x: x ** x, [0.7]),
    ("mul", lambda x: np.sin(x) * np.exp(x), [0.7]),
    ("div", lambda x: np.sin(x) / (x * x + 1.0), [0.7]),
    ("sub", lambda x: np.sin(x) - np.cos(x), [0.7]),
    ("composite", lambda x: np.sqrt(1.0 + np.sin(x) ** 2) * np.arctan2(x, 1.0 + x * x), [0.7]),
]


def fd(f, x, h=1e-6):
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.mark.parametrize("name,f,xs", UNARY, ids=[u[0] for u in UNARY])
def test_rule_against_finite_differences(name, f, xs):
    for x0 in xs:
        y = f(Dual(x0, 1.0))
        assert isinstance(y, Dual)
        ref = f(x0)
        assert abs(value_part(y) - ref) <= 1e-14 * max(1.0, abs(ref))
        d = fd(f, x0)
        # central differences: error ~ h^2 f''' + rounding/h ~ 1e-9 relative
        assert abs(deriv_part(y) - d) <= 1e-8 * max(1.0, abs(d)), (name, x0, deriv_part(y), d)
        # the derivative part scales linearly with the seed
        y2 = f(Dual(x0, -2.5))
        assert abs(deriv_part(y2) + 2.5 * deriv_part(y)) <= 1e-13 * max(1.0, abs(deriv_part(y)))


def test_binary_rules_with_two_duals():
    x, y = 0.7, -1.3
    dx, dy = 0.4, -0.9
    cases = [
        (lambda a, b: a + b, lambda a, b: (1.0, 1.0)),
        (lambda a, b: a - b, lambda a, b: (1.0, -1.0)),
        (lambda a, b: a * b, lambda a, b: (b, a)),
        (lambda a, b: a / b, lambda a, b: (1.0 / b, -a / b ** 2)),
        (lambda a, b: np.arctan2(a, b), lambda a, b: (b / (a * a + b * b), -a / (a * a + b * b))),
        (lambda a, b: np.hypot(a, b), lambda a, b: (a / np.hypot(a, b), b / np.hypot(a, b))),
    ]
    for f, grad in cases:
        r = f(Dual(x, dx), Dual(y, dy))
        gx, gy = grad(x, y)
        assert abs(r.value - f(x, y)) <= 1e-15 * max(1.0, abs(f(x, y)))
        assert abs(r.deriv - (gx * dx + gy * dy)) <= 1e-14


def test_structural_zero_and_mixing_with_numbers():
    c = np.sin(Dual(0.3, 0.0)) * 2.0 + np.exp(Dual(0.1))
    assert c.deriv == 0.0 and isinstance(c.deriv, float)
    assert abs(c.value - (2 * np.sin(0.3) + np.exp(0.1))) < 1e-15
    d = 1.0 - Dual(0.5, 1.0)
    assert (d.value, d.deriv) == (0.5, -1.0)
    e = np.arctan2(1.0, Dual(0.5, 1.0))   # reflected ufunc
    assert abs(e.deriv - (-1.0 / 1.25)) < 1e-15


@pytest.mark.parametrize("f,x0", [(np.sqrt, 0.0), (np.sqrt, -1.0), (np.log, 0.0), (np.abs, 0.0),
                                  (np.arcsin, 1.0), (np.arccos, -1.0), (lambda x: 1.0 / x, 0.0),
                                  (lambda x: x ** 2.5, -1.0), (np.log1p, -1.0), (np.cbrt, 0.0),
                                  (lambda x: np.arctan2(x, 0.0), 0.0)])
def test_domain_errors_on_floats(f, x0):
    with pytest.raises(TaylorDomainError):
        f(Dual(x0, 1.0))


def test_duals_of_taylor_series():
    """Value and derivative parts that are Taylor series: the derivative part is
    the Taylor series of ``f'(x(t)) dx(t)`` (checked coefficient-wise by FD)."""
    x = Taylor([0.4, 1.0, -0.3, 0.2])
    dx = Taylor([1.0, 0.5, 0.0, 0.1])

    def f(z):
        return np.sin(z) * np.sqrt(1.0 + z * z) + np.arctan(z) - np.exp(-z) / (2.0 + z)

    y = f(Dual(x, dx))
    assert np.allclose(y.value.coeffs, f(x).coeffs, rtol=0, atol=1e-15)
    h = 1e-5
    ref = (f(Taylor(x.coeffs + h * dx.coeffs)).coeffs
           - f(Taylor(x.coeffs - h * dx.coeffs)).coeffs) / (2 * h)
    assert np.allclose(y.deriv.coeffs, ref, rtol=0, atol=1e-9)


def _residual(u, lam):
    x, y, z = u
    return [np.sin(x) * np.cosh(y) - lam * z ** 3 + np.arctan2(y, 1.0 + x * x),
            np.sqrt(2.0 + np.cos(x * y)) + np.log(1.5 + np.tanh(z)) - np.hypot(lam, x) / 3.0,
            np.tan(0.3 * z) + np.arcsin(0.5 * np.sin(y)) + np.arccos(0.4 * np.cos(x)) + np.expm1(lam)
            + np.abs(x - 2.0) + np.cbrt(z - 3.0) + x ** 2.5 + np.log1p(y * y)]


def test_jvp_tape_matches_the_tape_jacobian():
    p = Problem(_residual, 3, lam_name="lam")
    jt = jvp_tape(p)
    assert jt.n_in == 8 and jt.n_out == 6
    rng = np.random.default_rng(3)
    for _ in range(5):
        u = rng.uniform(0.2, 1.0, 3)
        lam = float(rng.uniform(-1, 1))
        v = rng.normal(size=3)
        dlam = float(rng.normal())
        out = jt.values(np.concatenate([u, [lam], v, [dlam]]))
        J = p.jacobian(u, lam)
        assert np.allclose(out[:3], p.residual(u, lam), rtol=0, atol=1e-14)
        assert np.allclose(out[3:], J @ np.append(v, dlam), rtol=0, atol=1e-13)
        # the directional derivative of the 3-component residual by finite differences
        h = 1e-6
        Up = np.append(u + h * v, lam + h * dlam)
        Um = np.append(u - h * v, lam - h * dlam)
        d = (p.residual_U(Up) - p.residual_U(Um)) / (2 * h)
        assert np.allclose(out[3:], d, rtol=0, atol=1e-7)


def test_jvp_tape_is_differentiable_again():
    """The traced linearisation has exact Taylor coefficients: its Jacobian w.r.t. u
    is ``R_uu[v, .]`` (checked against ``Problem.second_derivative``)."""
    p = Problem(_residual, 3, lam_name="lam")
    jt = jvp_tape(p)
    u = np.array([0.5, 0.3, 0.8])
    lam = 0.2
    v = np.array([0.3, -1.0, 0.5])
    _, J2 = jt.jacobian(np.concatenate([u, [lam], v, [0.0]]))
    U = np.append(u, lam)
    for j in range(3):
        e = np.zeros(4)
        e[j] = 1.0
        ref = p.second_derivative(U, np.append(v, 0.0), e)
        assert np.allclose(J2[3:, j], ref, rtol=0, atol=1e-12)


def test_nested_duals_give_second_derivatives():
    """Dual(Dual(u, w), Dual(v, 0)): the innermost derivative part is R''[v, w]."""
    p = Problem(_residual, 3, lam_name="lam")
    u = np.array([0.5, 0.3, 0.8])
    lam = 0.2
    v = np.array([0.3, -1.0, 0.5])
    w = np.array([1.0, 0.2, -0.7])
    x = [Dual(Dual(u[i], w[i]), Dual(v[i], 0.0)) for i in range(3)]
    out = _residual(x, Dual(Dual(lam, 0.0), Dual(0.0, 0.0)))
    second = np.array([deriv_part(deriv_part(y)) for y in out])
    ref = p.second_derivative(np.append(u, lam), np.append(v, 0.0), np.append(w, 0.0))
    assert np.allclose(second, ref, rtol=0, atol=1e-12)


def test_dual_of_tracers_records_the_plain_tape_first():
    """The value part of a dual of tracers is recorded with the same primitives:
    the value outputs of the dual trace reproduce the plain tape exactly."""
    def f(x, y):
        return [np.arcsin(0.3 * x) * np.tan(y) + np.arctan2(x, y) + x ** 2.5]

    plain = trace(f, 2)
    dual = trace(f, 4, call=lambda t: [value_part(r) for r in f(Dual(t[0], t[2]), Dual(t[1], t[3]))])
    x = np.array([0.7, 0.4])
    assert plain.values(x)[0] == dual.values(np.append(x, [0.0, 0.0]))[0]
