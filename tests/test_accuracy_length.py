"""True arc length of a branch (``Branch.arc_length``) against the Appendix B curve;
``Branch.length`` is the pseudo-arc-length and depends on the steps."""

import numpy as np
import pytest

from flexkin.continuation import Problem, continue_branch
from flexkin.errors import InputError
from flexkin.models import ThreeUS, screw_motion_branches, screw_motion_state, vertical
from test_accuracy import _leg_curve

R, ALPHA = 10.0, np.pi / 2
MECH = ThreeUS(R, ALPHA)


def polyline_length(phi0, phi1, n=400001):
    """Length in (u, z) of the screw motion (three identical legs) between the curve
    angles phi0 and phi1, as a dense polyline of closed-form points."""
    C = _leg_curve(np.linspace(phi0, phi1, n), MECH, False, False)
    V = np.column_stack([C[:, 0], C[:, 1]] * 3 + [C[:, 2]])
    return float(np.sum(np.linalg.norm(np.diff(V, axis=0), axis=1)))


@pytest.fixture(scope="module")
def problem():
    return MECH.problem(vertical(0.0, 0.0))


def trace(problem, **kw):
    u0 = screw_motion_state(*screw_motion_branches(5.0, R, ALPHA)["plus_zero"])
    return continue_branch(problem, u0, 5.0, lam_range=(0.0, 20.0), **kw)


@pytest.mark.parametrize("order", [10, 20, 40])
def test_true_length_matches_the_closed_form_at_any_order(problem, order):
    """From z = 5 up through the fold (phi = 0) and down to z = 0 (phi = -pi/2)."""
    b = trace(problem, order=order)
    true = polyline_length(np.arccos(5.0 / MECH.L), -np.pi / 2)
    assert abs(b.arc_length() - true) <= 1e-8
    # the pseudo-arc-length is a projection of the chords: never longer, and not the length
    assert b.length <= b.arc_length()
    # up to the fold
    f = b.folds[0]
    assert abs(b.arc_length(f.s) - polyline_length(np.arccos(5.0 / MECH.L), 0.0)) <= 1e-8


def test_pseudo_length_depends_on_the_steps_the_true_length_does_not(problem):
    a = trace(problem, order=40)
    b = trace(problem, order=10)
    assert abs(a.length - b.length) > 0.05  # 24.63 against 24.69 (true length 24.70)
    assert abs(a.arc_length() - b.arc_length()) <= 1e-8
    # without the residual bound (K = 40: 7 long steps) s is far shorter still (22.8),
    # the true length of the less accurate polynomials is still 24.70 to 1e-5
    c = trace(problem, order=40, residual_tol=None)
    assert c.length < 23.0 and abs(c.arc_length() - b.arc_length()) <= 1e-5


def test_arc_length_of_a_straight_line():
    p = Problem(lambda u, lam: [u[0] - 2.0 * lam], 1)
    b = continue_branch(p, [0.0], 0.0, lam_range=(0.0, 3.0))
    assert abs(b.arc_length() - 3.0 * np.sqrt(5.0)) <= 1e-12
    assert abs(b.arc_length(b.length / 2) - 1.5 * np.sqrt(5.0)) <= 1e-9
    assert b.arc_length(0.0) == 0.0
    assert b.to_dict(samples=3)["arc_length"] == pytest.approx(3.0 * np.sqrt(5.0), abs=1e-12)
    with pytest.raises(InputError, match="`s` must lie in"):
        b.arc_length(2 * b.length + 1)
