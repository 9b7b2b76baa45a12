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
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from labsuite.errors import InputError, suggest
from labsuite.experiments.context import Context, line, panel
from labsuite.experiments.library._common import diag_matrix, pct_change, record_noise_convention
from labsuite.experiments.library._metrics import rms, settling_time_s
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


def label_virtual(ctx: Context, virtual: bool = True) -> None:
    """Record that the data come from the virtual rig (or from measured CSV data)."""
    ctx.number("rig.virtual", virtual)
    record_noise_convention(ctx, float(ctx.params["ctrl_dt_s"]))
    if virtual:
        ctx.finding("rig.virtual_label", mismatch=dict(ctx.params["rig_mismatch"]), c_react=ctx.params["rig_c_react"],
                    quant_rad=ctx.params["rig_quant_rad"])
    ctx.meta["virtual_rig"] = virtual


def rig_run(ctx: Context, lm, model, *, K, L=None, controller: str = "lqg", ref_steps=(), seed: int | None = None,
            **kw) -> TwinRun:
    """A closed-loop run on the virtual rig."""
    P = ctx.params
    return TwinRun(t_final_s=float(P["t_final_s"]), dt_s=float(P["dt_s"]), x_init=tuple(initial_state(lm, P)),
                   controller=controller, K=np.asarray(K), x_op=tuple(lm.x0), u_op=tuple(u_op_of(lm)),
                   observer=observer_of(lm, L) if L is not None else None, xhat_init=tuple(lm.x0),
                   ctrl_dt_s=float(P["ctrl_dt_s"]),
                   W=diag_matrix("rig_W_diag", P["rig_W_diag"], len(lm.disturbance_names)),
                   V=diag_matrix("rig_V_diag", P["rig_V_diag"], len(lm.output_names)),
                   quant_rad=float(P["rig_quant_rad"]) or None, saturate=bool(P["rig_saturate"]),
                   ref_steps=tuple(ref_steps), variant=None, parameters=rig_parameters(ctx, model),
                   seed=ctx.spec.seed if seed is None else seed, **kw)


def run_on_rig(ctx: Context, runs: list[TwinRun]) -> list[Traj]:
    """Run scenarios on the virtual rig's FMU (in parallel)."""
    var = rig_variant(ctx.spec)
    return ctx.map(run_point, [(ctx.spec, r, var) for r in runs])


def run_on_model(ctx: Context, runs: list[TwinRun]) -> list[Traj]:
    """Run scenarios on the nominal model's FMU (the 'simulation' a rig result is compared with)."""
    return ctx.map(run_point, [(ctx.spec, r, "spec") for r in runs])


def _final(tr: Traj, name: str, window_s: float = 1.0) -> float:
    k = tr.t_s >= tr.t_s[-1] - window_s
    return float(np.mean(tr.state(name)[k]))


def _metrics(ctx: Context, tag: str, tr: Traj, lm, Q, R) -> dict[str, float]:
    """J, settling time of phi to its own final value (the rig has offsets: no integral action),
    steady-state errors, saturation and estimation errors (true states: virtual rig only)."""
    i = lm.state_index("phi")
    phi_f = _final(tr, "phi")
    out = {"J": J_of(tr, lm, Q, R),
           "settling_time_s": settling_time_s(tr.t_s, tr.x[:, i], phi_f, band=float(ctx.params["settle_band_rad"])),
           "ss_error_phi_rad": phi_f - float(lm.x0[i]),
           "ss_error_theta_rad": _final(tr, "theta") - float(lm.x0[lm.state_index("theta")]),
           "sat_fraction": float(np.mean(np.any(np.abs(tr.u - np.clip(tr.u, -9.999, 9.999)) > 0, axis=1))),
           "stable": tr.status == "ok"}
    if tr.xhat is not None:
        k = tr.t_s >= float(ctx.params.get("transient_s", 0.0))
        out["est_rms_phi_rad"] = rms(tr.state("phi")[k] - tr.est("phi")[k])
        out["est_rms_dphi_rad_s"] = rms(tr.state("dphi")[k] - tr.est("dphi")[k])
        out["innov_rms_phi_rad"] = rms(tr.y[:, 0][k] - tr.est("phi")[k])
    for key, v in out.items():
        ctx.number(f"{tag}.{key}", v)
    return out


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


@kind("twin.rig_step", plant="twin-rotor", uses_fmu=True, cost=3.0,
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
        data = load_step_csv(P["csv_path"])
        label_virtual(ctx, False)
        t, v, phi = data["t_s"], data["v_phi_V"], data["phi_rad"]
        truth = None
    else:
        label_virtual(ctx, True)
        # one run per level, each from hover at phi = 0 (the elevation is almost undamped: a staircase
        # would accumulate the swings of every step and throw the beam over the top)
        n = len(model.states)
        K_hold = np.zeros((2, n))
        K_hold[0, model.index("states", "theta")] = float(P["yaw_hold_kp_V_rad"])
        K_hold[0, model.index("states", "dtheta")] = float(P["yaw_hold_kd_V_s_rad"])
        op = model.operating_point(phi0_rad=0.0)
        runs = [TwinRun(t_final_s=T, dt_s=float(P["dt_s"]), x_init=tuple(op.x0), controller="open",
                        u_steps=((0.0, {"v_phi": lv}),), u_op=(0.0, lv), K=K_hold, x_op=tuple(op.x0),
                        ctrl_dt_s=float(P["ctrl_dt_s"]), V=diag_matrix("rig_V_diag", P["rig_V_diag"], 2),
                        W=diag_matrix("rig_W_diag", P["rig_W_diag"], 2), quant_rad=float(P["rig_quant_rad"]) or None,
                        saturate=bool(P["rig_saturate"]), parameters=rig_parameters(ctx, model), seed=seed)
                for lv, seed in zip(levels, ctx.point_seeds(len(levels)), strict=True)]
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
    ctx.table("segments", "tab.rig.segments", ("v_φ", "φ_eq", "σ(φ_eq)", "ω fit", "samples"),
              [(s["v_V"], round(s["phi_eq_rad"], 6), float(f"{s['phi_eq_std_rad']:.3g}"), round(s["omega_rad_s"], 4),
                s["n"]) for s in segs], units=("V", "rad", "rad", "rad/s", ""))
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


# ---------------------------------------------------------------------------------------------------------
# Items 2-7: the estimator and the LQG on the rig
# ---------------------------------------------------------------------------------------------------------
RIG_CL_DEFAULTS = CL_DEFAULTS | KF_DEFAULTS | RIG_DEFAULTS | {"t_final_s": 15.0, "transient_s": 5.0}


def _designs(ctx: Context, *, q: float = 1.0, r: float = 1.0, w: float = 1.0, v: float = 1.0):
    from labsuite.control.design import kalman, lqr

    P = ctx.params
    model = ctx.plant()
    lm, Q, R = design_point(P, model)
    V = diag_matrix("V_diag", P["V_diag"], len(lm.output_names))
    W = diag_matrix("W_diag", P["W_diag"], len(lm.disturbance_names))
    return model, lm, Q, R, lqr(lm.A, lm.B, q * Q, r * R).K, kalman(lm.A, lm.C, lm.G, w * W, v * V).L


#: Columns of a measured closed-loop log (guide §3.3 item 2 on a real rig): time, applied voltages, angles.
LOG_COLUMNS = ("t_s", "v_theta_V", "v_phi_V", "phi_rad", "theta_rad")


def load_log_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a measured log with the columns :data:`LOG_COLUMNS` (others ignored), uniformly sampled.

    Raises
    ------
    InputError
        Missing file or columns, non-numeric values, fewer than 10 samples or a non-uniform time axis.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"log CSV '{path}' does not exist")
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(row for row in fh if not row.lstrip().startswith("#")))
    cols = rows[0].keys() if rows else []
    problems = [f"{path.name}: missing column '{c}'{suggest(c, list(cols))} (expected columns "
                f"{', '.join(LOG_COLUMNS)})" for c in LOG_COLUMNS if c not in cols]
    if problems:
        raise InputError(problems)
    try:
        data = {c: np.array([float(r[c]) for r in rows]) for c in LOG_COLUMNS}
    except ValueError as exc:
        raise InputError(f"{path.name}: non-numeric value ({exc})") from None
    dt = np.diff(data["t_s"])
    if data["t_s"].size < 10 or np.any(dt <= 0) or np.ptp(dt) > 1e-6 * np.mean(dt):
        raise InputError(f"{path.name}: t_s must be uniformly sampled (to 1e-6 of the step) and increasing, "
                         "with at least 10 samples")
    return data


def write_log_csv(path: str | Path, t_s, v_theta_V, v_phi_V, phi_rad, theta_rad) -> Path:
    """Write a closed-loop log in the format :func:`load_log_csv` reads."""
    path = Path(path)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(LOG_COLUMNS)
        for row in zip(t_s, v_theta_V, v_phi_V, phi_rad, theta_rad, strict=True):
            w.writerow([f"{v:.17g}" for v in row])
    return path


def observer_offline(lm, L, t_s, u, y) -> np.ndarray:
    """The continuous observer of the runtime block, run on logged data: absolute estimates, shape (N, n).

    Exact zero-order-hold discretization (``discretize_observer``) at the log's step, predictor form
    (``xhat[k]`` uses the data before ``t_k``), started at the operating point: the same recursion as
    ``KalmanFilter(mode="continuous")`` in ``labsuite.control.blocks``.
    """
    from labsuite.control.design import discretize_observer

    t_s = np.asarray(t_s, float)
    obs = discretize_observer(lm.A, lm.B, lm.C, lm.D, L, float(t_s[1] - t_s[0]))
    du = np.asarray(u, float) - np.asarray(u_op_of(lm), float)[None, :]
    y0 = lm.x0[[lm.state_index(o) for o in lm.output_names]]
    dy = np.asarray(y, float) - y0[None, :]
    e = np.zeros(lm.n_states)
    out = np.empty((t_s.size, lm.n_states))
    for k in range(t_s.size):
        out[k] = e
        e = obs.Ad @ e + obs.Bu @ du[k] + obs.By @ dy[k]
    return lm.x0[None, :] + out


def _rig_kalman_measured(ctx: Context, lm, L) -> None:
    data = load_log_csv(ctx.params["csv_path"])
    label_virtual(ctx, False)
    t = data["t_s"]
    u = np.column_stack([data[f"{c}_V"] for c in lm.control_names])
    y = np.column_stack([data[f"{o}_rad"] for o in lm.output_names])
    xhat = observer_offline(lm, L, t, u, y)
    k = t >= t[0] + float(ctx.params["transient_s"])
    innov = {o: rms(y[k, j] - xhat[k, lm.state_index(o)]) for j, o in enumerate(lm.output_names)}
    for o, v in innov.items():
        ctx.number(f"measured.innov_rms_{o}_rad", v)
    ctx.number("measured.n_samples", int(t.size))
    ctx.number("measured.dt_s", float(t[1] - t[0]))
    ctx.finding("rig.kalman_on_measured", innov_rms_phi_rad=innov["phi"], innov_rms_theta_rad=innov["theta"],
                n_samples=int(t.size))
    i_phi, i_dphi = lm.state_index("phi"), lm.state_index("dphi")
    ctx.figure("estimate", "fig.rig.kalman", [
        panel([line(t, y[:, 0], "φ measured", "."), line(t, xhat[:, i_phi], "φ_hat")], "t [s]", "φ [rad]"),
        panel([line(t, xhat[:, i_dphi], "dφ_hat")], "t [s]", "dφ/dt [rad/s]"),
    ], ncols=2, virtual=False)


@kind("twin.rig_kalman", plant="twin-rotor", uses_fmu=True, cost=2.0, defaults=RIG_CL_DEFAULTS | {"csv_path": ""})
def rig_kalman(ctx: Context) -> None:
    """Guide §3.3 item 2: the continuous-time Kalman filter designed in 3.2, running on the (virtual) rig,
    or offline on a measured closed-loop log (``params.csv_path``, columns :data:`LOG_COLUMNS`)."""
    model, lm, Q, R, K, L = _designs(ctx)
    if ctx.params["csv_path"]:
        _rig_kalman_measured(ctx, lm, L)
        return
    label_virtual(ctx)
    rig, = run_on_rig(ctx, [rig_run(ctx, lm, model, K=K, L=L)])
    sim, = run_on_model(ctx, [replace(rig_run(ctx, lm, model, K=K, L=L), parameters={}, quant_rad=None)])
    m_rig = _metrics(ctx, "rig", rig, lm, Q, R)
    m_sim = _metrics(ctx, "sim", sim, lm, Q, R)
    ctx.finding("rig.kalman_on_rig", est_rms_rig=m_rig["est_rms_phi_rad"], est_rms_sim=m_sim["est_rms_phi_rad"],
                innov_rms_rig=m_rig["innov_rms_phi_rad"])
    ctx.figure("estimate", "fig.rig.kalman", [
        panel([line(rig.t_s, rig.y[:, 0], "φ measured", "."), line(rig.t_s, rig.est("phi"), "φ_hat"),
               line(rig.t_s, rig.state("phi"), "φ true (virtual rig)", "--")], "t [s]", "φ [rad]"),
        panel([line(rig.t_s, rig.est("dphi"), "dφ_hat"), line(rig.t_s, rig.state("dphi"), "dφ true", "--")],
              "t [s]", "dφ/dt [rad/s]"),
    ], ncols=2, virtual=True)


@kind("twin.rig_observers", plant="twin-rotor", uses_fmu=True, cost=3.0,
      defaults=RIG_CL_DEFAULTS | {"vw_ratio_factors": [0.5, 1.0, 2.0]})
def rig_observers(ctx: Context) -> None:
    """Guide §3.3 item 3: observers with the V/W ratio 50 % lower and 100 % higher; choose one and say why."""
    label_virtual(ctx)
    P = ctx.params
    model = ctx.plant()
    runs, labels = [], []
    for f in P["vw_ratio_factors"]:
        _, lm, Q, R, K, L = _designs(ctx, v=float(f))
        runs.append(rig_run(ctx, lm, model, K=K, L=L))
        labels.append(float(f))
    trajs = run_on_rig(ctx, runs)
    rows = []
    ms = {}
    for f, tr in zip(labels, trajs, strict=True):
        m = _metrics(ctx, f"ratio{f:g}", tr, lm, Q, R)
        ms[f] = m
        rows.append((f, round(m["J"], 6), m["est_rms_phi_rad"], m["est_rms_dphi_rad_s"], m["settling_time_s"]))
    ctx.table("observers", "tab.rig.observers", ("V/W factor", "J", "rms(φ - φ_hat)", "rms(dφ - dφ_hat)", "t_s(φ)"),
              rows, units=("1", "", "rad", "rad/s", "s"))
    best = min(ms, key=lambda f: (not ms[f]["stable"], ms[f]["J"]))
    ctx.number("chosen.vw_ratio_factor", best)
    ctx.finding("rig.observer_choice", factor=best, J=ms[best]["J"],
                J_others={f"{f:g}": ms[f]["J"] for f in ms if f != best})
    ctx.figure("dphi", "fig.rig.observers", [
        panel([line(tr.t_s, tr.est("dphi"), f"V/W × {f:g}") for f, tr in zip(labels, trajs, strict=True)]
              + [line(trajs[0].t_s, trajs[0].state("dphi"), "true (virtual rig)", "--")], "t [s]", "dφ/dt [rad/s]")],
               virtual=True)


@kind("twin.rig_lqg", plant="twin-rotor", uses_fmu=True, cost=3.0,
      defaults=RIG_CL_DEFAULTS | {"q_scales": [0.3, 1.0, 3.0, 10.0]})
def rig_lqg(ctx: Context) -> None:
    """Guide §3.3 item 4: LQG on the rig, Q tuned for stable and fast behaviour."""
    label_virtual(ctx)
    model = ctx.plant()
    runs, qs = [], [float(q) for q in ctx.params["q_scales"]]
    for q in qs:
        _, lm, Q, R, K, L = _designs(ctx, q=q)
        runs.append(rig_run(ctx, lm, model, K=K, L=L))
    trajs = run_on_rig(ctx, runs)
    rows, ms = [], {}
    for q, tr in zip(qs, trajs, strict=True):
        ms[q] = _metrics(ctx, f"q{q:g}", tr, lm, Q, R)
        rows.append((q, round(ms[q]["J"], 6), ms[q]["settling_time_s"], ms[q]["sat_fraction"], ms[q]["stable"]))
    ctx.table("tuning", "tab.rig.lqg_tuning", ("Q scale", "J (base Q,R)", "t_s(φ)", "saturated fraction", "stable"),
              rows, units=("1", "", "s", "1", ""))
    ok = [q for q in qs if ms[q]["stable"] and np.isfinite(ms[q]["settling_time_s"]) and ms[q]["sat_fraction"] < 0.05]
    for q in qs:
        ctx.number(f"q{q:g}.acceptable", q in ok)
    if ok:
        best = min(ok, key=lambda q: ms[q]["settling_time_s"])
        ctx.number("chosen.q_scale", best)
        ctx.finding("rig.lqg_tuned", q_scale=best, settling_time_s=ms[best]["settling_time_s"], J=ms[best]["J"])
    else:
        ctx.finding("rig.lqg_no_acceptable")
    ctx.figure("phi", "fig.rig.lqg", [panel([line(tr.t_s, tr.state("phi"), f"Q × {q:g}")
                                            for q, tr in zip(qs, trajs, strict=True)], "t [s]", "φ [rad]")],
               virtual=True)


@kind("twin.rig_qr", plant="twin-rotor", uses_fmu=True, cost=2.0,
      defaults=RIG_CL_DEFAULTS | {"qr_ratio_factors": [0.5, 1.0, 2.0]})
def rig_qr(ctx: Context) -> None:
    """Guide §3.3 item 5: the controller with the Q/R ratio 50 % lower and 100 % higher."""
    label_virtual(ctx)
    model = ctx.plant()
    fs = [float(f) for f in ctx.params["qr_ratio_factors"]]
    runs = []
    for f in fs:
        _, lm, Q, R, K, L = _designs(ctx, q=f)
        runs.append(rig_run(ctx, lm, model, K=K, L=L))
    trajs = run_on_rig(ctx, runs)
    ms = {f: _metrics(ctx, f"ratio{f:g}", tr, lm, Q, R) for f, tr in zip(fs, trajs, strict=True)}
    ctx.table("qr", "tab.rig.qr", ("Q/R factor", "J (base Q,R)", "t_s(φ)", "max|Δu|"),
              [(f, round(ms[f]["J"], 6), ms[f]["settling_time_s"],
                round(float(np.max(np.abs(tr.u - u_op_of(lm)))), 4)) for f, tr in zip(fs, trajs, strict=True)],
              units=("1", "", "s", "V"))
    if 1.0 in ms:
        for f in fs:
            if f != 1.0:
                ctx.finding("rig.qr_effect", factor=f, J_pct=pct_change(ms[f]["J"], ms[1.0]["J"]),
                            settle_s=ms[f]["settling_time_s"], settle_base_s=ms[1.0]["settling_time_s"])
    ctx.figure("phi", "fig.rig.qr", [
        panel([line(tr.t_s, tr.state("phi"), f"Q/R × {f:g}") for f, tr in zip(fs, trajs, strict=True)], "t [s]",
              "φ [rad]"),
        panel([line(tr.t_s, tr.control("v_phi"), f"Q/R × {f:g}") for f, tr in zip(fs, trajs, strict=True)], "t [s]",
              "v_φ [V]")], ncols=2, virtual=True)


@kind("twin.rig_reference", plant="twin-rotor", uses_fmu=True, cost=2.0,
      defaults=RIG_CL_DEFAULTS | {"t_final_s": 30.0, "phi_init_offset_rad": 0.0,
                                  "ref_steps": [[5.0, 0.3, 0.0], [15.0, 0.3, 0.5], [22.0, 0.2, 0.0]]})
def rig_reference(ctx: Context) -> None:
    """Guide §3.3 item 6: reference changes of the full system (plant, observer, controller) against simulation."""
    label_virtual(ctx)
    P = ctx.params
    model, lm, Q, R, K, L = _designs(ctx)
    steps = []
    for row in P["ref_steps"]:
        if not (isinstance(row, list) and len(row) == 3):
            raise InputError(f"params.ref_steps: entry {row!r}: expected [t_s, phi_ref_rad, theta_ref_rad]")
        steps.append((float(row[0]), {"phi": float(row[1]), "theta": float(row[2])}))
    run = rig_run(ctx, lm, model, K=K, L=L, ref_steps=steps)
    rig, = run_on_rig(ctx, [run])
    sim, = run_on_model(ctx, [replace(run, parameters={}, quant_rad=None, V=None, W=None)])
    for tag, tr in (("rig", rig), ("sim", sim)):
        ctx.number(f"{tag}.J", J_of(tr, lm, Q, R))
        ctx.number(f"{tag}.phi_final_rad", float(tr.state("phi")[-1]))
        ctx.number(f"{tag}.theta_final_rad", float(tr.state("theta")[-1]))
        ctx.number(f"{tag}.stable", tr.status == "ok")
    ref_phi = np.array([_ref_at(steps, "phi", t, lm.x0[0]) for t in rig.t_s])
    ref_th = np.array([_ref_at(steps, "theta", t, lm.x0[2]) for t in rig.t_s])
    ctx.number("rig.phi_final_error_rad", float(rig.state("phi")[-1] - ref_phi[-1]))
    ctx.number("sim.phi_final_error_rad", float(sim.state("phi")[-1] - ref_phi[-1]))
    ctx.number("rig.theta_final_error_rad", float(rig.state("theta")[-1] - ref_th[-1]))
    ctx.number("sim.theta_final_error_rad", float(sim.state("theta")[-1] - ref_th[-1]))
    ctx.number("rig_vs_sim.phi_rms_diff_rad", rms(rig.state("phi") - sim.state("phi")))
    ctx.number("rig_vs_sim.theta_rms_diff_rad", rms(rig.state("theta") - sim.state("theta")))
    ctx.finding("rig.reference_vs_sim", phi_rms_diff_rad=ctx.numbers["rig_vs_sim.phi_rms_diff_rad"],
                theta_rms_diff_rad=ctx.numbers["rig_vs_sim.theta_rms_diff_rad"],
                theta_offset_rig_rad=ctx.numbers["rig.theta_final_error_rad"],
                theta_offset_sim_rad=ctx.numbers["sim.theta_final_error_rad"])
    ctx.figure("reference", "fig.rig.reference", [
        panel([line(rig.t_s, ref_phi, "φ_ref", "step"), line(rig.t_s, rig.state("phi"), "φ rig"),
               line(sim.t_s, sim.state("phi"), "φ simulation", "--")], "t [s]", "φ [rad]"),
        panel([line(rig.t_s, ref_th, "θ_ref", "step"), line(rig.t_s, rig.state("theta"), "θ rig"),
               line(sim.t_s, sim.state("theta"), "θ simulation", "--")], "t [s]", "θ [rad]"),
    ], ncols=2, virtual=True)


def _ref_at(steps, name: str, t: float, initial: float) -> float:
    val = initial
    for t0, vals in sorted(steps, key=lambda s: s[0]):
        if t >= t0 - 1e-12 and name in vals:
            val = vals[name]
    return val


@kind("twin.rig_effects", plant="twin-rotor", uses_fmu=True, cost=5.0,
      defaults=RIG_CL_DEFAULTS | {"factors": [0.5, 2.0]})
def rig_effects(ctx: Context) -> None:
    """Guide §3.3 item 7: the effect of Q, R, W and V on the closed loop, from the measured numbers."""
    label_virtual(ctx)
    model = ctx.plant()
    cases = [("base", {})]
    for which in ("q", "r", "w", "v"):
        for f in ctx.params["factors"]:
            cases.append((f"{which.upper()}x{f:g}", {which: float(f)}))
    runs = []
    for _, kw in cases:
        _, lm, Q, R, K, L = _designs(ctx, **kw)
        runs.append(rig_run(ctx, lm, model, K=K, L=L))
    trajs = run_on_rig(ctx, runs)
    ms = {label: _metrics(ctx, label, tr, lm, Q, R) for (label, _), tr in zip(cases, trajs, strict=True)}
    base = ms["base"]
    rows = []
    for label, m in ms.items():
        rows.append((label, round(m["J"], 6), round(pct_change(m["J"], base["J"]), 3), m["settling_time_s"],
                     m["est_rms_phi_rad"], m["est_rms_dphi_rad_s"]))
        if label != "base":
            ctx.finding("rig.effect", case=label, J_pct=pct_change(m["J"], base["J"]),
                        settle_s=m["settling_time_s"], settle_base_s=base["settling_time_s"],
                        est_dphi_pct=pct_change(m["est_rms_dphi_rad_s"], base["est_rms_dphi_rad_s"]))
    ctx.table("effects", "tab.rig.effects", ("case", "J", "ΔJ", "t_s(φ)", "rms(φ - φ_hat)", "rms(dφ - dφ_hat)"), rows,
              units=("", "", "%", "s", "rad", "rad/s"))
    ctx.figure("effects", "fig.rig.effects", [
        panel([line(np.arange(len(rows)), [r[2] for r in rows], "ΔJ")], "case", "ΔJ [%]", kind="bar",
              categories=tuple(r[0] for r in rows)),
        panel([line(np.arange(len(rows)), [r[5] for r in rows], "rms(dφ - dφ_hat)")], "case", "[rad/s]", kind="bar",
              categories=tuple(r[0] for r in rows)),
    ], ncols=2, virtual=True)


@kind("twin.rig_reaction", plant="twin-rotor", uses_fmu=True, cost=2.0,
      defaults=RIG_CL_DEFAULTS | {"t_final_s": 20.0, "open_loop_v_phi_V": 4.5})
def rig_reaction(ctx: Context) -> None:
    """Guide §3.3 item 8 (bonus): the main rotor's reaction torque on the yaw axis, its expression, the model
    option that adds it and its effect (open loop and under LQG)."""
    from labsuite.models.twin_rotor import DECISIONS

    label_virtual(ctx)
    P = ctx.params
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
