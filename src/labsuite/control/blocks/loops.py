"""Standard closed loops (open loop, LQR, LQG, delayed PI) assembled from the runtime blocks.

:func:`build_loop` is what ``labsuite simulate`` runs; it is also the Python API with the same power
(every block is available for hand-wired loops too, see docs/cosim.md).

Wiring of the LQG loop (names as recorded in the result)::

    pnoise.tau_d_* -> plant.tau_d_*                   process noise (W, PSD) on the torque equations
    plant.<outputs> -> meas.<outputs>                 measurement noise (V, per-sample variance)
    meas.<outputs> [-> encoder.<outputs>] -> kalman.y_<outputs>
    lqr.<controls> -> kalman.u_<controls>             (held value from the previous sample)
    kalman.<state>_hat -> lqr.<state>
    lqr.<controls> -> plant.<controls>                (saturated at model.input_limits)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labsuite.control.blocks.feedback import DelayedPI, StateFeedback
from labsuite.control.blocks.kalman import KalmanFilter
from labsuite.control.blocks.sources import FrequencySweep, MeasurementNoise, Quantizer, Sum, WhiteNoise
from labsuite.cosim import FMUBlock, SimResult, Simulation
from labsuite.errors import InputError

__all__ = ["CONTROLLERS", "Loop", "build_loop", "default_weights", "GUIDE_W", "GUIDE_V", "DEFAULT_MAX_STEPS",
           "max_steps"]

CONTROLLERS = ("open-loop", "lqr", "lqg", "delayed-pi")

#: Bound on the master steps of one run given by a user (``labsuite simulate``, a spec's t_final_s / dt_s):
#: every step is recorded in memory (about 100 bytes a step for these loops, so 2e6 steps ~ 200 MB), and a
#: typo like ``--t-final-s 1e7`` would otherwise try to allocate hundreds of GiB.
DEFAULT_MAX_STEPS = 2_000_000


def max_steps() -> int:
    """The step bound: ``$LABSUITE_MAX_STEPS`` when set (a positive integer), else :data:`DEFAULT_MAX_STEPS`.

    Raises
    ------
    InputError
        ``LABSUITE_MAX_STEPS`` is not a positive integer.
    """
    import os

    text = os.environ.get("LABSUITE_MAX_STEPS", "").strip()
    if not text:
        return DEFAULT_MAX_STEPS
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise InputError(f"LABSUITE_MAX_STEPS = {text!r}: expected a positive integer (master steps)")
    return value

#: The guide's noise intensities (§3.2 item 7): torque disturbances (N.m)^2 s and angle noise rad^2.
GUIDE_W = np.diag([1.3e-6, 1.7e-6])
GUIDE_V = np.diag([8.6e-4, 3.0e-4])


def default_weights(model) -> dict[str, np.ndarray]:
    """Default Q, R, W, V for a plant (documented choices, see docs/cosim.md).

    Twin Rotor: ``Q = diag(100, 1, 100, 1, 1e-4 x 4)`` on ``[phi, dphi, theta, dtheta, w, i]``,
    ``R = I``; the guide's W and V. Helicopter: ``Q = diag(100, 10, 100, 1, 1, 1)``, ``R = I``;
    ``W = (1e-4)^2 I`` on the three acceleration disturbances and ``V`` the encoder quantization
    variance ``q^2 / 12`` (labsuite assumptions: the paper gives no noise model).
    """
    if model.name == "twin-rotor":
        return {"Q": np.diag([100.0, 1.0, 100.0, 1.0, 1e-4, 1e-4, 1e-4, 1e-4]), "R": np.eye(2),
                "W": GUIDE_W.copy(), "V": GUIDE_V.copy()}
    n, nd, p = len(model.states), len(model.disturbance_indices), len(model.outputs)
    Q = np.eye(n)
    if model.name == "helicopter-3dof":
        from labsuite.models.helicopter import ENCODER_RESOLUTION_RAD

        Q = np.diag([100.0, 10.0, 100.0, 1.0, 1.0, 1.0])
        V = np.diag([ENCODER_RESOLUTION_RAD[o] ** 2 / 12 for o in model.output_names])
    else:
        V = 1e-6 * np.eye(p)
    return {"Q": Q, "R": np.eye(len(model.control_indices)), "W": 1e-8 * np.eye(nd), "V": V}


@dataclass(frozen=True)
class Loop:
    """A ready-to-run closed loop.

    Parameters
    ----------
    simulation : Simulation
        The wired master.
    controller : str
        One of :data:`CONTROLLERS`.
    designs : mapping
        The design results used (``"lqr"``: LQRDesign, ``"kalman"``: KalmanDesign).
    """

    simulation: Simulation
    controller: str
    designs: Mapping[str, Any] = field(default_factory=dict)

    def run(self, *, t_final_s: float, seed: int | None = 0, engine: str = "auto") -> SimResult:
        """Run the loop (see :meth:`Simulation.run`)."""
        return self.simulation.run(t_final_s=t_final_s, seed=seed, engine=engine)


def build_loop(model, fmu_path: str | Path, *, controller: str = "lqg", dt_s: float = 1e-3,
               sample_time_s: float | None = None, initial_state: Mapping[str, float] | None = None,
               Q=None, R=None, W=None, V=None, process_noise: bool = True, measurement_noise: bool = True,
               quantize: bool = False, xhat0: Mapping[str, float] | None = None, kalman_mode: str = "continuous",
               K0=None, K1=None, delay_s: float | None = None, sweep: Mapping[str, Any] | None = None,
               saturate: bool = True, interface: str = "auto", divergence_bounds: Mapping[str, float] | None = None,
               fmu_start_values: Mapping[str, float] | None = None,
               references: Mapping[str, Sequence[tuple[float, float]]] | None = None,
               operating_point: Mapping[str, float] | None = None) -> Loop:
    """Assemble a standard closed loop around a plant FMU.

    Parameters
    ----------
    model : PlantModel
        The plant (names, units, linearization, limits); the FMU must have the same variable names.
    fmu_path : str or Path
        Plant FMU (e.g. from :func:`labsuite.fmu.ensure_fmu`).
    controller : {"open-loop", "lqr", "lqg", "delayed-pi"}
        ``lqr`` feeds back the FMU's true states, ``lqg`` the Kalman estimate, ``delayed-pi`` is the
        paper's law (15) on the true states and the measured outputs, ``open-loop`` holds ``u0``.
    dt_s : float
        Master step in s.
    sample_time_s : float, optional
        Controller/estimator/noise sample time (default ``dt_s``; delayed PI: the paper's 0.01 s if
        it is a multiple of ``dt_s``).
    initial_state : mapping, optional
        Initial plant states by name (absolute; others start at the operating point), e.g.
        ``{"phi": 0.3}``.
    Q, R, W, V : array_like, optional
        Design weights and noise intensities (default :func:`default_weights`).
    process_noise, measurement_noise, quantize : bool
        Add seeded process noise on the disturbance inputs, measurement noise, encoder
        quantization (helicopter resolutions of the paper).
    xhat0 : mapping, optional
        Initial Kalman estimate by state name (default: the operating point).
    kalman_mode : {"continuous", "discrete"}
        See :class:`~labsuite.control.blocks.KalmanFilter`.
    K0, K1, delay_s : optional
        Delayed-PI gains and delay. Defaults: the helicopter's printed gains with ``h = 0.01`` s; for the
        Twin Rotor (any variant) the mu-minimizing LMI design on the reduced model at the guide's design
        point ``phi0 = 0.2 rad`` (:func:`labsuite.control.design.twin_delay.design_twin_delayed_pi`, sigma =
        0.2 1/s, h = 0.01 s), with the loop's operating point moved there (the plant starts where its FMU
        starts unless ``initial_state`` says otherwise, so from hover the law first steers to phi0).
    sweep : mapping, optional
        Add the paper's frequency-sweep disturbance: keyword arguments of
        :class:`~labsuite.control.blocks.FrequencySweep` (e.g. ``{"intervals": [(5, 10)]}``), applied
        to every disturbance input.
    saturate : bool
        Apply ``model.input_limits``.
    interface : {"auto", "cs", "me"}
        FMU interface.
    divergence_bounds : mapping, optional
        Per-signal bounds for the instability verdict (default: 2 rad on every plant angle output).
    fmu_start_values : mapping, optional
        Extra FMU start values (parameters).
    references : mapping of str to sequence of (float, float), optional
        LQR/LQG state references, ``{"phi": [(0.0, 0.0), (5.0, 0.1)]}`` (absolute values from each
        time on); the other states keep ``x0`` as reference.
    operating_point : mapping, optional
        Operating-point keywords of the loop (e.g. ``{"phi0_rad": 0.2}``; default: the model's default
        operating point, or the Twin Rotor delayed PI's design point).

    Returns
    -------
    Loop
    """
    from labsuite.control.design import kalman, linearize, lqr

    problems: list[str] = []
    if controller not in CONTROLLERS:
        from labsuite.errors import suggest

        problems.append(f"controller '{controller}' is unknown{suggest(controller, CONTROLLERS)}; "
                        f"expected one of {', '.join(CONTROLLERS)}")
    if kalman_mode not in ("continuous", "discrete"):
        problems.append(f"kalman_mode = {kalman_mode!r}: expected 'continuous' or 'discrete'")
    for key in (initial_state or {}):
        if key not in model.state_names:
            from labsuite.errors import suggest

            problems.append(f"initial_state: unknown state '{key}'{suggest(key, model.state_names)}")
    for key in (xhat0 or {}):
        if key not in model.state_names:
            from labsuite.errors import suggest

            problems.append(f"xhat0: unknown state '{key}'{suggest(key, model.state_names)}")
    for key in (references or {}):
        if key not in model.state_names:
            from labsuite.errors import suggest

            problems.append(f"references: unknown state '{key}'{suggest(key, model.state_names)}")
    if references and controller not in ("lqr", "lqg"):
        problems.append(f"references are used by the lqr and lqg controllers, not '{controller}'")
    if controller == "delayed-pi" and K0 is None and model.name not in ("helicopter-3dof", "twin-rotor"):
        problems.append(f"controller 'delayed-pi': default gains exist for helicopter-3dof (the paper's) and "
                        f"twin-rotor (designed); pass K0 and K1 for {model.name}")
    if problems:
        raise InputError(problems)
    twin_pi = None
    if controller == "delayed-pi" and K0 is None and model.name == "twin-rotor":
        from labsuite.control.design.twin_delay import H_S, PHI0_RAD, design_twin_delayed_pi

        phi0 = float(dict(operating_point or {}).get("phi0_rad", PHI0_RAD))
        twin_pi = design_twin_delayed_pi(phi0_rad=phi0, h_s=H_S if delay_s is None else float(delay_s),
                                         variant=dict(model.variant), parameters=dict(model.parameter_values))
        K0, K1 = twin_pi.gains_for(model.state_names)
        operating_point = {"phi0_rad": phi0, **dict(operating_point or {})}
    op = (model.default_operating_point() if operating_point is None
          else model.operating_point(**dict(operating_point)))
    weights = default_weights(model)
    Q = weights["Q"] if Q is None else np.asarray(Q, float)
    R = weights["R"] if R is None else np.asarray(R, float)
    W = weights["W"] if W is None else np.asarray(W, float)
    V = weights["V"] if V is None else np.asarray(V, float)
    if controller == "delayed-pi" and sample_time_s is None:
        r = 0.01 / dt_s
        sample_time_s = 0.01 if abs(r - round(r)) < 1e-9 and r >= 1 else dt_s
    Ts = float(dt_s if sample_time_s is None else sample_time_s)
    start = dict(fmu_start_values or {})
    start.update({k: float(v) for k, v in (initial_state or {}).items()})
    plant = FMUBlock(fmu_path, name="plant", start_values=start, interface=interface)
    missing = [n for n in (*model.state_names, *model.input_names) if n not in
               {s.name for s in (*plant.outputs, *plant.inputs)}]
    if missing:
        raise InputError(f"FMU '{Path(fmu_path).name}' lacks the model's variables {missing} (states must be "
                         "exposed for state feedback)")
    blocks: list[Any] = [plant]
    wires: list[str] = []
    designs: dict[str, Any] = {}
    ci = list(model.control_indices)
    controls = [model.inputs[i] for i in ci]
    dist = [model.inputs[i] for i in model.disturbance_indices]
    outs = list(model.outputs)
    lin = linearize(model, op)

    # disturbances: process noise and/or sweep into the FMU's disturbance inputs
    sources = []
    if process_noise and dist:
        blocks.append(WhiteNoise([(d.name, d.unit) for d in dist], W, sample_time_s=Ts, kind="psd", name="pnoise"))
        sources.append("pnoise")
    if sweep is not None and dist:
        blocks.append(FrequencySweep([(d.name, d.unit) for d in dist], name="sweep", **dict(sweep)))
        sources.append("sweep")
    if len(sources) == 1:
        wires += [f"{sources[0]}.{d.name} -> plant.{d.name}" for d in dist]
    elif len(sources) == 2:
        blocks.append(Sum([(d.name, d.unit) for d in dist], n_terms=2, name="dist"))
        for j, s in enumerate(sources, start=1):
            wires += [f"{s}.{d.name} -> dist.{d.name}_{j}" for d in dist]
        wires += [f"dist.{d.name} -> plant.{d.name}" for d in dist]

    # measurement chain
    meas = "plant"
    if measurement_noise and controller in ("lqg", "delayed-pi"):
        blocks.append(MeasurementNoise([(o.name, o.unit) for o in outs], V, sample_time_s=Ts, name="meas"))
        wires += [f"plant.{o.name} -> meas.{o.name}" for o in outs]
        meas = "meas"
    if quantize and controller in ("lqg", "delayed-pi"):
        res = _encoder_resolutions(model)
        blocks.append(Quantizer({o.name: (o.unit, res[o.name]) for o in outs}, name="encoder"))
        wires += [f"{meas}.{o.name} -> encoder.{o.name}" for o in outs]
        meas = "encoder"

    if controller == "open-loop":
        from labsuite.control.blocks.sources import Reference

        blocks.append(Reference({c.name: (c.unit, [(-np.inf, float(op.u0[i]))]) for c, i in zip(controls, ci,
                                                                                             strict=True)},
                                name="u0"))
        wires += [f"u0.{c.name} -> plant.{c.name}" for c in controls]
    elif controller in ("lqr", "lqg"):
        design = lqr(lin.A, lin.B, Q, R)
        designs["lqr"] = design
        refs = dict(references or {})
        fb = StateFeedback.from_model(model, design.K, op, name="lqr", sample_time_s=Ts, saturate=saturate,
                                      reference_states=tuple(refs))
        blocks.append(fb)
        if refs:
            from labsuite.control.blocks.sources import Reference

            units = {v.name: v.unit for v in model.states}
            blocks.append(Reference({f"{k}_ref": (units[k], list(v)) for k, v in refs.items()}, name="ref"))
            wires += [f"ref.{k}_ref -> lqr.ref_{k}" for k in refs]
        wires += [f"lqr.{c.name} -> plant.{c.name}" for c in controls]
        if controller == "lqr":
            wires += [f"plant.{s} -> lqr.{s}" for s in model.state_names]
        else:
            kd = kalman(lin.A, lin.C, lin.G, W, V, H=lin.H)
            designs["kalman"] = kd
            x_init = op.x0.copy()
            for k, v in (xhat0 or {}).items():
                x_init[model.state_names.index(k)] = float(v)
            kf = KalmanFilter.from_model(model, lin, op, sample_time_s=Ts, L=kd.L, W=W, V=V, xhat0=x_init,
                                         mode=kalman_mode, name="kalman")
            blocks.append(kf)
            wires += [f"{meas}.{o.name} -> kalman.y_{o.name}" for o in outs]
            wires += [f"lqr.{c.name} -> kalman.u_{c.name}" for c in controls]
            wires += [f"kalman.{s}_hat -> lqr.{s}" for s in model.state_names]
    else:  # delayed-pi
        if K0 is None:
            from labsuite.models.helicopter import PAPER_K0, PAPER_K1

            K0, K1 = PAPER_K0, PAPER_K1
        h = 0.01 if delay_s is None else float(delay_s)
        pi = DelayedPI.from_model(model, K0, K1, op, delay_s=h, sample_time_s=Ts, saturate=saturate)
        designs["delayed_pi"] = {"K0": np.asarray(K0).tolist(), "K1": np.asarray(K1).tolist(), "delay_s": h}
        if twin_pi is not None:
            designs["twin_delay"] = twin_pi
        blocks.append(pi)
        wires += [f"plant.{s} -> delayed_pi.{s}" for s in model.state_names]
        wires += [f"{meas}.{o.name} -> delayed_pi.y_{o.name}" for o in outs]
        wires += [f"delayed_pi.{c.name} -> plant.{c.name}" for c in controls]
    bounds = {f"plant.{o.name}": 2.0 for o in outs if o.unit == "rad"} if divergence_bounds is None else \
        dict(divergence_bounds)
    sim = Simulation(blocks, wires, dt_s=dt_s, divergence_bounds=bounds)
    return Loop(sim, controller, designs)


def _encoder_resolutions(model) -> dict[str, float]:
    if model.name == "helicopter-3dof":
        from labsuite.models.helicopter import ENCODER_RESOLUTION_RAD

        return dict(ENCODER_RESOLUTION_RAD)
    # The guide gives no encoder for the Twin Rotor; assume 4096 counts per revolution (labsuite assumption).
    return {o.name: 2 * np.pi / 4096 for o in model.outputs}


_ = Sequence
