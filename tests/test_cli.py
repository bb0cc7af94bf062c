"""The flexkin command line, run in-process."""

import contextlib
import io
import json
import math

import numpy as np
import pytest

from flexkin.studies.cli import load_kernels, main, parse_number, parse_range, version

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _strict_json(path):
    def no_constant(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(path.read_text(encoding="utf-8"), parse_constant=no_constant)


@pytest.fixture(scope="module")
def default_trace(tmp_path_factory):
    """``flexkin trace`` with no options, run in a fresh directory (default --out out/)."""
    cwd = tmp_path_factory.mktemp("trace")
    load_kernels(lambda message: None)  # no first-run compile notice on stderr
    so, se = io.StringIO(), io.StringIO()
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(cwd)
        with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
            rc = main(["trace"])
    return {"rc": rc, "stdout": so.getvalue(), "stderr": se.getvalue(), "out": cwd / "out"}


def test_default_trace_fold_at_L(default_trace):
    assert default_trace["rc"] == 0
    assert default_trace["stderr"] == ""  # no progress bar when stderr is not a terminal
    d = _strict_json(default_trace["out"] / "trace.json")
    L = 10.0 * math.sqrt(2.0)
    folds = [p for p in d["special_points"] if p["kind"] == "fold"]
    assert len(folds) == 1 and d["folds"] == folds
    assert abs(folds[0]["lam"] - L) <= 1e-10
    # Appendix B: at z = L every leg is at (t1, t2) = (pi/2 - alpha/2, pi/2)
    for leg in "123":
        assert abs(folds[0][f"t1{leg}"] - math.pi / 4) < 1e-8
        assert abs(folds[0][f"t2{leg}"] - math.pi / 2) < 1e-8
    assert d["lam_name"] == "z" and d["names"] == ["t11", "t21", "t12", "t22", "t13", "t23", "z"]
    assert d["params"]["R"] == 10.0 and abs(d["params"]["alpha"] - math.pi / 2) < 1e-15
    assert d["termination"] == "LAM_RANGE"
    assert d["start"]["lam0"] == 5.0 and d["options"]["lam_range"] == [0.0, 20.0]
    assert d["command"] == ["flexkin", "trace"] and d["flexkin_version"] == version()
    # the samples lie on the screw motion: t2 = 2 arcsin(z / (L sqrt 2)) (B.7) for every leg
    z = np.array(d["samples"]["z"])
    assert len(z) == 200 and z.min() > -1e-9 and z.max() <= L + 1e-12
    t2 = 2 * np.arcsin(np.clip(z / L, -1, 1) / np.sqrt(2))
    for leg in "123":
        np.testing.assert_allclose(d["samples"][f"t2{leg}"], t2, atol=1e-6)


def test_default_trace_png_and_summary(default_trace):
    png = default_trace["out"] / "trace.png"
    data = png.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > 20_000  # a real figure, not an empty canvas
    stdout = default_trace["stdout"]
    assert "folds    1: z = 14.1421356237" in stdout
    assert "LAM_RANGE" in stdout and "steps" in stdout
    assert "trace.json" in stdout and "trace.png" in stdout


def test_alpha_in_degrees_moves_the_fold(tmp_path, capsys):
    rc = main(["trace", "three-us", "--param", "alpha=60deg", "--param", "R=10",
               "--out", str(tmp_path), "--no-png", "--samples", "20"])
    assert rc == 0
    d = _strict_json(tmp_path / "trace.json")
    # L = 2 R sin(alpha / 2) = 10
    assert [round(p["lam"], 10) for p in d["folds"]] == [10.0]
    assert abs(d["params"]["alpha"] - math.pi / 3) < 1e-15
    assert not (tmp_path / "trace.png").exists()
    assert len(d["samples"]["s"]) == 20


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"flexkin {version()}"
    assert version() != "unknown"


def test_value_parsing():
    assert parse_number("90deg", "x", angle=True) == pytest.approx(math.pi / 2, abs=1e-15)
    assert parse_number("1.5", "x", angle=True) == 1.5
    assert parse_range("0:360deg", "r", angle=True) == pytest.approx((0.0, 2 * math.pi))
    assert parse_range("-90deg:90deg", "r", angle=True) == pytest.approx((-math.pi / 2,
                                                                         math.pi / 2))
    assert parse_range("-1:", "r") == (-1.0, math.inf)


@pytest.mark.parametrize("args, fragment", [
    (["no-such-model"], "'no-such-model'"),
    (["--param", "alpha"], "'alpha'"),
    (["--param", "=3"], "'=3'"),
    (["--param", "alpha=0"], "got 0"),
    (["--param", "alpha=400deg"], "got 6.98"),
    (["--param", "R=-1"], "got -1"),
    (["--param", "beta=1"], "'beta'"),
    (["--param", "R=ten"], "'ten'"),
    (["--param", "R=10deg"], "'10deg'"),
    (["--lam=20:0"], "'20:0'"),
    (["--lam=0-20"], "'0-20'"),
    (["--lam0", "30"], "30"),
    (["--lam0", "abc"], "'abc'"),
    (["--path", "circle"], "--rho"),
    (["--path", "spiral"], "'spiral'"),
    (["--guess", "1,2"], "'1,2'"),
    (["--guess", "1,2,3,4,5,x"], "'x'"),
    (["--order", "1"], "got 1"),
    (["--direction", "2"], "2"),
    (["--samples", "0"], "got 0"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, fragment):
    out = tmp_path / "out"
    rc = main(["trace", *args, "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("flexkin trace: error: ")
    assert fragment in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()  # nothing is written for bad input
