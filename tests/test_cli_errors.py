"""The ``flexkin`` command line as a new user meets it: every wrong value is one line on
stderr with exit code 2 (bad input) or 1 (the computation failed), never a traceback;
negative numbers are option values; the output directory is checked before computing."""

import contextlib
import io
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
import pytest

import flexkin.continuation as continuation_pkg
from flexkin.continuation import exploration as explore_mod
from flexkin.models import screw_motion_branches, screw_motion_state
from flexkin.studies import cli
from flexkin.studies.cli import main


def run(argv):
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = main(argv)
    return rc, so.getvalue(), se.getvalue()


def one_line_error(stderr, command):
    """The last line of stderr is the error; nothing else but warnings precedes it."""
    lines = stderr.splitlines()
    assert lines and lines[-1].startswith(f"flexkin {command}: error: "), stderr
    assert "Traceback" not in stderr
    assert all(line.startswith(f"flexkin {command}: ") for line in lines), stderr
    return lines[-1]


@pytest.fixture
def no_computation(monkeypatch):
    """Make any computation fail loudly: bad input must be rejected before it."""
    def forbidden(*args, **kwargs):
        raise AssertionError("computed although the input is bad")
    monkeypatch.setattr(explore_mod, "explore", forbidden)
    monkeypatch.setattr(continuation_pkg, "continue_branch", forbidden)


def _unwritable_existing_dir():
    """An existing directory in which even root cannot create a file (procfs, sysfs)."""
    for d in ("/proc/self", "/proc", "/sys"):
        if os.path.isdir(d):
            try:
                fd, name = tempfile.mkstemp(dir=d)
            except OSError:
                return d
            os.close(fd)
            os.unlink(name)
    pytest.skip("no unwritable directory on this system")


# --- the three defects named in the issue -------------------------------------------------
def test_unbounded_range_does_not_crash_the_summary(tmp_path):
    # documented ("an empty end is unbounded"); crashed in the summary after exploring
    rc, stdout, stderr = run(["diagram", "--lam=:", "--max-branches", "3", "--no-png",
                              "--out", str(tmp_path)])
    assert rc == 0, stderr
    assert "range z in [-inf, inf]" in stdout
    assert (tmp_path / "diagram.json").exists()


@pytest.mark.parametrize("command", ["trace", "diagram"])
def test_negative_eps_is_a_value_and_rejected(command, tmp_path, no_computation):
    rc, stdout, stderr = run([command, "--eps", "-1e-6", "--out", str(tmp_path / "o")])
    assert rc == 2
    line = one_line_error(stderr, command)
    assert "--eps must be > 0, got -1e-06" in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", ["trace", "diagram"])
def test_existing_unwritable_out_is_rejected_before_computing(command, no_computation):
    out = _unwritable_existing_dir()
    rc, stdout, stderr = run([command, "--out", out])
    assert rc == 2
    line = one_line_error(stderr, command)
    assert f"--out '{out}' is not writable" in line


def test_out_below_a_regular_file_is_rejected_before_tracing(tmp_path, no_computation):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc, stdout, stderr = run(["trace", "--out", str(blocker / "out")])
    assert rc == 2
    assert "cannot create the output directory" in one_line_error(stderr, "trace")


def test_out_that_is_a_file_is_rejected(tmp_path, no_computation):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc, stdout, stderr = run(["diagram", "--out", str(blocker)])
    assert rc == 2
    assert "exists and is not a directory" in one_line_error(stderr, "diagram")
    assert blocker.read_text() == "x"


def test_empty_out_is_rejected(tmp_path, monkeypatch, no_computation):
    monkeypatch.chdir(tmp_path)  # it wrote into the current directory
    rc, stdout, stderr = run(["trace", "--out", ""])
    assert rc == 2
    assert "--out must be a directory path" in one_line_error(stderr, "trace")
    assert list(tmp_path.iterdir()) == []


def test_output_dirs_created_for_a_failed_run_are_removed(tmp_path):
    # --out is now created before computing: a failed run must not leave it behind.
    # The start guess cannot be corrected (R_u singular): exit 1.
    out = tmp_path / "a" / "b"
    rc, stdout, stderr = run(["trace", "--guess", "0,0,0,0,0,0", "--out", str(out)])
    assert rc == 1
    assert "continuation from z = 5 (--guess) failed" in one_line_error(stderr, "trace")
    assert list(tmp_path.iterdir()) == []


# --- negative numbers are values ------------------------------------------------------------
def test_negative_range_without_equals_sign(tmp_path):
    rc, stdout, stderr = run(["trace", "--lam", "-20:20", "--max-steps", "2", "--no-png",
                              "--out", str(tmp_path)])
    assert rc == 0, stderr
    d = json.loads((tmp_path / "trace.json").read_text())
    assert d["options"]["lam_range"] == [-20.0, 20.0]


def test_negative_guess_without_equals_sign(tmp_path):
    # the Appendix B screw motion at z = 5 with t11 shifted by -2 pi (the same pose),
    # so that the value of --guess starts with '-'
    u = screw_motion_state(*screw_motion_branches(5.0, 10.0, np.pi / 2)["plus_zero"])
    u[0] -= 2 * np.pi
    assert u[0] < 0
    rc, stdout, stderr = run(["trace", "--guess", ",".join(repr(float(x)) for x in u),
                              "--max-steps", "2", "--no-png", "--out", str(tmp_path)])
    assert rc == 0, stderr
    d = json.loads((tmp_path / "trace.json").read_text())
    np.testing.assert_allclose(d["start"]["guess"], u, rtol=0, atol=0)


def test_negative_exponent_tol_is_a_value(tmp_path, no_computation):
    rc, stdout, stderr = run(["trace", "--tol", "-1e-3", "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "--tol must be > 0, got -0.001" in one_line_error(stderr, "trace")


# --- every option with wrong values: exit 2, one line naming the option ----------------------
# Each of these failed before (a message naming the library's keyword instead of the option,
# "expected one argument" for a negative value, a traceback for --order 200).
BAD = [
    (["--eps", "abc"], "--eps must be a number"),
    (["--eps", "nan"], "--eps must be finite"),
    (["--eps", "inf"], "--eps must be finite"),
    (["--eps", "-inf"], "--eps must be finite"),
    (["--eps", ""], "--eps must be a number"),
    (["--eps", "0"], "--eps must be > 0"),
    (["--tol", "nan"], "--tol must be finite"),
    (["--tol", "0"], "--tol must be > 0"),
    (["--order", "200"], "--order must be an integer in [2, 60], got 200"),
    (["--order", "2.5"], "--order must be an integer in [2, 60], got '2.5'"),
    (["--order", "-3"], "--order must be an integer in [2, 60], got -3"),
    (["--max-steps", "0"], "--max-steps must be an integer >= 1, got 0"),
    (["--max-steps", "ten"], "--max-steps must be an integer >= 1, got 'ten'"),
    (["--lam0", "-1e3"], "--lam0 -1000 is outside the range"),
    (["--guess", "-inf,0,0,0,0,0"], "--guess value for t11 must be finite"),
]

# These were already one clear line with exit 2: kept so that they stay so.
STILL_BAD = [
    (["--samples", "-3"], "--samples must be an integer >= 2, got -3"),
    (["--lam0", "nan"], "--lam0 must be finite"),
    (["--lam0", ""], "--lam0 must be a number"),
    (["--lam", "20:-20"], "--lam must satisfy LO < HI, got '20:-20'"),
    (["--lam", "5:5"], "--lam must satisfy LO < HI"),
    (["--lam", "nan:5"], "the lower end of --lam must be finite"),
    (["--lam", ""], "--lam must be LO:HI"),
    (["--lam", "1:2:3"], "--lam must be LO:HI"),
    (["--lam", "0:20deg"], "the upper end of --lam is not an angle"),
    (["--rho", "1deg"], "--rho is not an angle"),
    (["--phi", "nan"], "--phi must be finite"),
    (["--path", "circle", "--rho", "10"], "--path circle needs --z"),
    (["--path", "circle", "--rho", "-5", "--z", "10"], "`rho` must be a finite number >= 0"),
    (["--param", "R=0"], "`R` must be a finite number > 0, got 0"),
    (["--param", "alpha=0"], "`alpha` must be a finite number in the open interval"),
    (["--param", "alpha=360deg"], "`alpha` must be a finite number in the open interval"),
    (["--param", "R=nan"], "parameter R must be finite"),
    (["--param", "R=inf"], "parameter R must be finite"),
    (["--param", "R="], "malformed --param 'R='"),
    (["--param", "gamma=1"], "unknown parameter 'gamma' for model three-us"),
    (["--guess", "1,2,3"], "--guess must have 6 comma-separated values"),
    (["--guess", "nan,0,0,0,0,0"], "--guess value for t11 must be finite"),
    (["--guess", ""], "--guess must have 6 comma-separated values"),
    (["--guess", "0,0,0,0,0,x"], "--guess value for t23 must be a number"),
    (["no-such-model"], "unknown model 'no-such-model'"),
    (["--path", "helix"], "invalid choice: 'helix'"),
]


def _check_bad(command, args, message, tmp_path):
    rc, stdout, stderr = run([command, *args, "--out", str(tmp_path / "o")])
    assert rc == 2
    assert message in one_line_error(stderr, command)
    assert stdout == "" and not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", ["trace", "diagram"])
@pytest.mark.parametrize("args, message", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_values_exit_2_with_one_line(command, args, message, tmp_path, no_computation):
    _check_bad(command, args, message, tmp_path)


@pytest.mark.parametrize("command", ["trace", "diagram"])
@pytest.mark.parametrize("args, message", STILL_BAD, ids=[" ".join(a) for a, _ in STILL_BAD])
def test_bad_values_stay_one_line(command, args, message, tmp_path, no_computation):
    _check_bad(command, args, message, tmp_path)


def test_non_integer_max_branches_names_the_option(tmp_path, no_computation):
    rc, stdout, stderr = run(["diagram", "--max-branches", "many", "--out", str(tmp_path / "o")])
    assert rc == 2
    assert ("--max-branches must be an integer >= 1, got 'many'"
            in one_line_error(stderr, "diagram"))


def test_overflowing_parameter_has_no_start(tmp_path):
    # R = 1e300 overflows the closed-form start: said so, instead of "`u` must be finite"
    rc, stdout, stderr = run(["trace", "--param", "R=1e300", "--no-png", "--out",
                              str(tmp_path / "o")])
    assert rc == 2
    line = one_line_error(stderr, "trace")
    assert "the Appendix B closed form is not finite" in line and "pass --guess" in line
    assert not (tmp_path / "o").exists()


# --- failures during the computation ------------------------------------------------------
def test_incomplete_diagram_exits_1(tmp_path, monkeypatch):
    """Tangent rays that could not be followed (the --param alpha=180deg case) make the
    diagram incomplete: the files are written, the exit code is 1 and stderr says why."""
    real = explore_mod.explore

    def explore_with_failed_rays(*args, **kwargs):
        dg = real(*args, **kwargs)
        dg.meta["failed_rays"] = 3
        return dg

    monkeypatch.setattr(explore_mod, "explore", explore_with_failed_rays)
    rc, stdout, stderr = run(["diagram", "--max-branches", "2", "--no-png",
                              "--out", str(tmp_path)])
    assert rc == 1
    line = one_line_error(stderr, "diagram")
    assert "3 tangent rays at the bifurcation points could not be followed" in line
    assert "the diagram is incomplete" in line
    assert (tmp_path / "diagram.json").exists() and (tmp_path / "diagram.csv").exists()


def test_internal_error_is_one_line_exit_1(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.delenv("FLEXKIN_TRACEBACK", raising=False)
    monkeypatch.setattr(explore_mod, "explore", broken)
    rc, stdout, stderr = run(["diagram", "--out", str(tmp_path / "o")])
    assert rc == 1
    line = one_line_error(stderr, "diagram")
    assert "internal error (ZeroDivisionError in broken (test_cli_errors.py:" in line
    assert "float division by zero" in line and "bug in flexkin" in line
    assert not (tmp_path / "o").exists()  # created for the run, removed: it stayed empty


def test_interrupt_is_one_line_exit_130(tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(continuation_pkg, "continue_branch", interrupted)
    rc, stdout, stderr = run(["trace", "--out", str(tmp_path / "o")])
    assert rc == 130
    assert one_line_error(stderr, "trace").endswith("error: interrupted")


# --- --help -----------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["trace", "diagram"])
def test_every_option_documents_its_default(command):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    for action in sub._actions:
        if action.dest == "help":
            continue
        assert action.help and "default" in action.help, (command, action.option_strings)
    rc, stdout, stderr = run([command, "--help"])
    assert rc == 0
    text = " ".join(stdout.split())
    for unit in ("lengths", "radians", "deg"):
        assert unit in text


def test_closed_stdout_is_not_an_internal_error(tmp_path):
    """``flexkin trace | head -1``: the reader closes the pipe before the summary."""
    proc = subprocess.Popen([sys.executable, "-m", "flexkin.studies.cli", "trace",
                             "--max-steps", "2", "--no-png", "--quiet", "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 141
    assert stderr == ""
