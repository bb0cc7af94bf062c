"""Benchmark: the wall time of the ``flexkin`` command line, warm and cold.

The *main job* is the paper's Fig. 3 diagram::

    flexkin diagram three-us --param alpha=90deg --path vertical --rho 0 --phi 0 \\
        --lam=-20:20 --out DIR

Each run is a fresh Python process (``python -m flexkin.studies.cli ...``), as a
user runs it. Two modes:

* warm (default): numba's on-disk cache is filled by one discarded run, then
  the main job runs ``--repeats`` times. The table splits each run's wall time
  (measured here, around the subprocess) with the timings the command records
  in ``diagram.json`` (``meta["timings_s"]``): interpreter start and imports,
  kernel load, exploration, writing the files, figures; and gives the ratio
  wall time / exploration time (the target is at most 2). With ``--baseline
  REF`` the tree of REF runs interleaved and its median wall time is compared.
* ``--cold``: every run gets a fresh, empty ``NUMBA_CACHE_DIR``, so the
  numerical kernels are compiled from scratch (``--no-png``: figures are not
  part of the compile cost); the compile time is the cold wall time minus the
  warm one (the same job again on the now filled cache). A second table
  compiles every kernel of ``continuation/_kernels.py`` in a fresh process and
  cache and gives the time of each first call. With ``--baseline REF`` the same job also runs on
  the tree of the git commit REF (extracted with ``git archive`` into a
  temporary directory that is put first on ``sys.path``; the same for the warm
  mode), runs alternating, and the table gives the ratio of the medians (this
  tree / REF); ``--cold`` takes several ``--baseline`` options, all trees
  measured in the same run.

* ``--study``: the README's main job of today, the bundled default study::

      flexkin study --out DIR

  warm (numba's cache filled by one discarded run of each variant), every run in a
  fresh process and a fresh ``DIR`` (nothing from the store). Variants, run
  interleaved: ``default`` (this tree's default backend, ``auto``), ``--workers 2``
  (a local cluster of 2 workers whatever the size: the default before ``auto``), and
  with ``--baseline REF`` the tree of REF with its own default. The table splits
  each run's wall time with what the command records in ``run.json``
  (``timings_s``, ``phases_s``; a tree that records less gets ``-``): interpreter
  start and imports, loading the study (the evaluator's imports), kernels, cluster
  start, the evaluations, the store, tables, figures, report, cluster shutdown;
  and gives wall / evaluation, the evaluation being the sum of the evaluations' own
  wall times (``evaluation_seconds``: the *exploration* of issue 6's "the whole warm
  main job, figures included, in at most 2x its exploration time").

Times on a shared machine vary by 2x or more between runs: quote the ratios of
one run. Run from the repository root::

    python bench/bench_cli.py [--baseline REF] [--repeats N]
    python bench/bench_cli.py --cold [--baseline REF ...] [--repeats N]
    python bench/bench_cli.py --study [--baseline REF] [--repeats N]

Nothing here asserts on time.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

MAIN_JOB = ["diagram", "three-us", "--param", "alpha=90deg", "--path", "vertical", "--rho", "0",
            "--phi", "0", "--lam=-20:20"]

# run the command line of the flexkin found first on sys.path (``root`` prepended when given)
RUNNER = ("import sys\n"
          "root = sys.argv[1]\n"
          "if root:\n"
          "    sys.path.insert(0, root)\n"
          "from flexkin.studies.cli import main\n"
          "sys.exit(main(sys.argv[2:]))\n")


def run_job(out: Path, *, root: str = "", cache_dir: str | None = None,
            png: bool = True) -> dict:
    """Run the main job once in a fresh process; its wall time and recorded timings."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    argv = [*MAIN_JOB, "--out", str(out), "--quiet"] + ([] if png else ["--no-png"])
    import resource

    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", RUNNER, root, *argv], env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
    if proc.returncode != 0:
        raise SystemExit(f"the main job failed (exit {proc.returncode}):\n{proc.stderr}")
    meta = json.loads((out / "diagram.json").read_text(encoding="utf-8"))["meta"]
    timings = dict(meta.get("timings_s") or {})
    timings.setdefault("explore", meta.get("time_explore_s"))
    return {"wall": wall, "cpu": cpu, "timings": timings, "stderr": proc.stderr}


# compile every kernel of continuation/_kernels.py once, in the order a run needs them, and
# print the CPU seconds each first call takes (compilation: the cache directory is empty;
# CPU time, as the machine is shared); kernels a tree does not have are skipped
KERNEL_COMPILE = """\
import json, sys, time
root = sys.argv[1]
if root:
    sys.path.insert(0, root)
import numpy as np
from flexkin.continuation import _kernels as K, trace
tp = trace(lambda x, y, z: [x * x + y * y - z, x * y], 3)
a = tp.args()
m, n, nn = 3, 2, tp.n_nodes
T = np.zeros((nn, 21)); G = np.zeros((nn, m)); r = np.zeros(n); J = np.zeros((n, m))
x = np.ones(m); t = np.array([0.0, 0.0, 1.0]); LU = np.zeros((m, m))
piv = np.zeros(m, dtype=np.int64); c = np.zeros((21, m)); z3 = np.zeros(3)
calls = [
    ("eval_values", lambda: K.eval_values(T, *a, m, tp.out, x, r)),
    ("eval_jacobian", lambda: K.eval_jacobian(T, G, *a, m, tp.out, x, r, J)),
    ("eval_series", lambda: K.eval_series(T, *a, m, 20)),
    ("anm_series", lambda: K.anm_series(T, G, *a, tp.out, x, t, 20, c, LU, piv, r, J)),
    ("newton_bordered", lambda: K.newton_bordered(T, G, *a, tp.out, x.copy(), t, 1e-10, 10,
                                                  LU, piv, r, J)),
    ("bordered_logdets", lambda: K.bordered_logdets(T, G, *a, tp.out, c, z3, z3.copy())),
    ("horner", lambda: K.horner(c, z3, 0, np.zeros((3, m)))),
    ("apply_op", lambda: K.apply_op(K.SIN, 0.0, *(np.ones(5) for _ in range(5)))),
    ("residual_bounded_step", lambda: K.residual_bounded_step(
        T, *a, tp.out, c, 0.5, np.array([0.25, 0.5, 0.75, 0.9, 1.0]), 1e-10, 1e-12, 21.0, 0.1,
        0.9, 0.95, 0.5, np.zeros(m), r)),
    ("poly_point_tangent", lambda: K.poly_point_tangent(c + 1.0, 0.5, np.zeros(m), np.zeros(m))),
    ("poly_reach", lambda: K.poly_reach(c, 0.5, np.zeros(m))),
    ("poly_bisect", lambda: K.poly_bisect(np.array([-1.0, 2.0]), 0.0, 1.0, 1e-15, 200)),
    ("poly_far_from_zero", lambda: K.poly_far_from_zero(np.array([1.0, 0.1]), 0.5, 1e-9)),
]
out = {}
for name, f in calls:
    if not hasattr(K, name):
        continue
    t0 = time.process_time()
    f()
    out[name] = time.process_time() - t0
print(json.dumps(out))
"""


def _extract(ref: str, dest: Path) -> str:
    """The tree of git commit ``ref`` as ``dest/flexkin``; returns ``dest`` for sys.path."""
    (dest / "flexkin").mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest / "flexkin")], input=archive, check=True)
    return str(dest)


STUDY_JOB = ["study"]


def run_study_job(out: Path, extra=(), *, root: str = "") -> dict:
    """Run ``flexkin study --out DIR`` once in a fresh process; its wall time and
    ``run.json``."""
    import shutil

    if out.exists():
        shutil.rmtree(out)
    argv = [*STUDY_JOB, *extra, "--out", str(out), "--quiet"]
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", RUNNER, root, *argv], capture_output=True,
                          text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"the study main job failed (exit {proc.returncode}):\n{proc.stderr}")
    run = json.loads((out / "run.json").read_text(encoding="utf-8"))
    return {"wall": wall, "run": run}


STUDY_COLS = ["start+imports", "load", "kernels", "cluster start", "evaluate", "store",
              "tables", "figures", "report", "shutdown", "wall", "evaluations"]


def _study_row(r: dict) -> dict:
    run = r["run"]
    t = run.get("timings_s") or {}
    ph = run.get("phases_s") or {}
    nan = float("nan")
    store = run.get("store_seconds", nan)
    return {
        "start+imports": r["wall"] - t["total"] if "total" in t else nan,
        "load": t.get("load", nan), "kernels": ph.get("kernels", nan),
        "cluster start": run.get("startup_seconds") or 0.0,
        "evaluate": ph.get("evaluate", nan) - store if ph else nan, "store": store,
        "tables": t.get("tables", nan), "figures": t.get("figures", nan),
        "report": t.get("report", nan), "shutdown": run.get("shutdown_seconds") or 0.0,
        "wall": r["wall"], "evaluations": run["evaluation_seconds"],
        "backend": run["backend"]}


def warm_study(repeats: int, baseline: str | None) -> None:
    variants = {"default": ((), ""), "--workers 2": (("--workers", "2"), "")}
    with tempfile.TemporaryDirectory(prefix="bench_cli_study_") as tmp:
        tmp = Path(tmp)
        if baseline:
            variants[f"baseline {baseline}"] = ((), _extract(baseline, tmp / "baseline"))
        for extra, root in variants.values():   # numba's cache (and the OS file cache)
            run_study_job(tmp / "out", extra, root=root)
        rows = {name: [] for name in variants}
        loads = [os.getloadavg()[0]]
        for i in range(repeats):
            names = list(variants)
            names = names[i % len(names):] + names[:i % len(names)]
            for name in names:
                extra, root = variants[name]
                rows[name].append(_study_row(run_study_job(tmp / "out", extra, root=root)))
            loads.append(os.getloadavg()[0])
    print(f"warm study main job: flexkin study --out DIR (the bundled default study), "
          f"{repeats} runs per variant, interleaved; 1-minute load average before and after "
          f"each round: {', '.join(f'{x:.1f}' for x in loads)}")
    print("| variant | backend | " + " | ".join(f"{c} (s)" for c in STUDY_COLS)
          + " | wall / evaluations |")
    print("|---|---|" + "---:|" * (len(STUDY_COLS) + 1))

    def cell(v):
        return "-" if v != v else f"{v:.2f}"

    med = {}
    for name, rs in rows.items():
        m = {c: statistics.median(r[c] for r in rs) for c in STUDY_COLS}
        m["ratio"] = statistics.median(r["wall"] / r["evaluations"] for r in rs)
        med[name] = m
        print(f"| {name} (median) | {rs[0]['backend']} | "
              + " | ".join(cell(m[c]) for c in STUDY_COLS) + f" | {m['ratio']:.2f} |")
    print("start+imports: interpreter start and the command line's imports (wall minus the "
          "command's own total); load: the study file and the evaluator's imports; evaluate: "
          "the evaluation phase's wall time without the store writes; evaluations: the sum "
          "of the evaluations' own wall times (the exploration).")
    ref = "--workers 2"
    for name in med:
        if name != ref:
            print(f"{name}: wall {med[name]['wall']:.2f} s against {med[ref]['wall']:.2f} s "
                  f"with {ref} ({med[ref]['wall'] / med[name]['wall']:.2f}x faster); "
                  f"wall / evaluations {med[name]['ratio']:.2f} against "
                  f"{med[ref]['ratio']:.2f}")


def warm(repeats: int, baseline: str | None) -> None:
    with tempfile.TemporaryDirectory(prefix="bench_cli_") as tmp:
        tmp = Path(tmp)
        out = tmp / "out"
        base_root = _extract(baseline, tmp / "baseline") if baseline else None
        run_job(out)  # fills numba's cache (and the OS file cache)
        if base_root:
            run_job(out, root=base_root)
        rows, base_rows = [], []
        for _ in range(repeats):
            r = run_job(out)
            t = r["timings"]
            main_total = t.get("total")
            startup = r["wall"] - main_total if main_total is not None else float("nan")
            rows.append({
                "start+imports": startup + t.get("import", 0.0),
                "setup": t.get("setup", float("nan")),
                "kernels": t.get("kernels", float("nan")),
                "explore": t["explore"],
                "write": t.get("write", float("nan")),
                "figures": t.get("figures", float("nan")),
                "wall": r["wall"],
            })
            if base_root:
                rb = run_job(out, root=base_root)
                base_rows.append({"wall": rb["wall"], "explore": rb["timings"]["explore"]})
    cols = ["start+imports", "setup", "kernels", "explore", "write", "figures", "wall"]
    print(f"warm main job: flexkin {' '.join(MAIN_JOB)} --out DIR   ({repeats} runs)")
    print("| run | " + " | ".join(f"{c} (s)" for c in cols) + " | wall / explore |")
    print("|---|" + "---:|" * (len(cols) + 1))
    for i, row in enumerate(rows, 1):
        print(f"| {i} | " + " | ".join(f"{row[c]:.2f}" for c in cols)
              + f" | {row['wall'] / row['explore']:.2f} |")
    med = {c: statistics.median(r[c] for r in rows) for c in cols}
    print("| median | " + " | ".join(f"{med[c]:.2f}" for c in cols)
          + f" | {statistics.median(r['wall'] / r['explore'] for r in rows):.2f} |")
    print("start+imports: interpreter start and every import (wall time minus the command's own"
          " total, plus the imports it times); setup: model, path, options, output directory and"
          " start point; kernels: loading the compiled kernels from numba's cache.")
    if base_rows:
        bw = statistics.median(r["wall"] for r in base_rows)
        be = statistics.median(r["explore"] for r in base_rows)
        print()
        print(f"baseline {baseline}, same runs interleaved: median wall {bw:.2f} s, its recorded"
              f" exploration {be:.2f} s (kernel load included); wall this tree / baseline: "
              f"{med['wall'] / bw:.2f}")


def cold(repeats: int, baselines: list[str]) -> None:
    with tempfile.TemporaryDirectory(prefix="bench_cli_cold_") as tmp:
        tmp = Path(tmp)
        trees = {f"baseline {ref}": _extract(ref, tmp / f"baseline_{i}")
                 for i, ref in enumerate(baselines)}
        trees["this tree"] = ""
        walls = {name: [] for name in trees}
        warms = {name: [] for name in trees}
        kernels = {name: [] for name in trees}
        cpus = {name: [] for name in trees}
        for i in range(repeats):
            for name, root in trees.items():
                env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp / f"kcache_{i}_{abs(hash(name))}"))
                proc = subprocess.run([sys.executable, "-c", KERNEL_COMPILE, root], env=env,
                                      capture_output=True, text=True, check=True)
                kernels[name].append(json.loads(proc.stdout.strip().splitlines()[-1]))
                cache = tmp / f"cache_{len(walls[name])}_{abs(hash(name))}"
                out = tmp / "out"
                rc = run_job(out, root=root, cache_dir=str(cache), png=False)
                rw = run_job(out, root=root, cache_dir=str(cache), png=False)
                walls[name].append(rc["wall"])
                warms[name].append(rw["wall"])
                cpus[name].append(rc["cpu"] - rw["cpu"])
    print(f"cold main job (fresh NUMBA_CACHE_DIR each run, --no-png), {repeats} runs each")
    print("| tree | cold wall (s), median | warm wall (s), median | cold - warm (s) "
          "| cold - warm CPU (s) |")
    print("|---|---:|---:|---:|---:|")
    compile_time = {}
    compile_cpu = {}
    for name in trees:
        c, w = statistics.median(walls[name]), statistics.median(warms[name])
        compile_time[name] = c - w
        compile_cpu[name] = statistics.median(cpus[name])
        print(f"| {name} | {c:.1f} | {w:.1f} | {c - w:.1f} | {compile_cpu[name]:.1f} |")
    print()
    print("compiling every kernel of continuation/_kernels.py (first call each, fresh cache "
          "directory), median CPU seconds ('-': not in that tree)")
    names = list(kernels["this tree"][0])
    print("| kernel | " + " | ".join(trees) + " |")
    print("|---|" + "---:|" * len(trees))
    for k in [*names, "all"]:
        cells = []
        for name in trees:
            if k != "all" and k not in kernels[name][0]:
                cells.append("-")
                continue
            vals = [sum(d.values()) if k == "all" else d[k] for d in kernels[name]]
            cells.append(f"{statistics.median(vals):.2f}")
        print(f"| {k} | " + " | ".join(cells) + " |")
    all_this = statistics.median(sum(d.values()) for d in kernels["this tree"])
    for ref in baselines:
        base = f"baseline {ref}"
        all_base = statistics.median(sum(d.values()) for d in kernels[base])
        print(f"main job compile time (cold - warm), this tree / {base}: "
              f"{compile_time['this tree'] / compile_time[base]:.2f} wall, "
              f"{compile_cpu['this tree'] / compile_cpu[base]:.2f} CPU")
        print(f"all kernels compile time, this tree / {base}: {all_this / all_base:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="runs per tree (default: 5)")
    ap.add_argument("--cold", action="store_true", help="measure the cold compile instead")
    ap.add_argument("--study", action="store_true",
                    help="measure the warm study main job (flexkin study --out DIR) instead")
    ap.add_argument("--baseline", metavar="REF", action="append", default=[],
                    help="also run the tree of git commit REF (interleaved); with --cold it "
                         "may be given more than once (every tree in the same run)")
    args = ap.parse_args()
    if args.cold:
        cold(args.repeats, args.baseline)
    else:
        if len(args.baseline) > 1:
            ap.error("the warm modes take one --baseline")
        ref = args.baseline[0] if args.baseline else None
        if args.study:
            warm_study(args.repeats, ref)
        else:
            warm(args.repeats, ref)


if __name__ == "__main__":
    main()
