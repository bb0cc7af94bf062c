"""The share metrics of a design's workspace (design/evaluation.py) against the workspace
scan's predicate (design/reachable_scan.py): ``lower_part_share >= f`` must hold exactly
when ``flexkin workspace --scan``'s existence predicate with ``min_fraction = f`` does, so
that a study's ``[refine]`` and the scan locate the same transitions."""

import math

import pytest

from flexkin.design.evaluation import (LOWER_PART_MIN_LINES, METRICS, Design, Settings,
                                       evaluate_design, workspace_values)
from flexkin.design.reachable_scan import _evaluate as scan_evaluate
from flexkin.design.reachable_scan import _summary as scan_summary
from flexkin.design.reachable_scan import scan_workspace
from flexkin.models import ThreeUS


class _Part:
    """A stand-in for design.reachable.Part with what the scan's summary reads."""

    def __init__(self, sense, volume, upper, n_lines):
        self.sense, self.volume, self.upper, self.n_lines = sense, volume, upper, n_lines
        self.members = []

    def to_dict(self):
        return {"sense": self.sense, "volume": self.volume, "upper": self.upper,
                "n_lines": self.n_lines}


class _Ws:
    def __init__(self, volume, parts, empty=False):
        self.volume, self.parts, self.empty = volume, parts, empty
        self.volume_error, self.z_max, self.rho_max, self.seconds = 0.0, 1.0, 1.0, 0.0
        self.lines, self.n_lines = [], 10


# (total volume, G parts other than the upper one as (volume, lines), the expected share)
CASES = [
    (100.0, [(3.0, 2), (1.0, 5)], 0.03),     # the largest lower part counts: 3 / 100
    (100.0, [(0.5, 4), (0.4, 3)], 0.005),    # below the scan's 1 %
    (100.0, [(3.0, 1), (2.0, 5)], 0.0),      # the largest crosses one line: not counted
    (100.0, [], 0.0),                        # no lower part
    (0.0, [], 0.0),                          # an empty workspace: 0, not NaN
]


@pytest.mark.parametrize("volume, lower, share", CASES)
def test_lower_part_share_is_the_scans_fraction_and_predicate(volume, lower, share):
    parts = [_Part("G", volume - sum(v for v, _ in lower), True, 9)]
    parts += [_Part("G", v, False, n) for v, n in lower]
    parts += [_Part("assembly", volume, True, 9)]
    ws = _Ws(volume, parts, empty=volume == 0.0)
    got = workspace_values(ws)
    assert got["lower_part_share"] == pytest.approx(share, abs=1e-15)
    assert got["lower_volume"] == pytest.approx(sum(v for v, _ in lower), abs=1e-15)
    assert got["lower_volume_share"] == pytest.approx(
        sum(v for v, _ in lower) / volume if volume else 0.0, abs=1e-15)
    for f in (0.001, 0.01, 0.02, 0.05):
        pt = scan_summary(ws, 0.0, f, LOWER_PART_MIN_LINES)
        assert (got["lower_part_share"] >= f) == pt.exists["G"], f


def test_the_share_metrics_are_workspace_metrics():
    for m in ("lower_part_share", "lower_volume_share"):
        assert not METRICS[m].per_row and METRICS[m].unit == ""
    # the scan's default min_lines, which the share's line rule copies
    import inspect
    assert inspect.signature(scan_workspace).parameters["min_lines"].default == \
        LOWER_PART_MIN_LINES


def _coarse(alpha_deg):
    s = Settings(workspace_grid=math.radians(30), workspace_n_rho=2, workspace_rho_tol=1.0)
    d = Design("three-us", {"R": 10.0, "alpha": math.radians(alpha_deg)},
               metrics=("workspace_volume", "lower_volume", "lower_volume_share",
                        "lower_part_share"))
    return d, s


def test_one_design_agrees_with_the_scans_summary(monkeypatch):
    """The 3-US at alpha = 67.5 deg on a coarse grid: the workspace the evaluation computes
    (recorded) summarised by the scan gives the same fraction and the same predicate at 1 %,
    and the scan would compute that same workspace (the same mechanism and grid); the
    largest of its several lower parts is not their sum (lower_volume_share is larger)."""
    import flexkin.design.reachable as reachable
    from flexkin.design.reachable_scan import _mechanism_at

    seen = []
    real = reachable.workspace

    def recording(mech, options=None, **kw):
        ws = real(mech, options, **kw)
        seen.append((mech, options, kw, ws))
        return ws

    monkeypatch.setattr(reachable, "workspace", recording)
    d, s = _coarse(67.5)
    (row,) = evaluate_design(d, s).rows
    ((mech, opts, kw, ws),) = seen
    scan_mech = _mechanism_at(ThreeUS(R=10.0, alpha=0.5), "alpha", math.radians(67.5))
    assert type(scan_mech) is type(mech) and scan_mech.params == mech.params
    assert opts == s.workspace_options() and kw.get("domain") is None
    pt = scan_summary(ws, math.radians(67.5), 0.01, LOWER_PART_MIN_LINES)
    assert row["workspace_volume"] == pt.volume
    assert row["lower_part_share"] == pytest.approx(pt.fraction("G"), rel=1e-15)
    assert pt.separate_lines["G"] >= LOWER_PART_MIN_LINES
    assert (row["lower_part_share"] >= 0.01) == pt.exists["G"] is True
    assert row["lower_volume_share"] == pytest.approx(row["lower_volume"] /
                                                      row["workspace_volume"], rel=1e-12)
    assert row["lower_volume_share"] > 1.2 * row["lower_part_share"] > 0


@pytest.mark.slow  # two workspaces: the study's and the scan's own
@pytest.mark.parametrize("alpha_deg", [67.5, 90.0])
def test_one_design_agrees_with_the_scan(alpha_deg):
    """Evaluated as a study design and as a scan point, each its own workspace: the same
    fraction, the same predicate at 1 % (at 90 deg the largest lower part crosses one line
    of this grid: share 0, and the scan's predicate is false)."""
    d, s = _coarse(alpha_deg)
    (row,) = evaluate_design(d, s).rows
    pt = scan_evaluate((ThreeUS(R=10.0, alpha=0.5), "alpha", math.radians(alpha_deg),
                        s.workspace_options(), None, None, 0.01, LOWER_PART_MIN_LINES, False))
    assert row["workspace_volume"] == pytest.approx(pt.volume, rel=1e-12)
    if pt.separate_lines["G"] >= LOWER_PART_MIN_LINES:
        assert row["lower_part_share"] == pytest.approx(pt.fraction("G"), rel=1e-12)
    else:
        assert row["lower_part_share"] == 0.0 < pt.fraction("G")
    assert (row["lower_part_share"] >= 0.01) == pt.exists["G"]
