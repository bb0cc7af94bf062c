"""Singularity classification per actuation choice (issue 7, item 1, and the four-bar).

Closed forms used (Appendix B of the seed paper, ``models.screw_motion_branches``):
on the vertical path the legs follow the screw-motion families; at the planar
configuration ``(t1, t2) = (0, 0)`` (z = 0) the two families through it are
``plus_zero``, ``t1 = 2 arctan((z - c_s)/q)``, ``t2 = 2 arcsin(z / (sqrt2 L))``, and
``minus_zero``, ``t1 = pi - t1[plus_pi]``, ``t2 = -t2``, with
``c_s = L2 zeta sqrt(2 - zeta^2)``, ``zeta = z/L``, ``q(0) = 2 L1``. Expanding at
``z = 0`` with ``k = sqrt2 L2 / L = sqrt2 sin(alpha/2)``:

* ``plus_zero``:  ``dt1/dz = (1 - k)/L1``, ``dt2/dz = +sqrt2/L``;
* ``minus_zero``: ``dt1/dz = (1 + k)/L1``, ``dt2/dz = -sqrt2/L``;

and at ``(pi, 0)`` (``plus_pi``, ``minus_pi``): ``(-(1 + k)/L1, +sqrt2/L)`` and
``(-(1 - k)/L1, -sqrt2/L)``. For ``alpha = pi/2``, ``k = 1``: ``t1 = z^3/(4 L^2 L1) +
O(z^5)`` on ``plus_zero``, so ``|dz/dt1| ~ (4 L^2 L1 / 3) |z|^-2``.

At the planar configuration every leg tip moves vertically to first order
(``dB/dt1 = (0, 0, L1)``, ``dB/dt2 = (0, 0, L2)``): the three distance rows and the
``x, y`` columns of the joints vanish, so ``R_u`` has rank 1 and ``[R_p R_X]`` rank
3 (corank 3) for every actuation choice.
"""

import functools

import mpmath as mp
import numpy as np
import pytest

from flexkin.continuation import explore
from flexkin.design.actuation import actuation_choices
from flexkin.design.singularities import (ConstraintJacobians, actuated_turning_points,
                                          amplification, amplification_exponent,
                                          find_singularities, one_sided_slopes)
from flexkin.errors import InputError, InputTypeError
from flexkin.models import (FourBar, ThreeUS, crank_path, screw_motion_branches,
                            screw_motion_state, vertical)

R = 10.0
ALPHAS = {"pi/2": np.pi / 2, "2pi/3": 2 * np.pi / 3}


def wrap(x):
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


@functools.lru_cache(maxsize=None)
def vertical_diagram(alpha):
    m = ThreeUS(R, alpha)
    path = vertical(0.0, 0.0)
    u0 = screw_motion_state(*screw_motion_branches(5.0, R, alpha)["plus_zero"])
    return m, path, explore(m.problem(path), u0, 5.0, lam_range=(-20.0, 20.0), eps=1e-10)


@pytest.fixture(scope="module", params=sorted(ALPHAS))
def vertical_case(request):
    alpha = ALPHAS[request.param]
    m, path, dg = vertical_diagram(alpha)
    sing = find_singularities(dg, m, path, ["first", "second"])
    return alpha, m, path, dg, sing


def closed_slopes(m, t1_at):
    k = np.sqrt(2.0) * np.sin(m.alpha / 2.0)
    s2 = np.sqrt(2.0) / m.L
    if t1_at == 0:
        return [((1 - k) / m.L1, s2), ((1 + k) / m.L1, -s2)]
    return [(-(1 + k) / m.L1, s2), (-(1 - k) / m.L1, -s2)]


def planar_points(dg):
    bps = dg.bifurcation_points
    assert len(bps) == 2
    return {int(round(abs(wrap(bp.U[0])) / np.pi)): bp for bp in bps}  # 0 -> (0,0), 1 -> (pi,0)


@mp.workdps(40)
def test_closed_form_slopes_match_appendix_b_numerically():
    """The analytic slopes above against a high-precision (mpmath, 40 digits)
    central difference of the Appendix B formulas as written in
    models.screw_motion_branches."""
    for alpha in ALPHAS.values():
        m = ThreeUS(R, alpha)
        L, L1, L2 = (mp.mpf(v) for v in (m.L, m.L1, m.L2))

        def fam(z):
            zeta = z / L
            cs = L2 * zeta * mp.sqrt(2 - zeta ** 2)
            q = L1 + mp.sqrt((1 - zeta ** 2) * (L1 ** 2 + L2 ** 2 * zeta ** 2))
            t2 = 2 * mp.asin(zeta / mp.sqrt(2))
            t1z = 2 * mp.atan((z - cs) / q)
            t1p = 2 * mp.atan2(q, z + cs)
            return {"plus_zero": (t1z, t2), "minus_zero": (mp.pi - t1p, -t2),
                    "plus_pi": (t1p, t2), "minus_pi": (mp.pi - t1z, -t2)}

        h = mp.mpf("1e-15")
        d = {k: tuple((a - b) / (2 * h) for a, b in zip(fam(h)[k], fam(-h)[k]))
             for k in fam(h)}
        at0, atpi = closed_slopes(m, 0), closed_slopes(m, 1)
        for got, want in [(d["plus_zero"], at0[0]), (d["minus_zero"], at0[1]),
                          (d["plus_pi"], atpi[0]), (d["minus_pi"], atpi[1])]:
            assert abs(float(got[0]) - want[0]) <= 1e-12 and abs(float(got[1]) - want[1]) <= 1e-12
        # and the float closed form of the package at z = 0 is the planar configuration
        fz = screw_motion_branches(0.0, R, alpha)
        assert abs(float(fz["plus_zero"][0])) <= 1e-15 and abs(float(fz["minus_zero"][0])) <= 1e-12


def test_one_sided_slopes_at_z0(vertical_case):
    """Every branch leaving each planar configuration: per leg, (dt1/dz, dt2/dz) is one
    of the two closed-form pairs to 1e-8; t2 has the V-profile +-sqrt2/L, and t1
    two different slopes on the two leg configurations."""
    alpha, m, path, dg, _ = vertical_case
    for t1_at, bp in planar_points(dg).items():
        rows = one_sided_slopes(dg, bp.U)
        assert len(rows) >= 16  # 16 rays, each leaving on (at least) one branch
        pairs = closed_slopes(m, t1_at)
        seen = set()
        sides = set()
        for r in rows:
            sides.add(r["side"])
            for leg in (1, 2, 3):
                got = (r["slopes"][f"t1{leg}"], r["slopes"][f"t2{leg}"])
                errs = [max(abs(got[0] - a), abs(got[1] - b)) for a, b in pairs]
                assert min(errs) <= 1e-8, (alpha, t1_at, r["branch"], leg, got, pairs)
                seen.add(int(np.argmin(errs)))
        assert seen == {0, 1} and sides == {"+", "-"}


def test_folds_at_plus_minus_L_are_serial_for_every_choice(vertical_case):
    alpha, m, path, dg, sing = vertical_case
    serial = [p for p in sing if p.kind == "serial singularity" and p.detected_by == "sign change"]
    assert len(serial) == 16  # the 16 folds of the diagram
    jac = ConstraintJacobians(m, path)
    for p in serial:
        assert abs(abs(p.lam) - m.L) <= 1e-10 and p.corank == 1 and p.actuation == ""
        for act in actuation_choices(m):  # det [R_p R_a] vanishes there for all 8 choices
            det, ratio = jac.determinant(p.U, act, "serial")
            assert ratio[0] <= 1e-12
    # and not at a regular point of the path (z = 5)
    u5 = screw_motion_state(*screw_motion_branches(5.0, R, alpha)["plus_zero"])
    for act in actuation_choices(m):
        assert jac.determinant(np.append(u5, 5.0), act, "serial")[1][0] >= 1e-3


def test_planar_configuration_is_parallel_singular(vertical_case):
    """First joints and second joints actuated: det [R_p R_X] vanishes at both planar
    configurations (z = 0, to 1e-10), corank 3, on every branch ending there."""
    alpha, m, path, dg, sing = vertical_case
    bps = planar_points(dg)
    for label in ("t11,t12,t13", "t21,t22,t23"):
        at_ends = [p for p in sing if p.kind == "parallel singularity" and p.actuation == label
                   and p.detected_by == "branch end"]
        assert len(at_ends) == 2
        for p in at_ends:
            assert abs(p.lam) <= 1e-10 and p.corank == 3
            assert p.info["point"] in {bp.id for bp in bps.values()}
            assert len(p.branches) == 16  # all 16 branches reach each planar configuration


@mp.workdps(30)
def test_first_joints_turning_point_at_z0_only_for_alpha_pi_2(vertical_case):
    """Path-restricted view. alpha = pi/2: the three t1i are stationary at z = 0 on the
    branches with every leg in the plus_zero / minus_pi configuration (slope
    (1 - k)/L1 = 0). alpha = 2pi/3: no t1 slope vanishes at z = 0 (the Jacobian still
    says parallel singular there), and the all-t1 turning points lie at the height
    z* where dt1/dz = 0 on one screw-motion family, also zeros of det [R_p R_X]."""
    alpha, m, path, dg, sing = vertical_case
    tps = [p for p in actuated_turning_points(dg, m, "first") if p.info["all_actuated"]]
    at0 = [p for p in tps if abs(p.lam) <= 1e-10]
    if alpha == np.pi / 2:
        assert len(at0) == 2 and {len(p.branches) for p in at0} == {2}
        assert len(tps) == 2
    else:
        assert not at0
        L, L1, L2 = (mp.mpf(v) for v in (m.L, m.L1, m.L2))

        def t1_zero(z):  # family plus_zero, where dt1/dz changes sign near z = 8
            zeta = z / L
            cs = L2 * zeta * mp.sqrt(2 - zeta ** 2)
            q = L1 + mp.sqrt((1 - zeta ** 2) * (L1 ** 2 + L2 ** 2 * zeta ** 2))
            return 2 * mp.atan((z - cs) / q)

        z_star = float(mp.findroot(lambda z: mp.diff(t1_zero, z), (mp.mpf(6), mp.mpf(10)),
                                    solver="illinois"))
        assert tps
        par = [p for p in sing if p.kind == "parallel singularity"
               and p.actuation == "t11,t12,t13" and p.detected_by == "sign change"]
        for p in tps:
            assert abs(abs(p.lam) - z_star) <= 1e-10
            assert any(p.branches[0] in q.branches and abs(q.lam - p.lam) <= 1e-10 for q in par)
        assert {round(abs(q.lam), 6) for q in par} == {round(z_star, 6)}


def test_amplification_grows_without_bound_at_alpha_pi_2():
    """|dz/dt1| ~ C |z|^p near z = 0 on the branch where the three t1 are stationary:
    p = -2, C = 4 L^2 L1 / 3 (from t1 = z^3 / (4 L^2 L1))."""
    m, path, dg = vertical_diagram(np.pi / 2)
    (tp, _) = [p for p in actuated_turning_points(dg, m, "first") if p.info["all_actuated"]]
    bid = tp.branches[0]
    b = dg.branches[bid]
    end = 0 if np.max(np.abs(wrap(b.states(0.0) - tp.U))) <= 1e-7 and \
        abs(_tangent_t1(b, 0)) <= 1e-8 else 1
    fit = amplification_exponent(dg, bid, end, "t11", s_range=(0.01, 0.1))
    assert abs(fit["exponent"] + 2.0) <= 1e-3
    assert fit["coefficient"] == pytest.approx(4 * m.L ** 2 * m.L1 / 3, rel=1e-3)
    A = fit["amplification"]
    assert np.all(np.diff(A) < 0)  # larger the closer to z = 0 (first samples nearest)
    # second joints on the same branch: finite, L / sqrt2, at the end (from the series)
    s_end = 0.0 if end == 0 else b.branch.length
    assert amplification(dg, bid, s_end, "t21") == pytest.approx(m.L / np.sqrt(2), rel=1e-8)


def _tangent_t1(b, end):
    seg = b.branch.segments[0] if end == 0 else b.branch.segments[-1]
    d = seg.derivative(0.0 if end == 0 else seg.a_max)
    return d[0] / np.linalg.norm(d)


def test_second_joints_no_turning_point_at_z0(vertical_case):
    """Second joints actuated: parallel singular at z = 0 by the Jacobian (corank 3,
    above), but no actuated joint is stationary there (dt2/dz = +-sqrt2/L)."""
    alpha, m, path, dg, sing = vertical_case
    tps = actuated_turning_points(dg, m, "second")
    assert not [p for p in tps if abs(p.lam) <= 1e-6]


# --- the four-bar -------------------------------------------------------------------------
FOUR_BARS = [(2.0, 7.0, 8.0, 6.0), (7.0, 2.0, 9.0, 6.0), (5.0, 4.0, 6.0, 3.5)]


@pytest.mark.parametrize("abcd", FOUR_BARS)
def test_four_bar_toggles_are_parallel_singularities(abcd):
    """Rocker driving: det [R_t3 R_t2] = a b sin(t2 - t3) changes sign at the toggle
    positions (closed form, 1e-10); det [R_t3 R_t4] at the limit positions (folds)."""
    m = FourBar(*abcd)
    path = crank_path()
    lims, togs = m.limit_positions(), m.toggle_positions()
    n_par = n_ser = 0
    for mode in (1, -1):
        for side in (1, -1):
            for t2 in side * np.linspace(-3.0, 3.0, 61):
                try:
                    t3, t4 = m.freudenstein(t2, mode)
                    break
                except InputError:
                    continue
            dg = explore(m.problem(), [float(t3), float(t4)], float(t2), eps=1e-10)
            for p in find_singularities(dg, m, path):
                if p.kind == "parallel singularity":
                    assert p.actuation == "t4"
                    assert np.min(np.abs(wrap(p.lam - togs))) <= 1e-10
                    assert abs(np.sin(p.lam - p.U[0])) <= 1e-10
                    n_par += 1
                else:
                    assert np.min(np.abs(wrap(p.lam - lims))) <= 1e-10
                    n_ser += 1
            for p in actuated_turning_points(dg, m):
                assert p.info["all_actuated"] and np.min(np.abs(wrap(p.lam - togs))) <= 1e-10
    assert n_par >= 2
    assert (n_ser == 0) == (lims.size == 0)


def test_jacobians_by_ad_match_the_four_bar_closed_form():
    m = FourBar(2.0, 7.0, 8.0, 6.0)
    jac = ConstraintJacobians(m, crank_path())
    a, b, c = m.a, m.b, m.c
    for t2 in (0.3, 2.0, -1.0):
        t3, t4 = (float(x) for x in m.freudenstein(t2, 1))
        Ru, RX, dX = jac.jacobians([t3, t4, t2])
        assert np.allclose(Ru, [[-b * np.sin(t3), c * np.sin(t4)],
                                [b * np.cos(t3), -c * np.cos(t4)]], atol=1e-14)
        assert np.allclose(RX[:, 0], [-a * np.sin(t2), a * np.cos(t2)], atol=1e-14)
        assert np.allclose(dX, [1.0])
        (act,) = actuation_choices(m)
        det, _ = jac.determinant([t3, t4, t2], act, "parallel")
        assert det[0] == pytest.approx(a * b * np.sin(t2 - t3), abs=1e-12)


def test_bad_input():
    m = FourBar()
    with pytest.raises(InputError, match="prescribes 3 coordinates"):
        ConstraintJacobians(m, vertical())
    with pytest.raises(InputTypeError):
        ConstraintJacobians("four-bar", crank_path())
    t3, t4 = (float(x) for x in m.freudenstein(0.5, 1))
    dg = explore(m.problem(), [t3, t4], 0.5)
    with pytest.raises(InputError, match="unknowns"):
        find_singularities(dg, ThreeUS(), vertical())
    with pytest.raises(InputTypeError):
        find_singularities("diagram", m, crank_path())
    with pytest.raises(InputError, match="unknown joint 't9'"):
        find_singularities(dg, m, crank_path(), "t9")
    with pytest.raises(InputError, match="unknown joint"):
        amplification(dg, 0, 0.0, "t2")
    with pytest.raises(InputError, match="branch id"):
        amplification(dg, 5, 0.0, "t4")
    with pytest.raises(InputError, match="`s` must lie"):
        amplification(dg, 0, -1.0, "t4")
    with pytest.raises(InputError, match="`end`"):
        amplification_exponent(dg, 0, 2, "t4")


def test_stacked_jacobians_equal_the_one_point_jacobians():
    """``ConstraintJacobians.stacked`` (the kernel called directly, work arrays reused)
    gives the values of ``jacobians`` at every row, and refuses non-finite states."""
    from flexkin.design.singularities import ConstraintJacobians
    from flexkin.errors import InputError
    from flexkin.models import ThreeUS, circle

    m = ThreeUS(10.0, 2 * np.pi / 3)
    jac = ConstraintJacobians(m, circle(7.0, 4.0))
    rng = np.random.default_rng(3)
    U = rng.uniform(-3, 3, size=(9, 7))
    S = jac.stacked(U)
    for row, M in zip(U, S):
        Ru, RX, _ = jac.jacobians(row)
        assert np.array_equal(M, np.hstack([Ru, RX]))
    U[4, 2] = np.nan
    with pytest.raises(InputError, match="finite"):
        jac.stacked(U)
