"""A correction that fails at the rounding level of the residual says so, and what to do.

The 1-D Bratu residual written unscaled, ``u'' + lam e^u`` by second differences divided by
``h^2``, has Jacobian entries of order ``1/h^2``: at n = 300 evaluating it in floating point
is exact only to about ``eps_mach * 4/h^2 ~ 1e-10``, so the default absolute tolerances
(1e-10, corrections to 1e-11) cannot be met near the fold. The stop must name that cause,
not just "Newton did not converge". The same residual scaled by ``h^2`` reaches the fold."""

import numpy as np
import pytest

from flexkin.continuation import Problem, Termination, continue_branch

N = 300
H = 1.0 / (N + 1)


def unscaled(u, lam):
    return np.diff(np.pad(u, 1), 2) / H ** 2 + lam * np.exp(u)


def scaled(u, lam):
    return np.diff(np.pad(u, 1), 2) + (H * H) * lam * np.exp(u)


@pytest.mark.parametrize("jacobian", ["dense", "sparse"])
def test_the_stop_names_the_rounding_level_and_the_cure(jacobian):
    p = Problem(unscaled, N, jacobian=jacobian)
    b = continue_branch(p, np.zeros(N), 0.0, lam_range=(0.0, 4.0), max_steps=60)
    assert b.termination is Termination.CORRECTION_FAILED, b.message
    assert "rounding level" in b.message and "scale the residual" in b.message, b.message


def test_the_scaled_residual_reaches_the_fold():
    b = continue_branch(Problem(scaled, N), np.zeros(N), 0.0, lam_range=(0.0, 4.0), max_steps=60)
    assert len(b.folds) == 1 and abs(b.folds[0].lam - 3.5138) < 1e-3
