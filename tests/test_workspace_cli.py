"""``flexkin workspace``: bad input (quick) and a full coarse run (slow)."""

import json

import pytest

from flexkin.studies.cli import main


@pytest.mark.parametrize("argv, text", [
    (["workspace", "nope"], "unknown model"),
    (["workspace", "--grid", "90deg"], "resolves nothing"),
    (["workspace", "--grid", "0deg"], "`dphi`"),
    (["workspace", "--tol", "-1"], "--tol"),
    (["workspace", "--param", "alpha=400deg"], "alpha"),
])
def test_bad_input_exit_2(argv, text, tmp_path, capsys):
    assert main([*argv, "--out", str(tmp_path / "o"), "-q"]) == 2
    assert text in capsys.readouterr().err


@pytest.mark.slow
def test_coarse_run_writes_everything(tmp_path, capsys):
    out = tmp_path / "ws"
    rc = main(["workspace", "three-us", "--param", "R=10", "--param", "alpha=90deg",
               "--grid", "30deg", "--n-rho", "8", "--rho-tol", "0.2", "--out", str(out), "-q"])
    assert rc == 0
    d = json.loads((out / "workspace.json").read_text())
    for key in ("volume", "volume_error", "z_max", "rho_max", "rho_max_at", "n_lines",
                "seconds", "parts"):
        assert key in d
    assert abs(d["z_max"] - 10 * 2 ** 0.5) < 1e-8
    assert {p["sense"] for p in d["parts"]} == {"G", "assembly"}
    assert sum(p["upper"] for p in d["parts"] if p["sense"] == "G") == 1
    rows = (out / "lines.csv").read_text().splitlines()
    assert len(rows) > d["n_lines"] // 2
    assert (out / "section.png").stat().st_size > 0 and (out / "top.png").stat().st_size > 0
