"""The workspace scan over a parameter (design.reachable_scan): bisection on a known
transition, the ranges assembled from a scan, the alpha <-> 2 pi - alpha symmetry of the
3-US, a cheap real scan (quick) and a real coarse scan (slow)."""

import math

import numpy as np
import pytest

import flexkin.design.reachable_scan as rs
from flexkin.design.reachable import WorkspaceOptions, compute_line
from flexkin.design.reachable_scan import (ScanPoint, bisect_predicate, predicate_agreement,
                                           scan_workspace)
from flexkin.errors import InputError
from flexkin.models import ThreeUS


def test_bisection_brackets_a_known_transition():
    x0 = 0.3721

    def pred(x):
        return x > x0, None

    (lo, hi), infos = bisect_predicate(pred, 0.0, 1.0, 1e-3)
    assert lo <= x0 < hi and hi - lo <= 1e-3
    # two end evaluations + ceil(log2(1 / 1e-3)) = 10 halvings
    assert len(infos) == 2 + 10
    (lo, hi), infos = bisect_predicate(pred, 0.0, 1.0, 1e-3, pa=False, pb=True)
    assert len(infos) == 10
    # a decreasing predicate works the same way
    (lo, hi), _ = bisect_predicate(lambda x: (x < x0, None), 0.0, 1.0, 1e-4)
    assert lo < x0 <= hi and hi - lo <= 1e-4


def test_bisection_rejects_bad_input():
    with pytest.raises(InputError, match="both ends"):
        bisect_predicate(lambda x: (True, None), 0.0, 1.0, 0.1)
    with pytest.raises(InputError, match="a < b"):
        bisect_predicate(lambda x: (x > 0.5, None), 1.0, 0.0, 0.1)
    with pytest.raises(InputError, match="bisect_tol"):
        bisect_predicate(lambda x: (x > 0.5, None), 0.0, 1.0, 0.0)


def _fake_point(value, inside, bisection=False):
    sep = {"G": 10.0 if inside(value, "G") else 0.0,
           "assembly": 10.0 if inside(value, "assembly") else 0.0}
    return ScanPoint(value=value, volume=100.0, volume_error=1.0, empty=False, n_lines=5,
                     seconds=0.0, failures=0, z_max=1.0, rho_max=1.0, separate=sep,
                     separate_lines={s: 3 for s in sep}, n_parts={s: 2 for s in sep},
                     exists={s: sep[s] > 0 for s in sep}, parts={s: [] for s in sep},
                     bisection=bisection)


def test_scan_assembles_ranges_from_a_known_predicate(monkeypatch):
    # the predicate holds on [1, 2] (G) and on [2.5, end] (assembly): the scan must
    # bracket 1 and 2 to bisect_tol and report the assembly range as open at the end
    def inside(v, s):
        return 1.0 <= v <= 2.0 if s == "G" else v >= 2.5

    def fake(args):
        return _fake_point(args[2], inside, args[8])

    monkeypatch.setattr(rs, "_evaluate", fake)
    sc = scan_workspace(ThreeUS(), "alpha", np.linspace(0.3, 3.0, 10), bisect_tol=1e-3)
    (lo, hi), = sc.intervals["G"]
    (blo, bhi), = sc.brackets["G"]
    assert blo[0] < 1.0 <= blo[1] and blo[1] - blo[0] <= 1e-3
    assert bhi[0] <= 2.0 < bhi[1] and bhi[1] - bhi[0] <= 1e-3
    assert lo == pytest.approx(1.0, abs=1e-3) and hi == pytest.approx(2.0, abs=1e-3)
    assert sc.open_ends["G"] == [[False, False]]
    (alo, ahi), = sc.intervals["assembly"]
    assert alo == pytest.approx(2.5, abs=1e-3) and ahi == 3.0
    assert sc.open_ends["assembly"] == [[False, True]]
    d = sc.to_dict()
    for key in ("param", "values", "volume", "volume_error", "intervals"):
        assert key in d
    agree = predicate_agreement(sc, sc)
    assert agree["G"]["agree"] == agree["G"]["total"] == 10


def test_scan_rejects_bad_input():
    with pytest.raises(InputError, match="`values`"):
        scan_workspace(ThreeUS(), "alpha", [1.0])
    with pytest.raises(InputError, match="`param`"):
        scan_workspace(ThreeUS(), "beta", [1.0, 2.0])
    with pytest.raises(InputError, match="alpha"):
        scan_workspace(ThreeUS(), "alpha", [1.0, 7.0])
    with pytest.raises(InputError, match="`min_fraction`"):
        scan_workspace(ThreeUS(), "alpha", [1.0, 2.0], min_fraction=1.5)


@pytest.mark.parametrize("phi, rho", [(0.3, 4.0), (0.9, 9.0)])
def test_alpha_and_its_supplement_have_the_same_lines(phi, rho):
    # alpha -> 2 pi - alpha flips the sign of L1 = R sin(alpha) only; (t1, t2) ->
    # (t1 + pi, -t2) then gives every leg tip B_i the same position, so the two
    # mechanisms reach the same points: their line intervals must agree
    a = math.radians(100.0)
    la = compute_line(ThreeUS(10.0, a), phi, rho)
    lb = compute_line(ThreeUS(10.0, 2 * math.pi - a), phi, rho)
    assert la.intervals
    assert len(la.intervals) == len(lb.intervals)
    for (a0, a1), (b0, b1) in zip(la.intervals, lb.intervals):
        assert a0 == pytest.approx(b0, abs=1e-8) and a1 == pytest.approx(b1, abs=1e-8)


def test_cheap_real_scan():
    # a thin sector, very coarse grid, two values of alpha: the machinery end to end
    dom = {"phi_range": (0.0, 0.05), "z_mirror": True, "multiplicity": 1}
    opts = WorkspaceOptions(dphi=0.05, n_rho=2, rho_tol=12.0, n_free=8, n_heights=4)
    sc = scan_workspace(ThreeUS(), "alpha", [math.pi / 2, 2 * math.pi / 3], opts,
                        domain=dom, bisect=False)
    assert sc.values.tolist() == [math.pi / 2, 2 * math.pi / 3]
    for p in sc.points:
        assert not p.empty and p.volume > 0
        assert p.z_max == pytest.approx(ThreeUS(10.0, p.value).L, abs=1e-8)
        assert p.separate["G"] <= p.volume
    assert np.all(sc.volume_error >= 0)


@pytest.mark.slow
def test_coarse_scan_is_symmetric_about_pi():
    # V(alpha) = V(2 pi - alpha) (see test_alpha_and_its_supplement_have_the_same_lines):
    # computed independently at mirrored values, within the error estimates
    vals = np.radians([35.0, 95.0, 155.0, 205.0, 265.0, 325.0])
    opts = WorkspaceOptions(dphi=math.radians(30.0), n_rho=8, rho_tol=0.2)
    sc = scan_workspace(ThreeUS(), "alpha", vals, opts, rho_tol_relative=0.015, workers=2,
                        bisect=False)
    V, E = sc.volume, sc.volume_error
    for i in range(3):
        j = len(vals) - 1 - i
        assert abs(V[i] - V[j]) <= E[i] + E[j] + 1e-9 * V[i]


def _assembly_summary(alpha, **kw):
    from flexkin.design.reachable import workspace
    from flexkin.design.reachable_scan import _summary

    m = ThreeUS(10.0, alpha)
    rel = kw.pop("rho_tol_relative")
    ws = workspace(m, WorkspaceOptions(dphi=math.radians(30.0), rho_tol=rel * m.L, **kw))
    vols = sorted((p.volume for p in ws.parts if p.sense == "assembly"), reverse=True)
    return _summary(ws, alpha, 0.01, 2), vols


def _check_assembly_symmetry(deg, **kw):
    # alpha and 2 pi - alpha have the same configurations up to (t1, t2) -> (t1 + pi, -t2)
    # (test_alpha_and_its_supplement_have_the_same_lines): the assembly parts, joined by
    # verified continuations, must be the same, to rounding (the Newton links of the
    # first version gave 0.118 against 0.031 at 25 / 335 deg on this grid)
    a, va = _assembly_summary(math.radians(deg), **kw)
    b, vb = _assembly_summary(2 * math.pi - math.radians(deg), **kw)
    assert a.volume == pytest.approx(b.volume, rel=1e-8)
    assert abs(a.fraction("assembly") - b.fraction("assembly")) <= 1e-8
    assert len(va) == len(vb)
    assert np.allclose(va, vb, rtol=1e-8, atol=1e-10 * a.volume)


def test_assembly_parts_are_symmetric_under_alpha_to_its_supplement():
    _check_assembly_symmetry(25.0, n_rho=4, rho_tol_relative=0.05, n_free=16, n_heights=8)


@pytest.mark.slow
@pytest.mark.parametrize("deg", [25.0, 95.0])
def test_assembly_parts_are_symmetric_on_the_scan_grid(deg):
    # the grid of the measured scan (docs/workspace_scan.md): 0.120 against 0.030 at
    # 25 / 335 deg and 0.141 against 0.109 at 95 / 265 deg with the Newton links
    _check_assembly_symmetry(deg, n_rho=8, rho_tol_relative=0.015)
