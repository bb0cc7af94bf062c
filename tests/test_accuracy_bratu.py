"""A fold that did not converge is not a fold (1-D Bratu, n = 10 second differences).

``u'' + lam exp(u) = 0``, ``u(0) = u(1) = 0``, traced from ``u = 0, lam = 0``: up to
the fold, then along the upper branch, which runs off to ``u -> infinity`` as
``lam -> 0``. The fold is checked against an independent solve of the extended
system ``[R; J v; |v|^2 - 1] = 0`` by ``scipy.optimize.fsolve``."""

import numpy as np
import pytest
from scipy.optimize import fsolve

from flexkin.continuation import Problem, Termination, continue_branch

N = 10
H = 1.0 / (N + 1)
A = (np.diag(-2.0 * np.ones(N)) + np.diag(np.ones(N - 1), 1) + np.diag(np.ones(N - 1), -1)) / H ** 2


def bratu_loop(u, lam):
    """Second differences written as an explicit loop with boundary zeros."""
    out = []
    for i in range(N):
        left = u[i - 1] if i > 0 else 0.0
        right = u[i + 1] if i < N - 1 else 0.0
        out.append((left - 2.0 * u[i] + right) / H ** 2 + lam * np.exp(u[i]))
    return out


def bratu_matrix(u, lam):
    return A @ u + lam * np.exp(u)


def extended_fold():
    """(u, lam) of the fold from fsolve on [A u + lam e^u; (A + lam diag e^u) v; |v|^2 - 1],
    started from the continuous problem's fold (lam ~ 3.51, u_max ~ 1.19)."""
    x = np.arange(1, N + 1) * H

    def F(z):
        u, v, lam = z[:N], z[N:2 * N], z[-1]
        J = A + lam * np.diag(np.exp(u))
        return np.concatenate([A @ u + lam * np.exp(u), J @ v, [v @ v - 1.0]])

    v0 = np.sin(np.pi * x)
    z0 = np.concatenate([1.19 * np.sin(np.pi * x), v0 / np.linalg.norm(v0), [3.51]])
    z, info, ier, msg = fsolve(F, z0, full_output=True, xtol=1e-13)
    assert ier in (1, 3), msg  # 3: converged to the limit of double precision
    assert np.max(np.abs(F(z))) < 1e-10
    return z[:N], z[-1]


@pytest.fixture(scope="module")
def reference():
    return extended_fold()


@pytest.mark.parametrize("residual", [bratu_loop, bratu_matrix])
@pytest.mark.parametrize("bound", ["default", None])
def test_only_the_true_fold_is_listed(residual, bound, reference):
    u_ref, lam_ref = reference
    assert abs(lam_ref - 3.4986839365868) < 1e-12  # (the value quoted in the issue)
    kw = {} if bound == "default" else {"residual_tol": None}
    b = continue_branch(Problem(residual, N), np.zeros(N), 0.0, **kw)
    folds = b.folds
    assert len(folds) == 1
    f = folds[0]
    assert f.info["converged"] is True
    assert abs(f.lam - lam_ref) <= 1e-12
    assert np.max(np.abs(f.u - u_ref)) <= 1e-9
    assert all(p.kind != "fold" or p.info["converged"] for p in b.special_points)
    for q in b.rejected:  # what was dropped, if anything, is kept apart and says why
        assert q.kind == "fold candidate" and q.info["converged"] is False and q.info["reason"]


@pytest.mark.parametrize("residual", [bratu_loop, bratu_matrix])
def test_the_stop_says_the_branch_runs_off(residual):
    """The upper branch runs off to u -> infinity: no singular point is reached there."""
    b = continue_branch(Problem(residual, N), np.zeros(N), 0.0, residual_tol=None)
    assert b.termination is Termination.BADLY_SCALED, b.message
    assert "not a singular point" in b.message and "runs off towards infinity" in b.message
    assert np.max(b.end[:-1]) > 30.0 and 0.0 < b.end[-1] < 1e-10
    b = continue_branch(Problem(residual, N), np.zeros(N), 0.0)
    assert b.termination is Termination.BADLY_SCALED, b.message
    assert "not a singular point" in b.message

