"""Reachable workspace (design.reachable): symmetry declaration, line intervals
against an independent brute force, volume and parts."""

import math

import numpy as np
import pytest

from flexkin.design.reachable import (WorkspaceOptions, check_symmetry, compute_line,
                                      reachable_bruteforce, workspace)
from flexkin.errors import InputError, NumericalError
from flexkin.models import ThreeUS
from flexkin.models.base import Symmetry


class _NoSymmetry(ThreeUS):
    def symmetry(self):
        return None


class _WrongSymmetry(ThreeUS):
    """Declares the rotation by pi/2 (not a symmetry of the 3-US)."""

    def symmetry(self):
        c, s = 0.0, 1.0
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return Symmetry(phi_range=(0.0, math.pi / 2), z_mirror=False,
                        matrices=(np.eye(3), Rz, Rz @ Rz, Rz @ Rz @ Rz))


def test_three_us_declares_twelve_symmetries():
    sym = ThreeUS().symmetry()
    assert sym.multiplicity == 12
    assert sym.phi_range == pytest.approx((0.0, math.pi / 3))
    assert sym.z_mirror
    # the images of a point of the domain's interior are 12 distinct points
    imgs = sym.images([3.0, 1.0, 2.0])
    assert len({tuple(np.round(p, 9)) for p in imgs}) == 12


def test_symmetry_checked_numerically():
    assert check_symmetry(ThreeUS(), n_points=3) == 3


def test_wrong_symmetry_is_detected():
    with pytest.raises(NumericalError, match="symmetry fails"):
        check_symmetry(_WrongSymmetry(), n_points=8, seed=2)


def test_no_symmetry_needs_a_domain():
    with pytest.raises(InputError, match="declares no symmetry"):
        workspace(_NoSymmetry())
    with pytest.raises(InputError, match="declares no symmetry"):
        check_symmetry(_NoSymmetry())


def test_options_validated():
    with pytest.raises(InputError, match="`n_rho`"):
        WorkspaceOptions(n_rho=1)
    with pytest.raises(InputError, match="`dphi`"):
        WorkspaceOptions(dphi=-1.0)
    with pytest.raises(InputError, match="resolves nothing"):
        workspace(ThreeUS(), WorkspaceOptions(dphi=2.0))


def test_axis_line_reaches_L_exactly():
    # on the axis the screw motion turns at z = L (Appendix B): the interval end is
    # that fold, located on the Taylor segments
    m = ThreeUS(10.0, math.pi / 2)
    ln = compute_line(m, 0.0, 0.0)
    assert len(ln.intervals) == 1
    lo, hi = ln.intervals[0]
    assert lo == 0.0
    assert abs(hi - m.L) < 1e-8
    assert not ln.failures


def _compare_with_bruteforce(m, lines, n_z, n_starts, band):
    zs = np.linspace(0.03, m.L - 0.03, n_z)
    for phi, rho in lines:
        ln = compute_line(m, phi, rho)
        P = np.array([[rho * math.cos(phi), rho * math.sin(phi), z] for z in zs])
        bf = reachable_bruteforce(m, P, n_starts=n_starts, seed=7)
        for z, found in zip(zs, bf):
            d_in = max((min(z - lo, hi - z) for lo, hi in ln.intervals), default=-math.inf)
            if found:  # every point the brute force reaches is in a computed interval
                assert d_in >= -1e-6, (phi, rho, z, ln.intervals)
            elif d_in > band:  # and points well inside an interval are solvable
                pytest.fail(f"z = {z} inside {ln.intervals} at (phi, rho) = ({phi}, {rho}) "
                            "but the brute force finds no solution")


def test_lines_match_bruteforce_quick():
    m = ThreeUS(10.0, math.pi / 2)
    _compare_with_bruteforce(m, [(0.5, 5.0), (0.15, 8.0), (0.9, 10.0)], 16, 120, 0.02)


@pytest.mark.slow
@pytest.mark.parametrize("alpha", [math.pi / 2, 2 * math.pi / 3])
def test_lines_match_bruteforce_grid(alpha):
    m = ThreeUS(10.0, alpha)
    rmax = 1.2 * m.L
    lines = [(phi, rho) for phi in (0.05, 0.5, 1.0) for rho in np.linspace(0.7, rmax, 6)]
    _compare_with_bruteforce(m, lines, 30, 200, 0.02)


@pytest.fixture(scope="module")
def small_workspace():
    m = ThreeUS(10.0, math.pi / 2)
    dom = {"phi_range": (0.0, 0.05), "z_mirror": True, "multiplicity": 1}
    return m, workspace(m, WorkspaceOptions(dphi=0.05, n_rho=3, rho_tol=4.0), domain=dom)


def test_small_workspace_invariants(small_workspace):
    # a thin sector on a coarse grid: the G parts partition the volume, the upper
    # part holds the axis fold z = L, the empty far lines are really empty
    m, ws = small_workspace
    assert not ws.empty and ws.n_lines >= 8
    assert abs(ws.z_max - m.L) < 1e-8 and ws.z_max_at[1] == 0.0
    g = [p for p in ws.parts if p.sense == "G"]
    assert sum(p.volume for p in g) == pytest.approx(ws.volume, rel=1e-12)
    assert sum(p.upper for p in g) == 1
    upper = next(p for p in g if p.upper)
    assert upper.z_max == pytest.approx(m.L, abs=1e-8)
    for p in ws.parts:
        assert 0.0 <= p.volume <= ws.volume * (1 + 1e-12)
    # beyond rho_max every line is empty; the brute force agrees at the far node
    far = max(ln.rho for ln in ws.lines)
    assert ws.rho_max < far
    P = [[far, 0.0, z] for z in np.linspace(0.0, m.L, 8)]
    assert not reachable_bruteforce(m, P, n_starts=60).any()
    d = ws.to_dict()
    for key in ("volume", "volume_error", "z_max", "rho_max", "rho_max_at", "n_lines",
                "seconds", "parts"):
        assert key in d


def test_every_part_has_a_verified_typical_pose(small_workspace):
    # each part, in both senses, carries a configuration inside it: checked here from the
    # leg-tip geometry (not the closed-loop residual code): the three platform sides are
    # sqrt(3) R and the tips' centroid is the pose's G, on one of the part's lines with z
    # inside the part's interval there
    m, ws = small_workspace
    assert {p.sense for p in ws.parts} == {"G", "assembly"}
    for p in ws.parts:
        q = p.pose
        assert q is not None, p.pose_failure
        B = m.leg_tips(q.state)
        sides = [np.linalg.norm(B[i] - B[j]) for i, j in ((0, 1), (1, 2), (0, 2))]
        assert np.allclose(sides, math.sqrt(3.0) * m.R, atol=1e-9)
        assert np.allclose(B.mean(axis=0), q.G, atol=1e-9)
        assert np.allclose(q.G, [q.rho * math.cos(q.phi), q.rho * math.sin(q.phi), q.z],
                           atol=1e-12)
        assert any(key == (q.phi, q.rho) and iv[0] - 1e-12 <= q.z <= iv[1] + 1e-12
                   for key, iv in p.members)
        assert q.residual <= 1e-9 and np.all(np.abs(q.state) <= math.pi)
        d = p.to_dict()["pose"]
        assert set(d) >= {"phi", "rho", "z", "G", "u", "residual"} and len(d["u"]) == 6
    # the upper part's pose is a configuration of the upper part, not of a lower one
    g = [p for p in ws.parts if p.sense == "G"]
    for p in g:
        others = [o for o in g if o is not p]
        key = (p.pose.phi, p.pose.rho)
        assert not any(k == key and iv[0] <= p.pose.z <= iv[1]
                       for o in others for k, iv in o.members)


@pytest.mark.slow
def test_volume_against_monte_carlo_bruteforce():
    # Monte Carlo volume of the fundamental domain by brute-force reachability (no
    # continuation), compared within 3 sigma + the workspace's own error estimate
    m = ThreeUS(10.0, math.pi / 2)
    ws = workspace(m, WorkspaceOptions(dphi=math.radians(10), workers=2))
    rng = np.random.default_rng(5)
    N, rmax, zmax = 3000, 13.2, m.L
    r = rmax * np.sqrt(rng.uniform(0, 1, N))
    ph = rng.uniform(0, math.pi / 3, N)
    z = rng.uniform(0, zmax, N)
    P = np.stack([r * np.cos(ph), r * np.sin(ph), z], -1)
    hit = reachable_bruteforce(m, P, n_starts=80, seed=9)
    box = 12 * (math.pi / 3) / 2 * rmax ** 2 * zmax
    p = hit.mean()
    V_mc, sd = box * p, box * math.sqrt(p * (1 - p) / N)
    assert abs(ws.volume - V_mc) <= 3 * sd + ws.volume_error


@pytest.mark.slow
def test_parallel_equals_serial():
    # lines are seeded from a per-line random stream: the process pool gives the
    # serial result exactly
    m = ThreeUS(10.0, math.pi / 2)
    dom = {"phi_range": (0.0, 0.04), "z_mirror": True, "multiplicity": 1}
    kw = dict(dphi=0.02, n_rho=2, rho_tol=6.0)
    a = workspace(m, WorkspaceOptions(workers=1, **kw), domain=dom)
    b = workspace(m, WorkspaceOptions(workers=2, **kw), domain=dom)
    assert a.n_lines == b.n_lines >= 6
    assert [(ln.phi, ln.rho, ln.intervals) for ln in a.lines] == \
        [(ln.phi, ln.rho, ln.intervals) for ln in b.lines]
    assert a.volume == b.volume and a.volume_error == b.volume_error
    assert [p.to_dict() for p in a.parts] == [p.to_dict() for p in b.parts]


class _Unassemblable(ThreeUS):
    """The platform side asked 1000 R longer than it is: no configuration exists."""

    def constraints(self, u, X):
        r = super().constraints(u, X)
        r[0] = r[0] - 1000.0 * self.R
        return r


def test_empty_workspace_is_flagged():
    # no point is reachable: the result says so (empty, no parts), its volume 0 is not
    # presented as a measurement
    opts = WorkspaceOptions(dphi=math.radians(30), n_rho=2, rho_tol=12.0, n_free=8,
                            n_heights=4)
    ws = workspace(_Unassemblable(), opts)
    assert ws.empty and ws.volume == 0.0 and ws.parts == []
    assert all(not ln.intervals for ln in ws.lines)
    assert ws.to_dict()["empty"] is True
    from flexkin.design.reachable_scan import _summary

    pt = _summary(ws, 1.0, 0.01, 2)
    assert pt.empty and not any(pt.exists.values()) and pt.fraction("G") == 0.0


def test_leg_flips_keep_the_leg_tips():
    # (t1, t2) -> (t1 + 2 atan2(L2 sin t2, L1), -t2) reaches the same tip, for every leg
    rng = np.random.default_rng(3)
    for alpha in (0.7, math.pi / 2, 2.5, 4.1):
        m = ThreeUS(10.0, alpha)
        u = rng.uniform(-3.0, 3.0, 6)
        twins = m.same_output_states(u)
        assert twins.shape == (7, 6)
        for v in twins:
            assert np.allclose(m.leg_tips(v), m.leg_tips(u), atol=1e-12)
            assert not np.allclose(v, u)


def test_twins_skip_copies_not_intervals():
    # the line (0.4, 5) holds 8 curves, pairwise leg flips and mirror images of each
    # other: exploring one per family gives the same intervals with fewer explorations
    m = ThreeUS(10.0, math.pi / 2)
    a = compute_line(m, 0.4, 5.0, WorkspaceOptions(twins=False))
    b = compute_line(m, 0.4, 5.0)
    assert len(b.components) < len(a.components)
    assert len(a.intervals) == len(b.intervals) == 2
    for (a0, a1), (b0, b1) in zip(a.intervals, b.intervals):
        assert a0 == pytest.approx(b0, abs=1e-9) and a1 == pytest.approx(b1, abs=1e-9)


def _synthetic_line(phi0):
    """A stand-in for the line solver with a known reachable set: z in [0, 1] for
    rho <= 6 at every azimuth, and an island z in [2, 3] for 7.5 <= rho <= 10.5 at phi < phi0 (around the
    uniform rho node 9.05 of the 3-US's grid below)
    (the inner integral jumps at phi0)."""
    from flexkin.design.reachable import Component, Line

    def line(self, phi, rho, neighbour_probes=(), depth=0, keep_samples=False, seeds=None):
        iv = []
        if rho <= 6.0:
            iv.append((0.0, 1.0))
        if 7.5 <= rho <= 10.5 and phi < phi0:
            iv.append((2.0, 3.0))
        return Line(phi=float(phi), rho=float(rho), intervals=list(iv),
                    components=[Component(z_lo=lo, z_hi=hi) for lo, hi in iv], depth=depth)

    return line


def test_phi_bisection_resolves_a_jump_of_the_inner_integral(monkeypatch):
    # a synthetic reachable set whose volume is known in closed form: the uniform
    # trapezoid in phi is first order at the jump, the phi bisection puts azimuths
    # only in the cell holding it and cuts the error by 2 per level
    from flexkin.design import reachable

    phi0 = 0.3
    monkeypatch.setattr(reachable._LineSolver, "line", _synthetic_line(phi0))
    monkeypatch.setattr(reachable._LineSolver, "seeds_many", lambda self, specs: [[]] * len(specs))
    exact = 36.0 / 2 + phi0 * (10.5 ** 2 - 7.5 ** 2) / 2
    dom = {"phi_range": (0.0, 1.0), "z_mirror": True, "multiplicity": 1}
    m = ThreeUS(10.0, math.pi / 2)
    kw = dict(dphi=0.25, n_rho=8, rho_tol=1e-4)
    uni = workspace(m, WorkspaceOptions(**kw), domain=dom)
    ada = workspace(m, WorkspaceOptions(phi_levels=4, **kw), domain=dom)
    e_uni, e_ada = abs(uni.volume - exact), abs(ada.volume - exact)
    # the jump 27 at 0.075 from the cell's middle: the uniform error is 27 * 0.075
    assert e_uni == pytest.approx(27 * 0.075, abs=0.02)
    assert e_ada <= 27 * 0.25 / 2 ** 4 / 2 + 0.02 and e_ada < e_uni / 5
    new = sorted({ln.phi for ln in ada.lines if ln.phi_depth > 0})
    assert len(new) == 4 and all(0.25 < p < 0.5 for p in new)
    assert ada.volume_error >= e_ada
    # the island is a separate G part, of its own volume
    g = sorted((p for p in ada.parts if p.sense == "G"), key=lambda p: p.volume)
    assert len(g) == 2 and g[0].z_min == 2.0
    assert g[0].volume == pytest.approx(phi0 * 27, abs=0.3)


def test_azimuth_neighbours_by_overlapping_rho_cells():
    # a line of a finer rho bisection is the neighbour of the coarse lines beside it;
    # on equal grids only lines of equal radius are neighbours
    from flexkin.design.reachable import Line, _azimuth_pairs

    def col(phi, rhos):
        return [Line(phi=phi, rho=r, intervals=[], components=[]) for r in rhos]

    a, b = col(0.0, [0.0, 1.0, 2.0]), col(0.1, [0.0, 1.0, 2.0])
    assert [(x.rho, y.rho) for x, y in _azimuth_pairs(a, b)] == [(0, 0), (1, 1), (2, 2)]
    c = col(0.1, [0.0, 0.5, 1.0, 2.0])
    got = {(x.rho, y.rho) for x, y in _azimuth_pairs(a, c)}
    assert got == {(0, 0), (0, 0.5), (1, 0.5), (1, 1), (2, 2)}


def test_batched_seeds_are_the_seeds_of_each_line():
    # the multi-start of many lines in one vectorised call gives each line the seeds of
    # its own call (each guess is driven independently, from the line's own stream)
    from flexkin.design.reachable import _LineSolver

    m = ThreeUS(10.0, math.pi / 2)
    opts = WorkspaceOptions(n_free=6, n_heights=4, n_free_continued=3, n_heights_continued=2)
    solver = _LineSolver(m, opts, True, m.L, (-1.1 * m.L, 1.1 * m.L))
    specs = [(0.3, 4.0, False), (0.3, 4.0, True), (0.7, 9.5, True), (0.1, 30.0, False)]
    batch = solver.seeds_many(specs)
    assert any(batch) and batch[3] == []  # rho = 30 is out of reach
    for spec, got in zip(specs, batch):
        one = solver.seeds_many([spec])[0]
        assert len(one) == len(got)
        for (z1, u1), (z2, u2) in zip(one, got):
            assert z1 == pytest.approx(z2, abs=1e-12) and np.allclose(u1, u2, atol=1e-10)
        for z, u in got:  # and they are solutions
            X = [spec[1] * math.cos(spec[0]), spec[1] * math.sin(spec[0]), z]
            assert np.linalg.norm(m.constraints(list(u), X)) <= 1e-8
