"""``flexkin study`` and ``flexkin report``: run a study, rebuild its report.

``flexkin study [FILE] --out DIR`` loads a study (a TOML file, or the name of a
bundled study; none: the bundled default), evaluates every design of it --
by default on a local Dask cluster when the study is large enough to repay
starting one and in this process otherwise
(:func:`~flexkin.studies.runner.choose_backend`), ``--workers N`` on a local
cluster whatever the size, ``--scheduler ADDRESS`` on a running one,
``--serial`` in this process -- into ``DIR/store.sqlite`` and writes
``DIR/run.json``, the tables (``results.csv``, ``.parquet``, ``.md``, ``.tex``;
``ranking.*``), the figures and ``DIR/report.md``. Run again on the same
``DIR``, it computes only what the store does not hold yet (a killed study
resumes where it stopped).

A study with an ``[optimise]`` block then runs it
(:func:`flexkin.design.optimise.optimise_study`: one NLopt run per combination
of the other factors and actuation choice, on the same store, so that the
optimiser reuses the stored evaluations and a resumed optimisation replays
them) and writes ``DIR/optimise.json``; the histories are in the store and in
the report.

``flexkin report DIR`` rebuilds the tables, figures and report from
``DIR/store.sqlite`` without computing anything.

Exit codes: 0 success (failed evaluations are reported on stderr and in
``failures.csv``; they do not change the exit code unless ``--on-error
abort``), 1 the computation failed, 2 bad input, 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path as FsPath

_main = sys.modules.get("__main__")
if getattr(getattr(_main, "__spec__", None), "name", None) == "flexkin.studies.cli":
    _cli = _main
else:
    from . import cli as _cli

__all__ = ["add_study_parsers", "cmd_report", "cmd_study", "resolve_study_source"]

STUDY_EPILOG = """\
FILE: a study TOML file, or the name of a bundled study
({bundled});
omitted: the bundled '{default}'.

backends: by default a local Dask cluster of one worker process per core when
the study is large enough to repay starting it -- at least {auto_min} designs to
compute, or {auto_ws} that ask for workspace metrics -- and this process
otherwise (run.json: backend, backend_reason); --workers N: a local cluster of N
processes whatever the size; --scheduler tcp://HOST:PORT for a running Dask
scheduler (its workers need the same flexkin); --serial: one evaluation after
the other in this process.
--chunk-size N: designs per Dask task (default automatic; run.json records
chunk_size and the task sizes, chunks).

resuming: every evaluation is stored in DIR/store.sqlite as it finishes; run the
same command again after a crash or a kill and only the missing rows are computed
(run.json: computed, from_store). A store written by another flexkin version is
refused.

examples:
  flexkin study --out out/study                 # the bundled default study
  flexkin study alpha_sweep --out out/alpha --workers 2
  flexkin study my_study.toml --serial --out out/mine
  flexkin report out/study                      # tables and figures again, from the store

exit codes: 0 success, 1 the computation failed, 2 bad input, 130 interrupted.
"""


# the name of studies.spec.DEFAULT_STUDY, for the help text only (a test checks it)
HELP_DEFAULT_STUDY = "quickstart"
# runner.AUTO_MIN_DESIGNS and AUTO_MIN_WORKSPACE_DESIGNS, for the help text only (--help
# imports no more than it needs; a test checks they agree)
HELP_AUTO_MIN = (8, 2)


def _default_workers() -> int:
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    return max(1, min(int(n), 64))


def add_study_parsers(sub) -> None:
    """Register ``study`` and ``report`` on the subparsers ``sub`` of
    :func:`studies.cli.build_parser`."""
    # not from studies.spec: that imports the evaluator (numba), and --help stays fast
    bundled = ", ".join(sorted(p.stem for p in FsPath(__file__).resolve().parent.glob(
        "*.toml"))) or "none"
    default = HELP_DEFAULT_STUDY
    s = sub.add_parser(
        "study", help="run a design-of-experiment study (TOML) into a resumable store",
        description="Run the study FILE: evaluate every design, store each evaluation in\n"
                    "DIR/store.sqlite as it finishes, and write DIR/run.json, the tables\n"
                    "(results.csv/.parquet/.md/.tex, ranking.*), the figures and\n"
                    "DIR/report.md.",
        epilog=STUDY_EPILOG.format(bundled=bundled, default=default,
                                   auto_min=HELP_AUTO_MIN[0], auto_ws=HELP_AUTO_MIN[1]),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("file", metavar="FILE", nargs="?", default=None,
                   help=f"study TOML file or bundled study name (default: {default})")
    s.add_argument("--out", metavar="DIR", default=None,
                   help="study directory, created if needed and checked to be writable "
                        "before computing (default: out/NAME, NAME the study's name)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="address of a running Dask scheduler, e.g. tcp://127.0.0.1:8786 "
                        "(default: start a local cluster)")
    g.add_argument("--serial", action="store_true",
                   help="evaluate in this process, one design after the other (default: off)")
    s.add_argument("--workers", metavar="N", default=None,
                   help=f"run on a local cluster of N worker processes, an integer in "
                        f"[1, 64] (default: one per core, here {_default_workers()}, and "
                        f"only for a study large enough, see 'backends' below)")
    s.add_argument("--chunk-size", metavar="N", default=None, dest="chunk_size",
                   help="designs per Dask task, an integer in [1, 1000]; each design is "
                        "stored as soon as it is finished, whatever the chunk (default: "
                        "automatic, large chunks first and single designs at the end; not "
                        "with --serial)")
    s.add_argument("--on-error", choices=("continue", "abort"), default="continue",
                   dest="on_error",
                   help="after a failed evaluation (stored as failed with its error): go on "
                        "with the others, or stop (exit 1) (default: %(default)s)")
    s.add_argument("--retry-failed", action="store_true", dest="retry_failed",
                   help="recompute the evaluations stored as failed (default: take them "
                        "from the store)")
    s.add_argument("--png", action=argparse.BooleanOptionalAction, default=True,
                   help="write the figures (default: on; --no-png: off)")
    s.add_argument("-q", "--quiet", action="store_true",
                   help="no progress bar (it is also off when stderr is not a terminal)")
    s.set_defaults(func=cmd_study)

    r = sub.add_parser(
        "report", help="rebuild a study's tables, figures and report from its store",
        description="Rebuild DIR/results.*, DIR/ranking.*, the figures and DIR/report.md\n"
                    "from DIR/store.sqlite, without computing anything.",
        epilog="exit codes: 0 success, 1 a file could not be written, 2 bad input (no "
               "study store in DIR).", formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("dir", metavar="DIR", help="a study directory written by 'flexkin study'")
    r.add_argument("--png", action=argparse.BooleanOptionalAction, default=True,
                   help="write the figures (default: on; --no-png: off)")
    r.set_defaults(func=cmd_report)


def resolve_study_source(file) -> FsPath:
    """The TOML file of ``file``: None -> the bundled default, a bundled name -> its file,
    else an existing path (UsageError otherwise)."""
    from .spec import BUNDLED, DEFAULT_STUDY

    if file is None:
        return FsPath(BUNDLED[DEFAULT_STUDY])
    name = str(file)
    if name in BUNDLED:
        return FsPath(BUNDLED[name])
    p = FsPath(name)
    if not p.is_file():
        raise _cli.UsageError(
            f"study FILE {name!r} is neither a file nor a bundled study (bundled: "
            f"{', '.join(BUNDLED)})")
    return p


def _load(file):
    import tomllib

    from .spec import load_study

    path = resolve_study_source(file)
    try:
        return load_study(path)
    except tomllib.TOMLDecodeError as e:
        raise _cli.UsageError(f"study {str(path)!r} is not valid TOML: {e}") from None
    except OSError as e:
        raise _cli.UsageError(f"cannot read the study {str(path)!r}: {e.strerror or e}"
                              ) from None


def _print_files(files, out) -> None:
    shown = [f for f in files if not f.name.startswith("fig_")]
    figs = [f for f in files if f.name.startswith("fig_")]
    for f in shown:
        print(f"wrote    {f}")
    if figs:
        print(f"wrote    {len(figs)} figures {out}/fig_*.png")


def cmd_study(args, argv) -> int:
    from .runner import StudyAborted, run_study

    timings = getattr(args, "timings", None) or _cli.Timings()
    workers = _default_workers() if args.workers is None else \
        _cli.parse_int(args.workers, "--workers", lo=1, hi=64)
    if args.scheduler is not None:
        address = str(args.scheduler).strip()
        if not address or ":" not in address:
            raise _cli.UsageError(f"--scheduler must be a Dask scheduler address such as "
                                  f"tcp://127.0.0.1:8786, got {args.scheduler!r}")
        backend = address
    else:
        backend = "serial" if args.serial else "local" if args.workers is not None else "auto"
    chunk_size = None
    if args.chunk_size is not None:
        if args.serial:
            raise _cli.UsageError("--chunk-size applies to the Dask backends (a local cluster "
                                  "or --scheduler), not to --serial")
        chunk_size = _cli.parse_int(args.chunk_size, "--chunk-size", lo=1, hi=1000)
    with timings.phase("load"):
        study = _load(args.file)
    out_text = args.out if args.out is not None else os.path.join("out", study.name)
    out, created = _cli.prepare_output_dir(out_text)
    args.created_dirs = created
    progress = not args.quiet and hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    try:
        with timings.phase("run"):
            summary = run_study(
                study, out, backend=backend, n_workers=workers, progress=progress,
                on_error=args.on_error, retry_failed=args.retry_failed, export=False,
                chunk_size=chunk_size, before_serial=lambda: _cli.load_kernels(
                    _cli._notifier(args, f"{_cli.PROG} study")))
    except StudyAborted as e:
        raise _cli.ComputationError(f"{e}; the finished evaluations are stored in "
                                    f"{str(out / 'store.sqlite')!r}") from None
    optimised = None
    if getattr(study, "optimise", None) is not None:
        with timings.phase("optimise"):
            optimised = _optimise(study, out, progress=progress, on_error=args.on_error)
    files = _export(out, args.png, timings)
    _record_timings(out, timings)
    print(f"{_cli.PROG} {_cli.version()}: study {study.name}")
    print(f"designs  {summary['designs']} ({summary['rows']} distinct evaluations): computed "
          f"{summary['computed']}, from the store {summary['from_store']}, failed "
          f"{summary['failed']}")
    results = out / "results.csv"
    if results.is_file():
        with open(results, encoding="utf-8") as fh:
            n_rows = sum(1 for _ in fh) - 1
        print(f"results  {n_rows} rows (design x actuation choice x path)")
    print(f"backend  {summary['backend']}"
          + (f", {summary['n_workers']} workers" if summary.get("n_workers") and
             summary["backend"] != "serial" else "")
          + (f" (auto: {summary['backend_reason']})" if summary.get("backend_reason") else ""))
    print(f"time     {summary['seconds']:.2f} s")
    if optimised is not None:
        for line in optimised:
            print(f"optimise {line}")
    print(f"wrote    {out / 'store.sqlite'}")
    print(f"wrote    {out / 'run.json'}")
    if optimised is not None:
        print(f"wrote    {out / 'optimise.json'}")
    _print_files(files, out)
    if summary["failed"]:
        print(f"{_cli.PROG} study: warning: {summary['failed']} evaluation(s) failed (see "
              f"{str(out / 'failures.csv')!r}; --retry-failed reruns them)", file=sys.stderr)
    return 0


def _optimise(study, out, *, progress: bool = True, on_error: str = "continue") -> list[str]:
    """Run the study's ``[optimise]`` block on the study's store and size the flexures of
    its optima (:func:`studies.optimise_run.run_optimise`: the evaluations are shared with
    the design of experiment, and a resumed optimisation replays them); it writes
    ``DIR/optimise.json``, ``DIR/optimise_history.png`` and, with a ``[flexure]`` table,
    ``DIR/flexure.png``. Return one line per combination of the other factors and
    actuation choice."""
    import json

    from .optimise_run import run_optimise
    from .store import Store

    spec = study.optimise
    objective = {"metric": spec.objective.metric, "sense": spec.objective.sense,
                 "constraints": [[c.metric, c.op, c.value] for c in spec.constraints],
                 "algorithm": spec.algorithm, "variables": list(spec.variables)}
    with Store(out) as store:
        store.set_meta("optimise", json.dumps(objective, sort_keys=True))
        doc = run_optimise(study, store, out, progress=progress, on_error=on_error)
    lines = []
    for c in doc["combinations"]:
        where = ", ".join(f"{k}={v:.6g}" for k, v in c["factors"].items())
        for r in c["runs"]:
            value = r["objective"]["value"]
            x = ", ".join(f"{k} = {v:.8g}" for k, v in (r["x"] or {}).items())
            flex = r.get("flexure", {})
            flex_text = (f"; flexures: peak effort {flex['peak_effort']:.6g}"
                         if flex.get("status") == "done" and "peak_effort" in flex else
                         f"; flexures: {flex.get('status')}" if flex.get("status") not in
                         (None, "skipped") else "")
            lines.append(f"{'[' + where + '] ' if where else ''}{_choice_label(r['choice'])}: "
                         f"rank {r['rank']}, {r['algorithm']} {r['status']}: "
                         f"{spec.objective.metric} = "
                         f"{'n/a' if value is None else format(value, '.8g')}"
                         f"{' at ' + x if x else ''} ({r['n_evals']} evaluations, "
                         f"{r['cache_hits']} from the store){flex_text}")
    return lines


def _choice_label(choice) -> str:
    if isinstance(choice, str):
        return choice
    try:
        return ",".join(str(j) for j in choice)
    except TypeError:
        return repr(choice)


def _record_timings(out, timings) -> None:
    """Add the command's phases to ``DIR/run.json`` as ``timings_s``: ``load`` (the
    study file and the evaluator's imports), ``run`` (:func:`~studies.runner.run_study`,
    split in run.json's ``phases_s``), ``optimise``, ``tables``, ``figures``, ``report``
    and ``total`` (from the start of the command line's ``main``; the interpreter's
    start and the command line's own imports come before it)."""
    import json

    from .runner import RUN_JSON, _write_json

    file = out / RUN_JSON
    try:
        doc = json.loads(file.read_text(encoding="utf-8"))
        doc["timings_s"] = timings.as_dict()
        _write_json(file, doc)
    except (OSError, ValueError) as e:
        raise _cli.ComputationError(f"cannot update {str(file)!r}: {e}") from None


def _export(out, figures: bool, timings=None):
    from .export import export

    try:
        return export(out, figures=figures,
                      timings=None if timings is None else timings.phases)
    except OSError as e:
        raise _cli.ComputationError(f"cannot write the report into {str(out)!r}: "
                                    f"{e.strerror or e}") from None


def cmd_report(args, argv) -> int:
    from .store import STORE_NAME

    out = FsPath(args.dir)
    if not out.is_dir():
        raise _cli.UsageError(f"DIR {args.dir!r} is not a directory")
    if not (out / STORE_NAME).is_file():
        raise _cli.UsageError(f"DIR {args.dir!r} holds no {STORE_NAME} (a study directory is "
                              f"written by 'flexkin study')")
    files = _export(out, args.png)
    print(f"{_cli.PROG} {_cli.version()}: report of {out} rebuilt from the store")
    _print_files(files, out)
    return 0


if __name__ == "__main__":  # pragma: no cover
    from .cli import main
    sys.exit(main(["study", *sys.argv[1:]]))
