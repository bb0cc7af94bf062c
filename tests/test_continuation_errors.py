"""Bad input gives typed errors that name the offending value; no NaN ever leaks.

Covers the option validation of ``continue_branch``/``ANMOptions``, Newton's
method without a nearby solution, residuals that are not analytic at the start,
residuals that cannot be traced, and branches that run into a boundary of the
residual's domain (they must stop, not succeed, and never return NaN states).
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from flexkin.continuation import (ConvergenceError, Problem, SingularJacobianError, TaylorDomainError,
                          Termination, continue_branch, solve)


@pytest.fixture(scope="module")
def circle():
    return Problem(lambda u, lam: [u[0] ** 2 + lam ** 2 - 1.0], 1, name="circle")


# --- option validation -------------------------------------------------------------

@pytest.mark.parametrize("kwargs, name, shown", [
    ({"order": 1}, "order", "got 1"),
    ({"order": -3}, "order", "got -3"),
    ({"order": 2.5}, "order", "got 2.5"),
    ({"order": True}, "order", "got True"),
    ({"order": 41}, "order", "in [2, 40], got 41"),
    ({"order": 200}, "order", "in [2, 40], got 200"),
    ({"residual_tol": -1e-9}, "residual_tol", "got -1e-09"),
    ({"eps": 2.0}, "eps", "got 2.0"),
    ({"eps": 0}, "eps", "got 0"),
    ({"eps": -1e-6}, "eps", "got -1e-06"),
    ({"eps": float("nan")}, "eps", "got nan"),
    ({"eps": float("inf")}, "eps", "got inf"),
    ({"tol": 0}, "tol", "got 0"),
    ({"tol": -1.0}, "tol", "got -1.0"),
    ({"max_steps": 0}, "max_steps", "got 0"),
    ({"max_steps": 3.0}, "max_steps", "got 3.0"),
    ({"lam_range": (1, 0)}, "lam_range", "(1, 0)"),
    ({"lam_range": (0, 0)}, "lam_range", "(0, 0)"),
    ({"lam_range": (0, 1, 2)}, "lam_range", "(0, 1, 2)"),
    ({"lam_range": (0, float("nan"))}, "lam_range", "nan"),
])
def test_bad_options_raise_valueerror_naming_the_value(circle, kwargs, name, shown):
    with pytest.raises(ValueError) as info:
        continue_branch(circle, [1.0], 0.0, **kwargs)
    msg = str(info.value)
    assert f"`{name}" in msg and shown in msg, msg


@pytest.mark.parametrize("lam0", [5.0, -0.1, 2.0 + 1e-9])
def test_lam0_outside_lam_range_raises(circle, lam0):
    with pytest.raises(ValueError, match=r"`lam0` must lie in `lam_range` = \[0, 2\], got "):
        continue_branch(circle, [1.0], lam0, lam_range=(0.0, 2.0))


def test_lam0_on_a_bound_of_lam_range_is_accepted(circle):
    b = continue_branch(circle, [1.0], 0.0, lam_range=(0.0, 2.0))
    assert len(b) >= 1


@pytest.mark.parametrize("direction", [0, 2, -0.5, "up"])
def test_bad_direction(circle, direction):
    with pytest.raises(ValueError, match=r"`direction` must be \+1 or -1, got " + repr(direction)):
        continue_branch(circle, [1.0], 0.0, direction=direction)


def test_bad_start_state(circle):
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        continue_branch(circle, [1.0, 2.0], 0.0)
    with pytest.raises(ValueError, match="finite"):
        continue_branch(circle, [np.nan], 0.0)
    with pytest.raises(TypeError, match="Problem"):
        continue_branch(lambda u, lam: [u[0]], [1.0], 0.0)


# --- Newton without a solution ------------------------------------------------------------

def test_solve_without_a_nearby_solution_raises_convergence_error():
    p = Problem(lambda u, lam: [u[0] ** 2 + 1.0], 1)
    with pytest.raises(ConvergenceError) as info:
        solve(p, 0.0, [0.5], maxiter=7)
    e = info.value
    assert not isinstance(e, SingularJacobianError)
    # |u^2 + 1| >= 1 everywhere: the residual cannot go below 1
    assert math.isfinite(e.residual_norm) and e.residual_norm >= 1.0
    assert e.iterations == 7
    assert math.isfinite(e.last_step) and e.last_step > 0
    assert "lam = 0" in str(e) and f"{e.residual_norm:.3e}" in str(e)
    # errors cross process boundaries (Dask studies): they must pickle
    e2 = pickle.loads(pickle.dumps(e))
    assert type(e2) is ConvergenceError and str(e2) == str(e)
    assert (e2.residual_norm, e2.iterations, e2.last_step) == (e.residual_norm, 7, e.last_step)


def test_continue_branch_start_without_solution_raises_convergence_error():
    p = Problem(lambda u, lam: [u[0] ** 2 + lam ** 2 + 1.0], 1)
    with pytest.raises(ConvergenceError) as info:
        continue_branch(p, [0.3], 0.0)
    assert math.isfinite(info.value.residual_norm) and info.value.residual_norm >= 1.0


def test_singular_first_iterate_reports_finite_attributes():
    """No step taken yet: last_step is 0, not NaN."""
    p = Problem(lambda u, lam: [u[0] ** 2 + 1.0], 1)
    with pytest.raises(SingularJacobianError) as info:
        solve(p, 0.0, [0.0])
    e = info.value
    assert e.iterations == 0 and e.residual_norm == 1.0
    assert e.last_step == 0.0


# --- residuals that are not analytic or cannot be traced ----------------------------------

def test_start_at_a_non_analytic_point_raises_domain_error():
    p = Problem(lambda u, lam: [np.sqrt(u[0]) - lam], 1)
    # the value exists (order 0) ...
    np.testing.assert_array_equal(p.residual([0.0], 0.0), [0.0])
    # ... but no derivative does
    with pytest.raises(TaylorDomainError) as info:
        continue_branch(p, [0.0], 0.0)
    assert info.value.operation == "sqrt" and "sqrt" in str(info.value)
    with pytest.raises(TaylorDomainError, match="sqrt"):
        p.jacobian([0.0], 0.0)
    with pytest.raises(TaylorDomainError, match="arcsin"):
        Problem(lambda u, lam: [np.arcsin(u[0]) - lam], 1).jacobian([1.0], 0.0)


@pytest.mark.parametrize("outputs, got", [(3, 3), (1, 1), (0, 0)])
def test_wrong_number_of_outputs(outputs, got):
    def residual(u, lam):
        return [u[0] * lam + k for k in range(outputs)]

    with pytest.raises(ValueError, match=rf"must return n = 2 values, got {got}"):
        Problem(residual, 2)


@pytest.mark.parametrize("residual, match", [
    (lambda u, lam: [math.sin(u[0]) - lam], "numpy functions"),
    (lambda u, lam: [float(u[0]) - lam], "numpy functions"),
    (lambda u, lam: [u[0] - lam if u[0] else lam], "truth value"),
    (lambda u, lam: [u[0] - lam if u[0] > 0 else lam], "compared"),
    (lambda u, lam: [np.floor(u[0]) - lam], "floor"),
])
def test_untraceable_residuals_raise_typeerror_with_help(residual, match):
    with pytest.raises(TypeError, match=match):
        Problem(residual, 1)


def test_other_bad_problems():
    with pytest.raises(TypeError, match="callable"):
        Problem("u - lam", 1)
    with pytest.raises(ValueError, match="got 0"):
        Problem(lambda u, lam: [], 0)
    p = Problem(lambda u, lam: [u[0] - lam], 1)
    with pytest.raises(ValueError, match=r"\(K\+1, 2\)"):
        p.series(np.zeros((3, 3)))


def test_domain_errors_pickle():
    e = TaylorDomainError("sqrt", "sqrt of a series whose constant term is not positive")
    e2 = pickle.loads(pickle.dumps(e))
    assert isinstance(e2, TaylorDomainError) and e2.operation == "sqrt" and str(e2) == str(e)
    s = SingularJacobianError("solve at lam = 1", 0.5, 2, 0.1, reason="stopped: R_u is singular")
    s2 = pickle.loads(pickle.dumps(s))
    assert type(s2) is SingularJacobianError and str(s2) == str(s) and s2.reason == s.reason


# --- branches at a boundary of the residual's domain --------------------------------------

SUCCESS = {Termination.LAM_RANGE, Termination.CLOSED, Termination.MAX_STEPS, Termination.RUNNING}
STOPPED = {Termination.DOMAIN, Termination.STEP_TOO_SMALL, Termination.SINGULAR,
           Termination.CORRECTION_FAILED}


def _check_stopped_inside(problem, branch, lam_max, res_tol):
    assert branch.termination in STOPPED, branch.message
    assert branch.termination not in SUCCESS
    assert len(branch) >= 1
    s, U = branch.sample(400)
    assert np.all(np.isfinite(U))
    assert np.all(U[:, -1] <= lam_max)  # never past the boundary of the domain
    res = np.array([problem.residual(x[:-1], x[-1]) for x in U])
    assert np.all(np.isfinite(res)) and np.max(np.abs(res)) <= res_tol
    for seg in branch.segments:
        assert np.all(np.isfinite(seg.coeffs))


def test_branch_into_sqrt_boundary_stops_with_finite_states():
    """u = sqrt(1 - lam) for lam in [0, 2): the residual ends at lam = 1 (u = 0)."""
    p = Problem(lambda u, lam: [np.sqrt(1.0 - lam) - u[0]], 1)
    b = continue_branch(p, [1.0], 0.0, lam_range=(0.0, 2.0), max_steps=200)
    _check_stopped_inside(p, b, 1.0, 1e-4)
    assert np.all(b.sample(400)[1][:, 0] >= -1e-9)  # u = sqrt(...) >= 0 on the branch
    assert b.end[-1] > 0.99  # it went all the way to the boundary


@pytest.mark.parametrize("residual, u0, lam_max, res_tol", [
    (lambda u, lam: [u[0] + np.log(1.0 - lam)], 0.0, 1.0, 1e-2),
    (lambda u, lam: [u[0] - np.sqrt(1.0 - lam) * np.sin(lam)], 0.0, 1.0, 1e-4),
])
def test_branches_into_other_boundaries_stop_with_finite_states(residual, u0, lam_max, res_tol):
    p = Problem(residual, 1)
    b = continue_branch(p, [u0], 0.0, lam_range=(0.0, 2.0), max_steps=200)
    _check_stopped_inside(p, b, lam_max, res_tol)


def test_branch_to_a_pole_stops_with_finite_states():
    """u = tan(lam) for lam in [0, 3]: u grows without bound at lam = pi/2."""
    p = Problem(lambda u, lam: [u[0] - np.tan(lam)], 1)
    b = continue_branch(p, [0.0], 0.0, lam_range=(0.0, 3.0), max_steps=300)
    assert b.termination in STOPPED | {Termination.MAX_STEPS}, b.message
    s, U = b.sample(400)
    assert np.all(np.isfinite(U)) and np.all(U[:, -1] < math.pi / 2)
    # distance to the curve, measured in lam (u - tan(lam) is ill-conditioned as u grows):
    # the series error is ~ eps * step length, and steps grow to a ~ 500 here
    assert np.max(np.abs(U[:, -1] - np.arctan(U[:, 0]))) <= 1e-3
    assert U[-1, 0] > 100.0  # it went far towards the pole


def test_step_end_outside_the_domain_is_a_termination_not_an_exception():
    """u = (1 - lam)^1.5: the step length formula overshoots the branch point at
    lam = 1 (the singular component u is tiny next to the tangent), so a step end
    lands at lam > 1; that must shorten the step or stop the branch, not raise."""
    p = Problem(lambda u, lam: [u[0] - (1.0 - lam) ** 1.5], 1)
    b = continue_branch(p, [1.0], 0.0, lam_range=(0.0, 2.0), max_steps=200)
    _check_stopped_inside(p, b, 1.0, 1e-4)
