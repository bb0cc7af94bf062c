r"""Figures of bifurcation diagrams and mechanism poses (the seed paper's Figs. 3–4).

* :func:`plot_diagram` -- the projected bifurcation diagram of a
  :class:`continuation.diagram.Diagram` (Figs. 3a, 4a): every state component
  against ``lam``; for a mechanism whose joints come in per-leg groups
  ``(t1i, t2i)`` the legs are shifted apart by one period (``2 pi``, ``4 pi``),
  angles are wrapped into a window with the lines broken at the wrap,
  bifurcation points are open red circles, folds black dots, and labelled
  states (A, B, C, ...) black squares.
* :func:`plot_poses` -- 3-D drawings of a mechanism at given states (Figs. 3c,
  4b), with the planar configuration ``u = 0`` in green for reference.
* :func:`auto_labels` -- labels like the paper's A–E: the special points along
  one showcase branch (bifurcation points, folds) and regular points between
  them.
* :func:`diagram_figure` -- both figures with the same labels, as PNG files.
* :func:`diagram_axes` -- axes on a figure laid out for a paper page;
  :func:`describe` -- the mechanism and path in a title, angles in degrees.

Only the object-oriented matplotlib API is used (``matplotlib.figure.Figure``,
no ``pyplot``), so nothing depends on the backend. Branches are evaluated only
through :meth:`DiagramBranch.states` / :meth:`DiagramBranch.sample`, so
branches of kind ``"singular"`` (traced on an augmented system) are drawn like
regular ones (dashed when the diagram also has regular branches; when every
branch is singular, as on the self-motion of the circle path, the lines are
solid and the title says so).

The figures are laid out for a paper page (7 in wide, fixed margins: no
constrained layout), the letters A, B, ... are placed next to a square of their
state on the branch they name where they overlap no other letter, a periodic
``lam`` spans exactly one period, and curves cut at a window edge are marked
with small triangles pointing out of the window.

Examples
--------
>>> import numpy as np
>>> from flexkin.continuation import Problem
>>> from flexkin.continuation import explore
>>> from flexkin.studies.figures import plot_diagram
>>> pitchfork = Problem(lambda u, lam: [u[0] * (lam - u[0] ** 2)], 1)
>>> dg = explore(pitchfork, [0.0], -1.0, lam_range=(-1, 1))
>>> ax = plot_diagram(dg)
>>> ax.get_xlabel(), len(ax.flexkin.lines) == len(dg.branches)
('lam', True)
"""

from __future__ import annotations

import math
import numbers
import re
from dataclasses import dataclass, field
from pathlib import Path as FsPath

import numpy as np
from ..errors import InputError, InputTypeError

__all__ = ["DiagramPlot", "auto_labels", "describe", "diagram_axes", "diagram_figure",
           "leg_groups", "plot_diagram", "plot_poses", "resolve_label"]

BIFURCATION_STYLE = {"marker": "o", "s": 64, "facecolors": "none", "edgecolors": "red",
                     "linewidths": 1.5, "zorder": 6}
FOLD_STYLE = {"marker": "o", "s": 18, "facecolors": "black", "edgecolors": "black",
              "linewidths": 0.5, "zorder": 7}
LABEL_STYLE = {"marker": "s", "s": 30, "facecolors": "none", "edgecolors": "black",
               "linewidths": 1.1, "zorder": 8}
START_STYLE = {"marker": "D", "s": 22, "facecolors": "white", "edgecolors": "0.3",
               "linewidths": 0.8, "zorder": 5}
REFERENCE_COLOR = "tab:green"
LEG_COLORS = ("tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive")
KIND_COLORS = ("tab:blue", "tab:orange", "tab:purple", "tab:brown")
SINGULAR_DASH = "--"  # named styles, so that Line2D.get_linestyle() tells them apart
SEPARATOR_DASH = ":"
LABEL_FONTSIZE = 10
LABEL_PAD = 0.12
LEGEND_GAP_PT = 37.0  # from the bottom of the axes to the legend below it (ticks, x label)
PAGE_WIDTH = 7.0  # inches: the figures fit the text width of a paper page
COMPONENT_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple",
                    "tab:brown", "tab:pink", "tab:gray", "tab:olive", "tab:cyan")

_GROUP_NAME = re.compile(r"^(.*?)(\d)(\d+)$")


@dataclass
class DiagramPlot:
    """What :func:`plot_diagram` drew, attached to the Axes as ``ax.flexkin``.

    Attributes
    ----------
    components : list of int
        Indices of the plotted state components.
    shifts : (n,) ndarray
        Constant added to each state component.
    windows : list of (float, float) or None
        For each component of ``U = (u, lam)``: the wrap window ``[lo, lo + period]``
        of a periodic component, ``None`` if it is not wrapped.
    groups : list of tuple of str
        The per-leg groups of joints (empty for a generic problem).
    lines : dict
        ``{(branch id, component index): Line2D}``.
    markers : dict
        ``{"bifurcation" | "fold" | "label" | "start": PathCollection}`` (only
        kinds that were drawn).
    labels : dict
        ``{label: U}`` of the labelled states, ``U`` of shape (n + 1,).
    texts : dict
        ``{label: Annotation}``, each anchored (``.xy``) on a square of its state
        on a curve of the branch it names.
    label_branches : dict
        ``{label: [branch id, ...]}``: the branches each label names.
    cuts : list
        The ends of the curves cut at a window edge: ``(lam, angle, axis, side)``
        (see ``_polyline``), marked with small triangles pointing out of the window.
    """

    components: list
    shifts: np.ndarray
    windows: list
    groups: list
    lines: dict = field(default_factory=dict)
    markers: dict = field(default_factory=dict)
    labels: dict = field(default_factory=dict)
    texts: dict = field(default_factory=dict)
    label_branches: dict = field(default_factory=dict)
    cuts: list = field(default_factory=list)


# --------------------------------------------------------------------------------------
# groups, shifts, windows
# --------------------------------------------------------------------------------------
def leg_groups(names) -> list[tuple[str, ...]]:
    """Per-leg groups of joint names ``(t1i, t2i, ...)``, detected from the names.

    Names of the form ``PREFIX + j + i`` (one digit ``j`` for the joint, digits
    ``i`` for the leg, as the paper's ``theta_ji``) forming a full grid of at
    least 2 joints by 2 legs give the groups ``[(t11, t21), (t12, t22), ...]``
    in leg order. Any other naming gives ``[]``.

    Parameters
    ----------
    names : sequence of str
        State names (without the parameter).

    Examples
    --------
    >>> leg_groups(["t11", "t21", "t12", "t22", "t13", "t23"])
    [('t11', 't21'), ('t12', 't22'), ('t13', 't23')]
    >>> leg_groups(["u0", "u1"])
    []
    """
    parsed = {}
    prefixes = set()
    for nm in names:
        m = _GROUP_NAME.match(str(nm))
        if m is None:
            return []
        prefixes.add(m.group(1))
        parsed[nm] = (m.group(2), m.group(3))
    if len(prefixes) != 1:
        return []
    joints = sorted({j for j, _ in parsed.values()})
    legs = sorted({i for _, i in parsed.values()}, key=int)
    if len(joints) < 2 or len(legs) < 2 or len(parsed) != len(joints) * len(legs) \
            or len(set(parsed.values())) != len(parsed):
        return []
    by = {v: k for k, v in parsed.items()}
    return [tuple(by[(j, i)] for j in joints) for i in legs]


def _group_kind_label(group_members: list[str]) -> str:
    """``["t11", "t12", "t13"]`` -> ``"t1i"``; otherwise the names joined."""
    ms = [_GROUP_NAME.match(nm) for nm in group_members]
    if all(ms) and len({(m.group(1), m.group(2)) for m in ms}) == 1:
        return f"{ms[0].group(1)}{ms[0].group(2)}i ({', '.join(group_members)})"
    return ", ".join(group_members)


def _resolve_groups(pairs, state_names) -> list[tuple[str, ...]]:
    if pairs is None:
        return leg_groups(state_names)
    if pairs is False:
        return []
    groups = [tuple(str(nm) for nm in g) for g in pairs]
    seen = set()
    for g in groups:
        for nm in g:
            if nm not in state_names:
                raise InputError(f"unknown component {nm!r} in `pairs`; the state components "
                                 f"are {', '.join(state_names)}")
            if nm in seen:
                raise InputError(f"component {nm!r} appears twice in `pairs`")
            seen.add(nm)
    if len({len(g) for g in groups}) > 1:
        raise InputError(f"every group of `pairs` must have the same size, got {groups}")
    return groups


def _resolve_shifts(shifts, state_names, groups, periods) -> np.ndarray:
    n = len(state_names)
    if shifts is None:
        out = np.zeros(n)
        for k, g in enumerate(groups):
            for nm in g:
                j = state_names.index(nm)
                out[j] = k * (periods[j] if periods[j] > 0 else 0.0)
        return out
    if shifts is False:
        return np.zeros(n)
    if hasattr(shifts, "items"):
        out = np.zeros(n)
        for key, value in shifts.items():
            out[_component_index(state_names, key)] = float(value)
    else:
        out = np.asarray(shifts, dtype=float).reshape(-1)
        if out.shape != (n,):
            raise InputError(f"`shifts` must have one value per state component ({n}), "
                             f"got {out.size}")
    if not np.all(np.isfinite(out)):
        raise InputError(f"`shifts` must be finite, got {out.tolist()}")
    return out


def _component_index(state_names, c) -> int:
    n = len(state_names)
    if isinstance(c, str):
        try:
            return list(state_names).index(c)
        except ValueError:
            raise InputError(f"unknown component {c!r}; the state components are "
                             f"{', '.join(state_names)}") from None
    if isinstance(c, bool) or not isinstance(c, (numbers.Integral, np.integer)):
        raise InputError(f"a component must be a state name or an index, got {c!r}")
    if not -n <= int(c) < n:
        raise InputError(f"component index must be in [{-n}, {n - 1}], got {c}")
    return int(c) % n


def _fits(v, lo, period, tol):
    """Shift ``k`` (a multiple of the period) putting all of ``v`` in the window, or None."""
    k = math.ceil((lo - tol - float(np.min(v))) / period)
    if float(np.max(v)) + k * period <= lo + period + tol:
        return k * period
    return None


def _wrap_branch(v, lo, period, tol):
    """Wrapped values and sheet indices of one branch's samples of a periodic component.

    If the whole branch fits in ``[lo - tol, lo + period + tol]`` after one shift
    by a multiple of the period it is shifted as a whole (no break, no spurious
    jump from round-off at the window's edge); otherwise every sample is wrapped
    into ``[lo, lo + period)`` and ``sheet`` (the number of periods removed)
    changes where the line must be broken.
    """
    v = np.asarray(v, dtype=float)
    k = _fits(v, lo, period, tol)
    if k is not None:
        return v + k, np.zeros(v.shape, dtype=int) - int(round(k / period))
    sheet = np.floor((v - lo) / period).astype(int)
    return v - sheet * period, sheet


def _n_breaks(v, lo, period, tol) -> int:
    if _fits(v, lo, period, tol) is not None:
        return 0
    sheet = np.floor((v - lo) / period)
    return int(np.count_nonzero(np.diff(sheet)))


def _auto_window(samples, period, tol, centre_pref: bool) -> float:
    """The window start ``lo`` that breaks the fewest lines.

    Candidates every ``period / 72``; ties go to the window centred nearest 0
    (``centre_pref``, for joint angles: ``[-pi, pi]``) or starting nearest 0
    (for a periodic parameter: ``[0, 2 pi]``).
    """
    cands = []
    m = 72
    for i in range(m):
        lo = -period / 2 + i * period / m if centre_pref else i * period / m
        ref = lo + period / 2 if centre_pref else lo
        dist = abs((ref + period / 2) % period - period / 2)
        cands.append((dist, lo))
    cands.sort()
    los = np.array([lo for _, lo in cands])
    breaks = np.zeros(los.size, dtype=np.int64)
    for v in samples:  # _n_breaks for every candidate at once
        v = np.asarray(v, dtype=float)
        vmin, vmax = float(np.min(v)), float(np.max(v))
        k = np.ceil((los - tol - vmin) / period)
        fits = vmax + k * period <= los + period + tol
        if fits.all():
            continue
        rows = np.flatnonzero(~fits)
        sheet = np.floor((v[None, :] - los[rows, None]) / period)
        breaks[rows] += np.count_nonzero(np.diff(sheet, axis=1), axis=1)
    return float(los[int(np.argmin(breaks))])  # the first minimum: the preferred tie


def _representatives(value, window, tol) -> list[float]:
    """``value`` wrapped into the closed window (both edges when it sits on one)."""
    if window is None:
        return [float(value)]
    lo, hi = window
    period = hi - lo
    w = float(value) - math.floor((float(value) - lo) / period) * period
    out = [w]
    if w - lo <= tol:
        out.append(w + period)
    elif hi - w <= tol:
        out.append(w - period)
    return out


def _polyline(x, xwin, y, ywin, cuts=None):
    """Join wrapped ``(x, y)`` samples, breaking the line (NaN) where either wraps.

    ``xwin``/``ywin`` are ``(wrapped, sheet, lo, period)`` or ``None``. At a
    break the line is continued to the window's edge on one side and restarted
    from the opposite edge, at the linearly interpolated crossing. If ``cuts``
    is a list, the two ends of every break are appended to it as ``(x, y,
    axis, side)``: ``axis`` ``"x"`` or ``"y"``, the coordinate that wrapped,
    ``side`` +1 at the window's upper edge, -1 at its lower one.
    """
    xs, ys = x[0], y[0]
    jumps = np.zeros(len(xs) - 1, dtype=bool)
    for win in (xwin, ywin):
        if win is not None:
            jumps |= np.diff(win[1]) != 0
    if not jumps.any():
        return xs, ys
    out_x, out_y = [], []
    start = 0
    for i in np.flatnonzero(jumps):
        out_x.append(xs[start:i + 1])
        out_y.append(ys[start:i + 1])
        both = sum(1 for win in (xwin, ywin) if win is not None and win[1][i] != win[1][i + 1])
        if both == 1:
            win, raw, wrapped, other = (xwin, x[1], xs, ys) if (
                xwin is not None and xwin[1][i] != xwin[1][i + 1]) else (ywin, y[1], ys, xs)
            sheet, lo, period = win[1], win[2], win[3]
            a, b = sheet[i], sheet[i + 1]
            c = lo + period * max(a, b)  # the window edge crossed, in raw coordinates
            dv = raw[i + 1] - raw[i]
            t = 0.5 if dv == 0 else min(max((c - raw[i]) / dv, 0.0), 1.0)
            o = other[i] + t * (other[i + 1] - other[i])
            end_v, restart_v = c - a * period, c - b * period
            up = 1 if b > a else -1
            if win is xwin:
                out_x.append(np.array([end_v, np.nan, restart_v]))
                out_y.append(np.array([o, np.nan, o]))
                if cuts is not None:
                    cuts.extend([(end_v, o, "x", up), (restart_v, o, "x", -up)])
            else:
                out_x.append(np.array([o, np.nan, o]))
                out_y.append(np.array([end_v, np.nan, restart_v]))
                if cuts is not None:
                    cuts.extend([(o, end_v, "y", up), (o, restart_v, "y", -up)])
        else:
            out_x.append(np.array([np.nan]))
            out_y.append(np.array([np.nan]))
            if cuts is not None:  # both wrap in one step: mark the ends of the pieces
                up = 1 if xwin[1][i + 1] > xwin[1][i] else -1
                cuts.extend([(xs[i], ys[i], "x", up), (xs[i + 1], ys[i + 1], "x", -up)])
        start = i + 1
    out_x.append(xs[start:])
    out_y.append(ys[start:])
    return np.concatenate(out_x), np.concatenate(out_y)


# --------------------------------------------------------------------------------------
# labels
# --------------------------------------------------------------------------------------
def resolve_label(diagram, where) -> np.ndarray:
    """The state ``U = (u, lam)`` (shape (n + 1,)) a label refers to.

    Parameters
    ----------
    diagram : Diagram
    where : int, (int, float) or array_like
        A point id (``diagram.points[where].U``), a ``(branch id, s)`` pair
        (``diagram.branches[b].states(s)``), or the state ``U`` itself.
    """
    m = len(diagram.names)
    if isinstance(where, (numbers.Integral, np.integer)) and not isinstance(where, bool):
        pid = int(where)
        if not 0 <= pid < len(diagram.points):
            raise InputError(f"no point with id {pid} (the diagram has {len(diagram.points)})")
        return np.array(diagram.points[pid].U, dtype=float)
    if isinstance(where, tuple) and len(where) == 2 and m != 2 and \
            isinstance(where[0], (numbers.Integral, np.integer)):
        bid, s = int(where[0]), float(where[1])
        if not 0 <= bid < len(diagram.branches):
            raise InputError(f"no branch with id {bid} (the diagram has {len(diagram.branches)})")
        return np.array(diagram.branches[bid].states(s), dtype=float)
    U = np.asarray(where, dtype=float).reshape(-1)
    if U.shape != (m,):
        raise InputError(f"a label must be a point id, a (branch id, s) pair or a state of "
                         f"{m} values ({', '.join(diagram.names)}), got {where!r}")
    return U


def _letters():
    k = 0
    while True:
        q, r = divmod(k, 26)
        yield chr(ord("A") + r) + (str(q) if q else "")
        k += 1


def _dist(diagram, u, v):
    """Max-norm distance of two states ``u`` (without ``lam``), modulo the periods."""
    d = np.asarray(u, float) - np.asarray(v, float)
    return float(np.max(np.abs(diagram.wrap(np.append(d, 0.0))[:-1])))


def _s_of(diagram, b, U, s_grid, states):
    i = int(np.argmin(np.max(np.abs(diagram.wrap(states - U)), axis=1)))
    return float(s_grid[i])


def auto_labels(diagram, max_labels: int = 8) -> dict:
    """Labels ``A, B, C, ...`` along one showcase branch, as in the paper's Fig. 3.

    The branch with the most special points on it (bifurcation points at its
    ends, folds along it) is chosen, among those at least 5 % as long as the
    longest (a stub between two close points shows nothing); among equals, the one with the most
    distinct joint values at its middle (legs in different configurations,
    like the paper's B, C, D), then the one whose middle is closest,
    component by component, to the diagram's start point. It is oriented from
    the end nearest the start point. The labels are its special points in order
    and one regular point halfway (in arc-length) between consecutive ones; with
    fewer than two special points, regular points at 0, 1/3, 2/3 and 1 of the
    branch. States closer than 1 % of the diagram's extent (max-norm, modulo the
    periods) to an earlier label are not labelled again. At most ``max_labels``
    (regular points are dropped first).

    Returns
    -------
    dict
        ``{label: where}``, ``where`` a point id or a ``(branch id, s)`` pair
        (see :func:`resolve_label`).
    """
    if not diagram.branches:
        starts = diagram.points_of_kind("start")
        return {"A": starts[0].id} if starts else {}
    start_pts = diagram.points_of_kind("start")
    U_start = start_pts[0].U if start_pts else diagram.branches[0].states(0.0)
    special_kinds = ("fold",)
    cand = []
    longest = max(float(b.branch.length) for b in diagram.branches)
    extent = 0.0
    for b in diagram.branches:
        length = float(b.branch.length)
        s_grid, states = b.sample(801)
        extent = max(extent, float(np.max(np.ptp(states, axis=0))))
        if length < 0.05 * longest:  # a stub between two close points shows nothing
            continue
        anchors = []  # (s, point id)
        for end_id, s_end in ((b.start, 0.0), (b.end, length)):
            if end_id is not None and diagram.points[end_id].kind != "start":
                anchors.append((s_end, end_id))
        for p in diagram.points:
            if p.kind in special_kinds and b.id in p.branches:
                anchors.append((_s_of(diagram, b, p.U, s_grid, states), p.id))
        anchors.sort()
        folds = [pid for _, pid in anchors if diagram.points[pid].kind == "fold"]
        mid = diagram.points[folds[0]].U if folds else states[len(states) // 2]
        diversity = len({round(float(v), 6) for v in mid[:-1]})
        closeness = tuple(round(float(abs(d)), 6) for d in diagram.wrap(mid - U_start)[:-1])
        score = (-len({pid for _, pid in anchors}), -diversity, closeness, b.kind != "regular",
                 b.id)
        cand.append((score, b, anchors, s_grid, states))
    cand.sort(key=lambda c: c[0])
    _, b, anchors, s_grid, states = cand[0]
    length = float(b.branch.length)
    reverse = _dist(diagram, states[-1][:-1], U_start[:-1]) < \
        _dist(diagram, states[0][:-1], U_start[:-1])

    items = []  # (s, where, is_special)
    if len(anchors) >= 2:
        # one regular point halfway between consecutive special points; two (at the thirds)
        # on an arc with only its two end points (e.g. between two crossings of singular curves)
        fracs = (1 / 3, 2 / 3) if len(anchors) == 2 else (0.5,)
        for k, (s, pid) in enumerate(anchors):
            items.append((s, pid, True))
            if k + 1 < len(anchors):
                s_next = anchors[k + 1][0]
                if s_next - s > 1e-6 * max(length, 1.0):
                    for f in fracs:
                        s_mid = s + f * (s_next - s)
                        items.append((s_mid, (b.id, s_mid), False))
    else:
        specials = {round(s, 9): pid for s, pid in anchors}
        for frac in (0.0, 1 / 3, 2 / 3, 1.0):
            s = frac * length
            if all(abs(s - s_sp) > 0.02 * length for s_sp in specials):
                items.append((s, (b.id, s), False))
        for s, pid in specials.items():
            items.append((s, pid, True))
        items.sort(key=lambda it: it[0])
    if reverse:
        items = items[::-1]
    # a closed branch (or a regular point on a special one) gives the same state twice;
    # states closer than 1 % of the diagram's extent would be drawn on top of each other
    scale = max(extent, 1e-12)
    kept = []
    for it in items:
        U = resolve_label(diagram, it[1])
        if all(float(np.max(np.abs(diagram.wrap(U - V)))) > 1e-2 * scale for _, V in kept):
            kept.append((it, U))
    items = [it for it, _ in kept]
    while len(items) > max_labels:
        regular = [k for k, it in enumerate(items) if not it[2]]
        items.pop(regular[len(regular) // 2] if regular else len(items) - 1)
    return {lab: where for lab, (_, where, _) in zip(_letters(), items)}


# --------------------------------------------------------------------------------------
# label placement
# --------------------------------------------------------------------------------------
def _count_line(diagram) -> str:
    """``"17 branches, 2 bifurcation points, 16 folds"``, saying which are singular."""
    nb, nbif, nf = len(diagram.branches), len(diagram.bifurcation_points), len(diagram.folds)
    ns = sum(b.kind != "regular" for b in diagram.branches)
    kinds = ""
    if nb and ns == nb:
        kinds = " (all curves of singular points)"
    elif ns:
        kinds = f" ({ns} curve{'s' * (ns != 1)} of singular points, dashed)"
    return (f"{nb} branch{'es' * (nb != 1)}{kinds}, {nbif} bifurcation point{'s' * (nbif != 1)}, "
            f"{nf} fold{'s' * (nf != 1)}")


def _label_branches(diagram, where, U, labels) -> list[int]:
    """Ids of the branches a label names, most relevant first.

    A ``(branch id, s)`` label names its branch; a point id the branches through
    the point, the one the other ``(branch id, s)`` labels are on first (the
    showcase branch of :func:`auto_labels`); a state the branches passing
    within ``1e-6`` of it.
    """
    if isinstance(where, tuple) and len(where) == 2 and len(diagram.names) != 2 and \
            isinstance(where[0], (numbers.Integral, np.integer)):
        return [int(where[0])]
    if isinstance(where, (numbers.Integral, np.integer)) and not isinstance(where, bool):
        through = list(diagram.points[int(where)].branches)
        along = [int(w[0]) for w in labels.values() if isinstance(w, tuple) and len(w) == 2
                 and isinstance(w[0], (numbers.Integral, np.integer))]
        return sorted(through, key=lambda b: (-along.count(b), through.index(b)))
    near = []
    for b in diagram.branches:
        _, states = b.sample(801)
        d = float(np.min(np.max(np.abs(diagram.wrap(states - U)), axis=1)))
        if d <= 1e-6 * max(1.0, float(np.max(np.abs(U)))):
            near.append(b.id)
    return near


def _near_line(line, xy, ax, rel=2e-3) -> bool:
    """Whether the point ``xy`` (data) lies on the drawn polyline ``line`` (within
    ``rel`` of the data limits, measured to its segments)."""
    if line is None:
        return False
    P = np.column_stack([np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)])
    lim = ax.dataLim
    scale = np.array([max(lim.width, 1e-12), max(lim.height, 1e-12)])
    P = P / scale
    q = np.asarray(xy, float) / scale
    a, b = P[:-1], P[1:]
    ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
    if not ok.any():
        return False
    a, b = a[ok], b[ok]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab),
                                                               1e-300), 0.0, 1.0)
    d = np.linalg.norm(a + t[:, None] * ab - q, axis=1)
    return bool(d.min() <= rel)


def _text_box_pt(text, fontsize) -> tuple[float, float]:
    """Width and height (points) of ``text`` in bold at ``fontsize``, with the
    white backing patch of the letters."""
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import text_to_path

    w, _h, _d = text_to_path.get_text_width_height_descent(
        text, FontProperties(size=fontsize, weight="bold"), ismath=False)
    pad = 2 * LABEL_PAD * fontsize
    return w + pad + 1.0, 1.25 * fontsize + pad


_DIRECTIONS = ((1, 1), (-1, 1), (1, -1), (-1, -1), (0, 1), (1, 0), (-1, 0), (0, -1))
_RADII = (4.0, 9.0, 16.0, 26.0, 40.0)  # points from the anchor; a leader line from 16


def _place_labels(ax, anchors, fontsize, squares=None) -> dict:
    """Annotate each label next to one of its anchors, where it overlaps no other label.

    Greedy, in the order of ``anchors`` (``{label: [(x, y), ...]}`` in data
    coordinates, the drawn squares of the state on the branch the label names):
    every anchor, 8 directions and 5 distances are tried; a text box that
    leaves the axes or meets an already placed letter is excluded, the others
    are scored by the markers and curve points they cover and by their
    distance; an anchor within 8 points of a square of another label
    (``squares``, ``{label: [(x, y), ...]}``) is avoided, so that the letter
    cannot be read as naming the other state. Letters further than 12 points from their square get a thin
    leader line.
    """
    fig = ax.figure
    px = fig.dpi / 72.0
    x0, y0, x1, y1 = ax.bbox.extents
    trans = ax.transData

    def to_px(xy):
        xy = np.asarray(xy, float).reshape(-1, 2)
        ok = np.all(np.isfinite(xy), axis=1)
        return trans.transform(xy[ok]) if ok.any() else np.empty((0, 2))

    curve_pts = [to_px(np.column_stack([ln.get_xdata(), ln.get_ydata()]))
                 for ln in ax.lines if str(ln.get_gid()).startswith("branch")]
    mark_pts = [to_px(c.get_offsets()) for c in ax.collections if len(c.get_offsets())]
    cell = 2.0  # pixels: counts of curve points and markers in boxes by summed-area tables
    nx, ny = max(int((x1 - x0) / cell) + 1, 1), max(int((y1 - y0) / cell) + 1, 1)

    def table(pts):
        pts = np.vstack(pts) if pts else np.empty((0, 2))
        H = np.zeros((nx + 1, ny + 1))
        if len(pts):
            i = np.clip(((pts[:, 0] - x0) / cell).astype(int), 0, nx - 1)
            j = np.clip(((pts[:, 1] - y0) / cell).astype(int), 0, ny - 1)
            np.add.at(H, (i + 1, j + 1), 1.0)
        return H.cumsum(0).cumsum(1)

    S_curve, S_mark = table(curve_pts), table(mark_pts)

    def count(S, boxes):
        i0 = np.clip(((boxes[:, 0] - x0) / cell).astype(int), 0, nx)
        i1 = np.clip(((boxes[:, 2] - x0) / cell).astype(int), 0, nx)
        j0 = np.clip(((boxes[:, 1] - y0) / cell).astype(int), 0, ny)
        j1 = np.clip(((boxes[:, 3] - y0) / cell).astype(int), 0, ny)
        return S[i1, j1] - S[i0, j1] - S[i1, j0] + S[i0, j0]

    dirs = np.array(_DIRECTIONS, float)
    radii = np.array(_RADII)
    placed = np.empty((0, 4))  # boxes (l, b, r, t) in pixels
    out = {}
    margin = 2.0 * px
    for lab, cands in anchors.items():
        w, h = (v * px for v in _text_box_pt(lab, fontsize))
        A = to_px(cands)
        if not len(A):
            continue
        k_a, k_r, k_d = np.meshgrid(np.arange(len(A)), np.arange(len(radii)),
                                    np.arange(len(dirs)), indexing="ij")
        k_a, k_r, k_d = k_a.ravel(), k_r.ravel(), k_d.ravel()
        dx, dy = dirs[k_d, 0], dirs[k_d, 1]
        ox, oy = dx * radii[k_r] * px, dy * radii[k_r] * px
        left = A[k_a, 0] + ox - np.where(dx < 0, w, np.where(dx == 0, w / 2, 0.0))
        bottom = A[k_a, 1] + oy - np.where(dy < 0, h, np.where(dy == 0, h / 2, 0.0))
        boxes = np.column_stack([left, bottom, left + w, bottom + h])
        cost = 4.0 * k_r ** 2 + np.where((dx == 1) & (dy == 1), 0.0, 0.5)
        if squares:
            other = [to_px(v) for k, v in squares.items() if k != lab and len(v)]
            if other:
                other = np.vstack(other)
                crowd = (np.linalg.norm(A[:, None, :] - other[None, :, :], axis=2)
                         < 8.0 * px).sum(axis=1)
                cost += 60.0 * crowd[k_a]
        cost += 1e6 * ((boxes[:, 0] < x0) | (boxes[:, 2] > x1) | (boxes[:, 1] < y0)
                       | (boxes[:, 3] > y1))
        if len(placed):
            hit = ((boxes[:, None, 0] < placed[None, :, 2] + margin)
                   & (placed[None, :, 0] < boxes[:, None, 2] + margin)
                   & (boxes[:, None, 1] < placed[None, :, 3] + margin)
                   & (placed[None, :, 1] < boxes[:, None, 3] + margin))
            cost += 1e9 * hit.any(axis=1)
        grown = boxes + np.array([-3.0, -3.0, 3.0, 3.0]) * px
        cost += 40.0 * count(S_mark, grown) + count(S_curve, boxes)
        k = int(np.argmin(cost))
        best = (cost[k], tuple(np.asarray(cands, float)[k_a[k]]),
                (float(dx[k] * radii[k_r[k]]), float(dy[k] * radii[k_r[k]])),
                dx[k], dy[k], boxes[k], float(radii[k_r[k]]))
        if best is None:
            continue
        _, axy, off, dx, dy, box, r = best
        placed = np.vstack([placed, box])
        ha = "left" if dx > 0 else "right" if dx < 0 else "center"
        va = "bottom" if dy > 0 else "top" if dy < 0 else "center"
        arrow = dict(arrowstyle="-", lw=0.6, color="0.25", shrinkA=0, shrinkB=2) if r > 12 else None
        t = ax.annotate(lab, axy, xytext=off, textcoords="offset points", ha=ha, va=va,
                        fontsize=fontsize, fontweight="bold", zorder=9, arrowprops=arrow,
                        bbox=dict(boxstyle=f"square,pad={LABEL_PAD}", fc="white", ec="none",
                                  alpha=0.75))
        t.set_gid(f"label:{lab}")
        out[lab] = t
    return out


# --------------------------------------------------------------------------------------
# the projected diagram
# --------------------------------------------------------------------------------------
def pi_formatter(denominator: int = 1):
    """A matplotlib formatter writing multiples of ``pi / denominator`` as ``3π/2``."""
    from matplotlib.ticker import FuncFormatter

    def fmt(x, _pos):
        k = x / math.pi * denominator
        if abs(k - round(k)) > 1e-6:
            return f"{x:.3g}"
        k = int(round(k))
        if k == 0:
            return "0"
        g = math.gcd(abs(k), denominator)
        num, den = k // g, denominator // g
        sign = "-" if num < 0 else ""
        num = abs(num)
        head = "π" if num == 1 else f"{num}π"
        return sign + (head if den == 1 else f"{head}/{den}")

    return FuncFormatter(fmt)


def _format_shift(value: float) -> str:
    if value == 0:
        return ""
    text = pi_formatter(2)(abs(value), None)
    return f" {'-' if value < 0 else '+'} {text}"


def plot_diagram(diagram, ax=None, shifts=None, labels=None, pairs=None, *, components=None,
                 wrap="auto", color_by="auto", samples=400, title=None, legend=True,
                 mark_start=False, lw=1.4, lam_axis="x"):
    r"""Draw the projected bifurcation diagram: every state component against ``lam``.

    In the style of the seed paper's Figs. 3a and 4a. Each branch of the diagram
    is sampled equally in arc-length (:meth:`DiagramBranch.sample`) and each
    selected component ``u_j`` is drawn as ``(lam, u_j + shift_j)``.

    Parameters
    ----------
    diagram : continuation.diagram.Diagram
    ax : matplotlib.axes.Axes, optional
        Default: a new ``matplotlib.figure.Figure`` (no pyplot).
    shifts : None, False, mapping or sequence of float
        Constant added to each state component. Default: leg ``k`` of the
        groups (``pairs``) shifted by ``k`` periods (``0, 2 pi, 4 pi`` for the
        3-US), no shift without groups. ``False``: none. A mapping
        ``{name or index: shift}`` or one value per state component.
    labels : mapping, optional
        ``{label: where}`` with ``where`` a point id, a ``(branch id, s)`` pair
        or a state ``U`` (:func:`resolve_label`); drawn as black squares on every
        curve (the paper's A–E). Each letter is placed next to one of its
        squares on a curve of the branch it names (the branch of a ``(branch id,
        s)`` pair; for a point, the branch the other labels are on), where it
        overlaps no other letter and as few markers and curves as possible (a
        thin leader line when it had to move away). The placement uses the axes'
        size when it is called: on a figure whose layout changes at drawing time
        (constrained layout) the distances change with it.
    pairs : None, False or sequence of tuple of str
        Per-leg groups of joints, e.g. ``[("t11", "t21"), ("t12", "t22"),
        ("t13", "t23")]``; ``None`` detects them from the names
        (:func:`leg_groups`), ``False`` for none.
    components : sequence of str or int, optional
        State components to draw (default all).
    wrap : "auto", False or mapping
        Periodic components (``diagram.periods``) are wrapped into a window
        ``[lo, lo + period]``; each branch is shifted as a whole by a multiple of
        the period when it fits in the window, otherwise it is wrapped sample by
        sample and its line is broken at the window's edges (no vertical line
        across the plot), both ends of the cut marked by a small triangle
        pointing out of the window (``ax.flexkin.cuts``). ``"auto"`` picks, per component, the window that
        breaks the fewest lines (ties: centred nearest 0 for the states,
        starting at 0 for a periodic ``lam``). A mapping ``{name: lo or "auto"
        or None}`` overrides per component (``None``: not wrapped). ``False``:
        nothing is wrapped.
    color_by : "auto", "kind", "component" or "branch"
        One colour per joint kind (position in the groups: ``t1i`` vs ``t2i``),
        per component, or per branch; ``"auto"``: ``"kind"`` with groups, else
        ``"component"``. The legend names the colours.
    samples : int
        Samples per branch.
    title : str, optional
        Default: the problem name and the numbers of branches and points (and
        which branches are curves of singular points).
    legend : bool
        A legend below the axes (outside them): the colours, the dashed style of
        singular branches when there are also regular ones, the leg-band
        boundaries, every kind of marker, the triangles marking curves cut at a
        window edge.
    mark_start : bool
        Also mark the start point (open diamonds).
    lw : float
        Line width.
    lam_axis : "x" or "y"
        Axis of ``lam``: ``"x"`` (default, the angles vertical) or ``"y"`` (as
        drawn in the paper: ``lam`` vertical, the legs side by side; a constant
        joint angle is then a vertical line).

    Returns
    -------
    matplotlib.axes.Axes
        With ``ax.flexkin`` a :class:`DiagramPlot` (lines by ``(branch id,
        component)``, marker collections, windows, shifts, labels). A periodic
        ``lam`` spans exactly one period (its window). A new figure (``ax=None``)
        is 7 in wide with fixed margins (:func:`diagram_axes`).
    """
    names = tuple(diagram.names)
    state_names = names[:-1]
    n = len(state_names)
    lam_name = names[-1]
    periods = np.asarray(diagram.periods, dtype=float)
    if periods.shape != (n + 1,):
        periods = np.zeros(n + 1)
    groups = _resolve_groups(pairs, state_names)
    shift = _resolve_shifts(shifts, state_names, groups, periods)
    if components is None:
        comps = list(range(n))
    else:
        if isinstance(components, (str, numbers.Integral)):
            components = [components]
        comps = [_component_index(state_names, c) for c in components]
        if not comps:
            raise InputError("`components` must not be empty")
    if isinstance(samples, bool) or not isinstance(samples, (numbers.Integral, np.integer)) \
            or samples < 2:
        raise InputError(f"`samples` must be an integer >= 2, got {samples!r}")
    if color_by == "auto":
        color_by = "kind" if groups else "component"
    if color_by not in ("kind", "component", "branch"):
        raise InputError(f"`color_by` must be 'auto', 'kind', 'component' or 'branch', "
                         f"got {color_by!r}")
    if color_by == "kind" and not groups:
        color_by = "component"
    if lam_axis not in ("x", "y"):
        raise InputError(f"`lam_axis` must be 'x' or 'y', got {lam_axis!r}")
    flip = lam_axis == "y"

    def XY(a, b):
        """(lam, angle) -> (x, y) of the Axes."""
        return (b, a) if flip else (a, b)

    if ax is None:
        ax = diagram_axes(lam_axis=lam_axis)

    # --- samples and windows -----------------------------------------------------
    data = [(b, *b.sample(int(samples))) for b in diagram.branches]
    spec = {}
    if wrap is False or wrap is None:
        spec = {}
    elif wrap == "auto":
        spec = {j: "auto" for j in range(n + 1) if periods[j] > 0}
    elif hasattr(wrap, "items"):
        spec = {j: "auto" for j in range(n + 1) if periods[j] > 0}
        for key, value in wrap.items():
            j = n if key in (lam_name, n, -1) else _component_index(state_names, key)
            if value is not None and periods[j] <= 0:
                raise InputError(f"component {names[j]!r} is not periodic, it cannot be wrapped")
            spec[j] = value
    else:
        raise InputError(f"`wrap` must be 'auto', False or a mapping, got {wrap!r}")
    windows: list = [None] * (n + 1)
    tol = 1e-6
    for j, value in spec.items():
        if value is None:
            continue
        P = float(periods[j])
        if value == "auto":
            lo = _auto_window([U[:, j] for _, _, U in data], P, tol * P, centre_pref=j < n)
        else:
            lo = float(value)
        windows[j] = (lo, lo + P)

    def wrapped(v, j):
        if windows[j] is None:
            return None
        lo, hi = windows[j]
        w, sheet = _wrap_branch(v, lo, hi - lo, tol * (hi - lo))
        return w, sheet, lo, hi - lo

    # --- colours ---------------------------------------------------------------------
    kind_of = {}
    for g in groups:
        for pos, nm in enumerate(g):
            kind_of[state_names.index(nm)] = pos
    kind_members = {}
    for j in comps:
        if j in kind_of:
            kind_members.setdefault(kind_of[j], []).append(j)

    def colour(j, b):
        if color_by == "kind":
            if j in kind_of:
                return KIND_COLORS[kind_of[j] % len(KIND_COLORS)]
            return "0.4"
        if color_by == "branch":
            return COMPONENT_COLORS[b.id % len(COMPONENT_COLORS)]
        return COMPONENT_COLORS[comps.index(j) % len(COMPONENT_COLORS)]

    info = DiagramPlot(components=comps, shifts=shift, windows=windows, groups=groups)

    # --- lines ---------------------------------------------------------------------------
    from matplotlib.lines import Line2D

    all_singular = bool(diagram.branches) and all(b.kind != "regular" for b in diagram.branches)
    mixed = any(b.kind != "regular" for b in diagram.branches) and not all_singular
    legend_done = set()
    cuts = info.cuts
    for b, s, U in data:
        xw = wrapped(U[:, -1], n)
        x = (U[:, -1] if xw is None else xw[0], U[:, -1])
        dashed = mixed and b.kind != "regular"
        for j in comps:
            yw = wrapped(U[:, j], j)
            y = ((U[:, j] if yw is None else yw[0]) + shift[j], U[:, j] + shift[j])
            if yw is not None:
                yw = (yw[0] + shift[j], yw[1], yw[2] + shift[j], yw[3])
            X, Y = _polyline(x, xw, y, yw, cuts)
            if color_by == "kind":
                key = ("kind", kind_of.get(j))
                lab = (_group_kind_label([state_names[i] for i in kind_members[kind_of[j]]])
                       if j in kind_of else state_names[j])
                if j not in kind_of:
                    key = ("comp", j)
            elif color_by == "branch":
                key, lab = ("branch", b.id), f"branch {b.id}"
            else:
                key, lab = ("comp", j), state_names[j] + _format_shift(shift[j])
            # the legend shows the colours with solid lines; the dash is explained once
            # Line2D + add_line: what ax.plot does, without its argument parsing
            line = Line2D(*XY(X, Y), color=colour(j, b), lw=lw,
                          ls=SINGULAR_DASH if dashed else "-",
                          label=lab if key not in legend_done and not dashed else "_nolegend_")
            ax.add_line(line)
            if not dashed:
                legend_done.add(key)
            line.set_gid(f"branch{b.id}:{state_names[j]}")
            info.lines[(b.id, j)] = line
    for key in sorted({("kind", kind_of.get(j)) if color_by == "kind" and j in kind_of else None
                       for j in comps} - legend_done - {None}, key=str):
        # every curve of this colour is dashed: a solid legend entry for the colour
        members = kind_members[key[1]]
        ax.plot([], [], color=KIND_COLORS[key[1] % len(KIND_COLORS)], lw=lw,
                label=_group_kind_label([state_names[i] for i in members]))
    if mixed:
        ax.plot([], [], color="0.3", ls=SINGULAR_DASH, lw=lw,
                label="dashed: curve of singular points")

    # --- markers -------------------------------------------------------------------------
    def positions(U, with_comp=False):
        xs = _representatives(U[-1], windows[n], tol * periods[n])
        pts = []
        for j in comps:
            ys = _representatives(U[j], windows[j], tol * periods[j] if periods[j] > 0 else 0)
            pts.extend(((xv, yv + shift[j], j) if with_comp else (xv, yv + shift[j]))
                       for xv in xs for yv in ys)
        return pts

    def unique(pts):
        out, seen = [], set()
        for xv, yv in pts:
            key = (round(xv, 7), round(yv, 7))
            if key not in seen:
                seen.add(key)
                out.append((xv, yv))
        return np.array(out, dtype=float).reshape(-1, 2)

    groups_of_points = [("bifurcation", diagram.bifurcation_points, BIFURCATION_STYLE,
                         "bifurcation point"),
                        ("fold", diagram.folds, FOLD_STYLE, "fold (turning point)")]
    if mark_start:
        groups_of_points.append(("start", diagram.points_of_kind("start"), START_STYLE, "start"))
    for key, pts, style, lab in groups_of_points:
        if not pts:
            continue
        xy = unique([q for p in pts for q in positions(np.asarray(p.U, float))])
        coll = ax.scatter(*XY(xy[:, 0], xy[:, 1]), label=f"{lab} ({len(pts)})", **style)
        coll.set_gid(key)
        info.markers[key] = coll

    label_anchors, label_squares = {}, {}
    if labels:
        all_xy = []
        for lab, where in labels.items():
            U = resolve_label(diagram, where)
            info.labels[str(lab)] = U
            bids = _label_branches(diagram, where, U, labels)
            info.label_branches[str(lab)] = bids
            cand = []
            for xv, yv, j in positions(U, with_comp=True):
                on = any(_near_line(info.lines.get((bid, j)), XY(xv, yv), ax) for bid in bids)
                cand.append((XY(xv, yv), on))
            if any(on for _, on in cand):
                cand = [c for c in cand if c[1]]
            label_anchors[str(lab)] = [c[0] for c in cand]
            all_xy.append(unique(positions(U)))
            label_squares[str(lab)] = [XY(xv, yv) for xv, yv in all_xy[-1]]
        xy = np.vstack(all_xy)
        coll = ax.scatter(*XY(xy[:, 0], xy[:, 1]), label="labelled states", **LABEL_STYLE)
        coll.set_gid("label")
        info.markers["label"] = coll

    # --- axes --------------------------------------------------------------------------
    from matplotlib.ticker import MultipleLocator

    lam_unit = " (rad)" if periods[n] > 0 else ""
    lam_ax, ang_ax = (ax.yaxis, ax.xaxis) if flip else (ax.xaxis, ax.yaxis)
    (ax.set_ylabel if flip else ax.set_xlabel)(f"{lam_name}{lam_unit}")
    angles = all(periods[j] > 0 for j in comps)
    shifted = sorted({float(v) for v in shift[comps] if v})
    ylabel = "joint angles (rad)" if angles else "state"
    if groups and shifted:
        ylabel += "; legs shifted by " + ", ".join(_format_shift(v).strip(" +") for v in shifted)
    elif shifted:
        ylabel += " (shifted)"
    (ax.set_xlabel if flip else ax.set_ylabel)(ylabel)
    ax.autoscale_view()
    if windows[n] is not None:  # a periodic parameter: exactly one period
        (ax.set_ylim if flip else ax.set_xlim)(*windows[n])
    if angles and np.allclose(periods[comps], 2 * math.pi):
        lo, hi = ax.get_xlim() if flip else ax.get_ylim()
        step = math.pi if hi - lo > 3 * math.pi else math.pi / 2
        ang_ax.set_major_locator(MultipleLocator(step))
        ang_ax.set_major_formatter(pi_formatter(2))
    if periods[n] > 0 and abs(periods[n] - 2 * math.pi) < 1e-12:
        lam_ax.set_major_locator(MultipleLocator(math.pi / 2))
        lam_ax.set_major_formatter(pi_formatter(2))
    ax.grid(True, lw=0.4, alpha=0.45)
    ax.set_xlim(ax.get_xlim())  # frozen: the labels are placed for these limits
    ax.set_ylim(ax.get_ylim())

    # --- curves cut at a period end ------------------------------------------------------
    if cuts:
        period_txt = {}
        for axis_name, j_list in (("x", [n]), ("y", comps)):
            per = {float(periods[j]) for j in j_list if windows[j] is not None}
            period_txt[axis_name] = per
        marks = {}
        for cx, cy, axis_name, side in cuts:
            px, py = XY(cx, cy)
            screen_axis = axis_name if not flip else ("y" if axis_name == "x" else "x")
            m = (">" if side > 0 else "<") if screen_axis == "x" else ("^" if side > 0 else "v")
            marks.setdefault(m, []).append((px, py))
        pers = sorted(period_txt["x"] | period_txt["y"])
        per_text = ", ".join(pi_formatter(2)(p, None) for p in pers)
        first = True
        for m, pts in sorted(marks.items()):
            xy = unique(pts)
            coll = ax.scatter(xy[:, 0], xy[:, 1], marker=m, s=22, facecolors="0.15",
                              edgecolors="none", zorder=7, clip_on=False,
                              label=(f"curve cut at a period end ({per_text}): it continues "
                                     f"at the opposite edge") if first else "_nolegend_")
            coll.set_gid(f"cut{m}")
            info.markers[f"cut{m}"] = coll
            first = False

    # --- leg bands: separators at the window edges, "leg i" beside them ------------------
    if groups and shifted:
        win = {windows[state_names.index(nm)] for g in groups for nm in g}
        if len(win) == 1 and None not in win:
            (wlo, whi), = win
            ks = sorted({float(shift[state_names.index(g[0])]) for g in groups})
            for k, v in enumerate(ks[1:]):
                sep = (ax.axvline if flip else ax.axhline)(
                    v + wlo, color="0.45", lw=0.8, ls=SEPARATOR_DASH, zorder=0.5,
                    label="_nolegend_" if k else
                    f"boundary between leg bands (each band spans "
                    f"{pi_formatter(2)(whi - wlo, None)} of joint angle)")
                sep.set_gid("separator")
        for k, g in enumerate(groups):
            v = float(shift[state_names.index(g[0])])
            if flip:
                ax.annotate(f"leg {k + 1}", (v, 1.0), xycoords=("data", "axes fraction"),
                            xytext=(0, 3), textcoords="offset points", va="bottom",
                            ha="center", fontsize=8, color="0.3", annotation_clip=False)
            else:
                ax.annotate(f"leg {k + 1}", (1.0, v), xycoords=("axes fraction", "data"),
                            xytext=(4, 0), textcoords="offset points", va="center",
                            ha="left", fontsize=8, color="0.3", annotation_clip=False)
    if title is None:
        nb, nbif, nf = len(diagram.branches), len(diagram.bifurcation_points), len(diagram.folds)
        title = (f"{diagram.meta.get('problem', 'bifurcation diagram')}\n"
                 f"{_count_line(diagram)}")
    if title:
        ax.set_title(title, fontsize=9, pad=16 if flip and groups and shifted else 6)

    # --- the letters, placed where they overlap nothing ----------------------------------
    if label_anchors:
        info.texts.update(_place_labels(ax, label_anchors, fontsize=LABEL_FONTSIZE,
                                        squares=label_squares))
    if legend:
        from matplotlib.transforms import offset_copy
        below = offset_copy(ax.transAxes, fig=ax.figure, y=-LEGEND_GAP_PT, units="points")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, 0.0), bbox_transform=below,
                  fontsize=7.5, frameon=False, ncols=2, handlelength=2.6, columnspacing=1.5,
                  borderaxespad=0.0)
    ax.flexkin = info
    return ax


def diagram_axes(*, width=PAGE_WIDTH, height=5.9, lam_axis="x"):
    """Axes for :func:`plot_diagram` on a new figure laid out for a paper page.

    The margins are fixed (no constrained layout, which costs a third of the
    drawing time): room on the left for the tick labels and the y label, on the
    right (``lam_axis="x"``) or at the top (``"y"``) for the "leg i" names, at
    the top for a two-line title and below for the x label and a legend of up
    to 4 rows.

    Parameters
    ----------
    width, height : float
        Figure size in inches (default: the 7 in text width of a page).
    lam_axis : "x" or "y"

    Returns
    -------
    matplotlib.axes.Axes
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    left, right = 0.72, (0.2 if lam_axis == "y" else 0.5)
    top, bottom = (0.8 if lam_axis == "y" else 0.55), 1.2
    fig.subplots_adjust(left=left / width, right=1 - right / width, top=1 - top / height,
                        bottom=bottom / height)
    return fig.add_subplot()


_PATH_ANGLES = frozenset({"phi", "theta", "psi", "alpha", "beta", "gamma"})


def _angle_params(mechanism) -> frozenset:
    """Names of the mechanism's parameters that are angles (from the CLI registry)."""
    try:
        from .registry import MODELS
    except ImportError:  # pragma: no cover - the registry is part of the package
        return frozenset()
    for spec in MODELS.values():
        if spec.cls is type(mechanism):
            return frozenset(spec.angle_params)
    return frozenset()


def _format_value(value, degrees: bool, digits: int = 6) -> str:
    """``90°`` for an angle (radians in), ``10`` otherwise (``digits`` significant digits)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return repr(value)
    if degrees:
        d = math.degrees(float(value))
        return f"{0.0 if abs(d) < 5e-9 else d:.{digits}g}°"
    return f"{float(value):.{digits}g}"


def describe(mechanism, path=None) -> str:
    """``"ThreeUS(R=10, alpha=90°) — path circle(rho=10, z=10)"``: angles in degrees.

    Angle parameters are those the CLI registry declares for the mechanism
    (:attr:`studies.registry.ModelSpec.angle_params`) and, for the path, ``phi``
    (and the other usual angle names).
    """
    angles = _angle_params(mechanism)
    if hasattr(mechanism, "params"):
        params = ", ".join(f"{k}={_format_value(v, k in angles)}"
                           for k, v in dict(mechanism.params).items())
        head = f"{type(mechanism).__name__}({params})"
    else:
        head = type(mechanism).__name__
    if path is not None:
        pp = getattr(path, "params", None)
        if isinstance(pp, dict) and hasattr(path, "name"):
            text = ", ".join(f"{k}={_format_value(v, k in _PATH_ANGLES)}" for k, v in pp.items())
            head += f" — path {path.name}({text})"
        else:
            head += f" — path {getattr(path, 'label', path)}"
    return head


# --------------------------------------------------------------------------------------
# poses
# --------------------------------------------------------------------------------------
def _set_equal_3d(ax, lo, hi):
    """Limits ``[lo, hi]`` (padded) with the same scale on the three axes."""
    pad = 0.03 * float(np.max(hi - lo))
    lo, hi = lo - pad, hi + pad
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(float(v) for v in (hi - lo)), zoom=1.1)


def plot_poses(mechanism, states, labels=None, *, fig=None, reference=True, lam_name=None,
               ncols=None, elev=20.0, azim=-62.0, title=None, width=PAGE_WIDTH,
               lam_degrees=False):
    """3-D drawings of a mechanism at given states (the paper's Figs. 3c, 4b).

    One subplot per state: the base (joint centres ``A_i`` and the base
    triangle, the base circle dashed), each leg's rigid arc (one colour per
    leg), the platform ``B_1 B_2 ...`` (shaded) and its centroid ``G``; the
    planar configuration ``u = 0`` is drawn in green for reference. Every
    subplot has the same limits and an equal aspect ratio.

    Parameters
    ----------
    mechanism : Mechanism
        Must have ``pose(u) -> Pose(A, B, G, legs)`` (e.g. :class:`models.ThreeUS`).
    states : sequence of array_like, or mapping label -> array_like
        States ``u`` (shape (n,)) or ``U = (u, lam)`` (shape (n + 1,); ``lam``
        is then shown in the subplot title).
    labels : sequence of str, optional
        One per state (default ``A, B, C, ...``, or the mapping's keys).
    fig : matplotlib.figure.Figure, optional
    reference : bool
        Draw the planar configuration ``u = 0`` in green.
    lam_name : str, optional
        Name of ``lam`` in the titles (default ``"lam"``).
    ncols : int, optional
        Subplots per row (default ``min(len(states), 3)``: 5 states in two rows).
    elev, azim : float
        View angles (degrees).
    title : str, optional
        Figure title.
    width : float
        Figure width in inches (default: the 7 in text width of a page); the
        height follows from the rows. The layout is fixed (no constrained
        layout): panels side by side, titles above them.
    lam_degrees : bool
        ``lam`` is an angle: shown in degrees in the titles.

    Returns
    -------
    matplotlib.figure.Figure
        Its 3-D axes in ``fig.axes``, one per state in order, each titled with
        its label.
    """
    if not hasattr(mechanism, "pose"):
        raise InputTypeError(f"`mechanism` must have a pose(u) method to be drawn, got "
                        f"{type(mechanism).__name__}")
    if hasattr(states, "items"):
        if labels is None:
            labels = list(states.keys())
        states = list(states.values())
    states = [np.asarray(s, dtype=float).reshape(-1) for s in states]
    if not states:
        raise InputError("`states` must not be empty")
    n = int(mechanism.n)
    for s in states:
        if s.shape not in ((n,), (n + 1,)):
            raise InputError(f"each state must have n = {n} values (or n + 1 with lam), "
                             f"got {s.size}")
    if labels is None:
        gen = _letters()
        labels = [next(gen) for _ in states]
    labels = [str(lab) for lab in labels]
    if len(labels) != len(states):
        raise InputError(f"`labels` must have one label per state ({len(states)}), "
                         f"got {len(labels)}")
    lam_name = lam_name or "lam"
    ncols = int(ncols or min(len(states), 3))
    nrows = math.ceil(len(states) / ncols)
    if fig is None:
        from matplotlib.figure import Figure
        panel_w = width / ncols
        panel_h = 0.9 * panel_w
        head = 0.6 if title else 0.0
        height = nrows * panel_h + head
        fig = Figure(figsize=(width, height))
        fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01,
                            top=1.0 - (head + 0.05) / height, wspace=0.04, hspace=0.1)

    poses = [mechanism.pose(s[:n]) for s in states]
    ref = mechanism.pose(np.zeros(n)) if reference else None
    allpts = [np.vstack([p.A, p.B, p.legs.reshape(-1, 3)]) for p in poses]
    if ref is not None:
        allpts.append(np.vstack([ref.A, ref.B, ref.legs.reshape(-1, 3)]))
    allpts = np.vstack(allpts)
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    A0 = poses[0].A
    R0 = float(np.max(np.linalg.norm(A0[:, :2], axis=1)))

    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    t = np.linspace(0, 2 * math.pi, 121)
    for k, (s, pose, lab) in enumerate(zip(states, poses, labels)):
        ax = fig.add_subplot(nrows, ncols, k + 1, projection="3d")
        ax.plot(R0 * np.cos(t), R0 * np.sin(t), 0 * t, color="0.6", lw=0.6, ls="--")
        tri = np.vstack([pose.A, pose.A[:1]])
        ax.plot(tri[:, 0], tri[:, 1], tri[:, 2], color="0.35", lw=1.0)
        if ref is not None:
            for leg in ref.legs:
                ax.plot(leg[:, 0], leg[:, 1], leg[:, 2], color=REFERENCE_COLOR, lw=1.0,
                        alpha=0.9, gid="reference")
            rt = np.vstack([ref.B, ref.B[:1]])
            ax.plot(rt[:, 0], rt[:, 1], rt[:, 2], color=REFERENCE_COLOR, lw=1.0, alpha=0.9,
                    gid="reference")
        poly = Poly3DCollection([pose.B], facecolors=(0.55, 0.7, 0.9, 0.35),
                                edgecolors="navy", linewidths=1.2)
        ax.add_collection3d(poly)
        for i, leg in enumerate(pose.legs):
            ax.plot(leg[:, 0], leg[:, 1], leg[:, 2], color=LEG_COLORS[i % len(LEG_COLORS)],
                    lw=2.2, gid=f"leg{i + 1}")
            ax.text(*(pose.A[i] * 1.12), str(i + 1), fontsize=8, color="0.2", ha="center")
        ax.scatter(*pose.A.T, color="black", s=10, depthshade=False)
        ax.scatter(*pose.B.T, facecolors="white", edgecolors="black", s=14, depthshade=False)
        ax.scatter(*pose.G, color="black", marker="x", s=16, depthshade=False)
        head = lab if s.shape[0] == n else (
            f"{lab}:  {lam_name} = {_format_value(s[-1], True, 4)}" if lam_degrees
            else f"{lab}:  {lam_name} = {_fmt(s[-1])}")
        ax.set_title(head, fontsize=10, fontweight="bold")
        _set_equal_3d(ax, lo, hi)
        ax.view_init(elev=elev, azim=azim)
        # no 3-D axes box (its ticks collide with the axis names in small panels and
        # cost half the drawing time): a triad x, y, z in the corner shows the frame
        ax.set_axis_off()
        _triad(ax, 0.5 * (lo + hi), float(np.max(hi - lo)))
    if title:
        fig.suptitle(title, fontsize=9, y=1.0 - 0.04 / fig.get_figheight(), va="top")
    return fig


def _triad(ax, centre, span):
    """Arrows x, y, z in the lower left corner of a 3-D panel, drawn in 2-D along the
    projected directions of the axes (so they never leave the panel)."""
    from mpl_toolkits.mplot3d import proj3d

    M = ax.get_proj()

    def screen(p):
        x2, y2, _ = proj3d.proj_transform(*p, M)
        return ax.transData.transform((x2, y2))

    p0 = screen(centre)
    for name, e in zip("xyz", np.eye(3)):
        d = screen(centre + 0.1 * span * e) - p0
        d = d / max(float(np.hypot(*d)), 1e-12)
        ax.annotate(name, xy=(0.07, 0.1), xycoords="axes fraction", xytext=tuple(20.0 * d),
                    textcoords="offset points", ha="center", va="center", fontsize=7,
                    color="0.25", gid=f"triad:{name}",
                    arrowprops=dict(arrowstyle="<|-", lw=0.7, color="0.25", shrinkA=1,
                                    shrinkB=0, mutation_scale=6))


def _fmt(x: float) -> str:
    x = float(x)
    return "0" if abs(x) < 5e-10 else f"{x:.4g}"


# --------------------------------------------------------------------------------------
# both figures
# --------------------------------------------------------------------------------------
def diagram_figure(diagram, mechanism, path, out_dir, labels="auto", *, dpi=130,
                   samples=400, shifts=None, lam_axis="x"):
    """Write ``diagram.png`` (projected diagram) and ``poses.png`` (labelled poses).

    Parameters
    ----------
    diagram : Diagram
    mechanism : Mechanism
        For the poses (``pose(u)``) and the title.
    path : models.Path or None
        For the title.
    out_dir : str or os.PathLike
        Created if needed.
    labels : "auto", None or mapping
        ``"auto"``: :func:`auto_labels`; a mapping ``{label: where}``
        (:func:`resolve_label`); ``None``: no labels (``poses.png`` then shows
        the start point).
    dpi : int
    samples : int
        Samples per branch in the diagram.
    shifts, lam_axis
        As in :func:`plot_diagram`.

    Returns
    -------
    dict
        ``{"diagram": path, "poses": path, "labels": {label: U}, "figure": Figure,
        "poses_figure": Figure}`` (the two figures, 7 in wide, as saved); ``poses``
        and ``poses_figure`` are None for a mechanism without ``pose(u)``.
    """
    from matplotlib.figure import Figure

    out = FsPath(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if labels == "auto":
        labels = auto_labels(diagram)
    labels = dict(labels or {})
    head = describe(mechanism, path)
    title = f"{head}\n{_count_line(diagram)}"
    ax = diagram_axes(lam_axis=lam_axis)
    plot_diagram(diagram, ax=ax, labels=labels, title=title, samples=samples, shifts=shifts,
                 lam_axis=lam_axis)
    diagram_png = out / "diagram.png"
    ax.figure.savefig(diagram_png, dpi=dpi)

    resolved = dict(ax.flexkin.labels)
    if resolved:
        states, names = list(resolved.values()), list(resolved.keys())
    else:
        start = diagram.points_of_kind("start")
        states = [start[0].U] if start else [np.zeros(len(diagram.names))]
        names = ["start"]
    if not hasattr(mechanism, "pose"):  # a model without drawing (four-bar, user models)
        return {"diagram": diagram_png, "poses": None, "labels": resolved,
                "figure": ax.figure, "poses_figure": None}
    lam_period = float(np.asarray(diagram.periods, float)[-1]) if len(diagram.periods) else 0.0
    pfig = plot_poses(mechanism, states, names, lam_name=diagram.names[-1],
                      lam_degrees=abs(lam_period - 2 * math.pi) < 1e-12,
                      title=f"{head}\nposes at the labelled states (planar configuration "
                            f"u = 0 in green)")
    poses_png = out / "poses.png"
    pfig.savefig(poses_png, dpi=dpi)
    return {"diagram": diagram_png, "poses": poses_png, "labels": resolved,
            "figure": ax.figure, "poses_figure": pfig}
