"""Running a study: every design evaluated once, serially or on Dask, into the store.

:func:`run_study` takes a :class:`~flexkin.studies.spec.Study`, computes the
content key of each of its designs (:func:`flexkin.design.evaluation.design_key`),
takes the evaluations already in ``DIR/store.sqlite`` from there, and computes
the others:

* ``backend="serial"``: one after the other in this process (for debugging);
* ``backend="local"`` (default): on a :class:`distributed.LocalCluster` started
  for the run (worker processes, one thread each, no dashboard) and closed after;
* ``backend="auto"`` (the command line's default): ``"local"`` when the designs to
  compute are enough to repay starting a cluster, ``"serial"`` otherwise
  (:func:`choose_backend`: at least :data:`AUTO_MIN_DESIGNS` designs, or
  :data:`AUTO_MIN_WORKSPACE_DESIGNS` that ask for workspace metrics, and at least two
  workers); ``run.json`` records the choice and its reason;
* ``backend=ADDRESS`` (``"tcp://host:8786"``): on the running Dask scheduler at
  that address (its workers need the same flexkin installed; the warm-up worker
  plugin ``flexkin-warm`` stays registered there, so workers that join later are
  warmed too).

Workers only compute: a Dask task evaluates a chunk of designs (several per task,
so that the scheduler's round trip is paid once per chunk: :func:`chunk_sizes`,
guided self-scheduling, large chunks first and single designs at the end) and
sends each design's result to this process as soon as it is finished (a Dask
event); this process -- the only writer -- stores it in its own transaction as
soon as it arrives, so finished work is never lost. A study killed at any moment
(SIGKILL included) and run again recomputes only what the store does not hold;
``run.json`` says how many rows were computed and how many came from the store.
Every worker is warmed once as it starts (a worker plugin: the evaluator imported,
its compiled kernels loaded; timed in ``startup_seconds``), runs one thread, and
has the thread-count variables of :data:`THREAD_VARS` set to 1 (``run.json``'s
``workers`` records what each worker runs with). Designs and settings are small
(a few hundred bytes pickled), so they go with their tasks.

Failures: an exception inside an evaluation is stored as a ``"failed"`` row
with its message and traceback and counted in ``failed`` (``on_error=
"continue"``, the default), or stops the study (``on_error="abort"``,
:class:`StudyAborted`); either way the other finished rows are kept. Failed
rows in the store are taken as they are unless ``retry_failed=True``. A worker
process lost mid-run costs at most its chunk's unfinished designs (the finished
ones are stored already): they are submitted again, the design that was running
alone in its task, and a design lost with its worker more than
``allowed_failures`` times is stored as failed with Dask's ``KilledWorker``
message. The local cluster's scheduler gives a worker one task at a time
(``worker-saturation`` 1.0), so that a lost worker holds only its running chunk;
a running scheduler (``backend=ADDRESS``) keeps its own settings.
``KeyboardInterrupt`` cancels the remaining tasks, closes the cluster, records
the run as interrupted and is raised again (the command line exits 130).
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
import traceback
from pathlib import Path as FsPath

from ..errors import FlexkinError, InputError, InputTypeError

__all__ = ["StudyAborted", "evaluate_task", "evaluate_chunk", "chunk_sizes", "run_study",
           "warm_worker", "worker_threads", "choose_backend", "BACKENDS", "CHUNK_MAX",
           "THREAD_VARS", "AUTO_MIN_DESIGNS", "AUTO_MIN_WORKSPACE_DESIGNS"]

logger = logging.getLogger(__name__)

BACKENDS = ("local", "serial", "auto")
ON_ERROR = ("continue", "abort")
RUN_JSON = "run.json"


class StudyAborted(FlexkinError):
    """An evaluation failed and the study was run with ``on_error="abort"``.

    Attributes
    ----------
    key : str
        The key of the failed evaluation.
    summary : dict
        The run summary at the stop (also written to ``run.json``).
    """

    def __init__(self, message: str, key: str = "", summary: dict | None = None):
        super().__init__(message)
        self.key = key
        self.summary = summary or {}

    def __reduce__(self):
        return (type(self), (str(self), self.key, self.summary))


def evaluate_task(design, settings, evaluate=None) -> dict:
    """Evaluate one design (in a worker); never raises for the evaluation's own errors.

    Parameters
    ----------
    design : Design
    settings : Settings
    evaluate : callable, optional
        ``evaluate(design, settings) -> DesignResult`` (default:
        :func:`flexkin.design.evaluation.evaluate_design`).

    Returns
    -------
    dict
        ``{"status": "done", "result": JSON str, "seconds": float, "cpu_seconds":
        float}`` (wall time, and CPU time of the evaluating thread), or
        ``{"status": "failed", "error": "Type: message\\n<traceback>", "seconds",
        "cpu_seconds"}``.
    """
    if evaluate is None:
        from ..design.evaluation import evaluate_design as evaluate
    t0, c0 = time.perf_counter(), time.thread_time()
    try:
        result = evaluate(design, settings)
        text = result.to_json()
    except Exception as e:  # noqa: BLE001  (stored as a failed row, the study goes on)
        msg = " ".join(str(e).split())
        return {"status": "failed", "seconds": time.perf_counter() - t0,
                "cpu_seconds": time.thread_time() - c0,
                "error": f"{type(e).__name__}: {msg}\n{traceback.format_exc()}"}
    return {"status": "done", "result": text, "seconds": time.perf_counter() - t0,
            "cpu_seconds": time.thread_time() - c0}


def _check_backend(backend) -> str:
    if not isinstance(backend, str) or not backend.strip():
        raise InputError(f"`backend` must be 'local', 'serial', 'auto' or a Dask scheduler "
                         f"address (e.g. 'tcp://127.0.0.1:8786'), got {backend!r}")
    b = backend.strip()
    if b in BACKENDS:
        return b
    if "://" in b or ":" in b:
        return b
    raise InputError(f"`backend` must be 'local', 'serial', 'auto' or a Dask scheduler "
                     f"address (e.g. 'tcp://127.0.0.1:8786'), got {backend!r}")


AUTO_MIN_DESIGNS = 8
"""``backend="auto"`` starts a local cluster from this many designs to compute. Starting
and closing a 2-worker cluster costs some 2.7 s on a quiet 2-core machine (1.9 s start,
0.8 s close; ``docs/benchmarks.md``) and the workers' CPU per evaluation is 1.15x the
serial one, while an evaluation of per-row metrics (a diagram and its metrics) takes
some 0.85 s: two workers only win beyond about 7 such designs."""

AUTO_MIN_WORKSPACE_DESIGNS = 2
"""``backend="auto"`` starts a local cluster from this many designs to compute when they
ask for workspace metrics (``per_row=False`` in :data:`design.evaluation.METRICS`: tens
of seconds each), against which the cluster's start-up is small."""


def choose_backend(designs, n_workers: int) -> tuple[str, str]:
    """The backend ``"auto"`` runs ``designs`` (those still to compute) on.

    Parameters
    ----------
    designs : sequence of Design
        The designs to compute (a design with a ``requested`` attribute -- the metric
        names it asks for -- counts as a workspace design when one of them is a workspace
        metric).
    n_workers : int
        The workers a local cluster would have.

    Returns
    -------
    (str, str)
        ``("local" | "serial", reason)``, the reason in words (for ``run.json``).
    """
    n = len(designs)
    if n_workers < 2:
        return "serial", f"{n_workers} worker: a cluster would add its start-up and gain nothing"
    heavy = 0
    if n:
        from ..design.evaluation import METRICS
        heavy = sum(1 for d in designs
                    if any(m in METRICS and not METRICS[m].per_row
                           for m in getattr(d, "requested", ()) or ()))
    if heavy >= AUTO_MIN_WORKSPACE_DESIGNS:
        return "local", (f"{heavy} designs with workspace metrics to compute (a cluster from "
                         f"{AUTO_MIN_WORKSPACE_DESIGNS})")
    if n >= AUTO_MIN_DESIGNS:
        return "local", f"{n} designs to compute (a cluster from {AUTO_MIN_DESIGNS})"
    return "serial", (f"{n} designs to compute, fewer than {AUTO_MIN_DESIGNS} (and fewer than "
                      f"{AUTO_MIN_WORKSPACE_DESIGNS} with workspace metrics): starting a "
                      f"cluster would cost more than it saves")


def _json_safe(v):
    """Factor values as plain JSON (numpy scalars to Python, non-finite floats to None)."""
    from ..design._json import json_ready  # here: importing design loads the engine

    return json_ready(v, inf="none")


def _design_json(design) -> str:
    return json.dumps(design.to_dict(), sort_keys=True, allow_nan=False)


class _Progress:
    """The tqdm bar of a run (rows done, rows from the store, failed, time left)."""

    def __init__(self, total: int, initial: int, n_from_store: int, name: str, enabled: bool):
        from tqdm import tqdm

        self.from_store = n_from_store
        self.failed = 0
        self.bar = tqdm(total=total, initial=initial, desc=name, unit=" rows", file=sys.stderr,
                        disable=not enabled, leave=False, dynamic_ncols=True, smoothing=0.1)
        self._postfix()

    def _postfix(self):
        self.bar.set_postfix_str(f"from store {self.from_store}, failed {self.failed}",
                                 refresh=False)

    def step(self, failed: bool):
        if failed:
            self.failed += 1
        self._postfix()
        self.bar.update(1)

    def close(self):
        self.bar.close()


def _write_json(file: FsPath, obj: dict) -> None:
    tmp = file.with_name(file.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(obj, f, indent=1, sort_keys=False, allow_nan=False)
        f.write("\n")
    os.replace(tmp, file)


def run_study(study, out, *, backend: str = "local", n_workers: int = 2,
              progress: bool = True, on_error: str = "continue", retry_failed: bool = False,
              allowed_failures: int = 3, export: bool = True, evaluate=None,
              key=None, chunk_size: int | None = None, before_serial=None) -> dict:
    """Run ``study`` into the directory ``out``; returns the run summary (``run.json``).

    Parameters
    ----------
    study : Study
        From :func:`flexkin.studies.spec.load_study`: ``designs()``, ``settings``,
        ``factor_values(design)``, ``name``, ``source``.
    out : str or os.PathLike
        The study directory (created if needed): ``store.sqlite``, ``run.json``
        and, with ``export``, the tables, figures and ``report.md``.
    backend : str, default "local"
        ``"local"`` (a LocalCluster of ``n_workers`` processes), ``"serial"``,
        ``"auto"`` (one of those two, by :func:`choose_backend` on the designs left to
        compute), or the address of a running Dask scheduler.
    n_workers : int, default 2
        Worker processes of the local cluster, an integer in [1, 64] (one thread
        each); ignored by the other backends.
    progress : bool, default True
        A tqdm bar on stderr: rows done, from the store, failed, time left.
    on_error : {"continue", "abort"}
        What a failed evaluation does to the study (it is stored either way).
    retry_failed : bool, default False
        Recompute the evaluations stored as failed (by default they are taken
        from the store, still failed).
    allowed_failures : int, default 3
        How many times an evaluation may be lost with the worker running it before
        it is stored as failed (``KilledWorker``). On the local cluster the driver
        counts (the scheduler's own ``allowed-failures`` is 0); a running scheduler
        keeps its own setting for the tasks it reruns, and the driver counts on top.
    export : bool, default True
        Write the tables, figures and ``report.md`` (:func:`studies.export.export`)
        after the run.
    chunk_size : int, optional
        Designs per Dask task, an integer in [1, 1000]; default: automatic
        (:func:`chunk_sizes`: guided self-scheduling, at most :data:`CHUNK_MAX`
        designs, single designs at the end). Each design's result is stored as soon
        as it is finished, whatever the chunk; ignored serially.
    before_serial : callable, optional
        Called once with no argument before the first evaluation in this process (a
        serial run, or ``"auto"`` choosing serial), e.g. to load the compiled kernels
        with a notice.
    evaluate, key : callable, optional
        ``evaluate(design, settings) -> DesignResult`` and ``key(design, settings)
        -> str`` (default: :func:`~flexkin.design.evaluation.evaluate_design` and
        :func:`~flexkin.design.evaluation.design_key`); ``evaluate`` must be a
        module-level function for Dask.

    Returns
    -------
    dict
        ``rows`` (distinct evaluations of the study), ``designs`` (its design
        points; equal points share one evaluation), ``computed``, ``from_store``
        (``computed + from_store == rows``), ``failed`` (rows failed, computed
        now or stored), ``seconds`` (wall time), ``evaluation_seconds`` (sum of
        the computed evaluations' times; ``evaluation_cpu_seconds`` their CPU
        times), ``phases_s`` (wall time of ``prepare``: keys and store look-up,
        ``kernels``: ``before_serial``, ``startup``, ``evaluate``: from the first
        evaluation to the last result stored, ``shutdown``, ``refine``), ``store_seconds`` (time spent writing
        the store), ``startup_seconds`` (Dask: starting or reaching the cluster
        and loading the evaluator and its compiled kernels in every worker; 0
        serial), ``shutdown_seconds`` (Dask: closing the client and the cluster),
        ``tasks`` (Dask tasks submitted, resubmissions after a lost worker included),
        ``chunk_size`` (as given; None: automatic), ``chunks`` (Dask: the designs of
        each task as first submitted, :func:`chunk_sizes`; None serially), ``workers``
        (Dask: per worker at the start, :func:`worker_threads`: its threads and
        thread-count variables), ``backend`` (the backend run: ``"auto"`` is resolved),
        ``backend_requested``, ``backend_reason`` (why ``"auto"`` chose it; None
        otherwise), ``n_workers``, ``study``, ``source_sha256``,
        ``flexkin_version``, ``started``, ``ended``, ``status``, ``failures``
        (key and first error line of each failed row), ``angle_factors`` (the
        factors whose values are angles, in radians in the tables).

    Raises
    ------
    InputError
        Bad ``backend``, ``n_workers``, ``on_error``; a store of another
        version (:class:`~flexkin.studies.store.StoreVersionError`).
    StudyAborted
        With ``on_error="abort"``, at the first failed evaluation.
    KeyboardInterrupt
        Re-raised after the stored rows are kept and the run is recorded.
    """
    from .cli import version
    from .store import Store, source_hash

    backend = _check_backend(backend)
    if isinstance(n_workers, bool) or not isinstance(n_workers, int) or \
            not 1 <= n_workers <= 64:
        raise InputError(f"`n_workers` must be an integer in [1, 64], got {n_workers!r}")
    if chunk_size is not None and (isinstance(chunk_size, bool) or
                                   not isinstance(chunk_size, int) or
                                   not 1 <= chunk_size <= 1000):
        raise InputError(f"`chunk_size` must be None (automatic) or an integer in "
                         f"[1, 1000], got {chunk_size!r}")
    if on_error not in ON_ERROR:
        raise InputError(f"`on_error` must be one of {', '.join(ON_ERROR)}, got {on_error!r}")
    if isinstance(allowed_failures, bool) or not isinstance(allowed_failures, int) or \
            allowed_failures < 0:
        raise InputError(f"`allowed_failures` must be an integer >= 0, got "
                         f"{allowed_failures!r}")
    if not isinstance(out, (str, os.PathLike)):
        raise InputTypeError(f"`out` must be a directory path, got {type(out).__name__}")
    if key is None:
        from ..design.evaluation import design_key as key
    if evaluate is not None and not callable(evaluate):
        raise InputTypeError(f"`evaluate` must be callable, got {type(evaluate).__name__}")

    t0 = time.perf_counter()
    out = FsPath(out)
    out.mkdir(parents=True, exist_ok=True)
    designs = list(study.designs())
    settings = study.settings
    keys = [key(d, settings) for d in designs]
    factors = [_json_safe(dict(study.factor_values(d))) for d in designs]
    unique: dict[str, object] = {}
    for k, d in zip(keys, designs):
        unique.setdefault(k, d)

    store = Store(out)
    summary: dict = {}
    run_id = None
    try:
        store.set_plan(list(zip(keys, factors)))
        stored = {k: store.get(k) for k in unique}
        stored = {k: v for k, v in stored.items() if v is not None}
        todo = [k for k in unique
                if k not in stored or (retry_failed and stored[k]["status"] == "failed")]
        n_from_store = len(unique) - len(todo)
        failed_keys = {k for k, v in stored.items() if v["status"] == "failed" and k not in todo}
        requested, reason = backend, None
        if backend == "auto":
            backend, reason = choose_backend([unique[k] for k in todo], n_workers)
        run_id = store.begin_run(study=study.name, source=study.source, backend=backend,
                                 n_workers=n_workers if backend == "local" else None)
        summary = {
            "study": study.name, "source_sha256": source_hash(study.source),
            "rows": len(unique), "designs": len(designs), "computed": 0,
            "from_store": n_from_store, "failed": len(failed_keys), "seconds": 0.0,
            "evaluation_seconds": 0.0, "evaluation_cpu_seconds": 0.0,
            "store_seconds": 0.0, "startup_seconds": 0.0, "shutdown_seconds": 0.0,
            "tasks": None, "chunk_size": chunk_size, "chunks": None, "workers": None,
            "backend": backend, "backend_requested": requested, "backend_reason": reason,
            "n_workers": n_workers if backend == "local" else (1 if backend == "serial"
                                                               else None),
            "flexkin_version": version(), "started": store.runs()[-1]["started"],
            "ended": None, "status": "running", "store": str(store.path),
            "angle_factors": [f.name for f in getattr(study, "factors", ())
                              if getattr(f, "angle", False)],
        }
        bar = _Progress(len(unique), n_from_store, n_from_store, study.name, progress)
        state = {"failed": failed_keys}

        def record(k, res):
            """Store one finished evaluation (its own transaction) and count it."""
            ts = time.perf_counter()
            design_text = _design_json(unique[k])
            if res["status"] == "done":
                store.put(k, design=design_text, result=res["result"], status="done",
                          error=None, seconds=res["seconds"])
                state["failed"].discard(k)
            else:
                store.put(k, design=design_text, result=None, status="failed",
                          error=res["error"], seconds=res["seconds"])
                state["failed"].add(k)
            summary["store_seconds"] += time.perf_counter() - ts
            summary["computed"] += 1
            summary["evaluation_seconds"] += float(res["seconds"])
            summary["evaluation_cpu_seconds"] += float(res.get("cpu_seconds", 0.0))
            bar.step(res["status"] != "done")
            if res["status"] != "done":
                first = res["error"].splitlines()[0] if res["error"] else ""
                logger.warning("evaluation %s failed: %s", k[:12], first)
                if on_error == "abort":
                    raise StudyAborted(f"evaluation {k[:12]} of study {study.name!r} failed "
                                       f"(on_error='abort'): {first}", k)

        status = "interrupted"
        phases = summary["phases_s"] = {"prepare": time.perf_counter() - t0, "kernels": 0.0,
                                        "startup": 0.0, "evaluate": 0.0, "shutdown": 0.0,
                                        "refine": 0.0}
        try:
            if todo:
                te = time.perf_counter()
                if backend == "serial":
                    if before_serial is not None:
                        before_serial()
                        phases["kernels"] = time.perf_counter() - te
                        te = time.perf_counter()
                    for k in todo:
                        record(k, evaluate_task(unique[k], settings, evaluate))
                    phases["evaluate"] = time.perf_counter() - te
                else:
                    startup = {}
                    try:
                        summary["n_workers"] = _run_dask(
                            backend, n_workers, allowed_failures, todo, unique, settings,
                            evaluate, record, startup, warm=evaluate is None,
                            chunk_size=chunk_size)
                    finally:
                        summary["startup_seconds"] = startup.get("seconds")
                        summary["shutdown_seconds"] = startup.get("shutdown_seconds")
                        summary["tasks"] = startup.get("tasks")
                        summary["chunks"] = startup.get("chunks")
                        summary["workers"] = startup.get("workers")
                        phases["startup"] = startup.get("seconds") or 0.0
                        phases["shutdown"] = startup.get("shutdown_seconds") or 0.0
                        phases["evaluate"] = (time.perf_counter() - te - phases["startup"]
                                              - phases["shutdown"])
            if getattr(study, "refine", None) is not None:
                from .refine import refine_study
                tr = time.perf_counter()
                summary["refine"] = refine_study(study, store, evaluate=evaluate)
                _write_json(out / "refine.json", summary["refine"])
                phases["refine"] = time.perf_counter() - tr
            status = "done"
        except StudyAborted:
            status = "aborted"
            raise
        except Exception:
            status = "failed"
            raise
        finally:
            bar.close()
            summary["failed"] = len(state["failed"])
            summary["failures"] = _failures(store, state["failed"])
            summary["seconds"] = time.perf_counter() - t0
            summary["status"] = status
            store.end_run(run_id, status=status, summary=summary)
            summary["ended"] = store.runs()[-1]["ended"]
            _write_json(out / RUN_JSON, summary)
    except StudyAborted as e:
        e.summary = summary
        raise
    finally:
        store.close()
    if export:
        from .export import export as do_export
        do_export(out)
    return summary


def _failures(store, keys) -> list[dict]:
    rows = []
    for k in sorted(keys):
        got = store.get(k)
        err = (got or {}).get("error") or ""
        rows.append({"key": k, "error": err.splitlines()[0] if err else ""})
    return rows


def warm_worker() -> None:
    """Import the evaluator and what its first evaluation imports, and load the compiled
    kernels, in a worker (run on every worker before its first task, so that the start-up
    is timed apart and the first evaluation costs what the others do).

    Without pandas here (the metrics' tables: :func:`design.metrics.evaluate` builds a
    DataFrame), a worker's first evaluation imported it (with pyarrow): 2.05 s CPU against
    1.23 s for the same design evaluated again in the same process (15 Dec 2026, a loaded
    machine), most of the difference in imports."""
    import pandas  # noqa: F401
    import scipy.optimize  # noqa: F401

    from ..design import evaluation, metrics  # noqa: F401
    from .cli import load_kernels
    load_kernels(lambda message: None)


THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
               "NUMBA_NUM_THREADS")
"""The thread-count variables set to 1 in the local cluster's worker processes (each
worker has one core: a threaded BLAS or numba pool in it would oversubscribe the cores)."""


def worker_threads(dask_worker=None) -> dict:
    """What a worker process runs its evaluations with: its pid, its Dask threads, the
    thread-count variables of :data:`THREAD_VARS`, numba's thread count and the threads
    of the native thread pools (``threadpoolctl``, when installed).

    Parameters
    ----------
    dask_worker : distributed.Worker, optional
        The worker (``Client.run`` passes it); default: the worker running this task,
        if any.

    Returns
    -------
    dict
        ``{"pid", "nthreads", "env": {VAR: value or None}, "numba_threads",
        "threadpools": [{"api", "num_threads"}, ...] or None}``.
    """
    nthreads = None
    try:
        if dask_worker is None:
            from distributed import get_worker
            dask_worker = get_worker()
        nthreads = int(dask_worker.state.nthreads)
    except (ImportError, ValueError, AttributeError):
        pass
    numba_threads = None
    try:
        import numba
        numba_threads = int(numba.config.NUMBA_NUM_THREADS)
    except ImportError:
        pass
    pools = None
    try:
        from threadpoolctl import threadpool_info
        pools = [{"api": p.get("internal_api"), "num_threads": p.get("num_threads")}
                 for p in threadpool_info()]
    except ImportError:
        pass
    return {"pid": os.getpid(), "nthreads": nthreads,
            "env": {v: os.environ.get(v) for v in THREAD_VARS},
            "numba_threads": numba_threads, "threadpools": pools}


def evaluate_chunk(items, settings, evaluate=None, topic=None) -> list:
    """Evaluate the designs of one task (in a worker) one after the other.

    Parameters
    ----------
    items : list of (str, Design)
        The designs of the chunk with their keys, in order.
    settings, evaluate
        As :func:`evaluate_task`.
    topic : str, optional
        Each result is sent to the driver as soon as it is finished, as a Dask event
        ``{"key", "result"}`` on this topic (``Worker.log_event``), so that the driver
        stores it at once and a worker lost mid-chunk costs only the chunk's unfinished
        designs.

    Returns
    -------
    list of (str, dict)
        ``(key, evaluate_task result)`` for every design of the chunk, in order (the
        driver takes those it has not had as events).
    """
    worker = None
    if topic is not None:
        try:
            from distributed import get_worker
            worker = get_worker()
        except (ImportError, ValueError):
            worker = None
    out = []
    for k, design in items:
        res = evaluate_task(design, settings, evaluate)
        if worker is not None:
            worker.log_event(topic, {"key": k, "result": res})
        out.append((k, res))
    return out


CHUNK_MAX = 8
"""The largest number of designs the automatic chunking puts into one Dask task."""


def chunk_sizes(n: int, n_workers: int, chunk_size: int | None = None) -> list[int]:
    """How ``n`` designs are cut into Dask tasks for ``n_workers`` workers.

    With ``chunk_size`` every task but the last has that many designs. Without it
    (automatic), guided self-scheduling: each task takes ``ceil(R / (2 n_workers))``
    of the ``R`` designs still unassigned, at most :data:`CHUNK_MAX` -- large tasks
    first (few scheduler round trips), single designs at the end (no worker waits
    long for the last one).

    Parameters
    ----------
    n : int
        Designs to compute (>= 0).
    n_workers : int
        Workers (>= 1).
    chunk_size : int, optional
        Designs per task, an integer in [1, 1000].

    Returns
    -------
    list of int
        The task sizes in submission order (their sum is ``n``).
    """
    if chunk_size is not None:
        return [min(chunk_size, n - i) for i in range(0, n, chunk_size)]
    sizes, left = [], n
    while left > 0:
        c = max(1, min(CHUNK_MAX, -(-left // (2 * max(1, n_workers)))))
        sizes.append(c)
        left -= c
    return sizes


def _run_dask(backend, n_workers, allowed_failures, todo, unique, settings, evaluate,
              record, startup, warm=True, chunk_size=None) -> int | None:
    """Compute ``todo`` on Dask, calling ``record(key, result)`` as each finishes;
    ``startup`` gets ``seconds`` (starting or reaching the cluster and warming its
    workers), ``shutdown_seconds``, ``chunks`` (the task sizes first submitted), ``tasks`` (Dask tasks submitted, resubmissions
    included) and ``workers`` (:func:`worker_threads` of each worker at the start).

    The designs go out in chunks (:func:`chunk_sizes`); every design's result comes
    back as an event as soon as it is finished. A chunk lost with its worker: its
    finished designs are stored already, its running design (the first not yet
    returned) is counted as lost once, and the chunk's unfinished designs are
    submitted again, the lost one alone in its task; a design lost more than
    ``allowed_failures`` times is stored as failed (``KilledWorker``). On the local
    cluster the scheduler itself does not retry (``allowed-failures`` 0: the driver
    counts); a running scheduler keeps its own setting (a chunk it reruns recomputes
    its finished designs, which are stored once).

    Returns the number of workers used."""
    import queue
    import uuid

    import dask
    from distributed import Client, LocalCluster

    cluster = None
    client = None
    futures = {}
    t_start = time.perf_counter()
    topic = f"flexkin-results-{uuid.uuid4().hex}"
    events: queue.Queue = queue.Queue()
    done: set = set()
    lost: dict = {}
    config = {"distributed.scheduler.worker-saturation": 1.0}
    if backend == "local":
        # worker-saturation 1.0: a worker holds exactly as many tasks as it has threads
        # (the default 1.1 sends it one more, queued), so that a lost worker counts against
        # its running task only. allowed-failures 0: a lost chunk comes back at once and
        # the driver resubmits its unfinished designs (counting the running one)
        environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}) or {})
        environ.update({var: 1 for var in THREAD_VARS})
        config.update({"distributed.scheduler.allowed-failures": 0,
                       "distributed.nanny.pre-spawn-environ": environ})
    tasks = 0

    def submit(items):
        nonlocal tasks
        fut = client.submit(evaluate_chunk, items, settings, evaluate, topic,
                            key=f"flexkin-evaluation-{uuid.uuid4().hex}", pure=False)
        futures[fut.key] = (items, fut)
        fut.add_done_callback(lambda f: events.put(("task", f.key)))
        tasks += 1

    def take(k, res):
        if k in done:
            return
        done.add(k)
        record(k, res)

    with dask.config.set(config):
        try:
            if backend == "local":
                cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1,
                                       processes=True, dashboard_address=None,
                                       silence_logs=logging.ERROR)
                client = Client(cluster)
            else:
                try:
                    client = Client(backend, timeout="10s")
                except (OSError, TimeoutError, ValueError) as e:
                    raise InputError(f"cannot connect to the Dask scheduler at {backend!r}: "
                                     f"{e}") from None
            n_used = len(client.scheduler_info().get("workers", {})) or None
            if warm:
                from ._dask import WarmPlugin
                client.register_plugin(WarmPlugin(), name=WarmPlugin.name)
            startup["workers"] = sorted(client.run(worker_threads).values(),
                                        key=lambda w: w["pid"])
            client.subscribe_topic(topic, lambda event: events.put(("design", event[1])))
            startup["seconds"] = time.perf_counter() - t_start
            items = [(k, unique[k]) for k in todo]
            i = 0
            startup["chunks"] = chunk_sizes(len(items), n_used or n_workers, chunk_size)
            for size in startup["chunks"]:
                submit(items[i:i + size])
                i += size
            while futures:
                try:
                    kind, payload = events.get(timeout=0.5)
                except queue.Empty:
                    continue
                if kind == "design":
                    take(payload["key"], payload["result"])
                    continue
                if payload not in futures:
                    continue
                chunk, fut = futures.pop(payload)
                try:
                    results = fut.result()
                except Exception as e:  # noqa: BLE001  (KilledWorker: a lost chunk)
                    fut.release()
                    left = [(k, d) for k, d in chunk if k not in done]
                    if not left:
                        continue
                    (k0, d0), rest = left[0], left[1:]
                    lost[k0] = lost.get(k0, 0) + 1
                    if lost[k0] > allowed_failures:
                        msg = " ".join(str(e).split())
                        take(k0, {"status": "failed", "seconds": 0.0, "cpu_seconds": 0.0,
                                  "error": f"{type(e).__name__}: {msg} (the evaluation was "
                                           f"lost with its worker {lost[k0]} times)"})
                    else:
                        submit([(k0, d0)])
                    if rest:
                        submit(rest)
                    continue
                fut.release()
                for k, res in results:
                    take(k, res)
            return n_used
        finally:
            t_stop = time.perf_counter()
            if client is not None:
                if futures:
                    try:
                        client.cancel([f for _, f in futures.values()])
                    except Exception:  # noqa: BLE001  (closing down anyway)
                        pass
                try:
                    client.unsubscribe_topic(topic)
                except Exception:  # noqa: BLE001  (closing down anyway)
                    pass
                client.close()
            if cluster is not None:
                cluster.close()
            startup["tasks"] = tasks
            startup["shutdown_seconds"] = time.perf_counter() - t_stop
