"""Joint ranges over one gyration of the 3-US on its self-motion circle (Section 4.3's
"factor two"): design.ranges against the closed form of ThreeUS.gyration."""

import math

import numpy as np
import pytest

from flexkin.continuation import Diagram
from flexkin.continuation import explore
from flexkin.design import evaluate, gyrations, range_factor
from flexkin.errors import InputError
from flexkin.models import ThreeUS, circle


@pytest.fixture(scope="module", params=[math.pi / 2, 2 * math.pi / 3], ids=["90deg", "120deg"])
def circle_case(request):
    m = ThreeUS(R=10.0, alpha=request.param)
    path = circle(m.L2, m.L1)
    phi0 = math.pi / 6  # not a crossing (phi = k pi / 3)
    u0 = m.gyration(phi0, (1, 1, 1))
    dg = explore(m.problem(path), u0, phi0, lam_range=(-4 * math.pi, 4 * math.pi), eps=1e-10)
    return m, path, dg


def test_gyration_ranges_against_the_closed_form(circle_case):
    m, path, dg = circle_case
    g = gyrations(dg)
    # closed form (ThreeUS.gyration): per leg, mode 0 (self-motion) t1 constant, t2 = th
    # over 2 pi; mode 1: t1 = pi/2 + 2 arctan((L2/L1) sin th), range 4 arctan(L2/L1)
    # (sin th spans [-1, 1] in a turn), t2 = -th over 2 pi; 2^3 combinations of modes
    r1 = 4.0 * math.atan(m.L2 / m.L1)
    expected = sorted(3 * 2 * math.pi + k * r1 for k in range(4) for _ in range(math.comb(3, k)))
    assert len(g) == 8
    assert np.max(np.abs(np.sort(g["total"].to_numpy()) - expected)) <= 1e-8
    for _, row in g.iterrows():
        const = [j for j in row["constant"].split(",") if j]
        for i in (1, 2, 3):
            assert abs(row[f"t2{i}"] - 2 * math.pi) <= 1e-8
            want = 0.0 if f"t1{i}" in const else r1
            assert abs(row[f"t1{i}"] - want) <= 1e-8


def test_range_factor_between_self_motion_and_sinusoidal(circle_case):
    m, path, dg = circle_case
    rf = range_factor(dg, m)
    r1 = 4.0 * math.atan(m.L2 / m.L1)
    assert rf.self_motion["constant"] == "t11,t12,t13"
    assert rf.other["constant"] == ""
    assert abs(rf.self_motion["total"] - 6 * math.pi) <= 1e-8
    assert abs(rf.other["total"] - (6 * math.pi + 3 * r1)) <= 1e-8
    assert abs(rf.factor - (1.0 + 2.0 * math.atan(m.L2 / m.L1) / math.pi)) <= 1e-9
    first, second = rf.by_position.values()
    assert abs(first[0]) <= 1e-8 and abs(first[1] - 3 * r1) <= 1e-8
    assert abs(second[0] - 6 * math.pi) <= 1e-8 and abs(second[1] - 6 * math.pi) <= 1e-8
    if abs(m.alpha - math.pi / 2) < 1e-15:
        # the paper's case: total factor 1.5; the "factor two" is the ratio of the second
        # joints' range to the first joints' one in the sinusoidal situation (2 pi / pi)
        assert abs(rf.factor - 1.5) <= 1e-9
        assert abs(second[1] / first[1] - 2.0) <= 1e-9


def test_evaluate_reports_the_gyrations_on_a_periodic_path_only(circle_case):
    m, path, dg = circle_case
    if abs(m.alpha - math.pi / 2) > 1e-15:
        pytest.skip("one alpha is enough")
    met = evaluate(dg, m, path, actuation="first")
    assert len(met.gyrations) == 8
    d = met.to_dict()
    assert abs(d["range_factor"]["factor"] - 1.5) <= 1e-9
    assert "gyrations" in met._tables()
    with pytest.raises(InputError, match="periodic"):
        gyrations(Diagram(["u", "z"]))  # lam not periodic


def test_four_bar_gyrations_crank_rocker_and_non_grashof():
    """A crank-rocker turns its crank fully: one gyration, the rocker swinging between its
    extremes at the toggle positions (crank and coupler aligned); a non-Grashof linkage's
    crank stops at its limit positions: no gyration."""
    from flexkin.models import FourBar

    m = FourBar(2.0, 7.0, 8.0, 6.0)
    t3, t4 = m.freudenstein(0.3, mode=1)
    dg = explore(m.problem(), [float(t3), float(t4)], 0.3, eps=1e-10)
    g = gyrations(dg)
    assert len(g) == 1 and g.loc[0, "constant"] == ""
    # closed form: t4 at the two toggle positions (its extremes); t3 densely sampled
    tog = m.toggle_positions()
    t4_tog = np.unwrap(m.freudenstein(tog, mode=1)[1])
    t2 = np.linspace(-np.pi, np.pi, 400001)
    t3_all = np.unwrap(m.freudenstein(t2, mode=1)[0])
    assert abs(g.loc[0, "t4"] - np.ptp(t4_tog)) <= 1e-8
    assert abs(g.loc[0, "t3"] - np.ptp(t3_all)) <= 1e-8
    assert range_factor(dg, m, g) is None  # no constant joint: nothing to compare

    nb = FourBar(4.0, 3.0, 3.0, 5.0)
    t3, t4 = nb.freudenstein(0.3, mode=1)
    dg2 = explore(nb.problem(), [float(t3), float(t4)], 0.3, eps=1e-10)
    assert len(gyrations(dg2)) == 0
