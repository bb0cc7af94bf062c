"""studies.figures: what a reader sees, measured on the drawn figures.

The two figures of the paper (vertical path, Fig. 3; circle (rho, z) = (10, 10),
Fig. 4) as :func:`diagram_figure` writes them, drawn with the Agg renderer:
letters never overlap and sit on the branch they name, the legend explains every
line style and marker, angles in the titles are in degrees, a periodic
parameter spans one period with the cut curves marked, and both figures fit
the text width of a page.
"""

import math
from itertools import combinations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.lines import Line2D
from matplotlib.figure import Figure

from flexkin.continuation import explore
from flexkin.models import ThreeUS, circle, screw_motion_branches, screw_motion_state, vertical
from flexkin.studies.figures import auto_labels, diagram_figure, plot_diagram

R, ALPHA = 10.0, np.pi / 2
PAGE = 7.5  # inches: the text width of a page, with margins to spare


@pytest.fixture(scope="module")
def mech():
    return ThreeUS(R, ALPHA)


@pytest.fixture(scope="module")
def cases(mech, tmp_path_factory):
    out = {}
    pv = vertical(0.0, 0.0)
    u0 = screw_motion_state(*screw_motion_branches(5.0, R, ALPHA)["plus_zero"])
    dv = explore(mech.problem(pv), u0, 5.0, lam_range=(-20.0, 20.0))
    pc = circle(10.0, 10.0)
    dc = explore(mech.problem(pc), mech.gyration(np.pi / 6), np.pi / 6,
                 lam_range=(-4 * np.pi, 4 * np.pi))
    for name, dg, path in (("vertical", dv, pv), ("circle", dc, pc)):
        res = diagram_figure(dg, mech, path, tmp_path_factory.mktemp(name), samples=200)
        fig = res["figure"]
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        pcanvas = FigureCanvasAgg(res["poses_figure"])
        pcanvas.draw()
        out[name] = dict(dg=dg, fig=fig, ax=fig.axes[0], r=canvas.get_renderer(),
                         poses=res["poses_figure"], pr=pcanvas.get_renderer(), res=res)
    return out


NAMES = ["vertical", "circle"]


def _pieces(line):
    """The pieces (between NaN breaks) of a drawn line, as (m, 2) arrays."""
    xy = np.column_stack([np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)])
    bad = np.isnan(xy).any(axis=1)
    out, cur = [], []
    for p, b in zip(xy, bad):
        if b:
            if cur:
                out.append(np.array(cur))
            cur = []
        else:
            cur.append(p)
    if cur:
        out.append(np.array(cur))
    return out


def _dist_to_polyline(q, P):
    a, b = P[:-1], P[1:]
    if len(a) == 0:
        return float(np.linalg.norm(P[0] - q))
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab),
                                                               1e-300), 0, 1)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - q, axis=1)))


@pytest.mark.parametrize("name", NAMES)
def test_letters_never_overlap(cases, name):
    c = cases[name]
    texts = c["ax"].flexkin.texts
    assert len(texts) >= 4
    boxes = {lab: t.get_window_extent(c["r"]) for lab, t in texts.items()}
    for (a, ba), (b, bb) in combinations(boxes.items(), 2):
        assert not ba.overlaps(bb), f"{a} and {b} overlap: {ba} {bb}"
    axbox = c["ax"].get_window_extent(c["r"])
    title = c["ax"].title.get_window_extent(c["r"])
    for lab, bb in boxes.items():
        assert axbox.x0 <= bb.x0 and bb.x1 <= axbox.x1 and axbox.y0 <= bb.y0 and bb.y1 <= axbox.y1
        assert not bb.overlaps(title)


@pytest.mark.parametrize("name", NAMES)
def test_each_letter_sits_on_the_branch_it_names(cases, name):
    """The anchor of each letter is a point of a drawn curve of its branch (within
    1 pixel), and the letter is within 45 points of its anchor."""
    c = cases[name]
    ax, dg = c["ax"], c["dg"]
    info = ax.flexkin
    labels = auto_labels(dg)
    assert set(labels) == set(info.texts)
    px = c["fig"].dpi / 72.0
    for lab, where in labels.items():
        bids = [where[0]] if isinstance(where, tuple) else dg.points[where].branches
        t = info.texts[lab]
        a = ax.transData.transform(t.xy)
        d = min(_dist_to_polyline(a, ax.transData.transform(P))
                for b in bids for j in info.components for P in _pieces(info.lines[(b, j)]))
        assert d <= 1.0, (lab, d)
        bb = t.get_window_extent(c["r"])
        gap = math.hypot(max(bb.x0 - a[0], 0, a[0] - bb.x1), max(bb.y0 - a[1], 0, a[1] - bb.y1))
        assert gap <= 45 * px, (lab, gap / px)


def test_auto_labels_name_distinct_states(cases):
    """On the circle the branch starts at a bifurcation point: no second letter on it."""
    for name in NAMES:
        dg = cases[name]["dg"]
        info = cases[name]["ax"].flexkin
        for a, b in combinations(info.labels, 2):
            d = np.max(np.abs(dg.wrap(info.labels[a] - info.labels[b])))
            assert d > 1e-2, (name, a, b, d)


@pytest.mark.parametrize("name", NAMES)
def test_legend_explains_every_line_style_and_marker(cases, name):
    ax = cases[name]["ax"]
    leg = ax.get_legend()
    handles = leg.legend_handles
    used = {ln.get_linestyle() for ln in ax.lines
            if ln.get_visible() and len(ln.get_xdata()) and ln.get_linestyle() != "None"}
    shown = {h.get_linestyle() for h in handles if isinstance(h, Line2D)}
    assert used <= shown, (used, shown)
    texts = [t.get_text() for t in leg.get_texts()]
    for coll in ax.collections:
        if not str(coll.get_label()).startswith("_") and coll.get_gid() in (
                "bifurcation", "fold", "label"):
            assert coll.get_label() in texts
    cut_marks = [cl for cl in ax.collections if str(cl.get_gid()).startswith("cut")]
    if cut_marks:
        assert any(t.startswith("curve cut at a period end") for t in texts)


def test_vertical_leg_band_boundaries_are_in_the_legend(cases):
    ax = cases["vertical"]["ax"]
    seps = [ln for ln in ax.lines if ln.get_gid() == "separator"]
    assert sorted(round(float(ln.get_ydata()[0]), 9) for ln in seps) == \
        [round(np.pi, 9), round(3 * np.pi, 9)]
    assert {ln.get_linestyle() for ln in seps} == {":"}
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(t.startswith("boundary between leg bands") for t in texts)


def test_periodic_parameter_spans_one_period_and_cuts_are_marked(cases):
    # a window starting at phi = 1 rad cuts curves that the automatic window (starting at a
    # crossing) leaves whole
    fig = Figure(figsize=(7, 5))
    FigureCanvasAgg(fig)
    ax = plot_diagram(cases["circle"]["dg"], ax=fig.add_subplot(), wrap={"phi": 1.0},
                      samples=200)
    info = ax.flexkin
    lo, hi = info.windows[-1]
    assert hi - lo == pytest.approx(2 * np.pi, abs=1e-12)
    assert ax.get_xlim() == pytest.approx((lo, hi), abs=1e-12)
    marks = np.vstack([np.asarray(cl.get_offsets()) for cl in ax.collections
                       if str(cl.get_gid()).startswith("cut")])
    n_inner = 0
    for line in info.lines.values():
        pieces = _pieces(line)
        for k, P in enumerate(pieces):
            ends = ([P[0]] if k > 0 else []) + ([P[-1]] if k < len(pieces) - 1 else [])
            for e in ends:  # every end that is not an end of the branch is marked
                n_inner += 1
                assert np.min(np.max(np.abs(marks - e), axis=1)) < 1e-6, e
    assert n_inner > 0
    # the marks sit on the window edges: x at lo or hi, or y at a window edge of its band
    edges_x = np.minimum(np.abs(marks[:, 0] - lo), np.abs(marks[:, 0] - hi))
    assert np.count_nonzero(edges_x < 1e-9) > 0


@pytest.mark.parametrize("name", NAMES)
def test_titles_give_angles_in_degrees(cases, name):
    c = cases[name]
    title = c["ax"].get_title()
    assert "alpha=90°" in title and "1.5708" not in title
    if name == "vertical":
        assert "vertical(rho=0, phi=0°)" in title
        assert [a.get_title().split(":")[0] for a in c["poses"].axes] == list("ABCDE")
    else:
        for a in c["poses"].axes:
            head = a.get_title()
            assert "phi = " in head and head.endswith("°"), head
            deg = float(head.split("phi = ")[1].rstrip("°"))
            lab = head.split(":")[0]
            assert deg == pytest.approx(math.degrees(c["res"]["labels"][lab][-1]), abs=0.05)


@pytest.mark.parametrize("name", NAMES)
def test_figures_fit_a_page_and_texts_do_not_collide(cases, name):
    c = cases[name]
    fig, ax, r = c["fig"], c["ax"], c["r"]
    assert fig.get_figwidth() <= PAGE and fig.get_figheight() <= 9.0
    # axis labels present, clear of the tick labels and of the legend
    assert ax.get_xlabel() and ax.get_ylabel()
    xl, yl = ax.xaxis.label.get_window_extent(r), ax.yaxis.label.get_window_extent(r)
    ticks = [t.get_window_extent(r) for t in ax.get_xticklabels() + ax.get_yticklabels()
             if t.get_text() and t.get_visible()]
    assert ticks
    for tb in ticks:
        assert not xl.overlaps(tb) and not yl.overlaps(tb)
    leg = ax.get_legend().get_window_extent(r)
    assert not leg.overlaps(xl) and not leg.overlaps(ax.get_window_extent(r))
    figbox = fig.bbox
    for bb in (leg, xl, yl, ax.title.get_window_extent(r)):
        assert figbox.x0 <= bb.x0 and bb.x1 <= figbox.x1 and figbox.y0 <= bb.y0 and bb.y1 <= figbox.y1
    # the poses: at most 3 panels a row, titles clear of each other and of the suptitle
    pf, pr = c["poses"], c["pr"]
    assert pf.get_figwidth() <= PAGE
    n = len(pf.axes)
    rows = {round(a.get_position().y0, 6) for a in pf.axes}
    assert len(rows) == math.ceil(n / 3)
    titles = [a.title.get_window_extent(pr) for a in pf.axes]
    sup = pf._suptitle.get_window_extent(pr)
    for a, b in combinations(titles, 2):
        assert not a.overlaps(b)
    for tb in titles:
        assert not tb.overlaps(sup)
    for a in pf.axes:  # the frame is shown by a triad x, y, z in every panel
        assert sorted(t.get_text() for t in a.texts if str(t.get_gid()).startswith("triad")) == \
            ["x", "y", "z"]
