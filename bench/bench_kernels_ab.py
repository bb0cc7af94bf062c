"""Benchmark: the warm step kernels of this tree against those of a git commit, in one process.

The three kernels of every ANM step (``anm_series``, ``residual_bounded_step``,
``newton_bordered``) of ``continuation/_kernels.py`` in this tree and in the tree
of ``--baseline REF`` (the file extracted with ``git show``; it imports only math,
numpy and numba, so both versions load side by side as two modules) are replayed on
the same inputs: the step starts and polynomials of the 3-US branch of
``bench/bench_step.py`` (R = 10, alpha = pi/2, vertical path, from z = 5 on the screw
motion ``plus_zero``, ``lam_range = (1, 20)``, monitoring off). Passes alternate
between the two versions; the table gives the best and the median CPU time of a
pass (``time.process_time``) and their ratios (this tree / REF). Both versions are
compiled (or loaded from numba's cache) before timing. A change that is meant to
cut compile time only must leave the ratio at 1 within the noise.

Run from the repository root::

    python bench/bench_kernels_ab.py [--baseline REF] [--passes N]

Nothing here asserts on time.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = np.array([0.25, 0.5, 0.75, 0.9, 1.0])


def _load_baseline(ref: str, tmp: Path):
    text = subprocess.run(["git", "-C", str(ROOT), "show", f"{ref}:continuation/_kernels.py"],
                          check=True, capture_output=True, text=True).stdout
    path = tmp / f"kernels_{ref}.py"
    path.write_text(text, encoding="utf-8")
    spec = importlib.util.spec_from_file_location(f"kernels_{ref}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _inputs():
    from flexkin.continuation import continue_branch
    from flexkin.continuation._workspace import _Workspace
    from flexkin.models import ThreeUS, screw_motion_branches, screw_motion_state, vertical

    R, alpha = 10.0, math.pi / 2
    problem = ThreeUS(R, alpha).problem(vertical(0.0, 0.0))
    u0 = screw_motion_state(*screw_motion_branches(5.0, R, alpha)["plus_zero"])
    branch = continue_branch(problem, u0, 5.0, lam_range=(1.0, 20.0), bifurcations="off")
    return _Workspace(problem, 20), [np.ascontiguousarray(s.coeffs) for s in branch.segments], \
        [float(s.a_max) for s in branch.segments]


def _pass(K, ws, coeffs, steps) -> float:
    m = coeffs[0].shape[1]
    n = m - 1
    T = np.zeros((ws.T.shape[0], 21))
    G = np.zeros((ws.T.shape[0], m))
    r, J = np.zeros(n), np.zeros((n, m))
    LU, piv = np.zeros((m, m)), np.zeros(m, dtype=np.int64)
    c, U = np.zeros((21, m)), np.zeros(m)
    t0 = time.process_time()
    for cc, a in zip(coeffs, steps):
        K.anm_series(T, G, *ws.args, ws.out, cc[0].copy(), cc[1].copy(), 20, c, LU, piv, r, J)
        K.residual_bounded_step(T, *ws.args, ws.out, cc, 1.2 * a, SAMPLES, 1e-10, 1e-12, 21.0,
                                0.1, 0.9, 0.95, 0.5, U, r)
        K.newton_bordered(T, G, *ws.args, ws.out, cc[0].copy(), cc[1].copy(), 1e-10, 10, LU,
                          piv, r, J)
    return time.process_time() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default="41f35e6", metavar="REF",
                    help="git commit whose _kernels.py is compared (default: 41f35e6)")
    ap.add_argument("--passes", type=int, default=15, help="passes per version (default: 15)")
    args = ap.parse_args()
    from flexkin.continuation import _kernels as K_this

    ws, coeffs, steps = _inputs()
    with tempfile.TemporaryDirectory(prefix="bench_kernels_ab_") as tmp:
        K_base = _load_baseline(args.baseline, Path(tmp))
        times = {"this tree": [], args.baseline: []}
        for K in (K_this, K_base):  # compile / load, and warm up
            _pass(K, ws, coeffs, steps)
        for _ in range(args.passes):
            times["this tree"].append(_pass(K_this, ws, coeffs, steps))
            times[args.baseline].append(_pass(K_base, ws, coeffs, steps))
    print(f"step kernels (anm_series + residual_bounded_step + newton_bordered) on {len(coeffs)} "
          f"steps of the 3-US branch, {args.passes} alternating passes, CPU ms per pass")
    print("| tree | best (ms) | median (ms) |")
    print("|---|---:|---:|")
    for name, v in times.items():
        print(f"| {name} | {min(v) * 1e3:.2f} | {statistics.median(v) * 1e3:.2f} |")
    a, b = times["this tree"], times[args.baseline]
    print(f"this tree / {args.baseline}: best {min(a) / min(b):.3f}, "
          f"median {statistics.median(a) / statistics.median(b):.3f}")


if __name__ == "__main__":
    main()
