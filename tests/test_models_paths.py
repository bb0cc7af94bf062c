"""Tests of models.paths: the end-effector paths and their validation."""

import math
import pickle

import numpy as np
import pytest

from flexkin.models import Path, circle, radial, vertical

BAD_NUMBERS = [float("nan"), float("inf"), -float("inf"), None, "1.0", True, 1 + 2j, [1.0]]


def _cyl(rho, phi, z):
    """Independent cylindrical -> Cartesian conversion (math module, floats only)."""
    return (rho * math.cos(phi), rho * math.sin(phi), z)


# --- the standard paths -------------------------------------------------------------
@pytest.mark.parametrize("rho, phi", [(0.0, 0.0), (3.0, 0.7), (10.0, -2.5), (2, 4)])
@pytest.mark.parametrize("lam", [-4.0, 0.0, 1.25, 9.0])
def test_vertical_point(rho, phi, lam):
    p = vertical(rho, phi)
    assert p.name == "vertical" and p.lam_name == "z"
    assert p.params == {"rho": float(rho), "phi": float(phi)}
    np.testing.assert_allclose(p.point(lam), _cyl(rho, phi, lam), rtol=0, atol=1e-14)
    assert p(lam) == p.point(lam)


@pytest.mark.parametrize("rho, z", [(0.0, 0.0), (10.0, 10.0), (4.5, -3.0)])
@pytest.mark.parametrize("lam", [-7.0, 0.0, 0.3, math.pi, 5.0])
def test_circle_point(rho, z, lam):
    p = circle(rho, z)
    assert p.name == "circle" and p.lam_name == "phi"
    assert p.params == {"rho": rho, "z": z}
    np.testing.assert_allclose(p.point(lam), _cyl(rho, lam, z), rtol=0, atol=1e-14)


@pytest.mark.parametrize("phi, z", [(0.0, 0.0), (math.pi / 3, 10.0), (-1.0, -2.0)])
@pytest.mark.parametrize("lam", [0.0, 0.5, 12.0])
def test_radial_point(phi, z, lam):
    p = radial(phi, z)
    assert p.name == "radial" and p.lam_name == "rho"
    assert p.params == {"phi": phi, "z": z}
    np.testing.assert_allclose(p.point(lam), _cyl(lam, phi, z), rtol=0, atol=1e-14)


def test_paths_intersect_consistently():
    """The three standard paths through one point agree there."""
    rho, phi, z = 6.0, 0.9, 2.5
    expected = _cyl(rho, phi, z)
    np.testing.assert_allclose(vertical(rho, phi).point(z), expected, atol=1e-14)
    np.testing.assert_allclose(circle(rho, z).point(phi), expected, atol=1e-14)
    np.testing.assert_allclose(radial(phi, z).point(rho), expected, atol=1e-14)


def test_sample_shape_and_values():
    lam = np.linspace(0.0, 2 * np.pi, 9)
    got = circle(2.0, 1.0).sample(lam)
    assert got.shape == (9, 3)
    np.testing.assert_allclose(got, [_cyl(2.0, t, 1.0) for t in lam], atol=1e-14)
    got = vertical(1.0, 0.0).sample(lam)
    np.testing.assert_allclose(got[:, 0], 1.0)
    np.testing.assert_allclose(got[:, 2], lam)


def test_point_on_taylor_series():
    """Paths are written with ufuncs: on a series they return the series of the path."""
    from flexkin.continuation import Taylor

    t = Taylor.variable(0.4, order=6)
    x, y, z = circle(3.0, 2.0).point(t)
    # d^k/dt^k cos(0.4 + t) at 0, divided by k!
    for k in range(7):
        dk_cos = math.cos(0.4 + k * math.pi / 2) / math.factorial(k)
        dk_sin = math.sin(0.4 + k * math.pi / 2) / math.factorial(k)
        assert abs(x.coeffs[k] - 3.0 * dk_cos) < 1e-13
        assert abs(y.coeffs[k] - 3.0 * dk_sin) < 1e-13
    assert z == 2.0
    xr, yr, zr = radial(0.5, 1.0).point(t)
    np.testing.assert_allclose(xr.coeffs[:2], [0.4 * math.cos(0.5), math.cos(0.5)], atol=1e-15)
    np.testing.assert_allclose(yr.coeffs[:2], [0.4 * math.sin(0.5), math.sin(0.5)], atol=1e-15)


# --- labels, equality, pickling --------------------------------------------------------
def test_labels_and_describe():
    assert vertical().label == "vertical(rho=0, phi=0)"
    assert circle(10, 10).label == "circle(rho=10, z=10)"
    assert radial(0.5, 2).label == "radial(phi=0.5, z=2)"
    text = vertical(1.0, 0.5).describe()
    assert text.startswith("vertical(rho=1, phi=0.5)") and "z = lam" in text
    assert "`z`" in text
    assert "lam = phi" in circle(1.0, 2.0).describe()


def test_value_equality_hash_and_pickle():
    assert vertical(1.0, 0.5) == vertical(1.0, 0.5)
    assert vertical(1.0, 0.5) != vertical(1.0, 0.6)
    assert circle(1.0, 2.0) != radial(1.0, 2.0)
    assert hash(circle(1.0, 2.0)) == hash(circle(1.0, 2.0))
    p = radial(0.3, -1.0)
    q = pickle.loads(pickle.dumps(p))
    assert q == p and q.point(2.0) == p.point(2.0)


def test_params_are_copied():
    params = {"a": 1.0}
    p = Path.from_function(lambda t: (t, 0.0, 0.0), params=params)
    params["a"] = 2.0
    assert p.params == {"a": 1.0}


# --- user paths ----------------------------------------------------------------------
def test_from_function():
    def helix(t):
        return (5.0 * np.cos(t), 5.0 * np.sin(t), 0.5 * t)

    p = Path.from_function(helix, name="helix", lam_name="t")
    assert (p.name, p.lam_name, p.params) == ("helix", "t", {})
    np.testing.assert_allclose(p.point(1.3), (5 * math.cos(1.3), 5 * math.sin(1.3), 0.65))
    assert p.label == "helix()"
    assert "helix(lam)" in p.describe()
    assert Path.from_function(helix).name == "custom"
    assert Path.from_function(helix).lam_name == "lam"


def test_from_function_bad_output():
    p = Path.from_function(lambda t: (t, t))
    with pytest.raises(ValueError, match="3 coordinates"):
        p.point(1.0)
    with pytest.raises(ValueError, match="3 coordinates"):
        Path.from_function(lambda t: t).point(1.0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(func=42), "`func` must be callable"),
    (dict(func=lambda t: (t, t, t), name=""), "`name` must be a non-empty string"),
    (dict(func=lambda t: (t, t, t), lam_name=3), "`lam_name` must be a non-empty string"),
])
def test_from_function_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Path.from_function(**kwargs)


# --- validation ----------------------------------------------------------------------
@pytest.mark.parametrize("rho", [-1.0, -1e-300, -5] + BAD_NUMBERS)
@pytest.mark.parametrize("ctor", [lambda r: vertical(r, 0.0), lambda r: circle(r, 0.0)])
def test_rho_validation(ctor, rho):
    with pytest.raises(ValueError) as exc:
        ctor(rho)
    msg = str(exc.value)
    assert msg.startswith("`rho` must be a finite number >= 0, got ")
    shown = str(rho) if isinstance(rho, (int, float)) and not isinstance(rho, bool) else repr(rho)
    assert msg.endswith("got " + shown)


def test_rho_message_exact():
    with pytest.raises(ValueError) as exc:
        vertical(-1.0)
    assert str(exc.value) == "`rho` must be a finite number >= 0, got -1.0"


@pytest.mark.parametrize("value", BAD_NUMBERS)
@pytest.mark.parametrize("name, ctor", [
    ("phi", lambda v: vertical(0.0, v)),
    ("z", lambda v: circle(1.0, v)),
    ("phi", lambda v: radial(v, 0.0)),
    ("z", lambda v: radial(0.0, v)),
])
def test_other_parameters_validation(name, ctor, value):
    with pytest.raises(ValueError, match=rf"^`{name}` must be a finite number, got "):
        ctor(value)


def test_numpy_scalars_accepted_and_stored_as_float():
    p = circle(np.float32(2.0), np.int64(3))
    assert p.params == {"rho": 2.0, "z": 3.0}
    assert all(type(v) is float for v in p.params.values())
    assert vertical(0, 0).params == {"rho": 0.0, "phi": 0.0}


def test_paths_declare_their_period():
    """The circle's parameter is an angle (period 2 pi); lines are not periodic; a user
    path may declare a period, which is checked."""
    assert circle(5.0, 1.0).lam_period == pytest.approx(2 * np.pi)
    assert vertical().lam_period is None and radial(0.0, 1.0).lam_period is None
    ellipse = Path.from_function(lambda t: (3 * np.cos(t), 2 * np.sin(t), 0.0), name="ellipse",
                                 lam_name="t", lam_period=2 * np.pi)
    assert ellipse.lam_period == pytest.approx(2 * np.pi)
    with pytest.raises(ValueError, match="not a period"):
        Path.from_function(lambda t: (3 * np.cos(t), 2 * np.sin(t), 0.0), lam_period=np.pi)
    with pytest.raises(ValueError, match="lam_period"):
        Path.from_function(lambda t: (t, 0.0, 0.0), lam_period=-1.0)
    # the period reaches the problem (its last entry is the parameter's)
    from flexkin.models import ThreeUS
    assert ThreeUS().problem(ellipse).periods[-1] == pytest.approx(2 * np.pi)
