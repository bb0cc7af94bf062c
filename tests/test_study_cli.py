"""``flexkin study`` end to end on a real model: resume after SIGKILL, Dask against
serial with a worker killed mid-run, bad input."""

import json
import os
import random
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from flexkin.studies.cli import main
from flexkin.studies.store import Store

# a small real study: the four-bar (crank-rocker family) at N crank lengths, every metric
# of the evaluator on its input path; some 0.1 s per design on a quiet machine, so N = 36
# leaves seconds of work after the first stored rows: the kills below land mid-run
FOUR_BAR = """\
[study]
name = "four_bar_cranks"
model = "four-bar"

[factors.a]
range = [1.0, 2.75]
n = 36
"""
N = 36


@pytest.fixture(scope="module")
def study_file(tmp_path_factory):
    f = tmp_path_factory.mktemp("study") / "four_bar.toml"
    f.write_text(FOUR_BAR)
    return f


@pytest.fixture(scope="module")
def ref(study_file):
    """The uninterrupted serial run of the study (its directory)."""
    out = study_file.parent / "ref"
    assert _study([study_file, "--serial", "--out", out]) == 0
    return out


def _study(args):
    return main(["study", *map(str, args), "-q"])


def _wait_for_rows(out, n, timeout=120.0, proc=None):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc is not None and proc.poll() is not None:
            return -1
        if (out / "store.sqlite").exists():
            try:
                with Store(out) as st:
                    k = len(st)
            except Exception:  # noqa: BLE001  (the writer is creating the file)
                k = 0
            if k >= n:
                return k
        time.sleep(0.02)
    return -1


def test_resume_after_sigkill(study_file, ref, tmp_path):
    """A study killed by SIGKILL at a random moment after its first stored row, then run
    again: the same table as an uninterrupted run, no finished row recomputed, a sound
    store."""
    ref_run = json.loads((ref / "run.json").read_text())
    assert (ref_run["rows"], ref_run["computed"], ref_run["failed"]) == (N, N, 0)

    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "flexkin.studies.cli", "study",
                             str(study_file), "--serial", "--out", str(out), "-q"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    # the random moment: after k stored rows (k in 1..6 of N), plus up to 0.1 s, so that
    # the kill lands inside an evaluation or a write, never after the last row
    seed = int(time.time() * 1e3) % 100000
    rng = random.Random(seed)
    k = rng.randint(1, 6)
    try:
        assert _wait_for_rows(out, k, proc=proc) >= k, proc.stderr.read() if \
            proc.poll() is not None else "no row stored in time"
        time.sleep(rng.uniform(0.0, 0.1))
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    with Store(out) as st:
        stored = len(st)
        assert st.integrity_check() == "ok"
        assert st.runs()[-1]["status"] == "running", f"seed {seed}"   # killed mid-run
    assert k <= stored < N, f"seed {seed}"
    assert _study([study_file, "--serial", "--out", out]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["rows"] == N and run["computed"] + run["from_store"] == N
    assert run["from_store"] >= stored and run["computed"] == N - stored
    assert (out / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()
    assert (out / "ranking.csv").read_bytes() == (ref / "ranking.csv").read_bytes()
    with Store(out) as st:
        assert st.integrity_check() == "ok"
        assert len(st) == N


def test_dask_cluster_with_a_worker_killed_gives_the_serial_table(study_file, ref, tmp_path):
    """The study on a 2-worker cluster (``--scheduler``), one worker SIGKILLed once the
    first rows are stored: every row, the same table as ``--serial``."""
    import dask
    from distributed import Client, LocalCluster

    out = tmp_path / "dask"
    codes = []
    with dask.config.set({"distributed.scheduler.allowed-failures": 3}):
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            t = threading.Thread(target=lambda: codes.append(_study(
                [study_file, "--scheduler", cluster.scheduler_address, "--out", out])))
            t.start()
            stored = _wait_for_rows(out, 1)
            victim = sorted(client.run(os.getpid).values())[0]
            os.kill(victim, signal.SIGKILL)
            with Store(out) as st:
                stored_at_kill = len(st)
            t.join(180)
            assert not t.is_alive()
            assert victim not in client.run(os.getpid).values()
    assert codes == [0] and 1 <= stored <= stored_at_kill < N   # killed mid-run
    run = json.loads((out / "run.json").read_text())
    assert (run["rows"], run["computed"], run["failed"]) == (N, N, 0)
    assert run["backend"].startswith("tcp://")
    for name in ("results.csv", "ranking.csv", "results.md"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name


def test_chunk_size_sets_the_tasks_and_is_recorded(study_file, ref, tmp_path):
    """``--chunk-size 12`` on a one-worker cluster: the 36 designs go out as 3 tasks of 12,
    run.json records the option and the task sizes, and the table is the serial one."""
    from distributed import Client, LocalCluster

    out = tmp_path / "chunks"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster):
        assert _study([study_file, "--scheduler", cluster.scheduler_address,
                       "--chunk-size", "12", "--out", out]) == 0
    run = json.loads((out / "run.json").read_text())
    assert (run["chunk_size"], run["chunks"], run["tasks"]) == (12, [12, 12, 12], 3)
    assert (run["computed"], run["failed"]) == (N, 0)
    assert (out / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()
    ser = json.loads((ref / "run.json").read_text())
    assert (ser["chunk_size"], ser["chunks"]) == (None, None)     # serial: no tasks


def test_help_documents_chunk_size_and_the_automatic_backend(capsys):
    from flexkin.studies import runner
    from flexkin.studies.study_cli import HELP_AUTO_MIN

    assert HELP_AUTO_MIN == (runner.AUTO_MIN_DESIGNS, runner.AUTO_MIN_WORKSPACE_DESIGNS)
    assert main(["study", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert (f"at least {HELP_AUTO_MIN[0]} designs to compute, or {HELP_AUTO_MIN[1]} that ask "
            f"for workspace metrics") in text
    assert "--workers N: a local cluster of N processes whatever the size" in text
    assert "--chunk-size N designs per Dask task, an integer in [1, 1000]" in text
    assert "run.json records chunk_size and the task sizes, chunks" in text


@pytest.mark.slow  # some 20 s: a cluster of fresh worker processes (also run in the tests
# of the runner on a study double, and by the test above through --scheduler)
def test_local_cluster_backend_gives_the_serial_table(study_file, ref, tmp_path):
    ser, loc = ref, tmp_path / "local"
    assert _study([study_file, "--workers", "2", "--out", loc]) == 0
    run = json.loads((loc / "run.json").read_text())
    assert (run["backend"], run["n_workers"], run["computed"]) == ("local", 2, N)
    assert (loc / "results.csv").read_bytes() == (ser / "results.csv").read_bytes()


@pytest.mark.parametrize("args, message", [
    (["nope.toml"], "study FILE 'nope.toml' is neither a file nor a bundled study"),
    (["STUDY", "--workers", "0"], r"--workers must be an integer in \[1, 64\], got 0"),
    (["STUDY", "--workers", "two"], r"--workers must be an integer in \[1, 64\], got 'two'"),
    (["STUDY", "--serial", "--scheduler", "tcp://h:1"], "not allowed with argument"),
    (["STUDY", "--scheduler", "nowhere"], "--scheduler must be a Dask scheduler address"),
    (["STUDY", "--on-error", "ignore"], "invalid choice: 'ignore'"),
    (["STUDY", "--chunk-size", "0"], r"--chunk-size must be an integer in \[1, 1000\], got 0"),
    (["STUDY", "--chunk-size", "1e3"],
     r"--chunk-size must be an integer in \[1, 1000\], got '1e3'"),
    (["STUDY", "--serial", "--chunk-size", "2"], "--chunk-size applies to the Dask backends"),
    (["BAD"], r"unknown key `study.colour` \(allowed in `study`: name, model"),
    (["BAD_METRIC"], r"`study.metrics.*'speed'.*amplification"),
])
def test_bad_input_exit_2_one_line(study_file, tmp_path, capsys, args, message):
    bad = tmp_path / "bad.toml"
    bad.write_text(FOUR_BAR.replace('model = "four-bar"', 'model = "four-bar"\ncolour = 1'))
    bad_metric = tmp_path / "bad_metric.toml"
    bad_metric.write_text(FOUR_BAR.replace('model = "four-bar"',
                                           'model = "four-bar"\nmetrics = ["speed"]'))
    files = {"STUDY": study_file, "BAD": bad, "BAD_METRIC": bad_metric}
    args = [str(files.get(a, a)) for a in args]
    out = tmp_path / "out"
    assert main(["study", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("flexkin study: error: ")
    assert re.search(message, err), err
    assert not out.exists()                       # nothing created before the check


def test_out_is_checked_before_computing(study_file, tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("x")
    assert main(["study", str(study_file), "--serial", "--out", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists and is not a directory" in err


def test_store_of_another_version_is_refused(study_file, tmp_path, capsys):
    out = tmp_path / "old"
    out.mkdir()
    Store(out, version="0.0.1").close()
    assert main(["study", str(study_file), "--serial", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "written by flexkin 0.0.1" in err


def test_help_names_the_bundled_studies_without_importing_numba(capsys):
    import subprocess as sp

    from flexkin.studies.spec import BUNDLED, DEFAULT_STUDY
    from flexkin.studies.study_cli import HELP_DEFAULT_STUDY

    assert HELP_DEFAULT_STUDY == DEFAULT_STUDY
    code = ("import sys, contextlib, io\n"
            "from flexkin.studies.cli import main\n"
            "buf = io.StringIO()\n"
            "with contextlib.redirect_stdout(buf):\n"
            "    rc = main(['study', '--help'])\n"
            "print(rc, 'numba' in sys.modules, ' '.join(buf.getvalue().split()))\n")
    proc = sp.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    rc, numba, text = proc.stdout.split(" ", 2)
    assert (rc, numba) == ("0", "False"), proc.stderr
    assert f"bundled study ({', '.join(sorted(BUNDLED))})" in text
    assert f"omitted: the bundled '{DEFAULT_STUDY}'" in text


OPTIMISE = """\
[study]
name = "four_bar_optimise"
model = "four-bar"
metrics = ["amplification", "working_lam", "feasible"]

[params]
a = 2.0
b = 7.0
d = 6.0

[factors.w]
target = "paths.0.work"
range = [-0.6, 0.9]
n = 3

[[paths]]
name = "input"
work = 0.0

[optimise]
algorithm = "COBYLA"
variables = ["w"]
objective = {metric = "amplification", sense = "min"}
constraints = [{metric = "feasible", op = ">=", value = 1}]
max_evals = 12
"""


def test_optimise_block_runs_on_the_store_and_replays(tmp_path, capsys):
    f = tmp_path / "opt.toml"
    f.write_text(OPTIMISE)
    out = tmp_path / "opt"
    assert main(["study", str(f), "--serial", "--out", str(out), "-q"]) == 0
    assert "optimise t4: rank 1, COBYLA" in capsys.readouterr().out
    first = json.loads((out / "optimise.json").read_text())
    (best,) = first["combinations"][0]["runs"]
    assert best["n_evals"] >= 2 and best["feasible"]
    # every evaluation of the optimiser is in the store, its history too
    with Store(out) as st:
        (run,) = st.history_runs()
        hist = st.history(run)
        assert len(hist) == best["n_evals"] and all(st.get(h["key"]) for h in hist)
        # the reported optimum is the best feasible point of the history (minimised)
        feas = [h for h in hist if h["feasible"]]
        b = min(feas, key=lambda h: h["values"]["amplification"])
        assert (b["x"] == best["x"] and
                b["values"]["amplification"] == best["objective"]["value"])
    # run again: the design of experiment and the optimisation come from the store
    assert main(["study", str(f), "--serial", "--out", str(out), "-q"]) == 0
    again = json.loads((out / "optimise.json").read_text())
    (best2,) = again["combinations"][0]["runs"]
    assert best2["n_computed"] == 0 and best2["cache_hits"] == best["n_evals"]
    assert best2["x"] == best["x"]
    assert json.loads((out / "run.json").read_text())["computed"] == 0
    report = (out / "report.md").read_text()
    assert "COBYLA: minimise `amplification` over w subject to feasible >= 1." in report


# some 10-30 s: not slow-marked, the README's quick start is tested in the default run
def test_main_job_runs_the_bundled_default_study(tmp_path):
    """The README's main job: ``flexkin study --out DIR`` (the console script, the bundled
    default study of 3 designs: serial, the automatic backend's choice below 8 designs)
    writes the store, the tables, the report and figures, and records its timings."""
    import shutil

    from flexkin.studies.spec import BUNDLED, DEFAULT_STUDY, load_study

    exe = shutil.which("flexkin") or pytest.skip("the flexkin console script is not installed")
    out = tmp_path / "main"
    proc = subprocess.run([exe, "study", "--out", str(out)], capture_output=True, text=True,
                          timeout=900)
    assert proc.returncode == 0, proc.stderr
    assert f"study {DEFAULT_STUDY}" in proc.stdout
    run = json.loads((out / "run.json").read_text())
    n = len(load_study(BUNDLED[DEFAULT_STUDY]).designs())
    assert (run["backend"], run["rows"], run["computed"], run["failed"]) == ("serial", n, n, 0)
    assert run["backend_requested"] == "auto" and f"{n} designs to compute" in \
        run["backend_reason"]
    t, ph = run["timings_s"], run["phases_s"]
    assert {"load", "run", "tables", "figures", "report", "total"} <= set(t)
    assert sum(ph.values()) <= run["seconds"] * (1 + 1e-9) and run["seconds"] <= t["run"]
    assert t["load"] + t["run"] + t["tables"] + t["figures"] + t["report"] <= t["total"]
    assert run["evaluation_seconds"] <= ph["evaluate"] * (1 + 1e-9) + 1e-9
    for name in ("store.sqlite", "results.csv", "results.parquet", "results.md",
                 "results.tex", "ranking.csv", "ranking.md", "ranking.tex", "report.md"):
        assert (out / name).stat().st_size > 0, name
    figs = sorted(p.name for p in out.glob("fig_*.png"))
    assert "fig_amplification_vs_alpha.png" in figs
    report = (out / "report.md").read_text()
    assert all(f"![{p[:-4]}]({p})" in report for p in figs)
    # the README's numbers: at alpha = 90 deg the all-first choice ranks first, its
    # amplification 1 / |dt1/dz| at z = 5 from a central difference of the Appendix B closed
    # form, over the stroke [0, L = R sqrt 2]; every other choice is 1 / max(|dt1/dz|, |dt2/dz|)
    import math

    import pandas as pd

    from flexkin.models.three_us import screw_motion_branches

    R, alpha, h, z = 10.0, math.pi / 2, 1e-4, 5.0
    (a1, a2), (b1, b2) = (screw_motion_branches(z + h, R, alpha)["plus_zero"],
                          screw_motion_branches(z - h, R, alpha)["plus_zero"])
    d1, d2 = abs(a1 - b1) / (2 * h), abs(a2 - b2) / (2 * h)
    res = pd.read_csv(out / "results.csv")
    at90 = res[np.isclose(res["alpha"], alpha)].set_index("actuation")
    assert len(at90) == 8
    assert at90.loc["t11,t12,t13", "amplification"] == pytest.approx(1 / d1, rel=1e-6)
    assert at90.loc["t11,t12,t13", "rank"] == 1
    assert at90.loc["t11,t12,t13", "stroke_hi"] == pytest.approx(R * math.sqrt(2), rel=1e-10)
    others = at90.drop(index="t11,t12,t13")
    assert np.allclose(others["amplification"], 1 / max(d1, d2), rtol=1e-6)
    assert (others["rank"] > 1).all()


FAILING = """\
[study]
name = "four_bar_unreachable"
model = "four-bar"

[params]
a = 2.0
b = 7.0
c = 9.0
d = 6.0

[factors.w]
target = "paths.0.work"
levels = [0.0, 3.0, 0.5]

[[paths]]
name = "input"
"""


def test_failed_evaluations_continue_or_abort(tmp_path, capsys):
    """A working value the start configuration does not reach (w = 3: the crank angle
    of this crank-rocker's start branch stays in about [-5.05, 1.23]) fails its
    evaluation: stored as failed, the others computed, exit 0 with a warning; with
    --on-error abort the study stops with exit 1."""
    f = tmp_path / "fail.toml"
    f.write_text(FAILING)
    out = tmp_path / "continue"
    assert main(["study", str(f), "--serial", "--out", str(out), "-q"]) == 0
    err = capsys.readouterr().err
    assert "1 evaluation(s) failed" in err and "is not reached by the start" in err
    run = json.loads((out / "run.json").read_text())
    assert (run["computed"], run["failed"]) == (3, 1)
    fails = (out / "failures.csv").read_text()
    assert ",3.0," in fails and "InputError: `work` = 3 is not reached" in fails
    out2 = tmp_path / "abort"
    assert main(["study", str(f), "--serial", "--on-error", "abort", "--out", str(out2),
                 "-q"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("flexkin study: error: evaluation ") and "on_error='abort'" \
        in err[-1] and "the finished evaluations are stored" in err[-1]
    run = json.loads((out2 / "run.json").read_text())
    assert (run["status"], run["computed"], run["failed"]) == ("aborted", 2, 1)
