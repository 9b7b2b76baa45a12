"""Simulation adapter: experiment scenarios -> the co-simulation layer (plant FMU + control blocks).

Experiments describe a run as a frozen :class:`TwinRun` / :class:`HeliRun` and get back a
:class:`Traj` (time, true states, applied controls, measurements, estimates) addressed by the
model's names. The runs themselves are built from ``labsuite.cosim`` (fixed-step master, FMU block)
and ``labsuite.control.blocks`` (LQR/Kalman/LQG/delayed PI, noise, quantizer, saturation,
frequency-sweep disturbance); when those layers are missing the run raises
:class:`~labsuite.experiments.library._common.MissingAPIError` and the experiment fails cleanly.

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
           "RIG_VARIANT"]

#: Model variant of the virtual rig (guide §3.3): the unmodelled reaction torque is on.
RIG_VARIANT = {"reaction_torque": "on"}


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


def run_twin(model, run: TwinRun) -> Traj:
    """Run a Twin Rotor scenario on the plant FMU through ``labsuite.cosim``."""
    from labsuite.experiments.library._cosim_adapter import run_twin_cosim

    return run_twin_cosim(model, run)


def run_heli(model, run: HeliRun) -> Traj:
    """Run a helicopter scenario on the plant FMU through ``labsuite.cosim``."""
    from labsuite.experiments.library._cosim_adapter import run_heli_cosim

    return run_heli_cosim(model, run)


def steps_to_array(t_s: np.ndarray, names: Sequence[str], base: np.ndarray,
                   steps: Sequence[tuple[float, Mapping[str, float]]]) -> np.ndarray:
    """Piecewise-constant signal: ``base`` then, from each step time on, the given named values."""
    out = np.tile(np.asarray(base, float), (len(t_s), 1))
    for t0, values in sorted(steps, key=lambda s: s[0]):
        k = t_s >= t0 - 1e-12
        for name, v in values.items():
            out[k, list(names).index(name)] = v
    return out
