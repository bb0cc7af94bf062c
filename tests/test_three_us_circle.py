"""Acceptance: the 3-US on the circle (rho, z) = (10, 10), Section 4.3 / Fig. 4a.

Every solution is singular there (an architectural singularity); the diagram is
made of curves of singular points traced on the extended system.
"""

import numpy as np
import pytest

from flexkin.continuation import solve
from flexkin.continuation.errors import ConvergenceError
from flexkin.continuation import explore
from flexkin.models import ThreeUS, circle

R, ALPHA = 10.0, np.pi / 2
THIRD = 2 * np.pi / 3


def wrapped(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


def sinusoidal_start(phi):
    """All legs in the 'other' mode (the sinusoidal branch of Fig. 4a)."""
    th = phi + np.pi - THIRD * np.arange(3)
    t1 = np.pi / 2 + 2 * np.arctan(np.sin(th))
    return np.ravel(np.column_stack([t1, -th]))


@pytest.fixture(scope="module")
def problem():
    return ThreeUS(R, ALPHA).problem(circle(10.0, 10.0))


@pytest.fixture(scope="module")
def diagram(problem):
    return explore(problem, sinusoidal_start(0.3), 0.3, eps=1e-10)


def curves(dg):
    """Per curve (a closed loop made of pieces): dense samples of (u, phi)."""
    out = []
    for c in dg.meta["curves"]:
        out.append(np.vstack([dg.branches[i].sample(120)[1] for i in c["branches"]]))
    return out


def test_every_solution_is_singular(problem, diagram):
    """rank [R_u R_lam] = 5 at points of every curve (n = 6)."""
    for U in curves(diagram):
        for X in U[::40]:
            sv = np.linalg.svd(problem.jacobian_U(X)[1], compute_uv=False)
            assert sv[-1] <= 1e-8 * sv[0]
            # at the crossings (phi = k pi / 3) the rank drops further
            k = np.round(X[-1] / (np.pi / 3))
            if abs(X[-1] - k * np.pi / 3) > 0.05:
                assert sv[-2] > 1e-4 * sv[0]


def test_plain_newton_stalls_at_the_double_root(problem):
    """Newton at fixed phi on R alone reaches |R| <= 1e-12 only about sqrt(1e-12)
    away from the exact point (a double root); Newton on the extended system
    lands on it to rounding."""
    from flexkin.continuation.singular import solve_singular
    exact = sinusoidal_start(0.3)
    guess = exact + 1e-3 * np.array([1, -2, 1, 3, -1, 2])
    try:
        u = solve(problem, 0.3, guess)
        assert np.max(np.abs(u - exact)) > 1e-8
    except ConvergenceError:
        pass
    s = solve_singular(problem, 0.3, guess)
    assert np.max(np.abs(wrapped(s.u - exact))) < 1e-12


def test_closed_loops_traced_once(diagram):
    meta = diagram.meta["curves"]
    assert len(meta) == 8  # 2^3 combinations of the two leg modes
    for c in meta:
        assert c["closed"]
        shift = np.asarray(c["period_shift"])
        assert abs(shift[-1] - 2 * np.pi) < 1e-9  # one turn of the platform
    # no two curves are the same modulo 2 pi
    samples = curves(diagram)
    for i in range(len(samples)):
        for j in range(i + 1, len(samples)):
            a, b = samples[i], samples[j]
            d = np.max(np.abs(wrapped(a[:, None, :] - b[None, ::7, :])), axis=2)
            assert np.min(d, axis=0).max() > 1e-2


def test_residual_and_self_motion_found(problem, diagram):
    found = False
    for c in diagram.meta["curves"]:
        pieces = [diagram.branches[i] for i in c["branches"]]
        for b in pieces:
            for seg in b.branch.segments:
                if seg.end is None:  # cut at a crossing: not a corrected step end
                    continue
                assert np.max(np.abs(problem.residual_U(seg.end[b.columns]))) <= 1e-10
        U = np.vstack([b.sample(200)[1] for b in pieces])
        if np.max(np.abs(U[:, 0:6:2] - np.pi / 2)) <= 1e-8:
            found = True
            # t2i = phi + pi - 2 pi (i-1)/3 (mod 2 pi): linear in phi
            for leg in range(3):
                ref = U[:, -1] + np.pi - THIRD * leg
                assert np.max(np.abs(wrapped(U[:, 2 * leg + 1] - ref))) <= 1e-8
    assert found


def test_bifurcation_points(diagram):
    bps = diagram.bifurcation_points
    assert len(bps) == 24  # each of the 8 loops crosses 3 others, twice per turn
    phis = np.array([bp.lam for bp in bps])
    k = np.round(phis / (np.pi / 3))
    assert np.max(np.abs(phis - k * np.pi / 3)) <= 1e-10
    assert len(set(np.mod(k, 6).astype(int))) == 6  # the six points of Fig. 4a
    # the start curve (the sinusoidal branch) meets six of them
    start_curve = set(diagram.meta["curves"][0]["branches"])
    on_start = [bp for bp in bps if start_curve & set(bp.branches)]
    assert len(on_start) == 6
    assert sorted(np.mod(np.round([bp.lam / (np.pi / 3) for bp in on_start]), 6)) == [0, 1, 2, 3, 4, 5]


def mode_start(phi, modes):
    """A point of the curve with leg modes ``modes`` (0: self-motion, 1: sinusoidal)."""
    th = phi + np.pi - THIRD * np.arange(3)
    t1 = np.where(np.asarray(modes) == 0, np.pi / 2, np.pi / 2 + 2 * np.arctan(np.sin(th)))
    t2 = np.where(np.asarray(modes) == 0, th, -th)
    return np.ravel(np.column_stack([t1, t2]))


@pytest.mark.parametrize("eps", [1e-4, 1e-6, 1e-8])
def test_crossings_found_from_20_starts(problem, eps):
    """From 20 start points (every combination of leg modes, phi spread over the
    circle), the traced loop closes and its six crossings are located at
    phi = k pi / 3 to 1e-10."""
    from flexkin.continuation.singular import continue_singular
    for i in range(20):
        modes = [(i >> b) & 1 for b in range(3)]
        phi = 0.1 + 0.31 * i
        u0 = mode_start(phi, modes)
        assert np.max(np.abs(problem.residual(u0, phi))) < 1e-12
        curve = continue_singular(problem, u0, phi, 1, eps=eps)
        assert curve.closed, (i, eps, curve.termination)
        xs = curve.crossings(per_segment=4)
        phis = np.array([x["lam"] for x in xs])
        k = np.round(phis / (np.pi / 3))
        assert len(xs) == 6, (i, eps, phis)
        assert np.max(np.abs(phis - k * np.pi / 3)) <= 1e-10
        assert sorted(np.mod(k, 6).astype(int)) == [0, 1, 2, 3, 4, 5]


def test_every_curve_and_crossing_matches_the_closed_forms(diagram):
    """Each traced curve is one of the 2^3 leg-mode combinations of
    ThreeUS.gyration (to 1e-8 along the segments), and each crossing is a point
    where two of them meet (to 1e-10 in the state)."""
    import itertools
    m = ThreeUS(R, ALPHA)
    combos = list(itertools.product((0, 1), repeat=3))
    seen = set()
    for c in diagram.meta["curves"]:
        U = np.vstack([diagram.branches[i].sample(100)[1] for i in c["branches"]])
        errs = [np.max(np.abs(wrapped(U[:, :-1] - m.gyration(U[:, -1], md)))) for md in combos]
        k = int(np.argmin(errs))
        assert errs[k] <= 1e-8
        seen.add(combos[k])
    assert len(seen) == 8
    for bp in diagram.bifurcation_points:
        d = sorted(np.max(np.abs(wrapped(bp.U[:-1] - m.gyration(bp.lam, md)))) for md in combos)
        assert d[0] <= 1e-10 and d[1] <= 1e-10  # (at least) two curves meet there
