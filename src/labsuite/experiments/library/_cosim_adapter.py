"""Builds the co-simulations of :class:`TwinRun` / :class:`HeliRun` from ``labsuite.cosim`` and
``labsuite.control.blocks``, runs them and converts the :class:`SimResult` into a :class:`Traj`."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from labsuite.experiments.library._common import require
from labsuite.experiments.library._sim import HeliRun, Traj, TwinRun

__all__ = ["fmu_path", "run_twin_cosim", "run_heli_cosim", "W_KIND", "V_KIND"]

#: Noise convention of the simulations, the same as ``labsuite.control.blocks`` and the continuous Kalman
#: design: the process noise ``W`` is an intensity (PSD), drawn as per-sample variance ``W / ctrl_dt_s``;
#: the measurement noise ``V`` is the per-sample variance (the sensor's precision).
W_KIND = "psd"
V_KIND = "variance"


@lru_cache(maxsize=16)
def _fmu_for(name: str, variant_key: str, fmi_version: int) -> str:
    import json

    from labsuite.models.registry import get_plant

    variant = json.loads(variant_key)
    model = get_plant(name, variant=variant)
    try:
        from labsuite.fmu import ensure_fmu
    except ImportError:
        ensure_fmu = None
    if ensure_fmu is None:
        from labsuite.experiments.library._common import MissingAPIError

        raise MissingAPIError("the plant FMU is needed, but labsuite.fmu.ensure_fmu is not available yet")
    return str(ensure_fmu(model, fmi_version=fmi_version))


def fmu_path(model, *, fmi_version: int = 2) -> Path:
    """The plant FMU of ``model``'s variant (built and cached by ``labsuite.fmu.ensure_fmu``).

    Parameters that differ from the nominal values are not baked in: they are set as FMU start values.
    """
    import json

    return Path(_fmu_for(model.name, json.dumps(dict(model.variant), sort_keys=True), fmi_version))


def _simulate(blocks, wires, *, dt_s: float, t_final_s: float, seed: int, bounds):
    Simulation, = require("labsuite.cosim", ["Simulation"], purpose="co-simulation")
    from labsuite.errors import SimulationError

    sim = Simulation(blocks, wires, dt_s=dt_s, divergence_bounds=bounds)
    try:
        return sim.run(t_final_s=t_final_s, seed=int(seed))
    except SimulationError as exc:
        if exc.partial is not None and len(exc.partial.time_s) > 2:
            return exc.partial
        raise


def _plant_block(model, run_parameters, x_init):
    FMUBlock, = require("labsuite.cosim", ["FMUBlock"], purpose="co-simulation")
    start = {n: float(v) for n, v in zip(model.state_names, x_init, strict=True)}
    nominal = model.parameter_values
    for k, v in dict(run_parameters).items():
        start[k] = float(v)
    for k, v in nominal.items():  # the model's own (possibly overridden) values
        start.setdefault(k, float(v))
    return FMUBlock(fmu_path(model), name="plant", start_values=start)


def run_twin_cosim(model, run: TwinRun) -> Traj:
    """Run a Twin Rotor scenario; see :class:`TwinRun`."""
    (StateFeedback,) = require("labsuite.control.blocks.feedback", ["StateFeedback"], purpose="LQR block")
    (KalmanFilter,) = require("labsuite.control.blocks.kalman", ["KalmanFilter"], purpose="Kalman block")
    Reference, WhiteNoise, MeasurementNoise, Quantizer, Sum, Saturation = require(
        "labsuite.control.blocks.sources",
        ["Reference", "WhiteNoise", "MeasurementNoise", "Quantizer", "Sum", "Saturation"], purpose="signal blocks")
    states = model.state_names
    sunits = [v.unit for v in model.states]
    ci = list(model.control_indices)
    controls = [model.inputs[i].name for i in ci]
    cunits = [model.inputs[i].unit for i in ci]
    outs = model.output_names
    ounits = [v.unit for v in model.outputs]
    dist = [model.inputs[i].name for i in model.disturbance_indices]
    plant = _plant_block(model, run.parameters, run.x_init)
    blocks: list = [plant]
    wires: list[str] = []
    u_src = {}
    # measurement chain plant -> noise -> encoder
    y_src = {o: f"plant.{o}" for o in outs}
    if run.V is not None:
        blocks.append(MeasurementNoise(list(zip(outs, ounits, strict=True)), np.asarray(run.V, float),
                                       sample_time_s=run.ctrl_dt_s, kind=V_KIND, name="meas_noise"))
        wires += [f"{y_src[o]} -> meas_noise.{o}" for o in outs]
        y_src = {o: f"meas_noise.{o}" for o in outs}
    if run.quant_rad:
        blocks.append(Quantizer({o: (u, float(run.quant_rad)) for o, u in zip(outs, ounits, strict=True)},
                                name="encoder"))
        wires += [f"{y_src[o]} -> encoder.{o}" for o in outs]
        y_src = {o: f"encoder.{o}" for o in outs}
    if run.W is not None:
        blocks.append(WhiteNoise([(d, model.inputs[model.index("inputs", d)].unit) for d in dist],
                                 np.asarray(run.W, float), sample_time_s=run.ctrl_dt_s, kind=W_KIND,
                                 name="proc_noise"))
        wires += [f"proc_noise.{d} -> plant.{d}" for d in dist]
    if run.controller == "open":
        base = np.asarray(run.u_op, float)
        table = {}
        for j, c in enumerate(controls):
            pts = [(-np.inf, float(base[j]))]
            pts += [(float(t), float(vals[c])) for t, vals in run.u_steps if c in vals]
            table[c] = (cunits[j], pts)
        blocks.append(Reference(table, name="u_open"))
        u_src = {c: f"u_open.{c}" for c in controls}
        if run.K is not None:  # open-loop steps plus a feedback term (e.g. a yaw hold during step tests)
            fb = StateFeedback(np.asarray(run.K, float), state_names=states, state_units=sunits,
                               control_names=controls, control_units=cunits, x0=np.asarray(run.x_op, float),
                               u0=np.zeros(len(controls)), name="hold", sample_time_s=run.ctrl_dt_s)
            blocks.append(fb)
            wires += [f"plant.{s} -> hold.{s}" for s in states]
            sig = list(zip(controls, cunits, strict=True))
            blocks.append(Sum(sig, n_terms=2, name="u_sum"))
            wires += [f"u_open.{c} -> u_sum.{c}_1" for c in controls] + [f"hold.{c} -> u_sum.{c}_2" for c in controls]
            u_src = {c: f"u_sum.{c}" for c in controls}
            if run.saturate:
                lim = model.input_limits
                blocks.append(Saturation({c: (u, *lim[c]) for c, u in sig if c in lim}, name="u_sat"))
                wires += [f"u_sum.{c} -> u_sat.{c}" for c in controls if c in lim]
                u_src.update({c: f"u_sat.{c}" for c in controls if c in lim})
    else:
        limits = model.input_limits if run.saturate else None
        refs = tuple(sorted({k for _, vals in run.ref_steps for k in vals}))
        extra = tuple(run.observer.get("extra_states", ())) if run.observer is not None else ()
        if run.Ki is not None:
            from labsuite.control.blocks.integral import IntegralStateFeedback

            if refs:
                refs = tuple(outs)
            lqr = IntegralStateFeedback(np.asarray(run.K, float), np.asarray(run.Ki, float), state_names=states,
                                        state_units=sunits, output_names=outs, output_units=ounits,
                                        control_names=controls, control_units=cunits,
                                        x0=np.asarray(run.x_op, float), u0=np.asarray(run.u_op, float),
                                        sample_time_s=run.ctrl_dt_s, limits=limits, aw_time_s=run.aw_time_s,
                                        references=bool(refs), ref_weight=float(run.ref_weight), name="lqr")
            wires += [f"{y_src[o]} -> lqr.y_{o}" for o in outs]
        elif extra and run.controller == "lqg":
            K_ext = np.hstack([np.asarray(run.K, float), np.asarray(run.observer["K_extra"], float)])
            lqr = StateFeedback(K_ext, state_names=(*states, *extra),
                                state_units=(*sunits, *run.observer["extra_units"]), control_names=controls,
                                control_units=cunits, x0=np.r_[np.asarray(run.x_op, float), np.zeros(len(extra))],
                                u0=np.asarray(run.u_op, float), name="lqr", sample_time_s=run.ctrl_dt_s,
                                limits=limits, reference_states=refs)
        else:
            lqr = StateFeedback(np.asarray(run.K, float), state_names=states, state_units=sunits,
                                control_names=controls, control_units=cunits, x0=np.asarray(run.x_op, float),
                                u0=np.asarray(run.u_op, float), name="lqr", sample_time_s=run.ctrl_dt_s,
                                limits=limits, reference_states=refs)
        blocks.append(lqr)
        u_src = {c: f"lqr.{c}" for c in controls}
        if refs:
            x_op = np.asarray(run.x_op, float)
            table = {}
            for r in refs:
                pts = [(-np.inf, float(x_op[states.index(r)]))]
                pts += [(float(t), float(vals[r])) for t, vals in run.ref_steps if r in vals]
                table[f"ref_{r}"] = (sunits[states.index(r)], pts)
            blocks.append(Reference(table, name="ref"))
            wires += [f"ref.ref_{r} -> lqr.ref_{r}" for r in refs]
    if run.observer is not None:
        ob = run.observer
        x_op = np.asarray(run.x_op, float)
        y0 = model.eval_h(x_op, _u_all(model, run.u_op))
        extra = tuple(ob.get("extra_states", ()))
        xh0 = np.asarray(run.xhat_init if run.xhat_init is not None else x_op, float)
        kf = KalmanFilter(ob["A"], ob["B"], ob["C"], ob["D"], x0=np.r_[x_op, np.zeros(len(extra))],
                          u0=np.asarray(run.u_op, float), y0=y0, state_names=(*states, *extra),
                          state_units=(*sunits, *ob.get("extra_units", ())), control_names=controls,
                          control_units=cunits, output_names=outs, output_units=ounits,
                          sample_time_s=run.ctrl_dt_s, L=ob["L"], xhat0=np.r_[xh0, np.zeros(len(extra))],
                          mode="continuous", name="kalman")
        blocks.append(kf)
        wires += [f"{u_src[c]} -> kalman.u_{c}" for c in controls]
        wires += [f"{y_src[o]} -> kalman.y_{o}" for o in outs]
    if run.controller == "state_feedback":
        wires += [f"plant.{s} -> lqr.{s}" for s in states]
    elif run.controller == "lqg":
        if run.observer is None:
            from labsuite.errors import InputError

            raise InputError("TwinRun: controller 'lqg' needs an observer")
        wires += [f"kalman.{s}_hat -> lqr.{s}" for s in states]
        if run.observer.get("extra_states") and run.Ki is None:
            wires += [f"kalman.{s}_hat -> lqr.{s}" for s in run.observer["extra_states"]]
    wires += [f"{u_src[c]} -> plant.{c}" for c in controls]
    bounds = {"plant.phi": 3.0, "plant.dphi": 100.0, "plant.dtheta": 100.0}
    res = _simulate(blocks, wires, dt_s=run.dt_s, t_final_s=run.t_final_s, seed=run.seed, bounds=bounds)
    x = np.column_stack([res[f"plant.{s}"] for s in states])
    u = np.column_stack([res[u_src[c]] for c in controls])
    y = np.column_stack([res[y_src[o]] for o in outs])
    xhat = np.column_stack([res[f"kalman.{s}_hat"] for s in states]) if run.observer is not None else None
    extra_sig = {}
    if run.observer is not None:
        extra_sig |= {f"{s}_hat": np.asarray(res[f"kalman.{s}_hat"]) for s in run.observer.get("extra_states", ())}
    if run.Ki is not None and run.controller != "open":
        extra_sig |= {f"int_{o}": np.asarray(res[f"lqr.int_{o}"]) for o in outs}
    meta = {"fmu_sha256": plant.sha256, "fmu": plant.path.name, "dt_s": run.dt_s, "status": res.status,
            "message": res.message, "seed": run.seed, "engine": res.metadata.get("engine")}
    return Traj(t_s=np.asarray(res.time_s), x=x, u=u, y=y, xhat=xhat, state_names=states,
                control_names=tuple(controls), output_names=outs, status=res.status, meta=meta, extra=extra_sig)


def _u_all(model, u_controls) -> np.ndarray:
    u = np.zeros(len(model.inputs))
    for j, i in enumerate(model.control_indices):
        u[i] = float(u_controls[j])
    return u


def run_heli_cosim(model, run: HeliRun) -> Traj:
    """Run the helicopter with the delayed PI law; see :class:`HeliRun`."""
    (DelayedPI,) = require("labsuite.control.blocks.feedback", ["DelayedPI"], purpose="delayed PI block")
    FrequencySweep, Quantizer = require("labsuite.control.blocks.sources", ["FrequencySweep", "Quantizer"],
                                        purpose="disturbance blocks")
    from labsuite.models.base import OperatingPoint
    from labsuite.models.helicopter import ENCODER_RESOLUTION_RAD

    states = model.state_names
    sunits = [v.unit for v in model.states]
    ci = list(model.control_indices)
    controls = [model.inputs[i].name for i in ci]
    outs = model.output_names
    plant = _plant_block(model, {}, run.x_init)
    op = OperatingPoint(np.zeros(len(states)), _u_all(model, run.u_trim), "trim")
    pi = DelayedPI.from_model(model, run.K0, run.K1, op, delay_s=run.h_s, sample_time_s=run.dt_s, name="pi",
                              saturate=run.saturate)
    blocks: list = [plant, pi]
    x_src = {s: f"plant.{s}" for s in states}
    if run.quant:
        angles = [s for s in states if s in ENCODER_RESOLUTION_RAD]
        blocks.append(Quantizer({s: (sunits[states.index(s)], ENCODER_RESOLUTION_RAD[s]) for s in angles},
                                name="encoder"))
        wires = [f"plant.{s} -> encoder.{s}" for s in angles]
        x_src.update({s: f"encoder.{s}" for s in angles})
    else:
        wires = []
    wires += [f"{x_src[s]} -> pi.{s}" for s in states]
    wires += [f"{x_src[o]} -> pi.y_{o}" for o in outs]
    wires += [f"pi.{c} -> plant.{c}" for c in controls]
    if run.sweep is not None:
        sw = run.sweep
        dist = [model.inputs[i] for i in model.disturbance_indices]
        blocks.append(FrequencySweep([(d.name, d.unit) for d in dist], amplitude=float(sw["G"]),
                                     intervals=[tuple(iv) for iv in sw["intervals_s"]], T_rec_s=float(sw["T_rec_s"]),
                                     omega_min_rad_s=float(sw["omega_min_rad_s"]),
                                     omega_max_rad_s=float(sw["omega_max_rad_s"]), q1=float(sw["q1"]),
                                     q2=float(sw["q2"]), name="sweep"))
        wires += [f"sweep.{d.name} -> plant.{d.name}" for d in dist]
    bounds = {"plant.eps": 10.0, "plant.phi": 10.0, "plant.psi": 100.0}
    res = _simulate(blocks, wires, dt_s=run.dt_s, t_final_s=run.t_final_s, seed=run.seed, bounds=bounds)
    x = np.column_stack([res[f"plant.{s}"] for s in states])
    u = np.column_stack([res[f"pi.{c}"] for c in controls])
    extra = {f"int_{o}": np.asarray(res[f"pi.int_{o}"]) for o in outs}
    if run.sweep is not None:
        for i in model.disturbance_indices:
            extra[model.inputs[i].name] = np.asarray(res[f"sweep.{model.inputs[i].name}"])
    y = np.column_stack([res[x_src[o]] for o in outs])
    meta = {"fmu_sha256": plant.sha256, "fmu": plant.path.name, "dt_s": run.dt_s, "status": res.status,
            "message": res.message, "seed": run.seed}
    return Traj(t_s=np.asarray(res.time_s), x=x, u=u, y=y, xhat=None, state_names=states,
                control_names=tuple(controls), output_names=tuple(outs), status=res.status, meta=meta,
                extra=extra)
