"""Workspace on a process pool (design.reachable): the same result as the serial run,
the phase timings, and the patched problems of the tape bank against fresh traces."""

import math

import numpy as np
import pytest

from flexkin.design import reachable as R
from flexkin.design.reachable import WorkspaceOptions, workspace
from flexkin.models import ThreeUS
from flexkin.models.paths import vertical


@pytest.fixture(scope="module")
def serial_and_parallel():
    # a thin sector, 3 azimuths, coarse rho grid with bisection: column jobs, cross-link
    # jobs, parts in both senses
    m = ThreeUS(10.0, math.pi / 2)
    dom = {"phi_range": (0.0, 0.06), "z_mirror": True, "multiplicity": 1}
    kw = dict(dphi=0.03, n_rho=2, rho_tol=6.0, n_free=8, n_heights=6, n_free_continued=4,
              n_heights_continued=3)
    a = workspace(m, WorkspaceOptions(workers=1, **kw), domain=dom)
    b = workspace(m, WorkspaceOptions(workers=2, **kw), domain=dom)
    return a, b


def test_parallel_run_equals_serial_run(serial_and_parallel):
    a, b = serial_and_parallel
    assert a.n_lines == b.n_lines >= 9
    assert [(ln.phi, ln.rho, ln.depth, ln.intervals) for ln in a.lines] == \
        [(ln.phi, ln.rho, ln.depth, ln.intervals) for ln in b.lines]
    assert [sorted(ln.links, key=repr) for ln in a.lines] == \
        [sorted(ln.links, key=repr) for ln in b.lines]
    assert a.volume == b.volume and a.volume_error == b.volume_error
    assert {p.sense for p in a.parts} == {"G", "assembly"}
    assert [p.to_dict() for p in a.parts] == [p.to_dict() for p in b.parts]


def test_phase_timings_cover_the_run(serial_and_parallel):
    for ws, workers in zip(serial_and_parallel, (1, 2)):
        t = ws.timings
        assert t["workers"] == workers
        phases = [t[k]["wall"] for k in ("setup", "axis", "pool", "parts")]
        assert min(phases) >= 0.0 and sum(phases) <= ws.seconds * (1 + 1e-9) + 1e-6
        assert 0.0 <= t["pool_start"]["wall"] <= t["pool"]["wall"]
        # every azimuth was one column job, every pair of consecutive azimuths one job
        n_phi = len(ws.phis)
        assert t["columns"]["jobs"] == n_phi and t["cross"]["jobs"] == n_phi - 1
        for key in ("columns", "cross"):
            assert 0.0 < t[key]["busy"] <= t[key]["span"] * workers + 1e-6
            assert t[key]["span"] <= t["pool"]["wall"] + 1e-3
        assert len(t["jobs"]) == n_phi + n_phi - 1
        assert sum(c for _, _, _, c in t["jobs"]) == pytest.approx(
            t["columns"]["cpu"] + t["cross"]["cpu"], rel=1e-12)
        # the jobs ran inside the pool phase, side by side at most `workers` at a time
        assert t["columns"]["busy"] + t["cross"]["busy"] <= workers * t["pool"]["wall"] + 1e-3


@pytest.mark.parametrize("rho, phi", [(3.0, 0.4), (0.0, 0.0), (7.5, math.pi / 3)])
def test_patched_vertical_problem_is_the_traced_one(rho, phi):
    m = ThreeUS(10.0, math.pi / 2)
    solver = R._LineSolver(m, WorkspaceOptions(), True, m.L, (-1.1 * m.L, 1.1 * m.L))
    p = solver.vertical_problem(rho, phi)
    q = m.problem(vertical(rho, phi))
    assert solver.bank.templates["vertical"][1] is not None  # the tape was patched
    assert p.name == q.name and dict(p.params) == dict(q.params)
    rng = np.random.default_rng(1)
    for _ in range(3):
        u, z = rng.uniform(-np.pi, np.pi, 6), rng.uniform(-5, 5)
        assert np.array_equal(p.residual(u, z), q.residual(u, z))
        for x, y in zip(p.jacobian_U(np.append(u, z)), q.jacobian_U(np.append(u, z))):
            assert np.array_equal(x, y)
        coeffs = rng.normal(size=(8, 7))
        assert np.array_equal(p.series(coeffs), q.series(coeffs))


def test_patched_segment_problem_is_the_traced_one():
    m = ThreeUS(10.0, math.pi / 2)
    solver = R._LineSolver(m, WorkspaceOptions(), True, m.L, (-1.1 * m.L, 1.1 * m.L))
    lines = [R.Line(phi=0.2, rho=4.0, intervals=[], components=[]),
             R.Line(phi=0.25, rho=4.0, intervals=[], components=[]),
             R.Line(phi=0.0, rho=0.0, intervals=[], components=[])]
    rng = np.random.default_rng(2)
    for a, b in ((lines[0], lines[1]), (lines[2], lines[0]), (lines[1], lines[2])):
        z = float(rng.uniform(0, 10))
        p = solver.segment_problem(a, b, z)
        q = m.problem(R._segment(a, b, z))
        assert solver.bank.templates["segment"][1] is not None
        for s in (0.0, 0.37, 1.0):
            u = rng.uniform(-np.pi, np.pi, 6)
            assert np.array_equal(p.residual(u, s), q.residual(u, s))
            for x, y in zip(p.jacobian_U(np.append(u, s)), q.jacobian_U(np.append(u, s))):
                assert np.array_equal(x, y)


def test_bank_traces_afresh_a_model_with_its_own_problem():
    class _OwnProblem(ThreeUS):
        def problem(self, path):
            return super().problem(path)

    m = _OwnProblem(10.0, math.pi / 2)
    bank = R._ProblemBank(m)
    assert not bank.enabled
    p = bank.problem("vertical", R._vertical_family, (1.0, 2.0))
    assert "vertical" not in bank.templates and p.n == 6


def test_first_state_at_a_height_is_the_first_of_at_lam():
    # the probes of a curve: the first state of the branch at z in pseudo-arc-length, as
    # Branch.at_lam finds them all (the same root finding, stopped at the first root)
    from flexkin.continuation import explore, solve

    m = ThreeUS(10.0, math.pi / 2)
    problem = m.problem(vertical(5.0, 0.5))
    seeds = R._LineSolver(m, WorkspaceOptions(), True, m.L,
                          (-1.1 * m.L, 1.1 * m.L)).seeds(0.5, 5.0)
    z, u = seeds[0]
    dg = explore(problem, solve(problem, z, u, tol=1e-11), z, lam_range=(-1.1 * m.L, 1.1 * m.L))
    checked = 0
    for b in dg.branches:
        br = b.branch
        for lam in np.linspace(-m.L, m.L, 23):
            all_u = br.at_lam(float(lam))
            first = R._first_at_lam(br, float(lam))
            if len(all_u):
                assert np.array_equal(first, all_u[0])
                checked += 1
            else:
                assert first is None
    assert checked >= 5
