"""Benchmark: the reachable workspace of the 3-US (seed paper Section 4.4).

For each azimuth step given (default 20 and 10 degrees) computes
:func:`design.reachable.workspace` at R = 10, alpha = 90 deg with the given
number of workers and prints a table: lines, seconds, seconds per line (wall
time x workers / lines), volume, error estimate, relative error; ratios are
against the first row of the same run. ``--serial`` adds a serial run of the
first grid (parallel efficiency). ``--profile`` splits the cost of a few lines
into the multi-start seeding, Newton polishing, the explorations and the rest.

Run from the repository root::

    python bench/bench_workspace.py [--grids 20,10] [--workers 2] [--serial] [--profile]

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
    parts = {"multi-start seeding (LM)": cum.get(("workspace.py", "multistart"), 0.0),
             "Newton polishing (solve)": cum.get(("problem.py", "solve"), 0.0),
             "explorations (explore)": cum.get(("explore.py", "explore"), 0.0),
             "curve membership (samples)": cum.get(("workspace.py", "_on_curve"), 0.0)
             + cum.get(("workspace.py", "_samples"), 0.0)}
    print(f"\nprofile of {n} lines ({wall:.2f} s, {wall / n:.3f} s per line):")
    print(f"{'phase':<30s} {'seconds':>8s} {'share':>7s}")
    for k, v in parts.items():
        print(f"{k:<30s} {v:8.2f} {100 * v / wall:6.1f}%")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", default="20,10", help="azimuth steps in degrees")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--alpha", default="90", help="alpha in degrees")
    ap.add_argument("--serial", action="store_true", help="also a serial run of the first grid")
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args(argv)
    m = ThreeUS(10.0, math.radians(float(a.alpha)))
    compute_line(m, 0.3, 5.0)  # compile / load the numba kernels before timing
    rows = []
    grids = [float(g) for g in a.grids.split(",")]
    if a.serial:
        t0 = time.perf_counter()
        ws = workspace(m, WorkspaceOptions(dphi=math.radians(grids[0]), workers=1))
        rows.append(_row(f"{grids[0]:g} deg, serial", ws, time.perf_counter() - t0, 1))
    for g in grids:
        t0 = time.perf_counter()
        ws = workspace(m, WorkspaceOptions(dphi=math.radians(g), workers=a.workers))
        rows.append(_row(f"{g:g} deg, {a.workers} workers", ws, time.perf_counter() - t0,
                         a.workers))
    print(f"3-US R = 10, alpha = {a.alpha} deg; ratios against the first row")
    print(f"{'grid':<22s} {'lines':>6s} {'seconds':>8s} {'ratio':>6s} {'s/line':>7s} "
          f"{'volume':>10s} {'error':>8s} {'rel.err':>8s}")
    base = rows[0][2]
    for label, n, wall, per, V, err, rel in rows:
        print(f"{label:<22s} {n:6d} {wall:8.1f} {wall / base:6.2f} {per:7.3f} {V:10.2f} "
              f"{err:8.2f} {100 * rel:7.2f}%")
    if a.serial and len(rows) > 1:
        print(f"parallel efficiency at {grids[0]:g} deg: "
              f"{rows[0][2] / (a.workers * rows[1][2]):.2f}")
    if a.profile:
        _profile(m)


if __name__ == "__main__":
    main()
