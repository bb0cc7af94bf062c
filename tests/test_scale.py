"""The beam at scale (issue 10, item 2 for N up to 1,000): the moment form (dense Jacobian)
and the energy form (tridiagonal) on a post-buckled branch against the elastica.

The two forms are the same discrete equations written differently (their consecutive
differences, ``tests/test_models_beam.py``), so along the branch from ``P = 1.1 P_E``
their states at given loads agree to rounding (``1e-13 N^2``: the refinement's residual
tolerance times the condition of the Jacobian); the tip deflection approaches the
elastica's closed form (:meth:`Beam.elastica`, elliptic integrals) at second order in
``1 / N``: the test asserts the error at ``N`` against ``N / 2`` (ratio 4 within 2 %)
and ``error x N^2 <= 0.7`` (the bound of ``tests/test_models_beam.py``).

Both engines are tested: ``jacobian="dense"`` and ``jacobian="sparse"`` (the sparse engine
of issue 10; ``"auto"`` picks it from N = 200).
"""

import numpy as np
import pytest

from flexkin.continuation import Problem, continue_branch, solve
from flexkin.models import Beam

P_RATIOS = np.array([1.1, 1.3, 1.5, 1.7, 1.9])
ENGINES = ["dense", "sparse"]


def beam_problem(b: Beam, engine: str) -> Problem:
    p = b.problem().with_jacobian(engine)
    assert p.sparse == (engine == "sparse")
    return p


def branch_states(N: int, form: str, engine: str):
    """States at ``P_RATIOS * P_E`` on the positive post-buckled branch (refined by Newton)."""
    b = Beam(N, form=form)
    p = beam_problem(b, engine)
    P0 = 1.1 * b.euler_load()
    alpha = float(b.elastica(P0)["alpha"])
    u0 = solve(p, P0, alpha * np.sin(np.pi * (np.arange(N) + 0.5) / (2 * N)))
    br = continue_branch(p, u0, P0, lam_range=(P0 * (1 - 1e-9), 2.0 * b.euler_load()))
    if br.tangent(0.0)[-1] < 0:
        br = continue_branch(p, u0, P0, -1, lam_range=(P0 * (1 - 1e-9), 2.0 * b.euler_load()))
    states = []
    for P in P_RATIOS * b.euler_load():
        (u,) = br.at_lam(P, refine=True)
        states.append(u)
    return b, np.array(states)


def deflection_error(b: Beam, states) -> float:
    delta = b.tip(states)[1]
    return float(np.max(np.abs(delta - b.elastica(P_RATIOS * b.euler_load())["delta"])))


def check(N: int, engine: str):
    b, energy = branch_states(N, "energy", engine)
    _, moment = branch_states(N, "moment", engine)
    # the same discrete solutions, each refined by Newton to |R| <= 1e-13: they agree to that
    # times the Jacobian's condition (~ N^2; measured 1.7e-8 at N = 1000)
    tol = 1e-13 * N * N
    assert np.max(np.abs(energy - moment)) <= tol
    assert np.all(energy[:, -1] > 0)  # the positive branch
    e_half = deflection_error(*branch_states(N // 2, "energy", engine))
    e = deflection_error(b, energy)
    assert abs(e_half / e / 4.0 - 1.0) <= 0.02, (e_half, e)
    assert e * N * N <= 0.7
    assert abs(deflection_error(b, moment) - e) <= tol


@pytest.mark.parametrize("engine", ENGINES)
def test_moment_and_energy_forms_against_the_elastica(engine):
    check(100, engine)


@pytest.mark.slow
@pytest.mark.parametrize("engine", ENGINES)
def test_moment_and_energy_forms_against_the_elastica_at_N_1000(engine):
    check(1000, engine)
