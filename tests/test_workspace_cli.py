"""``flexkin workspace``: bad input (quick) and a full coarse run (slow)."""

import json

import pytest

from flexkin.studies.cli import main


@pytest.mark.parametrize("argv, text", [
    (["workspace", "nope"], "unknown model"),
    (["workspace", "--grid", "90deg"], "resolves nothing"),
    (["workspace", "--grid", "0deg"], "`dphi`"),
    (["workspace", "--tol", "-1"], "--tol"),
    (["workspace", "--phi-levels", "-1"], "`phi_levels`"),
    (["workspace", "--param", "alpha=400deg"], "alpha"),
    (["workspace", "--scan", "alpha=1:2"], "malformed --scan"),
    (["workspace", "--scan", "beta=1:2:3"], "unknown parameter"),
    (["workspace", "--scan", "alpha=1:2:1"], "N of --scan"),
    (["workspace", "--scan", "alpha=2:1:3"], "LO < HI"),
    (["workspace", "--scan", "alpha=10deg:400deg:3"], "alpha"),
    (["workspace", "--scan", "alpha=10deg:40deg:3", "--rho-tol-relative", "2"],
     "--rho-tol-relative"),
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
    assert (out / "view3d.png").stat().st_size > 0
    for p in d["parts"]:
        assert p["pose"]["residual"] <= 1e-9 and len(p["pose"]["u"]) == 6
        assert p["z_min"] - 1e-12 <= p["pose"]["z"] <= p["z_max"] + 1e-12


@pytest.mark.slow
def test_coarse_scan_writes_everything(tmp_path, capsys):
    out = tmp_path / "scan"
    rc = main(["workspace", "three-us", "--param", "R=10", "--scan", "alpha=60deg:120deg:3",
               "--grid", "30deg", "--n-rho", "4", "--rho-tol-relative", "0.1",
               "--bisect-tol", "0.2", "--workers", "2", "--out", str(out), "-q"])
    assert rc == 0
    d = json.loads((out / "scan.json").read_text())
    for key in ("param", "values", "volume", "volume_error", "intervals", "brackets",
                "paper_interval"):
        assert key in d
    assert d["param"] == "alpha" and len(d["values"]) == 3
    assert set(d["intervals"]) == {"G", "assembly"}
    for s in ("G", "assembly"):
        for (lo, hi), (blo, bhi) in zip(d["intervals"][s], d["brackets"][s]):
            assert blo[1] - blo[0] <= 0.2 and bhi[1] - bhi[0] <= 0.2
    rows = (out / "scan.csv").read_text().splitlines()
    assert len(rows) >= 4
    assert (out / "scan.png").stat().st_size > 0


@pytest.mark.slow
def test_a_scan_without_bisection_draws_the_sections_either_side_of_a_change(tmp_path):
    # on this grid the separate part (both senses) exists at 30.74 deg and not at 32.74 deg
    # (docs/workspace_scan.md, grid convergence): one change, drawn from the two scan values
    out = tmp_path / "scan"
    rc = main(["workspace", "three-us", "--param", "R=10", "--scan", "alpha=30.74deg:32.74deg:2",
               "--no-bisect", "--grid", "30deg", "--n-rho", "8", "--rho-tol-relative", "0.015",
               "--out", str(out), "-q"])
    assert rc == 0
    d = json.loads((out / "scan.json").read_text())
    assert d["exists"]["G"] == [True, False]
    for s in ("G", "assembly"):
        assert (out / f"transition_{s}_0.png").stat().st_size > 0
