"""studies.optimise_run: a study's [optimise] block end to end (NLopt, then flexure sizing).

The default tests run a cheaper variant of the bundled ``optimise_amplification`` study
(one actuation choice, 8 evaluations) written in a temporary directory; the bundled study
itself, against an independent dense sweep of ``evaluate_design``, is slow-marked.
Independent checks: the constraints re-evaluated at the optimum by ``evaluate_design``;
the flexure's bounds, peak effort and output stiffness recomputed from ``k`` on a branch
traced here from the closed-form screw motion (Appendix B), and its optimality by
``scipy.optimize.linprog`` on the same sampled data.
"""

import json
import math
import pathlib

import numpy as np
import pytest

from flexkin.design.evaluation import Design, PathChoice, Settings, evaluate_design
from flexkin.errors import InputError, InputTypeError
from flexkin.studies.optimise_run import run_optimise
from flexkin.studies.spec import BUNDLED, load_study
from flexkin.studies.store import Store

BUNDLED_TEXT = pathlib.Path(BUNDLED["optimise_amplification"]).read_text()
MAX_EVALS = 8


def _variant(**replace):
    text = BUNDLED_TEXT.replace('actuation = ["first", "second"]', 'actuation = ["first"]')
    text = text.replace("max_evals = 40", f"max_evals = {MAX_EVALS}")
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new)
    return text


@pytest.fixture(scope="module")
def cheap(tmp_path_factory):
    out = tmp_path_factory.mktemp("optimise_run")
    study = load_study(_variant())
    doc = run_optimise(study, None, out, progress=False)
    return study, out, doc


def _run(doc):
    (combo,) = doc["combinations"]
    (run,) = combo["runs"]
    return run


def test_outputs_and_keys(cheap):
    study, out, doc = cheap
    on_disk = json.loads((out / "optimise.json").read_text())
    assert on_disk == json.loads(json.dumps(doc))
    for key in ("study", "algorithm", "variables", "objective", "constraints", "combinations",
                "best", "n_evals", "n_computed", "cache_hits", "files", "flexure_table"):
        assert key in doc, key
    run = _run(doc)
    for key in ("algorithm", "status", "message", "code", "x", "x_deg", "objective",
                "constraints", "n_evals", "n_computed", "cache_hits", "rank", "flexure"):
        assert key in run, key
    assert run["algorithm"] == "COBYLA" and run["rank"] == 1 and run["choice"] == "t11,t12,t13"
    # the result code in words; the budget of the variant is used up
    assert run["status"] == "MAXEVAL_REACHED" and "max_evals" in run["message"]
    assert run["n_evals"] == MAX_EVALS and run["n_computed"] + run["cache_hits"] == MAX_EVALS
    assert math.isclose(run["x_deg"]["alpha"], math.degrees(run["x"]["alpha"]), rel_tol=1e-15)
    lo, hi = doc["variables"]["alpha"]
    assert lo <= run["x"]["alpha"] <= hi
    for name in ("optimise_history.png", "flexure.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10000, name
    assert doc["files"] == {"history": "optimise_history.png", "flexure": "flexure.png"}
    assert doc["best"]["choice"] == "t11,t12,t13" and doc["best"]["x"] == run["x"]
    assert doc["summary"]["best"] == doc["best"] and doc["summary"]["flexure"] == "done"
    assert doc["summary"]["n_evals"] == doc["n_evals"] == MAX_EVALS
    # the history is in the store
    with Store(out) as st:
        assert len(st.history(run["run"])) == MAX_EVALS


def test_constraints_hold_at_the_optimum(cheap):
    study, out, doc = cheap
    run = _run(doc)
    assert all(c["holds"] for c in run["constraints"])
    # re-evaluated independently at x
    d = Design("three-us", {"R": 10.0, "alpha": run["x"]["alpha"]}, actuation=("first",),
               paths=(PathChoice("vertical", lam0=5.0, work=5.0),),
               metrics=("amplification", "stroke_lo", "stroke_hi", "feasible"))
    (row,) = evaluate_design(d, Settings()).rows
    assert row["stroke_lo"] <= 2.5 + 1e-9 and row["stroke_hi"] >= 7.5 and row["feasible"]
    assert math.isclose(row["amplification"], run["objective"]["value"], rel_tol=1e-9)
    # the start point (90deg) is feasible, so the answer cannot be worse than it
    d90 = Design("three-us", {"R": 10.0, "alpha": math.pi / 2}, actuation=("first",),
                 paths=(PathChoice("vertical", lam0=5.0, work=5.0),),
                 metrics=("amplification",))
    assert run["objective"]["value"] > evaluate_design(d90).rows[0]["amplification"]


def _stroke_data(alpha, flex):
    """The stroke's sampled kinematics on a branch traced here from the closed-form screw
    motion at the stroke's lower end (plus_zero family: the start configuration of the
    vertical path)."""
    from flexkin.continuation import continue_branch
    from flexkin.design.flexure import FlexureOptions, stroke_data
    from flexkin.models import ThreeUS, screw_motion_branches, screw_motion_state, vertical

    lo, hi = flex["stroke"]
    m = ThreeUS(10.0, alpha)
    u = screw_motion_state(*screw_motion_branches(lo, 10.0, alpha)["plus_zero"])
    b = continue_branch(m.problem(vertical()), u, lo, lam_range=(lo, hi), eps=1e-10)
    opts = FlexureOptions.from_dict(flex["options"])
    return opts, stroke_data(m, b, "first", opts, path=vertical())


def test_flexure_of_the_optimum_is_feasible_and_optimal(cheap):
    from scipy.optimize import linprog

    from flexkin.design.flexure import hinge_bounds

    study, out, doc = cheap
    run = _run(doc)
    flex = run["flexure"]
    assert flex["status"] == "done" and flex["stroke"] == [3.0, 7.0] and flex["work"] == 5.0
    joints = list(flex["k"])
    k = np.array([flex["k"][j] for j in joints])
    k_lo = np.array([flex["k_lo"][j] for j in joints])
    k_hi = np.array([flex["k_hi"][j] for j in joints])
    assert np.all(k >= k_lo * (1 - 1e-9)) and np.all(k <= k_hi * (1 + 1e-9))
    opts, data = _stroke_data(run["x"]["alpha"], flex)
    assert list(data.joints) == joints
    theta0 = data.theta[data.i_work]
    # the bounds from the hinge model and each hinge's largest deflection
    defl = np.abs(np.vstack([data.theta, data.dense_theta]) - theta0).max(axis=0)
    for j, name in enumerate(joints):
        b = hinge_bounds(opts, defl[j])
        assert math.isclose(b[0], k_lo[j], rel_tol=1e-6), name
        assert math.isclose(b[1], k_hi[j], rel_tol=1e-6), name
    # the actuator torques tau = G^T diag(k) (theta - theta0) at the samples
    tau = np.einsum("inm,n,in->im", data.G, k, data.theta - theta0)
    assert math.isclose(np.abs(tau).max(), flex["peak_effort"], rel_tol=1e-6)
    stiffness = float(k @ data.dtheta[data.i_work] ** 2)
    assert stiffness >= flex["K_min"] * (1 - 1e-6)
    assert math.isclose(stiffness, flex["stiffness"], rel_tol=1e-6)
    # optimal: the LP min t s.t. |A k| <= t, c.k >= K_min, k_lo <= k <= k_hi (linprog)
    A = np.einsum("inm,in->imn", data.G, data.theta - theta0).reshape(-1, len(joints))
    c = data.dtheta[data.i_work] ** 2
    s = k_hi  # scaled variables y = k / k_hi
    ones = -np.ones((A.shape[0], 1))
    A_ub = np.vstack([np.hstack([A * s, ones]), np.hstack([-A * s, ones]),
                      np.hstack([-(c * s)[None, :], [[0.0]]])])
    b_ub = np.concatenate([np.zeros(2 * A.shape[0]), [-flex["K_min"]]])
    lp = linprog(np.r_[np.zeros(len(joints)), 1.0], A_ub=A_ub, b_ub=b_ub,
                 bounds=[(lo_ / hi_, 1.0) for lo_, hi_ in zip(k_lo, k_hi)] + [(0, None)],
                 method="highs")
    assert lp.status == 0
    assert math.isclose(lp.fun, flex["peak_effort"], rel_tol=1e-5)
    # hinge dimensions realise k (leaf: k = E w t^3 / (12 l)) under the stress limit
    for h, kj in zip(flex["hinges"], k):
        assert math.isclose(opts.E * h["w"] * h["t"] ** 3 / (12 * h["l"]), kj, rel_tol=1e-5)
        assert h["stress"] <= opts.sigma_allow * (1 + 1e-6)
        assert opts.t_min * (1 - 1e-6) <= h["t"] <= opts.t_max * (1 + 1e-6)
    assert any("output stiffness" in b for b in flex["binding"])


def test_resumed_call_computes_nothing(cheap):
    study, out, doc = cheap
    again = run_optimise(study, None, out, progress=False)
    run0, run1 = _run(doc), _run(again)
    assert run1["n_computed"] == 0 and run1["cache_hits"] == run1["n_evals"] == MAX_EVALS
    assert again["n_computed"] == 0 and again["cache_hits"] == again["n_evals"]
    assert run1["x"] == run0["x"] and run1["objective"] == run0["objective"]
    assert run1["flexure"]["k"] == pytest.approx(run0["flexure"]["k"], rel=1e-9)


def test_a_rerun_takes_the_flexure_sizing_from_the_store(cheap, tmp_path):
    """The sizing of an optimum is stored under its content key: a rerun on the same store
    computes no sizing (counted, and size_optimum never called), with the same answer; a
    changed [flexure] table computes it again, once."""
    import flexkin.studies.optimise_run as orun

    study, out, doc = cheap
    assert doc["flexure_computed"] == 1 and doc["flexure_from_store"] == 0
    assert _run(doc)["flexure"]["from_store"] is False
    calls = []
    real = orun.size_optimum

    def counting(*a, **k):
        calls.append(a)
        return real(*a, **k)

    orun.size_optimum = counting
    try:
        with Store(out) as st:
            again = run_optimise(study, st, tmp_path / "again", progress=False)
            assert len(st.derived_keys("flexure")) >= 1
        assert calls == [] and again["flexure_computed"] == 0
        assert again["flexure_from_store"] == 1 and again["summary"]["flexure_computed"] == 0
        f0, f1 = _run(doc)["flexure"], _run(again)["flexure"]
        assert f1["from_store"] is True
        assert {k: v for k, v in f1.items() if k != "from_store"} == \
            {k: v for k, v in json.loads(json.dumps(f0)).items() if k != "from_store"}
        # the figure is drawn from the stored record
        assert (tmp_path / "again" / "flexure.png").stat().st_size > 0
        # apply_to selects optima, it does not change a sizing: same key
        same = _variant(**{'apply_to = "best"': 'apply_to = "all"'})
        with Store(out) as st:
            got = run_optimise(load_study(same), st, tmp_path / "same", progress=False)
        assert calls == [] and got["flexure_from_store"] == 1
        # a changed flexure spec: computed again, once, then stored
        changed = _variant(**{"K_min = 1.0": "K_min = 2.0"})
        with Store(out) as st:
            got = run_optimise(load_study(changed), st, tmp_path / "changed", progress=False)
            assert (got["flexure_computed"], got["flexure_from_store"]) == (1, 0)
            assert len(calls) == 1
            assert _run(got)["flexure"]["stiffness"] >= 2.0 * (1 - 1e-6)
            got = run_optimise(load_study(changed), st, tmp_path / "changed", progress=False)
            assert (got["flexure_computed"], got["flexure_from_store"]) == (0, 1)
            assert len(calls) == 1
    finally:
        orun.size_optimum = real


def test_flexure_key_names_what_determines_a_sizing(cheap):
    from flexkin.studies.optimise_run import flexure_key

    study, out, doc = cheap
    d = Design.from_dict(_run(doc)["design"])
    t = dict(study.flexure)
    k = flexure_key(d, study.settings, "t11,t12,t13", t, 0)
    assert k == flexure_key(d, study.settings, "t11,t12,t13", dict(t, apply_to="all"), 0)
    assert k != flexure_key(d, study.settings, "t21,t22,t23", t, 0)
    assert k != flexure_key(d, study.settings, "t11,t12,t13", dict(t, K_min=1.5), 0)
    assert k != flexure_key(d, Settings(order=12), "t11,t12,t13", t, 0)
    moved = Design.from_dict({**d.to_dict(), "params": {**d.to_dict()["params"], "alpha": 1.0}})
    assert k != flexure_key(moved, study.settings, "t11,t12,t13", t, 0)


def test_apply_to_best_sizes_the_rank_one_optimum_all_sizes_every_one(tmp_path):
    """Two actuation choices, 3 evaluations each: with apply_to = "best" (the default) only
    the rank-1 feasible optimum is sized, the other is skipped with the reason; "all"
    sizes both (the rank-1 sizing then taken from the store)."""
    base = BUNDLED_TEXT.replace("max_evals = 40", "max_evals = 3")
    study = load_study(base.replace('apply_to = "best"\n', ""))     # the default
    doc = run_optimise(study, None, tmp_path, progress=False)
    assert doc["flexure_apply_to"] == "best"
    runs = sorted(doc["combinations"][0]["runs"], key=lambda r: r["rank"])
    assert [r["rank"] for r in runs] == [1, 2] and all(r["feasible"] for r in runs)
    assert runs[0]["flexure"]["status"] == "done"
    assert runs[1]["flexure"] == {"status": "skipped", "reason": "apply_to = 'best': rank 2 "
                                  "of its combination, the best feasible is rank 1"}
    assert doc["flexure_computed"] == 1
    every = load_study(base.replace('apply_to = "best"', 'apply_to = "all"'))
    doc = run_optimise(every, None, tmp_path, progress=False)
    runs = sorted(doc["combinations"][0]["runs"], key=lambda r: r["rank"])
    assert [r["flexure"]["status"] for r in runs] == ["done", "done"]
    assert [r["flexure"]["from_store"] for r in runs] == [True, False]
    assert (doc["flexure_computed"], doc["flexure_from_store"]) == (1, 1)


@pytest.mark.parametrize("value, shown", [('"first"', r"'first' \(a string\)"),
                                          ("1", r"1 \(an integer\)"),
                                          ("true", r"True \(a boolean\)")])
def test_bad_apply_to_names_the_key_and_the_allowed_values(value, shown):
    bad = _variant(**{'apply_to = "best"': f"apply_to = {value}"})
    with pytest.raises(InputError, match=r"`flexure.apply_to` must be one of 'best', 'all', "
                                         rf"got {shown}"):
        load_study(bad)


def test_infeasible_flexure_requirement_is_recorded(cheap, tmp_path):
    study, out, doc = cheap
    text = _variant(**{"K_min = 1.0": "K_min = 1e7"})
    (tmp_path / "flexure.png").write_bytes(b"stale")
    with Store(out) as st:                   # the same evaluations: all from the store
        got = run_optimise(load_study(text), st, tmp_path, progress=False)
    run = _run(got)
    assert run["cache_hits"] == run["n_evals"] and run["x"] == _run(doc)["x"]
    flex = run["flexure"]
    assert flex["status"] == "infeasible" and flex["requirement"] == "output stiffness"
    assert "output stiffness >= 1e+07 cannot be reached" in flex["error"]
    # the largest reachable stiffness is that with every hinge at its upper bound
    assert 0 < flex["reachable"] < 1e7
    assert json.loads((tmp_path / "optimise.json").read_text())["combinations"][0]["runs"][0][
        "flexure"]["error"] == flex["error"]
    assert not (tmp_path / "flexure.png").exists()      # no stale figure of another optimum
    assert (tmp_path / "optimise_history.png").exists() and "flexure" not in got["files"]


def test_errors_are_clear_and_raised_before_any_evaluation(tmp_path):
    bad = _variant(**{"K_min = 1.0": "Kmin = 1.0"})
    with pytest.raises(InputError, match=r"unknown key `flexure.Kmin`; the allowed keys are"):
        run_optimise(load_study(bad), None, tmp_path, progress=False)
    assert not (tmp_path / "store.sqlite").exists()
    neg = _variant(**{"sigma_allow = 400.0": "sigma_allow = -1.0"})
    with pytest.raises(InputError, match=r"`flexure`: `sigma_allow` must be a finite number > 0"):
        run_optimise(load_study(neg), None, tmp_path, progress=False)
    nostroke = _variant(**{"stroke = [3.0, 7.0]\n": ""})
    with pytest.raises(InputError, match=r"`flexure.stroke` is required"):
        run_optimise(load_study(nostroke), None, tmp_path, progress=False)
    noopt = load_study(BUNDLED["quickstart"])
    with pytest.raises(InputError, match=r"study 'quickstart' has no \[optimise\] block"):
        run_optimise(noopt, None, tmp_path, progress=False)
    with pytest.raises(InputError, match=r"`on_error` must be one of"):
        run_optimise(load_study(_variant()), None, tmp_path, on_error="skip")
    with pytest.raises(InputTypeError, match=r"`out` must be a directory path"):
        run_optimise(load_study(_variant()), None, 3)


# --- the bundled study against a dense sweep ------------------------------------------
def _sweep(alphas):
    rows = {}
    for a in alphas:
        d = Design("three-us", {"R": 10.0, "alpha": float(a)}, actuation=("first", "second"),
                   paths=(PathChoice("vertical", lam0=5.0, work=5.0),),
                   metrics=("amplification", "stroke_lo", "stroke_hi", "feasible"))
        for r in evaluate_design(d, Settings()).rows:
            ok = r["stroke_lo"] <= 2.5 and r["stroke_hi"] >= 7.5 and r["feasible"]
            rows.setdefault(r["actuation"], []).append((float(a), r["amplification"], ok,
                                                        r["stroke_lo"]))
    return rows


@pytest.mark.slow
def test_bundled_study_optimum_agrees_with_a_dense_sweep(tmp_path):
    doc = run_optimise(load_study(BUNDLED["optimise_amplification"]), None, tmp_path,
                       progress=False)
    runs = {r["choice"]: r for r in doc["combinations"][0]["runs"]}
    assert [runs[c]["rank"] for c in ("t11,t12,t13", "t21,t22,t23")] == [1, 2]
    # coarse sweep of the whole range (2.5 deg), then a fine one (0.1 deg) around the
    # best feasible coarse point
    h = math.radians(2.5)
    coarse = _sweep(np.linspace(math.radians(45), math.radians(100), 23))
    for choice, pts in coarse.items():
        feas = [p for p in pts if p[2]]
        best = max(feas, key=lambda p: p[1])
        run = runs[choice]
        assert all(c["holds"] for c in run["constraints"]), choice
        # never better than the sweep by more than the resolution allows
        amps = np.array([p[1] for p in pts])
        if choice == "t21,t22,t23":   # increasing in alpha and feasible: the upper bound
            assert len(feas) == len(pts) and np.all(np.diff(amps) > 0)
            assert best[0] == pytest.approx(math.radians(100), abs=1e-12)
            assert run["x"]["alpha"] == pytest.approx(best[0], abs=1e-6)
            assert run["objective"]["value"] == pytest.approx(best[1], rel=1e-6)
            continue
        # t11,t12,t13: the amplification increases up to the first infeasible point
        i = pts.index(best)
        assert np.all(np.diff(amps[:i + 1]) > 0) and all(p[2] for p in pts[:i + 1])
        assert not any(p[2] for p in pts[i + 1:])
        # at the upper bound the singularity is still below the working height z = 5
        assert 2.5 < pts[-1][3] < 5.0
        step = math.radians(0.1)
        fine = _sweep(np.arange(best[0], best[0] + h + step / 2, step))[choice]
        fbest = max((p for p in fine if p[2]), key=lambda p: p[1])
        nxt = [p for p in fine if p[0] > fbest[0]][0]
        assert not nxt[2]
        # the optimum lies between the best feasible sample and the next (infeasible) one
        assert fbest[0] - 1e-9 <= run["x"]["alpha"] <= nxt[0]
        assert fbest[1] * (1 - 1e-9) <= run["objective"]["value"] <= nxt[1]
        # at the active constraint stroke_lo <= 2.5
        lo = next(c for c in run["constraints"] if c["metric"] == "stroke_lo")
        assert lo["value"] == pytest.approx(2.5, abs=1e-3)
    assert doc["best"]["choice"] == "t11,t12,t13"
    assert runs["t11,t12,t13"]["flexure"]["status"] == "done"
    # apply_to = "best": the rank-2 choice's optimum is not sized
    assert runs["t21,t22,t23"]["flexure"]["status"] == "skipped"


def test_flexure_stroke_through_the_singularity_is_recorded(cheap, tmp_path):
    # the optimum's parallel singularity of the first joints lies at z ~ 2.5 (the active
    # constraint): a flexure stroke from z = 2 holds it, the efforts are unbounded there
    study, out, doc = cheap
    text = _variant(**{"stroke = [3.0, 7.0]": "stroke = [2.0, 7.0]"})
    with Store(out) as st:
        got = run_optimise(load_study(text), st, tmp_path, progress=False)
    flex = _run(got)["flexure"]
    assert flex["status"] == "infeasible" and flex["requirement"] == "stroke"
    assert "holds a parallel singularity of actuation t11,t12,t13" in flex["error"]
    assert _run(got)["n_computed"] == 0 and not (tmp_path / "flexure.png").exists()


@pytest.mark.slow
def test_the_wider_alpha_range_traps_cobyla_in_a_lower_local_optimum(tmp_path):
    # why the bundled study stops alpha at 100deg: on [45deg, 135deg] COBYLA from 90deg
    # steps over the singularity's crossing of z = 5 and converges on the far side, to a
    # local optimum below the global one (~140.5 at 92.67deg, the test above)
    text = BUNDLED_TEXT.replace('actuation = ["first", "second"]', 'actuation = ["first"]')
    text = text.replace('range = ["45deg", "100deg"]', 'range = ["45deg", "135deg"]')
    doc = run_optimise(load_study(text), None, tmp_path, progress=False)
    run = _run(doc)
    with Store(tmp_path) as st:
        hist = st.history(run["run"])
    far = [h for h in hist if h["feasible"] and h["x"]["alpha"] > math.radians(114)]
    assert far and max(h["values"]["amplification"] for h in far) < 91.0
    assert run["objective"]["value"] < 110.0
