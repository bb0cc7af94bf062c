"""Benchmark: the reachable workspace of the 3-US (seed paper Section 4.4).

For each azimuth step given (default 20 and 10 degrees) computes
:func:`design.reachable.workspace` at R = 10, alpha = 90 deg with the given
number of workers and prints a table: lines, seconds, seconds per line (wall
time x workers / lines), volume, error estimate, relative error; ratios are
against the first row of the same run. ``--serial`` adds a serial run of the
first grid (parallel efficiency). ``--profile`` splits the cost of a few lines
into the multi-start seeding, Newton polishing, the explorations and the rest.
``--baseline`` adds, first, ``--pairs`` pairs of runs of the first grid: the
seeding of the first version (every line seeded by 48 free-z and 24 x 3 fixed-z
guesses, no twin detection: ``n_free_continued=48, n_heights_continued=24,
twins=False``; the first row is the reference of the ratios) alternated with the
new one, and prints the time ratio of each pair and whether the volumes agree.

``--phases`` prints, for every run, where its wall time went
(``Workspace.timings``: setup, the axis line, the pool phase with its start-up, the
column jobs and the cross-link jobs with their summed wall and CPU times, the parts) and
the pool's utilisation (busy job time / (workers x pool wall)); with ``--serial`` also
the CPU time of each run (main process + workers, ``getrusage``) and a load-free model
of the parallel run: its jobs' CPU times list-scheduled on ``workers`` idle cores in the
order they finished, plus the CPU time of its serial phases and the pool start-up.

``--phi-levels N`` adds, for each grid, the runs with 1..N levels of bisection in phi
(``WorkspaceOptions.phi_levels``). ``--baseline-rev REV`` instead runs the first grid, ``--pairs`` times each, in fresh
processes on an extracted tree of the commit REV and on this tree, alternated
(REV, this, REV, this, ...; the kernels are loaded before the timed call), and prints
the wall and CPU time (main process + workers) of each with the load average, the ratio
of each pair and whether the volumes and parts agree; with ``--serial`` each round is REV
serial, this tree serial, this tree on ``--workers`` (the parallel efficiency of this
tree, and whether its serial and parallel results are bit-identical).

Run from the repository root::

    python bench/bench_workspace.py [--grids 20,10] [--workers 2] [--serial] [--phases] [--profile]
                                    [--baseline] [--baseline-rev REV --pairs N]
                                    [--phi-levels N] [--rho-tol X] [--n-rho N]

Nothing here asserts on time.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import math  # noqa: E402
import pstats  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from flexkin.design.reachable import WorkspaceOptions, compute_line, workspace  # noqa: E402
from flexkin.models import ThreeUS  # noqa: E402


def _row(label, ws, wall, workers):
    return (label, ws.n_lines, wall, wall * workers / ws.n_lines, ws.volume, ws.volume_error,
            ws.volume_error / ws.volume)


def _cpu():
    """CPU seconds of this process and of its finished children (pool workers)."""
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def _makespan(costs, workers):
    """List scheduling of job costs, in order, on ``workers`` identical machines."""
    free = [0.0] * workers
    for c in costs:
        k = free.index(min(free))
        free[k] += c
    return max(free)


def _phases(label, ws, wall, cpu):
    _phase_table(label, ws.timings, ws.seconds, wall, cpu)


def _model(t):
    """Load-free model of a run's wall time from its timings: the CPU time of its serial
    phases, the pool start-up, and its jobs' CPU times list-scheduled on the workers in
    the order they finished."""
    serial_part = sum(t[k]["cpu"] for k in ("setup", "axis", "parts"))
    costs = [c for _, _, _, c in t["jobs"]]
    return serial_part + t["pool_start"]["wall"] + _makespan(costs, t["workers"])


def _phase_table(label, t, seconds, wall, cpu):
    print(f"\nphases of '{label}' (workers {t['workers']}, wall {wall:.1f} s, "
          f"CPU {cpu:.1f} s incl. workers):")
    print(f"{'phase':<26s} {'wall s':>8s} {'share':>7s}")
    for key, name in (("setup", "setup"), ("axis", "axis line + templates"),
                      ("pool", "columns + cross links"), ("pool_start", "  of which pool start"),
                      ("parts", "parts, poses, volume")):
        w = t[key]["wall"]
        print(f"{name:<26s} {w:8.2f} {100 * w / seconds:6.1f}%")
    print(f"{'jobs':<10s} {'n':>4s} {'busy s':>8s} {'CPU s':>8s} {'span s':>8s} {'CPU/busy':>9s}")
    for key in ("columns", "cross"):
        j = t[key]
        print(f"{key:<10s} {j['jobs']:4d} {j['busy']:8.2f} {j['cpu']:8.2f} {j['span']:8.2f} "
              f"{j['cpu'] / max(j['busy'], 1e-12):9.2f}")
    busy = t["columns"]["busy"] + t["cross"]["busy"]
    print(f"pool utilisation: {busy / (t['workers'] * t['pool']['wall']):.2f}")


def _profile(m, n=6):
    lines = [(0.1 + 0.15 * k, 2.0 + 1.5 * k) for k in range(n)]
    compute_line(m, 0.3, 5.0)  # warm-up (numba caches)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    for phi, rho in lines:
        compute_line(m, phi, rho)
    prof.disable()
    wall = time.perf_counter() - t0
    st = pstats.Stats(prof)
    cum = {}
    for (file, _, name), (_, _, _, ct, _) in st.stats.items():
        cum[(Path(file).name, name)] = ct
    parts = {"multi-start seeding (LM)": cum.get(("reachable.py", "multistart"), 0.0),
             "Newton polishing (solve)": cum.get(("problem.py", "solve"), 0.0),
             "explorations (explore)": cum.get(("exploration.py", "explore"), 0.0),
             "curve membership (samples)": cum.get(("reachable.py", "_known"), 0.0)
             + cum.get(("reachable.py", "_samples"), 0.0)}
    print(f"\nprofile of {n} lines ({wall:.2f} s, {wall / n:.3f} s per line):")
    print(f"{'phase':<30s} {'seconds':>8s} {'share':>7s}")
    for k, v in parts.items():
        print(f"{k:<30s} {v:8.2f} {100 * v / wall:6.1f}%")


_CHILD = r"""
import json, math, os, resource, sys, time, logging
logging.disable(logging.WARNING)
from flexkin.design.reachable import WorkspaceOptions, compute_line, workspace
from flexkin.models import ThreeUS
grid, alpha, workers, n_rho = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
m = ThreeUS(10.0, math.radians(alpha))
compute_line(m, 0.3, 5.0)
def cpu_all():
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime
load0 = os.getloadavg()[0]
t0, c0, k0 = time.perf_counter(), time.process_time(), cpu_all()
ws = workspace(m, WorkspaceOptions(dphi=math.radians(grid), workers=workers, n_rho=n_rho))
wall, cpu, cpu_all_ = time.perf_counter() - t0, time.process_time() - c0, cpu_all() - k0
parts = sorted((p.sense, round(p.volume, 6)) for p in ws.parts)
exact = [[p.sense, p.volume, p.z_min, p.z_max, p.rho_min, p.rho_max, p.upper, p.n_lines]
         for p in ws.parts]
print(json.dumps({"wall": wall, "cpu": cpu, "cpu_all": cpu_all_, "lines": ws.n_lines,
                  "volume": ws.volume, "error": ws.volume_error, "parts": parts,
                  "exact": exact, "load": [load0, os.getloadavg()[0]], "workers": workers,
                  "seconds": ws.seconds, "timings": getattr(ws, "timings", None)}))
"""


def _baseline_rev(rev, grid, alpha, workers, n_rho, pairs, serial=False, phases=False):
    import json
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        pkg = Path(tmp) / "flexkin"
        pkg.mkdir()
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True,
                              capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(pkg)], input=arch, check=True)
        env_base = dict(os.environ, PYTHONPATH=tmp)
        env_new = dict(os.environ)  # this tree: the installed (editable) flexkin
        rows = []
        # with ``serial``: baseline serial, this tree serial, this tree on ``workers``
        plan = ([(f"baseline {rev}, 1 w", env_base, 1), ("this tree, 1 w", env_new, 1),
                 (f"this tree, {workers} w", env_new, workers)] if serial else
                [(f"baseline {rev}", env_base, workers), ("this tree", env_new, workers)])
        for rep in range(pairs):
            for label, env, w in plan:
                args = [str(grid), str(alpha), str(w), str(n_rho)]
                out = subprocess.run([sys.executable, "-c", _CHILD, *args], env=env, cwd=ROOT,
                                     check=True, capture_output=True, text=True).stdout
                rows.append((label, json.loads(out.strip().splitlines()[-1])))
    k = len(plan)
    print(f"3-US R = 10, alpha = {alpha:g} deg, grid {grid:g} deg, n_rho {n_rho}; baseline "
          f"{rev} and this tree alternated, fresh processes")
    print(f"{'run':<26s} {'lines':>6s} {'wall s':>8s} {'CPU s':>8s} {'load':>11s} "
          f"{'volume':>10s} {'error':>8s}")
    for label, r in rows:
        print(f"{label:<26s} {r['lines']:6d} {r['wall']:8.1f} {r['cpu_all']:8.1f} "
              f"{r['load'][0]:5.2f}-{r['load'][1]:<5.2f} {r['volume']:10.3f} {r['error']:8.3f}")
    for key in ("wall", "cpu_all"):
        ratios = [rows[k * p + 1][1][key] / rows[k * p][1][key] for p in range(pairs)]
        print(f"this tree / baseline {key.replace('_all', '')} time (same workers), pair by "
              "pair: " + ", ".join(f"{x:.3f}" for x in ratios))
    print("(CPU time: main process + pool workers)")
    if serial:
        eff = [rows[k * p + 1][1]["wall"] / (workers * rows[k * p + 2][1]["wall"])
               for p in range(pairs)]
        print(f"parallel efficiency of this tree (wall, serial / ({workers} x parallel)): "
              + ", ".join(f"{x:.2f}" for x in eff))
    dv = max(abs(r["volume"] / rows[0][1]["volume"] - 1.0) for _, r in rows)
    same = all(r["parts"] == rows[0][1]["parts"] for _, r in rows)
    exact = all(r["exact"] == rows[1][1]["exact"] and r["volume"] == rows[1][1]["volume"]
                and r["error"] == rows[1][1]["error"]
                for label, r in rows if label.startswith("this"))
    if serial and phases:
        for p in range(pairs):
            r1, r2 = rows[k * p + 1][1], rows[k * p + 2][1]
            if r1["timings"] and r2["timings"]:
                m = _model(r2["timings"])
                print(f"load-free model of '{rows[k * p + 2][0]}': {m:.1f} s; efficiency "
                      f"against the serial run's CPU time {r1['cpu_all']:.1f} s: "
                      f"{r1['cpu_all'] / (workers * m):.2f}")
    if phases:
        for label, r in rows:
            if r.get("timings"):
                _phase_table(label, r["timings"], r["seconds"], r["wall"], r["cpu_all"])
    print(f"largest relative volume difference to the baseline: {dv:.2e}; parts identical "
          f"(volumes to 1e-6): {same}; this tree's runs bit-identical to each other: {exact}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", default="20,10", help="azimuth steps in degrees")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--alpha", default="90", help="alpha in degrees")
    ap.add_argument("--serial", action="store_true", help="also a serial run of the first grid")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--phases", action="store_true", help="where each run's time went")
    ap.add_argument("--baseline", action="store_true",
                    help="first runs of the first grid with the first version's seeding, "
                         "alternated with the new one")
    ap.add_argument("--pairs", type=int, default=2, help="baseline/new pairs (--baseline)")
    ap.add_argument("--n-rho", type=int, default=16, help="initial radii (WorkspaceOptions)")
    ap.add_argument("--phi-levels", type=int, default=0,
                    help="also every phi bisection level 1..N of each grid")
    ap.add_argument("--rho-tol", type=float, default=None, help="WorkspaceOptions.rho_tol")
    ap.add_argument("--baseline-rev", metavar="REV", default=None,
                    help="time the first grid against the commit REV (fresh processes)")
    a = ap.parse_args(argv)
    if a.baseline_rev is not None:
        _baseline_rev(a.baseline_rev, float(a.grids.split(",")[0]), float(a.alpha), a.workers,
                      a.n_rho, a.pairs, serial=a.serial, phases=a.phases)
        return
    m = ThreeUS(10.0, math.radians(float(a.alpha)))
    compute_line(m, 0.3, 5.0)  # compile / load the numba kernels before timing
    rows = []
    grids = [float(g) for g in a.grids.split(",")]
    if a.baseline:
        # baseline and new seeding alternated (a, b, a, b): a drift of the machine's load
        # shows as a difference between the two pairs' ratios
        for rep in range(a.pairs):
            for label, kw in (("baseline", dict(n_free_continued=48, n_heights_continued=24,
                                                twins=False)), ("new seeding", {})):
                t0 = time.perf_counter()
                ws = workspace(m, WorkspaceOptions(dphi=math.radians(grids[0]),
                                                   workers=a.workers, n_rho=a.n_rho, **kw))
                rows.append(_row(f"{grids[0]:g} deg, {label} {rep + 1}", ws,
                                 time.perf_counter() - t0, a.workers))
        pairs = [rows[2 * k + 1][2] / rows[2 * k][2] for k in range(a.pairs)]
        print("new / baseline time, pair by pair: " + ", ".join(f"{r:.3f}" for r in pairs))
        dv = max(abs(rows[2 * k + 1][4] / rows[2 * k][4] - 1.0) for k in range(a.pairs))
        print(f"largest relative volume difference new / baseline: {dv:.2e}")
    i_serial = None
    runs = []
    extra = {} if a.rho_tol is None else {"rho_tol": a.rho_tol}
    load0 = os.getloadavg()
    if a.serial:
        t0, c0 = time.perf_counter(), _cpu()
        ws = workspace(m, WorkspaceOptions(dphi=math.radians(grids[0]), workers=1,
                                           n_rho=a.n_rho, **extra))
        i_serial = len(rows)
        rows.append(_row(f"{grids[0]:g} deg, serial", ws, time.perf_counter() - t0, 1))
        runs.append((rows[-1][0], ws, rows[-1][2], _cpu() - c0))
    i_par = len(rows)
    for g in grids:
        for lv in range(a.phi_levels + 1):
            t0, c0 = time.perf_counter(), _cpu()
            ws = workspace(m, WorkspaceOptions(dphi=math.radians(g), workers=a.workers,
                                               n_rho=a.n_rho, phi_levels=lv, **extra))
            label = f"{g:g} deg" + (f" +{lv} phi lv" if a.phi_levels else "") \
                + f", {a.workers} w"
            rows.append(_row(label, ws, time.perf_counter() - t0, a.workers))
            runs.append((label, ws, rows[-1][2], _cpu() - c0))
    load1 = os.getloadavg()
    print(f"3-US R = 10, alpha = {a.alpha} deg; ratios against the first row")
    print(f"{'grid':<22s} {'lines':>6s} {'seconds':>8s} {'ratio':>6s} {'s/line':>7s} "
          f"{'CPU s':>7s} {'CPU ms/line':>11s} {'volume':>10s} {'error':>8s} {'rel.err':>8s}")
    base = rows[0][2]
    cpu_of = {label: cpu for label, _, _, cpu in runs}  # main process + workers
    for label, n, wall, per, V, err, rel in rows:
        c = cpu_of.get(label)
        cs = f"{c:7.1f} {1e3 * c / n:11.1f}" if c is not None else f"{'-':>7s} {'-':>11s}"
        print(f"{label:<22s} {n:6d} {wall:8.1f} {wall / base:6.2f} {per:7.3f} {cs} {V:10.2f} "
              f"{err:8.2f} {100 * rel:7.2f}%")
    if i_serial is not None:
        print(f"parallel efficiency at {grids[0]:g} deg: "
              f"{rows[i_serial][2] / (a.workers * rows[i_par][2]):.2f} (wall times)")
        ws_s, ws_p = runs[0][1], runs[1][1]
        same = (ws_s.volume == ws_p.volume and ws_s.volume_error == ws_p.volume_error
                and [p.to_dict() for p in ws_s.parts] == [p.to_dict() for p in ws_p.parts])
        print(f"serial and parallel results identical (volume, error, every part): {same}")
        if a.phases:
            # load-free model of the parallel run: its jobs' CPU times on idle cores
            model = _model(ws_p.timings)
            print(f"CPU s: serial run {runs[0][3]:.1f}, parallel run {runs[1][3]:.1f} "
                  f"(ratio {runs[1][3] / runs[0][3]:.3f}); load-free model of the parallel "
                  f"run {model:.1f} s, efficiency {runs[0][3] / (a.workers * model):.2f}")
    print(f"load average at start {load0[0]:.2f}, at end {load1[0]:.2f}")
    if a.phases:
        for label, ws, wall, cpu in runs:
            _phases(label, ws, wall, cpu)
    if a.profile:
        _profile(m)


if __name__ == "__main__":
    main()
