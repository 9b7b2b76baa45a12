"""The paper's method on the guide's plant: the delayed PI law (Theorem 1 / Proposition 1) on the Twin Rotor.

One experiment kind, ``twin.delay_pi`` (spec ``twin-delay-pi``):

1. the reduction: the quasi-static-current Twin Rotor (decision ``motor_dynamics``) against the full 8-state
   model, open-loop voltage steps and closed-loop LQG on both FMUs, and the time-scale separation that makes
   it valid;
2. the design: the (sigma, h) map of the mu-minimizing LMI on the reduced model, the choice of sigma by a
   stated rule, K0, K1, mu, T, the certificate re-verified from the raw LMI variables, hover's infeasibility;
3. the verification on the full nonlinear FMU with the delay and the paper's frequency sweep on the two
   disturbance torques: ||z(t)|| against the bound (18);
4. the comparison with the guide's LQG on the same runs: J (guide eq. 20), peak deviation, settling time and
   disturbance rejection, each with a verdict from a stated relative threshold.

Every qualitative judgment is a computed verdict (:mod:`labsuite.experiments.verdicts`) on a criterion of
:data:`CRITERIA` (overridable in the spec's ``[criteria]`` table); a failed verdict gets a finding with the
diagnosis and the next step.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from labsuite.experiments.context import Context, grid, line, panel
from labsuite.experiments.library._common import matrix_rows
from labsuite.experiments.library._metrics import cost_J, rms, settling_time_s
from labsuite.experiments.registry import kind

REDUCED = {"motor_dynamics": "quasi-static"}

DEFAULTS: dict[str, Any] = {
    # design
    "sigma": 0.2, "h_s": 0.01, "phi0_rad": 0.2,
    "map_sigmas": [0.05, 0.1, 0.2, 0.3, 0.5, 0.8], "map_hs_s": [0.005, 0.01, 0.05, 0.1, 0.2, 0.5],
    "sigma_rule_mu_factor": 2.0,
    # disturbance (the paper's sweep, on both torque inputs, N.m)
    "G_N_m": 0.003, "T_rec_s": 500.0, "omega_min_rad_s": 0.3, "omega_max_rad_s": 12.0, "q1": 4.0, "q2": 0.0187,
    "sweep_T_rec_s": 150.0, "intervals_s": [[40.0, 80.0], [100.0, 1e9]],
    # runs
    "t_final_s": 150.0, "dt_s": 0.002, "ctrl_dt_s": 0.002, "phi_init_offset_rad": 0.1,
    "Q_diag": [200.0, 1.0, 100.0, 1.0, 0.0, 0.0], "R_diag": [1.0, 1.0],
    "V_diag": [8.6e-4, 3.0e-4], "W_diag": [1.3e-6, 1.7e-6],
    "settle_band_rad": 0.01, "norm_floor": 1e-8,
    # reduction
    "step_dv_V": 0.5, "step_t_final_s": 10.0,
}

#: The kind's pass/fail criteria (the thresholds that were parameters before the verdict framework, same values).
CRITERIA: dict[str, dict[str, Any]] = {
    "completes": {"op": ">=", "threshold": 0.999, "unit": "1", "description":
                  "fraction of the planned horizon simulated (a run that diverges or fails stops early)"},
    "map_time": {"op": "<=", "threshold": 30.0, "unit": "s", "description":
                 "wall time of the (sigma, h) map of mu-minimizing LMI solves (the issue's budget)"},
    "prop1_time": {"op": "<=", "threshold": 1.0, "unit": "s", "description":
                   "wall time of the mu-minimizing Proposition 1 on the reduced Twin Rotor (the issue's budget)"},
    "mu_flat_over_h": {"op": "<=", "threshold": 0.01, "unit": "1", "description":
                       "largest relative spread (max - min) / min of the map's mu over h at a fixed sigma"},
    "sigma_follows_rule": {"op": "<", "threshold": 1e-12, "unit": "1/s", "description":
                           "|sigma of the spec - sigma of the rule| (largest map sigma with mu <= sigma_rule_mu_factor "
                           "x the column's smallest)"},
    "certificate": {"op": "<", "threshold": 0.0, "unit": "1", "description":
                    "max(largest eigenvalue of the LMI (14) re-assembled from Q0, Q1, Y0, Y1; minus the smallest "
                    "eigenvalue of Q0, Q1)"},
    "K1_zero": {"op": "<=", "threshold": 1e-6, "unit": "1", "description":
                "max |K1| / max(1, max |K0|) of the mu-minimizing design"},
    "delay_stable": {"op": "<", "threshold": 0.0, "unit": "1/s", "description":
                     "rightmost root of the loop with the whole law on measurements delayed by h (u = K0 z(t - h))"},
    "delay_decays": {"op": "<=", "threshold": 0.0, "unit": "1/s", "description":
                     "rightmost root of that loop + sigma (<= 0: the design's decay rate sigma is kept)"},
    "reduction_agrees": {"op": "<=", "threshold": 1e-3, "unit": "rad", "description":
                         "max |phi| and |theta| difference between the full and the reduced FMU over the same run"},
    "separated": {"op": "<=", "threshold": 0.01, "unit": "1", "description":
                  "largest closed-loop pole magnitude (LQR on the reduced model, delay-free delayed PI) over R_a/L_a"},
    "bound_holds": {"op": "<=", "threshold": 1.0, "unit": "1", "description":
                    "max over the run of ||z(t)|| / bound (18), where either exceeds norm_floor"},
    "ultimate_bound": {"op": "<=", "threshold": 1.01, "unit": "1", "description":
                       "max ||z(t)|| for t >= T over the certified mu, under the sweep"},
    "better": {"op": ">", "threshold": 0.05, "unit": "1", "description":
               "relative advantage (other - this) / max(|this|, |other|) of one controller on a metric (lower wins)"},
}


#: Table cells of the comparison (English labels; the report's catalogs translate them as ``text.<label>``).
METRIC_LABELS = {"J": "J (guide eq. 20)", "overshoot_phi_rad": "overshoot of φ [rad]",
                 "peak_theta_rad": "peak |θ − θ0| [rad]", "peak_u_V": "peak |u − u0| [V]",
                 "settling_s": "settling of φ [s]", "reject_rms_rad": "RMS angle deviation under the sweep [rad]",
                 "reject_peak_rad": "peak angle deviation under the sweep [rad]"}
BETTER_LABELS = {"pi": "delayed PI", "lqg": "LQG", "comparable": "comparable", "undetermined": "undetermined"}


def _sweep_kw(P: Mapping[str, Any]) -> dict[str, Any]:
    return {"amplitude": float(P["G_N_m"]), "intervals": [tuple(float(v) for v in iv) for iv in P["intervals_s"]],
            "T_rec_s": float(P["sweep_T_rec_s"]), "omega_min_rad_s": float(P["omega_min_rad_s"]),
            "omega_max_rad_s": float(P["omega_max_rad_s"]), "q1": float(P["q1"]), "q2": float(P["q2"])}


def _run(args) -> dict[str, Any]:
    """Worker: one closed-loop or open-loop run on a Twin Rotor FMU (module level: it pickles)."""
    from labsuite.control.recipe import LoopRecipe, build_loop_simulation
    from labsuite.fmu import ensure_fmu
    from labsuite.models import get_plant

    variant, controller, kw, t_final_s, seed = args
    model = get_plant("twin-rotor", variant=dict(variant))
    fmu = ensure_fmu(model, fmi_version=2)
    if controller == "open-step":  # voltage steps at 0.5 s from the operating point, no noise, no saturation
        op = model.operating_point(phi0_rad=float(kw["phi0_rad"]))
        cnames = [model.inputs[i].name for i in model.control_indices]
        u0 = {c: float(op.u0[i]) for c, i in zip(cnames, model.control_indices, strict=True)}
        recipe = LoopRecipe(plant="twin-rotor", variant=dict(variant), plant_fmu=str(fmu), controller="open-loop",
                            operating_point={"phi0_rad": float(kw["phi0_rad"])},
                            initial_state=dict(zip(model.state_names, op.x0.tolist(), strict=True)),
                            u_steps={c: [(0.5, u0[c] + float(kw["dv"].get(c, 0.0)))] for c in cnames},
                            saturate=False, process_noise=False, measurement_noise=False, dt_s=float(kw["dt_s"]),
                            t_final_s=t_final_s, seed=0, divergence_bounds={})
    else:
        recipe = LoopRecipe(plant="twin-rotor", variant=dict(variant), plant_fmu=str(fmu), controller=controller,
                            process_noise=False, measurement_noise=False, t_final_s=t_final_s, seed=seed, **kw)
    loop = build_loop_simulation(recipe, model=model)
    res = loop.run()
    sig = loop.signals
    out = {"t_s": np.asarray(res.time_s), "status": res.status, "states": model.state_names,
           "x": np.column_stack([res[sig[f"x.{s}"]] for s in model.state_names])}
    if controller == "open-step":
        return out
    out["u"] = np.column_stack([res[sig[f"u.{c}"]] for c in ("v_theta", "v_phi")])
    if controller == "delayed-pi":
        out["int"] = np.column_stack([res[sig[f"int.{o}"]] for o in model.output_names])
    if kw.get("sweep") is not None:
        out["tau"] = np.column_stack([res[sig[f"d.{d}"]] for d in ("tau_d_phi", "tau_d_theta")])
    return out


def _col(run: Mapping[str, Any], name: str) -> np.ndarray:
    return run["x"][:, list(run["states"]).index(name)]


def _advantage(this: float, other: float) -> float:
    """How much lower ``this`` is than ``other``, relative to the larger magnitude: ``(other - this) /
    max(|this|, |other|)`` (0 when both are 0, NaN when either is not finite); the ``better`` criterion's value."""
    if not (np.isfinite(this) and np.isfinite(other)):
        return float("nan")
    scale = max(abs(this), abs(other))
    return 0.0 if scale == 0 else float((other - this) / scale)


def _better(pi_better: bool, lqg_better: bool, finite: bool) -> str:
    """The comparison's label from the two ``better`` verdicts: ``"pi"``, ``"lqg"``, ``"comparable"`` (neither
    passed) or ``"undetermined"`` (a value is not finite)."""
    if not finite:
        return "undetermined"
    return "pi" if pi_better else "lqg" if lqg_better else "comparable"


@kind("twin.delay_pi", plant="twin-rotor", uses_fmu=True, cost=6.0, defaults=DEFAULTS, criteria=CRITERIA)
def delay_pi(ctx: Context) -> None:
    """The paper's delayed PI law and LMI (Theorem 1 / Proposition 1) on the Twin Rotor, through its reduced
    (quasi-static-current) model; verified on the full nonlinear FMU and compared with the guide's LQG."""
    from labsuite.control.design import linearize
    from labsuite.control.design.delay_lmi import disturbance_gamma, lmi_map, sweep_disturbance
    from labsuite.control.design.twin_delay import design_twin_delayed_pi
    from labsuite.errors import DesignError, InputError

    P = ctx.params
    full = ctx.plant()
    if full.variant.get("motor_dynamics") != "full":
        raise InputError("variant: twin.delay_pi compares the reduced model with the full one; the spec's plant "
                         "must have motor_dynamics = 'full'")
    red_variant = dict(full.variant) | REDUCED
    red = ctx.plant(variant=red_variant)
    sigma, h, phi0 = float(P["sigma"]), float(P["h_s"]), float(P["phi0_rad"])
    lm_r = linearize(red, {"phi0_rad": phi0})
    lm_f = linearize(full, {"phi0_rad": phi0})
    n_r = lm_r.n_states

    # ---- 1. time-scale separation -----------------------------------------------------------------
    ef = np.linalg.eigvals(lm_f.A)
    electrical = float(np.max(np.abs(ef)))  # the two poles -R_a/L_a
    ctx.number("reduction.electrical_pole_rad_s", -electrical)
    ctx.number("reduction.electrical_rad_s", electrical)  # R_a/L_a, the magnitude the findings quote
    ctx.number("reduction.slowest_pole_rad_s_full", float(np.min(np.abs(ef))))

    # ---- 2. design: map, choice, gains, certificate -------------------------------------------------
    t_sw = np.arange(0.0, float(P["T_rec_s"]) + 0.005, 0.01)
    sw = sweep_disturbance(t_sw, G=float(P["G_N_m"]), T_rec_s=float(P["T_rec_s"]),
                           omega_min_rad_s=float(P["omega_min_rad_s"]), omega_max_rad_s=float(P["omega_max_rad_s"]),
                           q1=float(P["q1"]), q2=float(P["q2"]))
    Gh = np.vstack([lm_r.G, np.zeros((len(lm_r.output_names), lm_r.G.shape[1]))])
    gamma = disturbance_gamma(np.column_stack([sw, sw]) @ Gh.T)
    ctx.number("gamma", gamma)
    ctx.number("G_N_m", float(P["G_N_m"]))
    mp = lmi_map(lm_r.A, lm_r.B, lm_r.C, sigmas=P["map_sigmas"], hs_s=P["map_hs_s"], gamma=gamma)
    ctx.number("map.n_feasible", int(np.sum(mp.feasible)))
    ctx.number("map.n_points", int(mp.feasible.size))
    ctx.number("map.elapsed_s", mp.elapsed_s)
    crit = ctx.spec.criteria
    within = ctx.verdict("map.within_budget", "map_time", mp.elapsed_s)
    ctx.finding("twin_delay.map_time", elapsed_s=mp.elapsed_s, budget_s=crit["map_time"].threshold,
                within=within, n=int(mp.feasible.size), verdict="map.within_budget")
    if not within:
        ctx.finding("twin_delay.map_time_over", elapsed_s=mp.elapsed_s, budget_s=crit["map_time"].threshold,
                    n=int(mp.feasible.size), per_solve_s=ctx.number("map.per_solve_s", mp.elapsed_s / mp.feasible.size),
                    within=False, verdict="map.within_budget")
    mu_map = np.where(mp.feasible, mp.mu, np.nan)
    ctx.figure("map", "fig.twin_delay.map", [
        panel([grid(np.log10(mp.hs_s), mp.sigmas)], "log10(h / 1 s) [1]", "σ [1/s]", kind="heatmap",
              z=np.log10(mu_map), title="log10 μ (blank: infeasible)"),
    ], sigmas=list(map(float, mp.sigmas)), hs_s=list(map(float, mp.hs_s)))
    ctx.table("map", "tab.twin_delay.map", ("σ \\ h", *[f"{v:g}" for v in mp.hs_s]),
              [(float(s), *[(float(f"{v:.4g}") if f else "infeasible") for v, f in zip(mp.mu[i], mp.feasible[i],
                                                                                        strict=True)])
               for i, s in enumerate(mp.sigmas)], units=("1/s", *["s"] * len(mp.hs_s)))
    if np.any(mp.feasible):
        # how much h matters: the largest relative spread of mu over h at a fixed sigma
        spread = [float((np.nanmax(r) - np.nanmin(r)) / np.nanmin(r)) for r in mu_map if np.any(np.isfinite(r))]
        h_spread = max(spread)
        ctx.number("map.mu_rel_spread_over_h", h_spread)
        ib = np.unravel_index(np.nanargmin(mu_map), mu_map.shape)
        ctx.number("map.mu_best", float(mu_map[ib]))
        ctx.number("map.sigma_best", float(mp.sigmas[ib[0]]))
        flat = ctx.verdict("map.mu_flat_over_h", "mu_flat_over_h", h_spread)
        ctx.finding("twin_delay.map" if flat else "twin_delay.map_h_matters", n_feasible=int(np.sum(mp.feasible)),
                    n=int(mp.feasible.size), sigma_best=float(mp.sigmas[ib[0]]), h_best=float(mp.hs_s[ib[1]]),
                    mu_best=float(mu_map[ib]), spread=h_spread, mu_flat_over_h=flat,
                    flat_rel=crit["mu_flat_over_h"].threshold, verdict="map.mu_flat_over_h")
        # the rule for sigma: the largest map sigma whose mu (at the spec's h column, or the nearest) is within
        # sigma_rule_mu_factor of the smallest mu of that column
        j = int(np.argmin(np.abs(mp.hs_s - h)))
        col = mu_map[:, j]
        ok = np.isfinite(col) & (col <= float(P["sigma_rule_mu_factor"]) * np.nanmin(col))
        sigma_rule = float(np.max(mp.sigmas[ok]))
        ctx.number("sigma_rule", sigma_rule)
        ctx.number("sigma_rule_mu_min", float(np.nanmin(col)))
        ctx.number("sigma_rule_sigma_min_mu", float(mp.sigmas[int(np.nanargmin(col))]))
        follows = ctx.verdict("sigma_choice.follows_rule", "sigma_follows_rule", abs(sigma_rule - sigma))
        ctx.finding("twin_delay.sigma_choice" if follows else "twin_delay.sigma_off_rule", sigma=sigma,
                    sigma_rule=sigma_rule, factor=float(P["sigma_rule_mu_factor"]), mu_min=float(np.nanmin(col)),
                    sigma_min_mu=float(mp.sigmas[int(np.nanargmin(col))]), sigma_follows_rule=follows,
                    verdict="sigma_choice.follows_rule")
    try:
        design_twin_delayed_pi(phi0_rad=0.0, sigma=sigma, h_s=h, variant=full.variant,
                               parameters=dict(full.parameter_values))
        ctx.finding("twin_delay.hover", feasible=True, status="optimal")
        ctx.number("hover.feasible", True)
    except DesignError as exc:
        status = "infeasible" if "infeasible" in str(exc) else "failed"
        ctx.finding("twin_delay.hover", feasible=False, status=status)
        ctx.number("hover.feasible", False)
    t0 = time.perf_counter()
    des = design_twin_delayed_pi(sigma=sigma, h_s=h, phi0_rad=phi0, variant=full.variant,
                                 parameters=dict(full.parameter_values))
    prop1_s = time.perf_counter() - t0
    feas = design_twin_delayed_pi(sigma=sigma, h_s=h, phi0_rad=phi0, method="feasibility", variant=full.variant,
                                  parameters=dict(full.parameter_values))
    d = des.design
    ctx.number("design.prop1_time_s", prop1_s)
    within = ctx.verdict("design.within_budget", "prop1_time", prop1_s)
    ctx.finding("twin_delay.design_time" if within else "twin_delay.design_time_over", elapsed_s=prop1_s,
                budget_s=crit["prop1_time"].threshold, within=within, verdict="design.within_budget")
    zn = des.z_names
    phi_norm = float(P["phi_init_offset_rad"])  # z(0) = [phi offset, 0, ...]: the constant initial function
    rows = []
    for label, dd in (("min_mu", d), ("feasibility", feas.design)):
        mb = dd.stability.mu_bound(gamma)
        T = dd.stability.settling_time_s(gamma, phi_norm, 1.01 * mb)
        # the certificate, re-verified from the raw LMI variables (the LMI (14) assembled here)
        A, B = dd.Ahat, dd.Bhat
        tl = A @ dd.Q0 + dd.Q0 @ A.T + B @ dd.Y0 + dd.Y0.T @ B.T + dd.Q1 + 2 * sigma * dd.Q0
        M = np.block([[tl, B @ dd.Y1], [(B @ dd.Y1).T, -np.exp(-2 * sigma * h) * dd.Q1]])
        lmax = float(np.max(np.linalg.eigvalsh(0.5 * (M + M.T))))
        qmin = float(min(np.min(np.linalg.eigvalsh(dd.Q0)), np.min(np.linalg.eigvalsh(dd.Q1))))
        abscissa = float(np.max(np.linalg.eigvals(A + B @ (dd.K0 + dd.K1)).real))
        for k, v in (("kappa_Q0", dd.kappa), ("mu", mb), ("T_s", T), ("lmi_max_eig", lmax), ("Q_min_eig", qmin),
                     ("solver_status", dd.certificate.status), ("K0_max_abs", float(np.max(np.abs(dd.K0)))),
                     ("K1_max_abs", float(np.max(np.abs(dd.K1)))), ("delay_free_abscissa_1_s", abscissa)):
            ctx.number(f"{label}.{k}", v)
        verified = ctx.verdict(f"{label}.certificate_verified", "certificate", max(lmax, -qmin))
        ctx.finding("twin_delay.certificate" if verified else "twin_delay.certificate_fails", design=label,
                    lmi_max_eig=lmax, q_min_eig=qmin, certificate=verified, verdict=f"{label}.certificate_verified",
                    status=str(dd.certificate.status), cert_tol=crit["certificate"].threshold)
        ctx.table(f"K0_{label}", "tab.twin_delay.K0", ("", *zn),
                  [(c, *[float(f"{v:.4g}") for v in dd.K0[i]]) for i, c in enumerate(lm_r.control_names)],
                  design=label)
        ctx.table(f"K1_{label}", "tab.twin_delay.K1", ("", *zn),
                  [(c, *[float(f"{v:.4g}") for v in dd.K1[i]]) for i, c in enumerate(lm_r.control_names)],
                  design=label)
        rows.append((label, bool(dd.certificate.valid), float(f"{dd.kappa:.5g}"), float(f"{mb:.5g}"),
                     float(f"{T:.4g}"), lmax))
    ctx.table("design", "tab.twin_delay.design", ("design", "certified", "κ(Q0)", "μ", "T", "max eig (14)"), rows,
              units=("", "", "1", "1", "s", "1"), sigma=sigma, h_s=h, gamma=gamma)
    ctx.table("A_hat", "tab.twin_delay.A_hat", ("", *zn), matrix_rows(d.Ahat, zn, zn))
    mu = d.stability.mu_bound(gamma)
    T_s = d.stability.settling_time_s(gamma, phi_norm, 1.01 * mu)
    ctx.number("sigma", sigma)
    ctx.number("h_s", h)
    ctx.number("mu", mu)
    ctx.number("T_s", T_s)
    k1_rel = float(np.max(np.abs(d.K1)) / max(1.0, float(np.max(np.abs(d.K0)))))
    k1_zero = ctx.verdict("design.K1_zero", "K1_zero", k1_rel)
    ctx.finding("twin_delay.design", sigma=sigma, h_s=h, kappa=d.kappa, mu=mu, T_s=T_s, gamma=gamma,
                K1_zero=k1_zero, k1_rel=k1_rel, k1_tol=crit["K1_zero"].threshold, verdict="design.K1_zero")

    # the delay margin of the design: the whole law on measurements delayed by h (u = K0 z(t - h)); the
    # LMI never needs K1 (symmetric under Y1 -> -Y1, and its top-left block needs Ahat + Bhat K0 + sigma I
    # Hurwitz), so this is where a real loop delay shows
    from labsuite.control.design.delay_lmi import delay_spectrum

    hs = [float(v) for v in P["map_hs_s"]]
    keep, stable, dm_keys, failed = [], [], [], []
    for j, hh in enumerate(hs):
        sp = delay_spectrum(d.Ahat, d.Bhat @ (d.K0 + d.K1), hh)
        ctx.number(f"delay_margin.{j}.h_s", hh)
        ctx.number(f"delay_margin.{j}.abscissa_1_s", sp.abscissa)
        st = ctx.verdict(f"delay_margin.{j}.stable", "delay_stable", sp.abscissa)
        dc = ctx.verdict(f"delay_margin.{j}.decays", "delay_decays", sp.abscissa + sigma)
        dm_keys += [f"delay_margin.{j}.stable", f"delay_margin.{j}.decays"]
        if st:
            stable.append(hh)
        if dc:
            keep.append(hh)
        if not dc:
            failed.append((j, hh, float(sp.abscissa), st))
    ctx.number("delay_margin.n_failed", len(failed))
    if stable:  # the stability claim only where a verdict backs it
        ctx.finding("twin_delay.delay_margin", sigma=sigma, h_decay_s=max(keep) if keep else min(hs),
                    h_stable_s=max(stable), h_max_s=max(hs), any_decay=bool(keep), all_decay=len(keep) == len(hs),
                    all_stable=len(stable) == len(hs), verdicts=dm_keys)
    if failed:  # diagnosis and next step: the first map delay that loses the decay rate (or stability)
        j, hh, a, st = failed[0]
        ctx.finding("twin_delay.delay_margin_exceeded", h_s=hh, abscissa_1_s=a, sigma=sigma, delay_stable=st,
                    decay_value=ctx.numbers[f"delay_margin.{j}.decays_value"], decay_tol=crit["delay_decays"].threshold,
                    stable_tol=crit["delay_stable"].threshold, n_failed=len(failed), n=len(hs), h_design_s=h,
                    verdicts=[f"delay_margin.{jj}.{c}" for jj, *_ in failed for c in ("stable", "decays")])

    # ---- 3./4. runs on the FMUs ------------------------------------------------------------------
    Q6 = np.diag(np.asarray(P["Q_diag"], float))
    if Q6.shape != (n_r, n_r):
        raise InputError(f"params.Q_diag: {len(P['Q_diag'])} entries, expected {n_r} ({', '.join(lm_r.state_names)})")
    R = np.diag(np.asarray(P["R_diag"], float))
    W, V = np.diag(np.asarray(P["W_diag"], float)), np.diag(np.asarray(P["V_diag"], float))

    def Q_for(model):
        Q = np.zeros((len(model.state_names),) * 2)
        for i, s in enumerate(lm_r.state_names):
            Q[model.state_names.index(s), model.state_names.index(s)] = Q6[i, i]
        return Q

    def x_init(model):
        op = model.operating_point(phi0_rad=phi0)
        x = dict(zip(model.state_names, op.x0.tolist(), strict=True))
        x["phi"] += float(P["phi_init_offset_rad"])
        return x

    sweep = _sweep_kw(P)
    base = {"dt_s": float(P["dt_s"]), "sample_time_s": float(P["ctrl_dt_s"]), "operating_point": {"phi0_rad": phi0}}
    cases: dict[str, tuple] = {}
    for label, variant, model in (("full", dict(full.variant), full), ("reduced", red_variant, red)):
        K0, K1 = des.gains_for(model.state_names)
        pi_kw = base | {"K0": K0, "K1": K1, "delay_s": h, "initial_state": x_init(model)}
        lqg_kw = base | {"Q": Q_for(model), "R": R, "W": W, "V": V, "initial_state": x_init(model)}
        for dist in (False, True):
            tag = "sweep" if dist else "nominal"
            cases[f"pi.{label}.{tag}"] = (variant, "delayed-pi", pi_kw | {"sweep": sweep if dist else None})
            cases[f"lqg.{label}.{tag}"] = (variant, "lqg", lqg_kw | {"sweep": sweep if dist else None})
            if label == "full":  # the LQR on the true states, as the delayed PI law (the LQG sees an estimate)
                lqr_kw = {k: v for k, v in lqg_kw.items() if k not in ("W", "V")}
                cases[f"lqr.full.{tag}"] = (variant, "lqr", lqr_kw | {"sweep": sweep if dist else None})
        if label == "full":  # the same law on measurements delayed by h (u = K0 z(t - h)), under the sweep
            cases["pi_delayed.full.sweep"] = (variant, "delayed-pi", pi_kw | {"K0": np.zeros_like(K0), "K1": K0 + K1,
                                                                             "sweep": sweep})
        for c in ("v_phi", "v_theta"):
            cases[f"step.{label}.{c}"] = (variant, "open-step", {"phi0_rad": phi0, "dt_s": float(P["dt_s"]),
                                                                "dv": {c: float(P["step_dv_V"])}})
    seed = int(ctx.spec.seed)
    items = [(v, c, kw, float(P["step_t_final_s"]) if c == "open-step" else float(P["t_final_s"]), seed)
             for v, c, kw in cases.values()]
    runs = dict(zip(cases, ctx.map(_run, items), strict=True))
    done = {}
    for (k, r), (*_, t_plan, _) in zip(runs.items(), items, strict=True):
        t_end = ctx.number(f"run.{k}.t_end_s", float(r["t_s"][-1]) if len(r["t_s"]) else 0.0)
        done[k] = ctx.verdict(f"run.{k}.completes", "completes", t_end / t_plan)
        if not done[k]:
            ctx.finding("twin_delay.run_cut_short", run=k, t_end_s=t_end, t_final_s=t_plan, status=str(r["status"]),
                        completes=False, verdict=f"run.{k}.completes")

    # reduction error: open-loop steps and closed-loop LQG (nominal), full FMU against reduced FMU
    tol = crit["reduction_agrees"].threshold
    errs = {}
    for tag in ("step.{}.v_phi", "step.{}.v_theta", "lqg.{}.nominal", "pi.{}.nominal"):
        a, b = runs[tag.format("full")], runs[tag.format("reduced")]
        n = min(len(a["t_s"]), len(b["t_s"]))
        e = max(float(np.max(np.abs(_col(a, o)[:n] - _col(b, o)[:n]))) for o in ("phi", "theta"))
        moved = max(float(np.ptp(_col(a, o))) for o in ("phi", "theta"))
        key = tag.format("x").replace(".x", "")
        errs[key] = e
        ctx.number(f"reduction.{key}.max_angle_err_rad", e)
        ctx.number(f"reduction.{key}.angle_range_rad", moved)
    ol = max(errs["step.v_phi"], errs["step.v_theta"])
    agree = {case: ctx.verdict(f"reduction.{case}.agrees", "reduction_agrees", e)
             for case, e in (("open_loop", ol), ("closed_loop", errs["lqg.nominal"]), ("pi", errs["pi.nominal"]))}
    ctx.finding("twin_delay.reduction_open_loop", max_err_rad=ol, tol_rad=tol, held=agree["open_loop"],
                reduction_agrees=agree["open_loop"], verdict="reduction.open_loop.agrees",
                dv_V=float(P["step_dv_V"]), t_s=float(P["step_t_final_s"]))
    ctx.finding("twin_delay.reduction_closed_loop", max_err_rad=errs["lqg.nominal"], tol_rad=tol,
                held=agree["closed_loop"], reduction_agrees=agree["closed_loop"],
                verdict="reduction.closed_loop.agrees")
    # validity: the largest closed-loop pole magnitude (LQR on the reduced model, delayed PI) far below R_a/L_a
    from labsuite.control.design import lqr

    Kl = lqr(lm_r.A, lm_r.B, Q6, R).K
    fastest = max(float(np.max(np.abs(np.linalg.eigvals(lm_r.A - lm_r.B @ Kl)))),
                  float(np.max(np.abs(np.linalg.eigvals(d.Ahat + d.Bhat @ (d.K0 + d.K1))))))
    ratio = fastest / electrical
    ctx.number("reduction.fastest_closed_loop_rad_s", fastest)
    ctx.number("reduction.separation_ratio", ratio)
    valid = ctx.verdict("reduction.separated", "separated", ratio)
    ctx.finding("twin_delay.separation", fastest_rad_s=fastest, electrical_rad_s=electrical, ratio=ratio,
                max_ratio=crit["separated"].threshold, valid=valid, separated=valid, verdict="reduction.separated")
    if not valid:
        ctx.finding("twin_delay.separation_fails", fastest_rad_s=fastest, electrical_rad_s=electrical, ratio=ratio,
                    max_ratio=crit["separated"].threshold, separated=False, verdict="reduction.separated")
    for case, ok in agree.items():
        if not ok:
            e = ctx.numbers[f"reduction.{case}.agrees_value"]
            ctx.finding("twin_delay.reduction_fails", case=case, max_err_rad=e, tol_rad=tol, ratio=ratio,
                        reduction_agrees=False, verdict=f"reduction.{case}.agrees")

    # bound (18) on the full nonlinear FMU (and on the reduced one), under the sweep and without
    x0r = lm_r.x0
    for label in ("full", "reduced"):
        for tag in ("nominal", "sweep"):
            r = runs[f"pi.{label}.{tag}"]
            z = np.column_stack([*(_col(r, s) - x0r[i] for i, s in enumerate(lm_r.state_names)), r["int"]])
            znorm = np.linalg.norm(z, axis=1)
            g = gamma if tag == "sweep" else 0.0
            bound = d.stability.bound(r["t_s"], g, phi_norm)
            judged = np.maximum(znorm, bound) > float(P["norm_floor"])
            ratio_b = float(np.max(znorm[judged] / bound[judged])) if np.any(judged) else float("nan")
            k = f"bound.{label}.{tag}"
            run_key = f"pi.{label}.{tag}"
            ctx.number(f"{k}.max_ratio", ratio_b)
            # judged on the whole horizon only: a run cut short has its own finding (twin_delay.run_cut_short)
            held = ctx.verdict(f"{k}.held", "bound_holds", ratio_b if done[run_key] else float("nan"))
            ctx.number(f"{k}.z_norm_max", float(np.max(znorm)))
            ctx.number(f"{k}.z_norm_final", float(znorm[-1]))
            mu_g = d.stability.mu_bound(g)
            ctx.number(f"{k}.mu", mu_g)
            after = r["t_s"] >= T_s
            ult = ult_ratio = None
            if g > 0 and np.any(after):
                ult_ratio = float(np.max(znorm[after]) / mu_g)
                ult = ctx.verdict(f"{k}.ultimate_held", "ultimate_bound", ult_ratio)
            keys = [f"{k}.held"] + ([f"{k}.ultimate_held"] if ult is not None else [])
            if label == "full":
                ctx.finding("twin_delay.bound", plant=label, disturbance=tag == "sweep", held=held, max_ratio=ratio_b,
                            mu=mu_g, z_max=float(np.max(znorm)), bound_holds=held, ultimate=ult,
                            ultimate_bound=ult, ult_ratio=ult_ratio, T_s=T_s, verdicts=keys)
            if not held:
                ctx.finding("twin_delay.bound_fails", plant=label, disturbance=tag == "sweep", max_ratio=ratio_b,
                            completes=done[run_key], bound_holds=False, tol=crit["bound_holds"].threshold,
                            verdicts=[f"{k}.held", f"run.{run_key}.completes"])
            if ult is False:
                ctx.finding("twin_delay.ultimate_fails", plant=label, ult_ratio=ult_ratio, mu=mu_g, T_s=T_s,
                            ultimate_bound=False, verdict=f"{k}.ultimate_held")
                ctx.figure(f"pi_{tag}", "fig.twin_delay.pi", [
                    panel([line(r["t_s"], _col(r, "phi"), "φ"), line(r["t_s"], _col(r, "theta"), "θ", "--")],
                          "t [s]", "angle [rad]"),
                    panel([line(r["t_s"], r["u"][:, 1], "v_φ"), line(r["t_s"], r["u"][:, 0], "v_θ", "--")],
                          "t [s]", "u [V]"),
                    panel([line(r["t_s"], znorm, "‖z(t)‖"), line(r["t_s"], bound, "bound (18)", ":")],
                          "t [s]", "norm [1]", kind="semilogy",
                          hlines=((d.stability.mu_bound(g), "μ"),) if g > 0 else ()),
                ], ncols=3, disturbance=tag == "sweep", intervals_s=[list(iv) for iv in P["intervals_s"]] if g else [])

    # comparison with the LQG on the same runs (full FMU)
    x0f = lm_f.x0
    u0 = np.array([lm_f.u0[list(lm_f.input_names).index(c)] for c in ("v_theta", "v_phi")])
    Qf = Q_for(full)
    iv = np.asarray(P["intervals_s"], float)
    rel = crit["better"].threshold
    table = []
    sgn = float(np.sign(float(P["phi_init_offset_rad"])) or 1.0)
    for metric in ("J", "overshoot_phi_rad", "peak_theta_rad", "peak_u_V", "settling_s", "reject_rms_rad",
                   "reject_peak_rad"):
        vals = {}
        for ctrl in ("pi", "lqg", "lqr"):
            nom, swr = runs[f"{ctrl}.full.nominal"], runs[f"{ctrl}.full.sweep"]
            if metric == "J":
                v = cost_J(nom["t_s"], nom["x"], nom["u"], x0f, u0, Qf, R)
            elif metric == "overshoot_phi_rad":  # the swing past phi0 (the run starts offset from it)
                v = max(0.0, float(np.max(sgn * (x0f[0] - _col(nom, "phi")))))
            elif metric == "peak_theta_rad":  # the yaw excursion the elevation manoeuvre couples in
                v = float(np.max(np.abs(_col(nom, "theta") - x0f[2])))
            elif metric == "peak_u_V":
                v = float(np.max(np.abs(nom["u"] - u0)))
            elif metric == "settling_s":
                v = settling_time_s(nom["t_s"], _col(nom, "phi"), x0f[0], band=float(P["settle_band_rad"]))
            else:
                t = swr["t_s"]
                mask = np.zeros(t.size, bool)
                for a, b in iv:
                    mask |= (t >= a) & (t <= b)
                dev = np.column_stack([_col(swr, "phi") - x0f[0], _col(swr, "theta") - x0f[2]])[mask]
                v = rms(dev) if metric == "reject_rms_rad" else float(np.max(np.abs(dev)))
            vals[ctrl] = float(v)
            ctx.number(f"compare.{ctrl}.{metric}", float(v))
        pi_b = ctx.verdict(f"compare.{metric}.pi_better", "better", _advantage(vals["pi"], vals["lqg"]))
        lqg_b = ctx.verdict(f"compare.{metric}.lqg_better", "better", _advantage(vals["lqg"], vals["pi"]))
        verdict = _better(pi_b, lqg_b, bool(np.isfinite(vals["pi"]) and np.isfinite(vals["lqg"])))
        ctx.number(f"compare.{metric}.better", verdict)
        adv = ctx.numbers[f"compare.{metric}.{'lqg' if verdict == 'lqg' else 'pi'}_better_value"]
        ctx.finding(f"twin_delay.compare_{verdict}", metric=metric, pi=vals["pi"], lqg=vals["lqg"], lqr=vals["lqr"],
                    better=verdict, rel=rel, advantage=abs(adv) if np.isfinite(adv) else None,
                    verdicts=[f"compare.{metric}.pi_better", f"compare.{metric}.lqg_better"])
        table.append((METRIC_LABELS[metric], vals["pi"], vals["lqg"], BETTER_LABELS[verdict], vals["lqr"]))
    ctx.table("compare", "tab.twin_delay.compare", ("metric", "delayed PI", "LQG", "better", "LQR (true states)"),
              table, units=("", "", "", "", ""), rel=rel)
    rd, rs = runs["pi_delayed.full.sweep"], runs["pi.full.sweep"]
    J_d, J_s = (cost_J(r["t_s"], r["x"], r["u"], x0f, u0, Qf, R) for r in (rd, rs))
    ctx.number("delayed_measurement.J", J_d)
    ctx.number("delayed_measurement.J_pct", 100.0 * (J_d - J_s) / J_s if J_s else float("nan"))
    ctx.number("delayed_measurement.J_undelayed", J_s)
    ctx.finding("twin_delay.delayed_measurement", h_s=h, completes=done["pi_delayed.full.sweep"], J=J_d,
                J_undelayed=J_s, pct=100.0 * (J_d - J_s) / J_s if J_s else float("nan"),
                verdict="run.pi_delayed.full.sweep.completes")
    nom_pi, nom_lqg = runs["pi.full.nominal"], runs["lqg.full.nominal"]
    ctx.figure("compare", "fig.twin_delay.compare", [
        panel([line(nom_pi["t_s"], _col(nom_pi, "phi"), "φ delayed PI"),
               line(nom_lqg["t_s"], _col(nom_lqg, "phi"), "φ LQG", "--")], "t [s]", "φ [rad]"),
        panel([line(runs["pi.full.sweep"]["t_s"], _col(runs["pi.full.sweep"], "theta"), "θ delayed PI"),
               line(runs["lqg.full.sweep"]["t_s"], _col(runs["lqg.full.sweep"], "theta"), "θ LQG", "--")],
              "t [s]", "θ [rad]"),
    ], ncols=2)
    # what the reduction costs: the delayed PI on the full FMU against the reduced FMU (J), and the certificate
    # holds for the reduced linear model only
    J_full = ctx.numbers["compare.pi.J"]
    rr = runs["pi.reduced.nominal"]
    J_red = cost_J(rr["t_s"], rr["x"], rr["u"], lm_r.x0, u0, Q6, R)
    ctx.number("reduction.pi.J_reduced", J_red)
    ctx.number("reduction.pi.J_pct", 100.0 * (J_full - J_red) / J_red if J_red else float("nan"))
    ctx.finding("twin_delay.reduction_cost", J_full=J_full, J_reduced=J_red,
                pct=100.0 * (J_full - J_red) / J_red if J_red else float("nan"),
                err_rad=errs["pi.nominal"], tol_rad=tol, held=agree["pi"], reduction_agrees=agree["pi"],
                verdict="reduction.pi.agrees")
    ctx.meta["solver"] = d.certificate.solver
    ctx.meta["reduced_variant"] = red_variant
