r"""A scan of the reachable workspace over one model parameter (the seed paper's alpha claim).

For every value of the parameter the workspace is computed by
:func:`design.reachable.workspace` and its parts are summarised in both senses
(``"G"``: connected sets of the output point in ``z > 0``; ``"assembly"``:
connected sets of configurations). The *existence predicate* of a sense is

    a part other than the upper one (the part holding the highest reachable
    point) has a volume of at least ``min_fraction`` of the total volume and
    crosses at least ``min_lines`` lines of the grid,

fixed before any scan is run (defaults: 1 % and 2 lines; a part seen on a single
line is below the grid's resolution). Between two consecutive scan values
where the predicate differs, the transition is located by bisection on the
predicate, each bisection step a full workspace at the same grid, until the
bracket is at most ``bisect_tol`` wide. The parameter ranges where the
predicate holds are reported in each sense, each end with its bracket; a
range that reaches the first or last scan value is reported as open there.

The predicate is only as good as the grid resolves the parts: the scan records,
for every value, the largest separate part's volume fraction, so that two scans
at different grids can be compared value by value
(:func:`predicate_agreement`).

Bisection assumes one transition per scan cell; two transitions inside one cell
(a range narrower than the scan step) are not seen.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, InputTypeError
from ..models.paths import vertical
from .reachable import WorkspaceOptions, workspace

__all__ = ["ScanPoint", "WorkspaceScan", "scan_workspace", "locate_transitions",
           "bisect_predicate",
           "predicate_agreement"]

log = logging.getLogger(__name__)

SENSES = ("G", "assembly")


@dataclass
class ScanPoint:
    """The workspace at one parameter value, summarised.

    Attributes
    ----------
    value : float
    volume, volume_error : float
    empty : bool
        No reachable point (the volume 0 is then no measurement).
    n_lines : int
    seconds : float
    failures : int
        Failed explorations reported by the workspace computation.
    z_max, rho_max : float
    separate : dict
        Per sense, the volume of the largest part other than the upper one.
    separate_lines : dict
        Per sense, the lines that part crosses.
    n_parts : dict
        Per sense, the number of parts.
    exists : dict
        Per sense, the existence predicate (see the module notes).
    parts : dict
        Per sense, the parts as :meth:`design.reachable.Part.to_dict` (the 8 largest).
    lines : list of (phi, rho, intervals, {"G": [part of each interval]})
        Every line, for the section figures: the G part of each interval, 0 for the
        upper part, 1, 2, ... for the others by decreasing volume (the assembly
        parts are not recorded per interval).
    bisection : bool
        Whether the value was evaluated by the bisection (not one of the scan values).
    """

    value: float
    volume: float
    volume_error: float
    empty: bool
    n_lines: int
    seconds: float
    failures: int
    z_max: float
    rho_max: float
    separate: dict
    separate_lines: dict
    n_parts: dict
    exists: dict
    parts: dict
    lines: list = field(default_factory=list, repr=False)
    bisection: bool = False

    def fraction(self, sense: str) -> float:
        """Largest separate part's volume over the total (0 on an empty workspace)."""
        return self.separate[sense] / self.volume if self.volume > 0 else 0.0

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("value", "volume", "volume_error", "empty",
                                           "n_lines", "seconds", "failures", "z_max",
                                           "rho_max", "separate", "separate_lines", "n_parts",
                                           "exists", "parts", "bisection")}
        d["fraction"] = {s: self.fraction(s) for s in self.separate}
        return d


@dataclass
class WorkspaceScan:
    """Result of :func:`scan_workspace`.

    Attributes
    ----------
    param : str
    values : ndarray
        The scan values (sorted).
    volume, volume_error : ndarray
        At the scan values.
    points : list of ScanPoint
        At the scan values.
    bisection : dict
        Per sense, the list of ``{"bracket": [a, b], "inside": "a" | "b", "points": [...]}``
        of every transition (``inside``: which end has the predicate true).
    intervals : dict
        Per sense, ``[[lo, hi], ...]``: the ranges where the predicate holds, each end the
        middle of its bracket.
    brackets : dict
        Per sense, ``[[[a, b], [c, d]], ...]``: the brackets of the ends (an end at the
        first or last scan value that is not a transition: ``[v, v]``, with ``open``).
    open_ends : dict
        Per sense, ``[[bool, bool], ...]``: whether each end is the end of the scan range
        rather than a located transition.
    options : WorkspaceOptions
    min_fraction : float
    min_lines : int
    bisect_tol : float
    seconds : float
    """

    param: str
    values: np.ndarray
    volume: np.ndarray
    volume_error: np.ndarray
    points: list
    bisection: dict
    intervals: dict
    brackets: dict
    open_ends: dict
    options: WorkspaceOptions
    min_fraction: float
    min_lines: int
    bisect_tol: float
    rho_tol_relative: float | None
    seconds: float

    def exists(self, sense: str) -> np.ndarray:
        """The predicate at the scan values."""
        return np.array([p.exists[sense] for p in self.points])

    def to_dict(self) -> dict:
        o = self.options
        return {"param": self.param, "values": self.values.tolist(),
                "volume": self.volume.tolist(), "volume_error": self.volume_error.tolist(),
                "empty": [p.empty for p in self.points],
                "exists": {s: self.exists(s).tolist() for s in SENSES},
                "fraction": {s: [p.fraction(s) for p in self.points] for s in SENSES},
                "intervals": self.intervals, "brackets": self.brackets,
                "open_ends": self.open_ends,
                "bisection": {s: [{"bracket": t["bracket"], "inside": t["inside"],
                                   "evaluations": len(t["points"])}
                                  for t in self.bisection[s]] for s in SENSES},
                "predicate": {"min_fraction": self.min_fraction, "min_lines": self.min_lines,
                              "definition": "a part other than the upper one with volume >= "
                                            "min_fraction * volume crossing >= min_lines lines"},
                "bisect_tol": self.bisect_tol,
                "grid": {"dphi": o.dphi, "n_rho": o.n_rho, "rho_tol": o.rho_tol,
                         "rho_tol_relative": self.rho_tol_relative, "n_free": o.n_free,
                         "n_heights": o.n_heights, "n_starts": o.n_starts, "seed": o.seed,
                         "phi_levels": o.phi_levels},
                "points": [p.to_dict() for p in self.points],
                "seconds": self.seconds}


def bisect_predicate(predicate, a: float, b: float, tol: float, pa=None, pb=None):
    """Locate a change of a boolean predicate between ``a`` and ``b`` by bisection.

    Parameters
    ----------
    predicate : callable
        ``predicate(x) -> (bool, info)``.
    a, b : float
        ``a < b`` with ``predicate(a) != predicate(b)``.
    tol : float
        Largest width of the returned bracket, > 0.
    pa, pb : bool, optional
        The predicate at ``a`` and ``b`` when already known.

    Returns
    -------
    (lo, hi) : (float, float)
        A bracket of width <= ``tol`` with ``predicate(lo) == pa`` and ``predicate(hi) == pb``.
    infos : list of (x, bool, info)
        Every evaluation made.

    Raises
    ------
    InputError
        If ``a >= b``, ``tol <= 0`` or the predicate is equal at both ends.
    """
    if not (math.isfinite(a) and math.isfinite(b) and a < b):
        raise InputError(f"the bisection needs a < b, got a = {a!r}, b = {b!r}")
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise InputError(f"`bisect_tol` must be a finite number > 0, got {tol!r}")
    infos = []
    if pa is None:
        pa, info = predicate(a)
        infos.append((a, bool(pa), info))
    if pb is None:
        pb, info = predicate(b)
        infos.append((b, bool(pb), info))
    if bool(pa) == bool(pb):
        raise InputError(f"the predicate is {bool(pa)} at both ends {a!r} and {b!r}: "
                         "nothing to bisect")
    lo, hi = float(a), float(b)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        pm, info = predicate(mid)
        infos.append((mid, bool(pm), info))
        if bool(pm) == bool(pa):
            lo = mid
        else:
            hi = mid
    return (lo, hi), infos


def _mechanism_at(model, param, value):
    if callable(model) and not hasattr(model, "params"):
        return model(value)
    params = dict(model.params)
    if param not in params:
        raise InputError(f"`param` must be one of the model's parameters "
                         f"{sorted(params)}, got {param!r}")
    params[param] = float(value)
    return type(model)(**params)


def _summary(ws, value, min_fraction, min_lines, bisection=False) -> ScanPoint:
    sep, sep_lines, n_parts, exists, parts = {}, {}, {}, {}, {}
    for s in SENSES:
        ps = [p for p in ws.parts if p.sense == s]
        others = [p for p in ps if not p.upper]
        big = max(others, key=lambda p: p.volume) if others else None
        sep[s] = float(big.volume) if big is not None else 0.0
        sep_lines[s] = int(big.n_lines) if big is not None else 0
        n_parts[s] = len(ps)
        exists[s] = bool(not ws.empty and big is not None
                         and big.volume >= min_fraction * ws.volume
                         and big.n_lines >= min_lines)
        parts[s] = [p.to_dict() for p in ps[:8]]
    g_of = {}
    g_parts = sorted((p for p in ws.parts if p.sense == "G"), key=lambda p: (not p.upper,
                                                                            -p.volume))
    for k, p in enumerate(g_parts):
        for key, iv in p.members:
            g_of[(key, tuple(iv))] = k
    lines = [(ln.phi, ln.rho, [tuple(iv) for iv in ln.intervals],
              {"G": [g_of.get((ln.key, tuple(iv)), -1) for iv in ln.intervals]})
             for ln in ws.lines]
    return ScanPoint(value=float(value), volume=float(ws.volume),
                     volume_error=float(ws.volume_error), empty=bool(ws.empty),
                     n_lines=ws.n_lines, seconds=float(ws.seconds),
                     failures=sum(len(ln.failures) for ln in ws.lines), z_max=float(ws.z_max),
                     rho_max=float(ws.rho_max), separate=sep, separate_lines=sep_lines,
                     n_parts=n_parts, exists=exists, parts=parts, lines=lines,
                     bisection=bisection)


def _evaluate(args) -> ScanPoint:
    model, param, value, opts, rel, domain, min_fraction, min_lines, bis = args
    mech = _mechanism_at(model, param, value)
    if rel is not None:
        b = mech.lam_bounds(vertical(0.0, 0.0))
        if b is None:
            raise InputError(f"`rho_tol_relative` needs the model's reach: {mech.label()} "
                             "has no lam_bounds on a vertical path")
        opts = dataclasses.replace(opts, rho_tol=rel * float(b[1]))
    ws = workspace(mech, opts, domain=domain)
    return _summary(ws, value, min_fraction, min_lines, bis)


def _bisect_task(args):
    model, param, a, b, pa, pb, sense, opts, rel, domain, min_fraction, min_lines, tol = args

    def pred(x):
        pt = _evaluate((model, param, x, opts, rel, domain, min_fraction, min_lines, True))
        return pt.exists[sense], pt

    (lo, hi), infos = bisect_predicate(pred, a, b, tol, pa=pa, pb=pb)
    return sense, (lo, hi), [info for _, _, info in infos]


def _runs(values, flags):
    """Index ranges [i, j] of consecutive True flags."""
    out, start = [], None
    for i, f in enumerate(flags):
        if f and start is None:
            start = i
        if not f and start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, len(flags) - 1))
    return out


def scan_workspace(model, param: str, values, options: WorkspaceOptions | None = None, *,
                   bisect_tol: float = 1e-3, min_fraction: float = 0.01, min_lines: int = 2,
                   rho_tol_relative: float | None = None, domain=None, workers: int = 1,
                   bisect: bool = True, callback=None) -> WorkspaceScan:
    """The workspace over a scan of one parameter, and where a separate part exists.

    Parameters
    ----------
    model : models.Mechanism or callable
        A mechanism (the scanned parameter replaced in its ``params``), or
        ``factory(value) -> Mechanism``.
    param : str
        The parameter's name (``"alpha"``).
    values : array_like
        At least 2 finite values; sorted before use.
    options : WorkspaceOptions, optional
        The grid of every workspace (its ``workers`` is ignored: each workspace is
        serial, the scan values are distributed).
    bisect_tol : float
        Width of the bracket of each transition, > 0.
    min_fraction : float
        Smallest volume fraction of a separate part counted by the predicate, in [0, 1).
    min_lines : int
        Fewest lines a counted separate part crosses, >= 1.
    rho_tol_relative : float, optional
        If given, every workspace's ``rho_tol`` is this times the model's reach in ``z``
        at that value (so the resolution follows the size of the workspace).
    domain : dict, optional
        As for :func:`design.reachable.workspace`.
    workers : int
        Processes (at most as many workspaces at once), >= 1.
    bisect : bool
        Whether to locate the transitions (False: the intervals' ends are the scan cells
        ``[v_i, v_{i+1}]`` where the predicate changes).
    callback : callable, optional
        ``callback(done, total)`` after each scan value and each transition.

    Returns
    -------
    WorkspaceScan

    Raises
    ------
    InputError
        On bad input (as named in the message).
    """
    t0 = time.perf_counter()
    opts = options if options is not None else WorkspaceOptions()
    if not isinstance(opts, WorkspaceOptions):
        raise InputTypeError(f"`options` must be a WorkspaceOptions, got {type(opts).__name__}")
    if not isinstance(param, str):
        raise InputTypeError(f"`param` must be a str, got {type(param).__name__}")
    try:
        vals = np.sort(np.asarray(values, dtype=float).ravel())
    except (TypeError, ValueError) as e:
        raise InputError(f"`values` must be numbers, got {values!r}") from e
    if vals.size < 2 or not np.all(np.isfinite(vals)) or np.any(np.diff(vals) <= 0):
        raise InputError(f"`values` must hold at least 2 distinct finite numbers, got {values!r}")
    if not (isinstance(min_fraction, (int, float)) and 0.0 <= min_fraction < 1.0):
        raise InputError(f"`min_fraction` must be in [0, 1), got {min_fraction!r}")
    if isinstance(min_lines, bool) or not isinstance(min_lines, (int, np.integer)) \
            or min_lines < 1:
        raise InputError(f"`min_lines` must be an integer >= 1, got {min_lines!r}")
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise InputError(f"`workers` must be an integer >= 1, got {workers!r}")
    if not (isinstance(bisect_tol, (int, float)) and math.isfinite(bisect_tol)
            and bisect_tol > 0):
        raise InputError(f"`bisect_tol` must be a finite number > 0, got {bisect_tol!r}")
    if rho_tol_relative is not None and not (isinstance(rho_tol_relative, (int, float))
                                             and 0 < rho_tol_relative < 1):
        raise InputError(f"`rho_tol_relative` must be in (0, 1), got {rho_tol_relative!r}")
    for v in vals:  # the parameter exists and every value is allowed
        _mechanism_at(model, param, v)
    opts = dataclasses.replace(opts, workers=1)
    jobs = [(model, param, float(v), opts, rho_tol_relative, domain, min_fraction, min_lines,
             False) for v in vals]
    done = 0

    def tick(total):
        nonlocal done
        done += 1
        if callback is not None:
            callback(done, total)

    points = []
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            for pt in ex.map(_evaluate, jobs):
                points.append(pt)
                tick(len(vals))
    else:
        for job in jobs:
            points.append(_evaluate(job))
            tick(len(vals))
    sc = WorkspaceScan(param=param, values=vals,
                       volume=np.array([p.volume for p in points]),
                       volume_error=np.array([p.volume_error for p in points]),
                       points=points, bisection={s: [] for s in SENSES}, intervals={},
                       brackets={}, open_ends={}, options=opts,
                       min_fraction=float(min_fraction), min_lines=int(min_lines),
                       bisect_tol=float(bisect_tol), rho_tol_relative=rho_tol_relative,
                       seconds=0.0)
    sc = locate_transitions(sc, model, bisect=bisect, domain=domain, workers=workers,
                            callback=callback)
    sc.seconds = time.perf_counter() - t0
    return sc


def locate_transitions(scan: WorkspaceScan, model, *, bisect: bool = True, domain=None,
                       workers: int = 1, callback=None) -> WorkspaceScan:
    """Bisect every change of the predicate between consecutive values of a scan.

    Used by :func:`scan_workspace`; call it on a scan made with ``bisect=False`` to
    locate its transitions later (the scan values are not recomputed).

    Parameters
    ----------
    scan : WorkspaceScan
    model : models.Mechanism or callable
        As given to :func:`scan_workspace`.
    bisect : bool
        False: only assemble the ranges (ends bracketed by the scan cells).
    domain, workers, callback
        As for :func:`scan_workspace`.

    Returns
    -------
    WorkspaceScan
        A copy with ``bisection``, ``intervals``, ``brackets`` and ``open_ends`` set.
    """
    t0 = time.perf_counter()
    vals, points, opts = scan.values, scan.points, scan.options
    param, rho_tol_relative = scan.param, scan.rho_tol_relative
    min_fraction, min_lines, bisect_tol = scan.min_fraction, scan.min_lines, scan.bisect_tol
    done = len(vals)

    def tick(total):
        nonlocal done
        done += 1
        if callback is not None:
            callback(done, total)

    tasks = []
    for s in SENSES if bisect else ():
        flags = [p.exists[s] for p in points]
        for i in range(len(vals) - 1):
            if flags[i] != flags[i + 1]:
                tasks.append((model, param, float(vals[i]), float(vals[i + 1]), flags[i],
                              flags[i + 1], s, opts, rho_tol_relative, domain, min_fraction,
                              min_lines, bisect_tol))
    results = []
    total = len(vals) + len(tasks)
    if workers > 1 and len(tasks) > 1:
        with ProcessPoolExecutor(max_workers=min(workers, len(tasks))) as ex:
            for r in ex.map(_bisect_task, tasks):
                results.append(r)
                tick(total)
    else:
        for t in tasks:
            results.append(_bisect_task(t))
            tick(total)
    bisection = {s: [] for s in SENSES}
    for t, (s, (lo, hi), pts) in zip(tasks, results):
        bisection[s].append({"bracket": [lo, hi], "inside": "a" if t[4] else "b",
                             "points": pts, "cell": [t[2], t[3]]})
    intervals, brackets, open_ends = {}, {}, {}
    for s in SENSES:
        flags = [p.exists[s] for p in points]
        by_cell = {tuple(b["cell"]): b["bracket"] for b in bisection[s]}
        if not bisect:
            by_cell = {(float(u), float(v)): [float(u), float(v)]
                       for u, v in zip(vals[:-1], vals[1:])}
        iv, br, op = [], [], []
        for i, j in _runs(vals, flags):
            if i == 0:
                lo_b, lo_open = [float(vals[0]), float(vals[0])], True
            else:
                lo_b, lo_open = list(by_cell[(float(vals[i - 1]), float(vals[i]))]), False
            if j == len(vals) - 1:
                hi_b, hi_open = [float(vals[-1]), float(vals[-1])], True
            else:
                hi_b, hi_open = list(by_cell[(float(vals[j]), float(vals[j + 1]))]), False
            iv.append([0.5 * sum(lo_b), 0.5 * sum(hi_b)])
            br.append([lo_b, hi_b])
            op.append([lo_open, hi_open])
        intervals[s], brackets[s], open_ends[s] = iv, br, op
    return dataclasses.replace(scan, bisection=bisection, intervals=intervals,
                               brackets=brackets, open_ends=open_ends,
                               seconds=scan.seconds + time.perf_counter() - t0)


def predicate_agreement(a: WorkspaceScan, b: WorkspaceScan) -> dict:
    """Compare the predicate of two scans (two grids) at their common values.

    Returns
    -------
    dict
        Per sense ``{"agree": int, "total": int, "differ_at": [values]}``.

    Raises
    ------
    InputError
        If the scans share no value.
    """
    common = sorted(set(a.values.tolist()) & set(b.values.tolist()))
    if not common:
        raise InputError("the two scans share no parameter value")
    pa = {p.value: p for p in a.points}
    pb = {p.value: p for p in b.points}
    out = {}
    for s in SENSES:
        differ = [v for v in common if pa[v].exists[s] != pb[v].exists[s]]
        out[s] = {"agree": len(common) - len(differ), "total": len(common), "differ_at": differ}
    return out
