"""The planar four-bar linkage against its textbook closed forms.

Freudenstein's equation (both assembly modes, solved for the rocker and for
the crank), the Grashof classification, the limit positions of the input link
(folds in ``lam = t2``) and the toggle positions (extrema of the rocker angle,
where crank and coupler align).
"""

import numpy as np
import pytest

from flexkin.continuation import explore
from flexkin.errors import InputError
from flexkin.models import FourBar, Mechanism, crank_path

# (a, b, c, d) -> Grashof class
LINKAGES = {
    "crank-rocker": (2.0, 7.0, 8.0, 6.0),
    "double-rocker": (7.0, 2.0, 9.0, 6.0),
    "triple-rocker": (5.0, 4.0, 6.0, 3.5),
}


def wrap(x):
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


def crank_closed_form(m, t4, mode):
    """Independent closed form: the crank angle and coupler angle at rocker angle ``t4``
    (|A - W| = b with W = O4 + c e^{i t4})."""
    a, b, c, d = m.a, m.b, m.c, m.d
    P, Q = d + c * np.cos(t4), c * np.sin(t4)
    r = np.hypot(P, Q)
    arg = np.clip((a * a + r * r - b * b) / (2 * a * r), -1.0, 1.0)
    t2 = np.arctan2(Q, P) + mode * np.arccos(arg)
    # coupler: b e^{i t3} = W - a e^{i t2}
    t3 = np.arctan2(Q - a * np.sin(t2), P - a * np.cos(t2))
    return t2, t3


def _assembles(m, t2):
    try:
        m.freudenstein(t2, 1)
        return True
    except InputError:
        return False


def distance_to_closed_form(m, U):
    """Per sample ``(t3, t4, t2)``: distance to the nearest closed-form point, the
    closed form parameterised by the crank where it can be assembled and by the
    rocker (well conditioned at the crank's limit positions)."""
    t3, t4, t2 = U[:, 0], U[:, 1], U[:, 2]
    best = np.full(len(U), np.inf)
    for mode in (1, -1):
        inside = np.ones(len(U), bool)
        lim = m.limit_positions()
        if lim.size:  # the crank closed form only where the crank can be assembled
            inside = np.array([_assembles(m, x) for x in t2])
        if inside.any():
            T3, T4 = m.freudenstein(t2[inside], mode)
            best[inside] = np.minimum(best[inside], np.maximum(np.abs(wrap(t3[inside] - T3)),
                                                               np.abs(wrap(t4[inside] - T4))))
        T2, T3b = crank_closed_form(m, t4, mode)
        best = np.minimum(best, np.maximum(np.abs(wrap(t2 - T2)), np.abs(wrap(t3 - T3b))))
    return best


def start(m, mode, side):
    for t2 in side * np.linspace(-3.0, 3.0, 61):
        try:
            t3, t4 = m.freudenstein(t2, mode)
            return np.array([float(t3), float(t4)]), float(t2)
        except InputError:
            continue
    raise AssertionError("no assembly found")


@pytest.fixture(scope="module", params=sorted(LINKAGES))
def case(request):
    kind = request.param
    m = FourBar(*LINKAGES[kind])
    diagrams = {}
    for mode in (1, -1):
        for side in (1, -1):  # first assembly from t2 = -3 upwards, from +3 downwards
            u0, t20 = start(m, mode, side)
            diagrams[mode, side] = explore(m.problem(), u0, t20, eps=1e-10)
    return kind, m, diagrams


def test_grashof_classification():
    assert FourBar(2, 7, 8, 6).grashof() == "crank-rocker"
    assert FourBar(6, 7, 8, 2).grashof() == "double-crank"
    assert FourBar(7, 8, 2, 6).grashof() == "rocker-crank"
    assert FourBar(7, 2, 9, 6).grashof() == "double-rocker"
    assert FourBar(4, 5, 3, 6).grashof() == "change-point"
    assert FourBar(5, 4, 6, 3.5).grashof() == "triple-rocker"
    for kind, abcd in LINKAGES.items():
        assert FourBar(*abcd).grashof() == kind


def test_freudenstein_closed_form_solves_the_loop():
    m = FourBar(2, 7, 8, 6)
    t2 = np.linspace(-np.pi, np.pi, 37)
    for mode in (1, -1):
        t3, t4 = m.freudenstein(t2, mode)
        r = np.array([m.constraints([x, y], (z,)) for x, y, z in zip(t3, t4, t2)])
        assert np.max(np.abs(r)) <= 1e-12
        assert np.max(np.abs(m.freudenstein_residual(t2, t4))) <= 1e-12


def test_branches_follow_freudenstein(case):
    """Samples inside every segment, both assembly modes, to 1e-8."""
    kind, m, diagrams = case
    for mode, dg in diagrams.items():
        assert dg.branches
        for b in dg.branches:
            for seg in b.branch.segments:
                U = seg(np.linspace(0.0, seg.a_max, 9)[1:-1])
                assert np.max(distance_to_closed_form(m, U)) <= 1e-8, (kind, mode)
                assert np.max(np.abs(m.freudenstein_residual(U[:, 2], U[:, 1]))) <= 1e-8


def test_crank_turns_fully_only_for_a_crank_rocker(case):
    kind, m, diagrams = case
    for dg in diagrams.values():
        (b,) = dg.branches
        assert b.branch.termination.name == "CLOSED"
        lo, hi = b.branch.lam_span
        if kind == "crank-rocker":
            assert hi - lo >= 2 * np.pi - 1e-9 and not dg.folds
        else:
            assert hi - lo < 2 * np.pi and len(dg.folds) == 2


def test_limit_positions_are_the_folds(case):
    """Folds in lam = t2 at the closed-form limit positions, to 1e-10; coupler and
    rocker aligned there."""
    kind, m, diagrams = case
    lim = m.limit_positions()
    assert (lim.size == 0) == (kind == "crank-rocker")
    found = []
    for dg in diagrams.values():
        for f in dg.folds:
            assert np.min(np.abs(wrap(f.lam - lim))) <= 1e-10
            t3, t4 = f.U[0], f.U[1]
            assert abs(np.sin(t3 - t4)) <= 1e-8
            found.append(f.lam)
    # every limit position is reached (the double-rocker's two mirror circuits
    # together, the triple-rocker's one circuit through both modes)
    found = np.unique(np.round(wrap(found), 9))
    assert found.size == lim.size
    if lim.size:
        assert np.max(np.abs(found - lim)) <= 1e-9


def test_toggle_positions_are_rocker_extrema(case):
    """Where crank and coupler align, the rocker angle t4 is stationary along the
    branch: the branch's turning points of t4 are the closed-form toggles (1e-10)."""
    kind, m, diagrams = case
    tog = m.toggle_positions()
    n = 0
    for dg in diagrams.values():
        for b in dg.branches:
            for p in b.branch.turning_points(1):
                assert np.min(np.abs(wrap(p.lam - tog))) <= 1e-10, kind
                assert abs(np.sin(p.lam - p.U[0])) <= 1e-8
                n += 1
    assert n >= 2


def test_path_and_problem():
    m = FourBar()
    p = crank_path()
    assert p.lam_name == "t2" and p.lam_period == pytest.approx(2 * np.pi)
    assert p.point(0.25) == (0.25,)
    assert p.sample([0.0, 1.0]).shape == (2, 1)
    prob = m.problem()
    assert prob.names == ("t3", "t4", "t2")
    assert np.all(prob.periods == pytest.approx(2 * np.pi))
    assert isinstance(m, Mechanism) and m.actuation_groups == (("t4",),)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "1", None])
def test_bad_lengths(bad):
    with pytest.raises(InputError, match="`b`"):
        FourBar(2.0, bad, 8.0, 6.0)


def test_freudenstein_bad_input():
    m = FourBar(5, 4, 6, 3.5)
    with pytest.raises(InputError, match="mode"):
        m.freudenstein(0.0, mode=0)
    with pytest.raises(InputError, match="limit position"):
        m.freudenstein(0.0, mode=1)


def test_registered_for_the_command_line():
    from flexkin.models import vertical
    from flexkin.studies.registry import MODELS, NoStartError
    spec = MODELS["four-bar"]
    m = spec.cls(**{"a": 2.0, "b": 7.0, "c": 8.0, "d": 6.0})
    u0, how = spec.start(m, crank_path(), 0.3)
    assert np.max(np.abs(m.constraints(u0, (0.3,)))) <= 1e-12 and "Freudenstein" in how
    with pytest.raises(NoStartError):
        spec.start(m, vertical(), 0.3)
    with pytest.raises(NoStartError, match="limit position"):
        spec.start(FourBar(5, 4, 6, 3.5), crank_path(), 0.0)
