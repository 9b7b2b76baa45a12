"""Open-loop simulations of the Twin Rotor FMU (guide §3.2 items 2 and 6)."""

from __future__ import annotations

import re
from functools import lru_cache
from typing import Any

import numpy as np

from labsuite.experiments.context import Context, line, panel
from labsuite.experiments.library._common import twin_op_kwargs
from labsuite.experiments.library._metrics import oscillation, rms
from labsuite.experiments.library._sim import TwinRun, run_twin, simulate_linear, steps_to_array
from labsuite.experiments.registry import kind


@lru_cache(maxsize=8)
def _plant(name: str, variant_json: str, params_json: str):
    import json

    from labsuite.models.registry import get_plant

    return get_plant(name, variant=json.loads(variant_json), parameters=json.loads(params_json) or None)


def plant_for(spec, *, variant="spec", parameters=None):
    """Picklable-friendly plant lookup (memoized per process) for sweep workers."""
    import json

    var = spec.variant if variant == "spec" else variant
    pars = dict(spec.parameters) if parameters is None else dict(parameters)
    return _plant(spec.plant, json.dumps(var, sort_keys=True), json.dumps(pars, sort_keys=True))


def run_point(args) -> object:
    """Sweep worker: ``(spec, run, variant) -> Traj`` (module level so it pickles)."""
    spec, run, variant = args
    return run_twin(plant_for(spec, variant=variant), run)


#: Criteria of the open-loop experiment (overridable in the spec's [criteria]).
OPEN_LOOP_CRITERIA = {
    "completes": {"op": ">=", "threshold": 0.999, "unit": "1", "description":
                  "fraction of the planned horizon simulated before any divergence bound stopped the run"},
    "lightly_damped": {"op": "<=", "threshold": 0.05, "unit": "1", "description":
                       "damping ratio of the elevation swing from the logarithmic decrement of its last peaks"},
}

_STOP = re.compile(r"unstable at t = (?P<t>\S+) s: (?P<signal>\S+) = (?P<value>\S+) (?P<unit>\S*) ?exceeds the "
                   r"divergence bound (?P<bound>\S+)")


def stop_reason(tr) -> dict[str, Any] | None:
    """Why a run stopped early, from the simulator's message: signal, value, unit and bound (None if it ran out)."""
    m = _STOP.search(str(tr.meta.get("message", "")))
    if tr.status == "ok" or m is None:
        return None
    return {"signal": m["signal"].split(".")[-1], "value": float(m["value"]), "unit": m["unit"],
            "bound": float(m["bound"]), "t_s": float(m["t"])}


def record_completion(ctx: Context, key: str, tr, t_final_s: float) -> bool:
    """Verdict ``key.completes`` (fraction of the horizon simulated) and, when cut short, the numbers of the
    cause (``key.stop_*``); returns whether the run completed."""
    t_end = float(tr.t_s[-1]) if len(tr.t_s) else 0.0
    ctx.number(f"{key}.t_end_s", t_end)
    ok = ctx.verdict(f"{key}.completes", "completes", t_end / float(t_final_s))
    why = stop_reason(tr)
    if why is not None:
        ctx.number(f"{key}.stop_signal", why["signal"])
        ctx.number(f"{key}.stop_value", why["value"])
        ctx.number(f"{key}.stop_bound", why["bound"])
    return ok


@kind("twin.open_loop", plant="twin-rotor", uses_fmu=True, cost=4.0, criteria=OPEN_LOOP_CRITERIA,
      defaults={"t_final_s": 10.0, "dt_s": 0.002, "step_time_s": 0.5, "v_phi_step_V": 5.0,
                "v_theta_step_V": 5.0, "phi_init_rad": 0.3})
def open_loop(ctx: Context) -> None:
    """Guide §3.2 item 2: voltage steps on each rotor independently, zero and non-zero phi(0)."""
    model = ctx.plant()
    P = ctx.params
    n = len(model.states)
    t_final = float(P["t_final_s"])
    cases = []
    for ic_label, phi_init in (("zero", 0.0), ("phi0", float(P["phi_init_rad"]))):
        for rotor, value in (("v_phi", float(P["v_phi_step_V"])), ("v_theta", float(P["v_theta_step_V"]))):
            x_init = np.zeros(n)
            x_init[model.index("states", "phi")] = phi_init
            run = TwinRun(t_final_s=t_final, dt_s=float(P["dt_s"]), x_init=tuple(x_init),
                          controller="open", u_steps=((float(P["step_time_s"]), {rotor: value}),),
                          u_op=(0.0, 0.0), seed=ctx.spec.seed)
            cases.append((ic_label, rotor, run))
    trajs = ctx.map(run_point, [(ctx.spec, run, "spec") for _, _, run in cases])
    panels = []
    for (ic, rotor, _), tr in zip(cases, trajs, strict=True):
        key = f"{ic}.{rotor}"
        phi, theta = tr.state("phi"), tr.state("theta")
        ctx.number(f"{key}.phi_final_rad", float(phi[-1]))
        ctx.number(f"{key}.phi_max_rad", float(np.max(phi)))
        ctx.number(f"{key}.phi_min_rad", float(np.min(phi)))
        ctx.number(f"{key}.theta_final_rad", float(theta[-1]))
        ctx.number(f"{key}.dtheta_final_rad_s", float(tr.state("dtheta")[-1]))
        ctx.number(f"{key}.w_phi_final_rad_s", float(tr.state("w_phi")[-1]))
        ctx.number(f"{key}.w_theta_final_rad_s", float(tr.state("w_theta")[-1]))
        ctx.number(f"{key}.status_ok", tr.status == "ok")
        if not record_completion(ctx, key, tr, t_final):
            why = stop_reason(tr) or {"signal": "?", "value": float("nan"), "unit": "", "bound": float("nan")}
            ctx.finding("openloop.cut_short", ic=ic, rotor=rotor, v_V=float(P[rotor + "_step_V"]),
                        t_end_s=float(tr.t_s[-1]), t_final_s=t_final, signal=why["signal"], value=why["value"],
                        unit=why["unit"], bound=why["bound"], phi_max_rad=float(np.max(phi)),
                        phi_min_rad=float(np.min(phi)), over_top=bool(np.max(np.abs(phi)) > np.pi / 2),
                        completes=False, verdict=f"{key}.completes")
        panels.append(panel([line(tr.t_s, phi, "φ"), line(tr.t_s, theta, "θ", "--")], "t [s]", "angle [rad]",
                            title=f"{rotor} = {P[rotor + '_step_V']:g} V, φ(0) = {tr.x[0, 0]:g} rad"))
    ctx.figure("angles", "fig.twin.open_loop_angles", panels, ncols=2)
    # Physics read from the runs.
    for ic in ("zero", "phi0"):
        cross = ctx.numbers[f"{ic}.v_phi.theta_final_rad"]
        yaw_rate = ctx.numbers[f"{ic}.v_theta.dtheta_final_rad_s"]
        ctx.finding("openloop.tail_step_yaws", ic=ic, v_V=float(P["v_theta_step_V"]), dtheta_rad_s=yaw_rate,
                    t_end_s=ctx.numbers[f"{ic}.v_theta.t_end_s"])
        ctx.finding("openloop.main_step_coupling", ic=ic, theta_final_rad=cross,
                    t_end_s=ctx.numbers[f"{ic}.v_phi.t_end_s"])
    # The swing of the main-rotor step from rest: centre and damping over its last full periods.
    tr0 = trajs[0]
    osc = oscillation(tr0.t_s, tr0.state("phi"), t_from_s=float(P["step_time_s"]))
    for k in ("centre", "amplitude", "period_s", "zeta", "n_periods", "window_start_s", "window_end_s"):
        unit = {"centre": "_rad", "amplitude": "_rad"}.get(k, "")
        ctx.number(f"zero.v_phi.swing_{k}{unit}", osc[k])
    swing = ctx.numbers["zero.v_phi.phi_max_rad"] - ctx.numbers["zero.v_phi.phi_min_rad"]
    ctx.number("zero.v_phi.swing_peak_to_peak_rad", swing)
    light = ctx.verdict("zero.v_phi.lightly_damped", "lightly_damped", osc["zeta"])
    if osc["n_periods"] >= 1:
        ctx.finding("openloop.main_step_swing", v_V=float(P["v_phi_step_V"]), swing_rad=swing,
                    centre_rad=osc["centre"], n_periods=osc["n_periods"], period_s=osc["period_s"],
                    zeta=osc["zeta"], lightly_damped=light, verdict="zero.v_phi.lightly_damped",
                    t_from_s=osc["window_start_s"], t_to_s=osc["window_end_s"])
    else:
        ctx.finding("openloop.main_step_no_period", v_V=float(P["v_phi_step_V"]), swing_rad=swing,
                    t_end_s=ctx.numbers["zero.v_phi.t_end_s"], verdict="zero.v_phi.lightly_damped")
    ctx.meta["simulator"] = dict(trajs[0].meta)


@kind("twin.linear_vs_nonlinear", plant="twin-rotor", uses_fmu=True, cost=3.0,
      criteria={"linear_valid": {"op": "<=", "threshold": 0.2, "unit": "1", "description":
                                 "max |phi_nonlinear - phi_linear| / max |phi - phi0| over the run"},
                "error_grows": {"op": ">", "threshold": 1.0, "unit": "1", "description":
                                "relative error of the largest step / relative error of the smallest step"},
                "completes": OPEN_LOOP_CRITERIA["completes"]},
      defaults={"phi0_rad": 0.2, "theta0_rad": 0.0, "dtheta0_rad_s": 0.0, "t_final_s": 8.0, "dt_s": 0.002,
                "step_time_s": 0.5, "dv_phi_V": [0.2, 1.5], "dphi_init_rad": 0.02})
def linear_vs_nonlinear(ctx: Context) -> None:
    """Guide §3.2 item 6: linear model against the nonlinear FMU from the same initial conditions and inputs."""
    from labsuite.control.design import linearize

    model = ctx.plant()
    P = ctx.params
    lm = linearize(model, twin_op_kwargs(P))
    ci = list(model.control_indices)
    u_op = lm.u0[ci]
    dx_init = np.zeros(lm.n_states)
    dx_init[lm.state_index("phi")] = float(P["dphi_init_rad"])
    runs = []
    for dv in P["dv_phi_V"]:
        u_step = {"v_phi": float(u_op[lm.control_names.index("v_phi")] + dv)}
        runs.append(TwinRun(t_final_s=float(P["t_final_s"]), dt_s=float(P["dt_s"]), x_init=tuple(lm.x0 + dx_init),
                            controller="open", u_steps=((float(P["step_time_s"]), u_step),), u_op=tuple(u_op),
                            seed=ctx.spec.seed))
    trajs = ctx.map(run_point, [(ctx.spec, r, "spec") for r in runs])
    panels = []
    errs = []
    for dv, run, tr in zip(P["dv_phi_V"], runs, trajs, strict=True):
        u_abs = steps_to_array(tr.t_s, lm.control_names, u_op, run.u_steps)
        dx = simulate_linear(lm.A, lm.B, dx_init, tr.t_s, u_abs - u_op)
        x_lin = dx + lm.x0
        tag = f"dv{dv:g}V"
        e_phi = tr.state("phi") - x_lin[:, lm.state_index("phi")]
        e_theta = tr.state("theta") - x_lin[:, lm.state_index("theta")]
        dev_phi = np.max(np.abs(tr.state("phi") - lm.x0[lm.state_index("phi")]))
        ctx.number(f"{tag}.phi_max_abs_err_rad", float(np.max(np.abs(e_phi))))
        ctx.number(f"{tag}.theta_max_abs_err_rad", float(np.max(np.abs(e_theta))))
        ctx.number(f"{tag}.phi_rms_err_rad", rms(e_phi))
        ctx.number(f"{tag}.phi_max_dev_rad", float(dev_phi))
        rel = float(np.max(np.abs(e_phi)) / dev_phi) if dev_phi else float("nan")
        ctx.number(f"{tag}.phi_rel_err", rel)
        record_completion(ctx, tag, tr, float(P["t_final_s"]))
        valid = ctx.verdict(f"{tag}.linear_valid", "linear_valid", rel)
        errs.append((float(dv), rel, float(dev_phi), valid))
        panels.append(panel([line(tr.t_s, tr.state("phi"), "φ nonlinear (FMU)"),
                             line(tr.t_s, x_lin[:, lm.state_index("phi")], "φ linear", "--")],
                            "t [s]", "φ [rad]", title=f"Δv_φ = {dv:g} V"))
        panels.append(panel([line(tr.t_s, tr.state("theta"), "θ nonlinear (FMU)"),
                             line(tr.t_s, x_lin[:, lm.state_index("theta")], "θ linear", "--")],
                            "t [s]", "θ [rad]", title=f"Δv_φ = {dv:g} V"))
    ctx.figure("linear_vs_nonlinear", "fig.twin.linear_vs_nonlinear", panels, ncols=2, op=lm.label)
    ctx.table("errors", "tab.twin.linear_errors", ("Δv_φ", "max |Δφ|", "max |e_φ| / max |Δφ|"),
              [(dv, round(dev, 6), round(rel, 6)) for dv, rel, dev, _ in errs], units=("V", "rad", "1"))
    if len(errs) >= 2:
        ratio = errs[-1][1] / errs[0][1] if errs[0][1] else float("nan")
        ctx.number("rel_err_ratio_large_small", ratio)
        grows = ctx.verdict("error_grows", "error_grows", ratio)
        ctx.finding("linear.error_grows_with_amplitude" if grows else "linear.error_does_not_grow",
                    dv_small_V=errs[0][0], rel_small=errs[0][1], dv_large_V=errs[-1][0], rel_large=errs[-1][1],
                    valid_small=errs[0][3], valid_large=errs[-1][3],
                    threshold=ctx.spec.criteria["linear_valid"].threshold, error_grows=grows,
                    verdicts=[f"dv{errs[0][0]:g}V.linear_valid", f"dv{errs[-1][0]:g}V.linear_valid", "error_grows"])
    ctx.meta["op_label"] = lm.label
