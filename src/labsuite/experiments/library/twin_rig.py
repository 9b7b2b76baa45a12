"""Guide §3.3 (the real Twin Rotor) on a clearly labelled VIRTUAL rig, or on a user's measured CSV data.

The virtual rig is the nonlinear plant FMU with what a real rig adds and the model lacks:

* the unmodelled force of item 8: the model variant ``reaction_torque = "on"`` (the main motor's torque
  reacting on the yaw axis, ``-c_react G_phi i_phi cos(phi)``, see ``labsuite.models.twin_rotor``),
* parameter mismatch: the rig's true parameters are the nominal ones times ``rig_mismatch`` factors
  (FMU start values; the designs use the nominal model),
* encoder quantization ``rig_quant_rad`` and sensor noise ``rig_V_diag`` on the measured angles,
  process noise ``rig_W_diag`` on the two torques, actuator saturation (the model's input limits).

Every result of these kinds carries ``numbers["rig.virtual"] = True`` (False for CSV data) and a
``rig.virtual_label`` finding; true states are only reported because the rig is virtual.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from labsuite.errors import InputError, suggest
from labsuite.experiments.context import Context, line, panel
from labsuite.experiments.library._common import diag_matrix, pct_change, record_noise_convention, twin_op_kwargs
from labsuite.experiments.library._metrics import cost_J, rms
from labsuite.experiments.library._rig_log import (
    load_rig_log,
    loop_metrics,
    ref_steps_of,
    settling_time_smooth_s,
    write_rig_log,
)
from labsuite.experiments.library._sim import RIG_VARIANT, Traj, TwinRun
from labsuite.experiments.library.twin_control import (
    CL_DEFAULTS,
    KF_DEFAULTS,
    J_of,
    design_point,
    initial_state,
    observer_of,
    u_op_of,
)
from labsuite.experiments.library.twin_sim import run_point
from labsuite.experiments.registry import kind

RIG_DEFAULTS: dict[str, Any] = {
    "rig_mismatch": {"K_phi": 1.08, "K_theta": 0.93, "zeta_phi": 1.3, "zeta_theta": 1.2},
    "rig_c_react": 1.0,
    "rig_V_diag": [1.0e-6, 1.0e-6],
    "rig_W_diag": [1.3e-6, 1.7e-6],
    "rig_quant_rad": 2 * np.pi / 4096,
    "rig_saturate": True,
}


def rig_variant(spec) -> dict[str, str]:
    """The rig's model variant: the spec's variant with the reaction torque on."""
    base = spec.variant
    if isinstance(base, dict):
        out = dict(base)
    elif isinstance(base, str):
        out = {"preset": base}
    else:
        out = {}
    return out | RIG_VARIANT


def rig_parameters(ctx: Context, model) -> dict[str, float]:
    """The virtual rig's true parameter values (nominal x mismatch factors, plus c_react)."""
    P = ctx.params
    problems = []
    out = {}
    for k, f in dict(P["rig_mismatch"]).items():
        if k not in model.parameter_names:
            problems.append(f"params.rig_mismatch: unknown parameter '{k}'{suggest(k, model.parameter_names)}")
        elif isinstance(f, bool) or not isinstance(f, int | float) or not f > 0:
            problems.append(f"params.rig_mismatch.{k} = {f!r}: expected a factor > 0")
        else:
            out[k] = float(model.parameter_values[k]) * float(f)
    if problems:
        raise InputError(problems)
    out["c_react"] = float(P["rig_c_react"])
    return out


def discuss_failures(ctx: Context) -> None:
    """One finding per criterion that some case fails and no other finding discusses: the cases, and the
    diagnosis and next step of that criterion (catalog ``rig.failure_diagnosis.<criterion>``)."""
    named = set()
    for f in ctx.findings:
        named |= set(f.params.get("verdicts") or ())
        if isinstance(f.params.get("verdict"), str):
            named.add(f.params["verdict"])
    by_crit: dict[str, list[str]] = {}
    for v in ctx.verdicts:
        if not v.passed and v.key not in named:
            by_crit.setdefault(v.criterion, []).append(v.key)
    for crit, keys in by_crit.items():
        cases = [k[:-len(crit) - 1] if k.endswith("." + crit) else k for k in keys]
        ctx.finding("rig.criterion_failed", criterion=crit, verdicts=keys, cases=cases, n=len(keys))


def label_partly_virtual(ctx: Context) -> None:
    """With a measured log, the other designs of the item still run on the virtual rig: say so."""
    ctx.finding("rig.partly_virtual", mismatch=dict(ctx.params["rig_mismatch"]), c_react=ctx.params["rig_c_react"],
                quant_rad=ctx.params["rig_quant_rad"])


def label_virtual(ctx: Context, virtual: bool = True) -> None:
    """Record that the data come from the virtual rig (or from measured CSV data)."""
    ctx.number("rig.virtual", virtual)
    record_noise_convention(ctx, float(ctx.params["ctrl_dt_s"]))
    if virtual:
        ctx.finding("rig.virtual_label", mismatch=dict(ctx.params["rig_mismatch"]), c_react=ctx.params["rig_c_react"],
                    quant_rad=ctx.params["rig_quant_rad"])
    ctx.meta["virtual_rig"] = virtual


def run_on_rig(ctx: Context, runs: list[TwinRun]) -> list[Traj]:
    """Run scenarios on the virtual rig's FMU (in parallel)."""
    var = rig_variant(ctx.spec)
    return ctx.map(run_point, [(ctx.spec, r, var) for r in runs])


def run_on_model(ctx: Context, runs: list[TwinRun]) -> list[Traj]:
    """Run scenarios on the nominal model's FMU (the 'simulation' a rig result is compared with)."""
    return ctx.map(run_point, [(ctx.spec, r, "spec") for r in runs])


# ---------------------------------------------------------------------------------------------------------
# Item 1: step tests and the least-squares estimate of K_phi
# ---------------------------------------------------------------------------------------------------------
def load_step_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read measured step-test data: columns ``t_s``, ``v_phi_V``, ``phi_rad`` (others ignored).

    Raises
    ------
    InputError
        Missing file or columns, non-numeric or non-increasing time (every problem listed).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"step-test CSV '{path}' does not exist")
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(row for row in fh if not row.lstrip().startswith("#")))
    need = ("t_s", "v_phi_V", "phi_rad")
    cols = rows[0].keys() if rows else []
    problems = [f"{path.name}: missing column '{c}'{suggest(c, list(cols))} (expected columns {', '.join(need)})"
                for c in need if c not in cols]
    if problems:
        raise InputError(problems)
    try:
        data = {c: np.array([float(r[c]) for r in rows]) for c in need}
    except ValueError as exc:
        raise InputError(f"{path.name}: non-numeric value ({exc})") from None
    if data["t_s"].size < 10 or np.any(np.diff(data["t_s"]) <= 0):
        raise InputError(f"{path.name}: t_s must be strictly increasing with at least 10 samples")
    return data


def write_step_csv(path: str | Path, t_s, v_phi_V, phi_rad) -> Path:
    """Write step-test data in the format :func:`load_step_csv` reads."""
    path = Path(path)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "v_phi_V", "phi_rad"])
        for row in zip(t_s, v_phi_V, phi_rad, strict=True):
            w.writerow([f"{v:.9g}" for v in row])
    return path


def segment_centres(t_s, v, phi, *, settle_s: float, omega_grid) -> list[dict[str, float]]:
    """For each constant-voltage segment, fit ``phi = c + a cos(w t) + b sin(w t)`` (least squares, best ``w``
    on the grid) after ``settle_s``; the centre ``c`` is the equilibrium angle of that voltage.

    Returns a list of ``{"v_V", "phi_eq_rad", "phi_eq_std_rad", "omega_rad_s", "n"}``.
    """
    t_s, v, phi = (np.asarray(a, float) for a in (t_s, v, phi))
    edges = np.r_[0, np.nonzero(np.abs(np.diff(v)) > 1e-9)[0] + 1, v.size]
    out = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        t = t_s[a:b] - t_s[a]
        keep = t >= settle_s
        if np.sum(keep) < 20:
            continue
        tt, yy = t[keep], phi[a:b][keep]
        best = None
        for w in omega_grid:
            X = np.column_stack([np.ones_like(tt), np.cos(w * tt), np.sin(w * tt)])
            coef, res, *_ = np.linalg.lstsq(X, yy, rcond=None)
            r = float(np.sum((yy - X @ coef) ** 2))
            if best is None or r < best[0]:
                best = (r, w, coef, X)
        r, w, coef, X = best
        dof = max(1, tt.size - 4)
        s2 = r / dof
        cov = s2 * np.linalg.inv(X.T @ X)
        out.append({"v_V": float(v[a]), "phi_eq_rad": float(coef[0]), "phi_eq_std_rad": float(np.sqrt(cov[0, 0])),
                    "omega_rad_s": float(w), "n": int(tt.size)})
    return out


def estimate_K_phi(model, segments, *, phi_init_rad: float = 0.0) -> dict[str, float]:
    """Least-squares ``K_phi`` from equilibria: ``L_e K_phi w|w| = -T_g(phi_eq)`` for each voltage.

    The rotor speed is not measured: ``w`` is the motor's steady state ``v / (R_a B / G + G)`` (motor
    parameters assumed known). Returns the estimate, its standard error (from the residuals) and a
    95 % interval (Student t).
    """
    import casadi as ca
    from scipy import stats

    from labsuite.models.twin_rotor import gravity_torque

    phi = ca.SX.sym("phi")
    Pp = dict(model.parameter_values)
    tg = ca.Function("tg", [phi], [gravity_torque(phi, Pp, model.variant)])
    B = Pp["B_phi"] if model.variant["friction_assignment"] == "subscripts" else Pp["B_theta"]
    k_motor = 1.0 / (Pp["R_a_phi"] * B / Pp["G_phi"] + Pp["G_phi"])
    a = []
    b = []
    for s in segments:
        w = k_motor * s["v_V"]
        a.append(Pp["L_e"] * w * abs(w))
        b.append(-float(tg(s["phi_eq_rad"])))
    a, b = np.asarray(a), np.asarray(b)
    n = a.size
    if n < 2:
        raise InputError(f"K_phi estimation needs at least 2 constant-voltage segments, got {n}")
    K = float(a @ b / (a @ a))
    res = b - K * a
    s2 = float(res @ res / (n - 1))
    se = float(np.sqrt(s2 / (a @ a)))
    tq = float(stats.t.ppf(0.975, n - 1))
    return {"K_phi": K, "K_phi_std": se, "K_phi_ci95_low": K - tq * se, "K_phi_ci95_high": K + tq * se,
            "n_segments": n, "residual_rms_N_m": float(np.sqrt(np.mean(res ** 2)))}


def step_test_runs(ctx: Context, model) -> list[TwinRun]:
    """The virtual rig's step tests: one run per main-rotor voltage of ``params.v_levels_V``, each from hover
    at phi = 0 with a yaw hold on the tail rotor (the elevation is almost undamped: a staircase would
    accumulate the swings of every step and throw the beam over the top)."""
    P = ctx.params
    n = len(model.states)
    K_hold = np.zeros((2, n))
    K_hold[0, model.index("states", "theta")] = float(P["yaw_hold_kp_V_rad"])
    K_hold[0, model.index("states", "dtheta")] = float(P["yaw_hold_kd_V_s_rad"])
    op = model.operating_point(phi0_rad=0.0)
    levels = [float(v) for v in P["v_levels_V"]]
    return [TwinRun(t_final_s=float(P["level_s"]), dt_s=float(P["dt_s"]), x_init=tuple(op.x0), controller="open",
                    u_steps=((0.0, {"v_phi": lv}),), u_op=(0.0, lv), K=K_hold, x_op=tuple(op.x0),
                    ctrl_dt_s=float(P["ctrl_dt_s"]), V=diag_matrix("rig_V_diag", P["rig_V_diag"], 2),
                    W=diag_matrix("rig_W_diag", P["rig_W_diag"], 2), quant_rad=float(P["rig_quant_rad"]) or None,
                    saturate=bool(P["rig_saturate"]), parameters=rig_parameters(ctx, model), seed=seed)
            for lv, seed in zip(levels, ctx.point_seeds(len(levels)), strict=True)]


def model_phi_eq(model, v_phi_V: float, *, K_phi: float | None = None) -> float:
    """The model's equilibrium elevation for a constant main-rotor voltage (the 'simulation' of a step test
    at steady state): ``L_e K_phi w |w| + T_g(phi) = 0`` with the motor's steady speed ``w = v / (R B / G + G)``.
    NaN when no equilibrium lies in (-pi/2, pi/2)."""
    import casadi as ca
    from scipy.optimize import brentq

    from labsuite.models.twin_rotor import gravity_torque

    Pp = dict(model.parameter_values)
    Kp = float(Pp["K_phi"] if K_phi is None else K_phi)
    phi = ca.SX.sym("phi")
    tg = ca.Function("tg", [phi], [gravity_torque(phi, Pp, model.variant)])
    B = Pp["B_phi"] if model.variant["friction_assignment"] == "subscripts" else Pp["B_theta"]
    w = v_phi_V / (Pp["R_a_phi"] * B / Pp["G_phi"] + Pp["G_phi"])

    def f(x):
        return Pp["L_e"] * Kp * w * abs(w) + float(tg(x))

    grid_ = np.linspace(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3, 181)
    vals = np.array([f(x) for x in grid_])
    for a, b, fa, fb in zip(grid_[:-1], grid_[1:], vals[:-1], vals[1:], strict=True):
        if fa == 0.0:
            return float(a)
        if fa * fb < 0:
            return float(brentq(f, a, b, xtol=1e-12))
    return float("nan")


@kind("twin.rig_step", plant="twin-rotor", uses_fmu=True, cost=3.0,
      criteria={"identifies": {"op": "<=", "threshold": 0.02, "unit": "1",
                               "description": "relative standard error of the least-squares K_phi"},
                "explains": {"op": "<=", "threshold": 0.01, "unit": "rad",
                             "description": "RMS of the measured minus the model's equilibrium angle over the "
                                            "voltage levels, with the estimated K_phi in the model"}},
      defaults=RIG_DEFAULTS | {"csv_path": "", "v_levels_V": [4.3, 4.6, 4.9, 5.1], "level_s": 20.0,
                               "settle_s": 4.0, "dt_s": 0.002, "ctrl_dt_s": 0.002, "yaw_hold_kp_V_rad": 2.0,
                               "yaw_hold_kd_V_s_rad": 10.0, "omega_min_rad_s": 1.0, "omega_max_rad_s": 3.0,
                               "n_omega": 201})
def rig_step(ctx: Context) -> None:
    """Guide §3.3 item 1: step tests against simulation; least-squares K_phi with its uncertainty and error."""
    P = ctx.params
    model = ctx.plant()
    omega_grid = np.linspace(float(P["omega_min_rad_s"]), float(P["omega_max_rad_s"]), int(P["n_omega"]))
    settle = float(P["settle_s"])
    levels = [float(v) for v in P["v_levels_V"]]
    T = float(P["level_s"])
    if P["csv_path"]:
        # a rig log with (at least) t_s, v_phi_V, phi_rad (see labsuite.experiments.library._rig_log)
        data = load_step_csv(P["csv_path"])
        label_virtual(ctx, False)
        t, v, phi = data["t_s"], data["v_phi_V"], data["phi_rad"]
        truth = None
    else:
        label_virtual(ctx, True)
        # one run per level, each from hover at phi = 0 (the elevation is almost undamped: a staircase
        # would accumulate the swings of every step and throw the beam over the top)
        runs = step_test_runs(ctx, model)
        rig_trs = run_on_rig(ctx, runs)
        sim_trs = run_on_model(ctx, [replace(r, V=None, W=None, quant_rad=None, parameters={}) for r in runs])
        for tag, trs in (("rig", rig_trs), ("sim", sim_trs)):
            for lv, tr in zip(levels, trs, strict=True):
                if tr.status != "ok":
                    raise InputError(f"step test at {lv:g} V: the {tag} run left the physical range "
                                     f"({tr.meta.get('message')}); lower params.v_levels_V")
        t = np.concatenate([tr.t_s + i * T for i, tr in enumerate(rig_trs)])
        v = np.concatenate([tr.control("v_phi") for tr in rig_trs])
        phi = np.concatenate([tr.y[:, 0] for tr in rig_trs])
        sim_phi = np.concatenate([tr.state("phi") for tr in sim_trs])
        ctx.number("sim_vs_rig.phi_rms_diff_rad", rms(sim_phi - phi))
        ctx.number("rig.theta_max_abs_rad", float(max(np.max(np.abs(tr.state("theta"))) for tr in rig_trs)))
        truth = rig_parameters(ctx, model)["K_phi"]
    segs = segment_centres(t, v, phi, settle_s=settle, omega_grid=omega_grid)
    est = estimate_K_phi(model, segs)
    for k, val in est.items():
        ctx.number(f"estimate.{k}", val)
    ctx.number("nominal.K_phi", float(model.parameter_values["K_phi"]))
    # the simulation at steady state: the model's equilibrium angle for each voltage, nominal and with the estimate
    eq_nom = [model_phi_eq(model, s["v_V"]) for s in segs]
    eq_est = [model_phi_eq(model, s["v_V"], K_phi=est["K_phi"]) for s in segs]
    d_nom = [s["phi_eq_rad"] - e for s, e in zip(segs, eq_nom, strict=True)]
    d_est = [s["phi_eq_rad"] - e for s, e in zip(segs, eq_est, strict=True)]
    ctx.number("model_eq.rms_diff_nominal_rad", rms(np.asarray(d_nom)))
    ctx.number("model_eq.rms_diff_estimated_rad", rms(np.asarray(d_est)))
    ctx.table("segments", "tab.rig.segments", ("v_φ", "φ_eq", "σ(φ_eq)", "φ_eq model", "φ_eq model (K_φ est.)",
                                               "ω fit", "samples"),
              [(s["v_V"], round(s["phi_eq_rad"], 6), float(f"{s['phi_eq_std_rad']:.3g}"), round(a, 6), round(b, 6),
                round(s["omega_rad_s"], 4), s["n"]) for s, a, b in zip(segs, eq_nom, eq_est, strict=True)],
              units=("V", "rad", "rad", "rad", "rad", "rad/s", ""), virtual=truth is not None)
    ctx.number("model_eq.mean_diff_nominal_rad", float(np.mean(d_nom)))
    ctx.verdict("estimate.identifies", "identifies", abs(est["K_phi_std"] / est["K_phi"]))
    ctx.verdict("model_eq.explains", "explains", ctx.numbers["model_eq.rms_diff_estimated_rad"])
    ctx.finding("rig.step_vs_model", rms_nominal_rad=ctx.numbers["model_eq.rms_diff_nominal_rad"],
                rms_estimated_rad=ctx.numbers["model_eq.rms_diff_estimated_rad"],
                mean_diff_nominal_rad=float(np.mean(d_nom)), n_levels=len(segs))
    if truth is not None:
        err = pct_change(est["K_phi"], truth)
        ctx.number("rig.K_phi_true", truth)
        ctx.number("estimate.error_pct", err)
        ctx.number("estimate.true_in_ci95", bool(est["K_phi_ci95_low"] <= truth <= est["K_phi_ci95_high"]))
        ctx.finding("rig.K_phi_estimate", K_phi=est["K_phi"], std=est["K_phi_std"], true=truth, error_pct=err,
                    nominal=float(model.parameter_values["K_phi"]))
        # re-simulate with the estimate: the model moves towards the rig
        sim2 = run_on_model(ctx, [replace(r, V=None, W=None, quant_rad=None, parameters={"K_phi": est["K_phi"]})
                                  for r in runs])
        sim2_phi = np.concatenate([tr.state("phi") for tr in sim2])
        ctx.number("sim_updated_vs_rig.phi_rms_diff_rad", rms(sim2_phi - phi))
        ctx.finding("rig.model_update", rms_before_rad=ctx.numbers["sim_vs_rig.phi_rms_diff_rad"],
                    rms_after_rad=ctx.numbers["sim_updated_vs_rig.phi_rms_diff_rad"])
        ctx.figure("steps", "fig.rig.steps", [
            panel([line(t, phi, "φ rig (measured)"), line(t, sim_phi, "φ simulation", "--"),
                   line(t, sim2_phi, "φ simulation, K_φ estimated", ":")], "t [s]", "φ [rad]"),
            panel([line(t, v, "v_φ")], "t [s]", "v_φ [V]", kind="line"),
        ], ncols=1, virtual=True)
    else:
        ctx.finding("rig.K_phi_estimate_measured", K_phi=est["K_phi"], std=est["K_phi_std"],
                    nominal=float(model.parameter_values["K_phi"]))
        ctx.figure("steps", "fig.rig.steps", [panel([line(t, phi, "φ measured")], "t [s]", "φ [rad]"),
                                             panel([line(t, v, "v_φ")], "t [s]", "v_φ [V]")], virtual=False)
    discuss_failures(ctx)


# ---------------------------------------------------------------------------------------------------------
# Items 2-7: the estimator and the LQG on the rig
# ---------------------------------------------------------------------------------------------------------
#: Criteria of the closed-loop rig items (a spec's [criteria] table overrides them).
RIG_CRITERIA: dict[str, dict[str, Any]] = {
    "regulates": {"op": "<=", "threshold": 0.02, "unit": "rad",
                  "description": "steady-state error: max over phi and theta of |mean(y - r)| of the measured "
                                 "angle over the last 20 % of the run"},
    "fast": {"op": "<=", "threshold": 10.0, "unit": "s",
             "description": "settling time: from the start (or the reference step) until |1 s moving average of "
                            "y - r| stays within max(settle_band_rad, 3 sigma of that average over the last "
                            "20 %), the later of phi and theta"},
    "unsaturated": {"op": "<=", "threshold": 0.05, "unit": "1",
                    "description": "fraction of the samples with a voltage at its limit"},
    "completes": {"op": ">=", "threshold": 1.0, "unit": "1",
                  "description": "fraction of the planned run completed inside the physical range (stable)"},
    "unbiased": {"op": "<=", "threshold": 1.0, "unit": "1",
                 "description": "estimator bias: max over phi and theta of |mean innovation| / sqrt(V) over the "
                                "last 20 % of the run (k = 1)"},
}
RIG_CL_DEFAULTS = CL_DEFAULTS | KF_DEFAULTS | RIG_DEFAULTS | {
    "t_final_s": 25.0, "transient_s": 5.0, "csv_path": "", "settle_band_rad": 0.05, "settle_smooth_s": 1.0,
    "ss_window_fraction": 0.2, "integral": True, "Qi_diag": [1000.0, 10000.0], "aw_time_s": 0.2, "ref_weight": 0.0,
    "vw_ratio_factor": 1.0, "q_scale": 1.0, "use_K_phi_estimate": False}
#: Results carried between the rig items (``uses`` in the specs).
USES_VW = "guide-3.3.3-rig-observers:chosen.vw_ratio_factor"
USES_Q = "guide-3.3.4-rig-lqg:chosen.q_scale"
USES_KPHI = "guide-3.3.1-rig-step:estimate.K_phi"
#: Numbers of the earlier items the discussion of 3.3.7 reads (its spec lists them in ``uses``).
EFFECTS_USES = {
    "innov_chosen_rad": "guide-3.3.3-rig-observers:chosen.innov_rms_rad",
    "innov_nominal_rad": "guide-3.3.3-rig-observers:ratio1.innov_rms_rad",
    "plain_ss_rad": "guide-3.3.4-rig-lqg:plain.ss_error_max_rad",
    "integral_ss_rad": "guide-3.3.4-rig-lqg:integral.ss_error_max_rad",
    "qr_lo_peak_du_V": "guide-3.3.5-rig-qr:ratio0.5.peak_du_V",
    "qr_hi_peak_du_V": "guide-3.3.5-rig-qr:ratio2.peak_du_V",
    "qr_lo_wander_rad": "guide-3.3.5-rig-qr:ratio0.5.wander_phi_rad",
    "qr_hi_wander_rad": "guide-3.3.5-rig-qr:ratio2.wander_phi_rad",
    "ref_worst_ss_rad": "guide-3.3.6-rig-reference:steps.worst_ss_error_rad",
    "ref_overshoot_rig_pct": "guide-3.3.6-rig-reference:steps.max_overshoot_rig_pct",
    "ref_overshoot_sim_pct": "guide-3.3.6-rig-reference:steps.max_overshoot_sim_pct",
}
#: The example logs shipped with labsuite (made by ``labsuite rig-log``, see :func:`make_example_logs`).
EXAMPLE_LOG_DIR = Path(__file__).resolve().parents[1] / "data"


def carried(ctx: Context, ref: str, param: str) -> float:
    """A choice of an earlier item (``spec.uses``), or ``params[param]`` when the spec does not use it.

    Recorded as ``carried.<param>`` and ``carried.<param>_from_upstream``.
    """
    up = ctx.uses(ref)
    val = float(ctx.upstream(ref)) if up else float(ctx.params[param])
    ctx.number(f"carried.{param}", val)
    ctx.number(f"carried.{param}_from_upstream", up)
    ctx.meta.setdefault("carried", {})[param] = ref if up else f"params.{param}"
    return val


def _designs(ctx: Context, *, q: float = 1.0, r: float = 1.0, w: float = 1.0, v: float = 1.0):
    """Model, linearization, weights, plain LQR gain and Kalman gain (the simulation-stage LQG)."""
    d = rig_design(ctx, q=q, r=r, w=w, v=v)
    return d["model"], d["lm"], d["Q"], d["R"], d["K"], d["L"]


def rig_design(ctx: Context, *, q: float = 1.0, r: float = 1.0, w: float = 1.0, v: float = 1.0) -> dict[str, Any]:
    """The LQG of the simulation stage with Q, R, W, V scaled, and its integral-action variant (LQI):
    ``K``, ``L`` and ``Kx``, ``Ki`` (from :func:`labsuite.control.design.lqi` on the same linearization)."""
    from labsuite.control.design import kalman, lqi, lqr

    P = ctx.params
    model = ctx.plant()
    if P.get("use_K_phi_estimate"):
        # the guide's intent: the K_phi identified in 3.3.1 updates the model the designs are computed on
        if not ctx.uses(USES_KPHI):
            raise InputError(f"params.use_K_phi_estimate = true needs the spec to list uses = [\"{USES_KPHI}\"]")
        k_est = float(ctx.upstream(USES_KPHI))
        ctx.number("design.K_phi", k_est)
        model = ctx.plant(parameters=dict(ctx.spec.parameters) | {"K_phi": k_est})
    lm, Q, R = design_point(P, model)
    V = diag_matrix("V_diag", P["V_diag"], len(lm.output_names))
    W = diag_matrix("W_diag", P["W_diag"], len(lm.disturbance_names))
    Qi = diag_matrix("Qi_diag", P["Qi_diag"], len(lm.output_names))
    K = lqr(lm.A, lm.B, q * Q, r * R).K
    L = kalman(lm.A, lm.C, lm.G, w * W, v * V).L
    li = lqi(lm.A, lm.B, lm.C, q * Q, r * R, q * Qi, state_names=lm.state_names)
    return {"model": model, "lm": lm, "Q": Q, "R": R, "V": V, "W": W, "K": K, "L": L, "Kx": li.Kx, "Ki": li.Ki,
            "lqi": li, "scales": {"q": q, "r": r, "w": w, "v": v}}


def rig_run(ctx: Context, lm, model, *, K, L=None, controller: str = "lqg", ref_steps=(), seed: int | None = None,
            **kw) -> TwinRun:
    """A closed-loop run on the virtual rig."""
    P = ctx.params
    kw.setdefault("aw_time_s", float(P["aw_time_s"]) if "aw_time_s" in P else 1.0)
    kw.setdefault("ref_weight", float(P["ref_weight"]) if "ref_weight" in P else 1.0)
    return TwinRun(t_final_s=float(P["t_final_s"]), dt_s=float(P["dt_s"]), x_init=tuple(initial_state(lm, P)),
                   controller=controller, K=np.asarray(K), x_op=tuple(lm.x0), u_op=tuple(u_op_of(lm)),
                   observer=observer_of(lm, L) if L is not None else None, xhat_init=tuple(lm.x0),
                   ctrl_dt_s=float(P["ctrl_dt_s"]),
                   W=diag_matrix("rig_W_diag", P["rig_W_diag"], len(lm.disturbance_names)),
                   V=diag_matrix("rig_V_diag", P["rig_V_diag"], len(lm.output_names)),
                   quant_rad=float(P["rig_quant_rad"]) or None, saturate=bool(P["rig_saturate"]),
                   ref_steps=tuple(ref_steps), variant=None, parameters=rig_parameters(ctx, model),
                   seed=ctx.spec.seed if seed is None else seed, **kw)


def design_run(ctx: Context, d: dict[str, Any], *, integral: bool, ref_steps=(), **kw) -> TwinRun:
    """The rig run of design ``d`` (plain LQG, or LQG with integral action on the measured angles)."""
    if integral:
        return rig_run(ctx, d["lm"], d["model"], K=d["Kx"], L=d["L"], Ki=d["Ki"], ref_steps=ref_steps, **kw)
    return rig_run(ctx, d["lm"], d["model"], K=d["K"], L=d["L"], ref_steps=ref_steps, **kw)


def as_simulation(run: TwinRun) -> TwinRun:
    """The same run on the nominal model without noise, quantization or mismatch (the 'simulation')."""
    return replace(run, parameters={}, quant_rad=None, V=None, W=None)


def _ref_arrays(t_s, lm, steps) -> dict[str, np.ndarray]:
    return {o: np.array([_ref_at(steps, o, t, lm.x0[lm.state_index(o)]) for t in t_s]) for o in lm.output_names}


def _ref_at(steps, name: str, t: float, initial: float) -> float:
    val = initial
    for t0, vals in sorted(steps, key=lambda s: s[0]):
        if t >= t0 - 1e-12 and name in vals:
            val = vals[name]
    return val


def _limits(model, lm) -> list[tuple[float, float]]:
    lim = model.input_limits
    return [tuple(lim.get(c, (-np.inf, np.inf))) for c in lm.control_names]


def evaluate_loop(ctx: Context, tag: str, *, t_s, y, u, ref, model, lm, Q=None, R=None, x=None, xhat=None,
                  V=None, t_start_s=None, verdicts: bool = True, fast: bool = True) -> dict[str, float]:
    """Metrics of one closed-loop run on the measured angles (``y``, ``u``, ``ref``: arrays by name), recorded
    as ``<tag>.<metric>`` with the verdicts ``<tag>.regulates``, ``.fast``, ``.unsaturated``, ``.completes``.
    The true states ``x`` (virtual rig only) add J and the estimation errors; ``xhat`` with ``V`` adds the
    innovation statistics and the ``<tag>.unbiased`` verdict."""
    P = ctx.params
    t_s = np.asarray(t_s, float)
    m = loop_metrics(t_s, y, ref, u, limits=_limits(model, lm), window_fraction=float(P["ss_window_fraction"]),
                     band=float(P["settle_band_rad"]), smooth_s=float(P["settle_smooth_s"]),
                     t_planned_s=float(P["t_final_s"]) if x is not None else None, t_start_s=t_start_s)
    k = t_s >= t_s[-1] - float(P["ss_window_fraction"]) * float(t_s[-1] - t_s[0]) - 1e-12
    if x is not None and Q is not None:
        m["J"] = cost_J(t_s, x, u, lm.x0, u_op_of(lm), Q, R)
    m["peak_du_V"] = float(np.max(np.abs(np.asarray(u, float) - u_op_of(lm)[None, :])))
    m["mean_v_phi_V"] = float(np.mean(u[k, lm.control_names.index("v_phi")]))
    m["mean_v_theta_V"] = float(np.mean(u[k, lm.control_names.index("v_theta")]))
    if xhat is not None:
        ratios = []
        for j, o in enumerate(lm.output_names):
            inn = np.asarray(y[o], float) - xhat[:, lm.state_index(o)]
            m[f"innov_mean_{o}_rad"] = float(np.mean(inn[k]))
            m[f"innov_rms_{o}_rad"] = rms(inn[k])
            if V is not None:
                ratios.append(abs(m[f"innov_mean_{o}_rad"]) / float(np.sqrt(V[j, j])))
        if x is not None:
            kk = t_s >= float(P["transient_s"])
            for s in ("phi", "dphi", "theta", "dtheta"):
                i = lm.state_index(s)
                m[f"est_rms_{s}"] = rms(x[kk, i] - xhat[kk, i])
        if ratios:
            m["innov_bias_ratio"] = float(max(ratios))
    for key, val in m.items():
        ctx.number(f"{tag}.{key}", val)
    if verdicts:
        ctx.verdict(f"{tag}.regulates", "regulates", m["ss_error_max_rad"])
        if fast:
            ctx.verdict(f"{tag}.fast", "fast", m["settling_time_s"])
        ctx.verdict(f"{tag}.unsaturated", "unsaturated", m["sat_fraction"])
        ctx.verdict(f"{tag}.completes", "completes", m["completed_fraction"])
    if "innov_bias_ratio" in m:
        ctx.verdict(f"{tag}.unbiased", "unbiased", m["innov_bias_ratio"])
    return m


def evaluate_traj(ctx: Context, tag: str, tr: Traj, d: dict[str, Any], *, steps=(), truth: bool = True,
                  t_start_s=None, verdicts: bool = True, V=None, fast: bool = True) -> dict[str, float]:
    """:func:`evaluate_loop` on a run (measured angles ``tr.y``; true states when ``truth``)."""
    lm = d["lm"]
    y = {o: tr.y[:, j] for j, o in enumerate(lm.output_names)}
    return evaluate_loop(ctx, tag, t_s=tr.t_s, y=y, u=tr.u, ref=_ref_arrays(tr.t_s, lm, steps), model=d["model"],
                         lm=lm, Q=d["Q"], R=d["R"], x=tr.x if truth else None, xhat=tr.xhat,
                         V=d["V"] if V is None else V, t_start_s=t_start_s, verdicts=verdicts, fast=fast)


def rig_equilibrium(ctx: Context, lm, *, only: Mapping[str, float] | None = None) -> np.ndarray:
    """Voltages ``(v_theta, v_phi)`` that hold the VIRTUAL rig at the design point (its true parameters, or
    only the mismatches in ``only``, with the reaction torque when ``c_react`` is in it)."""
    P = ctx.params
    var = rig_variant(ctx.spec)
    model = ctx.plant(variant=var)
    truth = rig_parameters(ctx, ctx.plant())
    pars = dict(truth) if only is None else {k: truth[k] for k in only}
    if only is not None and "c_react" not in only:
        pars["c_react"] = 0.0
    p = model.p_vector(pars)
    op = model.operating_point(p, **twin_op_kwargs(P))
    ci = list(model.control_indices)
    return np.asarray(op.u0, float)[ci]


def lqg_offset(lm, K, L, d) -> np.ndarray:
    """Steady state of the linear plain LQG loop with a constant input disturbance ``d`` (V) on the plant:
    ``0 = A dx - B K xh + B d``, ``0 = L C dx + (A - B K - L C) xh`` (the observer does not see ``d``).
    Returns the plant's deviation ``dx``."""
    n = lm.n_states
    A, B, C = lm.A, lm.B, lm.C
    M = np.block([[A, -B @ K], [L @ C, A - B @ K - L @ C]])
    sol = np.linalg.solve(M, np.r_[-B @ d, np.zeros(n)])
    return sol[:n]


def bias_diagnosis(ctx: Context, d: dict[str, Any], *, u_eq: np.ndarray, ss_plain: Mapping[str, float],
                   virtual: bool) -> dict[str, float]:
    """Why the plain LQG settles off the set-point: the rig needs the voltages ``u_eq`` (measured under
    integral action, which removes the error) instead of the model's ``u0``; a proportional loop can only
    supply ``u_eq - u0`` through a steady error, and its Kalman filter, which does not know the
    disturbance, settles off too: :func:`lqg_offset` with ``d = u0 - u_eq`` (the rig behaves as the model
    with the input ``u - (u_eq - u0)``).
    On the virtual rig the offset of the equilibrium voltage is split by cause (K_phi, K_theta, reaction)."""
    lm = d["lm"]
    u0 = u_op_of(lm)
    dist = u_eq - u0
    dx = lqg_offset(lm, d["K"], d["L"], -dist)
    out = {"du_eq_v_phi_V": float(u_eq[lm.control_names.index("v_phi")] - u0[lm.control_names.index("v_phi")]),
           "du_eq_v_theta_V": float(u_eq[lm.control_names.index("v_theta")]
                                    - u0[lm.control_names.index("v_theta")]),
           "pred_ss_error_phi_rad": float(dx[lm.state_index("phi")]),
           "pred_ss_error_theta_rad": float(dx[lm.state_index("theta")]),
           "meas_ss_error_phi_rad": float(ss_plain["phi"]), "meas_ss_error_theta_rad": float(ss_plain["theta"])}
    if virtual:
        full = rig_equilibrium(ctx, lm)
        out["rig_du_eq_v_phi_V"] = float(full[lm.control_names.index("v_phi")] - u0[lm.control_names.index("v_phi")])
        out["rig_du_eq_v_theta_V"] = float(full[lm.control_names.index("v_theta")]
                                          - u0[lm.control_names.index("v_theta")])
        mism = dict(ctx.params["rig_mismatch"])
        for cause, only in (("K_phi", {"K_phi": 1.0}), ("K_theta", {"K_theta": 1.0}), ("reaction", {"c_react": 1.0})):
            if cause in ("K_phi", "K_theta") and cause not in mism:
                continue
            ue = rig_equilibrium(ctx, lm, only=only)
            out[f"cause_{cause}_dv_phi_V"] = float(ue[lm.control_names.index("v_phi")]
                                                   - u0[lm.control_names.index("v_phi")])
            out[f"cause_{cause}_dv_theta_V"] = float(ue[lm.control_names.index("v_theta")]
                                                     - u0[lm.control_names.index("v_theta")])
    out["linear_agrees"] = bool(all(np.sign(out[f"pred_ss_error_{o}_rad"]) == np.sign(out[f"meas_ss_error_{o}_rad"])
                                    and 0.5 <= abs(out[f"pred_ss_error_{o}_rad"])
                                    / max(abs(out[f"meas_ss_error_{o}_rad"]), 1e-12) <= 2.0
                                    for o in ("phi", "theta")))
    for k, v in out.items():
        ctx.number(f"diagnosis.{k}", v)
    return out


# -- measured logs ------------------------------------------------------------------------------------------
def measured_loop(ctx: Context, d: dict[str, Any], *, integral: bool, tag: str = "measured",
                  label: str = "") -> dict[str, float]:
    """Judge a measured closed-loop log (``params.csv_path``) by the same criteria, and compare it with the
    simulation of the same design, reference and initial angles on the nominal model (differences: the
    rig's mismatch, noise and quantization, which the simulation lacks)."""
    lm, model = d["lm"], d["model"]
    data = load_rig_log(ctx.params["csv_path"])
    t = data["t_s"] - data["t_s"][0]
    y = {o: data[f"{o}_rad"] for o in lm.output_names}
    u = np.column_stack([data[f"{c}_V"] for c in lm.control_names])
    ref = {o: data.get(f"{o}_ref_rad", np.full(t.size, lm.x0[lm.state_index(o)])) for o in lm.output_names}
    steps = ref_steps_of(t, ref)
    xhat = observer_offline(lm, d["L"], t, u, np.column_stack([y[o] for o in lm.output_names]))
    multi = len(steps) > 1  # reference changes: settling is judged per step
    m = evaluate_loop(ctx, tag, t_s=t, y=y, u=u, ref=ref, model=model, lm=lm, xhat=xhat, V=d["V"], fast=not multi)
    ctx.number(f"{tag}.n_samples", int(t.size))
    ctx.number(f"{tag}.dt_s", float(t[1] - t[0]))
    x_init = lm.x0.copy()
    for o in lm.output_names:
        x_init[lm.state_index(o)] = float(y[o][0])
    P = ctx.params
    sim_run = replace(as_simulation(design_run(ctx, d, integral=integral, ref_steps=steps)), t_final_s=float(t[-1]),
                      x_init=tuple(x_init))
    sim, = run_on_model(ctx, [sim_run])
    ms = evaluate_traj(ctx, f"{tag}_sim", sim, d, steps=steps, truth=False, verdicts=False)
    if multi:
        rows = []
        ref_sim = _ref_arrays(sim.t_s, lm, steps)
        times = [s_[0] for s_ in steps] + [float(t[-1]) + 1e-9]
        for i in range(1, len(steps)):
            t0, vals = steps[i]
            for o in lm.output_names:
                before = steps[i - 1][1][o]
                if abs(vals[o] - before) < 1e-9:
                    continue
                kw = {"t0": t0, "t1": times[i + 1], "r_before": before, "band": float(P["settle_band_rad"]),
                      "smooth_s": float(P["settle_smooth_s"]), "window_fraction": float(P["ss_window_fraction"])}
                a = step_metrics(t, y[o], ref[o], **kw)
                b = step_metrics(sim.t_s, sim.state(o), ref_sim[o], **kw)
                stag = f"{tag}.step{i}_{o}"
                for k2, v2 in a.items():
                    ctx.number(f"{stag}.{k2}", v2)
                for k2, v2 in b.items():
                    ctx.number(f"{stag}.sim.{k2}", v2)
                ctx.verdict(f"{stag}.regulates", "regulates", abs(a["ss_error_rad"]))
                ctx.verdict(f"{stag}.fast", "fast", a["settling_time_s"])
                rows.append((f"{t0:g} s: {o} {before:g} → {vals[o]:g}", a["overshoot_pct"], b["overshoot_pct"],
                             a["settling_time_s"], b["settling_time_s"], a["ss_error_rad"], b["ss_error_rad"],
                             bool(ctx.numbers[f"{stag}.regulates"]), bool(ctx.numbers[f"{stag}.fast"])))
        ctx.table(f"{tag}_steps", "tab.rig.reference_steps", ("step", "overshoot measured", "overshoot sim",
                                                              "t_s measured", "t_s sim", "ss error measured",
                                                              "ss error sim", "regulates", "fast"), rows,
                  units=("", "%", "%", "s", "s", "rad", "rad", "", ""), virtual=False)
    ysim = {o: np.interp(t, sim.t_s, sim.state(o)) for o in lm.output_names}
    diff = {o: rms(y[o] - ysim[o]) for o in lm.output_names}
    for o, v in diff.items():
        ctx.number(f"{tag}_vs_sim.{o}_rms_diff_rad", v)
    dv_phi = m["mean_v_phi_V"] - ms["mean_v_phi_V"]
    dv_theta = m["mean_v_theta_V"] - ms["mean_v_theta_V"]
    ctx.number(f"{tag}_vs_sim.dv_phi_V", dv_phi)
    ctx.number(f"{tag}_vs_sim.dv_theta_V", dv_theta)
    ctx.number(f"{tag}.n_steps", len(steps) - 1)
    named = [f"{tag}.regulates"] + ([f"{tag}.fast"] if f"{tag}.fast" in ctx.numbers else [])
    ctx.finding("rig.measured_vs_sim", verdicts=named, label=label, n_samples=int(t.size),
                ss_phi_rad=m["ss_error_phi_rad"],
                ss_theta_rad=m["ss_error_theta_rad"], regulates=ctx.numbers[f"{tag}.regulates"],
                settle_s=m["settling_time_s"], fast=ctx.numbers.get(f"{tag}.fast"), n_steps=len(steps) - 1,
                sim_ss_phi_rad=ms["ss_error_phi_rad"], sim_ss_theta_rad=ms["ss_error_theta_rad"],
                phi_rms_diff_rad=diff["phi"], theta_rms_diff_rad=diff["theta"],
                dv_phi_V=dv_phi, dv_theta_V=dv_theta)
    ctx.figure(f"{tag}_log", "fig.rig.measured", [
        panel([line(t, ref["phi"], "φ_ref", "step"), line(t, y["phi"], "φ measured"),
               line(sim.t_s, sim.state("phi"), "φ simulation", "--")], "t [s]", "φ [rad]"),
        panel([line(t, ref["theta"], "θ_ref", "step"), line(t, y["theta"], "θ measured"),
               line(sim.t_s, sim.state("theta"), "θ simulation", "--")], "t [s]", "θ [rad]"),
        panel([line(t, u[:, lm.control_names.index("v_phi")], "v_φ measured"),
               line(sim.t_s, sim.control("v_phi"), "v_φ simulation", "--"),
               line(t, u[:, lm.control_names.index("v_theta")], "v_θ measured"),
               line(sim.t_s, sim.control("v_theta"), "v_θ simulation", "--")], "t [s]", "v [V]"),
    ], ncols=3, virtual=False, label=label)
    return m


def observer_offline_matrices(A, B, C, D, L, *, x0, u0, y0, t_s, u, y) -> np.ndarray:
    """A continuous observer ``(A, B, C, D, L)`` on deviations, run on logged data (exact ZOH, predictor
    form, started at ``x0``): absolute estimates, shape (N, len(x0))."""
    from labsuite.control.design import discretize_observer

    t_s = np.asarray(t_s, float)
    obs = discretize_observer(A, B, C, D, L, float(t_s[1] - t_s[0]))
    du = np.asarray(u, float) - np.asarray(u0, float)[None, :]
    dy = np.asarray(y, float) - np.asarray(y0, float)[None, :]
    e = np.zeros(len(x0))
    out = np.empty((t_s.size, len(x0)))
    for k in range(t_s.size):
        out[k] = e
        e = obs.Ad @ e + obs.Bu @ du[k] + obs.By @ dy[k]
    return np.asarray(x0, float)[None, :] + out


def observer_offline(lm, L, t_s, u, y) -> np.ndarray:
    """The continuous observer of the runtime block, run on logged data: absolute estimates, shape (N, n).

    Exact zero-order-hold discretization (``discretize_observer``) at the log's step, predictor form
    (``xhat[k]`` uses the data before ``t_k``), started at the operating point: the same recursion as
    ``KalmanFilter(mode="continuous")`` in ``labsuite.control.blocks``.
    """
    y0 = lm.x0[[lm.state_index(o) for o in lm.output_names]]
    return observer_offline_matrices(lm.A, lm.B, lm.C, lm.D, L, x0=lm.x0, u0=u_op_of(lm), y0=y0, t_s=t_s, u=u,
                                     y=y)


#: Columns of a measured closed-loop log (guide §3.3 item 2 on a real rig): time, applied voltages, angles.
LOG_COLUMNS = ("t_s", "v_theta_V", "v_phi_V", "phi_rad", "theta_rad")


def load_log_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a measured log with (at least) the columns :data:`LOG_COLUMNS`, uniformly sampled
    (see :func:`labsuite.experiments.library._rig_log.load_rig_log`).

    Raises
    ------
    InputError
        Missing file or columns, non-numeric values, fewer than 10 samples or a non-uniform time axis.
    """
    return load_rig_log(path, need=LOG_COLUMNS)


def write_log_csv(path: str | Path, t_s, v_theta_V, v_phi_V, phi_rad, theta_rad, phi_ref_rad=None,
                  theta_ref_rad=None) -> Path:
    """Write a closed-loop log in the format :func:`load_log_csv` reads (17 significant digits)."""
    cols = {"t_s": t_s, "phi_rad": phi_rad, "theta_rad": theta_rad, "v_phi_V": v_phi_V, "v_theta_V": v_theta_V}
    if phi_ref_rad is not None:
        cols |= {"phi_ref_rad": phi_ref_rad, "theta_ref_rad": theta_ref_rad}
    return write_rig_log(path, cols, digits=17)


def disturbance_observer(ctx: Context, d: dict[str, Any]) -> dict[str, Any]:
    """The Kalman filter augmented with constant input-disturbance states (V), as the rig run's observer
    mapping (with the controller's feed-forward ``u = u0 - K dxhat - dhat``)."""
    from labsuite.control.design import kalman_disturbance

    lm = d["lm"]
    Wd = diag_matrix("Wd_diag", ctx.params["Wd_diag"], len(lm.control_names))
    kd = kalman_disturbance(lm.A, lm.B, lm.C, lm.G, d["scales"]["w"] * d["W"], d["scales"]["v"] * d["V"], Wd)
    m = len(lm.control_names)
    D = np.zeros((len(lm.output_names), m))
    names = tuple(f"d_{c}" for c in lm.control_names)
    return {"A": kd.A, "B": kd.B, "C": kd.C, "D": D, "L": kd.L, "extra_states": names,
            "extra_units": tuple("V" for _ in names), "K_extra": np.eye(m)}


@kind("twin.rig_kalman", plant="twin-rotor", uses_fmu=True, cost=2.0, criteria=RIG_CRITERIA,
      defaults=RIG_CL_DEFAULTS | {"Wd_diag": [1.0, 1.0]})
def rig_kalman(ctx: Context) -> None:
    """Guide §3.3 item 2: the continuous-time Kalman filter designed in 3.2 on the (virtual) rig or offline on
    a measured log (``params.csv_path``); its bias (innovation mean against sqrt(V)) and the bias-free variant
    with input-disturbance states."""
    d = rig_design(ctx)
    lm = d["lm"]
    dob = disturbance_observer(ctx, d)
    y0 = lm.x0[[lm.state_index(o) for o in lm.output_names]]
    if ctx.params["csv_path"]:
        label_virtual(ctx, False)
        data = load_rig_log(ctx.params["csv_path"], need=LOG_COLUMNS)
        t = data["t_s"]
        u = np.column_stack([data[f"{c}_V"] for c in lm.control_names])
        yarr = np.column_stack([data[f"{o}_rad"] for o in lm.output_names])
        y = {o: yarr[:, j] for j, o in enumerate(lm.output_names)}
        ref = {o: data.get(f"{o}_ref_rad", np.full(t.size, lm.x0[lm.state_index(o)])) for o in lm.output_names}
        xhat = observer_offline(lm, d["L"], t, u, yarr)
        xa = observer_offline_matrices(dob["A"], dob["B"], dob["C"], dob["D"], dob["L"],
                                       x0=np.r_[lm.x0, np.zeros(len(lm.control_names))], u0=u_op_of(lm), y0=y0,
                                       t_s=t, u=u, y=yarr)
        m_plain = evaluate_loop(ctx, "measured", t_s=t, y=y, u=u, ref=ref, model=d["model"], lm=lm, xhat=xhat,
                                V=d["V"], verdicts=False)
        m_dist = evaluate_loop(ctx, "measured_dist", t_s=t, y=y, u=u, ref=ref, model=d["model"], lm=lm,
                               xhat=xa[:, :lm.n_states], V=d["V"], verdicts=False)
        dhat = xa[-1, lm.n_states:]
        ctx.number("measured.n_samples", int(t.size))
        ctx.number("measured.dt_s", float(t[1] - t[0]))
        ctx.finding("rig.kalman_on_measured", innov_rms_phi_rad=m_plain["innov_rms_phi_rad"],
                    innov_rms_theta_rad=m_plain["innov_rms_theta_rad"], n_samples=int(t.size))
        tt, ys, xh, xad = t, yarr, xhat, xa
        virtual = False
        tags = ("measured", "measured_dist")
    else:
        label_virtual(ctx)
        base = design_run(ctx, d, integral=False)
        with_d = replace(base, observer=dob)
        rig, rig_d = run_on_rig(ctx, [base, with_d])
        sim, = run_on_model(ctx, [as_simulation(base)])
        m_plain = evaluate_traj(ctx, "rig", rig, d, verdicts=False)
        m_dist = evaluate_traj(ctx, "rig_dist", rig_d, d)
        m_sim = evaluate_traj(ctx, "sim", sim, d, verdicts=False)
        ctx.finding("rig.kalman_on_rig", est_rms_rig=m_plain["est_rms_phi"], est_rms_sim=m_sim["est_rms_phi"],
                    innov_rms_rig=m_plain["innov_rms_phi_rad"])
        dhat = np.array([rig_d.extra[f"d_{c}_hat"][-1] for c in lm.control_names])
        tt, ys, xh = rig.t_s, rig.y, rig.xhat
        xad = np.column_stack([rig_d.xhat] + [rig_d.extra[f"d_{c}_hat"] for c in lm.control_names])
        virtual = True
        tags = ("rig", "rig_dist")
    for j, c in enumerate(lm.control_names):
        ctx.number(f"dist.d_{c}_final_V", float(dhat[j]))
    sqrtV = {o: float(np.sqrt(d["V"][j, j])) for j, o in enumerate(lm.output_names)}
    rows = []
    for name, m, tag in (("Kalman (3.2)", m_plain, tags[0]), ("Kalman + input disturbance", m_dist, tags[1])):
        rows.append((name, m["innov_mean_phi_rad"], m["innov_mean_theta_rad"], m["innov_rms_phi_rad"],
                     m["innov_rms_theta_rad"], m["innov_bias_ratio"], bool(ctx.numbers[f"{tag}.unbiased"])))
    ctx.table("bias", "tab.rig.kalman_bias", ("filter", "mean innov φ", "mean innov θ", "rms innov φ",
                                              "rms innov θ", "max |mean|/√V", "unbiased"), rows,
              units=("", "rad", "rad", "rad", "rad", "1", ""), virtual=virtual)
    for o, v in sqrtV.items():
        ctx.number(f"design.sqrtV_{o}_rad", v)
    ctx.finding("rig.kalman_bias", unbiased=bool(ctx.numbers[f"{tags[0]}.unbiased"]), verdicts=[f"{tags[0]}.unbiased"],
                mean_phi_rad=m_plain["innov_mean_phi_rad"], mean_theta_rad=m_plain["innov_mean_theta_rad"],
                sqrtV_phi_rad=sqrtV["phi"], sqrtV_theta_rad=sqrtV["theta"], ratio=m_plain["innov_bias_ratio"],
                k=float(ctx.spec.criteria["unbiased"].threshold))
    ctx.finding("rig.kalman_bias_fix", unbiased=bool(ctx.numbers[f"{tags[1]}.unbiased"]),
                verdicts=[f"{tags[1]}.unbiased"],
                ratio=m_dist["innov_bias_ratio"], d_v_phi_V=float(dhat[lm.control_names.index("v_phi")]),
                d_v_theta_V=float(dhat[lm.control_names.index("v_theta")]),
                mean_phi_rad=m_dist["innov_mean_phi_rad"], mean_theta_rad=m_dist["innov_mean_theta_rad"])
    i_phi, i_dphi = lm.state_index("phi"), lm.state_index("dphi")
    panels = [panel([line(tt, ys[:, 0], "φ measured", "."), line(tt, xh[:, i_phi], "φ_hat (Kalman 3.2)")]
                    + ([line(tt, xad[:, i_phi], "φ_hat (with disturbance state)", "--")] if not virtual else [])
                    + ([line(tt, rig.state("phi"), "φ true (virtual rig)", ":")] if virtual else []),
                    "t [s]", "φ [rad]")]
    if virtual:
        panels.append(panel([line(rig_d.t_s, rig_d.y[:, 0], "φ measured", "."),
                             line(rig_d.t_s, rig_d.est("phi"), "φ_hat (with disturbance state)"),
                             line(rig_d.t_s, rig_d.state("phi"), "φ true (virtual rig)", ":")],
                            "t [s]", "φ [rad]", title="with input-disturbance states"))
    panels.append(panel([line(tt, xh[:, i_dphi], "dφ_hat (Kalman 3.2)")]
                        + ([line(tt, rig.state("dphi"), "dφ true", "--")] if virtual else []),
                        "t [s]", "dφ/dt [rad/s]"))
    ctx.figure("estimate", "fig.rig.kalman", panels, ncols=len(panels), virtual=virtual)
    discuss_failures(ctx)


@kind("twin.rig_observers", plant="twin-rotor", uses_fmu=True, cost=3.0, criteria=RIG_CRITERIA,
      defaults=RIG_CL_DEFAULTS | {"vw_ratio_factors": [0.5, 1.0, 2.0]})
def rig_observers(ctx: Context) -> None:
    """Guide §3.3 item 3: observers with the V/W ratio 50 % lower and 100 % higher; the one chosen by the
    stated criterion (lowest innovation RMS on the measured angles, among runs that complete) is carried
    into items 4-7."""
    P = ctx.params
    fs = [float(f) for f in P["vw_ratio_factors"]]
    ds = [rig_design(ctx, v=f) for f in fs]
    lm = ds[0]["lm"]
    ms: dict[float, dict[str, float]] = {}
    if P["csv_path"]:
        label_virtual(ctx, False)
        data = load_rig_log(P["csv_path"], need=LOG_COLUMNS)
        t = data["t_s"]
        u = np.column_stack([data[f"{c}_V"] for c in lm.control_names])
        yarr = np.column_stack([data[f"{o}_rad"] for o in lm.output_names])
        y = {o: yarr[:, j] for j, o in enumerate(lm.output_names)}
        ref = {o: data.get(f"{o}_ref_rad", np.full(t.size, lm.x0[lm.state_index(o)])) for o in lm.output_names}
        xhats = []
        for f, d in zip(fs, ds, strict=True):
            xhat = observer_offline(lm, d["L"], t, u, yarr)
            xhats.append(xhat)
            ms[f] = evaluate_loop(ctx, f"ratio{f:g}", t_s=t, y=y, u=u, ref=ref, model=d["model"], lm=lm,
                                  xhat=xhat, V=d["V"], verdicts=False)
            ms[f]["completed_fraction"] = 1.0
        t_plot = [t] * len(fs)
        dphi = [xh[:, lm.state_index("dphi")] for xh in xhats]
        truth = None
        virtual = False
    else:
        label_virtual(ctx)
        trajs = run_on_rig(ctx, [design_run(ctx, d, integral=False) for d in ds])
        for f, d, tr in zip(fs, ds, trajs, strict=True):
            ms[f] = evaluate_traj(ctx, f"ratio{f:g}", tr, d, V=ds[fs.index(1.0) if 1.0 in fs else 0]["V"])
        t_plot = [tr.t_s for tr in trajs]
        dphi = [tr.est("dphi") for tr in trajs]
        truth = trajs[0]
        virtual = True
    score = {f: float(np.sqrt(0.5 * (ms[f]["innov_rms_phi_rad"] ** 2 + ms[f]["innov_rms_theta_rad"] ** 2)))
             for f in fs}
    for f in fs:
        ctx.number(f"ratio{f:g}.innov_rms_rad", score[f])
    ok = [f for f in fs if ms[f]["completed_fraction"] >= 1.0]
    cand = ok or fs
    best = min(cand, key=lambda f: score[f])
    ctx.number("chosen.vw_ratio_factor", best)
    ctx.number("chosen.innov_rms_rad", score[best])
    rows = []
    for f in fs:
        rows.append((f, score[f], ms[f]["innov_mean_phi_rad"], ms[f]["innov_mean_theta_rad"],
                     ms[f].get("est_rms_dphi", float("nan")), ms[f]["ss_error_max_rad"], f == best))
    ctx.table("observers", "tab.rig.observers", ("V/W factor", "rms innovation", "mean innov φ", "mean innov θ",
                                                  "rms(dφ - dφ_hat)", "max |ss error|", "chosen"), rows,
              units=("1", "rad", "rad", "rad", "rad/s", "rad", ""), virtual=virtual)
    ctx.finding("rig.observer_choice", factor=best, innov_rms_rad=score[best],
                others={f"{f:g}": score[f] for f in fs if f != best}, all_complete=len(ok) == len(fs))
    lines_ = [line(tt, dp, f"V/W × {f:g}") for f, tt, dp in zip(fs, t_plot, dphi, strict=True)]
    if truth is not None:
        lines_.append(line(truth.t_s, truth.state("dphi"), "true (virtual rig)", "--"))
    ctx.figure("dphi", "fig.rig.observers", [panel(lines_, "t [s]", "dφ/dt [rad/s]")], virtual=virtual)
    discuss_failures(ctx)


def _loop_row(label, m, tag, ctx) -> tuple:
    return (label, m["ss_error_phi_rad"], m["ss_error_theta_rad"], m["wander_phi_rad"], m["wander_theta_rad"],
            m["settling_time_s"], m["sat_fraction"], bool(ctx.numbers[f"{tag}.regulates"]),
            bool(ctx.numbers[f"{tag}.fast"]))


LOOP_COLUMNS = ("design", "ss error φ", "ss error θ", "σ φ", "σ θ", "t_s", "saturated fraction", "regulates",
                "fast")
LOOP_UNITS = ("", "rad", "rad", "rad", "rad", "s", "1", "", "")


@kind("twin.rig_lqg", plant="twin-rotor", uses_fmu=True, cost=4.0, criteria=RIG_CRITERIA,
      defaults=RIG_CL_DEFAULTS | {"q_scales": [0.3, 1.0, 3.0, 10.0], "demo_phi_ref_rad": 0.0,
                                  "demo_theta_ref_rad": 0.0})
def rig_lqg(ctx: Context) -> None:
    """Guide §3.3 item 4: the LQG of 3.2 on the rig without and with integral action, the Q tuning by the
    stated criteria (regulates, fast, unsaturated, completes; among the designs that meet them all, the least
    aggressive one: smallest peak voltage deviation), and the section-5 demonstration at phi = 0, theta = 0
    with the chosen design."""
    P = ctx.params
    vw = carried(ctx, USES_VW, "vw_ratio_factor")
    d0 = rig_design(ctx, v=vw)
    lm = d0["lm"]
    virtual = not P["csv_path"]
    label_virtual(ctx, virtual)
    qs = [float(q) for q in P["q_scales"]]
    dq = {q: rig_design(ctx, q=q, v=vw) for q in qs}
    demo_steps = ((0.0, {"phi": float(P["demo_phi_ref_rad"]), "theta": float(P["demo_theta_ref_rad"])}),)
    runs = [design_run(ctx, d0, integral=False), design_run(ctx, d0, integral=True)]
    runs += [design_run(ctx, dq[q], integral=True) for q in qs]
    trajs = run_on_rig(ctx, runs)
    sims = run_on_model(ctx, [as_simulation(runs[0]), as_simulation(runs[1])])
    m_plain = evaluate_traj(ctx, "plain", trajs[0], d0)
    m_int = evaluate_traj(ctx, "integral", trajs[1], d0)
    s_plain = evaluate_traj(ctx, "sim_plain", sims[0], d0, verdicts=False)
    s_int = evaluate_traj(ctx, "sim_integral", sims[1], d0, verdicts=False)
    ctx.table("integral", "tab.rig.lqg_integral", LOOP_COLUMNS,
              [_loop_row("LQG (3.2)", m_plain, "plain", ctx), _loop_row("LQG + integral action", m_int, "integral",
                                                                          ctx)], units=LOOP_UNITS, virtual=True)
    u_eq = np.array([m_int[f"mean_{c}_V"] for c in lm.control_names])
    dg = bias_diagnosis(ctx, d0, u_eq=u_eq, ss_plain={"phi": m_plain["ss_error_phi_rad"],
                                                       "theta": m_plain["ss_error_theta_rad"]}, virtual=True)
    # the plain loop's settling fails with its regulation (it settles, if at all, off the set-point)
    ctx.finding("rig.lqg_plain_vs_integral", verdicts=["plain.regulates", "integral.regulates", "plain.fast"],
                plain_regulates=bool(ctx.numbers["plain.regulates"]), plain_fast=bool(ctx.numbers["plain.fast"]),
                integral_regulates=bool(ctx.numbers["integral.regulates"]),
                plain_ss_phi_rad=m_plain["ss_error_phi_rad"], plain_ss_theta_rad=m_plain["ss_error_theta_rad"],
                int_ss_phi_rad=m_int["ss_error_phi_rad"], int_ss_theta_rad=m_int["ss_error_theta_rad"],
                sim_plain_ss_phi_rad=s_plain["ss_error_phi_rad"], sim_int_ss_phi_rad=s_int["ss_error_phi_rad"],
                threshold_rad=float(ctx.spec.criteria["regulates"].threshold))
    ctx.finding("rig.lqg_bias_diagnosis", **{k: v for k, v in dg.items() if not k.startswith("cause_")},
                K_phi_dv_phi_V=dg.get("cause_K_phi_dv_phi_V", float("nan")),
                K_theta_dv_theta_V=dg.get("cause_K_theta_dv_theta_V", float("nan")),
                reaction_dv_theta_V=dg.get("cause_reaction_dv_theta_V", float("nan")))
    ms: dict[float, dict[str, float]] = {}
    rows = []
    for q, tr in zip(qs, trajs[2:], strict=True):
        ms[q] = evaluate_traj(ctx, f"q{q:g}", tr, dq[q])
        rows.append((q, round(ms[q]["J"], 6), *(_loop_row("", ms[q], f"q{q:g}", ctx)[1:])))
    ctx.table("tuning", "tab.rig.lqg_tuning", ("Q scale", "J (own Q,R)", *LOOP_COLUMNS[1:]), rows,
              units=("1", "", *LOOP_UNITS[1:]), virtual=True)

    def passes(q: float) -> bool:
        tag = f"q{q:g}"
        return all(bool(ctx.numbers[f"{tag}.{c}"]) for c in ("regulates", "fast", "unsaturated", "completes"))

    ok = [q for q in qs if passes(q)]
    for q in qs:
        ctx.number(f"q{q:g}.passes_all", q in ok)
    if ok:  # the least aggressive design that meets every criterion (smallest peak voltage deviation)
        best = min(ok, key=lambda q: (ms[q]["peak_du_V"], q))
    else:
        best = min(qs, key=lambda q: (ms[q]["ss_error_max_rad"], -ms[q]["completed_fraction"]))
    ctx.number("chosen.q_scale", best)
    ctx.number("chosen.integral", True)
    ctx.number("chosen.passes_all", bool(ok))
    ctx.number("chosen.ss_error_phi_rad", ms[best]["ss_error_phi_rad"])
    ctx.number("chosen.ss_error_theta_rad", ms[best]["ss_error_theta_rad"])
    ctx.number("chosen.settling_time_s", ms[best]["settling_time_s"])
    crit = ("regulates", "fast", "unsaturated", "completes")
    failing = [f"Q × {q:g} ({', '.join(c for c in crit if not ctx.numbers[f'q{q:g}.{c}'])})" for q in qs if q not in ok]
    # the same as data: scale label -> names of the criteria it fails (translated by the report's catalogs)
    failing_criteria = {f"Q × {q:g}": [c for c in crit if not ctx.numbers[f"q{q:g}.{c}"]] for q in qs if q not in ok}
    ctx.number("tuning.n_failing", len(failing))
    ctx.finding("rig.lqg_tuned", verdicts=[f"q{q:g}.{c}" for q in qs for c in crit], q_scale=best,
                passes_all=bool(ok), settling_time_s=ms[best]["settling_time_s"],
                ss_phi_rad=ms[best]["ss_error_phi_rad"], ss_theta_rad=ms[best]["ss_error_theta_rad"],
                sat_fraction=ms[best]["sat_fraction"], failing=failing, failing_criteria=failing_criteria,
                n_failing=len(failing), vw_ratio_factor=vw,
                peak_du_V=ms[best]["peak_du_V"])
    # section 5: the demonstration at phi = 0, theta = 0 with the chosen design
    demo_run = design_run(ctx, dq[best], integral=True, ref_steps=demo_steps)
    demo, = run_on_rig(ctx, [demo_run])
    m_demo = evaluate_traj(ctx, "demo", demo, dq[best], steps=demo_steps)
    ctx.finding("rig.demo", verdicts=["demo.regulates", "demo.fast"], regulates=bool(ctx.numbers["demo.regulates"]),
                phi_ref_rad=float(P["demo_phi_ref_rad"]),
                theta_ref_rad=float(P["demo_theta_ref_rad"]), ss_phi_rad=m_demo["ss_error_phi_rad"],
                ss_theta_rad=m_demo["ss_error_theta_rad"], wander_phi_rad=m_demo["wander_phi_rad"],
                wander_theta_rad=m_demo["wander_theta_rad"], settle_s=m_demo["settling_time_s"],
                fast=bool(ctx.numbers["demo.fast"]))
    if not virtual:
        label_partly_virtual(ctx)
        measured_loop(ctx, dq[best], integral=True, label="3.3.4")
    ctx.figure("integral", "fig.rig.lqg_integral", [
        panel([line(trajs[0].t_s, trajs[0].y[:, 0], "φ LQG (3.2)"), line(trajs[1].t_s, trajs[1].y[:, 0],
                                                                       "φ LQG + integral"),
               line(sims[0].t_s, sims[0].state("phi"), "φ LQG (3.2), simulation", "--")], "t [s]", "φ [rad]",
              hlines=((float(lm.x0[0]), "φ0"),)),
        panel([line(trajs[0].t_s, trajs[0].y[:, 1], "θ LQG (3.2)"), line(trajs[1].t_s, trajs[1].y[:, 1],
                                                                       "θ LQG + integral"),
               line(sims[0].t_s, sims[0].state("theta"), "θ LQG (3.2), simulation", "--")], "t [s]", "θ [rad]",
              hlines=((float(lm.x0[2]), "θ0"),)),
    ], ncols=2, virtual=True)
    ctx.figure("phi", "fig.rig.lqg", [
        panel([line(tr.t_s, tr.y[:, 0], f"Q × {q:g}") for q, tr in zip(qs, trajs[2:], strict=True)], "t [s]",
              "φ [rad]"),
        panel([line(tr.t_s, tr.y[:, 1], f"Q × {q:g}") for q, tr in zip(qs, trajs[2:], strict=True)], "t [s]",
              "θ [rad]")], ncols=2, virtual=True)
    ctx.figure("demo", "fig.rig.demo", [
        panel([line(demo.t_s, demo.y[:, 0], "φ measured"), line(demo.t_s, demo.y[:, 1], "θ measured")], "t [s]",
              "angle [rad]", hlines=((float(P["demo_phi_ref_rad"]), "φ_ref"), (float(P["demo_theta_ref_rad"]),
                                                                                "θ_ref"))),
        panel([line(demo.t_s, demo.control("v_phi"), "v_φ"), line(demo.t_s, demo.control("v_theta"), "v_θ")],
              "t [s]", "v [V]")], ncols=2, virtual=True)
    discuss_failures(ctx)


@kind("twin.rig_qr", plant="twin-rotor", uses_fmu=True, cost=2.0, criteria=RIG_CRITERIA,
      defaults=RIG_CL_DEFAULTS | {"qr_ratio_factors": [0.5, 1.0, 2.0]})
def rig_qr(ctx: Context) -> None:
    """Guide §3.3 item 5: the chosen rig LQG (observer of 3.3.3, Q scale of 3.3.4, integral action) with the
    Q/R ratio 50 % lower and 100 % higher."""
    P = ctx.params
    vw = carried(ctx, USES_VW, "vw_ratio_factor")
    q0 = carried(ctx, USES_Q, "q_scale")
    virtual = not P["csv_path"]
    label_virtual(ctx, virtual)
    fs = [float(f) for f in P["qr_ratio_factors"]]
    ds = {f: rig_design(ctx, q=q0 * f, v=vw) for f in fs}
    integral = bool(P["integral"])
    trajs = run_on_rig(ctx, [design_run(ctx, ds[f], integral=integral) for f in fs])
    ms = {f: evaluate_traj(ctx, f"ratio{f:g}", tr, ds[f]) for f, tr in zip(fs, trajs, strict=True)}
    peak = {f: ms[f]["peak_du_V"] for f in fs}
    ctx.table("qr", "tab.rig.qr", ("Q/R factor", *LOOP_COLUMNS[1:], "max|Δu|"),
              [(f, *(_loop_row("", ms[f], f"ratio{f:g}", ctx)[1:]), round(peak[f], 4)) for f in fs],
              units=("1", *LOOP_UNITS[1:], "V"), virtual=True)
    if 1.0 in ms:
        for f in fs:
            if f != 1.0:
                ctx.finding("rig.qr_effect", verdicts=[f"ratio{f:g}.regulates"], factor=f,
                            settle_s=ms[f]["settling_time_s"],
                            settle_base_s=ms[1.0]["settling_time_s"],
                            faster=bool(ms[f]["settling_time_s"] < ms[1.0]["settling_time_s"]),
                            wander_phi_rad=ms[f]["wander_phi_rad"], wander_base_phi_rad=ms[1.0]["wander_phi_rad"],
                            peak_du_V=peak[f], peak_base_V=peak[1.0],
                            regulates=bool(ctx.numbers[f"ratio{f:g}.regulates"]),
                            sat_fraction=ms[f]["sat_fraction"])
    if not virtual:
        label_partly_virtual(ctx)
        measured_loop(ctx, ds[1.0] if 1.0 in ds else ds[fs[0]], integral=integral, label="3.3.5")
    ctx.figure("phi", "fig.rig.qr", [
        panel([line(tr.t_s, tr.y[:, 0], f"Q/R × {f:g}") for f, tr in zip(fs, trajs, strict=True)], "t [s]",
              "φ [rad]"),
        panel([line(tr.t_s, tr.control("v_phi"), f"Q/R × {f:g}") for f, tr in zip(fs, trajs, strict=True)], "t [s]",
              "v_φ [V]")], ncols=2, virtual=True)
    discuss_failures(ctx)


def step_metrics(t_s, y, r, *, t0: float, t1: float, r_before: float, band: float, smooth_s: float,
                 window_fraction: float) -> dict[str, float]:
    """Overshoot (% of the step), settling time and steady-state error of one reference step on ``[t0, t1)``."""
    k = (t_s >= t0 - 1e-12) & (t_s < t1 - 1e-12)
    tt, yy, rr = t_s[k], y[k], r[k]
    step = float(rr[0] - r_before)
    e = yy - rr
    kk = tt >= tt[-1] - window_fraction * (tt[-1] - tt[0]) - 1e-12
    over = float("nan")
    if abs(step) > 1e-9:
        over = float(max(0.0, np.max((yy - rr[0]) * np.sign(step))) / abs(step) * 100.0)
    return {"step_rad": step, "overshoot_pct": over, "ss_error_rad": float(np.mean(e[kk])),
            "settling_time_s": settling_time_smooth_s(tt, e, band=band, smooth_s=smooth_s)}


@kind("twin.rig_reference", plant="twin-rotor", uses_fmu=True, cost=2.0, criteria=RIG_CRITERIA,
      defaults=RIG_CL_DEFAULTS | {"t_final_s": 53.0, "phi_init_offset_rad": 0.0,
                                  "ref_steps": [[5.0, 0.3, 0.0], [17.0, 0.3, 0.3], [29.0, 0.2, 0.3], [41.0, 0.2, 0.0]]})
def rig_reference(ctx: Context) -> None:
    """Guide §3.3 item 6: reference changes of the full system (plant, observer, chosen LQG with integral
    action) against simulation: overshoot, settling and steady-state error of each step, and why the rig
    differs (the voltage it needs beyond the model's)."""
    P = ctx.params
    vw = carried(ctx, USES_VW, "vw_ratio_factor")
    q0 = carried(ctx, USES_Q, "q_scale")
    virtual = not P["csv_path"]
    label_virtual(ctx, virtual)
    d = rig_design(ctx, q=q0, v=vw)
    lm = d["lm"]
    steps = []
    for row in P["ref_steps"]:
        if not (isinstance(row, list) and len(row) == 3):
            raise InputError(f"params.ref_steps: entry {row!r}: expected [t_s, phi_ref_rad, theta_ref_rad]")
        steps.append((float(row[0]), {"phi": float(row[1]), "theta": float(row[2])}))
    integral = bool(P["integral"])
    run = design_run(ctx, d, integral=integral, ref_steps=steps)
    plain_run = design_run(ctx, d, integral=False, ref_steps=steps)
    rig, rig_plain = run_on_rig(ctx, [run, plain_run])
    sim, = run_on_model(ctx, [as_simulation(run)])
    # whole runs: steady state after the last step, saturation, completion (settling is judged per step)
    m_rig = evaluate_traj(ctx, "rig", rig, d, steps=steps, fast=False)
    m_sim = evaluate_traj(ctx, "sim", sim, d, steps=steps, verdicts=False)
    m_plain = evaluate_traj(ctx, "rig_plain", rig_plain, d, steps=steps, fast=False)
    ref = _ref_arrays(rig.t_s, lm, steps)
    ref_sim = _ref_arrays(sim.t_s, lm, steps)
    times = [s[0] for s in sorted(steps, key=lambda s: s[0])] + [float(rig.t_s[-1]) + 1e-9]
    rows = []
    per = []
    for i, (t0, vals) in enumerate(sorted(steps, key=lambda s: s[0])):
        t1 = times[i + 1]
        if t0 >= min(float(rig.t_s[-1]), float(sim.t_s[-1])) - 1.0:
            continue  # the run stopped before this step (counted by the 'completes' verdict)
        for o in ("phi", "theta"):
            before = _ref_at(steps, o, t0 - 1e-6, lm.x0[lm.state_index(o)])
            if abs(vals[o] - before) < 1e-9:
                continue
            kw = {"t0": t0, "t1": t1, "r_before": before, "band": float(P["settle_band_rad"]),
                  "smooth_s": float(P["settle_smooth_s"]), "window_fraction": float(P["ss_window_fraction"])}
            a = step_metrics(rig.t_s, rig.y[:, lm.output_names.index(o)], ref[o], **kw)
            b = step_metrics(sim.t_s, sim.state(o), ref_sim[o], **kw)
            tag = f"step{i + 1}_{o}"
            for k2, v2 in a.items():
                ctx.number(f"{tag}.rig.{k2}", v2)
            for k2, v2 in b.items():
                ctx.number(f"{tag}.sim.{k2}", v2)
            ctx.verdict(f"{tag}.rig.regulates", "regulates", abs(a["ss_error_rad"]))
            ctx.verdict(f"{tag}.rig.fast", "fast", a["settling_time_s"])
            per.append((tag, a, b))
            rows.append((f"{t0:g} s: {o} {before:g} → {vals[o]:g}", a["overshoot_pct"], b["overshoot_pct"],
                         a["settling_time_s"], b["settling_time_s"], a["ss_error_rad"], b["ss_error_rad"],
                         bool(ctx.numbers[f"{tag}.rig.regulates"]), bool(ctx.numbers[f"{tag}.rig.fast"])))
    ctx.table("steps", "tab.rig.reference_steps", ("step", "overshoot rig", "overshoot sim", "t_s rig", "t_s sim",
                                                   "ss error rig", "ss error sim", "regulates", "fast"), rows,
              units=("", "%", "%", "s", "s", "rad", "rad", "", ""), virtual=True)
    for tag, tr in (("rig", rig), ("sim", sim)):
        ctx.number(f"{tag}.J", J_of(tr, lm, d["Q"], d["R"]))
    n = min(rig.t_s.size, sim.t_s.size)  # a run that left the physical range stopped early
    ctx.number("rig_vs_sim.phi_rms_diff_rad", rms(rig.state("phi")[:n] - sim.state("phi")[:n]))
    ctx.number("rig_vs_sim.theta_rms_diff_rad", rms(rig.state("theta")[:n] - sim.state("theta")[:n]))
    dv = {c: m_rig[f"mean_{c}_V"] - m_sim[f"mean_{c}_V"] for c in lm.control_names}
    all_reg = all(bool(ctx.numbers[f"{tag}.rig.regulates"]) for tag, _, _ in per)
    all_fast = all(bool(ctx.numbers[f"{tag}.rig.fast"]) for tag, _, _ in per)
    ctx.number("steps.worst_ss_error_rad", max((abs(a["ss_error_rad"]) for _, a, _ in per), default=float("nan")))
    ctx.number("steps.max_overshoot_rig_pct", max((a["overshoot_pct"] for _, a, _ in per), default=float("nan")))
    ctx.number("steps.max_overshoot_sim_pct", max((b["overshoot_pct"] for _, _, b in per), default=float("nan")))
    ctx.number("steps.all_regulate", all_reg)
    ctx.number("steps.n_steps", len(per))
    ctx.finding("rig.reference_steps", verdicts=[f"{tag}.rig.{c}" for tag, _, _ in per for c in ("regulates", "fast")],
                all_regulate=all_reg, all_fast=all_fast, n_steps=len(per),
                worst_settle_rig_s=max((a["settling_time_s"] for _, a, _ in per), default=float("nan")),
                worst_settle_sim_s=max((b["settling_time_s"] for _, _, b in per), default=float("nan")),
                worst_ss_rad=max((abs(a["ss_error_rad"]) for _, a, _ in per), default=float("nan")),
                max_overshoot_rig_pct=max((a["overshoot_pct"] for _, a, _ in per), default=float("nan")),
                max_overshoot_sim_pct=max((b["overshoot_pct"] for _, _, b in per), default=float("nan")))
    ctx.number("rig_vs_sim.dv_phi_V", dv["v_phi"])
    ctx.number("rig_vs_sim.dv_theta_V", dv["v_theta"])
    ctx.finding("rig.reference_vs_sim", phi_rms_diff_rad=ctx.numbers["rig_vs_sim.phi_rms_diff_rad"],
                theta_rms_diff_rad=ctx.numbers["rig_vs_sim.theta_rms_diff_rad"], dv_phi_V=dv["v_phi"],
                dv_theta_V=dv["v_theta"], plain_regulates=bool(ctx.numbers["rig_plain.regulates"]),
                plain_ss_phi_rad=m_plain["ss_error_phi_rad"], plain_ss_theta_rad=m_plain["ss_error_theta_rad"],
                wander_phi_rad=m_rig["wander_phi_rad"], wander_theta_rad=m_rig["wander_theta_rad"])
    if not virtual:
        label_partly_virtual(ctx)
        measured_loop(ctx, d, integral=integral, label="3.3.6")
    ctx.figure("reference", "fig.rig.reference", [
        panel([line(rig.t_s, ref["phi"], "φ_ref", "step"), line(rig.t_s, rig.y[:, 0], "φ rig"),
               line(sim.t_s, sim.state("phi"), "φ simulation", "--"),
               line(rig_plain.t_s, rig_plain.y[:, 0], "φ rig, LQG without integral", ":")], "t [s]", "φ [rad]"),
        panel([line(rig.t_s, ref["theta"], "θ_ref", "step"), line(rig.t_s, rig.y[:, 1], "θ rig"),
               line(sim.t_s, sim.state("theta"), "θ simulation", "--"),
               line(rig_plain.t_s, rig_plain.y[:, 1], "θ rig, LQG without integral", ":")], "t [s]", "θ [rad]"),
    ], ncols=2, virtual=True)
    discuss_failures(ctx)


@kind("twin.rig_effects", plant="twin-rotor", uses_fmu=True, cost=5.0, criteria=RIG_CRITERIA,
      defaults=RIG_CL_DEFAULTS | {"factors": [0.5, 2.0]})
def rig_effects(ctx: Context) -> None:
    """Guide §3.3 item 7: the effect of Q, R, W and V on the chosen rig LQG, from the measured numbers
    (settling, noise-driven motion, control effort, estimation)."""
    P = ctx.params
    vw = carried(ctx, USES_VW, "vw_ratio_factor")
    q0 = carried(ctx, USES_Q, "q_scale")
    virtual = not P["csv_path"]
    label_virtual(ctx, virtual)
    integral = bool(P["integral"])
    fs = [float(f) for f in P["factors"]]
    cases = [("base", {"q": q0, "v": vw})]
    for which in ("q", "r", "w", "v"):
        for f in fs:
            kw = {"q": q0, "v": vw}
            kw[which] = kw.get(which, 1.0) * f
            cases.append((f"{which.upper()}x{f:g}", kw))
    ds = [rig_design(ctx, **kw) for _, kw in cases]
    trajs = run_on_rig(ctx, [design_run(ctx, d, integral=integral) for d in ds])
    ms = {}
    for (label, _), d, tr in zip(cases, ds, trajs, strict=True):
        ms[label] = evaluate_traj(ctx, label, tr, d, V=ds[0]["V"])
    base = ms["base"]
    rows = []
    for label, m in ms.items():
        rows.append((label, m["settling_time_s"], m["wander_phi_rad"], m["wander_theta_rad"], m["peak_du_V"],
                     m["innov_rms_phi_rad"], m.get("est_rms_dphi", float("nan")),
                     bool(ctx.numbers[f"{label}.regulates"])))
    ctx.table("effects", "tab.rig.effects", ("case", "t_s", "σ φ", "σ θ", "max|Δu|", "rms innov φ",
                                             "rms(dφ - dφ_hat)", "regulates"), rows,
              units=("", "s", "rad", "rad", "V", "rad", "rad/s", ""), virtual=True)

    def pct(a, b):
        return pct_change(a, b) if np.isfinite(a) and np.isfinite(b) else float("nan")

    for which in ("Q", "R", "W", "V"):
        lo, hi = ms.get(f"{which}x{fs[0]:g}"), ms.get(f"{which}x{fs[-1]:g}")
        if lo is None or hi is None:
            continue
        summ = {"wander_lo_pct": pct(lo["wander_phi_rad"], base["wander_phi_rad"]),
                "wander_hi_pct": pct(hi["wander_phi_rad"], base["wander_phi_rad"]),
                "du_lo_pct": pct(lo["peak_du_V"], base["peak_du_V"]),
                "du_hi_pct": pct(hi["peak_du_V"], base["peak_du_V"]),
                "est_lo_pct": pct(lo.get("est_rms_dphi", np.nan), base.get("est_rms_dphi", np.nan)),
                "est_hi_pct": pct(hi.get("est_rms_dphi", np.nan), base.get("est_rms_dphi", np.nan))}
        for k2, v2 in summ.items():
            ctx.number(f"summary.{which}.{k2}", v2)
        ctx.finding("rig.effect_summary", matrix=which, f_lo=fs[0], f_hi=fs[-1],
                    settle_lo_s=lo["settling_time_s"], settle_hi_s=hi["settling_time_s"],
                    settle_base_s=base["settling_time_s"],
                    **summ,
                    hi_faster=bool(hi["settling_time_s"] < lo["settling_time_s"]),
                    hi_quieter=bool(hi["wander_phi_rad"] < lo["wander_phi_rad"]),
                    all_regulate=all(bool(ctx.numbers[f"{which}x{f:g}.regulates"]) for f in fs))
    # what the earlier items measured (spec.uses): the discussion of V/W, the model mismatch, Q/R and tracking
    earlier = {k: float(ctx.upstream(ref)) for k, ref in EFFECTS_USES.items() if ctx.uses(ref)}
    for k, v in earlier.items():
        ctx.number(f"earlier.{k}", v)
    if len(earlier) == len(EFFECTS_USES):
        ctx.finding("rig.effects_from_items", vw=vw, q=q0, **earlier)
    if not virtual:
        label_partly_virtual(ctx)
        measured_loop(ctx, ds[0], integral=integral, label="3.3.7")
    ctx.figure("effects", "fig.rig.effects", [
        panel([line(np.arange(len(rows)), [r[2] for r in rows], "σ φ")], "case", "σ φ [rad]", kind="bar",
              categories=tuple(r[0] for r in rows)),
        panel([line(np.arange(len(rows)), [r[4] for r in rows], "max|Δu|")], "case", "[V]", kind="bar",
              categories=tuple(r[0] for r in rows)),
    ], ncols=2, virtual=True)
    discuss_failures(ctx)


def reaction_from_log(ctx: Context) -> None:
    """The reaction torque seen in a measured log: at the end of a regulated run (integral action, so the
    rig holds the set-point with its own equilibrium voltages) the tail voltage the rig needs differs from
    the model's; the ``c_react`` that makes the model's equilibrium tail voltage equal to the measured mean
    is the estimate (other parameters nominal: a K_theta mismatch is absorbed into it)."""
    from scipy.optimize import brentq

    P = ctx.params
    data = load_rig_log(P["csv_path"])
    t = data["t_s"]
    k = t >= t[-1] - float(P["ss_window_fraction"]) * (t[-1] - t[0]) - 1e-12
    phi_m = float(np.mean(data["phi_rad"][k]))
    v_theta_m = float(np.mean(data["v_theta_V"][k]))
    model_on = ctx.plant(variant=rig_variant(ctx.spec))
    ci = list(model_on.control_indices)
    names = [model_on.inputs[i].name for i in ci]

    def v_theta_of(c: float) -> float:
        op = model_on.operating_point(model_on.p_vector({"c_react": c}), phi0_rad=phi_m)
        return float(np.asarray(op.u0, float)[ci][names.index("v_theta")])

    v0 = v_theta_of(0.0)
    ctx.number("measured.phi_end_rad", phi_m)
    ctx.number("measured.v_theta_end_V", v_theta_m)
    ctx.number("model.v_theta_no_reaction_V", v0)
    try:
        c_est = float(brentq(lambda c: v_theta_of(c) - v_theta_m, -5.0, 5.0, xtol=1e-10))
    except ValueError:
        c_est = float("nan")
    ctx.number("measured.c_react_estimate", c_est)
    ctx.finding("rig.reaction_from_log", phi_rad=phi_m, v_theta_V=v_theta_m, v_theta_model_V=v0, c_react=c_est)


@kind("twin.rig_reaction", plant="twin-rotor", uses_fmu=True, cost=2.0,
      criteria={"completes": RIG_CRITERIA["completes"]},
      defaults=RIG_CL_DEFAULTS | {"t_final_s": 20.0, "open_loop_v_phi_V": 4.5})
def rig_reaction(ctx: Context) -> None:
    """Guide §3.3 item 8 (bonus): the main rotor's reaction torque on the yaw axis, its expression, the model
    option that adds it and its effect (open loop and under LQG)."""
    from labsuite.models.twin_rotor import DECISIONS

    P = ctx.params
    label_virtual(ctx, not P["csv_path"])
    if P["csv_path"]:
        reaction_from_log(ctx)
    dec = {d.key: d for d in DECISIONS}["reaction_torque"]
    ctx.table("expression", "tab.rig.reaction_expression", ("option", "expression", "source"),
              [("reaction_torque = on", "tau_react = -c_react G_phi i_phi cos(phi)", dec.equations)])
    model, lm, Q, R, K, L = _designs(ctx)
    var_on = rig_variant(ctx.spec)
    n = len(model.states)
    x_rest = np.zeros(n)
    ol = TwinRun(t_final_s=float(P["t_final_s"]), dt_s=float(P["dt_s"]), x_init=tuple(x_rest), controller="open",
                 u_steps=((0.5, {"v_phi": float(P["open_loop_v_phi_V"])}),), u_op=(0.0, 0.0), seed=ctx.spec.seed)
    cl = TwinRun(t_final_s=float(P["t_final_s"]), dt_s=float(P["dt_s"]), x_init=tuple(initial_state(lm, P)),
                 controller="lqg", K=K, x_op=tuple(lm.x0), u_op=tuple(u_op_of(lm)), observer=observer_of(lm, L),
                 xhat_init=tuple(lm.x0), ctrl_dt_s=float(P["ctrl_dt_s"]), seed=ctx.spec.seed)
    items = [(ctx.spec, ol, "spec"), (ctx.spec, ol, var_on), (ctx.spec, cl, "spec"), (ctx.spec, cl, var_on)]
    ol_off, ol_on, cl_off, cl_on = ctx.map(run_point, items)
    for tag, tr in (("open_loop.off", ol_off), ("open_loop.on", ol_on), ("lqg.off", cl_off), ("lqg.on", cl_on)):
        ctx.verdict(f"{tag}.completes", "completes",
                    min(1.0, float(tr.t_s[-1] - tr.t_s[0] + 1e-9) / float(P["t_final_s"])))
    ctx.number("open_loop.off.dtheta_final_rad_s", float(ol_off.state("dtheta")[-1]))
    ctx.number("open_loop.on.dtheta_final_rad_s", float(ol_on.state("dtheta")[-1]))
    ctx.number("open_loop.on.theta_final_rad", float(ol_on.state("theta")[-1]))
    i_th = lm.state_index("theta")
    for tag, tr in (("off", cl_off), ("on", cl_on)):
        ctx.number(f"lqg.{tag}.J", J_of(tr, lm, Q, R))
        ctx.number(f"lqg.{tag}.theta_offset_rad", float(tr.state("theta")[-1] - lm.x0[i_th]))
        ctx.number(f"lqg.{tag}.stable", tr.status == "ok")
    react = -float(model.parameter_values["c_react"]) * float(model.parameter_values["G_phi"]) * lm.x0[
        lm.state_index("i_phi")] * np.cos(lm.x0[0])
    ctx.number("tau_react_at_op_N_m", float(react))
    ctx.number("lqg.J_change_pct", pct_change(ctx.numbers["lqg.on.J"], ctx.numbers["lqg.off.J"]))
    ctx.finding("rig.reaction_effect", tau_N_m=float(react),
                yaw_rate_open_loop_rad_s=ctx.numbers["open_loop.on.dtheta_final_rad_s"],
                theta_offset_lqg_rad=ctx.numbers["lqg.on.theta_offset_rad"],
                J_pct=pct_change(ctx.numbers["lqg.on.J"], ctx.numbers["lqg.off.J"]))
    ctx.figure("reaction", "fig.rig.reaction", [
        panel([line(ol_off.t_s, ol_off.state("theta"), "θ without reaction torque"),
               line(ol_on.t_s, ol_on.state("theta"), "θ with reaction torque", "--")], "t [s]", "θ [rad]",
              title="open loop"),
        panel([line(cl_off.t_s, cl_off.state("theta"), "θ without"), line(cl_on.t_s, cl_on.state("theta"), "θ with",
                                                                          "--")], "t [s]", "θ [rad]", title="LQG"),
    ], ncols=2)
    discuss_failures(ctx)


# ---------------------------------------------------------------------------------------------------------
# Example logs: what a student brings from the laboratory, made here with the virtual rig
# ---------------------------------------------------------------------------------------------------------
def make_example_logs(out_dir: str | Path, *, t_final_s: float = 30.0, level_s: float = 15.0,
                      decimate: int = 5, digits: int = 8) -> dict[str, Path]:
    """Write two rig logs made with the VIRTUAL rig, in the documented format (``_rig_log``; ``digits``
    significant digits):

    * ``rig_steps.csv``: the step tests of 3.3.1 (main-rotor voltage levels, yaw hold), one after the other;
    * ``rig_lqg.csv``: the chosen LQG with integral action (observer V/W x 0.01, Q x 1) under the reference
      changes of 3.3.6, from the design point.

    Samples every ``decimate`` control periods (a logger's rate). Returns ``{"steps": path, "lqg": path}``.
    """
    from labsuite.experiments.registry import get_spec

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    spec = get_spec("guide-3.3.1-rig-step").with_params(level_s=float(level_s))
    ctx = Context(spec, workers=1)
    model = ctx.plant()
    trs = run_on_rig(ctx, step_test_runs(ctx, model))
    T = float(spec.params["level_s"])
    cols: dict[str, list] = {c: [] for c in ("t_s", "phi_rad", "theta_rad", "v_phi_V", "v_theta_V")}
    for i, tr in enumerate(trs):
        k = slice(0, None, decimate)
        cols["t_s"].append(tr.t_s[k] + i * T)
        cols["phi_rad"].append(tr.y[k, 0])
        cols["theta_rad"].append(tr.y[k, 1])
        cols["v_phi_V"].append(tr.control("v_phi")[k])
        cols["v_theta_V"].append(tr.control("v_theta")[k])
    dt = decimate * float(spec.params["ctrl_dt_s"])
    n = sum(len(a) for a in cols["t_s"])
    steps_cols = {c: np.concatenate(v) for c, v in cols.items()}
    steps_cols["t_s"] = np.arange(n) * dt  # uniform: t0 + k dt from the sample count
    paths = {"steps": write_rig_log(out / "rig_steps.csv", steps_cols, comment=(
        "labsuite example rig log (VIRTUAL rig: nominal model x rig_mismatch, reaction torque, noise, encoder)\n"
        f"step tests of guide 3.3.1: v_phi levels {spec.params['v_levels_V']} V, {T:g} s each, yaw hold"),
        digits=digits)}
    spec6 = get_spec("guide-3.3.6-rig-reference").with_params(t_final_s=float(t_final_s))
    ctx6 = Context(spec6, workers=1)
    d = rig_design(ctx6, q=1.0, v=0.01)
    steps = [(float(r[0]), {"phi": float(r[1]), "theta": float(r[2])}) for r in spec6.params["ref_steps"]
             if float(r[0]) < t_final_s]
    tr, = run_on_rig(ctx6, [design_run(ctx6, d, integral=True, ref_steps=steps)])
    ref = _ref_arrays(tr.t_s, d["lm"], steps)
    k = slice(0, None, decimate)
    lqg_cols = {"t_s": np.arange(tr.t_s[k].size) * dt, "phi_rad": tr.y[k, 0], "theta_rad": tr.y[k, 1],
                "v_phi_V": tr.control("v_phi")[k], "v_theta_V": tr.control("v_theta")[k],
                "phi_ref_rad": ref["phi"][k], "theta_ref_rad": ref["theta"][k]}
    paths["lqg"] = write_rig_log(out / "rig_lqg.csv", lqg_cols, comment=(
        "labsuite example rig log (VIRTUAL rig: nominal model x rig_mismatch, reaction torque, noise, encoder)\n"
        "LQG with integral action (V/W x 0.01, Q x 1) under reference steps, from the design point"),
        digits=digits)
    return paths

