"""Every special point a diagram lists is a solution of the residual.

The change-point four-bar (a, b, c, d) = (2, 4, 4, 2) explored from the crank angle
t2 = 1.0 has a branch along which the series is exact (a straight line, steps of
``max_step``); a sign change of the bordered determinant located there by the
re-expansion of the series far from its corrected start gave a point with residual
about 1e-2, listed as a "bifurcation (unconfirmed rank)". The located point must lie on
R = 0 (to the located-point acceptance of the detectors, 1e3 * tol)."""

import numpy as np
import pytest

from flexkin.continuation import explore
from flexkin.models import FourBar


@pytest.mark.parametrize("t2", [0.3, 1.0, 2.0])
def test_every_listed_point_of_the_change_point_four_bar_is_a_solution(t2):
    fb = FourBar(2.0, 4.0, 4.0, 2.0)
    problem = fb.problem()
    t3, t4 = (float(x) for x in fb.freudenstein(t2, 1))
    dg = explore(problem, [t3, t4], t2)
    assert dg.points
    worst = max(float(np.max(np.abs(problem.residual_U(p.U)))) for p in dg.points)
    assert worst <= 1e3 * 1e-10, worst
