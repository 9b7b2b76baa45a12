"""The rig chapter (guide 3.3) as a tuning story: the verdicts follow from the numbers, the chosen rig LQG
regulates both angles, the choices of 3.3.3 and 3.3.4 are the ones 3.3.5-3.3.7 use (read from the results),
the estimator bias and its fix, and a measured log driving every 3.3 item end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from labsuite.experiments.library import twin_rig
from labsuite.experiments.registry import get_spec
from labsuite.experiments.runner import run_many
from labsuite.experiments.verdicts import evaluate

CHAIN = ("guide-3.3.2-rig-kalman", "guide-3.3.3-rig-observers", "guide-3.3.4-rig-lqg", "guide-3.3.5-rig-qr",
         "guide-3.3.6-rig-reference", "guide-3.3.7-rig-effects")
#: shipped configuration for 3.2-3.5 (the chosen design is judged as shipped); shorter runs for 3.6 and 3.7
SHORT = {"guide-3.3.6-rig-reference": {"t_final_s": 22.0, "ref_steps": [[4.0, 0.3, 0.0], [12.0, 0.3, 0.2]]},
         "guide-3.3.7-rig-effects": {"t_final_s": 12.0, "factors": [2.0]}}


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    specs = [get_spec(n).with_params(**SHORT.get(n, {})) for n in CHAIN]
    reps = run_many(specs, cache_dir=tmp_path_factory.mktemp("cache"), out_dir=out, workers=2)
    assert all(r.result.status == "ok" for r in reps), [r.result.error for r in reps]
    # read back what a reader gets: results.json of each experiment
    return {n: json.loads((out / n / "result.json").read_text(encoding="utf-8")) for n in CHAIN}


def test_every_verdict_follows_from_its_number_and_criterion(chain):
    for name, res in chain.items():
        crit = get_spec(name).criteria
        assert res["verdicts"], name
        for v in res["verdicts"]:
            c = crit[v["criterion"]]
            assert (v["op"], v["threshold"]) == (c.op, c.threshold)
            value = float("nan") if v["value"] is None else v["value"]
            assert evaluate(c, value) == v["passed"], (name, v)
            assert res["numbers"][v["key"]] is v["passed"]


def test_the_chosen_rig_lqg_regulates_both_angles(chain):
    n = chain["guide-3.3.4-rig-lqg"]["numbers"]
    q = n["chosen.q_scale"]
    assert n["chosen.integral"] is True and n["chosen.passes_all"] is True
    for o in ("phi", "theta"):
        assert abs(n[f"q{q:g}.ss_error_{o}_rad"]) < 0.02
        assert abs(n[f"chosen.ss_error_{o}_rad"]) < 0.02
    # the story: the LQG of 3.2 does not regulate on the rig, integral action does (same observer, same Q)
    assert n["plain.regulates"] is False and n["integral.regulates"] is True
    assert n["plain.ss_error_max_rad"] > 10 * n["integral.ss_error_max_rad"]
    # the section 5 demonstration holds phi = 0, theta = 0
    assert n["demo.regulates"] is True


def test_the_choices_are_the_ones_used_later(chain):
    vw = chain["guide-3.3.3-rig-observers"]["numbers"]["chosen.vw_ratio_factor"]
    q = chain["guide-3.3.4-rig-lqg"]["numbers"]["chosen.q_scale"]
    assert chain["guide-3.3.4-rig-lqg"]["numbers"]["carried.vw_ratio_factor"] == vw
    for name in CHAIN[3:]:
        n = chain[name]["numbers"]
        assert (n["carried.vw_ratio_factor"], n["carried.q_scale"]) == (vw, q), name
        assert n["carried.vw_ratio_factor_from_upstream"] is True and n["carried.q_scale_from_upstream"] is True
        uses = chain[name]["meta"]["uses"]
        assert (uses[twin_rig.USES_VW], uses[twin_rig.USES_Q]) == (vw, q)
    # 3.3.7's discussion reads what 3.3.3-3.3.6 measured: the very numbers of their results
    eff = chain["guide-3.3.7-rig-effects"]
    for key, ref in twin_rig.EFFECTS_USES.items():
        up, number = ref.split(":")
        assert eff["numbers"][f"earlier.{key}"] == chain[up]["numbers"][number], key
    assert "rig.effects_from_items" in [f["key"] for f in eff["findings"]]


def test_estimator_bias_is_diagnosed_and_removed(chain):
    n = chain["guide-3.3.2-rig-kalman"]["numbers"]
    assert n["rig.unbiased"] is False and n["rig_dist.unbiased"] is True
    assert n["rig.innov_bias_ratio"] > 1.0 > n["rig_dist.innov_bias_ratio"]
    assert n["sim.unbiased"] is True  # in simulation (no mismatch) the same filter is unbiased
    keys = [f["key"] for f in chain["guide-3.3.2-rig-kalman"]["findings"]]
    assert "rig.kalman_bias" in keys and "rig.kalman_bias_fix" in keys


def test_findings_carry_their_verdicts(chain):
    """Every finding parameter named like a verdict agrees with the verdict in the same result."""
    pairs = {"rig.lqg_plain_vs_integral": {"plain_regulates": "plain.regulates",
                                           "integral_regulates": "integral.regulates"},
             "rig.demo": {"regulates": "demo.regulates", "fast": "demo.fast"},
             "rig.kalman_bias": {"unbiased": "rig.unbiased"}, "rig.kalman_bias_fix": {"unbiased": "rig_dist.unbiased"}}
    seen = 0
    for res in chain.values():
        for f in res["findings"]:
            for param, key in pairs.get(f["key"], {}).items():
                assert f["params"][param] == res["numbers"][key]
                seen += 1
    assert seen == 6


def test_lqg_offset_predicts_the_linear_plain_loop():
    """lqg_offset is the steady state of the linear plant + observer + LQR with an input disturbance."""
    from labsuite.experiments.context import Context

    ctx = Context(get_spec("guide-3.3.4-rig-lqg"), workers=1)
    d = twin_rig.rig_design(ctx)
    lm = d["lm"]
    dist = np.array([0.1, -0.05])
    dx = twin_rig.lqg_offset(lm, d["K"], d["L"], dist)
    # integrate the linear loop to steady state (exact discretization, 200 s) and compare: rtol 1e-6
    import scipy.linalg as sla

    n = lm.n_states
    M = np.block([[lm.A, -lm.B @ d["K"]], [d["L"] @ lm.C, lm.A - lm.B @ d["K"] - d["L"] @ lm.C]])
    x_ss = -np.linalg.solve(M, np.r_[lm.B @ dist, np.zeros(n)])
    Ad = sla.expm(M * 200.0)
    x200 = Ad @ (-x_ss) + x_ss  # from rest
    np.testing.assert_allclose(dx, x200[:n], rtol=1e-6, atol=1e-9)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Short logs made with the virtual rig, in the documented format (what a student brings)."""
    return twin_rig.make_example_logs(tmp_path_factory.mktemp("logs"), t_final_s=16.0, level_s=10.0, decimate=5)


def test_the_shipped_example_logs_load():
    for name in ("rig_steps.csv", "rig_lqg.csv"):
        data = twin_rig.load_rig_log(twin_rig.EXAMPLE_LOG_DIR / name, need=("t_s", "phi_rad", "v_phi_V"))
        assert data["t_s"].size > 1000
    lqg = twin_rig.load_rig_log(twin_rig.EXAMPLE_LOG_DIR / "rig_lqg.csv")
    from labsuite.experiments.library._rig_log import RIG_LOG_COLUMNS

    assert set(lqg) == set(RIG_LOG_COLUMNS)


def test_a_measured_log_drives_every_rig_item(logs, tmp_path):
    short = {"t_final_s": 8.0}
    specs = []
    for name in ("guide-3.3.1-rig-step", *CHAIN, "guide-3.3.8-rig-reaction-torque"):
        kw = {"csv_path": str(logs["steps"] if name.endswith("3.3.1-rig-step") else logs["lqg"])}
        if name.endswith("3.3.1-rig-step"):
            kw |= {"level_s": 10.0}
        elif name.endswith("reference"):
            kw |= {"t_final_s": 10.0, "ref_steps": [[3.0, 0.3, 0.0]]}
        elif name.endswith("effects"):
            kw |= short | {"factors": [2.0]}
        elif name.endswith("torque"):
            kw |= {"t_final_s": 4.0}
        elif name.endswith("lqg"):
            kw |= short | {"q_scales": [1.0, 3.0]}
        else:
            kw |= short
        specs.append(get_spec(name).with_params(**kw))
    reps = {r.result.name: r.result for r in run_many(specs, cache_dir=tmp_path / "c", workers=2)}
    for name, res in reps.items():
        assert res.status == "ok", (name, res.error)
        assert res.numbers["rig.virtual"] is False, name
        assert "rig.virtual_label" not in [f.key for f in res.findings]
    assert reps["guide-3.3.1-rig-step"].numbers["model_eq.rms_diff_estimated_rad"] < \
        reps["guide-3.3.1-rig-step"].numbers["model_eq.rms_diff_nominal_rad"]
    assert "measured.innov_mean_phi_rad" in reps["guide-3.3.2-rig-kalman"].numbers
    assert reps["guide-3.3.2-rig-kalman"].numbers["measured_dist.unbiased"] is True
    assert "ratio1.innov_rms_rad" in reps["guide-3.3.3-rig-observers"].numbers
    # the reaction torque seen in the log: the virtual rig has c_react = 1; the estimate absorbs the K_theta
    # mismatch and the tail's dead band near zero speed, so only its sign and order are checked
    assert 0.3 < reps["guide-3.3.8-rig-reaction-torque"].numbers["measured.c_react_estimate"] < 3.0
    for name in CHAIN[2:]:
        res = reps[name]
        keys = [f.key for f in res.findings]
        assert "rig.measured_vs_sim" in keys and "rig.partly_virtual" in keys, name
        # the log has reference steps: judged per step, measured against simulated
        assert res.numbers["measured.step1_phi.regulates"] in (True, False)
        assert any(fig.key == "measured_log" for fig in res.figures)
        assert np.isfinite(res.numbers["measured_vs_sim.phi_rms_diff_rad"])


def test_the_K_phi_estimate_of_3_3_1_can_update_the_design_model(tmp_path):
    from labsuite.experiments.spec import parse_spec

    step = get_spec("guide-3.3.1-rig-step").with_params(v_levels_V=[4.6, 5.1], level_s=12.0)
    data = get_spec("guide-3.3.2-rig-kalman").with_params(t_final_s=4.0, use_K_phi_estimate=True).to_dict()
    data["uses"] = [twin_rig.USES_KPHI]
    kal = parse_spec(data)
    r_step, r_kal = (r.result for r in run_many([step, kal], cache_dir=tmp_path, workers=1))
    assert r_kal.status == "ok", r_kal.error
    assert r_kal.numbers["design.K_phi"] == r_step.numbers["estimate.K_phi"] != r_step.numbers["nominal.K_phi"]
    # without `uses` the option is a clear error naming what is missing
    bad = run_many([get_spec("guide-3.3.2-rig-kalman").with_params(t_final_s=2.0, use_K_phi_estimate=True)],
                   cache_dir=tmp_path, workers=1)[0].result
    assert bad.status == "failed" and twin_rig.USES_KPHI in bad.error
