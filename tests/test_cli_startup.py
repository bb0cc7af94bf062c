"""What a run of the ``flexkin`` command line costs besides the computation: the modules
it imports, the first-run compile notice, and the time split it records."""

import contextlib
import io
import json
import os
import subprocess
import sys

from flexkin.studies import cli
from flexkin.studies.cli import main


def run(argv):
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = main(argv)
    return rc, so.getvalue(), se.getvalue()


# --- the first-run compile notice -----------------------------------------------------------
def test_compile_notice_when_the_cache_is_cold(monkeypatch):
    told = []
    monkeypatch.setattr(cli, "kernels_cached", lambda: False)
    cli.load_kernels(told.append)
    assert told == [cli.COMPILE_NOTICE]
    assert cli.COMPILE_NOTICE.startswith("compiling numerical kernels, first run only")


def test_no_compile_notice_when_compiled():
    cli.load_kernels(lambda m: None)  # compiled or loaded in this process by now
    assert cli.kernels_cached() is True
    told = []
    cli.load_kernels(told.append)
    assert told == []


def test_cold_cache_is_detected_in_a_fresh_cache_dir(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "empty"))
    proc = subprocess.run([sys.executable, "-c",
                           "from flexkin.studies.cli import kernels_cached; "
                           "print(kernels_cached())"],
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"


def test_compile_notice_printed_once_on_stderr(tmp_path, monkeypatch):
    monkeypatch.setattr(cli, "kernels_cached", lambda: False)
    rc, stdout, stderr = run(["trace", "--max-steps", "2", "--no-png", "--out", str(tmp_path)])
    assert rc == 0, stderr
    assert stderr == f"flexkin trace: {cli.COMPILE_NOTICE}\n"
    rc, stdout, stderr = run(["trace", "--max-steps", "2", "--no-png", "--quiet",
                              "--out", str(tmp_path)])
    assert rc == 0 and stderr == ""


# --- imports ------------------------------------------------------------------------------
def test_no_pandas_no_matplotlib_without_figures(tmp_path):
    """pandas was imported only to write one CSV; matplotlib is for the figures only."""
    code = ("import sys\n"
            "from flexkin.studies.cli import main\n"
            f"rc = main(['diagram', '--no-png', '--max-branches', '2', '--quiet', "
            f"'--out', {str(tmp_path)!r}])\n"
            "print(rc, 'pandas' in sys.modules, 'matplotlib' in sys.modules)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[-1].split() == ["0", "False", "False"]
    # the CSV written with the csv module reads back as before
    header = (tmp_path / "diagram.csv").read_text().splitlines()[0]
    assert header == "branch,kind,s,t11,t21,t12,t22,t13,t23,z"


def test_help_imports_neither_numba_nor_matplotlib():
    """A guard (this held before): ``--help`` stays fast."""
    code = ("import sys, contextlib, io\n"
            "from flexkin.studies.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    rc = main(['diagram', '--help'])\n"
            "print(rc, 'numba' in sys.modules, 'matplotlib' in sys.modules)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["0", "False", "False"]


# --- the time split ----------------------------------------------------------------------------
def test_time_split_in_summary_and_record(tmp_path):
    rc, stdout, stderr = run(["diagram", "--max-branches", "2", "--no-png",
                              "--out", str(tmp_path)])
    assert rc == 0, stderr
    t = json.loads((tmp_path / "diagram.json").read_text())["meta"]["timings_s"]
    assert {"import", "setup", "kernels", "explore", "write", "total"} <= set(t)
    assert "figures" not in t  # --no-png
    assert all(v >= 0 for v in t.values())
    # the phases do not overlap: together they fit in the total
    assert sum(v for k, v in t.items() if k != "total") <= t["total"]
    line = next(ln for ln in stdout.splitlines() if ln.startswith("time "))
    assert "(exploration " in line and "kernels " in line and "imports " in line


def test_trace_records_its_time_split(tmp_path):
    rc, stdout, stderr = run(["trace", "--max-steps", "3", "--out", str(tmp_path)])
    assert rc == 0, stderr
    t = json.loads((tmp_path / "trace.json").read_text())["timings_s"]
    assert {"import", "setup", "kernels", "trace", "figures", "write", "total"} <= set(t)
    assert sum(v for k, v in t.items() if k != "total") <= t["total"]
