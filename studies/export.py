"""Tables, figures and the report of a study, rebuilt from its store alone.

:func:`export` reads ``DIR/store.sqlite`` (the plan of the last study run in
``DIR`` and its evaluations; nothing is recomputed, so ``flexkin report DIR``
can rebuild everything) and writes into ``DIR``:

* ``results.csv``, ``results.parquet``, ``results.md``, ``results.tex`` -- one
  row per design x actuation choice x path: ``design`` (the design's position
  in the study), one column per factor, ``actuation``, ``path``, one column per
  metric, ``status`` (``"done"``, or ``"failed"`` for a design whose
  evaluation failed: one row with empty metrics);
* ``ranking.csv``, ``ranking.md``, ``ranking.tex`` -- the ranking of the
  actuation choices of each design on each path (rank 1 = best, by the
  criterion of :func:`flexkin.design.metrics.evaluate`);
* ``failures.csv`` -- key, factors and error of each failed evaluation (written
  only when there is one);
* ``history_RUN.csv`` -- the optimisation history of each optimisation run;
* figures (PNG, matplotlib's Agg backend): ``fig_METRIC_vs_FACTOR.png``, each
  metric (with float values that vary: not the counts and flags) against each
  numeric factor, one curve per actuation choice (and path);
  ``fig_volumes_vs_FACTOR.png`` for a study with workspace metrics (the volumes
  over the factor; the factor's intervals where the lower part exists shaded,
  their ends known to the sampling of the factor: the samples are not refined);
  ``fig_history_RUN.png`` (objective per evaluation and the best feasible so far);
* ``report.md`` -- the run summary, the tables and the figures, ready to paste.

Earlier ``fig_*.png`` and ``history_*.csv`` files in ``DIR`` are replaced (a
figure that no longer applies is removed). Tables are sorted by design position, then by the order of the rows in each
result, so the same store always gives byte-identical tables whatever backend
computed it.
"""

from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path as FsPath

from ..errors import InputError

__all__ = ["StudyTables", "export", "load_tables", "markdown"]

_KEY_COLUMNS = ("actuation", "path")


class StudyTables:
    """The tables of a study store (see :func:`load_tables`).

    Attributes
    ----------
    results : pandas.DataFrame
        One row per design x actuation choice x path (module notes).
    ranking : pandas.DataFrame
        ``design``, the factors, then the ranking rows of each result.
    failures : pandas.DataFrame
        ``design, key``, the factors, ``error`` (first line) per failed design.
    factors : list of str
    metrics : list of str
        Metric columns of ``results``, in order of first appearance.
    run : dict or None
        The last run recorded in the store (study name, source, summary, ...).
    histories : dict
        Optimisation run name -> list of history entries (``Store.history``).
    runs : list of dict
        The runs of this study recorded in the store (``Store.runs``), oldest first.
    optimise : dict or None
        The objective of the study's optimisation (``metric``, ``sense``,
        ``constraints``, ...), as the optimisation recorded it in the store.
    missing : int
        Designs of the plan without a stored evaluation (an interrupted run).
    """

    def __init__(self, results, ranking, failures, factors, metrics, run, histories,
                 missing):
        self.results = results
        self.ranking = ranking
        self.failures = failures
        self.factors = factors
        self.metrics = metrics
        self.run = run
        self.histories = histories
        self.missing = missing
        self.optimise = None
        self.runs = [run] if run else []


def _coerce(df, columns):
    """One dtype per column (floats, booleans or strings), so that CSV and Parquet agree."""
    import pandas as pd

    for c in columns:
        vals = [v for v in df[c].tolist() if v is not None and not (isinstance(v, float)
                                                                    and math.isnan(v))]
        if not vals:
            df[c] = pd.array([None] * len(df), dtype="Float64") if len(df) else df[c]
        elif all(isinstance(v, bool) for v in vals):
            df[c] = pd.array([None if v is None or (isinstance(v, float) and math.isnan(v))
                              else bool(v) for v in df[c]], dtype="boolean")
        elif all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            df[c] = pd.array([None if v is None or (isinstance(v, float) and math.isnan(v))
                              else int(v) for v in df[c]], dtype="Int64")
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            df[c] = pd.to_numeric(df[c].astype(object).where(df[c].notna(), None),
                                  errors="raise").astype("float64")
        else:
            df[c] = [None if v is None or (isinstance(v, float) and math.isnan(v))
                     else (json.dumps(v) if isinstance(v, (list, dict)) else str(v))
                     for v in df[c]]
    return df


def _result_dict(text: str) -> dict:
    d = json.loads(text)
    if not isinstance(d, dict) or "rows" not in d:
        raise InputError("a stored result has no 'rows': the store was not written by "
                         "flexkin study")
    return d


def load_tables(out) -> StudyTables:
    """The tables of the study store in ``out`` (a directory or its ``store.sqlite``).

    Raises
    ------
    InputError
        If there is no store, or it holds no study plan.
    """
    import pandas as pd

    from .store import Store

    with Store(out, create=False) as store:
        plan = store.plan()
        if not plan:
            raise InputError(f"the study store {str(store.path)!r} holds no study plan "
                             f"(no 'flexkin study' run has started in it)")
        runs = store.runs()
        run = runs[-1] if runs else None
        runs = [r for r in runs if r["study"] == (run or {}).get("study")]
        evaluations = {k: store.get(k) for k in dict.fromkeys(p["key"] for p in plan)}
        histories = {r: store.history(r) for r in store.history_runs()}
        try:
            optimise = json.loads(store.meta.get("optimise") or "null")
        except ValueError:
            optimise = None
    factors: list[str] = []
    for p in plan:
        for f in p["factors"]:
            if f not in factors:
                factors.append(f)
    metrics: list[str] = []
    rows, ranks, fails = [], [], []
    requested: list[str] = []
    missing = 0
    for p in plan:
        base = {"design": p["position"], **{f: p["factors"].get(f) for f in factors}}
        ev = evaluations.get(p["key"])
        if ev is None:
            missing += 1
            continue
        if ev["status"] != "done":
            err = (ev["error"] or "").splitlines()
            rows.append({**base, "actuation": None, "path": None, "status": "failed"})
            fails.append({**base, "key": p["key"], "error": err[0] if err else ""})
            continue
        res = _result_dict(ev["result"])
        try:
            for m in json.loads(ev["design"]).get("metrics") or ():
                if m not in requested:
                    requested.append(m)
        except (ValueError, AttributeError, TypeError):
            pass
        for r in res["rows"]:
            for m in r:
                if m not in _KEY_COLUMNS and m not in metrics and m not in base:
                    metrics.append(m)
            rows.append({**base, **r, "status": "done"})
        for r in res.get("ranking") or []:
            ranks.append({**base, **r})
    metrics = _order_metrics(metrics, requested)
    cols = ["design", *factors, *_KEY_COLUMNS, *metrics, "status"]
    results = pd.DataFrame(rows, columns=cols)
    results = _coerce(results, [*factors, *metrics])
    rank_cols = ["design", *factors]
    seen = [c for r in ranks for c in r]
    for c in ("path", "actuation", "rank", *seen):
        if c in seen and c not in rank_cols:
            rank_cols.append(c)
    ranking = pd.DataFrame(ranks, columns=rank_cols)
    ranking = _coerce(ranking, [c for c in rank_cols if c not in ("design", "path",
                                                                  "actuation")])
    failures = pd.DataFrame(fails, columns=["design", *factors, "key", "error"])
    t = StudyTables(results, ranking, failures, factors, metrics, run, histories, missing)
    t.optimise = optimise if isinstance(optimise, dict) else None
    t.runs = runs
    return t


def _order_metrics(found, requested):
    """Metric columns in the order the designs asked for them, then in the order of
    :data:`~flexkin.design.evaluation.METRICS`, then as found (results store their
    rows with sorted keys)."""
    known = list(_metric_info())
    rank = {m: (0, i) for i, m in enumerate(requested)}
    for i, m in enumerate(known):
        rank.setdefault(m, (1, i))
    return sorted(found, key=lambda m: rank.get(m, (2, found.index(m))))


# --- text tables -----------------------------------------------------------------------
def _cell(v, digits: int) -> str:
    if v is None:
        return ""
    try:
        import pandas as pd
        if pd.isna(v):
            return ""
    except (TypeError, ValueError):
        pass
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v).replace("|", "\\|").replace("\n", " ")


def markdown(df, digits: int = 6) -> str:
    """A GitHub Markdown table of ``df`` (floats to ``digits`` significant digits,
    missing values empty)."""
    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(_cell(v, digits) for v in row) + " |")
    return "\n".join(lines) + "\n"


def latex(df, digits: int = 6) -> str:
    """A LaTeX ``tabular`` of ``df`` (booktabs rules; pandas' ``to_latex``)."""
    fmt = {c: (lambda v, d=digits: "" if v is None or v != v else f"{v:.{d}g}")
           for c in df.columns if df[c].dtype.kind == "f"}
    return df.to_latex(index=False, escape=True, formatters=fmt, na_rep="")


def _write_table(df, stem: FsPath, files: list, digits: int = 6) -> None:
    df.to_csv(stem.with_suffix(".csv"), index=False)
    stem.with_suffix(".md").write_text(markdown(df, digits), encoding="utf-8")
    stem.with_suffix(".tex").write_text(latex(df, digits), encoding="utf-8")
    files += [stem.with_suffix(s) for s in (".csv", ".md", ".tex")]


# --- figures ---------------------------------------------------------------------------
def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", str(name)).strip("_") or "x"


def _metric_info():
    try:
        from ..design.evaluation import METRICS
        return METRICS
    except ImportError:
        return {}


def _numeric(df, c) -> bool:
    """A factor or metric worth a figure: numeric, not all missing."""
    return c in df and df[c].dtype.kind in "fiu" and df[c].notna().any()


def _plotted(df, c) -> bool:
    """A metric worth a figure: floats (not counts or flags) that vary."""
    if not (c in df and df[c].dtype.kind == "f"):
        return False
    v = df[c].dropna()
    return len(v) > 0 and v.nunique() > 1


_MARGINS = {"left": 0.11, "bottom": 0.12, "top": 0.92}
"""The study figures' fixed margins (figure fractions; the right one depends on the legend)."""


def _figures(t: StudyTables, out: FsPath) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    info = _metric_info()
    done = t.results[t.results["status"] == "done"]
    factors = [f for f in t.factors if _numeric(done, f)]
    metrics = [m for m in t.metrics if _plotted(done, m)]
    paths = [p for p in dict.fromkeys(done["path"].tolist()) if p is not None]
    choices = [a for a in dict.fromkeys(done["actuation"].tolist()) if a is not None]
    styles = ["-", "--", ":", "-."]
    cmap = plt.get_cmap("tab10")
    angles = set(((t.run or {}).get("summary") or {}).get("angle_factors") or ())
    for f in factors:
        single = len(t.factors) == 1
        xscale = 180.0 / math.pi if f in angles else 1.0
        xlabel = f"{f} (deg)" if f in angles else f
        for m in metrics:
            per_design = m in info and not getattr(info[m], "per_row", True)
            fig, ax = plt.subplots(figsize=(7.0, 4.4))
            groups = [(None, None)] if per_design else [(a, p) for p in paths for a in choices]
            for a, p in groups:
                sel = done if a is None else done[(done["actuation"] == a) & (done["path"] == p)]
                if per_design:
                    sel = sel.drop_duplicates(subset=["design"])
                sel = sel[sel[m].notna()].sort_values(f, kind="stable")
                if sel.empty:
                    continue
                label = None if a is None else (a if len(paths) == 1 else f"{a}, {p}")
                kw = {"marker": "o", "ms": 3.5}
                if a is not None:
                    kw["color"] = cmap(choices.index(a) % 10)
                    kw["ls"] = styles[paths.index(p) % len(styles)] if single else "none"
                elif not single:
                    kw["ls"] = "none"
                ax.plot(xscale * sel[f].to_numpy(float), sel[m].to_numpy(float), label=label,
                        **kw)
            unit = getattr(info.get(m), "unit", "") if m in info else ""
            ax.set_xlabel(xlabel)
            ax.set_ylabel(f"{m} ({unit})" if unit else m)
            ax.set_title(f"{m} against {f}" + ("" if per_design else
                                                 " per actuation choice"), fontsize=10)
            ax.grid(True, lw=0.4, alpha=0.5)
            legend = bool(ax.get_legend_handles_labels()[0])
            if legend:
                ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5),
                          frameon=False)
            # fixed margins, the legend in the right one: one drawing per figure (a
            # "tight" bounding box draws every figure twice)
            fig.subplots_adjust(**_MARGINS, right=0.74 if legend else 0.97)
            file = out / f"fig_{_slug(m)}_vs_{_slug(f)}.png"
            fig.savefig(file, dpi=110)
            plt.close(fig)
            files.append(file)
    files += _volume_figures(t, done, factors, angles, out, plt)
    for run, hist in t.histories.items():
        if hist:
            files.append(_history_figure(run, hist, out, plt, t.optimise))
    return files


def _volume_figures(t, done, factors, angles, out, plt) -> list:
    """The workspace volumes (metrics named ``*volume*``) against each factor, the
    part named ``*lower*`` shaded where it is non-zero."""
    vols = [m for m in t.metrics if "volume" in m and "error" not in m and "share" not in m
            and _numeric(done, m)]
    if not vols:
        return []
    files = []
    for f in factors:
        d = done.drop_duplicates(subset=["design"]).sort_values(f, kind="stable")
        x = d[f].to_numpy(float) * (180.0 / math.pi if f in angles else 1.0)
        fig, ax = plt.subplots(figsize=(7.0, 4.4))
        for m in vols:
            y = d[m].to_numpy(float)
            line, = ax.plot(x, y, marker="o", ms=3.5, label=m)
            if "lower" in m:
                have = (y > 0) & ~(y != y)
                first = True
                for lo, hi in _runs(x, have):   # the factor intervals where the part exists
                    ax.axvspan(lo, hi, color=line.get_color(), alpha=0.15, lw=0,
                               label=f"{m} > 0 (ends to the sampling)" if first else None)
                    first = False
        ax.set_xlabel(f"{f} (deg)" if f in angles else f)
        ax.set_ylabel("volume")
        ax.set_title(f"workspace volumes against {f}", fontsize=10)
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.legend(fontsize=8, frameon=False)
        fig.subplots_adjust(**_MARGINS, right=0.97)
        file = out / f"fig_volumes_vs_{_slug(f)}.png"
        fig.savefig(file, dpi=110)
        plt.close(fig)
        files.append(file)
    return files


def _runs(x, mask):
    """``[(x_first, x_last), ...]`` of the runs of consecutive True samples."""
    out, start = [], None
    for i, ok in enumerate(mask):
        if ok and start is None:
            start = i
        if start is not None and (not ok or i == len(mask) - 1):
            end = i if ok else i - 1
            out.append((float(x[start]), float(x[end])))
            start = None
    return out


def _objective_name(values: dict) -> str | None:
    for k in ("objective", "f", "value"):
        if k in values:
            return k
    for k, v in values.items():
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return k
    return None


def _history_figure(run, hist, out, plt, optimise=None) -> FsPath:
    name = (optimise or {}).get("metric") or _objective_name(hist[0]["values"])
    idx = [h["index"] for h in hist]
    y = [float(h["values"].get(name, math.nan)) if name else math.nan for h in hist]
    feas = [h["feasible"] for h in hist]
    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    ax.plot([i for i, ok in zip(idx, feas) if ok], [v for v, ok in zip(y, feas) if ok], "o",
            ms=3.5, color="tab:blue", label="feasible")
    ax.plot([i for i, ok in zip(idx, feas) if not ok],
            [v for v, ok in zip(y, feas) if not ok], "x", ms=4, color="tab:red",
            label="infeasible")
    sense = (optimise or {}).get("sense") or hist[0]["values"].get("sense") or "max"
    best, run_best = [], None
    for v, ok in zip(y, feas):
        if ok and v == v and (run_best is None or (v > run_best if sense != "min"
                                                   else v < run_best)):
            run_best = v
        best.append(math.nan if run_best is None else run_best)
    ax.step(idx, best, where="post", color="black", lw=1.2, label="best feasible so far")
    ax.set_xlabel("evaluation")
    ax.set_ylabel(name or "objective")
    ax.set_title(f"optimisation history: {run}", fontsize=10)
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.legend(fontsize=8, frameon=False)
    fig.subplots_adjust(**_MARGINS, right=0.97)
    file = out / f"fig_history_{_slug(run)}.png"
    fig.savefig(file, dpi=110)
    plt.close(fig)
    return file


# --- the report ------------------------------------------------------------------------
_MAX_REPORT_ROWS = 60


def _best(hist, metric, sense):
    """The best feasible entry of a history on ``metric`` (None if none is feasible)."""
    best = None
    for h in hist:
        v = h["values"].get(metric) if metric else None
        if not h["feasible"] or not isinstance(v, (int, float)) or v != v:
            continue
        if best is None or (v > best[0] if sense != "min" else v < best[0]):
            best = (float(v), h)
    return best


def _optimisation_frame(t):
    """One row per optimisation run: evaluations, feasible ones, best point and value."""
    import pandas as pd

    metric = (t.optimise or {}).get("metric") or None
    sense = (t.optimise or {}).get("sense") or "max"
    rows = []
    for run, hist in t.histories.items():
        if metric is None and hist:
            metric = _objective_name(hist[0]["values"])
        b = _best(hist, metric, sense)
        rows.append({"run": run, "evaluations": len(hist),
                     "feasible": sum(1 for h in hist if h["feasible"]),
                     **({f"x.{k}": v for k, v in b[1]["x"].items()} if b else {}),
                     f"best {metric}": b[0] if b else None,
                     "index": b[1]["index"] if b else None})
    return pd.DataFrame(rows)


def _history_frame(hist):
    import pandas as pd

    rows = [{"index": h["index"], **{f"x.{k}": v for k, v in h["x"].items()},
             **{k: v for k, v in h["values"].items()}, "feasible": h["feasible"],
             "key": h["key"]} for h in hist]
    return pd.DataFrame(rows)


def export(out, *, figures: bool = True, timings: dict | None = None) -> list[FsPath]:
    """Write the tables, figures and ``report.md`` of the study in ``out`` from its store.

    Parameters
    ----------
    out : str or os.PathLike
        The study directory (holding ``store.sqlite``).
    figures : bool, default True
        Write the PNG figures (and reference them in the report).
    timings : dict, optional
        Gets the wall seconds of ``tables`` (reading the store, writing the tables),
        ``figures`` and ``report`` added to it.

    Returns
    -------
    list of pathlib.Path
        The files written.

    Raises
    ------
    InputError
        No store or no plan in ``out``.
    """
    out = FsPath(out)
    if out.suffix == ".sqlite":
        out = out.parent
    clock = {} if timings is None else timings
    t0 = time.perf_counter()

    def lap(name):
        nonlocal t0
        t1 = time.perf_counter()
        clock[name] = clock.get(name, 0.0) + t1 - t0
        t0 = t1

    t = load_tables(out)
    files: list[FsPath] = []
    t.results.to_csv(out / "results.csv", index=False)
    t.results.to_parquet(out / "results.parquet", index=False, engine="pyarrow")
    files += [out / "results.csv", out / "results.parquet"]
    (out / "results.md").write_text(markdown(t.results), encoding="utf-8")
    (out / "results.tex").write_text(latex(t.results), encoding="utf-8")
    files += [out / "results.md", out / "results.tex"]
    _write_table(t.ranking, out / "ranking", files)
    fail_file = out / "failures.csv"
    if len(t.failures):
        t.failures.to_csv(fail_file, index=False)
        files.append(fail_file)
    elif fail_file.exists():
        fail_file.unlink()
    hist_files = {}
    for run, hist in t.histories.items():
        f = out / f"history_{_slug(run)}.csv"
        _history_frame(hist).to_csv(f, index=False)
        files.append(f)
        hist_files[run] = f
    for stale in [*out.glob("fig_*.png"), *out.glob("history_*.csv")]:
        if stale not in files:      # figures of an earlier export that no longer apply
            stale.unlink()
    lap("tables")
    figs = _figures(t, out) if figures else []
    files += figs
    lap("figures")
    report = out / "report.md"
    report.write_text(_report(t, figs, hist_files), encoding="utf-8")
    files.append(report)
    lap("report")
    return files


def _runs_frame(all_runs):
    """One row per run of the store: start, backend, counts, time, status."""
    import pandas as pd

    rows = []
    for r in all_runs:
        s = r.get("summary") or {}
        rows.append({"run": r["id"], "started": r["started"], "backend": r["backend"],
                     "computed": s.get("computed"), "from store": s.get("from_store"),
                     "failed": s.get("failed"), "seconds": s.get("seconds"),
                     "status": r["status"]})
    return pd.DataFrame(rows, columns=["run", "started", "backend", "computed",
                                       "from store", "failed", "seconds", "status"])


def _report(t: StudyTables, figs, hist_files) -> str:
    runs = _runs_frame(t.runs)
    run = t.run or {}
    s = run.get("summary") or {}
    name = run.get("study", "study")
    lines = [f"# Study `{name}`", ""]
    angles = [f for f in t.factors if f in set(s.get("angle_factors") or ())]
    if s:
        lines += [
            f"flexkin {s.get('flexkin_version', '?')}, backend `{s.get('backend', '?')}`"
            + (f" ({s['n_workers']} workers)" if s.get("n_workers") and
               s.get("backend") != "serial" else "")
            + f", {s.get('seconds', 0.0):.1f} s; run status: {s.get('status', '?')}.", "",
            "| rows | computed | from store | failed |", "|---|---|---|---|",
            f"| {s.get('rows', '')} | {s.get('computed', '')} | {s.get('from_store', '')} | "
            f"{s.get('failed', '')} |", ""]
    if t.missing:
        lines += [f"**{t.missing} design(s) of the study have no stored evaluation** (the "
                  f"last run did not finish: run `flexkin study` again to complete it).", ""]
    lines += [f"Factors: {', '.join(f'`{f}`' for f in t.factors) or 'none'}; "
              f"metrics: {', '.join(f'`{m}`' for m in t.metrics) or 'none'}. "
              + (f"Angles ({', '.join(f'`{a}`' for a in angles)}) are in radians in the "
                 f"tables, in degrees in the figures. " if angles else "")
              + f"Units of the metrics: `flexkin.design.evaluation.METRICS`. "
              f"Full tables: `results.csv` (also `.parquet`, `.md`, `.tex`) and "
              f"`ranking.csv` (`.md`, `.tex`).", ""]
    if len(t.ranking) and "rank" in t.ranking:
        best = t.ranking[t.ranking["rank"] == 1]
        lines += ["## Best actuation choice per design and path", "", markdown(best), ""]
    if len(t.results) <= _MAX_REPORT_ROWS:
        lines += ["## Results", "", markdown(t.results), ""]
    else:
        lines += ["## Results", "", f"{len(t.results)} rows: see `results.md`.", ""]
    if len(t.failures):
        lines += ["## Failed evaluations", "", markdown(t.failures), ""]
    ref = s.get("refine")
    if ref and ref.get("transitions") is not None:
        import pandas as pd

        lines += ["## Transitions", "",
                  f"Where `{ref['metric']} {ref['op']} {ref['value']:g}` changes along "
                  f"`{ref['factor']}`, bisected to a bracket of {ref['tol']:g} "
                  f"(`refine.json`; {ref.get('computed', 0)} bisection designs computed, "
                  f"{ref.get('from_store', 0)} from the store):", ""]
        rows = [{**tr["factors"], "lo": tr["bracket"][0], "hi": tr["bracket"][1],
                 "holds at lo": tr["predicate"]["lo"], "holds at hi": tr["predicate"]["hi"],
                 "bisections": tr["bisections"], "converged": tr["converged"],
                 "reason": tr.get("reason") or ""} for tr in ref["transitions"]]
        lines += ([markdown(pd.DataFrame(rows)), ""] if rows else
                  ["No change of the predicate between the study's values.", ""])
    if hist_files:
        o = t.optimise or {}
        lines += ["## Optimisation", ""]
        if o:
            cons = "; ".join(f"{m} {op} {v:g}" for m, op, v in o.get("constraints") or [])
            lines += [f"{o.get('algorithm', '')}: {o.get('sense', 'max')}imise "
                      f"`{o.get('metric')}` over {', '.join(o.get('variables') or [])}"
                      + (f" subject to {cons}" if cons else "") + ".", ""]
        lines += ["The best feasible evaluated point of each run (histories: "
                  + ", ".join(f"`{f.name}`" for f in hist_files.values()) + "):", "",
                  markdown(_optimisation_frame(t)), ""]
    if len(runs) > 1:
        lines += ["## Runs recorded in the store", "", markdown(runs), ""]
    if figs:
        lines += ["## Figures", ""]
        for f in figs:
            lines += [f"![{f.stem}]({f.name})", ""]
    return "\n".join(lines)
