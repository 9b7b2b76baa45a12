"""Experiment scenarios -> loop recipes: the experiments' runs on the plant FMU, and the linear responses.

Experiments describe a run as a frozen :class:`TwinRun` / :class:`HeliRun` (the scenario in the experiment's
terms: absolute vectors in the model's order, the designed gains and observer) and get back a :class:`Traj`
(time, true states, applied controls, measurements, estimates) addressed by the model's names. Every run is
a :class:`labsuite.control.recipe.LoopRecipe` (:func:`twin_recipe`, :func:`heli_recipe`) built by
:func:`labsuite.control.recipe.build_loop_simulation`, the one place where labsuite's loops are assembled;
the signals are read from the result by role (``Loop.signals``), never by block name or column.

Linear-model responses (guide §3.2 item 6) are computed here exactly (zero-order-hold matrix
exponential), they are not a co-simulation.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla

__all__ = ["TwinRun", "HeliRun", "Traj", "simulate_linear", "fmu_variants_for", "run_twin", "run_heli",
           "twin_recipe", "heli_recipe", "run_recipe", "RIG_VARIANT", "TWIN_BOUNDS", "HELI_BOUNDS"]

#: Model variant of the virtual rig (guide §3.3): the unmodelled reaction torque is on.
RIG_VARIANT = {"reaction_torque": "on"}
#: Divergence bounds of the experiments' runs (the physical range: the beam over the top, runaway rates).
TWIN_BOUNDS = {"plant.phi": 3.0, "plant.dphi": 100.0, "plant.dtheta": 100.0}
HELI_BOUNDS = {"plant.eps": 10.0, "plant.phi": 10.0, "plant.psi": 100.0}


@dataclass(frozen=True)
class Traj:
    """A sampled run.

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Times ``t0 + k dt`` in s.
    x : ndarray, shape (N, n)
        True plant states (model order, SI units).
    u : ndarray, shape (N, m)
        Control inputs applied to the plant (after saturation), held over ``[t_k, t_k+1)``.
    y : ndarray or None, shape (N, p)
        Measured outputs as the controller saw them (noise, quantization), if any.
    xhat : ndarray or None, shape (N, n)
        Estimated states (absolute, model order), if an estimator ran.
    state_names, control_names, output_names : tuple of str
        Column names.
    status : str
        ``"ok"`` or ``"unstable"`` (the run stopped early; arrays end there).
    meta : mapping
        Simulator metadata (FMU hash, step, seeds).
    extra : mapping
        Further named signals (e.g. the delayed PI's integral states, the applied disturbance).
    """

    t_s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    y: np.ndarray | None
    xhat: np.ndarray | None
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    output_names: tuple[str, ...]
    status: str = "ok"
    meta: Mapping[str, Any] = field(default_factory=dict)
    extra: Mapping[str, np.ndarray] = field(default_factory=dict)

    def state(self, name: str) -> np.ndarray:
        """Samples of state ``name``."""
        return self.x[:, self.state_names.index(name)]

    def est(self, name: str) -> np.ndarray:
        """Samples of the estimate of state ``name``."""
        if self.xhat is None:
            raise ValueError("this run has no estimator")
        return self.xhat[:, self.state_names.index(name)]

    def control(self, name: str) -> np.ndarray:
        """Samples of control input ``name``."""
        return self.u[:, self.control_names.index(name)]


@dataclass(frozen=True)
class TwinRun:
    """One Twin Rotor run on the plant FMU.

    Parameters
    ----------
    t_final_s, dt_s : float
        Duration and master step in s.
    x_init : tuple of float
        Absolute initial plant state (model order).
    controller : {"open", "state_feedback", "lqg"}
        Open loop (``u_steps``; with ``K`` given, plus the feedback term ``-K (x - x_op)``, e.g. a yaw
        hold during step tests), ``u = u_op - K (x - x_op)`` on the true state, or on the estimate.
    u_steps : tuple of (t_s, mapping)
        Open loop: from ``t_s`` on, the given controls (absolute, V); before the first step ``u_op``.
    K, x_op, u_op : arrays
        Feedback gain and operating point (``u_op`` controls only).
    observer : mapping or None
        ``{"A","B","C","D","L"}`` of the continuous estimator on deviations; with ``"open"`` it only
        estimates (guide §3.2 item 8), with ``"lqg"`` it feeds the LQR.
    xhat_init : tuple of float or None
        Initial absolute estimate (default ``x_op``).
    ctrl_dt_s : float
        Controller/estimator sample time (multiple of ``dt_s``).
    W, V : arrays or None
        Noise drawn every ``ctrl_dt_s`` and held (the convention of ``labsuite.control.blocks``):
        ``W`` is the intensity (PSD) of the process noise on the disturbance torques, (N.m)^2 s, drawn
        with per-sample variance ``W / ctrl_dt_s`` (the same integrated effect as continuous white noise of
        intensity ``W``: what the continuous Kalman design assumes); ``V`` is the per-sample variance of the
        measurement noise on the angles, rad^2 (the sensor's precision, as the guide describes ``V``).
    quant_rad : float or None
        Encoder quantization step of both angles.
    saturate : bool
        Clip the controls to the plant's input limits.
    ref_steps : tuple of (t_s, mapping)
        Reference changes: from ``t_s`` on, the set-point of the named angles (absolute rad); the
        operating point is shifted accordingly (guide §3.3 item 6).
    variant : mapping or None
        Plant variant of the FMU (e.g. the rig's reaction torque).
    parameters : mapping
        FMU parameter start values (the true plant: parameter mismatch).
    seed : int
        Seed of the run's noise generators.
    Ki : array or None
        Integral gain on the measured outputs (``labsuite.control.design.lqi``): the controller is then
        ``IntegralStateFeedback`` (``u = u0 - K (x - x_ref) - Ki int (y - r) dt``, anti-windup); with
        ``ref_steps`` every output gets a reference.
    aw_time_s : float or None
        Anti-windup tracking time constant of the integral controller (None: off).
    ref_weight : float
        Set-point weight of the integral controller's proportional path (see ``IntegralStateFeedback``).

    An ``observer`` may also carry ``"extra_states"`` (names of augmented estimator states, e.g. the
    input-disturbance estimates of ``kalman_disturbance``), ``"extra_units"`` and ``"K_extra"`` (the
    controller's gain on them, ``u = u0 - K dxhat - K_extra dhat``).
    """

    t_final_s: float
    dt_s: float
    x_init: tuple[float, ...]
    controller: str = "open"
    u_steps: tuple[tuple[float, Mapping[str, float]], ...] = ()
    K: Any = None
    x_op: Any = None
    u_op: Any = None
    observer: Mapping[str, Any] | None = None
    xhat_init: tuple[float, ...] | None = None
    ctrl_dt_s: float = 0.01
    W: Any = None
    V: Any = None
    quant_rad: float | None = None
    saturate: bool = False
    ref_steps: tuple[tuple[float, Mapping[str, float]], ...] = ()
    variant: Mapping[str, str] | None = None
    parameters: Mapping[str, float] = field(default_factory=dict)
    seed: int = 0
    Ki: Any = None
    aw_time_s: float | None = 1.0
    ref_weight: float = 1.0


@dataclass(frozen=True)
class HeliRun:
    """One 3-DOF helicopter run with the delayed PI law (15) on the plant FMU.

    Parameters
    ----------
    t_final_s, dt_s : float
        Duration and master step in s.
    x_init : tuple of float
        Absolute initial state (model order).
    K0, K1 : ndarray, shape (2, 8)
        Gains of ``u = u_trim + K0 z(t) + K1 z(t - h)``, ``z = [x, int y]``.
    h_s : float
        Delay in s (a multiple of ``dt_s``).
    u_trim : tuple of float
        Trim voltages ``(V_f, V_t)``.
    sweep : mapping or None
        Frequency sweep ``{"G": amplitude rad/s2, "T_rec_s", "omega_min_rad_s", "omega_max_rad_s",
        "q1", "q2", "intervals_s": [[t1, t2], [t3, t4], [t5, inf]]}`` on the three accelerations.
    quant : bool
        Encoder quantization of the measured angles.
    saturate : bool
        Clip the voltages to the plant's limits.
    seed : int
        Seed (no noise by default; recorded).
    """

    t_final_s: float
    dt_s: float
    x_init: tuple[float, ...]
    K0: Any
    K1: Any
    h_s: float
    u_trim: tuple[float, float]
    sweep: Mapping[str, Any] | None = None
    quant: bool = False
    saturate: bool = True
    seed: int = 0


def simulate_linear(A: np.ndarray, B: np.ndarray, dx_init: np.ndarray, t_s: np.ndarray, du: np.ndarray
                    ) -> np.ndarray:
    """Exact response of ``dx' = A dx + B du`` with ``du`` held constant over each sample interval.

    Parameters
    ----------
    A, B : ndarray
        Linear model.
    dx_init : ndarray, shape (n,)
        Initial deviation.
    t_s : ndarray, shape (N,)
        Uniform sample times in s.
    du : ndarray, shape (N, m)
        Input deviation at each sample (held until the next).

    Returns
    -------
    ndarray, shape (N, n)
    """
    n, m = B.shape
    dt = float(t_s[1] - t_s[0])
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * dt
    M[:n, n:] = B * dt
    E = sla.expm(M)
    Ad, Bd = E[:n, :n], E[:n, n:]
    out = np.empty((len(t_s), n))
    x = np.asarray(dx_init, float).copy()
    for k in range(len(t_s)):
        out[k] = x
        x = Ad @ x + Bd @ du[k]
    return out


def fmu_variants_for(spec) -> dict[str, Any]:
    """Label -> plant variant of every FMU an experiment uses (for the cache key)."""
    out: dict[str, Any] = {"plant": spec.variant}
    if spec.kind.startswith("twin.rig"):
        base = spec.variant if isinstance(spec.variant, Mapping) else ({"preset": spec.variant}
                                                                        if spec.variant else {})
        out["rig"] = dict(base) | RIG_VARIANT
    return out


def _overrides(model) -> dict[str, float]:
    """The model's parameter values that differ from the nominal ones (a spec's ``parameters``)."""
    return {q.name: float(model.parameter_values[q.name]) for q in model.parameters
            if float(model.parameter_values[q.name]) != float(q.value)}


def _by_name(names, values) -> dict[str, float] | None:
    return None if values is None else {k: float(v) for k, v in zip(names, values, strict=True)}


def _steps_of(name: str, initial: float | None, steps) -> list[tuple[float, float]]:
    pts = [] if initial is None else [(-float("inf"), float(initial))]
    return pts + [(float(t), float(vals[name])) for t, vals in steps if name in vals]


def twin_recipe(model, run: TwinRun):
    """The loop recipe of a Twin Rotor scenario (see :class:`TwinRun`).

    ``"open"`` is the recipe's ``open-loop`` (with ``K``: the hold term), ``"state_feedback"`` ``lqr`` on the
    true state (``lqi`` with ``Ki``), ``"lqg"`` the same on the estimate; an observer with ``"open"`` or
    ``"state_feedback"`` runs alongside (``estimator = "kalman-monitor"``). The observer is named by how it derives
    from the run's model (``"linearization"``, ``"input-disturbance"``) when its matrices are exactly those, and
    given as matrices otherwise (the design's model need not be the plant's: the virtual rig).
    """
    from labsuite.control.recipe import LoopRecipe, derived_observer

    states, outs = model.state_names, model.output_names
    cnames = [model.inputs[i].name for i in model.control_indices]
    if run.controller not in ("open", "state_feedback", "lqg"):
        from labsuite.errors import InputError

        raise InputError(f"TwinRun: controller = {run.controller!r}: expected 'open', 'state_feedback' or 'lqg'")
    if run.controller == "lqg" and run.observer is None:
        from labsuite.errors import InputError

        raise InputError("TwinRun: controller 'lqg' needs an observer")
    kw: dict[str, Any] = {}
    x_op = None if run.x_op is None else np.asarray(run.x_op, float)
    if run.controller == "open":
        kind = "open-loop"
        kw["u_steps"] = {c: _steps_of(c, None, run.u_steps) for c in cnames
                         if any(c in vals for _, vals in run.u_steps)}
        if run.K is not None:
            kw["K"] = np.asarray(run.K, float)
        estimator = "kalman-monitor" if run.observer is not None else None
    else:
        kind = "lqi" if run.Ki is not None else ("lqg" if run.controller == "lqg" else "lqr")
        kw["K"] = np.asarray(run.K, float)
        estimator = ("kalman" if run.controller == "lqg" else
                     "kalman-monitor" if run.observer is not None else "true-state")
        if run.Ki is not None:
            kw |= {"Ki": np.asarray(run.Ki, float), "ref_weight": float(run.ref_weight)}
            if run.ref_steps:
                kw["references"] = {o: _steps_of(o, x_op[states.index(o)], run.ref_steps) for o in outs}
        elif run.ref_steps:
            refs = sorted({k for _, vals in run.ref_steps for k in vals})
            kw["references"] = {k: _steps_of(k, x_op[states.index(k)], run.ref_steps) for k in refs}
    if run.observer is not None:
        ob = run.observer
        kw |= {"observer": "matrices", "L": np.asarray(ob["L"], float),
               **{f"observer_{k}": np.asarray(ob[k], float) for k in "ABCD"},
               "extra_states": tuple(ob.get("extra_states", ())), "extra_units": tuple(ob.get("extra_units", ()))}
        if ob.get("extra_states") and kind in ("lqr", "lqg") and estimator == "kalman":
            kw["K_extra"] = np.asarray(ob["K_extra"], float)
        if run.xhat_init is not None:
            kw["xhat0"] = _by_name(states, run.xhat_init)
    recipe = LoopRecipe(plant=model.name, variant=dict(model.variant), parameters=_overrides(model),
                      true_parameters=dict(run.parameters), initial_state=_by_name(states, run.x_init),
                      controller=kind, estimator=estimator, x_op=_by_name(states, run.x_op),
                      u_op=_by_name(cnames, run.u_op), aw_time_s=run.aw_time_s, saturate=bool(run.saturate),
                      sample_time_s=float(run.ctrl_dt_s), process_noise=run.W is not None,
                      measurement_noise=run.V is not None, W=None if run.W is None else np.asarray(run.W, float),
                      V=None if run.V is None else np.asarray(run.V, float), quantize=bool(run.quant_rad),
                      quant_rad=float(run.quant_rad) if run.quant_rad else None, seed=int(run.seed),
                      dt_s=float(run.dt_s), t_final_s=float(run.t_final_s), divergence_bounds=TWIN_BOUNDS, **kw)
    return derived_observer(recipe, model)  # the observer by reference when it is the run's model's


def heli_recipe(model, run: HeliRun):
    """The loop recipe of a helicopter scenario (see :class:`HeliRun`): the delayed PI law with the given
    gains at ``x = 0``, ``u = u_trim``, sampled at the master step, angles from the encoders with ``quant``."""
    from labsuite.control.recipe import LoopRecipe

    states = model.state_names
    cnames = [model.inputs[i].name for i in model.control_indices]
    sweep = None
    if run.sweep is not None:
        sw = run.sweep
        sweep = {"amplitude": float(sw["G"]), "intervals": [[float(v) for v in iv] for iv in sw["intervals_s"]],
                 "T_rec_s": float(sw["T_rec_s"]), "omega_min_rad_s": float(sw["omega_min_rad_s"]),
                 "omega_max_rad_s": float(sw["omega_max_rad_s"]), "q1": float(sw["q1"]), "q2": float(sw["q2"])}
    return LoopRecipe(plant=model.name, variant=dict(model.variant), parameters=_overrides(model),
                      initial_state=_by_name(states, run.x_init), controller="delayed-pi",
                      K0=np.asarray(run.K0, float), K1=np.asarray(run.K1, float), delay_s=float(run.h_s),
                      x_op=dict.fromkeys(states, 0.0), u_op=_by_name(cnames, run.u_trim),
                      saturate=bool(run.saturate), sample_time_s=float(run.dt_s), process_noise=False,
                      measurement_noise=False, quantize=bool(run.quant), sweep=sweep, seed=int(run.seed),
                      dt_s=float(run.dt_s), t_final_s=float(run.t_final_s), divergence_bounds=HELI_BOUNDS)


def run_recipe(model, recipe, *, engine_in_meta: bool = True) -> Traj:
    """Build and run a recipe (``model`` is its plant) and read the :class:`Traj` by the loop's signal roles.

    A run that fails with a non-finite value keeps its partial result (more than two samples) as the trajectory.
    """
    from labsuite.control.recipe import build_loop_simulation
    from labsuite.errors import SimulationError

    loop = build_loop_simulation(recipe, model=model)
    try:
        res = loop.run()
    except SimulationError as exc:
        if exc.partial is None or len(exc.partial.time_s) <= 2:
            raise
        res = exc.partial
    sig = loop.signals
    states, outs = model.state_names, model.output_names
    cnames = tuple(model.inputs[i].name for i in model.control_indices)
    x = np.column_stack([res[sig[f"x.{s}"]] for s in states])
    u = np.column_stack([res[sig[f"u.{c}"]] for c in cnames])
    y = np.column_stack([res[sig[f"y.{o}"]] for o in outs])
    has_est = f"xhat.{states[0]}" in sig
    xhat = np.column_stack([res[sig[f"xhat.{s}"]] for s in states]) if has_est else None
    extra: dict[str, np.ndarray] = {}
    if has_est:
        extra |= {f"{s}_hat": np.asarray(res[sig[f"xhat.{s}"]]) for s in _extra_states(sig, states)}
    extra |= {f"int_{o}": np.asarray(res[sig[f"int.{o}"]]) for o in outs if f"int.{o}" in sig}
    if recipe.sweep is not None:
        extra |= {k[2:]: np.asarray(res[v]) for k, v in sig.items() if k.startswith("d.")}
    plant = loop.simulation.blocks["plant"]
    meta = {"fmu_sha256": plant.sha256, "fmu": plant.path.name, "dt_s": recipe.dt_s, "status": res.status,
            "message": res.message, "seed": recipe.seed}
    if engine_in_meta:
        meta["engine"] = res.metadata.get("engine")
    return Traj(t_s=np.asarray(res.time_s), x=x, u=u, y=y, xhat=xhat, state_names=states, control_names=cnames,
                output_names=tuple(outs), status=res.status, meta=meta, extra=extra)


def _extra_states(signals, states) -> list[str]:
    """The estimator's states beyond the plant's, from a loop's signal roles."""
    return [k[5:] for k in signals if k.startswith("xhat.") and k[5:] not in states]


def run_twin(model, run: TwinRun) -> Traj:
    """Run a Twin Rotor scenario on the plant FMU (its :func:`twin_recipe`)."""
    return run_recipe(model, twin_recipe(model, run))


def run_heli(model, run: HeliRun) -> Traj:
    """Run a helicopter scenario on the plant FMU (its :func:`heli_recipe`)."""
    return run_recipe(model, heli_recipe(model, run), engine_in_meta=False)


def steps_to_array(t_s: np.ndarray, names: Sequence[str], base: np.ndarray,
                   steps: Sequence[tuple[float, Mapping[str, float]]]) -> np.ndarray:
    """Piecewise-constant signal: ``base`` then, from each step time on, the given named values."""
    out = np.tile(np.asarray(base, float), (len(t_s), 1))
    for t0, values in sorted(steps, key=lambda s: s[0]):
        k = t_s >= t0 - 1e-12
        for name, v in values.items():
            out[k, list(names).index(name)] = v
    return out
