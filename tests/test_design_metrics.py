"""design.evaluate: the points / slopes / actuation tables, and ``flexkin metrics``.

Closed forms (Appendix B, family ``plus_zero`` rising from the planar
configuration, identical legs): ``t2 = 2 arcsin(z / (sqrt2 L))``,
``t1 = 2 arctan((z - c_s)/q)``; at the fold ``z = L``: ``t1 = pi/2 - alpha/2``.
Derivatives by mpmath (40 digits).
"""

import functools
import json

import mpmath as mp
import numpy as np
import pandas as pd
import pytest

from flexkin.continuation import explore
from flexkin.design.metrics import evaluate, markdown_table
from flexkin.errors import InputError
from flexkin.models import (FourBar, ThreeUS, circle, crank_path, screw_motion_branches,
                            screw_motion_state, vertical)

R, ALPHA = 10.0, np.pi / 2


@functools.lru_cache(maxsize=None)
def vertical_metrics():
    m = ThreeUS(R, ALPHA)
    path = vertical()
    u0 = screw_motion_state(*screw_motion_branches(5.0, R, ALPHA)["plus_zero"])
    dg = explore(m.problem(path), u0, 5.0, lam_range=(-20.0, 20.0), eps=1e-10)
    return m, path, dg, evaluate(dg, m, path, work=5.0)


def plus_zero(z):
    """The plus_zero family at z (mpmath numbers; the caller sets the precision)."""
    m = ThreeUS(R, ALPHA)
    L, L1, L2 = (mp.mpf(v) for v in (m.L, m.L1, m.L2))
    zeta = z / L
    cs = L2 * zeta * mp.sqrt(2 - zeta ** 2)
    q = L1 + mp.sqrt((1 - zeta ** 2) * (L1 ** 2 + L2 ** 2 * zeta ** 2))
    return 2 * mp.atan((z - cs) / q), 2 * mp.asin(zeta / mp.sqrt(2))


def test_tables_have_the_documented_columns():
    m, path, dg, M = vertical_metrics()
    for col in ("kind", "lam", "actuation", "branch", "joints", *m.joint_names):
        assert col in M.points.columns
    assert list(M.slopes.columns)[1:] == ["lam", "branch", "side", "joint", "slope"]
    for col in ("actuation", "branch", "working_lam", "amplification", "stroke_lo",
                "stroke_hi", "actuator_range", "stroke_ratio", "n_parallel_singularities",
                "n_bifurcations_in_stroke", "rank"):
        assert col in M.actuation.columns
    kinds = M.points["kind"].value_counts().to_dict()
    assert kinds["fold"] == 16 and kinds["bifurcation"] == 2
    assert kinds["parallel singularity"] >= 16
    assert set(M.actuation["actuation"]) == {
        f"{a},{b},{c}" for a in ("t11", "t21") for b in ("t12", "t22") for c in ("t13", "t23")}


def test_points_parallel_singularity_at_z0_with_exponent():
    m, path, dg, M = vertical_metrics()
    p = M.points
    first = p[(p["kind"] == "parallel singularity") & (p["actuation"] == "t11,t12,t13")
              & (p["lam"].abs() <= 1e-10)]
    assert len(first) == 2 and set(first["corank"]) == {3}
    # amplification of the first joints ~ |z|^-2 on the branches where they are stationary
    assert np.all(np.abs(first["exponent"] + 2.0) <= 1e-2)
    second = p[(p["kind"] == "parallel singularity") & (p["actuation"] == "t21,t22,t23")
               & (p["lam"].abs() <= 1e-10)]
    assert len(second) == 2 and np.all(np.abs(second["exponent"]) <= 1e-2)  # finite
    tp = p[(p["kind"] == "turning point") & (p["path_parallel"])
           & (p["actuation"] == "t11,t12,t13")]
    assert len(tp) == 2 and np.all(tp["lam"].abs() <= 1e-10)


def test_slopes_table_against_closed_forms():
    m, path, dg, M = vertical_metrics()
    s = M.slopes
    bif = s[s["point"] == "bifurcation"]
    t2 = bif[bif["joint"].str.startswith("t2")]["slope"].to_numpy()
    assert np.max(np.abs(np.abs(t2) - np.sqrt(2) / m.L)) <= 1e-8
    t1 = np.abs(bif[bif["joint"].str.startswith("t1")]["slope"].to_numpy())
    k = np.sqrt(2) * np.sin(ALPHA / 2)
    want = np.array([(1 - k) / m.L1, (1 + k) / m.L1])
    assert np.max(np.min(np.abs(t1[:, None] - want[None]), axis=1)) <= 1e-8
    assert set(bif["side"]) == {"+", "-"}
    fold = s[s["point"] == "fold"]
    moving = fold[fold["slope"] != 0]
    assert len(moving) and np.all(np.isinf(moving["slope"]))
    assert set(fold["side"]) <= {"+", "-"}
    assert set(fold[fold["lam"] > 0]["side"]) == {"-"}  # a fold at z = +L: z decreases


@mp.workdps(40)
def test_actuation_rows_at_the_working_point():
    m, path, dg, M = vertical_metrics()
    a = M.actuation
    rows = a[(a["branch"] == 0) & (a["s_work"] == 0.0)].set_index("actuation")
    assert len(rows) == 8
    z = mp.mpf(5)
    dt1 = abs(float(mp.diff(lambda x: plus_zero(x)[0], z)))
    dt2 = abs(float(mp.diff(lambda x: plus_zero(x)[1], z)))
    assert rows.loc["t11,t12,t13", "amplification"] == pytest.approx(1 / dt1, rel=1e-6)
    assert rows.loc["t21,t22,t23", "amplification"] == pytest.approx(1 / dt2, rel=1e-8)
    assert rows.loc["t11,t22,t13", "amplification"] == pytest.approx(1 / max(dt1, dt2), rel=1e-8)
    # the stroke from z = 5 up to the fold z = L, one-sided on this branch
    r = rows.loc["t11,t12,t13"]
    assert r["stroke_lo"] == pytest.approx(5.0, abs=1e-10)
    assert r["stroke_hi"] == pytest.approx(m.L, abs=1e-10)
    t1_5 = float(plus_zero(mp.mpf(5))[0])
    assert r["actuator_range"] == pytest.approx(abs((np.pi / 2 - ALPHA / 2) - t1_5), abs=1e-8)
    assert r["stroke_ratio"] == pytest.approx((m.L - 5.0) / r["actuator_range"], rel=1e-9)
    assert "fold" in r["stroke_ends"]
    # ranking: largest amplification wins at this working configuration
    assert rows.loc["t11,t12,t13", "rank"] == 1
    # the seven others tie: amplification |dz/dt2| and the same actuator range
    assert sorted(rows["rank"]) == [1] + [2] * 7


def test_given_stroke_and_flags():
    m, path, dg, _ = vertical_metrics()
    M = evaluate(dg, m, path, actuation="first", work=5.0, stroke=(2.0, 8.0))
    a = M.actuation
    # branch 0 starts at z = 5 (the start point): the stroke end z = 2 is not on it
    assert a[(a["branch"] == 0) & (a["s_work"] == 0.0)]["flag"].str.contains("not reached").all()
    ok = a[a["flag"] == ""]
    assert len(ok) and np.allclose(ok["stroke_lo"], 2.0, atol=1e-10)
    assert np.allclose(ok["stroke_hi"], 8.0, atol=1e-10)
    # a stroke crossing the fold z = L is flagged on every row
    M2 = evaluate(dg, m, path, actuation="first", work=5.0, stroke=(4.0, 15.0))
    assert M2.actuation["flag"].str.contains("not reached").all()
    assert (M2.actuation["rank"] >= 1).all()


def test_bad_input():
    m, path, dg, _ = vertical_metrics()
    with pytest.raises(InputError, match="outside every branch"):
        evaluate(dg, m, path, work=30.0)
    with pytest.raises(InputError, match="`stroke`"):
        evaluate(dg, m, path, work=5.0, stroke=(6.0, 8.0))
    with pytest.raises(InputError, match="`criterion`"):
        evaluate(dg, m, path, criterion="fastest")
    with pytest.raises(InputError, match="unknown joint"):
        evaluate(dg, m, path, actuation="t11,t12,t99")
    with pytest.raises(InputError, match="m = 3 joints"):
        evaluate(dg, m, path, actuation="t11,t12")
    with pytest.raises(InputError, match="`work`"):
        evaluate(dg, m, path, work=float("nan"))


def test_user_criterion_matches_builtin():
    m, path, dg, _ = vertical_metrics()
    acts = ["first", "second"]
    a = evaluate(dg, m, path, actuation=acts, work=5.0, criterion="actuator range").actuation
    b = evaluate(dg, m, path, actuation=acts, work=5.0,
                 criterion=lambda row: -row["actuator_range"]).actuation
    assert (a["rank"].to_numpy() == b["rank"].to_numpy()).all()


def test_circle_path_first_joints_removable():
    m = ThreeUS(R, ALPHA)
    path = circle(10.0, 10.0)
    dg = explore(m.problem(path), m.gyration(np.pi / 6, (1, 1, 1)), np.pi / 6,
                 lam_range=(-4 * np.pi, 4 * np.pi))
    M = evaluate(dg, m, path, actuation="first")
    sm = M.points[M.points["kind"] == "self-motion"]
    full = sm[sm["joints"] == "t11,t12,t13"]
    assert len(full) >= 1
    assert np.allclose(full[["t11", "t12", "t13"]].to_numpy(), np.pi / 2, atol=1e-6)
    assert full["detected_by"].str.startswith("first joints removable on this path").all()
    arch = M.points[M.points["kind"] == "architectural singularity"]
    assert set(full["branch"]) <= set(arch["branch"])


def test_four_bar_metrics():
    m = FourBar(2.0, 7.0, 8.0, 6.0)
    t3, t4 = (float(x) for x in m.freudenstein(0.3, 1))
    dg = explore(m.problem(), [t3, t4], 0.3, eps=1e-10)
    M = evaluate(dg, m, crank_path(), work=0.3)
    par = M.points[M.points["kind"] == "parallel singularity"]
    tog = m.toggle_positions()
    assert len(par) == 2
    assert np.max([np.min(np.abs((x - tog + np.pi) % (2 * np.pi) - np.pi))
                   for x in par["lam"]]) <= 1e-10
    # near a toggle the rocker is stationary: |dt2/dt4| ~ |t2 - t2*|^-1
    assert np.all(np.abs(par["exponent"] + 1.0) <= 0.05)
    (row,) = M.actuation.to_dict("records")
    # amplification = |dt2/dt4| at t2 = 0.3, closed form by differencing Freudenstein
    h = 1e-6
    d4 = (m.freudenstein(0.3 + h, 1)[1] - m.freudenstein(0.3 - h, 1)[1]) / (2 * h)
    assert row["amplification"] == pytest.approx(1 / abs(float(d4)), rel=1e-6)
    assert row["n_parallel_singularities"] == 0 and "parallel singularity" in row["stroke_ends"]


def test_save_and_json(tmp_path):
    m, path, dg, M = vertical_metrics()
    files = M.save(tmp_path)
    names = sorted(f.name for f in files)
    assert names == sorted(["points.csv", "points.md", "slopes.csv", "slopes.md",
                            "actuation.csv", "actuation.md", "ranges.csv", "ranges.md",
                            "metrics.json"])
    d = json.loads((tmp_path / "metrics.json").read_text())
    assert len(d["points"]) == len(M.points) and d["format"] == "flexkin-metrics/1"
    assert pd.read_csv(tmp_path / "actuation.csv").shape[0] == len(M.actuation)
    md = (tmp_path / "points.md").read_text().splitlines()
    assert md[0].startswith("| kind | lam |") and len(md) == len(M.points) + 2
    assert markdown_table(pd.DataFrame({"a": [1.5], "b": ["x|y"]})) == \
        "| a | b |\n|---|---|\n| 1.5 | x\\|y |\n"
    # infinite slopes (folds) are written as "inf"/"-inf", strict JSON without NaN
    assert {r["slope"] for r in d["slopes"] if isinstance(r["slope"], str)} <= {"inf", "-inf"}
    assert any(isinstance(r["slope"], str) for r in d["slopes"])


def test_cli_bad_input_fails_before_exploring(tmp_path):
    from flexkin.studies.cli import main
    out = str(tmp_path / "m")
    assert main(["metrics", "--actuation", "t11,t12,t99", "--out", out, "-q"]) == 2
    assert main(["metrics", "--actuation", "t11,t21,t12", "--out", out, "-q"]) == 2
    assert main(["metrics", "--stroke", "6:8", "--out", out, "-q", "--no-png"]) == 2
    assert main(["metrics", "--stroke", "8", "--out", out, "-q", "--no-png"]) == 2


@pytest.mark.slow
def test_cli_metrics(tmp_path, capsys):
    from flexkin.studies.cli import main
    out = tmp_path / "m"
    code = main(["metrics", "--actuation", "first;second", "--work", "5", "--out", str(out),
                 "-q"])
    assert code == 0
    for f in ("points.csv", "points.md", "slopes.csv", "slopes.md", "actuation.csv",
              "actuation.md", "metrics.json", "metrics.png"):
        assert (out / f).is_file(), f
    d = json.loads((out / "metrics.json").read_text())
    assert d["meta"]["command"][:2] == ["flexkin", "metrics"]
    assert set(d["meta"]["actuation"]) == {"t11,t12,t13", "t21,t22,t23"}
    text = capsys.readouterr().out
    assert "best" in text and "t11,t12,t13" in text
    assert main(["metrics", "--work", "30", "--out", str(out), "-q", "--no-png"]) == 2


@mp.workdps(40)
def test_ranges_table():
    m, path, dg, M = vertical_metrics()
    r = M.ranges.set_index("branch").loc[0]
    assert r["window"] == "branch"
    assert r["length"] == pytest.approx(dg.branches[0].branch.length, rel=1e-15)
    # branch 0: up plus_zero from z = 5 to the fold, down plus_pi to the planar (pi, 0)
    assert r["t21"] == pytest.approx(np.pi / 2, abs=1e-8)
    assert r["t11"] == pytest.approx(np.pi - float(plus_zero(mp.mpf(5))[0]), abs=1e-8)
    assert r["total"] == pytest.approx(3 * (r["t11"] + r["t21"]), rel=1e-8)
    # a crank-rocker: one period of the crank; the rocker swings between its
    # extremes cos t4 = ((a +- b)^2 - d^2 - c^2) / (2 d c)
    fb = FourBar(2.0, 7.0, 8.0, 6.0)
    t3, t4 = (float(x) for x in fb.freudenstein(0.3, 1))
    dg4 = explore(fb.problem(), [t3, t4], 0.3, eps=1e-10)
    M4 = evaluate(dg4, fb, crank_path(), work=0.3)
    (row,) = M4.ranges.to_dict("records")
    a, b, c, d = fb.a, fb.b, fb.c, fb.d
    swing = abs(np.arccos(((a + b) ** 2 - d * d - c * c) / (2 * d * c))
                - np.arccos(((a - b) ** 2 - d * d - c * c) / (2 * d * c)))
    assert row["window"] == "one period"
    assert row["t4"] == pytest.approx(swing, abs=1e-8)


def test_stroke_across_a_toggle_counts_the_parallel_singularity():
    """Four-bar, rocker driving, a stroke of the crank across the toggle t2 = 1.0579:
    the row counts one parallel singularity inside the stroke (and is not feasible)."""
    fb = FourBar(2.0, 7.0, 8.0, 6.0)
    t3, t4 = (float(x) for x in fb.freudenstein(0.3, 1))
    dg = explore(fb.problem(), [t3, t4], 0.3, eps=1e-10)
    tog = fb.toggle_positions()
    assert len([t for t in tog if 0.5 < t < 1.2]) == 1
    M = evaluate(dg, fb, crank_path(), work=0.8, stroke=(0.5, 1.2))
    (row,) = M.actuation.to_dict("records")
    assert row["flag"] == "" and row["n_parallel_singularities"] == 1
    assert row["stroke_lo"] == pytest.approx(0.5, abs=1e-10)
    assert row["stroke_hi"] == pytest.approx(1.2, abs=1e-10)
    M2 = evaluate(dg, fb, crank_path(), work=0.8, stroke=(0.5, 1.0))
    assert M2.actuation["n_parallel_singularities"].tolist() == [0]
