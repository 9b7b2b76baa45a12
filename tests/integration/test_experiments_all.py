"""Every shipped experiment in a reduced smoke configuration on the real FMUs, key numbers against
independent computations and the papers' values, and the result keys against the documentation."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from labsuite.experiments.registry import get_spec, shipped_specs
from labsuite.experiments.runner import run_many

ROOT = Path(__file__).resolve().parents[2]

#: Reduced configurations (short runs, small sweeps); every other parameter is the shipped one.
SMOKE = {
    "guide-3.2.2-open-loop": {"t_final_s": 8.0},
    "guide-3.2.6-linear-vs-nonlinear": {"t_final_s": 3.0},
    "guide-3.2.7-lqr-sweep": {"t_final_s": 10.0, "J_horizon_s": 8.0},
    "guide-3.2.8-kalman": {"t_final_s": 8.0, "transient_s": 4.0, "J_horizon_s": 8.0},
    "guide-3.2.9-lqg": {"t_final_s": 8.0, "J_horizon_s": 8.0},
    "guide-3.1-concepts": {"n_omega": 120},
    "guide-3.3.1-rig-step": {"v_levels_V": [4.6, 5.1], "level_s": 12.0},
    "guide-3.3.2-rig-kalman": {"t_final_s": 5.0},
    "guide-3.3.3-rig-observers": {"t_final_s": 5.0},
    "guide-3.3.4-rig-lqg": {"t_final_s": 5.0, "q_scales": [1.0, 10.0]},
    "guide-3.3.5-rig-qr": {"t_final_s": 5.0},
    "guide-3.3.6-rig-reference": {"t_final_s": 8.0, "ref_steps": [[2.0, 0.3, 0.0], [5.0, 0.3, 0.3]]},
    "guide-3.3.7-rig-effects": {"t_final_s": 5.0, "factors": [2.0]},
    "guide-3.3.8-rig-reaction-torque": {"t_final_s": 5.0},
    "paper-4.2-lmi": {"map_sigmas": [0.3, 1.2], "map_hs_s": [0.01, 0.5]},
    "paper-4.3-simulation": {"t_final_s": 20.0, "intervals_s": [[5.0, 10.0], [12.0, 1e9]], "sweep_T_rec_s": 20.0},
    "twin-delay-pi": {"t_final_s": 30.0, "intervals_s": [[10.0, 20.0], [22.0, 1e9]], "sweep_T_rec_s": 30.0,
                      "map_sigmas": [0.1, 0.2, 0.3], "map_hs_s": [0.01, 0.1], "step_t_final_s": 5.0},
}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    specs = [get_spec(n).with_params(**SMOKE.get(n, {})) for n in shipped_specs()]
    reps = run_many(specs, cache_dir=tmp_path_factory.mktemp("cache"), workers=2)
    return {r.result.name: r.result for r in reps}


def test_all_ok(results):
    failed = {n: r.error for n, r in results.items() if r.status != "ok"}
    assert not failed
    assert len(results) == 22


def _patterns(path: Path) -> dict[str, list[re.Pattern]]:
    """``### name`` sections of docs/experiments.md -> regexes of the documented keys."""
    out: dict[str, list[re.Pattern]] = {}
    current = None
    for ln in path.read_text(encoding="utf-8").splitlines():
        if ln.startswith("### "):
            current = ln[4:].strip()
            out[current] = []
        elif current and ln.startswith("- "):
            for key in re.findall(r"`([^`]+)`", ln.split(" — ")[0]):
                rx = re.escape(key)
                rx = re.sub(r"\\\{[a-zA-Z_]+\\\}", ".+?", rx)
                out[current].append(re.compile(rx + r"$"))
    return out


def test_every_number_key_is_documented(results):
    pats = _patterns(ROOT / "docs" / "experiments.md")
    rig = pats["Rig metrics"]
    missing = []
    for name, res in results.items():
        allowed = pats.get(name, []) + (rig if "rig" in name else [])
        # verdict outcomes and values (`key`, `key_value`) are documented by the criteria section
        verdict_keys = {v.key for v in res.verdicts} | {v.key + "_value" for v in res.verdicts}
        for key in res.numbers:
            if key not in verdict_keys and not any(p.match(key) for p in allowed):
                missing.append(f"{name}: {key}")
    assert not missing


def test_every_message_key_is_documented(results):
    text = (ROOT / "docs" / "findings_keys.md").read_text(encoding="utf-8")
    documented = set(re.findall(r"^- `([^`]+)`", text, flags=re.M))
    emitted = set()
    for res in results.values():
        emitted.add(res.title_key)
        emitted |= {f.key for f in res.findings}
        emitted |= {t.caption_key for t in res.tables}
        emitted |= {f.caption_key for f in res.figures}
    assert emitted - documented == set()


def test_rig_results_are_labelled_virtual(results):
    for name, res in results.items():
        if "rig" in name:
            assert res.numbers["rig.virtual"] is True
            assert any(f.key == "rig.virtual_label" for f in res.findings)


def test_model_numbers(results):
    from labsuite.control.design.trim import trim_point
    from labsuite.models import get_plant

    r = results["guide-3.2.1-state-space"].numbers
    assert r["lagrange_vs_matrix_max_abs_diff_rad_s2"] < 1e-9  # two derivations agree to round-off
    op = results["guide-3.2.3-operating-point"].numbers
    tr = trim_point(get_plant("twin-rotor"), phi0_rad=0.0)  # numerical trim: the second way
    np.testing.assert_allclose(op["u0.v_phi_V"], tr.op.u0[1], rtol=1e-6)  # trim solver tolerance 1e-9
    lin = results["guide-3.2.4-linearization"].numbers
    assert lin["symbolic_vs_numeric_max_abs_diff"] < 1e-12
    np.testing.assert_allclose(lin["A.i_phi.i_phi"], -8.0 / 0.86e-3, rtol=1e-12)  # -R_a / L_a by hand
    h = results["paper-4.1-model"].numbers
    np.testing.assert_allclose(h["coef.a_rad_s2_V"], 0.1118 * 0.66 / 0.914, rtol=1e-12)  # Table 1
    assert h["jacobian_vs_eq26_max_abs_diff"] < 1e-12 and h["rank_ctrb_Ahat_Bhat"] == 8


def test_lqr_and_lqg_numbers(results):
    s = results["guide-3.2.7-lqr-sweep"].numbers
    # the nonlinear FMU's J within 15 % of the linear prediction x0'Px0 (10 s run, 0.2 rad offset)
    assert s["J_own_vs_linear_pred_max_rel_diff"] < 0.15
    assert all(v for k, v in s.items() if k.endswith(".stable"))
    assert s["n_distinct_gains"] == 5  # 3 x 3 scales 0.1/1/10 give 5 distinct ratios Q/R
    assert s[f"q{s['selected.q_scale']:g}_r{s['selected.r_scale']:g}.within_limits"]
    g = results["guide-3.2.9-lqg"].numbers
    assert g["lqg_nominal.J"] > g["lqr.J"]  # estimation costs performance
    assert max(v for k, v in g.items() if k.startswith("lqg_VW")) < 1e-8  # L depends on W/V only
    c = results["guide-3.1-concepts"].numbers
    assert c["separation.max_rel_eig_diff"] < 1e-10
    assert c["margins.min_return_difference"] > 1 - 1e-6  # Kalman's inequality for R = I
    assert c["margins.v_phi.phase_deg"] >= 60.0 - 1e-6 and c["margins.v_theta.phase_deg"] >= 60.0 - 1e-6
    errs = [c[f"ltr.q{q:g}.max_rel_loop_error"] for q in (0.0, 1e1, 1e2, 1e3, 1e4)]
    # recovery: from ~1 (q = 0) the loop error falls, monotonically from q = 1e2 on, to ~0.25 at q = 1e4
    assert errs[-1] < 0.3 < errs[0]
    assert errs[4] < errs[3] < errs[2]


def test_rig_K_phi_estimate(results):
    r = results["guide-3.3.1-rig-step"].numbers
    assert abs(r["estimate.error_pct"]) < 3.0  # recovered through noise, quantization, yaw motion
    assert r["sim_updated_vs_rig.phi_rms_diff_rad"] < r["sim_vs_rig.phi_rms_diff_rad"]


def test_paper_numbers(results):
    from labsuite.models.helicopter import PAPER_RESULTS

    m = results["paper-4.2-lmi"].numbers
    np.testing.assert_allclose(m["gamma_applied"], np.sqrt(3) * 0.003, rtol=1e-4)  # sampled sup of the sweep
    # the mu-minimizing design reproduces the paper's mu = 0.49 (printed with 2 digits) within 2 %
    np.testing.assert_allclose(m["min_mu.mu_paper_gamma"], PAPER_RESULTS["mu"], rtol=0.02)
    assert m["min_mu.feasible"] and m["feasibility.feasible"] and m["paper_gains.lmi_certified"]
    assert m["paper_gains.spectral_abscissa_1_s"] < 0
    # one gamma in the chapter: mu and T of the chapter come from gamma_used (= the applied sup ||eta_hat||)
    assert m["gamma_used"] == m["gamma_applied"] == m["gamma_bound"]
    np.testing.assert_allclose(m["mu"], m["min_mu.mu"], rtol=1e-12)
    np.testing.assert_allclose(m["T_s"], m["min_mu.T_s"], rtol=1e-12)
    # K1 = 0 is a property of LMI (14) (symmetric in Y1): the solver returns Y1 = 0 for both designs, and mu
    # then does not depend on h (the smoke map has 2 x 2 points), so no best h is named
    assert m["min_mu.Y1_max_abs"] < 1e-9 and m["feasibility.Y1_max_abs"] < 1e-9
    assert m["map.mu_independent_of_h"] and not m["map.unique_best"]
    assert "map.best_h_s" not in m
    lmi_keys = {f.key for f in results["paper-4.2-lmi"].findings}
    assert "lmi.map_no_unique_best" in lmi_keys and "lmi.map_best" not in lmi_keys
    # T of (17) with ||phi||_h: above c1 (so T > 0), and what the paper's 31.11 s would need is reported
    assert m["phi_norm"] > m["min_mu.c1"] and m["T_s"] > 0 and 0 < m["T_paper.mu_margin_needed"] < m["mu_margin"]
    s = results["paper-4.3-simulation"].numbers
    for g in ("designed", "paper"):
        for c in ("nominal", "sweep"):
            assert s[f"{g}.{c}.stable"] and s[f"{g}.{c}.bound_held"]


def test_open_loop_and_linear_physics(results):
    o = results["guide-3.2.2-open-loop"].numbers
    for ic in ("zero", "phi0"):
        assert o[f"{ic}.v_theta.dtheta_final_rad_s"] > 0  # positive tail voltage -> positive yaw rate (thrust > 0)
        assert o[f"{ic}.v_theta.w_phi_final_rad_s"] == 0.0  # the main rotor is not powered in that test
    lin = results["guide-3.2.6-linear-vs-nonlinear"].numbers
    assert lin["dv0.05V.phi_rel_err"] < lin["dv0.5V.phi_rel_err"]  # linearization error grows with amplitude


def test_reaction_torque_effect(results):
    r = results["guide-3.3.8-rig-reaction-torque"].numbers
    # the unmodelled torque leaves a yaw offset (LQR has no integral action) and costs J
    assert abs(r["lqg.on.theta_offset_rad"]) > 10 * abs(r["lqg.off.theta_offset_rad"])
    assert r["lqg.on.J"] > r["lqg.off.J"]
    assert r["tau_react_at_op_N_m"] < 0  # -c G_phi i_phi cos(phi) with i_phi > 0


def test_kalman_decomposition_and_structured_linearization(results):
    c = results["guide-3.1-concepts"].numbers
    # design point phi0 = 0.2 rad: one controllable-observable part; hover: the idle tail motor
    # (w_theta, i_theta) is controllable but unobservable (zero thrust slope)
    assert [c[f"kalman_decomposition.{p}"] for p in ("co", "c_no", "nc_o", "nc_no")] == [8, 0, 0, 0]
    assert [c[f"kalman_decomposition.hover.{p}"] for p in ("co", "c_no", "nc_o", "nc_no")] == [6, 2, 0, 0]
    assert c["kalman_decomposition.structure_residual"] < 1e-12  # block pattern to round-off
    # PBH counts the two electrical modes (index ~1e-15) as unobservable: the disagreement is reported
    keys = [f for f in results["guide-3.1-concepts"].findings if f.key == "concepts.decomposition_vs_pbh"]
    assert len(keys) == 2 and all(f.params["max_pbh_index"] < 1e-12 for f in keys)
    tables = {t.caption_key for t in results["guide-3.1-concepts"].tables}
    assert "tab.concepts.kalman_decomposition" in tables
    lin = results["guide-3.2.4-linearization"]
    assert lin.numbers["structured.max_rel_error"] < 1e-12  # required agreement with the numeric Jacobian
    assert lin.numbers["structured.max_entry_chars"] < 600  # every entry printable
    ent = next(t for t in lin.tables if t.caption_key == "tab.twin.structured_entries")
    # every entry non-zero at the point (numbers A.row.col, B.row.col) has a structured expression
    at_point = {tuple(k.split(".")) for k in lin.numbers if k[:2] in ("A.", "B.")}
    assert at_point and at_point <= {tuple(r[:3]) for r in ent.rows}
    assert all("@long_expression" not in str(cell) for row in ent.rows for cell in row)


def test_structure_sweep_discriminates(results):
    s = results["guide-3.2.5-structure"].numbers
    # the band-limited observability index spans > 1 decade over the grid; the best point is not the
    # guide's phi0 = 0 (tail rotor idle: score 0)
    assert s["sweep.band_modal_obsv_decades"] > 1.0
    assert s["best.phi0_rad"] != 0.0 and s["best.score"] > 0
    best = next(f for f in results["guide-3.2.5-structure"].findings if f.key == "structure.best_point")
    assert best.params["score_here"] == 0.0
    # the refinement never loses the best point found so far (it only accepts a higher score)
    assert s["best.score"] <= s["iterate.1.score"] <= s["iterate.2.score"]


def test_noise_convention_is_recorded_and_matters(results):
    k = results["guide-3.2.8-kalman"].numbers
    for name in ("guide-3.2.8-kalman", "guide-3.2.9-lqg", "guide-3.3.2-rig-kalman"):
        r = results[name].numbers
        assert r["noise.W_convention"] == "psd" and r["noise.V_convention"] == "variance"
    # W as a PSD: 10x stronger noise clearly raises the rate-estimation error (it barely moved, +7 %, when
    # W was drawn as a per-sample variance); 2x is far below the ~sqrt(10) of a noise-dominated error
    assert k["est_noise10.rms_err_dphi"] > 2.0 * k["est_noise1.rms_err_dphi"]


# -- computed verdicts (issue 11): every claim follows from a stated criterion on a shown number ------------------
#: Qualitative words that only a verdict may put into a finding (contract: docs/experiments.md, "Criteria of the
#: verdicts"), per language, as regular expressions on the rendered sentence.
QUALITATIVE = {
    "en": (r"\bstable\b", r"\bfast(est)?\b", r"\bregulat(es|ing)\b", r"\btracks\b", r"\bbiased\b",
           r"\bacceptable\b", r"\bbetter\b", r"\bworse\b", r"\bfull rank\b", r"\bbest\b", r"\blightly damped\b",
           r"\balmost undamped\b"),
    "es": (r"\bestables?\b", r"\br[áa]pid[oa]s?\b", r"\bregula\b", r"\bsigue la referencia\b", r"\bsesgad[oa]\b",
           r"\baceptables?\b", r"\bmejor(es)?\b", r"\bpeor(es)?\b", r"\brango completo\b", r"\bpoco amortiguad[oa]\b",
           r"\bcasi no se amortigua\b"),
}
#: A qualitative word preceded by one of these (within the same clause) is used negatively.
NEGATION = {"en": re.compile(r"\b(NOT|not|no|never|nor)\b[^.;:,]{0,40}$"),
            "es": re.compile(r"\b(NO|no|nunca|ni)\b[^.;:,]{0,40}$")}


def _criteria_of(res):
    from labsuite.experiments.verdicts import parse_criteria

    problems: list[str] = []
    crit = parse_criteria((res.meta.get("spec") or {}).get("criteria") or {}, where=res.name, problems=problems)
    assert not problems, problems
    return crit


def _named_verdicts(res, f) -> list:
    keys = []
    if isinstance(f.params.get("verdict"), str):
        keys.append(f.params["verdict"])
    keys += [k for k in f.params.get("verdicts") or () if isinstance(k, str)]
    by_key = {v.key: v for v in res.verdicts}
    missing = [k for k in keys if k not in by_key]
    assert not missing, f"{res.name}: finding {f.key} names unknown verdicts {missing}"
    return [by_key[k] for k in keys]


def test_verdicts_follow_from_the_numbers_by_the_specs_criteria(results):
    import math

    from labsuite.experiments.verdicts import evaluate

    n = 0
    for name, res in results.items():
        crit = _criteria_of(res)
        keys = [v.key for v in res.verdicts]
        assert len(keys) == len(set(keys)), f"{name}: duplicated verdict keys"
        for v in res.verdicts:
            c = crit[v.criterion]
            assert (v.op, v.threshold, v.unit) == (c.op, c.threshold, c.unit), f"{name}: {v.key}"
            assert evaluate(c, v.value) is v.passed, f"{name}: {v.key} = {v.value} {v.op} {v.threshold}"
            assert res.numbers[v.key] is v.passed, f"{name}: numbers[{v.key}]"
            shown = res.numbers[v.key + "_value"]
            assert (shown is None and math.isnan(v.value)) or shown == v.value or (
                math.isnan(v.value) and shown != shown), f"{name}: {v.key}_value"
            n += 1
    assert n > 100
    # every experiment outside the rig chapter (branch i11a converts that one) records verdicts
    assert not [name for name, res in results.items() if not res.verdicts and "rig" not in name]


def test_findings_agree_with_the_verdicts_they_name(results):
    bad = []
    for name, res in results.items():
        unique = {}
        for v in res.verdicts:
            unique.setdefault(v.criterion, []).append(v)
        for f in res.findings:
            named = _named_verdicts(res, f)
            for p, val in f.params.items():
                if not isinstance(val, bool):
                    continue
                pool = [v for v in named if v.criterion == p] or (unique.get(p, []) if not named else [])
                if len(pool) == 1 and pool[0].passed is not val:
                    bad.append(f"{name}: {f.key}.{p} = {val} but verdict {pool[0].key} passed = {pool[0].passed}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("lang", ["es", "en"])
def test_qualitative_words_only_with_a_verdict_that_backs_them(results, lang):
    from labsuite.report.catalog import load_catalog

    cat = load_catalog(lang)
    bad = []
    for name, res in results.items():
        for f in res.findings:
            text = cat.text(f.key, f.params)
            if re.search(r"[{}]|\bnan\b|\bNone\b|\binf\b", text) or f.key in cat.missing:
                bad.append(f"{name}: {f.key} does not render cleanly in {lang}: {text}")
            named = _named_verdicts(res, f)
            for rx in QUALITATIVE[lang]:
                for m in re.finditer(rx, text):
                    negative = NEGATION[lang].search(text[:m.start()]) is not None
                    if not named:
                        bad.append(f"{name}: {f.key} says '{m.group(0)}' without naming a verdict: {text}")
                    elif not any(v.passed is not negative for v in named):
                        bad.append(f"{name}: {f.key} says '{'not ' if negative else ''}{m.group(0)}' but its "
                                   f"verdicts {[(v.key, v.passed) for v in named]} do not back it: {text}")
    assert not bad, "\n".join(bad)


def test_every_failed_verdict_is_discussed(results):
    # a criterion that fails is named by a finding of its experiment, which gives the diagnosis and next step
    bad = []
    for name, res in results.items():
        named = {v.key for f in res.findings for v in _named_verdicts(res, f)}
        bad += [f"{name}: {v.key}" for v in res.verdicts if not v.passed and v.key not in named]
    assert not bad, "failed verdicts no finding discusses:\n" + "\n".join(bad)


def _shown_values(res) -> list[float]:
    vals = []

    def walk(x):
        if isinstance(x, bool) or x is None:
            return
        if isinstance(x, int | float):
            vals.append(float(x))
        elif isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, list | tuple):
            for v in x:
                walk(v)

    walk(dict(res.numbers))
    walk([[v.value, v.threshold] for v in res.verdicts])
    walk([list(t.rows) for t in res.tables])
    walk((res.meta.get("spec") or {}).get("params"))
    walk((res.meta.get("spec") or {}).get("criteria"))
    return vals


def test_numbers_quoted_in_findings_are_shown_numbers(results):
    # a number a finding quotes is one of the experiment's numbers, verdict values, table cells or spec values
    # (a percentage may be the shown fraction x 100), so the sentence cannot drift from what is shown
    import math

    bad = []
    for name, res in results.items():
        if not res.verdicts:
            continue  # an experiment not yet converted to verdicts (see the next assertion)
        shown = np.array(_shown_values(res))
        for f in res.findings:
            for p, val in f.params.items():
                if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
                    continue
                if p in ("n", "n_points", "n_designs") or val in (0, 1):
                    continue
                ok = np.any(np.isclose(shown, val, rtol=1e-9, atol=1e-12)) or np.any(
                    np.isclose(100.0 * shown, val, rtol=1e-9, atol=1e-12))
                if not ok:
                    bad.append(f"{name}: {f.key}.{p} = {val!r} is not among the shown numbers")
    assert not bad, "\n".join(bad)


def test_one_design_has_one_J_across_sections(results):
    # the base design (Q x 1, R x 1) evaluated in 3.2.7 (no noise), 3.2.8 and 3.2.9 (noise of noise_seed) over
    # the same J horizon from the same offset: the same run, so the same J to round-off (fixed-step simulation,
    # the noise drawn in the same order); where the conditions differ (noise or not) the tables state them
    a = results["guide-3.2.7-lqr-sweep"].numbers
    b = results["guide-3.2.8-kalman"].numbers
    c = results["guide-3.2.9-lqg"].numbers
    for r in (a, b, c):
        assert r["J_conditions.J_horizon_s"] == 8.0 and r["J_conditions.phi_init_offset_rad"] == 0.2
    assert b["J_conditions.noise_seed"] == c["J_conditions.noise_seed"]
    np.testing.assert_allclose(b["lqg_nominal.J"], c["lqg_nominal.J"], rtol=1e-12)
    np.testing.assert_allclose(a["q1_r1.J_ref"], c["lqr_noiseless.J"], rtol=1e-12)
    assert c["lqr.J"] != c["lqr_noiseless.J"]  # the noise is a stated condition, not a hidden one


def test_open_loop_swing_centre_and_cut_short_runs(results):
    o = results["guide-3.2.2-open-loop"]
    n = o.numbers
    # the centre is the time average over full periods, not the last sample
    assert n["zero.v_phi.swing_n_periods"] >= 1  # 8 s in the smoke run: at least one full period of ~2.7 s
    t0, t1 = n["zero.v_phi.swing_window_start_s"], n["zero.v_phi.swing_window_end_s"]
    assert n["zero.v_phi.swing_n_periods"] >= 1 and t1 > t0
    assert n["zero.v_phi.phi_min_rad"] < n["zero.v_phi.swing_centre_rad"] < n["zero.v_phi.phi_max_rad"]
    for f in o.findings:
        if f.key == "openloop.cut_short":
            key = f"{f.params['ic']}.{f.params['rotor']}"
            assert n[f"{key}.completes"] is False and n[f"{key}.stop_value"] > n[f"{key}.stop_bound"]
    short = [v.key for v in o.verdicts if v.criterion == "completes" and not v.passed]
    assert len(short) == sum(f.key == "openloop.cut_short" for f in o.findings)


def test_rank_statements_name_their_test_and_agree_with_the_numbers(results):
    # guide 3.2.5 and 3.1: each rank statement says which test it comes from; the raw Kalman rank (with its
    # SVD tolerance) and the scaled PBH count are both shown and the verdicts stabilizable/detectable follow PBH
    for name, prefix in (("guide-3.2.5-structure", "op"), ("guide-3.1-concepts", "design_op")):
        res = results[name]
        n = res.numbers
        tests = {f.params["test"]: f.params for f in res.findings if f.key == "structure.rank_tests"}
        assert set(tests) == {"ctrb", "obsv"}
        for test, word in (("ctrb", "uncontrollable"), ("obsv", "unobservable")):
            p = tests[test]
            assert p["kalman_rank"] == n[f"{prefix}.kalman_{test}_rank"]
            assert p["kalman_tol"] == n[f"{prefix}.{test}.kalman_tol"]
            assert p["n_fail"] == n[f"{prefix}.n_{word}_modes"]
            assert p["pbh_full"] is n[f"{prefix}.{test}.pbh_full"] is (p["n_fail"] == 0)
            assert p["kalman_rank_full"] is n[f"{prefix}.{test}.kalman_rank_full"]
            assert p["scaled_rank_full"] is (p["scaled_rank"] == p["n"])  # "it is the scaling" only if so
        assert n[f"{prefix}.stabilizable"] and n[f"{prefix}.stabilizable_value"] == 0
        assert n[f"{prefix}.detectable"] and n[f"{prefix}.detectable_value"] == 0
