"""design.evaluation: one design evaluated (rows per actuation choice x path), its content
key, determinism, and metric values against the Appendix B closed forms."""

import json
import math
import pickle

import numpy as np
import pytest

from flexkin.design.evaluation import (DEFAULT_METRICS, METRICS, Design, DesignResult,
                                       PathChoice, Settings, design_key, evaluate_design,
                                       model_source)
from flexkin.errors import InputError, InputTypeError
from flexkin.models import screw_motion_branches

R, ALPHA = 10.0, math.pi / 2


def vertical_design(**kw):
    d = dict(model="three-us", params={"R": R, "alpha": ALPHA},
             paths=(PathChoice("vertical"),))
    d.update(kw)
    return Design(**d)


@pytest.fixture(scope="module")
def vertical_result():
    return evaluate_design(vertical_design(), Settings())


def _t1_t2(z):
    t1, t2 = screw_motion_branches(z, R, ALPHA)["plus_zero"]
    return float(t1), float(t2)


def test_amplification_against_appendix_b(vertical_result):
    # the start configuration at z = 5 is the screw motion plus_zero (identical legs):
    # |dz/dtheta| of the most-moving actuator = 1 / max |dt/dz| over the actuated joints,
    # here by a central difference of the closed form (error ~ h^2, h = 1e-4)
    h, z = 1e-4, 5.0
    (a1, a2), (b1, b2) = _t1_t2(z + h), _t1_t2(z - h)
    d1, d2 = abs(a1 - b1) / (2 * h), abs(a2 - b2) / (2 * h)
    rows = {r["actuation"]: r for r in vertical_result.rows}
    assert len(rows) == 8
    assert rows["t11,t12,t13"]["amplification"] == pytest.approx(1 / d1, rel=1e-6)
    assert rows["t21,t22,t23"]["amplification"] == pytest.approx(1 / d2, rel=1e-6)
    assert rows["t11,t22,t13"]["amplification"] == pytest.approx(1 / max(d1, d2), rel=1e-6)


def test_stroke_is_the_screw_motion_between_z0_and_the_fold(vertical_result):
    # the start point is a junction, not a stroke end: the stroke of the start
    # configuration runs from the planar configuration (z = 0, bifurcation point) to
    # the fold z = L = R sqrt(2) (Appendix B); for the all-first choice the actuator
    # range is that of t1 between the two ends, from the closed form
    L = R * math.sqrt(2.0)
    r = next(r for r in vertical_result.rows if r["actuation"] == "t11,t12,t13")
    assert r["stroke_lo"] == pytest.approx(0.0, abs=1e-9)
    assert r["stroke_hi"] == pytest.approx(L, rel=1e-10)
    assert r["stroke_length"] == pytest.approx(L, rel=1e-10)
    assert r["stroke_ends"].startswith("bifurcation") and r["stroke_ends"].endswith("fold")
    t1_L, _ = _t1_t2(L)
    t1_0, _ = _t1_t2(0.0)
    assert r["actuator_range"] == pytest.approx(abs(t1_L - t1_0), rel=1e-4)  # 801 samples
    assert r["stroke_ratio"] == pytest.approx(L / r["actuator_range"], rel=1e-12)
    # every joint, passive ones included, over the stroke: the larger of the ranges of
    # t1 and t2 on the closed form (dense in z; 801 samples per branch in the code)
    zs = np.linspace(0.0, L, 20001)
    fam = screw_motion_branches(zs, R, ALPHA)["plus_zero"]
    expect = max(np.ptp(np.asarray(fam[0], float)), np.ptp(np.asarray(fam[1], float)))
    for row in vertical_result.rows:
        assert row["max_joint_range"] == pytest.approx(expect, rel=1e-4)
    assert r["feasible"] is True and r["n_parallel_singularities"] == 0
    assert r["working_lam"] == 5.0 and "+" in r["working_branch"]


def test_diagram_counts_and_ranking(vertical_result):
    # the screw-motion diagram of the paper: 16 folds at z = +-L, 2 multiple
    # bifurcation points at z = 0 (flexkin diagram's default, studies.diagram_cli)
    for r in vertical_result.rows:
        assert r["n_folds"] == 16 and r["n_bifurcations"] == 2 and r["n_branches"] == 17
    ranks = {r["actuation"]: r["rank"] for r in vertical_result.ranking}
    # the all-first choice has by far the largest amplification (102.9 vs 9.68)
    assert ranks["t11,t12,t13"] == 1 and sorted(ranks.values())[1] == 2
    assert [r["rank"] for r in vertical_result.rows] == \
        [ranks[r["actuation"]] for r in vertical_result.rows]
    assert {r["path"] for r in vertical_result.ranking} == {"vertical"}


def test_default_metrics_are_the_row_columns(vertical_result):
    r = vertical_result.rows[0]
    assert list(r) == ["actuation", "path", *DEFAULT_METRICS]
    assert all(METRICS[m].per_row for m in DEFAULT_METRICS)
    assert not any(METRICS[m].per_row for m in ("workspace_volume", "lower_volume"))


def test_deterministic_json_and_round_trip(vertical_result):
    again = evaluate_design(vertical_design(), Settings())

    def strip(res):
        d = json.loads(res.to_json())
        d.pop("seconds")
        return json.dumps(d, sort_keys=True)

    assert strip(again) == strip(vertical_result)
    back = DesignResult.from_json(vertical_result.to_json())
    assert back.to_json() == vertical_result.to_json()
    assert back.key == design_key(vertical_design(), Settings())


def test_requested_metrics_only_and_given_stroke():
    d = vertical_design(actuation=("first", "second"),
                        paths=(PathChoice("vertical", work=8.0, stroke=(2.0, 12.0)),),
                        metrics=("amplification", "stroke_lo", "stroke_hi", "flag", "rank"))
    res = evaluate_design(d)
    assert [r["actuation"] for r in res.rows] == ["t11,t12,t13", "t21,t22,t23"]
    for r in res.rows:
        assert set(r) == {"actuation", "path", "amplification", "stroke_lo", "stroke_hi",
                          "flag", "rank"}
        # the given stroke passes the start point z = 5 (a junction of two branches)
        assert r["stroke_lo"] == pytest.approx(2.0, abs=1e-10)
        assert r["stroke_hi"] == pytest.approx(12.0, abs=1e-10)
        assert r["flag"] == ""
    h = 1e-4
    (a1, _), (b1, _) = _t1_t2(8.0 + h), _t1_t2(8.0 - h)
    assert res.rows[0]["amplification"] == pytest.approx(2 * h / abs(a1 - b1), rel=1e-6)
    # beyond the fold: the stroke end is not reached, flagged, infeasible
    d2 = vertical_design(actuation="first", metrics=("stroke_hi", "flag", "feasible"),
                         paths=(PathChoice("vertical", stroke=(1.0, 15.0)),))
    r = evaluate_design(d2).rows[0]
    assert "stroke end 15 not reached" in r["flag"] and r["feasible"] is False
    assert r["stroke_hi"] == pytest.approx(R * math.sqrt(2.0), rel=1e-9)


def test_stroke_must_contain_the_default_working_point():
    # the vertical path starts (and works) at z = 5 by default
    d = vertical_design(actuation="first", paths=(PathChoice("vertical", stroke=(6.0, 9.0)),))
    with pytest.raises(InputError, match=r"`stroke` = \[6.0, 9.0\] of path vertical must "
                                         r"contain the working point z = 5"):
        evaluate_design(d)


def test_work_not_reached_is_an_input_error():
    d = vertical_design(actuation="first", paths=(PathChoice("vertical", work=19.0),))
    with pytest.raises(InputError, match="`work` = 19 is not reached"):
        evaluate_design(d)


# --- the key ---------------------------------------------------------------------------
from _two_link import ARM as USER  # noqa: E402  (the user model file's text)


def test_key_changes_with_everything_that_determines_the_result(tmp_path, monkeypatch):
    import flexkin

    base, s = vertical_design(), Settings()
    k0 = design_key(base, s)
    assert len(k0) == 64 and int(k0, 16) >= 0
    # the same content, written differently: same key
    same = Design("three-us", (("alpha", ALPHA), ("R", R)), actuation="all",
                  paths=(PathChoice("vertical", {}),))
    assert design_key(same, Settings(order=20, eps=1e-6)) == k0
    assert design_key(Design.from_dict(json.loads(json.dumps(base.to_dict()))), s) == k0
    variants = [
        vertical_design(params={"R": R, "alpha": ALPHA + 1e-15}),  # repr-exact floats
        vertical_design(actuation=("first",)),
        vertical_design(paths=(PathChoice("vertical", work=6.0),)),
        vertical_design(paths=(PathChoice("vertical", {"rho": 1.0, "phi": 0.0}),)),
        vertical_design(metrics=("amplification",)),
        Design("four-bar"),
    ]
    # the vertical path's default fixed parameters written out: the same evaluation
    assert design_key(vertical_design(paths=(PathChoice("vertical", {"rho": 0.0, "phi": 0.0}),)),
                      s) == k0
    keys = {design_key(d, s) for d in variants}
    assert len(keys) == len(variants) and k0 not in keys
    for s2 in (Settings(order=19), Settings(eps=2e-6), Settings(workspace_grid=0.2),
               Settings(criterion="actuator range")):
        assert design_key(base, s2) != k0
    monkeypatch.setattr(flexkin, "__version__", "0.0.0-other")
    assert design_key(base, s) != k0
    monkeypatch.undo()
    assert design_key(base, s) == k0

    # a user model: its file's text is part of the key
    f = tmp_path / "arm.py"
    f.write_text(USER, encoding="utf-8")
    d = Design(f"{f}:TwoLink", paths=(PathChoice("line", lam0=0.5),))
    k1 = design_key(d, s)
    assert design_key(d, s) == k1 and model_source(d.model) == USER
    f.write_text(USER + "\n# an edit\n", encoding="utf-8")
    assert design_key(d, s) != k1
    f.write_text(USER, encoding="utf-8")
    assert design_key(d, s) == k1


def test_user_model_evaluates(tmp_path):
    f = tmp_path / "arm.py"
    f.write_text(USER, encoding="utf-8")
    d = Design(f"{f}:TwoLink", paths=(PathChoice("line", lam0=0.5),),
               metrics=("amplification", "stroke_lo", "stroke_hi"))
    res = evaluate_design(d)
    assert [r["actuation"] for r in res.rows] == ["q1,q2"]
    # two actuators driving a 2-dof output along a line: |dx/ds| / max |dq/ds| > 0
    assert res.rows[0]["amplification"] > 0
    assert res.rows[0]["stroke_lo"] < 0.5 < res.rows[0]["stroke_hi"]


def test_pickle_and_dict_round_trip():
    d = vertical_design(actuation=[["t11", "t12", "t13"], "second"],
                        paths=(PathChoice("circle", {"z": 8.0, "rho": 5.0}, lam0=0.5),
                               PathChoice("vertical")))
    assert d.actuation == ("t11,t12,t13", "second")
    assert d.paths[0].params == (("rho", 5.0), ("z", 8.0))
    assert pickle.loads(pickle.dumps(d)) == d
    assert Design.from_dict(d.to_dict()) == d
    s = Settings(order=18, workspace_grid=0.3)
    assert pickle.loads(pickle.dumps(s)) == s and Settings.from_dict(s.to_dict()) == s
    assert d.paths[0].label == "circle(rho=5, z=8)"


@pytest.mark.parametrize("kw, match", [
    (dict(order=1), r"`order` must be an integer in \[2, 60\], got 1"),
    (dict(order=2.5), "`order` must be an integer"),
    (dict(eps=0.0), "`eps` must be > 0"),
    (dict(residual_tol=math.inf), "`residual_tol` must be finite"),
    (dict(workspace_grid=4.0), r"`workspace_grid` must be an azimuth step in \(0, pi\]"),
    (dict(workspace_n_rho=1), "`workspace_n_rho` must be an integer >= 2"),
    (dict(criterion="speed"), "`criterion` must be one of 'amplification', 'actuator range'"),
])
def test_settings_validated(kw, match):
    with pytest.raises((InputError, InputTypeError), match=match):
        Settings(**kw)


def test_design_validated():
    with pytest.raises(InputError, match="unknown metric 'speed' in `metrics`.*amplification"):
        vertical_design(metrics=("speed",))
    with pytest.raises(InputError, match="`path.stroke`.*must contain the working point"):
        PathChoice("vertical", work=5.0, stroke=(6.0, 8.0))
    with pytest.raises(InputError, match="`path.lam` must satisfy lo < hi"):
        PathChoice("vertical", lam=(3.0, 1.0))
    with pytest.raises(InputTypeError, match="`params.alpha` must be a number"):
        vertical_design(params={"alpha": "90deg"})
    with pytest.raises(InputError, match="unknown model 'five-bar'.*three-us, four-bar"):
        design_key(Design("five-bar"), Settings())
    with pytest.raises(InputError, match="unknown parameter 'beta' for model three-us"):
        evaluate_design(vertical_design(params={"beta": 1.0}))
    with pytest.raises(InputError, match="unknown path 'spiral' for model three-us.*vertical"):
        evaluate_design(vertical_design(paths=(PathChoice("spiral"),)))
    with pytest.raises(InputError, match="path circle of model three-us needs the parameter"):
        evaluate_design(vertical_design(paths=(PathChoice("circle", {"rho": 5.0}),)))
    with pytest.raises(InputError, match="unknown joint 't31'"):
        evaluate_design(vertical_design(actuation=("t31,t12,t13",)))


# --- the circle path: a closed branch through the start -------------------------------------
@pytest.fixture(scope="module")
def circle_result():
    d = Design("three-us", {"R": R, "alpha": ALPHA},
               paths=(PathChoice("circle", {"rho": 5.0, "z": 8.0}, lam0=math.radians(30)),))
    return evaluate_design(d)


def test_circle_rows_against_the_metrics_tables(circle_result):
    # the same diagram through design.metrics.evaluate: the amplification at the start
    # point is its row at (branch 0, s_work = 0); every stroke end named a parallel
    # singularity is one of the choice's parallel singularities (modulo 2 pi)
    from flexkin.continuation import explore
    from flexkin.design.metrics import evaluate
    from flexkin.models import circle
    from flexkin.models.registry import MODELS

    mech = MODELS["three-us"].cls(R=R, alpha=ALPHA)
    path = circle(5.0, 8.0)
    lam0 = math.radians(30)
    u0, _ = MODELS["three-us"].start(mech, path, lam0)
    dg = explore(mech.problem(path), u0, lam0, lam_range=(-4 * math.pi, 4 * math.pi))
    met = evaluate(dg, mech, path)
    act = met.actuation
    pts = met.points
    assert len(circle_result.rows) == 8
    for r in circle_result.rows:
        ref = act[(act["actuation"] == r["actuation"]) & (act["branch"] == 0)
                  & (act["s_work"] == 0.0)]
        assert len(ref) == 1
        assert r["amplification"] == pytest.approx(float(ref["amplification"].iloc[0]),
                                                   rel=1e-12)
        assert r["stroke_lo"] < lam0 < r["stroke_hi"]
        par = pts[(pts["kind"] == "parallel singularity")
                  & (pts["actuation"] == r["actuation"])]["lam"].to_numpy()
        lo_kind, hi_kind = r["stroke_ends"].split(" .. ")
        for kind, lam in ((lo_kind, r["stroke_lo"]), (hi_kind, r["stroke_hi"])):
            if kind == "parallel singularity":
                d = np.abs((par - lam + math.pi) % (2 * math.pi) - math.pi)
                # the stroke ends at the arc-length located on the Taylor polynomials;
                # the table's point is refined on the exact curve: a few 1e-6 apart
                assert d.min() < 1e-5, (r["actuation"], lam, par)
        if r["stroke_ends"] == "one turn .. one turn":
            # no event on the closed curve: the stroke is the whole circle
            assert r["stroke_length"] == pytest.approx(2 * math.pi, rel=1e-12)
            assert r["n_parallel_singularities_diagram"] == 0
    assert any(r["stroke_ends"] == "one turn .. one turn" for r in circle_result.rows)
    assert [p["rank"] for p in circle_result.ranking].count(1) >= 1


def test_work_away_from_the_start_keeps_the_junction():
    # at z = 8 the working configuration is on the rising branch; the usable stroke still
    # runs through the start point z = 5 down to the planar configuration z = 0
    d = vertical_design(actuation="first", paths=(PathChoice("vertical", work=8.0),),
                        metrics=("stroke_lo", "stroke_hi", "working_lam", "amplification"))
    r = evaluate_design(d).rows[0]
    assert r["working_lam"] == 8.0
    assert r["stroke_lo"] == pytest.approx(0.0, abs=1e-9)
    assert r["stroke_hi"] == pytest.approx(R * math.sqrt(2.0), rel=1e-10)
    h = 1e-4
    (a1, _), (b1, _) = _t1_t2(8.0 + h), _t1_t2(8.0 - h)
    assert r["amplification"] == pytest.approx(2 * h / abs(a1 - b1), rel=1e-6)


# --- workspace metrics ------------------------------------------------------------------
def test_workspace_metrics_reduction_and_only_on_request(monkeypatch):
    # the reduction of a Workspace to the per-design metrics, on a stand-in result
    from types import SimpleNamespace

    import flexkin.design.reachable as reachable

    parts = [SimpleNamespace(sense="G", volume=10.0, upper=True, n_lines=9),
             SimpleNamespace(sense="G", volume=1.5, upper=False, n_lines=3),
             SimpleNamespace(sense="G", volume=0.25, upper=False, n_lines=1),
             SimpleNamespace(sense="assembly", volume=11.75, upper=True, n_lines=9)]
    calls = []

    def fake(mech, options=None, **kw):
        calls.append(options)
        return SimpleNamespace(volume=11.75, volume_error=0.5, z_max=7.0, rho_max=3.0,
                               empty=False, parts=parts, to_dict=lambda: {"volume": 11.75, "seconds": 1.0})

    monkeypatch.setattr(reachable, "workspace", fake)
    s = Settings(workspace_grid=math.radians(30), workspace_n_rho=4, workspace_rho_tol=0.5)
    only = Design("three-us", metrics=("workspace_volume", "lower_volume", "n_parts_G",
                                       "n_parts_assembly", "z_max", "rho_max",
                                       "workspace_volume_error"))
    res = evaluate_design(only, s)
    assert res.rows == [{"actuation": "", "path": "", "workspace_volume": 11.75,
                         "lower_volume": 1.75, "n_parts_G": 3, "n_parts_assembly": 1,
                         "z_max": 7.0, "rho_max": 3.0, "workspace_volume_error": 0.5}]
    assert res.ranking == [] and res.meta["workspace"] == {"volume": 11.75}
    (opts,) = calls
    assert (opts.dphi, opts.n_rho, opts.rho_tol, opts.seed) == (math.radians(30), 4, 0.5, 0)
    # with per-row metrics: one workspace per design, its values on every row
    mixed = vertical_design(actuation=("first", "second"),
                            metrics=("amplification", "lower_volume"))
    rows = evaluate_design(mixed, s).rows
    assert len(calls) == 2 and [r["lower_volume"] for r in rows] == [1.75, 1.75]
    # not requested: not computed
    evaluate_design(vertical_design(actuation="first", metrics=("amplification",)), s)
    assert len(calls) == 2


@pytest.mark.slow
def test_workspace_metrics_on_a_coarse_grid():
    # the real workspace: the axis line reaches z = L = 2 R sin(alpha / 2) exactly (a fold)
    alpha = math.radians(45)
    s = Settings(workspace_grid=math.radians(30), workspace_n_rho=2, workspace_rho_tol=2.0)
    d = Design("three-us", {"R": R, "alpha": alpha},
               metrics=("workspace_volume", "workspace_volume_error", "z_max", "n_parts_G",
                        "lower_volume"))
    (r,) = evaluate_design(d, s).rows
    assert r["z_max"] == pytest.approx(2 * R * math.sin(alpha / 2), rel=1e-10)
    assert r["workspace_volume"] > 0 and r["workspace_volume_error"] >= 0
    assert 0 <= r["lower_volume"] < r["workspace_volume"] and r["n_parts_G"] >= 1


def test_from_dict_refuses_unknown_keys():
    with pytest.raises(InputError, match=r"unknown key 'ordre' in a settings \(allowed: "
                                         r"order, eps"):
        Settings.from_dict({"ordre": 3})
    with pytest.raises(InputError, match=r"unknown key 'param' in a design"):
        Design.from_dict({"model": "three-us", "param": {}})
    with pytest.raises(InputError, match=r"unknown key 'rh' in a path"):
        PathChoice.from_dict({"name": "circle", "rh": 1.0})


def test_self_motion_circle_architectural_singularity_is_infeasible():
    # on the circle (rho, z) = (L2, L1) = (10, 10) the start is the closed-form gyration
    # (legs in mode 1); driving all second joints, [R_p R_X] is singular on that whole
    # branch (design.metrics: "architectural singularity"): the row is flagged, not feasible
    d = vertical_design(actuation=("second", "t21,t12,t23"),
                        paths=(PathChoice("circle", {"rho": 10.0, "z": 10.0}),),
                        metrics=("flag", "feasible", "rank"))
    res = evaluate_design(d)
    second, mixed = res.rows
    assert "parallel singular on the whole branch" in second["flag"]
    assert second["feasible"] is False and second["rank"] == 2
    assert mixed["flag"] == "" and mixed["feasible"] is True and mixed["rank"] == 1
    assert "gyration" in res.meta["paths"][0]["start"]


def test_a_design_with_or_without_its_defaults_has_one_key():
    # the defaults the evaluation fills in (model parameters, default path, its fixed
    # parameters, default metrics) written out or not: one evaluation, one key
    from flexkin.models import ThreeUS

    s = Settings()
    bare = Design("three-us")
    m = ThreeUS()
    full = Design("three-us", {"R": m.R, "alpha": m.alpha},
                  paths=(PathChoice("vertical", {"rho": 0.0, "phi": 0.0}),),
                  metrics=DEFAULT_METRICS)
    assert design_key(bare, s) == design_key(full, s)
    assert design_key(Design("three-us", paths=(PathChoice("vertical"),)), s) == \
        design_key(full, s)
    # and a value that differs from a default still changes it
    assert design_key(Design("three-us", {"R": m.R + 1.0}), s) != design_key(bare, s)
    assert design_key(Design("three-us", paths=(PathChoice("vertical", {"rho": 1.0}),)),
                      s) != design_key(bare, s)
