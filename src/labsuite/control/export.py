"""Export labsuite's designed controllers as PlantModels, hence as real FMI 2/3 FMUs.

The continuous-time LQG controller of a plant, designed with :mod:`labsuite.control.design` at the
plant's operating point ``(x0, u0, y0 = h(x0, u0))``, is written as a CasADi
:class:`~labsuite.models.base.PlantModel` in deviation variables:

.. math::

    \\hat{x}' = A \\hat{x} + B \\delta u + L (\\delta y - C \\hat{x} - D \\delta u), \\qquad
    u = \\operatorname{sat}(u_0 - K \\hat{x}), \\qquad \\delta u = u - u_0, \\quad \\delta y = y - y_0,

with ``K`` from :func:`~labsuite.control.design.lqr` (weights ``Q``, ``R``) and ``L`` from
:func:`~labsuite.control.design.kalman` (noise intensities ``W`` on the disturbance inputs, ``V``
on the measured outputs), ``sat`` the hard clip at ``model.input_limits``. The observer is driven by
the *saturated* control (the voltage the amplifier really applies), as in labsuite's Python LQG loop.

The resulting model has

* states ``xhat_<state>`` (the estimate deviations, in the plant states' units), start 0 (or ``xhat0``);
* inputs ``y_<output>`` (the measured plant outputs, absolute, their units; prefix selectable: the
  grader's ``controller.fmu`` protocol names them like the outputs, prefix ``""``);
* outputs ``<control>`` (``v_theta``, ``v_phi`` in V): absolute controls, ``u0`` added, saturated;
  computed outputs ``h(x, u, p)`` (not states, no direct feedthrough);
* parameters ``u0_<control>``, ``y0_<output>`` (the operating point) and ``<control>_min``,
  ``<control>_max`` (the saturation), all tunable; ``K`` and ``L`` are constants in the equations.

:func:`labsuite.fmu.build_fmu` turns it into an FMU (ModelExchange + CoSimulation, the stiff Radau IIA
integrator inside ``doStep``); :func:`export_controller` does that and stores the design (K, L, Q, R,
W, V, operating point) in ``resources/labsuite-controller.json``. See docs/controller_fmu.md.

The paper's delayed PI law (15) is a sampled law with an exact delay buffer, not a continuous-time model: it is
written in C (:mod:`labsuite.fmu.sampled`, ``runtime/sampled_delayed_pi.c``) from the very
:class:`~labsuite.control.blocks.DelayedPI` block labsuite simulates (:func:`delayed_pi_block`,
:func:`export_delayed_pi`), as a Co-Simulation FMU.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from labsuite.errors import InputError, suggest
from labsuite.models.base import OperatingPoint, Parameter, PlantModel, Variable

__all__ = ["CONTROLLER_KINDS", "CONTROLLER_RESOURCE", "ControllerDesign", "controller_design", "controller_model",
           "delayed_pi_block", "export_controller", "export_delayed_pi", "read_controller_design"]

#: Controller kinds that can be exported: ``lqr`` (state feedback on the plant's states, no internal state),
#: ``lqg`` (LQR on the continuous Kalman estimate), ``lqi`` (the integral-action LQG: LQR with integrators on
#: the measured outputs, back-calculation anti-windup, on the Kalman estimate) and ``delayed-pi`` (the paper's
#: sampled law (15) with its exact delay buffer, hand-written C, Co-Simulation only: :func:`export_delayed_pi`).
CONTROLLER_KINDS = ("lqr", "lqg", "lqi", "delayed-pi")
#: The kinds built from a CasADi model (ModelExchange + CoSimulation).
_CASADI_KINDS = ("lqr", "lqg", "lqi")
#: Where :func:`export_controller` stores the design inside the FMU.
CONTROLLER_RESOURCE = "resources/labsuite-controller.json"


@dataclass(frozen=True)
class ControllerDesign:
    """A designed LQG controller of a plant, in the plant's names and units.

    Parameters
    ----------
    plant : str
        Plant name.
    kind : str
        One of :data:`CONTROLLER_KINDS`.
    K : ndarray, shape (m, n)
        LQR gain (control units per state unit), law ``du = -K xhat``.
    L : ndarray, shape (n, p)
        Steady-state Kalman gain (state units per output unit).
    A, B, C, D : ndarray
        Linearization about the operating point (controls only in ``B``, ``D``).
    Q, R, W, V : ndarray
        Design weights and noise intensities used.
    x0 : ndarray, shape (n,)
        Operating state.
    u0 : ndarray, shape (m,)
        Operating controls.
    y0 : ndarray, shape (p,)
        Outputs at the operating point.
    state_names, control_names, output_names : tuple of str
        Names in vector order.
    state_units, control_units, output_units : tuple of str
        Units.
    limits : dict of str to (float, float)
        Saturation per control (only the plant's limited controls).
    label : str
        Operating point description.
    controller_poles : ndarray
        Eigenvalues of the LQR (``A - B K``) and Kalman (``A - L C``) designs, concatenated (1/s) (``lqi``:
        the augmented LQR's).
    Ki : ndarray, shape (m, p)
        ``lqi``: gain on the output integrals (empty otherwise); ``K`` is then the state gain ``Kx``.
    Qi : ndarray, shape (p, p)
        ``lqi``: weight of the integrals.
    aw_time_s : float or None
        ``lqi``: anti-windup tracking time ``T_t`` in s (None: off).
    """

    plant: str
    kind: str
    K: np.ndarray
    L: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    W: np.ndarray
    V: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    y0: np.ndarray
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    output_names: tuple[str, ...]
    state_units: tuple[str, ...]
    control_units: tuple[str, ...]
    output_units: tuple[str, ...]
    limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    label: str = ""
    controller_poles: np.ndarray = field(default_factory=lambda: np.zeros(0))
    Ki: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    Qi: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    aw_time_s: float | None = None

    def to_dict(self) -> dict:
        """JSON-able dict (matrices as lists of rows, poles as ``[re, im]`` pairs)."""
        out: dict = {}
        for key, value in vars(self).items():
            if key == "controller_poles":
                out[key] = [[float(z.real), float(z.imag)] for z in np.asarray(value, complex)]
            elif isinstance(value, np.ndarray):
                out[key] = value.tolist()
            elif isinstance(value, dict):
                out[key] = {k: list(v) for k, v in value.items()}
            else:
                out[key] = list(value) if isinstance(value, tuple) else value
        return out


def _as_matrix(label: str, value, n: int, problems: list[str]) -> np.ndarray | None:
    """A weight given as a vector (its diagonal) or an (n, n) matrix; problems appended."""
    try:
        M = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        problems.append(f"{label}: {value!r} is not numeric (expected {n} numbers or an {n}x{n} matrix)")
        return None
    if M.ndim == 1 and M.shape == (n,):
        M = np.diag(M)
    if M.shape != (n, n):
        problems.append(f"{label}: shape {M.shape}, expected ({n},) or ({n}, {n})")
        return None
    if not np.all(np.isfinite(M)):
        problems.append(f"{label}: has non-finite entries")
        return None
    if not np.allclose(M, M.T, rtol=1e-12, atol=0.0):
        problems.append(f"{label}: not symmetric")
        return None
    return M


def controller_design(plant: PlantModel, *, kind: str = "lqg", Q=None, R=None, W=None, V=None,
                      op: OperatingPoint | None = None, Qi=None, aw_time_s: float | None = 1.0) -> ControllerDesign:
    """Design the controller of ``plant`` at its operating point with :mod:`labsuite.control.design`.

    Parameters
    ----------
    plant : PlantModel
        The plant (its parameters are the design's).
    kind : {"lqr", "lqg", "lqi"}
        Controller kind.
    Q, R : array_like, optional
        LQR weights (vector = diagonal, or a matrix) on the states / controls; default
        :func:`labsuite.control.blocks.default_weights`.
    W, V : array_like, optional
        Process-noise intensity on the disturbance inputs ((N.m)^2 s for the twin rotor) and
        measurement-noise intensity on the outputs (rad^2 s); same defaults.
    op : OperatingPoint, optional
        Design point (default ``plant.default_operating_point()``).
    Qi : array_like, optional
        ``lqi``: weight of the output integrals (default the identity, as the loop recipe).
    aw_time_s : float or None
        ``lqi``: anti-windup tracking time in s (default 1 s, as ``IntegralStateFeedback``).

    Returns
    -------
    ControllerDesign

    Raises
    ------
    InputError
        Unknown kind, weights of the wrong shape, non-symmetric or non-finite (every problem listed).
    DesignError
        The LQR or Kalman design fails (e.g. not stabilizable / detectable).
    """
    from labsuite.control.blocks.loops import default_weights
    from labsuite.control.design import kalman, linearize, lqr

    problems: list[str] = []
    if kind not in _CASADI_KINDS:
        problems.append(f"kind '{kind}' is unknown{suggest(kind, _CASADI_KINDS)}; expected one of "
                        f"{', '.join(_CASADI_KINDS)}" + (" (delayed-pi: see export_delayed_pi)"
                                                          if kind == "delayed-pi" else ""))
    n, m = len(plant.states), len(plant.control_indices)
    nd, p = len(plant.disturbance_indices), len(plant.outputs)
    defaults = default_weights(plant)
    mats = {}
    for label, value, size in (("Q", Q, n), ("R", R, m), ("W", W, nd), ("V", V, p)):
        mats[label] = _as_matrix(label, defaults[label] if value is None else value, size, problems)
    mats["Qi"] = _as_matrix("Qi", np.eye(p) if Qi is None else Qi, p, problems)
    if aw_time_s is not None and (isinstance(aw_time_s, bool) or not isinstance(aw_time_s, int | float)
                                  or not aw_time_s > 0):
        problems.append(f"aw_time_s = {aw_time_s!r}: expected a time > 0 s or None")
    if problems:
        raise InputError(problems)
    op = plant.default_operating_point() if op is None else op
    lin = linearize(plant, op)
    Ki = np.zeros((0, 0))
    if kind == "lqi":
        from labsuite.control.design import lqi

        di = lqi(lin.A, lin.B, lin.C, mats["Q"], mats["R"], mats["Qi"], state_names=plant.state_names)
        K, Ki = np.asarray(di.Kx, float), np.asarray(di.Ki, float)
        lqr_poles = np.asarray(di.poles)
    else:
        K = np.asarray(lqr(lin.A, lin.B, mats["Q"], mats["R"]).K, float)
        lqr_poles = np.linalg.eigvals(lin.A - lin.B @ K)
    if kind == "lqr":
        L = np.zeros((n, 0))
        kalman_poles = np.zeros(0)
    else:
        kd = kalman(lin.A, lin.C, lin.G, mats["W"], mats["V"], H=lin.H)
        L = np.asarray(kd.L, float)
        kalman_poles = np.linalg.eigvals(lin.A - L @ lin.C)
    ci = list(plant.control_indices)
    controls = [plant.inputs[i] for i in ci]
    u0 = np.asarray(op.u0, float)[ci]
    y0 = plant.eval_h(op.x0, op.u0)
    limits = {c.name: tuple(float(v) for v in plant.input_limits[c.name]) for c in controls
              if c.name in plant.input_limits}
    poles = np.concatenate([lqr_poles, kalman_poles])
    return ControllerDesign(
        plant=plant.name, kind=kind, K=K, L=L, A=np.asarray(lin.A, float), B=np.asarray(lin.B, float),
        C=np.asarray(lin.C, float), D=np.asarray(lin.D, float), Q=mats["Q"], R=mats["R"], W=mats["W"],
        V=mats["V"], x0=np.asarray(op.x0, float).copy(), u0=u0, y0=y0, state_names=plant.state_names,
        control_names=tuple(c.name for c in controls), output_names=plant.output_names,
        state_units=tuple(v.unit for v in plant.states), control_units=tuple(c.unit for c in controls),
        output_units=tuple(v.unit for v in plant.outputs), limits=limits, label=op.label,
        controller_poles=poles, Ki=Ki, Qi=mats["Qi"] if kind == "lqi" else np.zeros((0, 0)),
        aw_time_s=(None if aw_time_s is None else float(aw_time_s)) if kind == "lqi" else None)


def controller_model(plant: PlantModel, *, kind: str = "lqg", Q=None, R=None, W=None, V=None,
                     op: OperatingPoint | None = None, measurement_prefix: str = "y_",
                     xhat0: Mapping[str, float] | None = None,
                     design: ControllerDesign | None = None, reference_states: tuple[str, ...] = ()) -> PlantModel:
    """The controller of ``plant`` as a :class:`~labsuite.models.base.PlantModel` (see the module docstring).

    Parameters
    ----------
    plant : PlantModel
        The plant.
    kind, Q, R, W, V, op
        As for :func:`controller_design` (ignored when ``design`` is given).
    measurement_prefix : str
        Prefix of the controller's inputs: ``"y_"`` gives ``y_phi``, ``y_theta``; ``""`` names them like
        the plant outputs (the grader's ``controller.fmu`` protocol).
    xhat0 : mapping of str to float, optional
        Initial estimate deviation by *plant* state name (state units), e.g. ``{"phi": 0.2}`` when the
        initial offset is known; default zero (the estimate starts at the operating point). These are
        the FMU's start values of ``xhat_<state>``.
    design : ControllerDesign, optional
        A design from :func:`controller_design` (default: designed here).
    reference_states : tuple of str
        ``lqr``, ``lqg``: plant states that get a reference input ``ref_<state>`` (absolute, the state's unit,
        start ``x0``): ``x - x0`` becomes ``x - ref`` for them in the law, as labsuite's ``StateFeedback``
        block with ``reference_states`` (the observer is unchanged). Direct feedthrough from the references.

    Returns
    -------
    PlantModel
        Named ``<plant>-<kind>-controller``; its ``default_operating_point()`` is ``xhat = xhat0``,
        ``y = y0`` (an equilibrium when ``xhat0`` is zero).

    Raises
    ------
    InputError
        Bad prefix, unknown ``xhat0`` names or non-finite values, or bad design options.
    """
    design = controller_design(plant, kind=kind, Q=Q, R=R, W=W, V=V, op=op) if design is None else design
    problems: list[str] = []
    if not isinstance(measurement_prefix, str) or (measurement_prefix and not measurement_prefix.isidentifier()):
        problems.append(f"measurement_prefix = {measurement_prefix!r}: expected '' or an identifier prefix like 'y_'")
    dx0 = np.zeros(len(design.state_names))
    for key, value in (xhat0 or {}).items():
        if key not in design.state_names:
            problems.append(f"xhat0: unknown state '{key}'{suggest(key, design.state_names)}; expected one of "
                            f"{', '.join(design.state_names)}")
        elif isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
            problems.append(f"xhat0: '{key}' = {value!r} is not a finite number")
        else:
            dx0[design.state_names.index(key)] = float(value)
    refs = tuple(reference_states)
    for key in refs:
        if key not in design.state_names:
            problems.append(f"reference_states: unknown state '{key}'{suggest(key, design.state_names)}; expected "
                            f"one of {', '.join(design.state_names)}")
    if refs and design.kind == "lqi":
        problems.append("reference_states: the lqi controller FMU has no reference inputs (its set-point weighting "
                        "is not exported); lqr and lqg have")
    if problems:
        raise InputError(problems)
    if design.kind == "lqr" and xhat0:
        raise InputError("xhat0: the lqr controller has no estimate (it feeds back the plant's states)")
    n, p = len(design.state_names), len(design.output_names)
    lqr_only = design.kind == "lqr"
    states = () if lqr_only else tuple(
        Variable(f"xhat_{s}", unit, f"estimate of {s} - {s}0 (deviation from the operating point)",
                 symbol=rf"\delta\hat{{{s}}}") for s, unit in zip(design.state_names, design.state_units, strict=True))
    if design.kind == "lqi":
        states += tuple(Variable(f"int_{o}", f"{unit}.s", f"integral of {o} - {o}0 (with anti-windup)",
                                 symbol=rf"z_{{{o}}}") for o, unit in zip(design.output_names, design.output_units,
                                                                          strict=True))
    if lqr_only:
        inputs = tuple(Variable(s, unit, f"plant state {s} (absolute)", symbol=s)
                       for s, unit in zip(design.state_names, design.state_units, strict=True))
    else:
        inputs = tuple(Variable(f"{measurement_prefix}{o}", unit, f"measured plant output {o}", symbol=o)
                       for o, unit in zip(design.output_names, design.output_units, strict=True))
    n_meas = len(inputs)
    inputs += tuple(Variable(f"ref_{k}", design.state_units[design.state_names.index(k)],
                             f"reference for the plant state {k} (absolute)", symbol=rf"r_{{{k}}}") for k in refs)
    law = {"lqr": "sat(u0 - K (x - x0))", "lqg": "sat(u0 - K xhat)", "lqi": "sat(u0 - Kx xhat - Ki z)"}[design.kind]
    outputs = tuple(Variable(c, unit, f"control {c} = {law} applied to the plant", symbol=c)
                    for c, unit in zip(design.control_names, design.control_units, strict=True))
    src = f"{design.kind} design of {design.plant} at {design.label}"
    params = [Parameter(f"u0_{c}", float(v), unit, f"operating-point control {c}", src, positive=False)
              for c, v, unit in zip(design.control_names, design.u0, design.control_units, strict=True)]
    if lqr_only:
        params += [Parameter(f"x0_{s}", float(v), unit, f"plant state {s} at the operating point", src,
                             positive=False)
                   for s, v, unit in zip(design.state_names, design.x0, design.state_units, strict=True)]
    else:
        params += [Parameter(f"y0_{o}", float(v), unit, f"plant output {o} at the operating point", src,
                             positive=False)
                   for o, v, unit in zip(design.output_names, design.y0, design.output_units, strict=True)]
    limited = [c for c in design.control_names if c in design.limits]
    for c in limited:
        unit = design.control_units[design.control_names.index(c)]
        lo, hi = design.limits[c]
        params += [Parameter(f"{c}_min", lo, unit, f"lower saturation of {c}", "plant input_limits", positive=False),
                   Parameter(f"{c}_max", hi, unit, f"upper saturation of {c}", "plant input_limits", positive=False)]
    nz = len(states)
    xs = ca.SX.sym("xhat", nz)
    ysym = ca.SX.sym("y", len(inputs))
    psym = ca.SX.sym("p", len(params))
    pidx = {q.name: k for k, q in enumerate(params)}
    u0 = ca.vertcat(*[psym[pidx[f"u0_{c}"]] for c in design.control_names])
    ref_in, y = ysym[n_meas:], ysym[:n_meas]
    dr = [0] * n  # reference deviations r - x0 at the referenced states (StateFeedback's x_ref)
    if refs:
        x0_ref = [float(design.x0[design.state_names.index(k)]) for k in refs]
        if lqr_only:
            x0_ref = [psym[pidx[f"x0_{k}"]] for k in refs]
        for j, k in enumerate(refs):
            dr[design.state_names.index(k)] = ref_in[j] - x0_ref[j]
    dr = ca.vertcat(*dr)
    if lqr_only:
        x0 = ca.vertcat(*[psym[pidx[f"x0_{s}"]] for s in design.state_names])
        u_raw = u0 - ca.mtimes(ca.DM(design.K), y - x0 - dr)
    else:
        x = xs[:n]
        y0 = ca.vertcat(*[psym[pidx[f"y0_{o}"]] for o in design.output_names])
        u_raw = u0 - ca.mtimes(ca.DM(design.K), x - dr)
        if design.kind == "lqi":
            u_raw = u_raw - ca.mtimes(ca.DM(design.Ki), xs[n:])
    u_sat = []
    for j, c in enumerate(design.control_names):
        uj = u_raw[j]
        if c in design.limits:  # hard clip, as labsuite's StateFeedback block (and the amplifier) does
            uj = ca.fmin(ca.fmax(uj, psym[pidx[f"{c}_min"]]), psym[pidx[f"{c}_max"]])
        u_sat.append(uj)
    u = ca.vertcat(*u_sat)
    if lqr_only:
        xdot = ca.SX(0, 1)
    else:
        du = u - u0
        innovation = (y - y0) - ca.mtimes(ca.DM(design.C), x) - ca.mtimes(ca.DM(design.D), du)
        xdot = (ca.mtimes(ca.DM(design.A), x) + ca.mtimes(ca.DM(design.B), du)
                + ca.mtimes(ca.DM(design.L), innovation))
        if design.kind == "lqi":
            # z' = (y - y0) + Kaw (v - u), Kaw = Ki^+ / T_t: the back-calculation of IntegralStateFeedback
            Kaw = (np.linalg.pinv(design.Ki) / design.aw_time_s if design.aw_time_s is not None
                   else np.zeros((p, len(design.control_names))))
            xdot = ca.vertcat(xdot, (y - y0) + ca.mtimes(ca.DM(Kaw), u_raw - u))
    z0 = np.concatenate([dx0, np.zeros(nz - n)]) if not lqr_only else np.zeros(0)

    def operating_point(model: PlantModel, p_values, **_kwargs) -> OperatingPoint:
        pv = np.asarray(p_values, float)
        if lqr_only:
            u_start = np.array([pv[pidx[f"x0_{s}"]] for s in design.state_names])
        else:
            u_start = np.array([pv[pidx[f"y0_{o}"]] for o in design.output_names])
        u_start = np.concatenate([u_start, [float(design.x0[design.state_names.index(k)]) for k in refs]])
        res = float(np.max(np.abs(model.eval_f(z0, u_start, pv)))) if nz else 0.0
        return OperatingPoint(z0.copy(), u_start, f"{design.kind} controller at {design.label}", res)

    description = {
        "lqr": f"LQR state feedback of {design.plant} at {design.label}: u = sat(u0 - K (x - x0)) on the plant's "
               "states; K designed with labsuite.control.design.lqr.",
        "lqg": f"Continuous-time LQG controller of {design.plant} at {design.label}: "
               "xhat' = A xhat + B du + L (y - y0 - C xhat - D du), u = sat(u0 - K xhat), du = u - u0; "
               "K (LQR) and L (Kalman) designed with labsuite.control.design.",
        "lqi": f"Continuous-time integral-action LQG controller of {design.plant} at {design.label}: the LQG "
               "observer, z' = (y - y0) + Kaw (v - u), v = u0 - Kx xhat - Ki z, u = sat(v), Kaw = Ki^+ / T_t; "
               "Kx, Ki (lqi) and L (Kalman) designed with labsuite.control.design.",
    }[design.kind]
    return PlantModel(
        name=f"{design.plant}-{design.kind}-controller", title=f"{design.kind.upper()} controller of {design.plant}",
        states=states, inputs=inputs, outputs=outputs, parameters=params, x=xs, u=ysym, p=psym, xdot=xdot, y=u,
        variant={}, decisions=(), operating_point=operating_point, description=description,
        input_limits={})


def export_controller(plant: PlantModel, *, fmi_version: int = 2, out_dir: str | Path, file_name: str | None = None,
                      kind: str = "lqg", Q=None, R=None, W=None, V=None, op: OperatingPoint | None = None,
                      measurement_prefix: str = "y_", xhat0: Mapping[str, float] | None = None,
                      model_identifier: str | None = None, Qi=None, aw_time_s: float | None = 1.0,
                      K0=None, K1=None, delay_s: float | None = None, sample_time_s: float | None = None,
                      reference_states: tuple[str, ...] = ()) -> Path:
    """Design the controller of ``plant`` and write it as an FMU (ModelExchange + CoSimulation; ``delayed-pi``:
    CoSimulation, see :func:`export_delayed_pi`).

    Parameters
    ----------
    plant : PlantModel
        The plant.
    fmi_version : {2, 3}
        FMI version.
    out_dir : str or Path
        Output folder (created).
    file_name : str, optional
        Default ``<plant>-<kind>-controller-fmi<v>.fmu``.
    kind, Q, R, W, V, op, measurement_prefix, xhat0, Qi, aw_time_s
        As for :func:`controller_model` and :func:`controller_design`.
    K0, K1, delay_s, sample_time_s
        ``delayed-pi``: as for :func:`delayed_pi_block` (the other design options do not apply to it).
    reference_states : tuple of str
        ``lqr``, ``lqg``: states with a reference input (:func:`controller_model`).
    model_identifier : str, optional
        C identifier (default ``<plant>_<kind>_controller`` with ``_``).

    Returns
    -------
    Path
        The FMU; ``resources/labsuite-controller.json`` in it holds :meth:`ControllerDesign.to_dict`
        plus the input prefix and ``xhat0``.

    Raises
    ------
    InputError
        Bad options (every problem listed).
    BuildError
        Code generation or compilation failed.
    """
    from labsuite.fmu import build_fmu

    if kind == "delayed-pi":
        given = [k for k, v in (("Q", Q), ("R", R), ("W", W), ("V", V), ("Qi", Qi), ("xhat0", xhat0),
                                ("reference_states", reference_states)) if v is not None
                 and not (isinstance(v, Mapping | tuple | list) and len(v) == 0)]
        if measurement_prefix != "y_":
            given.append(f"measurement_prefix = {measurement_prefix!r} (the delayed PI's inputs are the states and "
                         "y_<output>, as the DelayedPI block's)")
        if given:
            raise InputError(f"{', '.join(given)}: not options of the delayed-pi controller (its design inputs are "
                             "K0, K1, delay_s and sample_time_s)")
        block, info = delayed_pi_block(plant, K0=K0, K1=K1, delay_s=delay_s, sample_time_s=sample_time_s, op=op)
        return export_delayed_pi(block, plant=plant, fmi_version=fmi_version, out_dir=out_dir, file_name=file_name,
                                 model_identifier=model_identifier, info=info)
    if any(v is not None for v in (K0, K1, delay_s, sample_time_s)):
        raise InputError(f"K0, K1, delay_s, sample_time_s: options of the delayed-pi controller, not of '{kind}'")
    design = controller_design(plant, kind=kind, Q=Q, R=R, W=W, V=V, op=op, Qi=Qi, aw_time_s=aw_time_s)
    model = controller_model(plant, design=design, measurement_prefix=measurement_prefix, xhat0=xhat0,
                             reference_states=tuple(reference_states))
    ident = model_identifier or model.name.replace("-", "_")
    name = file_name or f"{model.name}-fmi{fmi_version}.fmu"
    if Path(name).name != name or not name.endswith(".fmu"):
        raise InputError(f"file_name = {name!r}: expected a bare file name ending in .fmu")
    info = design.to_dict() | {"measurement_prefix": measurement_prefix,
                               "xhat0": {k: float(v) for k, v in (xhat0 or {}).items()},
                               "plant_parameters": dict(plant.parameter_values), "plant_variant": dict(plant.variant)}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # built in a scratch folder: build_fmu's manifest.json stays out of the user's folder (e.g. a submission)
    with tempfile.TemporaryDirectory(prefix="labsuite-ctrl-", dir=out) as tmp:
        path = build_fmu(model, fmi_version=fmi_version, out_dir=tmp, model_identifier=ident, file_name=name)
        with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED) as zf:
            zinfo = zipfile.ZipInfo(CONTROLLER_RESOURCE, date_time=(1980, 1, 1, 0, 0, 0))
            zinfo.compress_type = zipfile.ZIP_DEFLATED
            zinfo.external_attr = 0o644 << 16
            zf.writestr(zinfo, json.dumps(info, indent=2, sort_keys=True) + "\n")
        final = out / name
        os.replace(path, final)  # same file system (the scratch folder is inside out_dir): atomic
    return final


def read_controller_design(path: str | Path) -> dict | None:
    """The design stored by :func:`export_controller` in an FMU, or None if absent or unreadable."""
    try:
        with zipfile.ZipFile(path) as zf:
            return json.loads(zf.read(CONTROLLER_RESOURCE))
    except (OSError, KeyError, zipfile.BadZipFile, ValueError):
        return None


# -- the paper's delayed PI law (15): a sampled controller in hand-written C -------------------------------------------
def delayed_pi_block(plant: PlantModel, *, K0=None, K1=None, delay_s: float | None = None,
                     sample_time_s: float | None = None, op: OperatingPoint | None = None,
                     dt_s: float = 1e-3) -> tuple:
    """The :class:`~labsuite.control.blocks.DelayedPI` block labsuite simulates for ``plant``, with its defaults.

    Built through :func:`labsuite.control.recipe.build_loop_simulation` (the one place where the law's defaults
    live: the helicopter's printed gains, the Twin Rotor's delay-LMI design at phi0 = 0.2 rad with the loop's
    operating point moved there, h = 0.01 s, T_s = 0.01 s when it is a multiple of the master step).

    Parameters
    ----------
    plant : PlantModel
        The plant (its name, variant and parameters make the recipe).
    K0, K1 : array_like, optional
        Gains ``(m, n + p)`` (default as the recipe).
    delay_s, sample_time_s : float, optional
        ``h`` and ``T_s`` in s (defaults as the recipe).
    op : OperatingPoint, optional
        Not supported (the recipe's operating point is used); must be None.
    dt_s : float
        Master step of the recipe in s (it sets the default sample time).

    Returns
    -------
    tuple
        ``(DelayedPI block, info dict)``; the info holds the gains' provenance (``designs`` of the loop).

    Raises
    ------
    InputError
        Bad gains or times (every problem listed).
    """
    from labsuite.control.recipe import LoopRecipe, build_loop_simulation

    if op is not None:
        raise InputError("op: the delayed-pi export takes the recipe's operating point (give the plant's)")
    recipe = LoopRecipe(plant=plant.name, variant=dict(plant.variant) or None,
                        parameters=dict(plant.parameter_values), controller="delayed-pi", K0=K0, K1=K1,
                        delay_s=delay_s, sample_time_s=sample_time_s, dt_s=dt_s, process_noise=False,
                        measurement_noise=False)
    loop = build_loop_simulation(recipe, model=plant)
    return loop.simulation.blocks["delayed_pi"], _delayed_pi_info(loop)


def _delayed_pi_info(loop) -> dict:
    info = {"gains_source": "given"}
    td = loop.designs.get("twin_delay")
    if td is not None:
        info["gains_source"] = "labsuite.control.design.twin_delay.design_twin_delayed_pi"
        for key in ("mu", "sigma_per_s", "h_s", "phi0_rad", "status"):
            v = getattr(td, key, None)
            if isinstance(v, int | float | str) and not isinstance(v, bool):
                info[f"twin_delay_{key}"] = v
    elif loop.recipe.K0 is None and loop.model.name == "helicopter-3dof":
        info["gains_source"] = "labsuite.models.helicopter.PAPER_K0, PAPER_K1 (the paper's printed gains)"
    return info


def export_delayed_pi(block, *, plant: PlantModel, fmi_version: int = 2, out_dir: str | Path,
                      file_name: str | None = None, model_identifier: str | None = None,
                      info: Mapping | None = None) -> Path:
    """Write a :class:`~labsuite.control.blocks.DelayedPI` block as a Co-Simulation FMU (hand-written C).

    The FMU computes exactly the block's law at its sampling instants ``t0 + j T_s`` (``T_s`` the block's
    sample time): ``z_j = [x_j - x0, I_j]``, ``u_j = sat(u0 + K0 z_j + K1 z_{j-d})`` with ``z_{j-d}`` from a
    ring buffer of ``d + 1 = h / T_s + 1`` samples (the block's initial history), ``I_{j+1} = I_j + T_s (y_j - r)``,
    ``u`` held in between. The controls at a sampling instant depend on the state inputs at that instant
    (direct feedthrough, declared in the model structure); the sample is committed by the step starting there.

    Variables: inputs ``<state>`` (the plant's states) and ``y_<output>`` (the measured outputs), as the block's;
    outputs ``<control>`` (discrete, after saturation) and ``int_<output>`` (the integrals); tunable parameters
    ``u0_<control>``, ``x0_<state>``, ``y_ref_<output>`` and ``<control>_min/_max`` (the limited controls);
    fixed parameters ``delay_s`` and ``sample_time_s`` (their ratio must stay an integer). ``K0`` and ``K1`` are
    constants in the C code. There is no Model Exchange interface (docs/controller_fmu.md says why).

    Parameters
    ----------
    block : DelayedPI
        The law (e.g. from :func:`delayed_pi_block`).
    plant : PlantModel
        The plant it controls (recorded in the design resource).
    fmi_version : {2, 3}
        FMI version.
    out_dir : str or Path
        Output folder (created).
    file_name : str, optional
        Default ``<plant>-delayed-pi-controller-fmi<v>.fmu``.
    model_identifier : str, optional
        Default ``<plant>_delayed_pi_controller`` with ``_``.
    info : mapping, optional
        Extra JSON-able entries for the design resource.

    Returns
    -------
    Path
        The FMU; ``resources/labsuite-controller.json`` holds the law (K0, K1, h, T_s, operating point,
        reference, limits, names, units, plant parameters).

    Raises
    ------
    InputError
        Bad file name or identifier.
    BuildError
        Compilation failed.
    """
    from labsuite.fmu.sampled import SampledVariable, build_sampled_fmu, c_array

    name = file_name or f"{plant.name}-delayed-pi-controller-fmi{fmi_version}.fmu"
    if Path(name).name != name or not name.endswith(".fmu"):
        raise InputError(f"file_name = {name!r}: expected a bare file name ending in .fmu")
    ident = model_identifier or f"{plant.name}_delayed_pi_controller".replace("-", "_")
    states = [s.name for s in block.inputs[:block._n]]
    s_units = [s.unit for s in block.inputs[:block._n]]
    meas = [s.name for s in block.inputs[block._n:]]
    m_units = [s.unit for s in block.inputs[block._n:]]
    outs = [o[2:] for o in meas]
    controls = [s.name for s in block.outputs[:len(block.u0)]]
    c_units = [s.unit for s in block.outputs[:len(block.u0)]]
    ints = [s for s in block.outputs[len(block.u0):]]
    limited = [i for i in range(len(controls)) if np.isfinite(block.lo[i]) or np.isfinite(block.hi[i])]
    law = "sat(u0 + K0 z(t_j) + K1 z(t_j - h)), z = [x - x0, int (y - r) dt]"
    vs = [SampledVariable(s, "input", u, f"plant state {s} (absolute), sampled at t0 + j Ts", 
                          float(block.x0[i])) for i, (s, u) in enumerate(zip(states, s_units, strict=True))]
    y_ref = [float(v) for v in block.y_ref]
    vs += [SampledVariable(m, "input", u, f"measured plant output {o}, integrated as (y - r) Ts per sample",
                           y_ref[i]) for i, (m, o, u) in enumerate(zip(meas, outs, m_units, strict=True))]
    vs += [SampledVariable(c, "output", u, f"control {c} = {law}, held between samples", variability="discrete",
                           depends_on=tuple(states)) for c, u in zip(controls, c_units, strict=True)]
    vs += [SampledVariable(s.name, "output", s.unit, f"integral of {o} - r at the last sample",
                           variability="discrete") for s, o in zip(ints, outs, strict=True)]
    src = f"delayed PI of {plant.name}"
    vs += [SampledVariable(f"u0_{c}", "parameter", u, f"operating-point control {c} ({src})", float(block.u0[i]),
                           "tunable") for i, (c, u) in enumerate(zip(controls, c_units, strict=True))]
    vs += [SampledVariable(f"x0_{s}", "parameter", u, f"operating-point state {s} ({src})", float(block.x0[i]),
                           "tunable") for i, (s, u) in enumerate(zip(states, s_units, strict=True))]
    vs += [SampledVariable(f"y_ref_{o}", "parameter", u, f"output reference r of the integral of {o}", y_ref[i],
                           "tunable") for i, (o, u) in enumerate(zip(outs, m_units, strict=True))]
    for i in limited:
        vs += [SampledVariable(f"{controls[i]}_min", "parameter", c_units[i], f"lower saturation of {controls[i]}",
                               float(block.lo[i]), "tunable"),
               SampledVariable(f"{controls[i]}_max", "parameter", c_units[i], f"upper saturation of {controls[i]}",
                               float(block.hi[i]), "tunable")]
    vs += [SampledVariable("delay_s", "parameter", "s", "delay h of the law (an integer multiple of sample_time_s)",
                           float(block.delay_s), "fixed"),
           SampledVariable("sample_time_s", "parameter", "s", "sample time Ts of the law", float(block.sample_time_s),
                           "fixed")]
    vr = {v.name: k + 1 for k, v in enumerate(vs)}
    n, p, m = len(states), len(outs), len(controls)
    K = "{" + ", ".join("{" + ", ".join(repr(float(x)) for x in row) + "}" for row in block.K0) + "}"
    K1 = "{" + ", ".join("{" + ", ".join(repr(float(x)) for x in row) + "}" for row in block.K1) + "}"
    consts = (f"#define DP_N {n}\n#define DP_P {p}\n#define DP_M {m}\n"
              f"#define DP_HISTORY_INITIAL {1 if block.history == 'initial' else 0}\n"
              f"#define DP_VR_DELAY {vr['delay_s']}\n#define DP_VR_TS {vr['sample_time_s']}\n"
              + c_array("int", "dp_vr_x", [vr[s] for s in states]) + c_array("int", "dp_vr_y", [vr[x] for x in meas])
              + c_array("int", "dp_vr_u", [vr[c] for c in controls])
              + c_array("int", "dp_vr_int", [vr[s.name] for s in ints])
              + c_array("int", "dp_vr_u0", [vr[f"u0_{c}"] for c in controls])
              + c_array("int", "dp_vr_x0", [vr[f"x0_{s}"] for s in states])
              + c_array("int", "dp_vr_yref", [vr[f"y_ref_{o}"] for o in outs])
              + c_array("int", "dp_vr_lo", [vr[f"{c}_min"] if i in limited else -1 for i, c in enumerate(controls)])
              + c_array("int", "dp_vr_hi", [vr[f"{c}_max"] if i in limited else -1 for i, c in enumerate(controls)])
              + f"static const double dp_K0[{m}][{n + p}] = {K};\nstatic const double dp_K1[{m}][{n + p}] = {K1};\n")
    design = {"kind": "delayed-pi", "plant": plant.name, "law": law, **block.parameters(),
              "sample_time_s": block.sample_time_s, "state_names": states, "state_units": s_units,
              "output_names": outs, "output_units": m_units, "control_names": controls, "control_units": c_units,
              "limits": {controls[i]: [float(block.lo[i]), float(block.hi[i])] for i in limited},
              "measurement_prefix": "y_", "plant_parameters": dict(plant.parameter_values),
              "plant_variant": dict(plant.variant), **dict(info or {})}
    resource = {CONTROLLER_RESOURCE: (json.dumps(design, indent=2, sort_keys=True) + "\n").encode()}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return build_sampled_fmu(model_file="sampled_delayed_pi.c", variables=vs, constants_c=consts,
                             model_name=f"{plant.name}-delayed-pi-controller",
                             description=f"Delayed PI law (15) of {plant.name}: u = {law}, h = {block.delay_s:g} s, "
                                         f"Ts = {block.sample_time_s:g} s (Co-Simulation; labsuite DelayedPI block)",
                             model_identifier=ident, fmi_version=fmi_version, out_path=out / name,
                             step_s=block.sample_time_s, resources=resource)
