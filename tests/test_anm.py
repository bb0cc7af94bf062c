"""The ANM continuer on problems with exact solutions."""

import json

import numpy as np
import pytest

from flexkin.continuation import (ANMContinuer, ANMOptions, Problem, Termination, continue_branch,
                          solve)


def circle_problem():
    return Problem(lambda u, lam: [u[0] ** 2 + lam ** 2 - 1.0], 1, lam_name="lam")


def test_circle_is_closed_and_folds_are_exact():
    b = continue_branch(circle_problem(), [1.0], 0.0, lam_range=(-2, 2))
    assert b.termination is Termination.CLOSED
    lams = sorted(f.lam for f in b.folds)
    assert len(lams) == 2
    assert abs(lams[0] + 1) < 1e-12 and abs(lams[1] - 1) < 1e-12
    for f in b.folds:
        assert abs(f.u[0]) < 1e-7  # u = sqrt(1 - lam^2) is flat only to sqrt accuracy
        assert f.info["converged"]
    # the closed curve passes through all four quadrants exactly once
    s, U = b.sample(400)
    assert np.all(np.abs(U[:, 0] ** 2 + U[:, 1] ** 2 - 1) < 1e-5)
    angles = np.unwrap(np.arctan2(U[:, 1], U[:, 0]))
    assert abs(abs(angles[-1] - angles[0]) - 2 * np.pi) < 1e-6


def test_at_lam_returns_every_state():
    b = continue_branch(circle_problem(), [1.0], 0.0, lam_range=(-2, 2), eps=1e-10)
    u = b.at_lam(0.5)
    assert u.shape == (2, 1)
    assert np.allclose(np.sort(u[:, 0]), [-np.sqrt(0.75), np.sqrt(0.75)], atol=1e-8)
    u_ref = b.at_lam(0.5, refine=True)
    assert np.allclose(np.sort(u_ref[:, 0]), [-np.sqrt(0.75), np.sqrt(0.75)], atol=1e-13)
    assert b.at_lam(1.5).shape == (0, 1)


def test_series_error_order():
    """The residual along one segment grows like a^(K+1)."""
    p = Problem(lambda u, lam: [u[0] ** 3 + u[0] - lam, np.sin(u[1]) - u[0]], 2)
    for K in (4, 6):
        c = ANMContinuer(p, [0.0, 0.0], 0.0, options=ANMOptions(order=K, eps=1e-6))
        seg = c.step()
        a = 0.05
        r1 = np.max(np.abs(p.residual_U(seg(a))))
        r2 = np.max(np.abs(p.residual_U(seg(a / 2))))
        assert r1 > 0 and r2 > 0
        ratio = np.log2(r1 / r2)
        assert abs(ratio - (K + 1)) < 0.3, ratio


def test_step_ends_are_corrected_to_tolerance():
    p = Problem(lambda u, lam: [u[0] - np.sin(lam) * np.exp(u[1]), u[1] ** 2 + u[1] - lam], 2)
    b = continue_branch(p, [0.0, 0.0], 0.0, lam_range=(-1, 3), eps=1e-6, tol=1e-10)
    assert b.termination is Termination.LAM_RANGE
    for seg in b.segments:
        assert np.max(np.abs(p.residual_U(seg.start))) <= 1e-10
    assert abs(b.end[-1] - 3.0) < 1e-14
    assert np.max(np.abs(p.residual_U(b.end))) <= 1e-10


def test_branch_matches_explicit_solution_between_step_ends():
    p = Problem(lambda u, lam: [u[0] - np.sin(lam) - 0.1 * lam ** 3], 1)
    b = continue_branch(p, [0.0], 0.0, lam_range=(-1, 4), eps=1e-10)
    s, U = b.sample(300)
    err = np.max(np.abs(U[:, 0] - np.sin(U[:, 1]) - 0.1 * U[:, 1] ** 3))
    assert err < 1e-8


def test_events_and_extrema():
    g = lambda u, lam: u[0] - 0.5  # noqa: E731
    b = continue_branch(circle_problem(), [1.0], 0.0, lam_range=(-2, 2), events=[g])
    ev = b.events
    assert len(ev) == 2
    assert np.allclose(sorted(e.lam for e in ev), [-np.sqrt(0.75), np.sqrt(0.75)], atol=1e-12)
    ext = b.turning_points(0)
    assert sorted(round(e.lam, 10) + 0.0 for e in ext) == [0.0, 0.0]
    assert sorted(np.round([e.u[0] for e in ext], 10)) == [-1.0, 1.0]


def test_iterator_state_and_stops():
    p = Problem(lambda u, lam: [u[0] - lam ** 2], 1)
    cont = ANMContinuer(p, [0.0], 0.0, options=ANMOptions(max_steps=3, max_step=0.1))
    segs = list(cont)
    assert len(segs) == 3
    assert cont.state.termination is Termination.MAX_STEPS
    assert cont.state.step == 3 and np.isclose(cont.state.s, 0.3)
    # box stop, exactly on the bound
    b = continue_branch(p, [0.0], 0.0, box=([-1.0], [2.0]), max_step=0.7)
    assert b.termination is Termination.BOX
    assert abs(b.end[0] - 2.0) < 1e-12
    # callback stop
    b = continue_branch(p, [0.0], 0.0, max_step=0.1, callback=lambda seg, c: c.state.step < 2)
    assert b.termination is Termination.CALLBACK and len(b) == 2


def test_direction_and_tables():
    p = Problem(lambda u, lam: [u[0] - lam], 1, state_names=["x"], lam_name="mu")
    up = continue_branch(p, [0.0], 0.0, direction=1, lam_range=(-1, 1))
    down = continue_branch(p, [0.0], 0.0, direction=-1, lam_range=(-1, 1))
    assert up.end[-1] == pytest.approx(1.0) and down.end[-1] == pytest.approx(-1.0)
    df = up.to_frame()
    assert list(df.columns) == ["segment", "s", "x", "mu"]
    assert np.allclose(df["x"], df["mu"])
    d = up.to_dict(samples=11)
    json.dumps(d)
    assert d["termination"] == "LAM_RANGE" and len(d["samples"]["x"]) == 11


def test_solve_converges_quadratically_to_the_root():
    p = Problem(lambda u, lam: [u[0] ** 2 - lam, u[1] - u[0] * u[1] ** 3 - 0.5], 2)
    u = solve(p, 4.0, [1.5, 0.5])
    assert abs(u[0] - 2.0) < 1e-14
    assert abs(u[1] - 2 * u[1] ** 3 - 0.5) < 1e-12
