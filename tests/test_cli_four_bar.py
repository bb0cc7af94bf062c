"""The four-bar from the command line: its path ``input`` (lam = the crank angle t2)
comes from the model (``FourBar.paths``), checked against the textbook closed forms."""

import contextlib
import io
import json

import numpy as np
import pytest

from flexkin.continuation import Diagram
from flexkin.models import FourBar
from flexkin.studies.cli import load_kernels, main

TWO_PI = 2.0 * np.pi


def run(argv):
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = main(argv)
    return rc, so.getvalue(), se.getvalue()


def _params(m):
    return [x for k, v in m.params.items() for x in ("--param", f"{k}={v!r}")]


def _wrap(x):
    return (np.asarray(x, float) + np.pi) % TWO_PI - np.pi


@pytest.fixture(scope="module", autouse=True)
def _kernels():
    load_kernels(lambda message: None)  # no first-run compile notice on stderr


def test_diagram_of_a_crank_rocker_is_freudenstein(tmp_path):
    m = FourBar(2.0, 7.0, 8.0, 6.0)
    assert m.grashof() == "crank-rocker"
    rc, out, err = run(["diagram", "four-bar", *_params(m), "--path", "input", "--eps", "1e-10",
                        "--no-png", "--out", str(tmp_path)])
    assert rc == 0, err
    dg = Diagram.load(tmp_path / "diagram.json")
    assert list(dg.names) == ["t3", "t4", "t2"]
    assert [b.kind for b in dg.branches] == ["regular"]
    _, U = dg.branches[0].sample(400)
    t3, t4 = m.freudenstein(U[:, 2], mode=1)  # the start's assembly mode, kept all round
    assert np.max(np.abs(_wrap(U[:, 0] - t3))) <= 1e-8
    assert np.max(np.abs(_wrap(U[:, 1] - t4))) <= 1e-8
    assert np.ptp(U[:, 2]) >= TWO_PI * (1 - 1e-12)  # the crank turns fully: one closed branch
    assert not dg.points_of_kind("fold")
    meta = json.loads((tmp_path / "diagram.json").read_text())["meta"]
    assert meta["path"]["kind"] == "input" and meta["path"]["lam_name"] == "t2"


def test_limit_positions_of_a_non_grashof_linkage_in_diagram_json(tmp_path):
    m = FourBar(4.0, 3.0, 3.0, 5.0)
    assert m.grashof() == "triple-rocker"
    expected = np.sort(np.mod(m.limit_positions(), TWO_PI))
    assert len(expected) == 2
    rc, out, err = run(["diagram", "four-bar", *_params(m), "--lam0", "0.3", "--no-png",
                        "--out", str(tmp_path)])
    assert rc == 0, err
    record = json.loads((tmp_path / "diagram.json").read_text())
    folds = np.sort(np.mod([p["U"][-1] for p in record["points"] if p["kind"] == "fold"], TWO_PI))
    assert folds.shape == expected.shape
    assert np.max(np.abs(folds - expected)) <= 1e-10  # issue 7: limit positions to 1e-10


def test_trace_and_metrics_of_the_four_bar(tmp_path):
    args = ["--param", "a=2", "--param", "b=7", "--param", "c=8", "--param", "d=6"]
    rc, out, err = run(["trace", "four-bar", *args, "--no-png", "--out", str(tmp_path / "t")])
    assert rc == 0, err
    rc, out, err = run(["metrics", "four-bar", *args, "--no-png", "--work", "30deg",
                        "--out", str(tmp_path / "m")])
    assert rc == 0, err
    rows = json.loads((tmp_path / "m" / "metrics.json").read_text())["actuation"]
    assert [r["actuation"] for r in rows] == ["t4"]
    assert abs(rows[0]["working_lam"] - np.pi / 6) <= 1e-12


@pytest.mark.parametrize("argv, message", [
    (["--path", "vertical"], "invalid choice: 'vertical' for model four-bar (choose from 'input')"),
    (["--z", "3"], "--z is not a parameter of --path input of model four-bar"),
    (["--path-param", "y=1"], "unknown --path-param 'y'"),
])
def test_four_bar_path_errors(tmp_path, argv, message):
    rc, out, err = run(["diagram", "four-bar", *argv, "--out", str(tmp_path)])
    assert rc == 2
    assert message in err and err.count("\n") == 1
