"""The one command that regenerates the figures of Sections 4.2-4.3."""

import json

import pytest

from flexkin.continuation.exploration_singular import CROSSING
from flexkin.studies.paper_figures import main


@pytest.mark.slow
def test_regenerates_both_figures(tmp_path):
    assert main(["--out", str(tmp_path), "--quiet"]) == 0
    for name in ("vertical", "circle"):
        for kind in ("diagram", "poses"):
            png = (tmp_path / f"{name}_{kind}.png").read_bytes()
            assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000
    v = json.loads((tmp_path / "vertical" / "diagram.json").read_text())
    kinds = [p["kind"] for p in v["points"]]
    assert kinds.count("multiple bifurcation") == 2 and kinds.count("fold") == 16
    c = json.loads((tmp_path / "circle" / "diagram.json").read_text())
    # the 24 crossings of the 8 singular loops (classified by computation, issue 6)
    assert sum(p["kind"] == CROSSING for p in c["points"]) == 24
    assert all(b["kind"] == "singular" for b in c["branches"])
