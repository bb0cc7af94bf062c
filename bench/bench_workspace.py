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

``--phi-levels N`` adds, for each grid, the runs with 1..N levels of bisection in phi
(``WorkspaceOptions.phi_levels``). ``--baseline-rev REV`` instead runs the first grid, ``--pairs`` times each, in fresh
processes on an extracted tree of the commit REV and on this tree, alternated
(REV, this, REV, this, ...; the kernels are loaded before the timed call), and prints
the time of each, the ratio of each pair and whether the volumes and parts agree.

Run from the repository root::

    python bench/bench_workspace.py [--grids 20,10] [--workers 2] [--serial] [--profile]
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
import json, math, sys, time, logging
logging.disable(logging.WARNING)
from flexkin.design.reachable import WorkspaceOptions, compute_line, workspace
from flexkin.models import ThreeUS
grid, alpha, workers, n_rho = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
m = ThreeUS(10.0, math.radians(alpha))
compute_line(m, 0.3, 5.0)
t0, c0 = time.perf_counter(), time.process_time()
ws = workspace(m, WorkspaceOptions(dphi=math.radians(grid), workers=workers, n_rho=n_rho))
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
parts = sorted((p.sense, round(p.volume, 6)) for p in ws.parts)
print(json.dumps({"wall": wall, "cpu": cpu, "lines": ws.n_lines, "volume": ws.volume,
                  "error": ws.volume_error, "parts": parts}))
"""


def _baseline_rev(rev, grid, alpha, workers, n_rho, pairs):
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
        args = [str(grid), str(alpha), str(workers), str(n_rho)]
        rows = []
        for rep in range(pairs):
            for label, env in ((f"baseline {rev}", env_base), ("this tree", env_new)):
                out = subprocess.run([sys.executable, "-c", _CHILD, *args], env=env, cwd=ROOT,
                                     check=True, capture_output=True, text=True).stdout
                rows.append((label, json.loads(out.strip().splitlines()[-1])))
    print(f"3-US R = 10, alpha = {alpha:g} deg, grid {grid:g} deg, n_rho {n_rho}, "
          f"{workers} workers; baseline {rev} and this tree alternated")
    print(f"{'run':<26s} {'lines':>6s} {'seconds':>8s} {'CPU s':>8s} {'s/line':>7s} "
          f"{'volume':>10s} {'error':>8s}")
    for label, r in rows:
        print(f"{label:<26s} {r['lines']:6d} {r['wall']:8.1f} {r['cpu']:8.1f} "
              f"{r['wall'] * workers / r['lines']:7.3f} {r['volume']:10.3f} {r['error']:8.3f}")
    for key in ("wall", "cpu"):
        ratios = [rows[2 * k + 1][1][key] / rows[2 * k][1][key] for k in range(pairs)]
        print(f"this tree / baseline {key} time, pair by pair: "
              + ", ".join(f"{x:.3f}" for x in ratios))
    if workers > 1:
        print("(CPU time: of the main process only; with workers > 1 compare wall times)")
    dv = max(abs(rows[2 * k + 1][1]["volume"] / rows[2 * k][1]["volume"] - 1.0)
             for k in range(pairs))
    same = all(rows[2 * k + 1][1]["parts"] == rows[2 * k][1]["parts"] for k in range(pairs))
    print(f"largest relative volume difference: {dv:.2e}; parts identical: {same}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", default="20,10", help="azimuth steps in degrees")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--alpha", default="90", help="alpha in degrees")
    ap.add_argument("--serial", action="store_true", help="also a serial run of the first grid")
    ap.add_argument("--profile", action="store_true")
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
                      a.n_rho, a.pairs)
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
    if a.serial:
        t0 = time.perf_counter()
        ws = workspace(m, WorkspaceOptions(dphi=math.radians(grids[0]), workers=1,
                                           n_rho=a.n_rho))
        i_serial = len(rows)
        rows.append(_row(f"{grids[0]:g} deg, serial", ws, time.perf_counter() - t0, 1))
    i_par = len(rows)
    extra = {} if a.rho_tol is None else {"rho_tol": a.rho_tol}
    for g in grids:
        for lv in range(a.phi_levels + 1):
            t0 = time.perf_counter()
            ws = workspace(m, WorkspaceOptions(dphi=math.radians(g), workers=a.workers,
                                               n_rho=a.n_rho, phi_levels=lv, **extra))
            label = f"{g:g} deg" + (f" +{lv} phi lv" if a.phi_levels else "") \
                + f", {a.workers} w"
            rows.append(_row(label, ws, time.perf_counter() - t0, a.workers))
    print(f"3-US R = 10, alpha = {a.alpha} deg; ratios against the first row")
    print(f"{'grid':<22s} {'lines':>6s} {'seconds':>8s} {'ratio':>6s} {'s/line':>7s} "
          f"{'volume':>10s} {'error':>8s} {'rel.err':>8s}")
    base = rows[0][2]
    for label, n, wall, per, V, err, rel in rows:
        print(f"{label:<22s} {n:6d} {wall:8.1f} {wall / base:6.2f} {per:7.3f} {V:10.2f} "
              f"{err:8.2f} {100 * rel:7.2f}%")
    if i_serial is not None:
        print(f"parallel efficiency at {grids[0]:g} deg: "
              f"{rows[i_serial][2] / (a.workers * rows[i_par][2]):.2f}")
    if a.profile:
        _profile(m)


if __name__ == "__main__":
    main()
