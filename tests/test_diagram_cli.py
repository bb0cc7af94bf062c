"""``flexkin diagram``, run in-process."""

import contextlib
import io
import json
import math

import numpy as np
import pandas as pd
import pytest

from flexkin.continuation.diagram import Diagram
from flexkin.studies.cli import load_kernels, main, version

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
L = 10.0 * math.sqrt(2.0)
ARGV = ["diagram", "three-us", "--param", "alpha=90deg", "--path", "vertical", "--rho", "0",
        "--phi", "0", "--lam=-20:20", "--samples", "50"]


def run(argv):
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = main(argv)
    return rc, so.getvalue(), se.getvalue()


@pytest.fixture(scope="module")
def vertical_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("diagram")
    load_kernels(lambda message: None)  # no first-run compile notice on stderr
    rc, stdout, stderr = run([*ARGV, "--out", str(out)])
    return {"rc": rc, "stdout": stdout, "stderr": stderr, "out": out}


def test_writes_the_four_files(vertical_run):
    assert vertical_run["rc"] == 0, vertical_run["stderr"]
    assert vertical_run["stderr"] == ""  # no progress bar when stderr is not a terminal
    out = vertical_run["out"]
    assert sorted(p.name for p in out.iterdir()) == ["diagram.csv", "diagram.json",
                                                     "diagram.png", "poses.png"]
    for name in ("diagram.png", "poses.png"):
        data = (out / name).read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 20_000


def test_json_loads_back_as_the_papers_diagram(vertical_run):
    dg = Diagram.load(vertical_run["out"] / "diagram.json")
    mult = dg.points_of_kind("multiple bifurcation")
    assert len(mult) == 2 and all(abs(p.lam) < 1e-9 and p.kernel_dim == 6 for p in mult)
    assert len(dg.folds) == 16
    assert sorted(round(f.lam / L, 9) for f in dg.folds) == [-1.0] * 8 + [1.0] * 8
    assert len(dg.branches) == 17
    assert dg.meta["command"] == ["flexkin", *ARGV, "--out", str(vertical_run["out"])]
    assert dg.meta["flexkin_version"] == version()
    assert dg.meta["path"] == {"kind": "vertical", "lam_name": "z", "rho": 0.0, "phi": 0.0}
    assert dg.meta["start"]["lam0"] == 5.0
    assert dg.meta["options"]["lam_range"] == [-20.0, 20.0]
    # the start is the Appendix B screw motion: identical legs at z = 5
    (start,) = dg.points_of_kind("start")
    assert start.lam == 5.0
    np.testing.assert_allclose(start.U[0:6:2], start.U[0], atol=1e-12)
    assert abs(start.U[1] - 2 * math.asin(5.0 / (L * math.sqrt(2)))) < 1e-10


def test_csv_holds_the_branch_samples(vertical_run):
    df = pd.read_csv(vertical_run["out"] / "diagram.csv")
    assert list(df.columns) == ["branch", "kind", "s", "t11", "t21", "t12", "t22", "t13", "t23",
                                "z"]
    assert len(df) == 17 * 50 and set(df["branch"]) == set(range(17))
    dg = Diagram.load(vertical_run["out"] / "diagram.json")
    s, U = dg.branches[4].sample(50)
    rows = df[df["branch"] == 4]
    np.testing.assert_allclose(rows["s"], s, rtol=1e-15)
    np.testing.assert_allclose(rows[list(dg.names)].to_numpy(), U, rtol=1e-15, atol=1e-15)


def test_summary(vertical_run):
    out = vertical_run["stdout"]
    assert "17 branches (17 regular), 19 points" in out
    assert "multiple bifurcation 2: z = 0 (x2); kernel dim 6, tangent rays 16, 16" in out
    assert "fold 16: z = -14.1421356237 (x8), 14.1421356237 (x8)" in out
    assert "no bound hit" in out and "counters  steps=" in out and "time      " in out
    assert "labels    A: z = 0, B: z = " in out
    for name in ("diagram.json", "diagram.csv", "diagram.png", "poses.png"):
        assert f"wrote     {vertical_run['out'] / name}" in out


def test_help_lists_the_subcommand():
    rc, stdout, _ = run(["--help"])
    assert rc == 0 and "diagram" in stdout
    rc, stdout, _ = run(["diagram", "--help"])
    assert rc == 0 and "--max-branches" in stdout and "gyration" in stdout


@pytest.mark.parametrize("argv, message", [
    (["--param", "beta=1"], "unknown parameter 'beta'"),
    (["--max-branches", "0"], "--max-branches must be an integer >= 1"),
    (["--lam=5:1"], "--lam must satisfy LO < HI"),
    (["--path", "circle"], "--path circle needs --rho"),
    (["--guess", "1,2"], "--guess must have 6 comma-separated values"),
    (["--samples", "1"], "--samples must be an integer >= 2"),
    (["nomodel"], "unknown model 'nomodel'"),
    (["--order", "1"], "--order must be an integer in [2, 60], got 1"),
])
def test_bad_input_is_one_line_and_exit_code_2(argv, message, tmp_path):
    rc, stdout, stderr = run(["diagram", *argv, "--out", str(tmp_path / "o")])
    assert rc == 2
    assert stderr.startswith("flexkin diagram: error: ") and message in stderr
    assert stderr.count("\n") == 1 and stdout == ""


def test_circle_self_motion(tmp_path):
    """The circle (rho, z) = (10, 10): every solution is singular; the diagram is made
    of curves of singular points, the self-motion among them."""
    out = tmp_path / "c"
    rc, stdout, stderr = run(["diagram", "--path", "circle", "--rho", "10", "--z", "10",
                              "--out", str(out), "--no-png"])
    assert rc == 0, stderr
    dg = Diagram.load(out / "diagram.json")
    assert any(b.kind == "singular" for b in dg.branches)
    # started on the sinusoidal curve, the self-motion t1i = pi/2 is found by switching
    # (sampled inside the segments, at the CLI's defaults)
    assert any(np.max(np.abs(np.cos(b.sample(20)[1][:, 0:6:2]))) <= 1e-8
               for b in dg.branches if b.kind == "singular")
