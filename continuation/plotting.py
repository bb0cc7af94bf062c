"""Projected bifurcation diagrams: state components of a branch against ``lam``.

Only the object-oriented matplotlib API is used (no ``pyplot.show``), so the
functions work with any backend, including the non-interactive ``Agg``.
"""

from __future__ import annotations

import numbers

import numpy as np
from ..errors import InputError

__all__ = ["plot_branch"]

_FOLD_STYLE = {"marker": "o", "facecolors": "black", "edgecolors": "black"}
_BIFURCATION_STYLE = {"marker": "o", "facecolors": "none", "edgecolors": "red", "linewidths": 1.5}
_OTHER_STYLE = {"marker": "D", "facecolors": "none", "edgecolors": "black"}


def _marker_style(kind: str) -> dict:
    if kind == "fold":
        return _FOLD_STYLE
    if "bifurcation" in kind:
        return _BIFURCATION_STYLE
    return _OTHER_STYLE


def _format_shift(value: float) -> str:
    """``" + 2π"`` for multiples of pi/2, else ``" + 1.5"``."""
    k = value / (np.pi / 2)
    if abs(k - round(k)) < 1e-12 and round(k) != 0:
        k = int(round(k))
        sign = "-" if k < 0 else "+"
        k = abs(k)
        text = {1: "π/2", 2: "π"}.get(k, f"{k // 2}π" if k % 2 == 0 else f"{k}π/2")
        return f" {sign} {text}"
    return f" {'-' if value < 0 else '+'} {abs(value):g}"


def _component_index(problem, c) -> int:
    n = problem.n
    if isinstance(c, str):
        try:
            return problem.state_names.index(c)
        except ValueError:
            raise InputError(f"unknown component {c!r}; the state components are "
                             f"{', '.join(problem.state_names)}") from None
    if isinstance(c, bool) or not isinstance(c, (numbers.Integral, np.integer)):
        raise InputError(f"a component must be a state name or an index, got {c!r}")
    c = int(c)
    if not -n <= c < n:
        raise InputError(f"component index must be in [{-n}, {n - 1}], got {c}")
    return c % n


def plot_branch(branch, ax=None, components=None, shift=None, mark_special=True, *,
                samples=None, **style):
    """Plot state components of a branch against the continuation parameter.

    The projected bifurcation diagram of the seed paper (Figs. 3a, 4a): the
    parameter ``lam`` on the x axis and one curve ``(lam(s), u_j(s) + shift_j)``
    per selected component ``j``, sampled at points equally spaced in the
    pseudo-arc-length ``s`` (so folds, where ``lam`` turns back, are drawn as
    smooth curves). Special points (folds, events) are marked on every curve.

    Parameters
    ----------
    branch : continuation.Branch
        The branch; its problem gives the names (``state_names``, ``lam_name``).
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; default a new figure (``matplotlib.figure.Figure``,
        not registered with pyplot).
    components : sequence of str or int, optional
        State components to plot, by name or index (default: all ``n``).
    shift : mapping or sequence of float, optional
        Constant added to each plotted component, e.g. ``{"t12": 2*np.pi,
        "t22": 2*np.pi, "t13": 4*np.pi, "t23": 4*np.pi}`` to separate the
        legs as in the paper; a mapping from names (or indices) to shifts
        (missing components are not shifted), or a sequence with one value per
        plotted component. Shifts appear in the line labels (``"t12 + 2π"``).
    mark_special : bool
        Mark the branch's special points (``branch.special_points``), one
        scatter per kind: folds with filled black circles, bifurcations
        (kinds containing ``"bifurcation"``) with open red circles as in the
        paper, other kinds (events) with open black diamonds. The markers are
        scatter collections (``ax.collections``), so ``ax.lines`` holds exactly
        one line per component.
    samples : int, optional
        Number of sample points (default ``max(400, 40 * len(branch))``),
        ``branch.sample(samples)``.
    **style
        Keyword arguments for every ``ax.plot`` call (``lw``, ``color``, ...).

    Returns
    -------
    matplotlib.axes.Axes
        With one ``Line2D`` per component, in the order of ``components``,
        labelled with the component name (and its shift). Axis labels that
        were empty are set: x to ``lam_name``, y to the plotted component names
        (up to 3, else "state components"), with "(shifted)" if any is shifted
        and "(rad)" on an axis whose components all have period ``2 pi``.

    Examples
    --------
    >>> import numpy as np
    >>> from flexkin.continuation import Problem, continue_branch
    >>> from flexkin.continuation.plotting import plot_branch
    >>> circle = Problem(lambda u, lam: [u[0] ** 2 + lam ** 2 - 1.0], 1)
    >>> b = continue_branch(circle, [1.0], 0.0, lam_range=(-2, 2))
    >>> ax = plot_branch(b, samples=50)
    >>> len(ax.lines), ax.get_xlabel(), ax.get_ylabel()
    (1, 'lam', 'u0')
    """
    problem = branch.problem
    n = problem.n
    if components is None:
        idx = list(range(n))
    else:
        if isinstance(components, (str, numbers.Integral)):
            components = [components]
        idx = [_component_index(problem, c) for c in components]
        if not idx:
            raise InputError("`components` must not be empty")

    shifts = np.zeros(len(idx))
    if shift is not None:
        if hasattr(shift, "items"):
            by_index = {}
            for key, value in shift.items():
                by_index[_component_index(problem, key)] = value
            shifts = np.array([by_index.get(j, 0.0) for j in idx], dtype=float)
        else:
            shifts = np.asarray(shift, dtype=float).reshape(-1)
            if shifts.shape != (len(idx),):
                raise InputError(f"`shift` must have one value per plotted component "
                                 f"({len(idx)}), got {shifts.size}")
        if not np.all(np.isfinite(shifts)):
            raise InputError(f"`shift` values must be finite, got {shifts.tolist()}")

    if samples is None:
        samples = max(400, 40 * len(branch))
    if isinstance(samples, bool) or not isinstance(samples, (numbers.Integral, np.integer)) \
            or samples < 2:
        raise InputError(f"`samples` must be an integer >= 2, got {samples!r}")

    if ax is None:
        from matplotlib.figure import Figure
        fig = Figure(figsize=(6.5, 4.5))
        fig.subplots_adjust(left=0.12, right=0.97, bottom=0.12, top=0.95)
        ax = fig.add_subplot()

    if len(branch) == 0:
        return ax
    _, U = branch.sample(int(samples))
    lam = U[:, -1]
    for j, dj in zip(idx, shifts):
        label = problem.state_names[j] + (_format_shift(dj) if dj != 0 else "")
        ax.plot(lam, U[:, j] + dj, label=label, **style)

    if mark_special:
        kinds: dict[str, list] = {}
        for p in branch.special_points:
            kinds.setdefault(p.kind, []).append(p)
        for kind, pts in kinds.items():
            x = np.repeat([p.lam for p in pts], len(idx))
            y = np.concatenate([p.U[idx] + shifts for p in pts])
            st = _marker_style(kind)
            ax.scatter(x, y, s=30, zorder=5, label=kind, **st)

    periods = np.asarray(getattr(problem, "periods", np.zeros(n + 1)), dtype=float)
    if not ax.get_xlabel():
        ax.set_xlabel(problem.lam_name + (" (rad)" if _is_angle(periods[-1]) else ""))
    if not ax.get_ylabel():
        names = [problem.state_names[j] for j in idx]
        text = ", ".join(names) if len(names) <= 3 else "state components"
        if shifts.any():
            text += " (shifted)"
        if all(_is_angle(periods[j]) for j in idx):
            text += " (rad)"
        ax.set_ylabel(text)
    return ax


def _is_angle(period) -> bool:
    """A component of period 2 pi is an angle in radians."""
    return abs(float(period) - 2.0 * np.pi) < 1e-12
