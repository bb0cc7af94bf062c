"""studies.figures: the drawn data of the projected diagram and of the poses."""

import math

import matplotlib
import numpy as np
import pytest
from matplotlib.colors import to_rgba

from flexkin.continuation import Problem, continue_branch
from flexkin.continuation.diagram import Diagram
from flexkin.continuation import explore
from flexkin.models import ThreeUS, screw_motion_branches, screw_motion_state, vertical
from flexkin.studies.figures import (auto_labels, diagram_figure, leg_groups, plot_diagram, plot_poses,
                             resolve_label)

matplotlib.use("Agg")

R, ALPHA = 10.0, np.pi / 2
L = 2 * R * math.sin(ALPHA / 2)
TWO_PI = 2 * np.pi
SHIFTS = np.array([0, 0, TWO_PI, TWO_PI, 2 * TWO_PI, 2 * TWO_PI])
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def mech():
    return ThreeUS(R, ALPHA)


@pytest.fixture(scope="module")
def diagram(mech):
    p = mech.problem(vertical(0.0, 0.0))
    u0 = screw_motion_state(*screw_motion_branches(5.0, R, ALPHA)["plus_zero"])
    return explore(p, u0, 5.0, lam_range=(-20.0, 20.0))


@pytest.fixture(scope="module")
def ax(diagram):
    return plot_diagram(diagram, samples=150)


@pytest.fixture(scope="module")
def pitchfork():
    p = Problem(lambda u, lam: [u[0] * (lam - u[0] ** 2)], 1)
    return explore(p, [0.0], -1.0, lam_range=(-1.0, 1.0))


def _collection(ax, gid):
    (c,) = [c for c in ax.collections if c.get_gid() == gid]
    return c


def _rows(xy):
    return {(round(float(x), 7), round(float(y), 7)) for x, y in np.asarray(xy)}


# --- groups ---------------------------------------------------------------------------
def test_leg_groups_from_names():
    assert leg_groups(ThreeUS.joint_names) == [("t11", "t21"), ("t12", "t22"), ("t13", "t23")]
    assert leg_groups(["u0", "u1"]) == []
    assert leg_groups(["t11", "t21", "t12"]) == []  # not a full grid
    assert leg_groups(["a11", "b21"]) == []  # different prefixes


# --- the projected diagram --------------------------------------------------------------
def test_one_line_per_branch_and_component(ax, diagram):
    info = ax.flexkin
    branch_lines = [ln for ln in ax.lines if str(ln.get_gid()).startswith("branch")]
    assert len(info.lines) == len(diagram.branches) * 6 == len(branch_lines)
    # the leg bands are separated at 2 pi k - pi
    seps = [ln for ln in ax.lines if ln not in branch_lines]
    assert sorted(round(float(ln.get_ydata()[0]), 9) for ln in seps) == \
        [round(np.pi, 9), round(3 * np.pi, 9)]
    assert info.groups == [("t11", "t21"), ("t12", "t22"), ("t13", "t23")]
    np.testing.assert_array_equal(info.shifts, SHIFTS)
    assert ax.get_xlabel() == "z"
    assert "joint angles (rad)" in ax.get_ylabel() and "2π, 4π" in ax.get_ylabel()


def test_line_data_are_the_branch_samples_with_shifts(diagram):
    """Without wrapping, every line is exactly (lam, u_j + shift_j) of the samples."""
    ax = plot_diagram(diagram, samples=120, wrap=False)
    for b in diagram.branches:
        _, U = b.sample(120)
        for j in range(6):
            line = ax.flexkin.lines[(b.id, j)]
            np.testing.assert_array_equal(line.get_xdata(), U[:, -1])
            np.testing.assert_array_equal(line.get_ydata(), U[:, j] + SHIFTS[j])


def test_lam_on_the_vertical_axis_as_in_the_paper(diagram):
    ax = plot_diagram(diagram, samples=60, wrap=False, lam_axis="y")
    b = diagram.branches[2]
    _, U = b.sample(60)
    line = ax.flexkin.lines[(b.id, 3)]
    np.testing.assert_array_equal(line.get_xdata(), U[:, 3] + SHIFTS[3])
    np.testing.assert_array_equal(line.get_ydata(), U[:, -1])
    assert ax.get_ylabel() == "z" and ax.get_xlabel().startswith("joint angles (rad)")
    xy = _collection(ax, "bifurcation").get_offsets()
    np.testing.assert_allclose(np.asarray(xy)[:, 1], 0.0, atol=1e-9)  # z = 0, on the y axis
    with pytest.raises(ValueError, match="`lam_axis`"):
        plot_diagram(diagram, lam_axis="z")


def test_wrapped_lines_are_the_samples_modulo_2pi_in_their_leg_band(ax, diagram):
    info = ax.flexkin
    assert info.windows[:6] == [(-np.pi, np.pi)] * 6 and info.windows[6] is None
    for b in diagram.branches:
        _, U = b.sample(150)
        for j in range(6):
            line = info.lines[(b.id, j)]
            x, y = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
            # on this diagram every branch fits its window: no break, no NaN
            assert not np.isnan(y).any()
            np.testing.assert_array_equal(x, U[:, -1])
            k = (y - U[:, j] - SHIFTS[j]) / TWO_PI
            np.testing.assert_allclose(k, np.round(k), atol=1e-12)
            assert np.ptp(np.round(k)) == 0  # one shift for the whole branch
            assert np.all(y >= SHIFTS[j] - np.pi - 1e-6) and np.all(y <= SHIFTS[j] + np.pi + 1e-6)


def test_colour_per_joint_kind_with_legend(ax, diagram):
    colours = {kind: {to_rgba(ax.flexkin.lines[(b.id, j)].get_color())
                      for b in diagram.branches for j in range(kind, 6, 2)} for kind in (0, 1)}
    assert len(colours[0]) == 1 and len(colours[1]) == 1 and colours[0] != colours[1]
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "t1i (t11, t12, t13)" in texts and "t2i (t21, t22, t23)" in texts
    assert any(t.startswith("bifurcation point (2)") for t in texts)
    assert any(t.startswith("fold") and "(16)" in t for t in texts)


def test_bifurcation_circles_at_the_planar_configurations(ax, diagram):
    c = _collection(ax, "bifurcation")
    assert to_rgba(c.get_edgecolor()[0]) == to_rgba("red")
    assert len(c.get_facecolor()) == 0 or c.get_facecolor()[0][3] == 0  # open circles
    xy = c.get_offsets()
    # (t1i, t2i) = (0, 0) and (pi, 0) at z = 0 on every leg band, pi on both window edges
    assert _rows(xy) == {(0.0, round(k * np.pi, 7)) for k in range(-1, 6)}
    assert len(xy) == 7


def test_one_red_circle_per_bifurcation_point_of_a_scalar_problem(pitchfork):
    ax = plot_diagram(pitchfork)
    assert len(pitchfork.bifurcation_points) == 1
    xy = _collection(ax, "bifurcation").get_offsets()
    assert len(xy) == len(pitchfork.bifurcation_points)
    bp = pitchfork.bifurcation_points[0]
    np.testing.assert_allclose(xy[0], [bp.lam, bp.U[0]], atol=1e-12)
    assert ax.flexkin.groups == [] and not ax.flexkin.shifts.any()  # generic: no shift
    assert ax.get_xlabel() == "lam"


def test_red_circles_without_wrapping_match_the_points(diagram):
    ax = plot_diagram(diagram, samples=20, wrap=False)
    expected = _rows([(p.lam, p.U[j] + SHIFTS[j]) for p in diagram.bifurcation_points
                      for j in range(6)])
    assert _rows(_collection(ax, "bifurcation").get_offsets()) == expected


def test_folds_are_black_markers_at_plus_minus_L(ax, diagram):
    c = _collection(ax, "fold")
    assert to_rgba(c.get_facecolor()[0]) == to_rgba("black")
    xy = np.asarray(c.get_offsets())
    np.testing.assert_allclose(np.abs(xy[:, 0]), L, rtol=1e-9)
    drawn = _rows(xy)
    for f in diagram.folds:  # every fold on every curve (wrapped like the lines)
        for j in range(6):
            y = (f.U[j] + np.pi) % TWO_PI - np.pi + SHIFTS[j]
            assert (round(f.lam, 7), round(y, 7)) in drawn


def test_labels_by_point_branch_and_state(diagram):
    bif0 = [p for p in diagram.bifurcation_points if abs(p.U[0]) < 1e-6][0]
    U = diagram.branches[3].states(1.0)
    labels = {"A": bif0.id, "B": (3, 2.5), "C": U}
    ax = plot_diagram(diagram, samples=30, labels=labels)
    info = ax.flexkin
    assert set(info.texts) == {"A", "B", "C"}
    assert [t.get_text() for t in info.texts.values()] == ["A", "B", "C"]
    np.testing.assert_array_equal(info.labels["A"], bif0.U)
    np.testing.assert_array_equal(info.labels["B"], diagram.branches[3].states(2.5))
    np.testing.assert_array_equal(info.labels["C"], U)
    squares = _rows(_collection(ax, "label").get_offsets())
    for lab in "ABC":
        V = info.labels[lab]
        for j in range(6):
            y = (V[j] + np.pi) % TWO_PI - np.pi + SHIFTS[j]
            assert (round(V[-1], 7), round(y, 7)) in squares or \
                (round(V[-1], 7), round(y + TWO_PI, 7)) in squares
        # the letter is anchored on one of its squares
        anchor = tuple(round(float(v), 7) for v in info.texts[lab].xy)
        assert anchor in squares


def test_label_errors(diagram):
    with pytest.raises(ValueError, match="no point with id 99"):
        resolve_label(diagram, 99)
    with pytest.raises(ValueError, match="no branch with id 99"):
        resolve_label(diagram, (99, 0.0))
    with pytest.raises(ValueError, match="a label must be"):
        resolve_label(diagram, [1.0, 2.0])


def test_auto_labels_are_the_papers_A_to_E(diagram):
    labels = auto_labels(diagram)
    assert list(labels) == ["A", "B", "C", "D", "E"]
    pts = {k: diagram.points[v] for k, v in labels.items() if isinstance(v, int)}
    assert set(pts) == {"A", "C", "E"}
    # A: planar (0, 0) (nearest the start), C: the turning point at z = L, E: planar (pi, 0)
    assert pts["A"].kind == pts["E"].kind == "multiple bifurcation"
    assert np.max(np.abs(pts["A"].U)) < 1e-8
    np.testing.assert_allclose(pts["E"].U[0:6:2], np.pi, atol=1e-8)
    assert pts["C"].kind == "fold" and abs(pts["C"].lam - L) < 1e-9
    # B, D regular points of the same branch, legs 1 and 2 alike, leg 3 in the other mode
    (bB, sB), (bD, sD) = labels["B"], labels["D"]
    assert bB == bD and sB > sD
    for lab in "BD":
        U = resolve_label(diagram, labels[lab])
        assert 0 < U[-1] < L
        np.testing.assert_allclose(U[0:2], U[2:4], atol=1e-9)
        assert abs(U[5] + U[1]) < 1e-9  # t23 = -t21: the other leg configuration


def test_wrapping_breaks_lines_instead_of_drawing_vertical_ones():
    """u = lam on [0, 20], u an angle: 3 wraps at pi, 3 pi, 5 pi, drawn as breaks."""
    p = Problem(lambda u, lam: [u[0] - lam], 1, periods=[TWO_PI, None], state_names=["t"])
    br = continue_branch(p, [0.0], 0.0, lam_range=(0.0, 20.0))
    dg = Diagram(p.names, p)
    dg.add_branch(br)
    ax = plot_diagram(dg, samples=500)
    assert ax.flexkin.windows[0] == (-np.pi, np.pi)
    (line,) = ax.lines
    x, y = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
    assert np.count_nonzero(np.isnan(y)) == 3
    ok = ~np.isnan(y)
    assert np.all(y[ok] >= -np.pi - 1e-12) and np.all(y[ok] <= np.pi + 1e-12)
    pieces = np.split(np.arange(len(y)), np.flatnonzero(np.isnan(y)))
    for piece in pieces:
        piece = piece[~np.isnan(y[piece])]
        assert np.max(np.abs(np.diff(y[piece]))) < 0.1  # no vertical line
        np.testing.assert_allclose(np.exp(1j * y[piece]), np.exp(1j * x[piece]), atol=1e-9)
    # each piece is continued to the window edges at the crossing
    for k, c in enumerate((np.pi, 3 * np.pi, 5 * np.pi)):
        i = np.flatnonzero(np.isnan(y))[k]
        assert y[i - 1] == pytest.approx(np.pi) and y[i + 1] == pytest.approx(-np.pi)
        assert x[i - 1] == pytest.approx(c, abs=1e-6) and x[i + 1] == pytest.approx(c, abs=1e-6)
    # no wrapping asked: one unbroken line
    ax2 = plot_diagram(dg, samples=500, wrap=False)
    assert not np.isnan(np.asarray(ax2.lines[0].get_ydata())).any()


def test_singular_branches_are_drawn_through_their_columns():
    """A branch of kind "singular" (traced on an augmented system) is drawn from
    ``DiagramBranch.states`` (its columns); dashed beside regular branches, with a
    legend entry for the dash; solid when every branch is singular (the title says so)."""
    aug = Problem(lambda u, lam: [u[0] - np.sin(lam), u[1] - u[0] ** 2], 2)
    br = continue_branch(aug, [0.0, 0.0], 0.0, lam_range=(0.0, 3.0))
    base = Problem(lambda u, lam: [u[0] - lam], 1, state_names=["x"])
    reg = continue_branch(base, [0.0], 0.0, lam_range=(0.0, 3.0))
    dg = Diagram(("x", "lam"), None, periods=[0.0, 0.0])
    b = dg.add_branch(br, kind="singular", columns=[0, 2])
    ax = plot_diagram(dg, samples=64)
    line = ax.flexkin.lines[(b.id, 0)]
    _, U = b.sample(64)
    np.testing.assert_array_equal(line.get_xdata(), U[:, 1])
    np.testing.assert_array_equal(line.get_ydata(), U[:, 0])
    assert line.get_linestyle() == "-"
    assert "1 branch (all curves of singular points)" in ax.get_title()
    dg.add_branch(reg)
    ax = plot_diagram(dg, samples=64)
    assert ax.flexkin.lines[(0, 0)].get_linestyle() == "--"
    assert ax.flexkin.lines[(1, 0)].get_linestyle() == "-"
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "dashed: curve of singular points" in texts
    assert "(1 curve of singular points, dashed)" in ax.get_title()


def test_bad_arguments(diagram):
    with pytest.raises(ValueError, match="unknown component 'nope'"):
        plot_diagram(diagram, pairs=[("nope", "t21")])
    with pytest.raises(ValueError, match="one value per state component"):
        plot_diagram(diagram, shifts=[1.0, 2.0])
    with pytest.raises(ValueError, match="`samples` must be an integer >= 2"):
        plot_diagram(diagram, samples=1)
    with pytest.raises(ValueError, match="`color_by`"):
        plot_diagram(diagram, color_by="rainbow")


# --- poses ----------------------------------------------------------------------------
def test_poses_one_panel_per_state_with_green_reference(mech):
    b = screw_motion_branches(np.array([0.0, 7.0, L]), R, ALPHA)
    us = [screw_motion_state(b["plus_zero"][0][k], b["plus_zero"][1][k]) for k in range(3)]
    states = {"A": us[0], "B": np.append(us[1], 7.0), "C": np.append(us[2], L)}
    fig = plot_poses(mech, states, lam_name="z")
    assert len(fig.axes) == 3
    assert [a.get_title() for a in fig.axes] == ["A", "B:  z = 7", "C:  z = 14.14"]
    ref = mech.pose(np.zeros(6))
    for a, u in zip(fig.axes, us):
        green = [ln for ln in a.lines if ln.get_gid() == "reference"]
        assert len(green) == 4 and all(to_rgba(ln.get_color()) == to_rgba("tab:green")
                                       for ln in green)
        np.testing.assert_allclose(np.array(green[0].get_data_3d()).T, ref.legs[0])
        pose = mech.pose(u)
        for i in range(3):
            (leg,) = [ln for ln in a.lines if ln.get_gid() == f"leg{i + 1}"]
            np.testing.assert_allclose(np.array(leg.get_data_3d()).T, pose.legs[i])
        # equal aspect: box proportional to the data ranges
        ranges = np.array([np.ptp(a.get_xlim()), np.ptp(a.get_ylim()), np.ptp(a.get_zlim())])
        box = np.array(a.get_box_aspect())
        np.testing.assert_allclose(box / box[0], ranges / ranges[0], rtol=1e-9)
    # same limits in every panel
    assert len({tuple(a.get_xlim()) + tuple(a.get_zlim()) for a in fig.axes}) == 1


def test_poses_errors(mech):
    with pytest.raises(ValueError, match="n = 6 values"):
        plot_poses(mech, [np.zeros(3)])
    with pytest.raises(ValueError, match="one label per state"):
        plot_poses(mech, [np.zeros(6)], labels=["A", "B"])
    with pytest.raises(TypeError, match="pose"):
        plot_poses(object(), [np.zeros(6)])


# --- both -----------------------------------------------------------------------------
def test_diagram_figure_writes_both_pngs_with_the_same_labels(diagram, mech, tmp_path):
    out = diagram_figure(diagram, mech, vertical(0.0, 0.0), tmp_path / "figs", samples=100)
    for key in ("diagram", "poses"):
        data = out[key].read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 20_000
    assert list(out["labels"]) == ["A", "B", "C", "D", "E"]
    for lab, where in auto_labels(diagram).items():
        np.testing.assert_array_equal(out["labels"][lab], resolve_label(diagram, where))


def test_a_new_figure_fits_a_page(pitchfork):
    ax = plot_diagram(pitchfork)
    fig = ax.figure
    assert fig.get_figwidth() <= 7.5 and fig.get_layout_engine() is None
    assert ax.get_xlabel() == "lam" and ax.get_ylabel() == "state"
