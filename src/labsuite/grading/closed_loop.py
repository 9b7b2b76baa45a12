"""Closed-loop tasks: the loop recipe builds the loop, the sandboxed controller only sees sampled measurements.

Every episode is a :class:`~labsuite.control.recipe.LoopRecipe` built by
:func:`~labsuite.control.recipe.build_loop_simulation` (the one place where labsuite assembles closed loops):
the plant is the assignment's plant FMU (``labsuite.fmu.ensure_fmu`` of its plant and variant, FMI 2
co-simulation with its stiff Radau IIA solver) with every parameter set to the student's value and every state
to the test's initial state as FMU start values, stepped by the master once per sample (``dt_s`` =
``sample_time_s``) with the controls held. The student's controller is the recipe's ``controller = "block"``:
:class:`SandboxedController`, a labsuite block that forwards each sample's measurements to the
:class:`~labsuite.grading.sandbox.ControllerSession` (the bubblewrap sandbox) and returns its controls,
clipped to the input limits (``saturate = true``: the amplifier) while the commanded values are recorded as
``controller.<control>_cmd``. ``plant = "model"`` in a task puts the CasADi model integrated by CVODES in the
plant FMU's place (the builder's ``plant_block``: :class:`CasadiPlant`, same names and wiring; the two agree to
~1e-6, see the tests): the recipe has no plant option other than an FMU, and the FMU's model-exchange interface
integrated by the master (``interface = "me"``) is 5 to 20 times slower here, too slow for the session's wall-time
budget.

Two episodes start at the same initial deviation ``[design] x0_offset`` from the operating point: a nominal one
without noise (cost J, settling time, overshoot) and a noisy one (the recipe's process noise on the
disturbance inputs and measurement noise on the plant outputs, seeded by the task's seed and the student), both
checked against the input limits. The metrics are computed from the :class:`~labsuite.cosim.SimResult`'s
signals by name (``plant.<state>``, ``controller.<control>_cmd``).
"""

from __future__ import annotations

import hashlib
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from labsuite.control.blocks import MeasurementNoise
from labsuite.control.design import cost_J
from labsuite.control.recipe import LoopRecipe, build_loop_simulation
from labsuite.cosim import Block, ContinuousBlock, Signal
from labsuite.errors import GradingError, InputError, SimulationError
from labsuite.grading.sandbox import ControllerFailure, ControllerSession, SandboxLimits

__all__ = ["Trace", "SandboxedController", "CasadiPlant", "episode_recipe", "run_closed_loop", "grade_closed_loop"]

#: A divergence bound that never triggers (the recipe's bounds must be finite numbers): signals the grader does
#: not judge by size (rotor speeds, currents, the commanded controls: an out-of-range command costs the
#: input-limit points, it does not end the episode).
_NO_BOUND = sys.float_info.max


@dataclass(frozen=True)
class Trace:
    """One closed-loop episode (sampled at the controller's sample time), read from the SimResult by name.

    Parameters
    ----------
    t_s : ndarray, shape (N+1,)
        Sample times in s (``k * sample_time_s``).
    x : ndarray, shape (N+1, n)
        Plant state (absolute, model units): ``plant.<state>``.
    u : ndarray, shape (N+1, m)
        Controls as commanded by the controller (absolute, V): ``controller.<control>_cmd``; the command at
        ``t_k`` is held over ``[t_k, t_k+1)``, and at the final time ``t_N`` of a complete episode it is the
        held last command (the controller is not asked again: nothing would act on a new one).
    state_names, control_names : tuple of str
        Column names.
    failure : str or None
        Why the episode stopped early (controller failure or divergence); the trace then ends at the last
        complete sample.
    failure_kind : str or None
        ``"diverged"`` or the :class:`~labsuite.grading.sandbox.ControllerFailure` kind.
    result : SimResult or None
        The master's result (complete, or the partial one of a failed episode), recording its recipe.
    """

    t_s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    failure: str | None = None
    failure_kind: str | None = None
    result: Any = None


class SandboxedController(Block):
    """The student's sandboxed controller as a labsuite block (the recipe's ``controller = "block"``).

    At each sample hit it sends the sampled measurements ``(t_s, y)`` to the
    :class:`~labsuite.grading.sandbox.ControllerSession` and returns the controls it replies, clipped to the
    input limits when ``saturate`` (the amplifier), followed by the commanded values (``<control>_cmd``).
    A :class:`~labsuite.grading.sandbox.ControllerFailure` (timeout, crash, protocol violation, error) propagates:
    the master ends the run with a :class:`~labsuite.errors.SimulationError` holding the partial result.

    Parameters
    ----------
    session : ControllerSession
        The running sandbox (one per task; a new ``Controller(info)`` per episode: :meth:`reset` calls
        ``session.init(info)``).
    measured : sequence of (str, str)
        ``(name, unit)`` of the measured signals (plant outputs, wired by the recipe after its measurement noise,
        or plant states).
    controls : sequence of (str, str)
        ``(name, unit)`` of the plant's controls.
    sample_time_s : float
        Sample time in s.
    t_final_s : float
        Final time of the episode in s: at ``t_final_s`` the held command is returned without asking the
        controller (it would act over no interval).
    info : dict
        What ``Controller(info)`` receives.
    input_limits : mapping of str to (float, float)
        Control limits (model units).
    saturate : bool
        Clip the controls to ``input_limits`` before they reach the plant.
    state_noise : MeasurementNoise, optional
        Measurement noise on measured signals that are plant states but not plant outputs (the recipe's
        measurement noise covers the outputs only); drawn from this block's own generator.
    name : str
        Block name.
    """

    def __init__(self, session: ControllerSession, *, measured, controls, sample_time_s: float, t_final_s: float,
                 info: dict, input_limits, saturate: bool = True, state_noise: MeasurementNoise | None = None,
                 name: str = "controller"):
        self.name = name
        self.session = session
        self.inputs = tuple(Signal(n, u, "sampled measurement sent to the sandboxed controller") for n, u in measured)
        self.outputs = (tuple(Signal(c, u, "control applied to the plant (clipped to the input limits)")
                              for c, u in controls)
                        + tuple(Signal(f"{c}_cmd", u, "control commanded by the sandboxed controller")
                                for c, u in controls))
        self.sample_time_s = float(sample_time_s)
        self.feedthrough = None  # u(t_k) is computed from y(t_k)
        self._names = [s.name for s in self.inputs]
        self._controls = [c for c, _ in controls]
        self._n_samples = int(round(float(t_final_s) / self.sample_time_s))
        self._info = info
        lim = [input_limits.get(c, (-np.inf, np.inf)) for c in self._controls]
        self._lo = np.array([a for a, _ in lim], dtype=float)
        self._hi = np.array([b for _, b in lim], dtype=float)
        self._saturate = bool(saturate)
        self._noise = state_noise
        self._noise_idx = ([self._names.index(s.name) for s in state_noise.inputs] if state_noise is not None
                           else [])
        self._y = np.zeros(len(self.outputs))

    def reset(self, *, rng: np.random.Generator, t0_s: float) -> None:
        """A new ``Controller(info)`` in the sandbox; the state noise takes this block's generator."""
        self._t0 = float(t0_s)
        self._y = np.zeros(len(self.outputs))
        if self._noise is not None:
            self._noise.reset(rng=rng, t0_s=t0_s)
        self.session.init(self._info)
        return None

    def step(self, t_s: float, u: np.ndarray) -> np.ndarray:
        """Send ``(t_s, y)``; return ``[clipped controls, commanded controls]``."""
        if round((t_s - self._t0) / self.sample_time_s) >= self._n_samples:
            return self._y.copy()  # t_final: hold the last command
        v = np.array(u, dtype=float)
        if self._noise is not None:
            v[self._noise_idx] = self._noise.step(t_s, v[self._noise_idx])
        reply = self.session.step(t_s, dict(zip(self._names, map(float, v), strict=True)))
        cmd = np.array([reply[c] for c in self._controls], dtype=float)
        applied = np.clip(cmd, self._lo, self._hi) if self._saturate else cmd
        self._y = np.concatenate([applied, cmd])
        return self._y.copy()

    def parameters(self) -> dict[str, Any]:
        """What the result metadata records about the controller (never the student's code)."""
        return {"measured": list(self._names), "controls": list(self._controls), "saturate": self._saturate,
                "state_noise": self._noise.parameters() if self._noise is not None else None}


class CasadiPlant(ContinuousBlock):
    """The plant model integrated by CVODES over each master step with the inputs held (``plant = "model"``).

    A stand-in for the recipe's plant FMU block with the same signals: its outputs are the FMU block's (plant
    outputs and states, by name), its inputs the FMU's (controls and disturbances; an input the loop does not
    drive is 0, as the disturbances of the nominal episode).

    Parameters
    ----------
    model : PlantModel
        The plant with the student's parameters (its ``p_nominal``).
    x0 : ndarray
        Initial state (absolute, model units).
    like : FMUBlock
        The recipe's plant block whose signals this block takes.
    dt_s : float
        Master step in s (the integrator's horizon).
    name : str
        Block name (the recipe's ``"plant"``).
    """

    #: What the result's metadata records as its plant.
    description = "the CasADi model integrated by CVODES (plant = 'model')"

    def __init__(self, model, *, x0: np.ndarray, like, dt_s: float, name: str = "plant"):
        import casadi as ca

        self.name = name
        self.inputs, self.outputs = tuple(like.inputs), tuple(like.outputs)
        self._model, self._x0 = model, np.asarray(x0, dtype=float).copy()
        self._F = ca.integrator("plant", "cvodes", {"x": model.x, "p": model.u,
                                                    "ode": model.f(model.x, model.u, ca.DM(model.p_nominal))},
                                0.0, float(dt_s), {"abstol": 1e-9, "reltol": 1e-8})
        problems = [f"plant model {model.name} has no state or output '{s.name}'" for s in self.outputs
                    if s.name not in model.state_names and s.name not in model.output_names]
        problems += [f"plant model {model.name} has no input '{s.name}'" for s in self.inputs
                     if s.name not in model.input_names]
        if problems:
            raise GradingError("; ".join(problems))

    def open(self, *, t0_s: float, t_final_s: float, wired_inputs) -> None:
        """Start at ``x0``; ``wired_inputs`` is the order of the input buffer."""
        names = self._model.input_names
        self._wired = np.array([names.index(n) for n in wired_inputs], dtype=np.intp)
        self._x = self._x0.copy()
        self._u_all = np.zeros(len(names))

    def bind(self, u: np.ndarray, y: np.ndarray) -> None:
        """The master's input buffer and this block's slice of the bus."""
        self._u, self._y = u, y

    def read_outputs(self, t_s: float) -> np.ndarray:
        """Outputs (states and plant outputs, by name) at the current state."""
        m = self._model
        self._u_all[self._wired] = self._u
        h = dict(zip(m.output_names, m.eval_h(self._x, self._u_all).tolist(), strict=True))
        x = dict(zip(m.state_names, self._x.tolist(), strict=True))
        self._y[:] = [x[s.name] if s.name in x else h[s.name] for s in self.outputs]
        return self._y

    def advance(self, t_s: float, dt_s: float) -> None:
        """One CVODES integration over ``[t_s, t_s + dt_s]`` with the inputs held."""
        self._u_all[self._wired] = self._u
        try:
            self._x = np.asarray(self._F(x0=self._x, p=self._u_all)["xf"], dtype=float).ravel()
        except RuntimeError as exc:
            raise SimulationError(f"CVODES failed on the plant model at t = {t_s:.6g} s: {exc}", time_s=t_s,
                                  block=self.name) from None
        self.read_outputs(t_s + dt_s)

    def parameters(self) -> dict[str, Any]:
        """The integrator (recorded in the result's metadata)."""
        return {"integrator": "cvodes", "abstol": 1e-9, "reltol": 1e-8, "model": self._model.name}


def _episode_seed(task, student_id: str) -> int:
    """The recipe's seed: the task's seed and the student (not the secret), as one 64-bit integer."""
    h = int.from_bytes(hashlib.sha256(student_id.encode()).digest()[:8], "little")
    return int(np.random.SeedSequence([int(task.option("seed", 0)), h]).generate_state(1, np.uint64)[0])


def _noise(m, spec, task, dt: float) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """The noisy episode's intensities in the recipe's conventions.

    Returns ``(W, V, state_psd)``: ``W`` the process-noise intensities (PSD) on the disturbance inputs (``[design]
    W``, or the task's ``process_psd`` by name); ``V`` the per-sample measurement variances of the plant outputs
    (``[design] V`` for a measured output, or a task's ``measurement_psd`` entry as ``PSD / dt``; zero for an
    output that is not measured); ``state_psd`` the ``measurement_psd`` entries of measured states that are not
    outputs (drawn by :class:`SandboxedController`).
    """
    measured = list(task.option("measured"))
    psd = {k: float(v) for k, v in task.option("measurement_psd", {}).items() if k in measured}
    Vd = spec.design.get("V")
    V = np.zeros(len(m.output_names))
    for i, name in enumerate(m.output_names):
        if name in psd:
            V[i] = psd[name] / dt
        elif Vd is not None and name in measured:
            V[i] = float(Vd[i, i])
    dist = [m.input_names[i] for i in m.disturbance_indices]
    Wd = spec.design.get("W")
    W = np.diag(Wd).astype(float) if Wd is not None else np.zeros(len(dist))
    for k, v in task.option("process_psd", {}).items():
        W[dist.index(k)] = float(v)
    state_psd = {k: v for k, v in psd.items() if k not in m.output_names}
    return W, V, state_psd


def episode_recipe(spec, task, ref, *, noisy: bool, student_id: str) -> LoopRecipe:
    """The loop recipe of one episode of a closed-loop task (``controller = "block"``).

    Parameters
    ----------
    spec : AssignmentSpec
        The assignment (plant, variant, operating point, ``[design]`` noise).
    task : TaskSpec
        The closed-loop task (``sample_time_s``, ``t_final_s``, ``measured``, ``seed``, noise options,
        ``plant``).
    ref : Reference
        The student's reference (model with the student's parameters, ``x0``, ``dx0``).
    noisy : bool
        The noisy episode (process and measurement noise) or the nominal one.
    student_id : str
        Seeds the noise (with the task's seed).

    Returns
    -------
    LoopRecipe
    """
    from labsuite.fmu import ensure_fmu

    m = ref.model
    dt = float(task.option("sample_time_s"))
    W, V, _ = _noise(m, spec, task, dt)
    x0 = ref["x0"] + ref["dx0"]
    dx_scale = max(float(np.max(np.abs(ref["dx0"]))), 1e-3)
    # divergence is judged on the angles (states in rad, chosen by unit, not by position in the state vector):
    # rotor speeds and currents swing far in a normal transient. |x| > |x0| + 1e3 max|dx0| (the master's bounds
    # are on |signal|; at the shipped operating points the angles are 0, so this is |x - x0| > 1e3 max|dx0|)
    bounds = {f"plant.{v.name}": (abs(float(x0v)) + 1e3 * dx_scale if v.unit == "rad" else _NO_BOUND)
              for v, x0v in zip(m.states, ref["x0"], strict=True)}
    for i in m.control_indices:
        c = m.input_names[i]
        bounds |= {f"controller.{c}": _NO_BOUND, f"controller.{c}_cmd": _NO_BOUND}
    return LoopRecipe(
        plant=m.name, variant=spec.variant, parameters=dict(ref.parameters),
        plant_fmu=str(ensure_fmu(spec.plant, fmi_version=2, variant=spec.variant)), fmi_version=2,
        interface="cs",
        initial_state={s: float(v) for s, v in zip(m.state_names, x0, strict=True)},
        start_values={k: float(v) for k, v in m.parameter_values.items()},
        operating_point=dict(spec.operating_point), controller="block", saturate=True,
        sample_time_s=dt, dt_s=dt, t_final_s=float(task.option("t_final_s")),
        process_noise=bool(noisy and np.any(W > 0)), measurement_noise=bool(noisy and np.any(V > 0)),
        W=W.tolist() if W.size else None, V=V.tolist(), seed=_episode_seed(task, student_id), engine="python",
        divergence_bounds=bounds)


def _first_exceeding(res, bounds: dict[str, float]) -> float | None:
    """Time of the first recorded sample with a signal beyond its divergence bound (or not finite), else None."""
    if res is None or len(res.time_s) == 0:
        return None
    bad = np.zeros(len(res.time_s), dtype=bool)
    for key, b in bounds.items():
        if key in res.signals:
            bad |= ~(np.abs(res[key]) <= b)
    return float(res.time_s[np.argmax(bad)]) if bad.any() else None


def _controller_failure(exc: BaseException) -> ControllerFailure | None:
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, ControllerFailure):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def run_closed_loop(session: ControllerSession, ref, spec, task, *, noisy: bool, student_id: str,
                    info: dict) -> Trace:
    """Run one episode from its recipe; a controller failure or divergence ends it early (recorded in the trace).

    Raises
    ------
    GradingError
        The loop could not be built (an assignment or installation problem, not the student's).
    """
    m = ref.model
    recipe = episode_recipe(spec, task, ref, noisy=noisy, student_id=student_id)
    dt = float(recipe.dt_s)
    measured = list(task.option("measured"))
    units = {v.name: v.unit for v in (*m.states, *m.outputs)}
    controls = [(m.input_names[i], m.inputs[i].unit) for i in m.control_indices]
    state_noise = None
    _, _, state_psd = _noise(m, spec, task, dt)
    if noisy and state_psd:
        state_noise = MeasurementNoise([(n, units[n]) for n in state_psd], list(state_psd.values()),
                                       sample_time_s=dt, kind="psd", name="state_noise")
    block = SandboxedController(session, measured=[(n, units[n]) for n in measured], controls=controls,
                                sample_time_s=dt, t_final_s=recipe.t_final_s, info=info,
                                input_limits=m.input_limits, saturate=recipe.saturate, state_noise=state_noise)
    swap = None
    if task.option("plant", "fmu") == "model":  # the same loop with the CasADi model as its plant
        def swap(fmu_block):
            return CasadiPlant(m, x0=ref["x0"] + ref["dx0"], like=fmu_block, dt_s=dt)
    try:
        loop = build_loop_simulation(recipe, model=m, controller_block=block, plant_block=swap)
    except InputError as exc:
        raise GradingError(f"closed-loop task '{task.id}': the loop recipe does not build: {exc}") from None
    sim = loop.simulation
    bounds = {k: v for k, v in recipe.divergence_bounds.items() if v < _NO_BOUND}
    failure = kind = None
    try:
        res = sim.run(t_final_s=recipe.t_final_s, seed=recipe.seed, engine=recipe.engine)
        if res.status == "unstable":
            failure, kind = f"the closed loop diverged at t = {res.time_s[-1]:.3g} s", "diverged"
    except SimulationError as exc:
        res = exc.partial
        cause = _controller_failure(exc)
        t_div = _first_exceeding(res, bounds)
        t_fail = exc.time_s if exc.time_s is not None else float("inf")
        if t_div is not None and t_div <= t_fail:  # the loop had diverged before anything failed
            failure, kind = f"the closed loop diverged at t = {t_div:.3g} s", "diverged"
        elif cause is not None:
            failure, kind = str(cause), cause.kind
        elif exc.signal is not None:  # a non-finite value (the master names its signal): the state ran away
            failure, kind = f"the closed loop diverged at t = {t_fail:.3g} s", "diverged"
        elif exc.block == "plant":
            failure, kind = (f"the plant integration failed at t = {t_fail + dt:.3g} s (diverging state)",
                             "diverged")
        else:  # not the student's controller and not the plant: the grader's own failure
            raise GradingError(f"closed-loop task '{task.id}': {exc}") from exc
    n_rows = 0 if res is None else len(res.time_s)
    t_s = res.time_s if n_rows else np.zeros(0)
    x = np.column_stack([res[f"plant.{s}"] for s in m.state_names]) if n_rows else np.zeros((0, len(m.states)))
    u = (np.column_stack([res[f"controller.{c}_cmd"] for c, _ in controls]) if n_rows
         else np.zeros((0, len(controls))))
    return Trace(t_s, x, u, m.state_names, tuple(c for c, _ in controls), failure, kind, res)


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
    controls = [m.input_names[i] for i in m.control_indices]
    with ControllerSession(submission_controller, controls=controls, limits=limits, student_id=student_id) as session:
        if session.refused is not None:  # fail closed (isolation) or a refused native FMU: nothing is run
            nominal, noisy = Trace(np.zeros(0), np.zeros((0, len(m.states))), np.zeros((0, len(controls))),
                                   m.state_names, tuple(controls), str(session.refused), session.refused.kind), None
        else:
            nominal = run_closed_loop(session, ref, spec, task, noisy=False, student_id=student_id, info=info)
            noisy = run_closed_loop(session, ref, spec, task, noisy=True, student_id=student_id, info=info) \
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
                J = cost_J(dx, nominal.u - ref["u0"], Q, R, t_s=nominal.t_s).J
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
