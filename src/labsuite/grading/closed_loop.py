"""Closed-loop tasks: the grader steps the plant, the sandboxed controller only sees sampled measurements.

The plant is the student's own parameter variant: by default the plant FMU (``labsuite.fmu.ensure_fmu`` of the
assignment's plant and variant, co-simulation, its stiff Radau IIA solver; every parameter set to the student's
value before initialization, the start state set to the test's initial state), stepped with fmpy's
``FMU2Slave`` once per sample with the controls held. With ``plant = "model"`` in the task the CasADi model
is integrated by CVODES instead (``casadi.integrator``, same equations; the two agree to ~1e-6, see the
tests). Two
episodes are run with the same initial deviation ``[design] x0_offset`` from the operating point: a
nominal one without noise (cost J, settling time, overshoot) and a noisy one (stability under process
noise on the disturbance inputs and measurement noise, seeded), both checked against the input limits.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import casadi as ca
import numpy as np

from labsuite.control.blocks import MeasurementNoise, WhiteNoise
from labsuite.control.design import cost_J
from labsuite.grading.sandbox import ControllerFailure, ControllerSession, SandboxLimits

__all__ = ["Trace", "run_closed_loop", "grade_closed_loop"]


@dataclass(frozen=True)
class Trace:
    """One closed-loop episode (sampled at the controller's sample time).

    Parameters
    ----------
    t_s : ndarray, shape (N+1,)
        Sample times in s.
    x : ndarray, shape (N+1, n)
        Plant state (absolute, model units).
    u : ndarray, shape (N, m)
        Controls as commanded by the controller (absolute, V).
    state_names, control_names : tuple of str
        Column names.
    failure : str or None
        Why the episode stopped early (controller failure or divergence).
    """

    t_s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    failure: str | None = None
    failure_kind: str | None = None


class _ModelPlant:
    """The CasADi model integrated by CVODES over one sample with the inputs held."""

    def __init__(self, model, x0: np.ndarray, dt_s: float):
        p = ca.DM(model.p_nominal)
        self.F = ca.integrator("plant", "cvodes", {"x": model.x, "p": model.u, "ode": model.f(model.x, model.u, p)},
                               0.0, dt_s, {"abstol": 1e-9, "reltol": 1e-8})
        self.x = np.asarray(x0, dtype=float)

    def advance(self, t_s: float, u_all: np.ndarray) -> np.ndarray:
        self.x = np.asarray(self.F(x0=self.x, p=u_all)["xf"], dtype=float).ravel()
        return self.x

    def close(self) -> None:
        pass


class _FMUPlant:
    """The plant FMU (FMI 2 co-simulation) with the student's parameters and the test's initial state."""

    def __init__(self, model, spec, x0: np.ndarray, dt_s: float):
        import shutil
        import tempfile

        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        from labsuite.fmu import ensure_fmu

        path = ensure_fmu(spec.plant, fmi_version=2, variant=spec.variant)
        md = read_model_description(str(path))
        self._dir = tempfile.mkdtemp(prefix="labsuite-plant-")
        self._rm = shutil.rmtree
        extract(str(path), self._dir)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        missing = [n for n in (*model.state_names, *model.input_names, *model.parameter_names) if n not in vr]
        if missing:
            from labsuite.errors import GradingError

            raise GradingError(f"plant FMU {path.name} lacks {', '.join(missing)}")
        self.vr_x = [vr[n] for n in model.state_names]
        self.vr_u = [vr[n] for n in model.input_names]
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._dir, modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName="plant")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.setReal([vr[n] for n in model.parameter_names], [float(v) for v in model.p_nominal])
        self.fmu.setReal(self.vr_x, [float(v) for v in x0])
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.dt_s = dt_s

    def advance(self, t_s: float, u_all: np.ndarray) -> np.ndarray:
        self.fmu.setReal(self.vr_u, [float(v) for v in u_all])
        status = self.fmu.doStep(currentCommunicationPoint=t_s, communicationStepSize=self.dt_s)
        if status not in (0, None):
            raise RuntimeError(f"fmi2DoStep returned status {status}")
        return np.array(self.fmu.getReal(self.vr_x), dtype=float)

    def close(self) -> None:
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            self._rm(self._dir, ignore_errors=True)


def make_plant(model, spec, task, x0: np.ndarray, dt_s: float):
    """The plant of a closed-loop task: ``_FMUPlant`` (default) or ``_ModelPlant`` (``plant = "model"``)."""
    if task.option("plant", "fmu") == "model":
        return _ModelPlant(model, x0, dt_s)
    return _FMUPlant(model, spec, x0, dt_s)


def run_closed_loop(session: ControllerSession, ref, spec, task, *, noisy: bool, rng: np.random.Generator,
                    info: dict) -> Trace:
    """Run one episode; a controller failure or divergence ends it early (recorded in the trace)."""
    m = ref.model
    dt = float(task.option("sample_time_s"))
    n_steps = int(round(float(task.option("t_final_s")) / dt))
    measured = list(task.option("measured"))
    ci, di = list(m.control_indices), list(m.disturbance_indices)
    controls = [m.input_names[i] for i in ci]
    x0 = ref["x0"] + ref["dx0"]
    u_op = ref["u0_all"].copy()
    meas_blocks, proc_block = _noise_blocks(m, spec, task, dt) if noisy else ((), None)
    for block, child in zip((*meas_blocks, *([proc_block] if proc_block else [])),
                            rng.spawn(len(meas_blocks) + 1), strict=False):
        block.reset(rng=child, t0_s=0.0)
    plant = make_plant(m, spec, task, x0, dt)
    lim = m.input_limits
    xs, us = [x0], []
    x = x0.copy()
    failure = kind = None
    dx_scale = max(float(np.max(np.abs(ref["dx0"]))), 1e-3)
    # divergence is judged on the angles (states in rad, chosen by unit, not by position in the state vector):
    # rotor speeds and currents swing far in a normal transient
    angles = [i for i, v in enumerate(m.states) if v.unit == "rad"]
    try:
        session.init(info)
        for k in range(n_steps):
            t = k * dt
            y_all = dict(zip(m.state_names, x.tolist(), strict=True))
            y_all.update(zip(m.output_names, m.eval_h(x, u_op).tolist(), strict=True))
            y = {name: float(y_all[name]) for name in measured}
            for block in meas_blocks:
                names = [sig.name for sig in block.inputs]
                y.update(zip(names, map(float, block.step(t, np.array([y[n] for n in names]))), strict=True))
            u_cmd = session.step(t, y)
            u_vec = np.array([u_cmd[c] for c in controls])
            us.append(u_vec)
            u_full = u_op.copy()
            u_full[ci] = [np.clip(v, *lim.get(c, (-np.inf, np.inf))) for c, v in zip(controls, u_vec, strict=True)]
            u_full[di] = proc_block.step(t, np.zeros(0)) if proc_block is not None else 0.0
            try:
                x = plant.advance(t, u_full)
            except RuntimeError:
                failure, kind = f"the plant integration failed at t = {t + dt:.3g} s (diverging state)", "diverged"
                break
            xs.append(x)
            if not np.all(np.isfinite(x)) or np.max(np.abs(x - ref["x0"])[angles]) > 1e3 * dx_scale:
                failure, kind = f"the closed loop diverged at t = {t + dt:.3g} s", "diverged"
                break
    except ControllerFailure as exc:
        failure, kind = str(exc), exc.kind
    finally:
        plant.close()
    t_s = dt * np.arange(len(xs))
    return Trace(t_s, np.array(xs), np.array(us).reshape(-1, len(controls)), m.state_names, tuple(controls),
                 failure, kind)


def _noise_blocks(m, spec, task, dt: float) -> tuple[tuple[MeasurementNoise, ...], WhiteNoise | None]:
    """The noise of the noisy episode as ``labsuite.control.blocks`` noise blocks (the project's conventions).

    Measurement noise on the measured signals: ``[design] V`` on the outputs as the per-sample variance of the
    measurement (``MeasurementNoise`` default ``kind="variance"``, as in the experiments); a task's
    ``measurement_psd`` entry (by name) is an intensity instead (``kind="psd"``: per-sample variance
    ``PSD / dt``) and replaces ``V`` for that signal. Process noise on the disturbance inputs: ``[design] W``
    or the task's ``process_psd`` (by name) as intensities (``WhiteNoise`` ``kind="psd"``).
    """
    units = {v.name: v.unit for v in (*m.states, *m.outputs, *m.inputs)}
    measured = list(task.option("measured"))
    psd = {k: float(v) for k, v in task.option("measurement_psd", {}).items() if k in measured}
    V = spec.design.get("V")
    var = {name: float(V[i, i]) for i, name in enumerate(m.output_names)
           if V is not None and name in measured and name not in psd}
    blocks = tuple(MeasurementNoise([(n, units[n]) for n in table], [table[n] for n in table], sample_time_s=dt,
                                    kind=kind, name=f"measurement_noise_{kind}")
                   for kind, table in (("variance", var), ("psd", psd)) if table)
    dist = [m.input_names[i] for i in m.disturbance_indices]
    W = spec.design.get("W")
    w = np.diag(W).astype(float) if W is not None else np.zeros(len(dist))
    for k, v in task.option("process_psd", {}).items():
        w[dist.index(k)] = float(v)
    proc = WhiteNoise([(n, units[n]) for n in dist], w, sample_time_s=dt, kind="psd", name="process_noise") \
        if dist and np.any(w > 0) else None
    return blocks, proc


def _settling_time(t, e, band):
    outside = np.flatnonzero(np.abs(e) > band)
    if outside.size == 0:
        return 0.0
    if outside[-1] == len(e) - 1:
        return float("inf")
    return float(t[outside[-1] + 1])


def grade_closed_loop(task, ref, spec, submission_controller, *, limits: SandboxLimits, student_id: str,
                      info: dict) -> tuple[float, list[str], dict]:
    """Run both episodes of a closed-loop task and award its checks; returns ``(score, lines, traces)``."""
    if submission_controller is None:
        return 0.0, ["no controller.py or controller.fmu submitted; 0 points for this task"], {}
    m = ref.model
    checks = task.option("checks")
    seed = int(task.option("seed", 0))
    # the noise realization depends on the task's seed and the student (not on the secret)
    rng = np.random.default_rng([seed, int.from_bytes(hashlib.sha256(student_id.encode()).digest()[:8], "little")])
    controls = [m.input_names[i] for i in m.control_indices]
    with ControllerSession(submission_controller, controls=controls, limits=limits, student_id=student_id) as session:
        nominal = run_closed_loop(session, ref, spec, task, noisy=False, rng=rng, info=info)
        noisy = run_closed_loop(session, ref, spec, task, noisy=True, rng=rng, info=info) \
            if nominal.failure is None else None
        stderr = session.stderr_tail()
    traces = {"nominal": nominal} | ({"noisy": noisy} if noisy is not None else {})
    if nominal.failure_kind == "isolation":  # fail closed: the controller was never run
        return 0.0, [nominal.failure], {}
    lines: list[str] = []
    if nominal.failure:
        lines.append(f"nominal episode stopped: {nominal.failure}")
    if noisy is not None and noisy.failure:
        lines.append(f"noisy episode stopped: {noisy.failure}")
    if stderr.strip():
        lines.append("controller output (last lines): " + " | ".join(stderr.strip().splitlines()[-3:]))
    score = 0.0
    dx = nominal.x - ref["x0"]
    complete = nominal.failure is None
    for key, c in checks.items():
        pts = float(c["points"])
        if key == "stable":
            tol = float(c.get("tol", 0.05))
            tr = noisy if noisy is not None else nominal
            ok = complete and tr.failure is None
            if ok:
                tail = tr.x[int(0.8 * len(tr.x)):] - ref["x0"]
                signals = list(c.get("signals", ref["x0_offset_names"]))
                rms = {s: float(np.sqrt(np.mean(tail[:, m.state_names.index(s)] ** 2))) for s in signals}
                worst = max(rms, key=rms.get)
                ok = rms[worst] <= tol
                lines.append(f"stable: RMS deviation over the last 20% of the noisy episode "
                             f"{', '.join(f'{s} {v:.3g}' for s, v in rms.items())} "
                             f"({'<=' if ok else '>'} {tol:g}): {'yes' if ok else 'no'}")
            else:
                lines.append("stable: no (an episode did not complete)")
        elif key == "settling_time":
            s = c["signal"]
            i = m.state_names.index(s)
            band = float(c.get("band", 0.05)) * max(abs(ref["dx0"][i]), 1e-12)
            ts = _settling_time(nominal.t_s, dx[:, i], band) if complete else float("inf")
            ok = ts <= float(c["max_s"])
            lines.append(f"settling time of {s} ({100 * float(c.get('band', 0.05)):g}% band): {ts:.3g} s "
                         f"({'<=' if ok else '>'} {c['max_s']:g} s)")
        elif key == "overshoot":
            s = c["signal"]
            i = m.state_names.index(s)
            d0 = ref["dx0"][i]
            ov = float(max(0.0, np.max(-np.sign(d0) * dx[:, i])) / abs(d0) * 100) if complete and d0 else float("inf")
            settles = complete and _settling_time(nominal.t_s, dx[:, i], 0.05 * abs(d0)) < float("inf")
            ok = settles and ov <= float(c["max_pct"])
            lines.append(f"overshoot of {s}: {ov:.3g} % ({'<=' if ov <= float(c['max_pct']) else '>'} "
                         f"{c['max_pct']:g} %)" + ("" if settles else f", but {s} does not return to the operating "
                                                                    "point: no"))
        elif key == "cost":
            Q, R = spec.design["Q"], spec.design["R"]
            if complete:
                # the guide's index on the sampled trajectory (design layer's cost_J, trapezoid rule as in the
                # experiments); the control commanded at t_k is held, so at t_N it is still the last command
                du = nominal.u - ref["u0"]
                J = cost_J(dx, np.vstack([du, du[-1:]]), Q, R, t_s=nominal.t_s).J
            else:
                J = float("inf")
            ok = J <= (1 + float(c["margin"])) * ref["J"]
            # two digits of J / J*: the cost task (rtol 1e-3) cannot be answered from this line
            star = f"J* = {ref['J']:.4g}" if spec.reveal_expected else f"J / J* = {J / ref['J']:.2g}"
            lines.append(f"cost J = {J:.4g} over {task.option('t_final_s'):g} s; optimum (state feedback) "
                         f"{star}; required J <= {1 + float(c['margin']):g} J*: {'yes' if ok else 'no'}")
        else:  # input_limits
            lim = m.input_limits
            ok = complete and (noisy is None or noisy.failure is None)
            worst = []
            for tr in traces.values():
                for j, cname in enumerate(controls):
                    lo, hi = lim.get(cname, (-np.inf, np.inf))
                    if tr.u.size and (np.min(tr.u[:, j]) < lo or np.max(tr.u[:, j]) > hi):
                        ok = False
                        worst.append(f"{cname} in [{np.min(tr.u[:, j]):.3g}, {np.max(tr.u[:, j]):.3g}] "
                                     f"outside [{lo:g}, {hi:g}]")
            lines.append("input limits respected" if ok else "input limits: " + ("; ".join(worst) or
                                                                                 "an episode did not complete"))
        if ok:
            score += pts
    return score, lines, traces
