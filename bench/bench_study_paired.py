"""Benchmark: does a Dask worker make an evaluation cost more CPU than a process-pool worker?

The serial-against-parallel comparison of ``bench/bench_study.py`` mixes two effects in
the CPU time of an evaluation: the worker's environment (Dask's event loop, heartbeats,
profiler and monitors in the worker process) and the machine's state (two evaluations at
once on two cores, the other engineers' load, which changes from one run to the next).
This script separates them: a ``multiprocessing.Pool(W)`` and a Dask ``LocalCluster`` of
``W`` worker processes (one thread each, no dashboard; ``--workers W``, default 1) evaluate
the same designs **at the same time**, each design in both, so that both see the same load; for each
design the ratio of the evaluating thread's CPU time (Dask / pool) is taken. Both
workers are warmed by :func:`flexkin.studies.runner.warm_worker` and one evaluation
before the timing. ``--configs`` adds Dask variants: ``noprof`` (the worker's
statistical profiler off), ``nomalloc`` (without Dask's ``MALLOC_TRIM_THRESHOLD_``
in the worker's environment), ``notick`` (event-loop tick, system and memory monitors
at 1-5 s instead of 20-500 ms).

Run from the repository root::

    python bench/bench_study_paired.py [--n 12] [--repeats 2] [--workers 1] [--configs plain,noprof]

Prints a table (no file is written). Nothing here asserts on time.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from flexkin.studies.runner import evaluate_task, warm_worker  # noqa: E402
from flexkin.studies.spec import load_study  # noqa: E402

from bench_study import STUDY  # noqa: E402  (bench/ is on sys.path)

CONFIGS = ("plain", "noprof", "nomalloc", "notick")


def _config(name: str) -> dict:
    import dask

    if name == "noprof":
        return {"distributed.worker.profile.enabled": False}
    if name == "nomalloc":
        env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}) or {})
        env.pop("MALLOC_TRIM_THRESHOLD_", None)
        return {"distributed.nanny.pre-spawn-environ": env}
    if name == "notick":
        return {"distributed.admin.tick.interval": "1000ms",
                "distributed.admin.system-monitor.interval": "5000ms",
                "distributed.worker.memory.monitor-interval": "5000ms"}
    return {}


def _paired(designs, settings, name: str, workers: int = 1) -> dict:
    import multiprocessing as mp

    import dask
    from distributed import Client, LocalCluster

    got = {}
    with dask.config.set(_config(name)):
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                          dashboard_address=None, silence_logs=logging.ERROR) as cluster, \
                Client(cluster) as client, \
                mp.get_context("spawn").Pool(workers, initializer=warm_worker) as pool:
            client.run(warm_worker)
            client.run(evaluate_task, designs[0], settings)
            pool.starmap(evaluate_task, [(designs[0], settings)] * (2 * workers), chunksize=1)

            def by_pool():
                got["pool"] = pool.starmap(evaluate_task, [(d, settings) for d in designs],
                                           chunksize=1)

            def by_dask():
                got["dask"] = client.gather([client.submit(evaluate_task, d, settings,
                                                           pure=False) for d in designs])

            threads = [threading.Thread(target=by_pool), threading.Thread(target=by_dask)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
    pc = [r["cpu_seconds"] for r in got["pool"]]
    dc = [r["cpu_seconds"] for r in got["dask"]]
    return {"pool": sum(pc) / len(pc), "dask": sum(dc) / len(dc),
            "median": statistics.median(d / p for d, p in zip(dc, pc)),
            "load": os.getloadavg()[0]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=12, help="levels of alpha (default 12)")
    ap.add_argument("--repeats", type=int, default=2, help="repeats (default 2)")
    ap.add_argument("--workers", type=int, default=1,
                    help="workers of the pool and of the cluster, run side by side "
                         "(default 1)")
    ap.add_argument("--configs", default="plain,noprof",
                    help=f"comma-separated, of {', '.join(CONFIGS)} (default plain,noprof)")
    args = ap.parse_args(argv)
    names = [c.strip() for c in args.configs.split(",") if c.strip()]
    bad = [c for c in names if c not in CONFIGS]
    if bad:
        ap.error(f"--configs: unknown {bad[0]!r}; allowed: {', '.join(CONFIGS)}")
    study = load_study(STUDY.format(lo=math.radians(40.0), hi=math.radians(90.0), n=args.n))
    designs = list(study.designs())
    print(f"`python bench/bench_study_paired.py --n {args.n} --repeats {args.repeats} "
          f"--workers {args.workers} --configs {','.join(names)}`: the {args.n} designs of "
          f"bench_study.py, each evaluated by a Pool({args.workers}) and a Dask cluster of "
          f"{args.workers} worker(s) at the same time.\n")
    print("| Dask worker | repeat | CPU/evaluation, pool (s) | CPU/evaluation, Dask (s) | "
          "ratio of the means | median per-design ratio | load after |")
    print("|---|---|---|---|---|---|---|")
    for rep in range(args.repeats):
        for name in names:
            r = _paired(designs, study.settings, name, args.workers)
            print(f"| {name} | {rep} | {r['pool']:.3f} | {r['dask']:.3f} | "
                  f"{r['dask'] / r['pool']:.3f} | {r['median']:.3f} | {r['load']:.1f} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
