"""Benchmark: drawing and writing the CLI's figures (``diagram.png`` and ``poses.png``).

Times :func:`flexkin.studies.figures.diagram_figure` (the projected diagram and
the labelled poses, both saved as PNG at the CLI's 130 dpi) on the two diagrams
of the paper figures, for the current code and for the baseline, the module as
it was at commit ``BASELINE`` (read from git and imported in the same process),
so the ratio compares both on the same machine at the same moment. Each
variant runs ``--repeats`` times after one warm-up, interleaved; the table
gives the best (min) and the median wall time of each.

* vertical path (rho, phi) = (0, 0), z in [-20, 20]: 17 branches, 5 labels;
* circle (rho, z) = (10, 10), phi in [-4 pi, 4 pi]: 33 singular branches.

Run from the repository root::

    python bench/bench_figures.py [--repeats N]

Nothing here asserts on time.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from flexkin.continuation import explore  # noqa: E402
from flexkin.models import ThreeUS, circle, screw_motion_branches, screw_motion_state, vertical  # noqa: E402
from flexkin.studies import figures as current  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BASELINE = "0250582"  # studies/figures.py before the figures of issue 6


def baseline_module():
    """``studies/figures.py`` at ``BASELINE``, imported as ``flexkin.studies._figures_baseline``."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{BASELINE}:studies/figures.py"],
                         check=True, capture_output=True, text=True).stdout
    tmp = Path(tempfile.mkdtemp()) / "_figures_baseline.py"
    tmp.write_text(src, encoding="utf-8")
    name = "flexkin.studies._figures_baseline"
    spec = importlib.util.spec_from_file_location(name, tmp)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def diagrams():
    m = ThreeUS(10.0, np.pi / 2)
    pv = vertical(0.0, 0.0)
    u0 = screw_motion_state(*screw_motion_branches(5.0, 10.0, np.pi / 2)["plus_zero"])
    dv = explore(m.problem(pv), u0, 5.0, lam_range=(-20.0, 20.0))
    pc = circle(10.0, 10.0)
    phi0 = np.pi / 6
    dc = explore(m.problem(pc), m.gyration(phi0), phi0, lam_range=(-4 * np.pi, 4 * np.pi))
    return m, [("vertical", dv, pv), ("circle", dc, pc)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    m, cases = diagrams()
    variants = {"baseline": baseline_module(), "current": current}
    out = Path(tempfile.mkdtemp())
    rows = []
    for name, dg, path in cases:
        times = {k: [] for k in variants}
        for k, mod in variants.items():  # warm-up (fonts, caches)
            mod.diagram_figure(dg, m, path, out / k / name)
        for _ in range(args.repeats):
            for k, mod in variants.items():
                t = time.perf_counter()
                mod.diagram_figure(dg, m, path, out / k / name)
                times[k].append(time.perf_counter() - t)
        rows.append((name, len(dg.branches), times))
    print(f"diagram_figure (diagram.png + poses.png at 130 dpi), {args.repeats} runs each, "
          f"baseline = studies/figures.py at {BASELINE}")
    print()
    print("| diagram  | branches | baseline min (s) | current min (s) | ratio min | "
          "baseline median (s) | current median (s) | ratio median |")
    print("|----------|---------:|-----------------:|----------------:|----------:|"
          "--------------------:|-------------------:|-------------:|")
    for name, nb, t in rows:
        b, c = t["baseline"], t["current"]
        print(f"| {name:<8} | {nb:8d} | {min(b):16.3f} | {min(c):15.3f} | "
              f"{min(b) / min(c):8.2f}x | {statistics.median(b):19.3f} | "
              f"{statistics.median(c):18.3f} | {statistics.median(b) / statistics.median(c):11.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
