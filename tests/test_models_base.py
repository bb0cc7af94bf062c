"""Tests of models.base: parameter checks and the generic Mechanism -> Problem plumbing."""

import sys
import types

import numpy as np
import pytest

from flexkin.models import Mechanism, Path, ThreeUS, check_real, circle, radial, vertical


class TwoLink(Mechanism):
    """A planar two-link arm whose tip is prescribed: a mechanism written in a few lines."""

    joint_names = ("q1", "q2")
    output_names = ("x", "y", "z")
    param_names = ("a", "b")

    def __init__(self, a=1.0, b=1.0):
        self.a = check_real("a", a, lower=0.0, lower_open=True)
        self.b = check_real("b", b, lower=0.0, lower_open=True)

    def constraints(self, u, X):
        q1, q2 = u
        x, y, _ = X
        return [self.a * np.cos(q1) + self.b * np.cos(q1 + q2) - x,
                self.a * np.sin(q1) + self.b * np.sin(q1 + q2) - y]


# --- check_real -----------------------------------------------------------------------------
@pytest.mark.parametrize("value, kwargs, expected", [
    (1, {}, 1.0), (np.float32(0.5), {}, 0.5), (np.int64(3), {"lower": 3.0}, 3.0),
    (0.0, {"lower": 0.0}, 0.0), (2.0, {"upper": 2.0}, 2.0),
])
def test_check_real_accepts(value, kwargs, expected):
    out = check_real("p", value, **kwargs)
    assert out == expected and type(out) is float


@pytest.mark.parametrize("value, kwargs, message", [
    (-1.0, {"lower": 0.0}, "`p` must be a finite number >= 0, got -1.0"),
    (0.0, {"lower": 0.0, "lower_open": True}, "`p` must be a finite number > 0, got 0.0"),
    (3, {"upper": 2.0, "upper_open": True}, "`p` must be a finite number < 2, got 3"),
    (2.0, {"lower": 0, "upper": 2.0, "upper_open": True},
     "`p` must be a finite number >= 0 and < 2, got 2.0"),
    (float("nan"), {}, "`p` must be a finite number, got nan"),
    (float("-inf"), {"lower": 0.0}, "`p` must be a finite number >= 0, got -inf"),
    ("x", {}, "`p` must be a finite number, got 'x'"),
    (None, {}, "`p` must be a finite number, got None"),
    (True, {}, "`p` must be a finite number, got True"),
    (np.array([1.0]), {}, "`p` must be a finite number, got array([1.])"),
    (9.0, {"upper": 1.0, "allowed": "in (0, 1]"}, "`p` must be a finite number in (0, 1], got 9.0"),
])
def test_check_real_rejects(value, kwargs, message):
    with pytest.raises(ValueError) as exc:
        check_real("p", value, **kwargs)
    assert str(exc.value) == message


# --- the generic plumbing ---------------------------------------------------------------------
def test_base_constraints_is_abstract():
    with pytest.raises(TypeError, match="abstract"):
        Mechanism()

    class NoConstraints(Mechanism):
        joint_names = ("a",)

    with pytest.raises(TypeError, match="constraints"):
        NoConstraints()


def test_problem_arguments_with_a_recording_fake(monkeypatch):
    """problem() passes exactly the documented arguments to continuation.Problem."""
    calls = []

    class FakeProblem:
        def __init__(self, residual, n, **kwargs):
            calls.append((residual, n, kwargs))

    fake = types.ModuleType("flexkin.continuation")
    fake.Problem = FakeProblem
    monkeypatch.setitem(sys.modules, "flexkin.continuation", fake)
    m = ThreeUS(5.0, 1.0)
    path = circle(2.0, 1.5)
    p = m.problem(path)
    assert isinstance(p, FakeProblem)
    (residual, n, kwargs), = calls
    assert n == 6
    assert kwargs == {"lam_name": "phi", "state_names": m.joint_names,
                      "params": {"R": 5.0, "alpha": 1.0, "rho": 2.0, "z": 1.5},
                      "name": "ThreeUS(R=5, alpha=1) / circle(rho=2, z=1.5)",
                      "periods": [2 * np.pi] * 6 + [2 * np.pi]}
    # residual(u, lam) = constraints(u, path.point(lam))
    u = [0.1, -0.2, 0.3, 0.4, -0.5, 0.6]
    np.testing.assert_array_equal(np.array(residual(u, 0.8), float),
                                  np.array(m.constraints(u, path.point(0.8)), float))
    assert isinstance(residual(u, 0.8), list)


def test_problem_rejects_non_paths(monkeypatch):
    fake = types.ModuleType("flexkin.continuation")
    fake.Problem = lambda *a, **k: None
    monkeypatch.setitem(sys.modules, "flexkin.continuation", fake)
    with pytest.raises(TypeError, match="`path` must be a models.Path"):
        ThreeUS().problem(lambda t: (0, 0, t))


def test_new_mechanism_needs_no_change_elsewhere():
    from flexkin.continuation import solve

    m = TwoLink(2.0, 1.0)
    assert m.label() == "TwoLink(a=2, b=1)" and m.n == 2
    p = m.problem(radial(phi=0.0, z=0.0))
    assert p.name == "TwoLink(a=2, b=1) / radial(phi=0, z=0)"
    assert dict(p.params) == {"a": 2.0, "b": 1.0, "phi": 0.0, "z": 0.0}
    # reach x = 2.5 on the x axis: law of cosines, q2 = arccos((x^2 - a^2 - b^2) / (2ab))
    q2 = np.arccos((2.5 ** 2 - 4 - 1) / 4)
    q1 = -np.arctan2(np.sin(q2), 2 + np.cos(q2))
    np.testing.assert_allclose(p.residual([q1, q2], 2.5), 0.0, atol=1e-14)
    u = solve(p, 2.5, [q1 + 0.1, q2 - 0.1])
    np.testing.assert_allclose(u, [q1, q2], atol=1e-10)


def test_problem_residual_is_picklable():
    import pickle

    from flexkin.continuation import Problem  # noqa: F401  (the real engine)

    m = ThreeUS()
    p = m.problem(vertical(1.0, 0.3))
    f = pickle.loads(pickle.dumps(p.func))
    u = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    np.testing.assert_allclose(f(u, 1.0), m.constraints(u, vertical(1.0, 0.3).point(1.0)))


def test_user_path_problem():
    m = ThreeUS()
    path = Path.from_function(lambda t: (t * 0.0, t * 0.0, t), name="axis", lam_name="h")
    p = m.problem(path)
    assert p.lam_name == "h" and p.name.endswith(" / axis()")
    t1, t2 = m.screw_motion(4.0)["plus_pi"]
    assert np.max(np.abs(p.residual([t1, t2] * 3, 4.0))) < 1e-12
