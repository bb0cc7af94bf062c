r"""A study's ``[optimise]`` block end to end: NLopt, then flexure sizing of each optimum.

:func:`run_optimise` runs :func:`flexkin.design.optimise.optimise_study` on the
study's store (one NLopt run per combination of the non-optimised factors and per
actuation choice, ranked per combination; every evaluation stored under its
content hash, so a resumed call takes them all from the store), then, when the
study has a ``[flexure]`` table, sizes the flexure hinges of the optima its
``apply_to`` names (``"best"``, the default: the best-ranked feasible optimum of
each combination of the other factors, ties included; ``"all"``: every feasible
optimum, one per actuation choice and combination) with
:func:`flexkin.design.flexure.size_flexures`, and writes into ``out``:

* ``optimise.json`` -- per run: the algorithm, NLopt's result code in words,
  the optimum ``x`` (radians; angle variables also in degrees), the objective
  and each constraint's value there (and whether it holds), the evaluation
  counts (``n_evals``, ``n_computed``, ``cache_hits``), the rank; and its
  ``flexure``: ``k`` per joint with its bounds, the peak effort, the output
  stiffness, the binding constraints, the hinge dimensions and each hinge's
  rotation range, or (``status = "infeasible"``) the message of the
  :class:`~flexkin.design.flexure.InfeasibleDesignError` naming the binding
  requirement;
* ``optimise_history.png`` -- :func:`~flexkin.design.optimise.plot_history` of the
  best run (rank 1 of the first combination with a feasible optimum);
* ``flexure.png`` -- :func:`~flexkin.design.flexure.plot_flexure` of that run's
  flexure sizing (removed when there is none, so that a stale figure never
  describes another optimum).

Why ``"best"`` is the default
----------------------------
The actuation choices are the discrete alternatives of one design question,
enumerated around NLopt and ranked: the answer is the rank-1 optimum, and that is
the design a user takes to hinge sizing (the bundled ``optimise_amplification``
sizes "the optimum"). Sizing every choice's optimum costs one sizing per choice
(about 1.5 s each on the 3-US) for designs that lost the ranking; ``apply_to =
"all"`` asks for it, e.g. to compare the hinges of the choices. Runs not sized get
``flexure = {"status": "skipped", "reason": ...}``.

Sizings are stored
------------------
Each sizing (done, or infeasible with its reason) is stored in the study's store
(``derived`` table, kind ``"flexure"``) under :func:`flexure_key`: a content hash
of the optimum's :func:`~flexkin.design.evaluation.design_key` (the design, the
settings, the model source, the flexkin version), the actuation choice, the path
index, the ``[flexure]`` table (``apply_to`` excepted) and the source of the
sizing code (``design/flexure.py`` and this module) and the cvxpy version. A
resumed or repeated run takes every sizing it has from there and computes none
twice (``optimise.json``: ``flexure_computed``, ``flexure_from_store``; each
entry's ``from_store``); a changed table, optimum or code computes it again. A
sizing that failed numerically is not stored (it is retried).

Which configuration is sized
----------------------------
The flexures are sized on the configuration the optimum's metrics describe:
the start configuration of :mod:`flexkin.design.evaluation` (same start state
at ``lam0``, found as :func:`~flexkin.design.evaluation.evaluate_design` finds
it). Its curve is retraced as one branch over the flexure stroke ``[lo, hi]``
(from the start state to ``lo``, then from ``lo`` to ``hi``, with the study's
continuation settings), so that the convex program sees the working
configuration's assembly mode and not another branch of the diagram crossing
the stroke. A stroke the curve does not reach without a fold is reported as
infeasible with the reason.

The ``[flexure]`` table holds :class:`~flexkin.design.flexure.FlexureOptions`
keys and ``apply_to``. Without ``stroke`` the optimum's path's ``stroke`` is used (an error if
it has none); without ``work``, the optimum's working value (when it lies in
the stroke; else the stroke's midpoint). The table is validated before any
optimisation is run.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path as FsPath

from ..design._json import json_ready
from ..errors import InputError, InputTypeError, NumericalError

__all__ = ["run_optimise", "size_optimum", "flexure_key", "OPTIMISE_JSON", "HISTORY_PNG",
           "FLEXURE_PNG", "FLEXURE_KIND"]

OPTIMISE_JSON = "optimise.json"
HISTORY_PNG = "optimise_history.png"
FLEXURE_PNG = "flexure.png"
FLEXURE_KIND = "flexure"

_ON_ERROR = {"raise": "raise", "abort": "raise", "infeasible": "infeasible",
             "continue": "infeasible"}


def _plain(v):
    """JSON-safe: numpy scalars and arrays to Python, non-finite floats to None."""
    return json_ready(v, inf="none")


def _write_json(file: FsPath, obj: dict) -> None:
    tmp = file.with_name(file.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(obj, f, indent=1, allow_nan=False)
        f.write("\n")
    os.replace(tmp, file)


# --- the flexure table ----------------------------------------------------------------
def _flexure_options(table: dict, choice, work):
    """:class:`FlexureOptions` from the study's table, the stroke and working point
    defaulting to the path's (see the module notes)."""
    from ..design.flexure import FlexureOptions

    t = {k: v for k, v in table.items() if k != "apply_to"}
    if "stroke" not in t:
        if choice is None or choice.stroke is None:
            raise InputError("`flexure.stroke` is required (the path gives no `stroke`): the "
                             "stroke [lo, hi] of the path parameter to size the hinges over")
        t["stroke"] = list(choice.stroke)
    if "work" not in t and work is not None:
        try:
            lo, hi = (float(x) for x in t["stroke"])
        except (TypeError, ValueError):
            lo = hi = None  # FlexureOptions names the bad stroke
        if lo is not None and lo <= work <= hi:
            t["work"] = float(work)
    return FlexureOptions.from_dict(t, "flexure")


def _retrace(mech, path, u0, lam0, stroke, settings):
    """One branch of the start configuration's curve over ``stroke`` (see the module
    notes); an :class:`InputError` when the curve does not reach it."""
    from ..continuation import continue_branch

    lo, hi = stroke
    problem = mech.problem(path)
    kw = dict(order=settings.order, eps=settings.eps, tol=settings.residual_tol,
              max_steps=settings.max_steps)
    name = path.lam_name

    def reach(u, lam, target):
        d = 1 if target > lam else -1
        b = continue_branch(problem, u, lam, d, lam_range=(min(lam, target), max(lam, target)),
                            **kw)
        end = float(b.end[-1])
        if abs(end - target) > 1e-9 * max(1.0, abs(target)):
            raise InputError(f"the start configuration's curve on {path.label} does not reach "
                             f"{name} = {target:g} from {name} = {lam:g}: the continuation "
                             f"stopped at {name} = {end:.6g} ({b.termination.value}); the "
                             f"flexure stroke must lie on that curve, without a fold")
        return b
    u_lo = u0
    if lam0 != lo:
        u_lo = reach(u0, lam0, lo).end[:-1]
    return reach(u_lo, lo, hi)


def size_optimum(design, settings, actuation, table: dict, *, path: int = 0):
    """Size the flexure hinges of one design (an optimum) for one actuation choice.

    Parameters
    ----------
    design : design.evaluation.Design
    settings : design.evaluation.Settings
    actuation : str
        One actuation choice (``"t11,t12,t13"``).
    table : dict
        A study's ``[flexure]`` table (:class:`~flexkin.design.flexure.FlexureOptions`
        keys; ``stroke`` and ``work`` default to the path's, see the module notes).
    path : int
        Index of the design's path (default 0; the objective's path of a study).

    Returns
    -------
    design.flexure.FlexureResult

    Raises
    ------
    design.flexure.InfeasibleDesignError
        A requirement cannot be met (the message names it).
    InputError
        Bad table; the stroke not reached by the start configuration's curve, or
        holding a parallel singularity of the actuation.
    NumericalError
        The continuation or the solver failed.
    """
    from ..design.evaluation import PathChoice, _build_path, _resolve, _start_state
    from ..design.flexure import size_flexures

    spec, mech = _resolve(design)
    if design.paths:
        if not 0 <= path < len(design.paths):
            raise InputError(f"`path` must be an index in [0, {len(design.paths) - 1}], got "
                             f"{path!r}")
        choice = design.paths[path]
    else:
        names = list(spec.path_specs())
        if not names:
            raise InputError(f"model {design.model} declares no paths")
        choice = PathChoice(names[0])
    _, built, _, lam0, work = _build_path(design, spec, mech, choice)
    opts = _flexure_options(table, choice, work)
    u0, _ = _start_state(design, spec, mech, built, lam0)
    branch = _retrace(mech, built, u0, lam0, opts.stroke, settings)
    return size_flexures(mech, branch, actuation, opts, path=built)


def _flexure_entry(res, seconds) -> dict:
    """The JSON record of a :class:`FlexureResult`."""
    j = list(res.joints)
    o = res.options
    hinges = []
    for h in res.hinges:
        hinges.append({k: v for k, v in h.items()})
    return _plain({
        "status": "done", "actuation": res.actuation, "lam_name": res.data.lam_name,
        "stroke": list(o.stroke), "work": o.work_point, "effort": o.effort,
        "effort_norm": o.effort_norm, "hinge": o.hinge,
        "k": dict(zip(j, res.k)), "k_lo": dict(zip(j, res.k_lo)), "k_hi": dict(zip(j, res.k_hi)),
        "peak_effort": res.peak_effort, "peak_effort_dense": res.info.get("peak_dense"),
        "stiffness": res.stiffness, "K_min": o.K_min, "binding": list(res.binding),
        "hinges": hinges, "deflection": dict(zip(j, res.deflection)),
        "rotation_range": dict(zip(j, res.rotation_range)), "theta0": dict(zip(j, res.theta0)),
        "lam": res.lam, "effort_curve": res.effort_curve, "efforts": res.effort,
        "options": o.to_dict(), "solver": res.info.get("solver"),
        "solver_status": res.info.get("status"), "seconds": seconds})


# --- the stored sizings ---------------------------------------------------------------
_SOURCES: dict = {}


def _code_hash() -> str:
    """SHA-256 of the sizing code's sources (``design/flexure.py``, this module) and the
    cvxpy version: a sizing stored by other code is not taken."""
    if "hash" not in _SOURCES:
        import hashlib

        import cvxpy

        from ..design import flexure

        h = hashlib.sha256()
        for mod in (flexure, sys.modules[__name__]):
            h.update(FsPath(mod.__file__).read_bytes())
        h.update(str(cvxpy.__version__).encode())
        _SOURCES["hash"] = h.hexdigest()
    return _SOURCES["hash"]


def flexure_key(design, settings, actuation: str, table: dict, path: int = 0) -> str:
    """The content key of one flexure sizing (:func:`size_optimum`'s arguments).

    A SHA-256 of the optimum's :func:`~flexkin.design.evaluation.design_key` (design,
    settings, model source, flexkin version), the actuation choice, the path index,
    the ``[flexure]`` table without ``apply_to`` (which selects the optima, it does
    not change a sizing) and :func:`_code_hash`.
    """
    import hashlib

    from .. import __version__
    from ..design.evaluation import design_key

    text = json.dumps({"kind": FLEXURE_KIND, "design": design_key(design, settings),
                       "actuation": str(actuation), "path": int(path),
                       "table": {k: v for k, v in table.items() if k != "apply_to"},
                       "flexkin": __version__, "code": _code_hash()},
                      sort_keys=True, allow_nan=False, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _plot_stored(entry: dict, file) -> None:
    """:func:`~flexkin.design.flexure.plot_flexure` of a sizing's JSON entry (computed
    now or taken from the store: the figure needs nothing else)."""
    import matplotlib.pyplot as plt

    from ..design.flexure import plot_flexure

    fig = plot_flexure(entry, file)
    plt.close(fig)


# --- the run --------------------------------------------------------------------------
class _Bar:
    """A tqdm bar of the evaluations (``total``: the budgets, an upper bound)."""

    def __init__(self, total, name, enabled):
        from tqdm import tqdm

        self.hits = 0
        self.bar = tqdm(total=total, desc=f"{name} (optimise)", unit=" evals", file=sys.stderr,
                        disable=not enabled, leave=False, dynamic_ncols=True)

    def __call__(self, rec):
        if rec.get("source") == "cache":
            self.hits += 1
        self.bar.set_postfix_str(f"from store {self.hits}", refresh=False)
        self.bar.update(1)

    def close(self):
        self.bar.close()


def _run_entry(rc, o, angles) -> dict:
    """The JSON record of one ranked NLopt run."""
    r = rc.result
    cons = []
    for m, op, b in r.options.constraints:
        v = None if r.values is None else r.values.get(m)
        v = float(v) if isinstance(v, (bool, int, float)) else None
        holds = None if v is None else bool(
            (v >= b - r.options.constraint_tol * max(1.0, abs(b))) if op == ">=" else
            (v <= b + r.options.constraint_tol * max(1.0, abs(b))))
        cons.append({"metric": m, "op": op, "bound": b, "value": v, "holds": holds})
    return _plain({
        "choice": rc.choice, "rank": rc.rank, "run": r.run,
        "algorithm": r.algorithm, "local_algorithm": r.local_algorithm,
        "constraint_method": r.constraint_method, "status": r.status, "message": r.message,
        "code": r.code, "success": r.success, "feasible": r.feasible,
        "x": r.x, "x_deg": None if r.x is None else
        {k: math.degrees(v) for k, v in r.x.items() if k in angles},
        "objective": {"metric": o.objective.metric, "sense": o.objective.sense,
                      "value": r.value},
        "constraints": cons, "n_evals": r.n_evals, "n_computed": r.n_computed,
        "cache_hits": r.cache_hits, "repeats": r.repeats, "seconds": r.seconds,
        "notes": list(r.notes), "design": None if r.design is None else r.design.to_dict()})


def run_optimise(study, store=None, out=".", *, progress: bool = True,
                 on_error: str = "raise") -> dict:
    """Run a study's ``[optimise]`` block, size the flexures of its optima, write the files.

    Parameters
    ----------
    study : studies.spec.Study
        With an ``[optimise]`` block (and optionally a ``[flexure]`` table).
    store : studies.store.Store, optional
        The study's store (the evaluations and the optimisation histories go there;
        default: ``out/store.sqlite``, opened and closed here). Anything with the
        store's ``get``/``put``/``add_history`` will do.
    out : str or os.PathLike
        Directory of the outputs (created if needed).
    progress : bool, default True
        A tqdm bar on stderr: evaluations done (out of the budgets) and from the store.
    on_error : {"raise", "abort", "infeasible", "continue"}
        A failed evaluation (a :class:`~flexkin.errors.FlexkinError`) stops the run
        (``"raise"``, ``"abort"``) or counts as an infeasible point, stored as failed
        (``"infeasible"``, ``"continue"``, the runner's default word). A flexure
        requirement that cannot be met is never an error of the run: its message is
        recorded in ``optimise.json``.

    Returns
    -------
    dict
        The content of ``out/optimise.json``: ``study``, ``variables`` (bounds),
        ``objective``, ``constraints``, ``flexure_table``, ``combinations`` (per
        combination of the other factors: ``factors`` and ``runs``, each run with its
        ``flexure``), ``best`` (``combination`` and ``run`` indices, or ``None``),
        ``n_evals``, ``n_computed``, ``cache_hits``, ``seconds``, ``files``, and
        ``summary`` (those counts, ``best`` and its flexure status: what ``run.json``
        of :func:`studies.runner.run_study` can hold).

    Raises
    ------
    InputError
        No ``[optimise]`` block, a bad ``[flexure]`` table (its key named), a bad
        ``on_error``; and whatever the optimisation raises (with ``on_error="raise"``
        the failed evaluation's own error).
    InputTypeError
        ``out`` is not a path.
    """
    spec = getattr(study, "optimise", None)
    if spec is None:
        raise InputError(f"study {getattr(study, 'name', '?')!r} has no [optimise] block")
    if on_error not in _ON_ERROR:
        raise InputError(f"`on_error` must be one of {', '.join(map(repr, _ON_ERROR))}, got "
                         f"{on_error!r}")
    if not isinstance(out, (str, os.PathLike)):
        raise InputTypeError(f"`out` must be a directory path, got {type(out).__name__}")
    table = getattr(study, "flexure", None)
    pidx = spec.objective.path
    if table is not None:     # validate before any evaluation (stroke/work as at sizing)
        paths = tuple(study.paths)
        choice = paths[pidx] if paths else None
        _flexure_options(table, choice, None if choice is None else
                         (choice.work if choice.work is not None else choice.lam0))
    apply_to = "best" if table is None else table.get("apply_to", "best")
    if apply_to not in ("best", "all"):
        raise InputError(f"`flexure.apply_to` must be one of 'best', 'all', got {apply_to!r}")
    out = FsPath(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    own = store is None
    if own:
        from .store import Store
        store = Store(out)
    try:
        doc = _optimise_and_size(study, store, out, spec, table, apply_to, pidx, progress,
                                 on_error, t0)
    finally:
        if own:
            store.close()
    _write_json(out / OPTIMISE_JSON, doc)
    return doc


def _size_and_store(store, fkey, design, settings, choice, table, pidx, on_error) -> dict:
    """Size one optimum (:func:`size_optimum`) and store the outcome under ``fkey``
    (done or infeasible; a numerical failure is not stored, so it is retried); returns
    its JSON entry with ``from_store = False``."""
    from ..design.flexure import InfeasibleDesignError

    t1 = time.perf_counter()
    keep = True
    try:
        fr = size_optimum(design, settings, choice, table, path=pidx)
    except InfeasibleDesignError as exc:
        flex = _plain({"status": "infeasible", "error": str(exc),
                       "requirement": exc.requirement, "reachable": exc.reachable})
    except InputError as exc:
        flex = {"status": "infeasible", "error": str(exc), "requirement": "stroke"}
    except NumericalError as exc:
        if _ON_ERROR[on_error] == "raise":
            raise
        flex = {"status": "failed", "error": f"{type(exc).__name__}: {exc}"}
        keep = False
    else:
        flex = _flexure_entry(fr, time.perf_counter() - t1)
    if keep and store is not None:
        store.put_derived(fkey, kind=FLEXURE_KIND, request={
            "design": design.to_dict(), "actuation": choice, "path": pidx,
            "table": {k: v for k, v in table.items() if k != "apply_to"}},
            result=flex, seconds=time.perf_counter() - t1)
    return {**flex, "from_store": False}


def _optimise_and_size(study, store, out, spec, table, apply_to, pidx, progress, on_error,
                       t0) -> dict:
    """:func:`run_optimise` with its store open: NLopt, the sizings, the figures."""
    from .. import __version__
    from ..design.optimise import optimise_study, plot_history

    n_choices = 0 if study.actuation == "all" else len(study.actuation)
    n_combos = max(1, len({tuple(sorted((k, v) for k, v in study.factor_values(d).items()
                                        if k not in spec.variables))
                           for d in study.designs()}))
    bar = _Bar(None if study.actuation == "all" else spec.max_evals * n_combos * n_choices,
               study.name, progress)
    try:
        combos = optimise_study(study, store=store, callback=bar,
                                on_error=_ON_ERROR[on_error])
    finally:
        bar.close()
    stored = hasattr(store, "get_derived") and hasattr(store, "put_derived")
    counts = {"computed": 0, "from_store": 0}
    angles = {f.name for f in study.factors if getattr(f, "angle", False)}
    results, best, best_value = [], None, None
    sign = 1.0 if spec.objective.sense == "max" else -1.0
    flex_results = {}
    for ci, c in enumerate(combos):
        runs = []
        sized = [rc.rank for rc in c["ranking"] if rc.result.design is not None]
        best_rank = min(sized) if sized else None
        for ri, rc in enumerate(c["ranking"]):
            entry = _run_entry(rc, spec, angles)
            r = rc.result
            if table is None:
                entry["flexure"] = {"status": "skipped", "reason": "the study has no [flexure] "
                                                                   "table"}
            elif r.design is None:
                entry["flexure"] = {"status": "skipped", "reason": "no feasible optimum"}
            elif apply_to == "best" and rc.rank != best_rank:
                entry["flexure"] = {"status": "skipped", "reason":
                                    f"apply_to = 'best': rank {rc.rank} of its combination, "
                                    f"the best feasible is rank {best_rank}"}
            else:
                fkey = flexure_key(r.design, study.settings, rc.choice, table, pidx)
                got = store.get_derived(fkey) if stored else None
                if got is not None:
                    entry["flexure"] = {**got["result"], "from_store": True}
                    counts["from_store"] += 1
                else:
                    entry["flexure"] = _size_and_store(
                        store if stored else None, fkey, r.design, study.settings, rc.choice,
                        table, pidx, on_error)
                    counts["computed"] += 1
                if entry["flexure"]["status"] == "done":
                    flex_results[(ci, ri)] = entry["flexure"]
            runs.append(entry)
            if r.feasible and (best is None or sign * r.value > sign * best_value):
                best, best_value = (ci, ri), r.value
        results.append({"factors": _plain(c["factors"]), "runs": runs})
    files = {}
    hist = out / HISTORY_PNG
    flex = out / FLEXURE_PNG
    shown = best if best is not None else ((0, 0) if combos and combos[0]["ranking"] else None)
    if shown is not None:
        res = combos[shown[0]]["ranking"][shown[1]].result
        if res.history:
            plot_history(res, hist, variable=res.options.names[0])
            files["history"] = HISTORY_PNG
    if "history" not in files and hist.exists():
        hist.unlink()
    if best is not None and best in flex_results:
        _plot_stored(flex_results[best], flex)
        files["flexure"] = FLEXURE_PNG
    elif flex.exists():
        flex.unlink()
    allruns = [r for c in results for r in c["runs"]]
    doc = _plain({
        "format": "flexkin-optimise/1", "study": study.name, "flexkin_version": __version__,
        "algorithm": spec.algorithm, "local_algorithm": spec.local,
        "variables": {n: list(next(f.range for f in study.factors if f.name == n))
                      for n in spec.variables},
        "objective": {"metric": spec.objective.metric, "sense": spec.objective.sense,
                      "path": spec.objective.path},
        "constraints": [{"metric": c.metric, "op": c.op, "value": c.value, "path": c.path}
                        for c in spec.constraints],
        "budget": {"max_evals": spec.max_evals, "max_time": spec.max_time,
                   "xtol_rel": spec.xtol_rel, "ftol_rel": spec.ftol_rel, "seed": spec.seed},
        "flexure_table": table, "flexure_apply_to": apply_to,
        "flexure_computed": counts["computed"], "flexure_from_store": counts["from_store"],
        "combinations": results,
        "best": None if best is None else {"combination": best[0], "run": best[1],
                                           "choice": results[best[0]]["runs"][best[1]]["choice"],
                                           "x": results[best[0]]["runs"][best[1]]["x"],
                                           "value": best_value},
        "n_runs": len(allruns),
        "n_evals": sum(r["n_evals"] for r in allruns),
        "n_computed": sum(r["n_computed"] for r in allruns),
        "cache_hits": sum(r["cache_hits"] for r in allruns),
        "seconds": time.perf_counter() - t0,
        "files": files,
    })
    best_run = None if best is None else results[best[0]]["runs"][best[1]]
    doc["summary"] = {
        "file": OPTIMISE_JSON, "n_runs": doc["n_runs"], "n_evals": doc["n_evals"],
        "n_computed": doc["n_computed"], "cache_hits": doc["cache_hits"],
        "seconds": doc["seconds"], "best": doc["best"],
        "flexure": None if best_run is None else best_run["flexure"]["status"],
        "flexure_computed": counts["computed"], "flexure_from_store": counts["from_store"]}
    return doc

