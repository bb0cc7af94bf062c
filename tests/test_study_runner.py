"""Running a study (studies/runner.py) on a study double with known results: the store is
the truth, failures are stored and counted, a worker killed mid-run costs nothing."""

import json
import re
import os
import signal
import threading
import time

import pandas as pd
import pytest

import _study_doubles as D
from flexkin.errors import InputError
from flexkin.studies.runner import (AUTO_MIN_DESIGNS, AUTO_MIN_WORKSPACE_DESIGNS, CHUNK_MAX,
                                     THREAD_VARS, StudyAborted, choose_backend, chunk_sizes,
                                     run_study)
from flexkin.studies.store import Store


def _run(study, out, **kw):
    kw.setdefault("backend", "serial")
    kw.setdefault("key", D.key)
    kw.setdefault("progress", False)
    return run_study(study, out, evaluate=D.evaluate, **kw)


def _expected(xs, fail_at=()):
    """The results table in closed form (module notes of _study_doubles)."""
    rows = []
    for i, x in enumerate(xs):
        if x in fail_at:
            rows.append({"design": i, "x": float(x), "actuation": None, "path": None,
                         "y": None, "ok": None, "status": "failed"})
            continue
        for j, a in enumerate(("a", "b")):
            rows.append({"design": i, "x": float(x), "actuation": a, "path": "p",
                         "y": float(x) * (j + 1), "ok": j == 0, "status": "done"})
    return rows


def _table(out):
    df = pd.read_csv(out / "results.csv", keep_default_na=False, na_values=[""])
    return [{k: (None if isinstance(v, float) and v != v else v) for k, v in r.items()}
            for r in df.to_dict("records")]


def test_serial_run_then_resume_from_the_store(tmp_path):
    xs = (0.5, 1.0, 2.0)
    s1 = _run(D.Study(xs), tmp_path)
    assert (s1["rows"], s1["computed"], s1["from_store"], s1["failed"]) == (3, 3, 0, 0)
    assert _table(tmp_path) == _expected(xs)
    on_disk = json.loads((tmp_path / "run.json").read_text())
    assert on_disk["computed"] == 3 and on_disk["backend"] == "serial"
    assert on_disk["status"] == "done" and on_disk["flexkin_version"]
    # a larger study in the same directory: the three stored designs are not recomputed
    xs2 = (0.5, 1.0, 2.0, 3.0, 1.0)            # the repeated design shares its evaluation
    s2 = _run(D.Study(xs2), tmp_path)
    assert (s2["rows"], s2["designs"], s2["computed"], s2["from_store"]) == (4, 5, 1, 3)
    assert _table(tmp_path) == _expected(xs2)
    ranking = pd.read_csv(tmp_path / "ranking.csv")
    assert ranking[ranking["rank"] == 1]["actuation"].tolist() == ["b"] * 5
    with Store(tmp_path) as st:
        assert [r["status"] for r in st.runs()] == ["done", "done"]
        assert st.integrity_check() == "ok"
    report = (tmp_path / "report.md").read_text()
    assert "| 3 | 3 | 0 | 0 |" not in report and "| 4 | 1 | 3 | 0 |" in report  # the last
    assert re.search(r"\| 1 \| [0-9TZ:-]+ \| serial \| 3 \| 0 \| 0 \|", report)
    assert re.search(r"\| 2 \| [0-9TZ:-]+ \| serial \| 1 \| 3 \| 0 \|", report)


def test_failed_evaluation_is_stored_and_the_others_go_on(tmp_path):
    xs = (1.0, 2.0, 3.0)
    s = _run(D.Study(xs, fail_at=(2.0,)), tmp_path)
    assert (s["computed"], s["failed"]) == (3, 1)
    assert "fails on purpose" in s["failures"][0]["error"]
    assert _table(tmp_path) == _expected(xs, fail_at=(2.0,))
    with Store(tmp_path) as st:
        (k,) = st.keys("failed")
        err = st.get(k)["error"]
    assert err.startswith("ValueError: design x = 2.0 fails on purpose")
    assert "Traceback" in err                      # the worker's traceback is kept
    fails = pd.read_csv(tmp_path / "failures.csv")
    assert fails["design"].tolist() == [1]
    # taken from the store as failed, not recomputed ...
    s = _run(D.Study(xs, fail_at=(2.0,)), tmp_path)
    assert (s["computed"], s["from_store"], s["failed"]) == (0, 3, 1)
    # ... unless --retry-failed: a transient failure (the same key, now the evaluation
    # succeeds) is recomputed, and only it
    s = _run(D.Study(xs), tmp_path, retry_failed=True, key=lambda d, st: D.key(
        D.Design(d.x, d.delay, d.x == 2.0), st))
    assert (s["computed"], s["from_store"], s["failed"]) == (1, 2, 0)
    assert not (tmp_path / "failures.csv").exists()


def test_on_error_abort_keeps_the_finished_rows(tmp_path):
    with pytest.raises(StudyAborted, match="fails on purpose") as info:
        _run(D.Study((1.0, 2.0, 3.0), fail_at=(2.0,)), tmp_path, on_error="abort")
    assert info.value.summary["computed"] == 2 and info.value.summary["status"] == "aborted"
    with Store(tmp_path) as st:
        assert len(st.keys("done")) == 1 and len(st.keys("failed")) == 1
        assert st.runs()[-1]["status"] == "aborted"


def test_ctrl_c_keeps_the_stored_rows_and_records_the_run(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        _run(D.Study((1.0, 2.0, 3.0), interrupt_at=(3.0,)), tmp_path)
    run = json.loads((tmp_path / "run.json").read_text())
    assert (run["status"], run["computed"], run["rows"]) == ("interrupted", 2, 3)
    with Store(tmp_path) as st:
        assert len(st.keys("done")) == 2 and st.runs()[-1]["status"] == "interrupted"
    s = _run(D.Study((1.0, 2.0, 3.0)), tmp_path)           # resumed: one row left
    assert (s["computed"], s["from_store"]) == (1, 2)
    assert _table(tmp_path) == _expected((1.0, 2.0, 3.0))


@pytest.mark.parametrize("kw, match", [
    ({"backend": "cluster"}, "`backend` must be 'local', 'serial', 'auto' or a Dask "
                             "scheduler"),
    ({"n_workers": 0}, r"`n_workers` must be an integer in \[1, 64\], got 0"),
    ({"on_error": "ignore"}, "`on_error` must be one of continue, abort, got 'ignore'"),
])
def test_bad_arguments(tmp_path, kw, match):
    with pytest.raises(InputError, match=match):
        _run(D.Study((1.0,)), tmp_path / "o", **kw)
    assert not (tmp_path / "o").exists()          # checked before anything is written


def test_local_cluster_gives_the_serial_table(tmp_path):
    xs = (0.25, 0.5, 1.0, 4.0, 8.0, 2.0)
    _run(D.Study(xs, fail_at=(4.0,)), tmp_path / "serial")
    s = _run(D.Study(xs, fail_at=(4.0,)), tmp_path / "local", backend="local", n_workers=2)
    assert (s["computed"], s["failed"], s["n_workers"]) == (6, 1, 2)
    # chunks of 2, 1, 1, 1, 1 (guided: ceil(6/4), ceil(4/4), ...): 5 tasks for 6 designs
    assert s["tasks"] == len(chunk_sizes(6, 2)) == 5
    assert (s["chunk_size"], s["chunks"]) == (None, [2, 1, 1, 1, 1])
    # every worker runs one thread, with the thread-count variables at 1
    assert len(s["workers"]) == 2
    for w in s["workers"]:
        assert w["nthreads"] == 1, w
        assert all(w["env"][v] == "1" for v in THREAD_VARS), w
        assert w["numba_threads"] == 1, w
    for name in ("results.csv", "ranking.csv", "results.md", "results.tex"):
        assert (tmp_path / "serial" / name).read_bytes() == \
            (tmp_path / "local" / name).read_bytes(), name


@pytest.mark.slow  # the same on the real evaluator: tests/test_study_cli.py
def test_a_worker_killed_mid_run_costs_only_its_task(tmp_path):
    """The study on a 2-worker cluster; one worker process is SIGKILLed once rows are
    being stored: the study completes with every row, identical to a serial run."""
    import dask
    from distributed import Client, LocalCluster

    xs = tuple(float(i) for i in range(12))
    study = D.Study(xs, delay=0.4)
    with dask.config.set({"distributed.scheduler.allowed-failures": 3}):
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            result = {}
            out = tmp_path / "dask"
            t = threading.Thread(target=lambda: result.update(
                _run(study, out, backend=cluster.scheduler_address)))
            t.start()
            t0 = time.monotonic()
            while time.monotonic() - t0 < 60:      # wait for a stored row
                if (out / "store.sqlite").exists():
                    with Store(out) as st:
                        if len(st) >= 1:
                            break
                time.sleep(0.05)
            pids = client.run(os.getpid)
            victim = sorted(pids.values())[0]
            os.kill(victim, signal.SIGKILL)
            with Store(out) as st:
                stored_at_kill = len(st)
            t.join(120)
            assert not t.is_alive()
            assert victim not in client.run(os.getpid).values()   # the worker did die
    assert stored_at_kill < 12, "the kill came after the end of the run"
    assert result["rows"] == 12 and result["failed"] == 0
    assert result["computed"] == 12
    _run(study.__class__(xs), tmp_path / "serial")
    assert _table(out) == _expected(xs) == _table(tmp_path / "serial")


def test_progress_bar_shows_rows_store_failures_and_time_left(tmp_path, monkeypatch):
    import io

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    _run(D.Study((1.0, 2.0), delay=0.05), tmp_path)         # two rows in the store
    err = Terminal()
    monkeypatch.setattr("sys.stderr", err)
    _run(D.Study((1.0, 2.0, 3.0, 4.0), fail_at=(4.0,), delay=0.05), tmp_path,
         progress=True, export=False)
    frames = [f for f in err.getvalue().split("\r") if f.strip()]
    last = [f for f in frames if "4/4" in f][-1]
    # rows done of the total, the elapsed<remaining time, rows from the store, failures
    assert re.search(r"double: 100%.*4/4 \[\d\d:\d\d<\d\d:\d\d", last), last
    assert "from store 2, failed 1" in last
    assert any("2/4" in f for f in frames)                  # it starts at the stored rows


@pytest.mark.slow  # worker processes killed and restarted: some 20 s
def test_a_task_that_kills_every_worker_is_stored_as_failed(tmp_path):
    """A design whose evaluation takes its worker down each time: after
    ``allowed_failures + 1`` lost workers Dask gives up on it (KilledWorker), the row is
    stored as failed, and every other row is computed."""
    xs = (1.0, -1.0, 2.0, 3.0)
    s = _run(D.Study(xs), tmp_path, backend="local", n_workers=2, allowed_failures=1)
    assert (s["rows"], s["computed"], s["failed"]) == (4, 4, 1)
    assert "KilledWorker" in s["failures"][0]["error"]
    assert _table(tmp_path) == _expected(xs, fail_at=(-1.0,))


@pytest.mark.parametrize("n, w", [(0, 2), (1, 2), (6, 2), (16, 2), (100, 2), (1000, 3), (7, 1)])
def test_chunk_sizes_cover_the_designs_largest_first_single_at_the_end(n, w):
    sizes = chunk_sizes(n, w)
    assert sum(sizes) == n and all(1 <= c <= CHUNK_MAX for c in sizes)
    assert sizes == sorted(sizes, reverse=True)
    left = n
    for c in sizes:                 # each takes ceil(left / (2 w)) of those left, capped
        assert c == min(CHUNK_MAX, -(-left // (2 * w)))
        left -= c
    if n:
        assert sizes[-1] == 1                      # no worker waits on a large last chunk
    assert chunk_sizes(7, 2, chunk_size=3) == [3, 3, 1]


def test_bad_chunk_size(tmp_path):
    with pytest.raises(InputError, match=r"`chunk_size` must be None \(automatic\) or an "
                                         r"integer in \[1, 1000\], got 0"):
        _run(D.Study((1.0,)), tmp_path / "o", chunk_size=0)


def test_a_chunk_stores_each_design_as_it_finishes(tmp_path):
    """One task of 4 designs on one worker: the first rows are in the store while the
    chunk is still running (each result comes back as an event), not all at its end."""
    xs = (1.0, 2.0, 3.0, 4.0)
    study = D.Study(xs, delay=0.6)
    out = tmp_path / "one_chunk"
    result = {}
    t = threading.Thread(target=lambda: result.update(
        _run(study, out, backend="local", n_workers=1, chunk_size=4)))
    t.start()
    seen = set()
    t0 = time.monotonic()
    while t.is_alive() and time.monotonic() - t0 < 120:
        if (out / "store.sqlite").exists():
            with Store(out) as st:
                seen.add(len(st))
        time.sleep(0.05)
    t.join(120)
    assert result["tasks"] == 1 and result["computed"] == 4
    assert (result["chunk_size"], result["chunks"]) == (4, [4])
    assert {1, 2, 3} <= seen, seen          # rows 1, 2 and 3 stored before the chunk ended
    assert _table(out) == _expected(xs)


class _Asks:
    """A design asking for the metrics ``requested`` (as Design.requested)."""

    def __init__(self, *metrics):
        self.requested = metrics


@pytest.mark.parametrize("designs, workers, backend", [
    ([_Asks("amplification")] * (AUTO_MIN_DESIGNS - 1), 2, "serial"),
    ([_Asks("amplification")] * AUTO_MIN_DESIGNS, 2, "local"),
    ([_Asks("amplification")] * 100, 1, "serial"),          # one worker: nothing to gain
    ([_Asks("workspace_volume")] * (AUTO_MIN_WORKSPACE_DESIGNS - 1), 2, "serial"),
    ([_Asks("amplification", "lower_part_share")] * AUTO_MIN_WORKSPACE_DESIGNS, 2, "local"),
    ([], 2, "serial"),
    ([D.Design(1.0)] * AUTO_MIN_DESIGNS, 4, "local"),        # no `requested`: per-row cost
])
def test_auto_backend_starts_a_cluster_only_for_a_study_that_repays_it(designs, workers,
                                                                       backend):
    got, reason = choose_backend(designs, workers)
    assert got == backend and reason
    assert (str(len(designs)) if workers >= 2 else "1 worker") in reason


def test_auto_backend_runs_a_small_study_serially_and_says_why(tmp_path):
    calls = []
    s = _run(D.Study((1.0, 2.0, 3.0)), tmp_path / "auto", backend="auto",
             before_serial=lambda: calls.append(1))
    assert (s["backend"], s["backend_requested"], s["computed"]) == ("serial", "auto", 3)
    assert "3 designs to compute, fewer than 8" in s["backend_reason"]
    assert calls == [1]                                     # the kernels hook, once
    assert set(s["phases_s"]) == {"prepare", "kernels", "startup", "evaluate", "shutdown",
                                  "refine"}
    assert s["phases_s"]["startup"] == 0.0 and s["phases_s"]["evaluate"] <= s["seconds"]
    assert _table(tmp_path / "auto") == _expected((1.0, 2.0, 3.0))
    # explicit backends record no reason; nothing to compute: no hook
    again = _run(D.Study((1.0, 2.0, 3.0)), tmp_path / "auto", backend="auto",
                 before_serial=lambda: calls.append(2))
    assert again["computed"] == 0 and calls == [1]
    ser = _run(D.Study((1.0,)), tmp_path / "ser")
    assert (ser["backend_requested"], ser["backend_reason"]) == ("serial", None)


def test_warm_worker_imports_what_the_first_evaluation_needs():
    """A worker warmed by the plugin does not pay pandas' import (the metrics' tables) in
    its first evaluation: warm_worker imports it with the evaluator (a fresh process)."""
    import subprocess
    import sys

    code = ("import sys\n"
            "from flexkin.studies.runner import warm_worker\n"
            "warm_worker()\n"
            "print(*(m in sys.modules for m in ('pandas', 'scipy.optimize', "
            "'flexkin.design.metrics', 'flexkin.design.evaluation')))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["True"] * 4, proc.stdout
