"""Default windows that scale with the mechanism, and honest singular diagrams, through
the command line (issue 6), run in-process."""

import contextlib
import io
import math

import numpy as np
import pytest

from flexkin.continuation.diagram import Diagram
from flexkin.models import Path, ThreeUS, circle, radial, screw_motion_branches, vertical
from flexkin.studies.cli import main


def run(argv):
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = main(argv)
    return rc, so.getvalue(), se.getvalue()


@pytest.mark.parametrize("R, alpha", [(10.0, np.pi / 2), (20.0, np.pi / 2), (1.0, np.pi / 3),
                                      (5.0, 4.0)])
def test_default_range_scales_with_the_reach(R, alpha):
    """The vertical window is the reach |z| <= L = 2 R sin(alpha/2) widened by sqrt 2; the
    reach is attained (the screw motion's fold is at z = L) and not exceeded."""
    m = ThreeUS(R, alpha)
    L = 2 * R * abs(math.sin(alpha / 2))
    assert m.lam_bounds(vertical()) == pytest.approx((-L, L), rel=1e-14)
    lo, hi = m.default_lam_range(vertical())
    assert (lo, hi) == pytest.approx((-math.sqrt(2) * L, math.sqrt(2) * L), rel=1e-14)
    screw_motion_branches(np.array([-L, L]), R, alpha)  # the reach is attained
    with pytest.raises(ValueError):
        screw_motion_branches(np.array([L * (1 + 1e-9)]), R, alpha)
    assert m.lam_bounds(radial(0.3, 1.0)) == pytest.approx((-(R + L), R + L))
    assert m.default_lam_range(circle(1.0, 1.0)) == (0.0, 2 * math.pi)  # one period
    custom = Path.from_function(lambda t: (t, 0.0, 0.0))
    assert m.lam_bounds(custom) is None and m.default_lam_range(custom) is None


def test_default_range_of_the_paper_is_unchanged():
    assert ThreeUS().default_lam_range(vertical()) == pytest.approx((-20.0, 20.0), abs=1e-12)


def test_vertical_R20_default_range_finds_both_bifurcation_points(tmp_path):
    """R = 20: the folds are at z = +-20 sqrt 2, beyond the old fixed window +-20, which
    missed one of the two bifurcation points at z = 0."""
    rc, out, err = run(["diagram", "--param", "R=20", "--no-png", "-q", "--out", str(tmp_path)])
    assert rc == 0, err
    dg = Diagram.load(tmp_path / "diagram.json")
    bps = dg.bifurcation_points
    assert len(bps) == 2 and all(abs(p.lam) < 1e-9 for p in bps)
    L = 20 * math.sqrt(2)
    folds = np.array(sorted(p.lam for p in dg.folds))
    assert len(folds) == 16 and np.max(np.abs(np.abs(folds) - L)) < 1e-8
    assert len(dg.branches) == 17
    assert "range z in [-40, 40]" in out


def test_trace_default_range_scales(tmp_path):
    rc, out, err = run(["trace", "--param", "R=20", "--no-png", "-q", "--out", str(tmp_path)])
    assert rc == 0, err
    assert "range z in [0, 40]" in out  # the fold at z = 20 sqrt 2 lies inside
    assert "folds    1: z = 28.2842712475" in out


def test_circle_diagram_over_one_period_writes_everything(tmp_path):
    """--lam=0:360deg ended in 'ValueError: the branch has no segments' after writing
    half the outputs."""
    rc, out, err = run(["diagram", "--path", "circle", "--rho", "10", "--z", "10",
                        "--lam=0:360deg", "--no-png", "-q", "--out", str(tmp_path)])
    assert rc == 0, err
    dg = Diagram.load(tmp_path / "diagram.json")
    assert all(len(b.branch.segments) >= 1 for b in dg.branches)
    assert len(dg.bifurcation_points) == 24
    lams = np.array([p.lam for p in dg.points])
    assert lams.min() >= -1e-9 and lams.max() < 2 * math.pi - 1e-9
    assert "crossing of singular curves 24" in out


def test_trace_on_a_curve_of_singular_points_says_so(tmp_path):
    """Every point of the circle (10, 10) is singular: trace listed 'simple bifurcations'
    at arbitrary phi; now it stops with exit 1 and says why."""
    rc, out, err = run(["trace", "--path", "circle", "--rho", "10", "--z", "10", "--no-png",
                        "-q", "--out", str(tmp_path)])
    assert rc == 1
    assert "is singular" in err and "flexkin diagram" in err and "Traceback" not in err
    assert not (tmp_path / "trace.json").exists()
    # a regular circle is traced as before
    rc, out, err = run(["trace", "--path", "circle", "--rho", "5", "--z", "10", "--no-png",
                        "-q", "--out", str(tmp_path)])
    assert rc == 0, err


def test_degenerate_alpha_pi_fails_with_the_reason(tmp_path):
    """alpha = 180deg: L1 = 0, t1i is free when t2i = 0, so at z = 0 the solutions form a
    3-dimensional set and the rays there cannot be followed: exit 1 naming the points."""
    rc, out, err = run(["diagram", "--param", "alpha=180deg", "--no-png", "-q",
                        "--out", str(tmp_path)])
    assert rc == 1
    assert "could not be followed" in err and "kernel dim 4" in err and "incomplete" in err
    dg = Diagram.load(tmp_path / "diagram.json")
    fails = dg.meta["failures"]
    assert dg.meta["failed_rays"] == len(fails) > 0
    assert all(abs(f["lam"]) < 1e-6 and f["kernel_dim"] == 4 and f["reason"] for f in fails)
    # the independent fact behind it: with L1 = 0 and t2i = 0 every t1i solves at z = 0
    # (a 3-dimensional set of solutions, not curves crossing)
    p = ThreeUS(10.0, math.pi).problem(vertical())
    rng = np.random.default_rng(1)
    for _ in range(5):
        u = np.zeros(6)
        u[0::2] = rng.uniform(-math.pi, math.pi, 3)
        assert np.max(np.abs(p.residual(u, 0.0))) < 1e-12


def test_circle_bad_guess_fails_cleanly_before_writing(tmp_path):
    """--guess 0,0,0,0,0,0 is no solution on the circle (10, 10): one error line, exit 1,
    nothing written (it ended in 'ValueError: the branch has no segments' after writing
    half the outputs)."""
    out = tmp_path / "g"
    rc, _, err = run(["diagram", "--path", "circle", "--rho", "10", "--z", "10", "--guess",
                      "0,0,0,0,0,0", "--no-png", "-q", "--out", str(out)])
    assert rc == 1 and "Traceback" not in err and "failed" in err
    assert not (out / "diagram.json").exists()
