"""Tests of models.three_us against independent computations and the closed forms.

Independent references used here:

* the leg tip from numpy rotation matrices,
  ``B_i = A_i + Rz(c_i) Rx(t1) Ry(t2) (R cos(alpha) - R, R sin(alpha), 0)``
  (the planar leg chord rotated by the universal joint), written in this file;
* the planar configuration ``u = 0``: by eq. (2), ``P(0, 0) = (R - L2, L1, 0)
  = R (cos alpha, sin alpha, 0)`` (since ``R - 2 R sin^2(alpha/2) = R cos alpha``),
  so ``B_i = R (cos(c_i + alpha), sin(c_i + alpha), 0)``: the base triangle turned
  by ``alpha``, side ``2 R sin(pi/3) = sqrt(3) R``, centroid ``O``;
* the literal formulas B.7 and B.9 of Appendix B;
* finite differences for Jacobians.
"""

import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexkin.models import ThreeUS, circle, screw_motion_branches, screw_motion_state, vertical

ALPHAS = [np.pi / 3, np.pi / 2, 2 * np.pi / 3]
ALPHAS_WIDE = ALPHAS + [0.2, 1.0, 2.9, 3.5, 4 * np.pi / 3, 3 * np.pi / 2, 6.0]
C = [2 * np.pi * i / 3 for i in range(3)]
FAMILIES = ("plus_zero", "plus_pi", "minus_zero", "minus_pi")


# --- independent references ---------------------------------------------------------------
def rz(t):
    return np.array([[math.cos(t), -math.sin(t), 0.0], [math.sin(t), math.cos(t), 0.0],
                     [0.0, 0.0, 1.0]])


def rx(t):
    return np.array([[1.0, 0.0, 0.0], [0.0, math.cos(t), -math.sin(t)],
                     [0.0, math.sin(t), math.cos(t)]])


def ry(t):
    return np.array([[math.cos(t), 0.0, math.sin(t)], [0.0, 1.0, 0.0],
                     [-math.sin(t), 0.0, math.cos(t)]])


def tips_by_matrices(u, R, alpha):
    chord = np.array([R * math.cos(alpha) - R, R * math.sin(alpha), 0.0])
    out = []
    for i in range(3):
        A = rz(C[i]) @ np.array([R, 0.0, 0.0])
        out.append(A + rz(C[i]) @ rx(u[2 * i]) @ ry(u[2 * i + 1]) @ chord)
    return np.array(out)


def residual_by_matrices(u, X, R, alpha):
    B = tips_by_matrices(u, R, alpha)
    d = lambda i, j: np.linalg.norm(B[i] - B[j])  # noqa: E731
    G = B.mean(axis=0)
    return np.array([d(0, 1), d(1, 2), d(0, 2)]) - math.sqrt(3) * R, G - np.asarray(X)


def res(m, u, X):
    return np.array([float(r) for r in m.constraints(list(u), X)])


def wrap(a):
    """Angle difference wrapped to (-pi, pi]."""
    return np.angle(np.exp(1j * np.asarray(a)))


angles = st.floats(-2 * np.pi, 2 * np.pi, allow_nan=False)
states = st.lists(angles, min_size=6, max_size=6)
alphas = st.floats(1e-3, 2 * np.pi - 1e-3)
radii = st.floats(0.1, 100.0)


# --- parameters -----------------------------------------------------------------------------
@pytest.mark.parametrize("R", [0, 0.0, -1, -1.0, float("nan"), float("inf"), -float("inf"),
                               "a", None, True, 2j])
def test_bad_R(R):
    with pytest.raises(ValueError) as exc:
        ThreeUS(R=R)
    msg = str(exc.value)
    assert msg.startswith("`R` must be a finite number > 0, got ")
    shown = str(R) if isinstance(R, (int, float)) and not isinstance(R, bool) else repr(R)
    assert msg.endswith("got " + shown)


@pytest.mark.parametrize("alpha", [0, 0.0, 2 * np.pi, 7, 7.0, -1.0, float("nan"), float("inf"),
                                   "a", None, False])
def test_bad_alpha(alpha):
    with pytest.raises(ValueError) as exc:
        ThreeUS(alpha=alpha)
    msg = str(exc.value)
    assert msg.startswith("`alpha` must be a finite number in the open interval (0, 2*pi), got ")
    shown = str(alpha) if isinstance(alpha, (int, float)) and not isinstance(alpha, bool) \
        else repr(alpha)
    assert msg.endswith("got " + shown)


def test_bad_R_message_exact():
    with pytest.raises(ValueError) as exc:
        ThreeUS(R=-1.0)
    assert str(exc.value) == "`R` must be a finite number > 0, got -1.0"


@given(R=radii, alpha=alphas)
def test_lengths(R, alpha):
    m = ThreeUS(R, alpha)
    assert m.params == {"R": R, "alpha": alpha}
    assert math.isclose(m.L1, R * math.sin(alpha), rel_tol=1e-14, abs_tol=1e-14 * R)
    assert math.isclose(m.L2, R * (1 - math.cos(alpha)), rel_tol=1e-12, abs_tol=1e-14 * R)
    # the chord between A = (R, 0) and B = R (cos alpha, sin alpha) in the planar configuration
    chord = math.hypot(R * math.cos(alpha) - R, R * math.sin(alpha))
    assert math.isclose(m.L, chord, rel_tol=1e-12, abs_tol=1e-14 * R)
    assert math.isclose(m.L ** 2, m.L1 ** 2 + m.L2 ** 2, rel_tol=1e-12, abs_tol=1e-14 * R * R)
    assert math.isclose(m.L ** 2, 2 * R * m.L2, rel_tol=1e-12, abs_tol=1e-14 * R * R)


def test_defaults_label_repr_equality():
    m = ThreeUS()
    assert (m.R, m.alpha) == (10.0, np.pi / 2)
    assert m.label() == "ThreeUS(R=10, alpha=1.5708)"
    assert repr(m) == f"ThreeUS(R=10.0, alpha={np.pi / 2!r})"
    assert eval(repr(m), {"ThreeUS": ThreeUS}) == m
    assert ThreeUS(10, 1.0) != ThreeUS(10, 1.1)
    assert hash(ThreeUS(10, 1.0)) == hash(ThreeUS(10.0, 1.0))
    assert pickle.loads(pickle.dumps(m)) == m
    assert m.joint_names == ("t11", "t21", "t12", "t22", "t13", "t23")
    assert m.output_names == ("x", "y", "z") and m.n == 6
    with pytest.raises(AttributeError):
        m.R = 3.0


# --- geometry ---------------------------------------------------------------------------------
@pytest.mark.parametrize("alpha", ALPHAS_WIDE)
@pytest.mark.parametrize("R", [10.0, 0.7])
def test_planar_configuration(R, alpha):
    m = ThreeUS(R, alpha)
    u = np.zeros(6)
    expected = np.array([[R * math.cos(c + alpha), R * math.sin(c + alpha), 0.0] for c in C])
    np.testing.assert_allclose(m.leg_tips(u), expected, rtol=0, atol=1e-13 * R)
    np.testing.assert_allclose(m.centroid(u), 0.0, atol=1e-13 * R)
    r = res(m, u, (0.0, 0.0, 0.0))
    assert np.max(np.abs(r)) < 1e-12 * R
    # the same distances by hand: |B_i B_j| = 2 R sin(pi/3)
    assert math.isclose(2 * R * math.sin(math.pi / 3), math.sqrt(3) * R)
    # a different prescribed point shows up in the last three components only
    r = res(m, u, (1.0, -2.0, 0.5))
    np.testing.assert_allclose(r, [0, 0, 0, -1.0, 2.0, -0.5], atol=1e-12 * max(R, 1))


def test_base_points():
    m = ThreeUS(3.0, 1.0)
    A = m.base_points()
    np.testing.assert_allclose(A, [rz(c) @ [3.0, 0, 0] for c in C], atol=1e-15)
    assert A.shape == (3, 3)


@settings(max_examples=200, deadline=None)
@given(u=states, R=radii, alpha=alphas)
def test_leg_tips_against_rotation_matrices(u, R, alpha):
    m = ThreeUS(R, alpha)
    B = m.leg_tips(u)
    np.testing.assert_allclose(B, tips_by_matrices(u, R, alpha), rtol=0, atol=1e-12 * R)
    # leg chord invariant |A_i B_i| = L
    np.testing.assert_allclose(np.linalg.norm(B - m.base_points(), axis=1), m.L,
                               rtol=1e-12, atol=1e-12 * R)


@settings(max_examples=200, deadline=None)
@given(u=states, X=st.lists(st.floats(-20, 20), min_size=3, max_size=3), alpha=alphas)
def test_constraints_against_independent_residual(u, X, alpha):
    m = ThreeUS(10.0, alpha)
    r = m.constraints(list(u), tuple(X))
    assert isinstance(r, list) and len(r) == 6
    dist, cent = residual_by_matrices(u, X, 10.0, alpha)
    np.testing.assert_allclose(np.array(r, dtype=float), np.concatenate([dist, cent]),
                               rtol=0, atol=1e-11)


def test_leg_tips_batched():
    rng = np.random.default_rng(1)
    U = rng.uniform(-3, 3, size=(4, 5, 6))
    m = ThreeUS(10, 1.2)
    B = m.leg_tips(U)
    assert B.shape == (4, 5, 3, 3)
    for idx in np.ndindex(4, 5):
        np.testing.assert_allclose(B[idx], tips_by_matrices(U[idx], 10, 1.2), atol=1e-12)
    np.testing.assert_allclose(m.centroid(U), B.mean(axis=-2))
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 6\)"):
        m.leg_tips(np.zeros(5))


def test_pose():
    rng = np.random.default_rng(2)
    m = ThreeUS(10, 2.0)
    u = rng.uniform(-3, 3, 6)
    pose = m.pose(u, n_arc=17)
    assert pose.A.shape == (3, 3) and pose.B.shape == (3, 3) and pose.G.shape == (3,)
    assert pose.legs.shape == (3, 17, 3)
    np.testing.assert_allclose(pose.legs[:, 0], pose.A, atol=1e-13)
    np.testing.assert_allclose(pose.B, tips_by_matrices(u, 10, 2.0), atol=1e-12)
    np.testing.assert_allclose(pose.legs[:, -1], pose.B, atol=1e-12)  # arc ends at the tip
    np.testing.assert_allclose(pose.G, pose.B.mean(axis=0))
    # rigidity: each arc point keeps its distance to A_i; in the planar pose the arc is on |p| = R
    flat = m.pose(np.zeros(6), n_arc=17)
    np.testing.assert_allclose(np.linalg.norm(flat.legs, axis=-1), 10.0, atol=1e-12)
    np.testing.assert_allclose(flat.legs[..., 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(pose.legs - pose.A[:, None], axis=-1),
                               np.linalg.norm(flat.legs - flat.A[:, None], axis=-1), atol=1e-12)
    for bad in (1, 2.5, True):
        with pytest.raises(ValueError, match="`n_arc`"):
            m.pose(u, n_arc=bad)


# --- symmetries -------------------------------------------------------------------------------
@settings(max_examples=50, deadline=None)
@given(u=states, mm=st.integers(-4, 4))
def test_rotate_legs(u, mm):
    m = ThreeUS(10, 1.3)
    v = ThreeUS.rotate_legs(u, mm)
    assert isinstance(v, list)
    Q = rz(2 * np.pi * mm / 3)
    B, Bv = m.leg_tips(u), m.leg_tips(v)
    for i in range(3):  # leg i of the new state is leg i - m of the old one, rotated
        np.testing.assert_allclose(Bv[(i + mm) % 3], Q @ B[i], atol=1e-11)
    np.testing.assert_allclose(m.centroid(v), Q @ m.centroid(u), atol=1e-11)
    r, rv = res(m, u, (0, 0, 0)), res(m, v, (0, 0, 0))
    np.testing.assert_allclose(np.sort(r[:3]), np.sort(rv[:3]), atol=1e-11)
    np.testing.assert_array_equal(ThreeUS.rotate_legs(np.array(u), mm), np.array(v))


@given(u=states)
def test_mirror_z(u):
    m = ThreeUS(10, 2.2)
    np.testing.assert_allclose(m.leg_tips(ThreeUS.mirror_z(u)), m.leg_tips(u) * [1, 1, -1],
                               atol=1e-12)
    np.testing.assert_array_equal(ThreeUS.mirror_z(np.array(u)), -np.array(u))


# --- the self-motion of Section 4.3 -------------------------------------------------------------
@pytest.mark.parametrize("alpha", ALPHAS_WIDE)
def test_self_motion(alpha):
    m = ThreeUS(10, alpha)
    phi = np.linspace(-4, 4, 25)
    U = m.self_motion(phi)
    assert U.shape == (25, 6)
    path = circle(m.L2, m.L1)
    for j, p in enumerate(phi):
        assert np.max(np.abs(res(m, U[j], path.point(p)))) < 1e-12
        # the platform is the base triangle translated by G
        np.testing.assert_allclose(m.leg_tips(U[j]) - m.base_points(),
                                   np.tile(path.point(p), (3, 1)), atol=1e-12)
    mirror = circle(m.L2, -m.L1)
    assert np.max(np.abs(res(m, ThreeUS.mirror_z(U[3]), mirror.point(phi[3])))) < 1e-12


def test_constraints_on_taylor_series_along_self_motion():
    """On series, the residual along an exact solution family is the zero series."""
    from flexkin.continuation import Taylor

    m = ThreeUS(10, np.pi / 2)
    K, phi0 = 12, 0.3
    lam = Taylor.variable(phi0, order=K)
    u0 = m.self_motion(phi0)
    slopes = [0, 1, 0, 1, 0, 1]
    u = [Taylor.variable(a, order=K, slope=s) for a, s in zip(u0, slopes)]
    r = m.constraints(u, circle(m.L2, m.L1).point(lam))
    assert len(r) == 6
    for ri in r:
        np.testing.assert_allclose(ri.coeffs, 0.0, atol=1e-11)
    # and off the family the first-order terms are the Jacobian times the slope
    w = [Taylor.variable(a, order=2, slope=s) for a, s in zip(u0, [1, 0, 0, 0, 0, 0])]
    r = m.constraints(w, (0.0, 0.0, 0.0))
    h = 1e-6
    up, um = u0.copy(), u0.copy()
    up[0] += h
    um[0] -= h
    fd = (res(m, up, (0, 0, 0)) - res(m, um, (0, 0, 0))) / (2 * h)
    np.testing.assert_allclose([ri.coeffs[1] for ri in r], fd, atol=1e-6)


# --- Appendix B: the screw motion ----------------------------------------------------------------
def z_grid(L, n=41, lo=1e-3, hi=1 - 1e-3):
    return np.linspace(lo, hi, n) * L


@pytest.mark.parametrize("alpha", ALPHAS_WIDE)
def test_screw_families_solve_the_residual(alpha):
    m = ThreeUS(10, alpha)
    L = m.L
    z = np.concatenate([z_grid(L), -z_grid(L), [0.0, L, -L]])
    br = screw_motion_branches(z, 10, alpha)
    assert set(br) == set(FAMILIES)
    for name in FAMILIES:
        t1, t2 = br[name]
        assert t1.shape == z.shape and t2.shape == z.shape
        U = screw_motion_state(t1, t2)
        worst = max(np.max(np.abs(res(m, U[j], (0.0, 0.0, z[j])))) for j in range(len(z)))
        assert worst < 1e-12, (name, worst)


@pytest.mark.parametrize("alpha", ALPHAS + [0.2, 2.9])
def test_screw_families_match_B7_B9(alpha):
    """For 0 < z < L and alpha < pi, the literal formulas of the paper (mod 2 pi)."""
    m = ThreeUS(10, alpha)
    L, L1, L2 = m.L, m.L1, m.L2
    z = z_grid(L)
    t2 = np.arccos(1 - z ** 2 / L ** 2)                       # B.7
    c = L2 * np.sqrt(1 - (1 - z ** 2 / L ** 2) ** 2)
    root = np.sqrt(c ** 2 + L1 ** 2 - z ** 2)
    b9 = {"plus_zero": (2 * np.arctan((L1 - root) / (c + z)), t2),
          "plus_pi": (2 * np.arctan((L1 + root) / (c + z)), t2),
          "minus_zero": (np.pi - 2 * np.arctan((L1 + root) / (c + z)), -t2),
          "minus_pi": (np.pi - 2 * np.arctan((L1 - root) / (c + z)), -t2)}
    br = m.screw_motion(z)
    for name in FAMILIES:
        np.testing.assert_allclose(wrap(br[name][0] - b9[name][0]), 0.0, atol=1e-9)
        np.testing.assert_allclose(br[name][1], b9[name][1], atol=1e-9)
        # B.8 holds
        t1, tt2 = br[name]
        np.testing.assert_allclose(L1 * np.sin(t1) + L2 * np.sin(tt2) * np.cos(t1), z, atol=1e-12)
        # B.3: the tip stays at distance R from the axis
        x = -L2 * np.cos(tt2)
        y = L1 * np.cos(t1) - L2 * np.sin(tt2) * np.sin(t1)
        np.testing.assert_allclose(np.hypot(10 + x, y), 10.0, atol=1e-12)


@pytest.mark.parametrize("alpha", [4 * np.pi / 3, 3 * np.pi / 2])
def test_screw_families_B9_signs_swap_for_alpha_above_pi(alpha):
    m = ThreeUS(10, alpha)
    L, L1, L2 = m.L, m.L1, m.L2
    assert L1 < 0
    z = z_grid(L)
    c = L2 * np.sqrt(1 - (1 - z ** 2 / L ** 2) ** 2)
    root = np.sqrt(c ** 2 + L1 ** 2 - z ** 2)
    br = m.screw_motion(z)
    np.testing.assert_allclose(wrap(br["plus_zero"][0] - 2 * np.arctan((L1 + root) / (c + z))), 0,
                               atol=1e-9)
    np.testing.assert_allclose(wrap(br["plus_pi"][0] - 2 * np.arctan((L1 - root) / (c + z))), 0,
                               atol=1e-9)


@pytest.mark.parametrize("alpha", ALPHAS)
def test_spurious_pairings_are_not_solutions(alpha):
    """B.9's 2 arctan(...) with t2 < 0, or pi - 2 arctan(...) with t2 > 0, violate B.8."""
    m = ThreeUS(10, alpha)
    L = m.L
    z = z_grid(L, n=9, lo=0.1, hi=0.9)
    br = m.screw_motion(z)
    c = m.L2 * np.sqrt(1 - (1 - z ** 2 / L ** 2) ** 2)
    n_wrong = 0
    for good, t2_sign in [("plus_zero", -1), ("plus_pi", -1), ("minus_zero", 1), ("minus_pi", 1)]:
        t1 = br[good][0]
        t2 = t2_sign * np.arccos(1 - z ** 2 / L ** 2)
        for j in range(len(z)):
            r = res(m, screw_motion_state(t1[j], t2[j]), (0, 0, z[j]))
            assert np.max(np.abs(r[3:5])) < 1e-12  # identical legs: G is on the axis
            # z_G - z = L1 sin t1 + L2 sin(t2) cos t1 - z = 2 sign(t2) c cos(t1): B.8 fails
            # unless t1 = pi/2, where the wrong pairing happens to be the other family
            assert abs(r[5] - 2 * t2_sign * c[j] * np.cos(t1[j])) < 1e-12
            n_wrong += abs(r[5]) > 0.1
    assert n_wrong >= 4 * len(z) - 2


@pytest.mark.parametrize("alpha", ALPHAS_WIDE)
def test_fold_at_z_equals_L(alpha):
    m = ThreeUS(10, alpha)
    L = m.L
    br = m.screw_motion(L)
    s = 1.0 if alpha < np.pi else -1.0
    for a, b, t1_fold, t2_fold in [("plus_zero", "plus_pi", np.pi / 2 - alpha / 2, np.pi / 2),
                                   ("minus_zero", "minus_pi", s * np.pi - np.pi / 2 + alpha / 2,
                                    -np.pi / 2)]:
        assert abs(br[a][0] - br[b][0]) < 1e-12
        assert abs(br[a][0] - t1_fold) < 1e-12
        assert abs(br[a][1] - t2_fold) < 1e-12 and abs(br[b][1] - t2_fold) < 1e-12
        u = screw_motion_state(*br[a])
        # x = -L2 cos t2 = 0: each tip is straight above its base joint
        np.testing.assert_allclose(m.leg_tips(u), m.base_points() + [0, 0, L], atol=1e-12)
    # just below the fold the two roots separate like sqrt(L - z)
    for eps in (1e-4, 1e-6):
        b = m.screw_motion(L * (1 - eps))
        gap = abs(b["plus_pi"][0] - b["plus_zero"][0])
        assert 0 < gap
        b2 = m.screw_motion(L * (1 - eps / 4))
        ratio = gap / abs(b2["plus_pi"][0] - b2["plus_zero"][0])
        assert abs(ratio - 2.0) < 1e-2


def _jac_u(m, u, z, h=1e-6):
    J = np.empty((6, 6))
    for k in range(6):
        up, um = np.array(u, float), np.array(u, float)
        up[k] += h
        um[k] -= h
        J[:, k] = (res(m, up, (0, 0, z)) - res(m, um, (0, 0, z))) / (2 * h)
    return J


@pytest.mark.parametrize("alpha", ALPHAS)
def test_fold_is_a_turning_point(alpha):
    """At z = L, dR/du is singular (corank 1) while [dR/du, dR/dz] has full rank."""
    m = ThreeUS(10, alpha)
    L = m.L
    for name in ("plus_zero", "minus_pi"):
        u = screw_motion_state(*m.screw_motion(L)[name])
        sv = np.linalg.svd(_jac_u(m, u, L), compute_uv=False)
        assert sv[-1] < 1e-7 * sv[0] and sv[-2] > 1e-2 * sv[0]
        J = np.column_stack([_jac_u(m, u, L), [0, 0, 0, 0, 0, -1]])
        assert np.linalg.svd(J, compute_uv=False)[-1] > 1e-2
        u = screw_motion_state(*m.screw_motion(0.5 * L)[name])
        sv = np.linalg.svd(_jac_u(m, u, 0.5 * L), compute_uv=False)
        assert sv[-1] > 1e-2 * sv[0]


@pytest.mark.parametrize("alpha", ALPHAS_WIDE)
def test_bifurcation_points_at_z_zero(alpha):
    m = ThreeUS(10, alpha)
    L = m.L
    s = 1.0 if alpha < np.pi else -1.0
    br = m.screw_motion(0.0)
    assert abs(br["plus_zero"][0]) < 1e-15 and abs(br["minus_zero"][0]) < 1e-15
    assert abs(br["plus_pi"][0] - s * np.pi) < 1e-15 and abs(br["minus_pi"][0] - s * np.pi) < 1e-15
    for name in FAMILIES:
        assert br[name][1] == 0.0
    # B.6: dz/dt2 -> +-L / sqrt(2), i.e. dt2/dz = +-sqrt(2)/L on the plus / minus families
    h = 1e-7 * L
    b = m.screw_motion(np.array([-h, h]))
    for name, sign in [("plus_zero", 1), ("plus_pi", 1), ("minus_zero", -1), ("minus_pi", -1)]:
        slope = (b[name][1][1] - b[name][1][0]) / (2 * h)
        assert abs(slope - sign * np.sqrt(2) / L) < 1e-6 / L
    # the families are analytic through z = 0: mirror symmetric up to 2 pi
    z = z_grid(L, n=7)
    bp, bm = m.screw_motion(z), m.screw_motion(-z)
    for name in FAMILIES:
        np.testing.assert_allclose(wrap(bm[name][0] + bp[name][0]), 0.0, atol=1e-12)
        np.testing.assert_allclose(bm[name][1], -bp[name][1], atol=1e-15)
    # t1 is differentiable through z = 0 (one-sided slopes agree), with the slopes of the
    # linearised B.8, t1 ~ (z -+ c)/L1 about 0 and s pi, c ~ sqrt(2) L2 z / L:
    k0 = (1 - np.sqrt(2) * np.sin(alpha / 2)) / (10 * np.sin(alpha))
    kpi = -(1 + np.sqrt(2) * np.sin(alpha / 2)) / (10 * np.sin(alpha))
    h = 1e-6 * L
    b = m.screw_motion(np.array([-h, 0.0, h]))
    for name, k in [("plus_zero", k0), ("plus_pi", kpi), ("minus_zero", -kpi), ("minus_pi", -k0)]:
        t1 = b[name][0]
        for slope in ((t1[2] - t1[1]) / h, (t1[1] - t1[0]) / h):
            assert abs(slope - k) < 1e-4 * (abs(k) + 1 / L)


@pytest.mark.parametrize("alpha", ALPHAS)
def test_two_leg_modes_share_the_platform(alpha):
    """plus_zero/minus_zero (and plus_pi/minus_pi) reach the same tip: legs can be mixed."""
    m = ThreeUS(10, alpha)
    z = z_grid(m.L, n=9, lo=0.05, hi=0.95)
    br = m.screw_motion(z)
    for a, b in [("plus_zero", "minus_zero"), ("plus_pi", "minus_pi")]:
        Ua, Ub = screw_motion_state(*br[a]), screw_motion_state(*br[b])
        np.testing.assert_allclose(m.leg_tips(Ua), m.leg_tips(Ub), atol=1e-12)
        for j in range(len(z)):
            mixed = np.concatenate([Ua[j, :2], Ua[j, 2:4], Ub[j, 4:]])  # legs 1, 2 | leg 3
            assert np.max(np.abs(res(m, mixed, (0, 0, z[j])))) < 1e-12
            assert np.max(np.abs(mixed - Ua[j])) > 1e-3  # a genuinely different state
    # while the two platform poses differ (opposite screw rotation)
    Ua, Ub = screw_motion_state(*br["plus_zero"]), screw_motion_state(*br["plus_pi"])
    assert np.min(np.linalg.norm(m.leg_tips(Ua) - m.leg_tips(Ub), axis=-1)) > 1e-3


def test_screw_motion_precision_near_zero():
    """t2 from the arcsin form keeps full relative precision where arccos(1 - z^2/L^2) does not."""
    m = ThreeUS()
    z = 1e-9
    t2 = m.screw_motion(z)["plus_zero"][1]
    assert abs(t2 - np.sqrt(2) * z / m.L) < 1e-12 * t2


def test_screw_motion_validation_and_shapes():
    m = ThreeUS()
    with pytest.raises(ValueError, match=r"`z` must lie in \[-L, L\]"):
        m.screw_motion(m.L * 1.01)
    with pytest.raises(ValueError, match="`z` must be finite"):
        m.screw_motion([0.0, np.nan])
    with pytest.raises(ValueError, match="`alpha`"):
        screw_motion_branches(1.0, 10, 0.0)
    b = screw_motion_branches(np.zeros((2, 3)))
    assert b["plus_pi"][0].shape == (2, 3)
    assert screw_motion_state(0.1, np.zeros(4)).shape == (4, 6)
    np.testing.assert_array_equal(screw_motion_state(1.0, 2.0), [1, 2, 1, 2, 1, 2])
    # the default geometry is the paper's, and the method agrees with the function
    np.testing.assert_array_equal(m.screw_motion(3.0)["minus_pi"][0],
                                  screw_motion_branches(3.0)["minus_pi"][0])


def test_alpha_pi():
    """alpha = pi (L1 = 0 up to rounding): t1 is free at z = 0; the families still solve."""
    m = ThreeUS(10, np.pi)
    z = np.array([0.0, 1e-6, 5.0, 19.9])
    b = m.screw_motion(z)
    for name in FAMILIES:
        for j in range(len(z)):
            u = screw_motion_state(b[name][0][j], b[name][1][j])
            assert np.max(np.abs(res(m, u, (0, 0, z[j])))) < 1e-12


# --- the continuation problem -------------------------------------------------------------------
def test_problem_with_continuation():
    from flexkin.continuation import Problem

    m = ThreeUS()
    p = m.problem(vertical())
    assert isinstance(p, Problem)
    assert p.n == 6 and p.lam_name == "z"
    assert tuple(p.state_names) == m.joint_names
    assert dict(p.params) == {"R": 10.0, "alpha": np.pi / 2, "rho": 0.0, "phi": 0.0}
    assert p.name == "ThreeUS(R=10, alpha=1.5708) / vertical(rho=0, phi=0)"
    z = 6.0
    for name, (t1, t2) in m.screw_motion(z).items():
        u = screw_motion_state(t1, t2)
        assert np.max(np.abs(p.residual(u, z))) < 1e-12
        np.testing.assert_allclose(p.jacobian(u, z)[:, :6], _jac_u(m, u, z), atol=1e-6)
        np.testing.assert_allclose(p.jacobian(u, z)[:, 6], [0, 0, 0, 0, 0, -1], atol=1e-12)
    pc = ThreeUS(10, 1.0).problem(circle(ThreeUS(10, 1.0).L2, ThreeUS(10, 1.0).L1))
    assert pc.lam_name == "phi"
    assert np.max(np.abs(pc.residual(ThreeUS(10, 1.0).self_motion(0.7), 0.7))) < 1e-12
