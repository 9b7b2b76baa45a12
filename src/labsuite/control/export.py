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
           "export_controller", "read_controller_design"]

#: Controller kinds that can be exported: ``lqr`` (state feedback on the plant's states, no internal state),
#: ``lqg`` (LQR on the continuous Kalman estimate) and ``lqi`` (the integral-action LQG: LQR with integrators on
#: the measured outputs, back-calculation anti-windup, on the Kalman estimate). The paper's delayed PI is a
#: sampled law with a delay buffer (see docs/controller_fmu.md): not exported.
CONTROLLER_KINDS = ("lqr", "lqg", "lqi")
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
    if kind not in CONTROLLER_KINDS:
        problems.append(f"kind '{kind}' is unknown{suggest(kind, CONTROLLER_KINDS)}; expected one of "
                        f"{', '.join(CONTROLLER_KINDS)}")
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
                     design: ControllerDesign | None = None) -> PlantModel:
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
    y = ca.SX.sym("y", len(inputs))
    psym = ca.SX.sym("p", len(params))
    pidx = {q.name: k for k, q in enumerate(params)}
    u0 = ca.vertcat(*[psym[pidx[f"u0_{c}"]] for c in design.control_names])
    if lqr_only:
        x0 = ca.vertcat(*[psym[pidx[f"x0_{s}"]] for s in design.state_names])
        u_raw = u0 - ca.mtimes(ca.DM(design.K), y - x0)
    else:
        x = xs[:n]
        y0 = ca.vertcat(*[psym[pidx[f"y0_{o}"]] for o in design.output_names])
        u_raw = u0 - ca.mtimes(ca.DM(design.K), x)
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
        states=states, inputs=inputs, outputs=outputs, parameters=params, x=xs, u=y, p=psym, xdot=xdot, y=u,
        variant={}, decisions=(), operating_point=operating_point, description=description,
        input_limits={})


def export_controller(plant: PlantModel, *, fmi_version: int = 2, out_dir: str | Path, file_name: str | None = None,
                      kind: str = "lqg", Q=None, R=None, W=None, V=None, op: OperatingPoint | None = None,
                      measurement_prefix: str = "y_", xhat0: Mapping[str, float] | None = None,
                      model_identifier: str | None = None, Qi=None, aw_time_s: float | None = 1.0) -> Path:
    """Design the controller of ``plant`` and write it as an FMU (ModelExchange + CoSimulation).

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

    design = controller_design(plant, kind=kind, Q=Q, R=R, W=W, V=V, op=op, Qi=Qi, aw_time_s=aw_time_s)
    model = controller_model(plant, design=design, measurement_prefix=measurement_prefix, xhat0=xhat0)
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
