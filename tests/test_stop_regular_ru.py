"""A stop on a bordered matrix that cannot be factored is called a singular point only if
``R_u`` is singular too.

On the upper branch of the 1-D Bratu problem (u -> infinity as lam -> 0) the bordered
matrix at n = 300 is singular to working precision even after equilibration, because the
lam column grows like e^max(u) while the tangent's lam component shrinks; but ``R_u`` is
regular there (the discrete Laplacian plus a small diagonal: rcond ~ 1/n^2), so no fold and
no bifurcation point is reached. The stop must say "badly scaled", not "a singular point is
reached" (it did, before). A real fold, where ``R_u`` is singular, is still found."""

import numpy as np
import pytest

from flexkin.continuation import Termination, continue_branch
from flexkin.models import Bratu1D


@pytest.mark.parametrize("jacobian", ["dense", "sparse"])
def test_the_upper_bratu_branch_is_not_stopped_as_singular(jacobian):
    n = 300
    model = Bratu1D(n)
    b = continue_branch(model.problem(jacobian=jacobian), np.zeros(n), 0.0,
                        lam_range=(0.0, 4.0), max_steps=60)
    assert len(b.folds) == 1 and abs(b.folds[0].lam - model.extended_fold()[1]) < 1e-9
    assert b.termination is Termination.BADLY_SCALED, b.message
    assert "R_u is regular" in b.message and "not a singular point" in b.message
    assert np.max(b.end[:-1]) > 20.0 and b.end[-1] < 1e-10  # far up the branch, lam -> 0
