"""The loop recipe: one declarative, validated description of a closed loop, and the one function that builds it.

A :class:`LoopRecipe` says which plant (registry name, variant, parameters, a parameter mismatch, or a plant
FMU), which controller (open loop with control steps and an optional hold term, LQR, LQG, the paper's delayed
PI, the integral-action LQG ``lqi``, a controller FMU, or a user block) with its design inputs or its given
gains, which estimator (designed, or a given gain on the plant's linearization, on the model with constant
input-disturbance states, or on given matrices), which operating point, which noise (W, V, seed), references,
disturbances (steps and the paper's frequency sweep), saturation, quantization, and the master step and
sample times. ``labsuite simulate``, every experiment (``experiments/library/_sim.py``) and the benchmarks
build their loops from recipes. :func:`build_loop_simulation` turns it into a wired :class:`~labsuite.cosim.Simulation`;
every result of that simulation records the recipe (``SimResult.recipe``), so :func:`rerun` repeats it
exactly. Recipes are TOML files (:func:`load_recipe`, :meth:`LoopRecipe.save`)::

    [loop]
    recipe = 1                                  # format marker (a system description has none)

    [loop.plant]
    name = "twin-rotor"
    variant = "guide"                           # optional: preset or { decision = "choice" }
    parameters = { k_phi = 0.012 }              # optional overrides, SI units
    fmu = "plant.fmu"                           # optional: this FMU instead of labsuite's (relative to the file)
    fmi_version = 2
    interface = "auto"                          # auto | cs | me
    initial_state = { phi = 0.3 }               # absolute, state units
    start_values = {}                           # extra FMU start values
    true_parameters = { K_phi = 0.0136 }        # the simulated plant's values (a mismatch; the design keeps
                                                # parameters): FMU start values
    operating_point = { phi0_rad = 0.2 }        # model.operating_point keywords (the design point)

    [loop.controller]
    kind = "lqg"                                # open-loop | lqr | lqg | delayed-pi | lqi | fmu
    Q = [100.0, 1.0, ...]                       # diagonal or full matrix; default: default_weights()
    R = [1.0, 1.0]
    sample_time_s = 0.001                       # default: the master step (delayed PI: 0.01 s)
    saturate = true
    estimator = "kalman"                        # kalman | true-state | kalman-monitor
    K = [[...], [...]]                          # optional given gain (lqi: Kx, with Ki; open-loop: hold term)
    x_op = { phi = 0.2, ... }                   # optional: every state by name (default the operating point)
    u_op = { v_theta = 0.0, v_phi = 5.1 }       # optional: every control by name
    u_steps = { v_phi = [[0.5, 5.0]] }          # open-loop: control steps (absolute)

    [loop.estimator]
    model = "linearization"                     # linearization | input-disturbance | matrices
    L = [[...], ...]                            # optional given gain (default: designed from W, V)
    extra_states = ["d_v_theta", "d_v_phi"]     # matrices: A, B, C, D given, with their extra states, units and
    K_extra = [[1.0, 0.0], [0.0, 1.0]]          # the controller's gain on them

    [loop.noise]
    process = true                              # W on the disturbance inputs (PSD)
    measurement = true                          # V on the outputs (per-sample variance)
    W = [1.3e-6, 1.7e-6]
    V = [8.6e-4, 3.0e-4]
    seed = 0
    quantize = false
    quant_rad = 0.0015                          # optional step of every encoder angle (rad)

    [loop.references]                           # lqr/lqg: states; lqi: outputs
    phi = [[0.0, 0.0], [5.0, 0.1]]              # [t_s, value] steps

    [loop.disturbances]
    steps = { tau_d_phi = [[2.0, 1e-3]] }       # step disturbances on the plant's disturbance inputs
    sweep = { intervals = [[5.0, 10.0]] }       # the paper's frequency sweep (FrequencySweep options)

    [loop.run]
    dt_s = 0.001
    t_final_s = 10.0
    engine = "auto"
    divergence_bounds = { "plant.phi" = 2.0 }

Wiring of the LQG loop (names as recorded in the result)::

    pnoise.tau_d_* -> plant.tau_d_*                   process noise (W, PSD) on the torque equations
    plant.<outputs> -> meas.<outputs>                 measurement noise (V, per-sample variance)
    meas.<outputs> [-> encoder.<outputs>] -> kalman.y_<outputs>
    lqr.<controls> -> kalman.u_<controls>             (held value from the previous sample)
    kalman.<state>_hat -> lqr.<state>                 (and the extra states, with K_extra)
    lqr.<controls> -> plant.<controls>                (saturated at model.input_limits)

The blocks are added in a fixed order (each discrete block's noise generator is spawned from the seed in that
order): plant, meas, encoder, pnoise, sweep, dsteps / dist, the controller (open loop: ``u0``, ``hold``,
``u_sum``, ``u_sat``), ref, kalman. :attr:`Loop.signals` names what a result records by role (``x.<state>``,
``u.<control>``, ``y.<output>``, ``xhat.<state>``, ``int.<output>``, ``d.<disturbance>``).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from labsuite.control.blocks.loops import CONTROLLERS, default_weights, encoder_resolutions
from labsuite.errors import InputError, suggest

__all__ = ["RECIPE_VERSION", "CONTROLLERS", "ESTIMATORS", "LoopRecipe", "Loop", "build_loop_simulation",
           "load_recipe", "is_recipe_file", "recipe_from_dict", "rerun", "SECTIONS", "OBSERVER_MODELS", "W_KIND",
           "V_KIND", "derived_observer"]

#: Format version written as ``[loop] recipe = 1``.
RECIPE_VERSION = 1
#: Noise convention of every loop (the continuous Kalman design's): the process noise ``W`` is an intensity
#: (PSD), drawn every sample time as per-sample variance ``W / Ts``; the measurement noise ``V`` is the
#: per-sample variance (the sensor's precision, as the guide describes ``V``).
W_KIND = "psd"
V_KIND = "variance"
#: Estimators: ``kalman`` (the controller reads the Kalman filter's estimate), ``true-state`` (the plant FMU's
#: states, an ideal sensor), ``kalman-monitor`` (the controller reads the true states, or nothing in open loop,
#: and a Kalman filter runs alongside on the measurements: its estimate is recorded, guide 3.2.8).
ESTIMATORS = ("kalman", "true-state", "kalman-monitor")

#: TOML section -> ((TOML key, field name), ...).
SECTIONS: dict[str, tuple[tuple[str, str], ...]] = {
    "plant": (("name", "plant"), ("variant", "variant"), ("parameters", "parameters"), ("fmu", "plant_fmu"),
              ("fmi_version", "fmi_version"), ("interface", "interface"), ("initial_state", "initial_state"),
              ("start_values", "start_values"), ("operating_point", "operating_point"),
              ("true_parameters", "true_parameters")),
    "controller": (("kind", "controller"), ("Q", "Q"), ("R", "R"), ("Qi", "Qi"), ("aw_time_s", "aw_time_s"),
                   ("K0", "K0"), ("K1", "K1"), ("delay_s", "delay_s"), ("fmu", "controller_fmu"),
                   ("estimator", "estimator"), ("kalman_mode", "kalman_mode"), ("xhat0", "xhat0"),
                   ("saturate", "saturate"), ("sample_time_s", "sample_time_s"), ("K", "K"), ("Ki", "Ki"),
                   ("ref_weight", "ref_weight"), ("x_op", "x_op"), ("u_op", "u_op"), ("u_steps", "u_steps")),
    "estimator": (("model", "observer"), ("L", "L"), ("A", "observer_A"), ("B", "observer_B"),
                  ("C", "observer_C"), ("D", "observer_D"), ("extra_states", "extra_states"),
                  ("extra_units", "extra_units"), ("K_extra", "K_extra"), ("Wd", "Wd")),
    "noise": (("process", "process_noise"), ("measurement", "measurement_noise"), ("W", "W"), ("V", "V"),
              ("seed", "seed"), ("quantize", "quantize"), ("quant_rad", "quant_rad")),
    "disturbances": (("steps", "disturbances"), ("sweep", "sweep")),
    "run": (("dt_s", "dt_s"), ("t_final_s", "t_final_s"), ("engine", "engine"),
            ("divergence_bounds", "divergence_bounds")),
}
#: Weights and intensities: a list (the diagonal) or a square matrix.
_MATRICES = ("Q", "R", "Qi", "W", "V", "K0", "K1", "Wd")
#: Given gains and observer matrices: full matrices (rows x columns), sizes checked against the plant.
_GAINS = ("K", "Ki", "L", "observer_A", "observer_B", "observer_C", "observer_D", "K_extra")
_NAME_MAPS = ("parameters", "initial_state", "start_values", "operating_point", "xhat0", "divergence_bounds",
              "true_parameters", "x_op", "u_op")
#: How the estimator's A, B, C, D derive: the plant linearized at the controller's operating point, that
#: model augmented with constant input-disturbance states (``d_<control>``, guide 3.3.2 / 3.3.4), or given.
OBSERVER_MODELS = ("linearization", "input-disturbance", "matrices")


def _freeze(value):
    """Lists -> tuples (recursively), so a recipe compares equal after a TOML round trip."""
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, Mapping):
        return {str(k): _freeze(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return _freeze(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def _thaw(value):
    """Tuples -> lists (TOML / JSON)."""
    if isinstance(value, list | tuple):
        return [_thaw(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _thaw(v) for k, v in value.items()}
    return value


def _finite_array(v, ndims: tuple[int, ...]) -> bool:
    """Whether ``v`` is a non-empty array of finite floats with one of the dimensions ``ndims``."""
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        return False
    return a.ndim in ndims and a.size > 0 and bool(np.all(np.isfinite(a)))


def _is_number(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)


def _steps(value, where: str, problems: list[str]) -> tuple | None:
    """``[[t_s, value], ...]`` -> tuple of (float, float)."""
    if not isinstance(value, list | tuple) or not value or not all(
            isinstance(p, list | tuple) and len(p) == 2 and all(isinstance(x, int | float) and not isinstance(x, bool)
                                                                for x in p) for p in value):
        problems.append(f"{where} = {value!r}: expected a non-empty list of [t_s, value] pairs")
        return None
    out = tuple((float(a), float(b)) for a, b in value)
    if any(math.isnan(a) or not math.isfinite(b) for a, b in out):
        problems.append(f"{where} = {value!r}: expected finite values (times may be -inf)")
    return out


@dataclass(frozen=True)
class LoopRecipe:
    """A closed loop, declaratively (see the module docstring for the TOML form and the defaults).

    Parameters
    ----------
    plant : str
        Plant registry name (``"twin-rotor"``, ``"helicopter-3dof"``).
    variant : str or mapping, optional
        Plant variant (preset or decision -> choice).
    parameters : mapping of str to float
        Plant parameter overrides (SI units).
    plant_fmu : str, optional
        Path of a plant FMU to use instead of labsuite's (same variable names).
    fmi_version : {2, 3}
        FMI version of labsuite's plant FMU.
    interface : {"auto", "cs", "me"}
        FMU interface.
    initial_state : mapping of str to float
        Initial plant states by name (absolute; the others start at the operating point).
    start_values : mapping of str to float
        Extra FMU start values.
    operating_point : mapping of str to float
        Operating-point keywords of the design (``model.operating_point(**...)``, e.g. ``{"phi0_rad": 0.2}``;
        default the model's default operating point, or the Twin Rotor delayed PI's design point).
    controller : str
        One of :data:`CONTROLLERS`.
    Q, R : sequence, optional
        LQR weights (diagonal or full matrix; default :func:`~labsuite.control.blocks.loops.default_weights`).
    Qi : sequence, optional
        ``lqi``: weight of the output integrals (default the identity, a labsuite choice).
    aw_time_s : float or None
        ``lqi``: anti-windup tracking time in s (None: off).
    K0, K1 : sequence, optional
        ``delayed-pi``: gains. Default: the helicopter's printed ones (h = 0.01 s); for the Twin Rotor the
        mu-minimizing delay-LMI design on the reduced model at the design point ``phi0 = 0.2 rad``
        (:func:`labsuite.control.design.twin_delay.design_twin_delayed_pi`), with the loop's operating point
        moved there.
    delay_s : float, optional
        ``delayed-pi``: delay ``h`` in s (default 0.01).
    controller_fmu : str, optional
        ``fmu``: the controller FMU (inputs ``y_<output>`` or ``<output>`` and/or plant state names,
        outputs the plant's controls).
    estimator : {"kalman", "true-state", "kalman-monitor"}, optional
        What the controller reads: the Kalman estimate, the plant's true states, or the true states with a
        Kalman filter running alongside (its estimate recorded; also for ``open-loop``). Default: ``kalman``
        for ``lqg`` and ``lqi``, ``true-state`` for ``lqr``.
    kalman_mode : {"continuous", "discrete"}
        See :class:`~labsuite.control.blocks.KalmanFilter`.
    xhat0 : mapping of str to float
        Initial Kalman estimate by state name (default the operating point).
    saturate : bool
        Apply the plant's input limits in the controller.
    sample_time_s : float, optional
        Controller/estimator/noise sample time in s (default the master step; delayed PI 0.01 s).
    process_noise, measurement_noise : bool
        Seeded process noise on the disturbance inputs (W, PSD) and measurement noise (V, variance).
    W, V : sequence, optional
        Noise intensities (default as Q, R).
    seed : int
        Seed of the noise.
    quantize : bool
        Encoder quantization of the measurements.
    references : mapping of str to steps
        ``{"phi": ((0.0, 0.0), (5.0, 0.1))}``: states (lqr, lqg) or outputs (lqi), absolute.
    disturbances : mapping of str to steps
        Step disturbances on the plant's disturbance inputs (their units), added to the noise and sweep.
    sweep : mapping, optional
        The paper's frequency-sweep disturbance (keyword arguments of
        :class:`~labsuite.control.blocks.FrequencySweep`, e.g. ``{"intervals": ((5.0, 10.0),)}``).
    dt_s, t_final_s : float
        Master step and final time in s.
    engine : {"auto", "python", "c"}
        Step loop.
    divergence_bounds : mapping, optional
        Per-signal bounds (default 2 rad on every plant angle output).
    true_parameters : mapping of str to float
        The simulated plant's parameter values where they differ from the model's (a parameter mismatch:
        set on the plant FMU as start values; the designs, the operating point and the estimator keep the
        model of ``parameters``).
    K : matrix, optional
        Given state-feedback gain (controls x states, model order) instead of the LQR design: ``lqr``/``lqg``
        ``u = u_op - K (x - x_op)``; ``lqi`` its state gain ``Kx``; ``open-loop`` a feedback term ("hold")
        ``-K (x - x_op)`` on the true states added to the open-loop controls (then saturated with ``saturate``).
    Ki : matrix, optional
        ``lqi``: given integral gain (controls x outputs), with ``K``.
    ref_weight : float
        ``lqi``: set-point weight of the proportional path in [0, 1] (see ``IntegralStateFeedback``).
    x_op, u_op : mapping of str to float, optional
        The controller's operating point, absolute, every state (controls) by name; default the operating
        point of ``operating_point``. The estimator and the open-loop controls (``u_op``) use it too.
    u_steps : mapping of str to steps
        ``open-loop``: control steps ``{"v_phi": ((0.5, 5.0),)}`` (absolute; ``u_op`` before the first).
    L : matrix, optional
        Given observer gain of the continuous Kalman filter (states [+ extra states] x outputs) instead of
        its design from W, V.
    observer : {"linearization", "input-disturbance", "matrices"}
        The estimator's model: the plant linearized at the controller's operating point, that model with
        constant input-disturbance states ``d_<control>`` (in the controls' units; the controller adds
        ``-K_extra d_hat``, default the identity, which cancels the estimated disturbance), or the given
        ``observer_A`` ... ``observer_D`` (deviation coordinates; with ``extra_states``).
    observer_A, observer_B, observer_C, observer_D : matrix, optional
        ``observer = "matrices"``: the estimator's linear model.
    extra_states, extra_units : sequence of str
        Names and units of the estimator's states beyond the plant's (recorded as ``kalman.<name>_hat``).
    K_extra : matrix, optional
        ``lqr``/``lqg``: the controller's gain on the extra estimated states (controls x extra states).
    Wd : sequence, optional
        ``observer = "input-disturbance"`` without ``L``: intensity of the disturbance states' random walk
        (default the identity).
    quant_rad : float, optional
        Quantization step of every encoder angle in rad (with ``quantize``; default the plant's encoders,
        :func:`~labsuite.control.blocks.loops.encoder_resolutions`).
    """

    plant: str = "twin-rotor"
    variant: Any = None
    parameters: Mapping[str, float] = field(default_factory=dict)
    plant_fmu: str | None = None
    fmi_version: int = 2
    interface: str = "auto"
    initial_state: Mapping[str, float] = field(default_factory=dict)
    start_values: Mapping[str, float] = field(default_factory=dict)
    operating_point: Mapping[str, float] = field(default_factory=dict)
    controller: str = "lqg"
    Q: Any = None
    R: Any = None
    Qi: Any = None
    aw_time_s: float | None = 1.0
    K0: Any = None
    K1: Any = None
    delay_s: float | None = None
    controller_fmu: str | None = None
    estimator: str | None = None
    kalman_mode: str = "continuous"
    xhat0: Mapping[str, float] = field(default_factory=dict)
    saturate: bool = True
    sample_time_s: float | None = None
    process_noise: bool = True
    measurement_noise: bool = True
    W: Any = None
    V: Any = None
    seed: int = 0
    quantize: bool = False
    references: Mapping[str, Any] = field(default_factory=dict)
    disturbances: Mapping[str, Any] = field(default_factory=dict)
    sweep: Mapping[str, Any] | None = None
    dt_s: float = 1e-3
    t_final_s: float = 10.0
    engine: str = "auto"
    divergence_bounds: Mapping[str, float] | None = None
    true_parameters: Mapping[str, float] = field(default_factory=dict)
    K: Any = None
    Ki: Any = None
    ref_weight: float = 1.0
    x_op: Mapping[str, float] | None = None
    u_op: Mapping[str, float] | None = None
    u_steps: Mapping[str, Any] = field(default_factory=dict)
    L: Any = None
    observer: str = "linearization"
    observer_A: Any = None
    observer_B: Any = None
    observer_C: Any = None
    observer_D: Any = None
    extra_states: tuple[str, ...] = ()
    extra_units: tuple[str, ...] = ()
    K_extra: Any = None
    Wd: Any = None
    quant_rad: float | None = None

    def __post_init__(self):
        problems: list[str] = []
        for f in fields(self):
            object.__setattr__(self, f.name, _freeze(getattr(self, f.name)))
        if not isinstance(self.plant, str) or not self.plant:
            problems.append(f"plant = {self.plant!r}: expected a plant name (see `labsuite models`)")
        if self.variant is not None and not isinstance(self.variant, str | Mapping):
            problems.append(f"variant = {self.variant!r}: expected a preset name or a table decision = choice")
        if self.controller not in CONTROLLERS:
            problems.append(f"controller = {self.controller!r}: unknown{suggest(str(self.controller), CONTROLLERS)}; "
                            f"expected one of {', '.join(CONTROLLERS)}")
        if self.fmi_version not in (2, 3):
            problems.append(f"fmi_version = {self.fmi_version!r}: expected 2 or 3")
        if self.interface not in ("auto", "cs", "me"):
            problems.append(f"interface = {self.interface!r}: expected auto, cs or me")
        if self.kalman_mode not in ("continuous", "discrete"):
            problems.append(f"kalman_mode = {self.kalman_mode!r}: expected 'continuous' or 'discrete'")
        if self.engine not in ("auto", "python", "c"):
            problems.append(f"engine = {self.engine!r}: expected auto, python or c")
        if self.estimator is not None and self.estimator not in ESTIMATORS:
            problems.append(f"estimator = {self.estimator!r}: expected one of {', '.join(ESTIMATORS)}")
        if self.estimator in ("kalman", "true-state") and self.controller not in ("lqr", "lqg", "lqi"):
            problems.append(f"estimator = '{self.estimator}' is for the lqr, lqg and lqi controllers, not "
                            f"'{self.controller}'")
        if self.estimator == "kalman-monitor" and self.controller not in ("lqr", "lqg", "lqi", "open-loop"):
            problems.append(f"estimator = 'kalman-monitor' is for the lqr, lqg, lqi and open-loop controllers, not "
                            f"'{self.controller}'")
        for name in ("plant_fmu", "controller_fmu"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, str) or not v.endswith(".fmu")):
                problems.append(f"{name} = {v!r}: expected the path of a .fmu file")
        if self.controller == "fmu" and self.controller_fmu is None:
            problems.append("controller = 'fmu' needs controller_fmu (the controller FMU's path)")
        if self.controller != "fmu" and self.controller_fmu is not None:
            problems.append(f"controller_fmu is for controller = 'fmu', not '{self.controller}'")
        for name in ("process_noise", "measurement_noise", "quantize", "saturate"):
            if not isinstance(getattr(self, name), bool):
                problems.append(f"{name} = {getattr(self, name)!r}: expected true or false")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            problems.append(f"seed = {self.seed!r}: expected a non-negative integer")
        for name in ("dt_s", "t_final_s"):
            if not _is_number(getattr(self, name)) or not getattr(self, name) > 0:
                problems.append(f"{name} = {getattr(self, name)!r}: expected a finite time > 0 s")
        for name in ("sample_time_s", "delay_s", "aw_time_s", "quant_rad"):
            v = getattr(self, name)
            if v is not None and (not _is_number(v) or not v > 0):
                problems.append(f"{name} = {v!r}: expected a finite time > 0 s (or leave it out)")
        for name in _NAME_MAPS:
            v = getattr(self, name)
            if v is None and name in ("divergence_bounds", "x_op", "u_op"):
                continue
            if not isinstance(v, Mapping) or not all(_is_number(x) for x in v.values()):
                problems.append(f"{name} = {v!r}: expected a table of name = finite number")
        for names, ndims, what in ((_MATRICES, (1, 2), "a list of finite numbers (diagonal) or a matrix"),
                                   (_GAINS, (2,), "a matrix (a list of rows) of finite numbers")):
            for name in names:
                v = getattr(self, name)
                if v is not None and not _finite_array(v, ndims):
                    problems.append(f"{name} = {_thaw(v)!r}: expected {what}")
        self._check_given(problems)
        for name in ("references", "disturbances", "u_steps"):
            v = getattr(self, name)
            if not isinstance(v, Mapping):
                problems.append(f"{name} = {v!r}: expected a table signal = [[t_s, value], ...]")
                continue
            steps = {k: _steps(list(s) if isinstance(s, tuple) else s, f"{name}.{k}", problems) for k, s in v.items()}
            object.__setattr__(self, name, {k: s for k, s in steps.items() if s is not None})
        if self.references and self.controller not in ("lqr", "lqg", "lqi"):
            problems.append(f"references are used by the lqr, lqg and lqi controllers, not '{self.controller}'")
        if self.sweep is not None and not isinstance(self.sweep, Mapping):
            problems.append(f"sweep = {self.sweep!r}: expected a table of FrequencySweep options "
                            "(intervals, amplitude, T_rec_s, ...)")
        if problems:
            raise InputError(problems)

    def _check_given(self, problems: list[str]) -> None:
        """Field-level checks of the given gains, observer, operating point and open-loop steps (the sizes
        are checked against the plant in :func:`build_loop_simulation`)."""
        c = self.controller
        if self.K is not None and c not in ("lqr", "lqg", "lqi", "open-loop"):
            problems.append(f"K is the gain of the lqr, lqg, lqi (Kx) and open-loop (hold) controllers, not '{c}'")
        if self.K is not None and c in ("lqr", "lqg", "lqi"):
            problems += [f"{w}: not used when the gain K is given (give either K or the weights Q, R)"
                         for w in ("Q", "R") if getattr(self, w) is not None]
        if self.Ki is not None and c != "lqi":
            problems.append(f"Ki is the integral gain of the lqi controller, not '{c}'")
        if c == "lqi" and (self.K is None) != (self.Ki is None):
            problems.append("K, Ki: the lqi controller takes both given gains (Kx as K, and Ki) or neither "
                            "(designed from Q, R, Qi)")
        if self.Ki is not None and self.Qi is not None:
            problems.append("Qi: not used when the gain Ki is given")
        if not _is_number(self.ref_weight) or not 0.0 <= self.ref_weight <= 1.0:
            problems.append(f"ref_weight = {self.ref_weight!r}: expected a number in [0, 1]")
        elif self.ref_weight != 1.0 and c != "lqi":
            problems.append(f"ref_weight is the set-point weight of the lqi controller, not '{c}'")
        if self.u_steps and c != "open-loop":
            problems.append(f"u_steps are the control steps of the open-loop controller, not '{c}'")
        if self.observer not in OBSERVER_MODELS:
            problems.append(f"observer = {self.observer!r}: unknown{suggest(str(self.observer), OBSERVER_MODELS)}; "
                            f"expected one of {', '.join(OBSERVER_MODELS)}")
        all_mats = ("observer_A", "observer_B", "observer_C", "observer_D")
        mats = [n for n in all_mats if getattr(self, n) is not None]
        est = self.estimator_used if c in CONTROLLERS else None
        uses_kalman = est in ("kalman", "kalman-monitor")
        if self.observer == "matrices":
            if len(mats) != 4:
                problems.append("observer = 'matrices' needs observer_A, observer_B, observer_C and observer_D "
                                f"(missing {', '.join(n for n in all_mats if n not in mats)})")
            if self.L is None:
                problems.append("observer = 'matrices' needs the observer gain L")
        elif mats:
            problems.append(f"{', '.join(mats)}: given matrices need observer = 'matrices' (not '{self.observer}')")
        given_obs = self.L is not None or mats or self.observer != "linearization" or self.extra_states
        if given_obs and not uses_kalman:
            problems.append(f"L, observer: the Kalman filter runs with estimator = 'kalman' or 'kalman-monitor' "
                            f"(controller '{c}' has estimator {est!r})")
        if self.L is not None and self.kalman_mode != "continuous":
            problems.append("L: a given observer gain runs in kalman_mode = 'continuous' (the discrete filter "
                            "computes its gain from W and V)")
        if self.Wd is not None and (self.observer != "input-disturbance" or self.L is not None):
            problems.append("Wd: the disturbance-state intensity designs the input-disturbance filter "
                            "(observer = 'input-disturbance' without L)")
        if self.observer == "input-disturbance" and self.kalman_mode != "continuous":
            problems.append("observer = 'input-disturbance' runs in kalman_mode = 'continuous'")
        for name in ("extra_states", "extra_units"):
            v = getattr(self, name)
            if not isinstance(v, tuple) or not all(isinstance(x, str) and x for x in v):
                problems.append(f"{name} = {_thaw(v)!r}: expected a list of names")
        if self.extra_states and self.observer == "linearization":
            problems.append("extra_states: the estimator of observer = 'linearization' has only the plant's states "
                            "(use 'input-disturbance' or 'matrices')")
        if self.observer == "matrices" and len(self.extra_units) != len(self.extra_states):
            problems.append(f"extra_units = {list(self.extra_units)!r}: expected one unit for each of extra_states "
                            f"{list(self.extra_states)!r}")
        elif self.observer == "input-disturbance" and self.extra_units and len(self.extra_units) != len(
                self.extra_states):
            problems.append(f"extra_units = {list(self.extra_units)!r}: expected one unit for each of extra_states")
        if self.K_extra is not None and (c not in ("lqr", "lqg") or est != "kalman"):
            problems.append("K_extra: the gain on the extra estimated states is for the lqr/lqg controllers on the "
                            "estimate (estimator = 'kalman')")
        if (self.observer == "matrices" and self.extra_states and c in ("lqr", "lqg") and est == "kalman"
                and self.K_extra is None):
            problems.append("K_extra: the controller on an estimate with extra_states needs their gain K_extra")
        if self.quant_rad is not None and self.quantize is not True:
            problems.append(f"quant_rad = {self.quant_rad!r}: the quantization step needs quantize = true")

    # -- derived ----------------------------------------------------------------------------------------------------
    @property
    def estimator_used(self) -> str | None:
        """The estimator in the loop: the given one, else ``kalman`` for lqg/lqi, ``true-state`` for lqr (open
        loop: ``kalman-monitor`` when given, else none)."""
        if self.controller == "open-loop":
            return self.estimator if self.estimator == "kalman-monitor" else None
        if self.controller not in ("lqr", "lqg", "lqi"):
            return None
        if self.estimator is not None:
            return self.estimator
        return "true-state" if self.controller == "lqr" else "kalman"

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON/TOML-ready dictionary of every field (lists, not tuples)."""
        return _thaw(asdict(self))

    def to_toml(self) -> str:
        """The recipe as TOML (sections of :data:`SECTIONS`; fields at None are left out)."""
        d = self.to_dict()
        lines = ["[loop]", f"recipe = {RECIPE_VERSION}", ""]
        for section, keys in SECTIONS.items():
            lines.append(f"[loop.{section}]")
            for key, name in keys:
                if d[name] is not None:
                    lines.append(f"{key} = {_toml_value(d[name])}")
            lines.append("")
        lines.append("[loop.references]")
        for k, v in d["references"].items():
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        return "\n".join(lines) + "\n"

    def save(self, path: str | Path) -> Path:
        """Write :meth:`to_toml` to ``path`` (the caller checks that it may be written, see labsuite.outputs)."""
        path = Path(path)
        path.write_text(self.to_toml(), encoding="utf-8")
        return path

    def with_run(self, **changes) -> LoopRecipe:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else '"' + k.replace('"', '\\"') + '"'


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }" if v else "{}"
    raise InputError(f"value {v!r} cannot be written to TOML")


def recipe_from_dict(doc: Mapping[str, Any], *, where: str = "recipe", base: Path | None = None) -> LoopRecipe:
    """A recipe from its TOML document (``{"loop": {...}}``) or from :meth:`LoopRecipe.to_dict` (flat).

    Parameters
    ----------
    doc : mapping
        The parsed TOML (sections) or a flat field dictionary.
    where : str
        Name used in the error messages (the file name).
    base : Path, optional
        Folder against which relative FMU paths are resolved.

    Raises
    ------
    InputError
        Every problem (unknown sections and keys with the nearest one suggested, bad values), each naming
        the section and key.
    """
    names = {f.name for f in fields(LoopRecipe)}
    problems: list[str] = []
    if "loop" not in doc:  # flat: to_dict()
        unknown = [k for k in doc if k not in names]
        problems += [f"{where}: unknown field '{k}'{suggest(k, sorted(names))}" for k in unknown]
        if problems:
            raise InputError(problems)
        kw = dict(doc)
    else:
        problems += [f"{where}: unknown top-level key '{k}'; a recipe has only the [loop] table" for k in doc
                     if k != "loop"]
        loop = doc["loop"]
        if not isinstance(loop, Mapping):
            raise InputError(f"{where}: [loop] must be a table")
        valid = ("recipe", *SECTIONS, "references")
        problems += [f"{where} [loop]: unknown key '{k}'{suggest(k, valid)}; expected {', '.join(valid)}"
                     for k in loop if k not in valid]
        if loop.get("recipe") != RECIPE_VERSION:
            problems.append(f"{where} [loop] recipe = {loop.get('recipe')!r}: expected {RECIPE_VERSION} "
                            "(the recipe format version)")
        kw = {}
        for section, keys in SECTIONS.items():
            table = loop.get(section, {})
            if not isinstance(table, Mapping):
                problems.append(f"{where} [loop.{section}]: expected a table")
                continue
            allowed = [k for k, _ in keys]
            problems += [f"{where} [loop.{section}]: unknown key '{k}'{suggest(k, allowed)}; expected "
                         f"{', '.join(allowed)}" for k in table if k not in allowed]
            kw.update({name: table[key] for key, name in keys if key in table})
        if "references" in loop:
            kw["references"] = loop["references"]
        if problems:
            raise InputError(problems)
    if base is not None:
        for name in ("plant_fmu", "controller_fmu"):
            if isinstance(kw.get(name), str) and not Path(kw[name]).is_absolute():
                kw[name] = str(base / kw[name])
    try:
        return LoopRecipe(**kw)
    except InputError as exc:
        # name the section of each field
        section_of = {name: f"[loop.{s}] {key}" for s, keys in SECTIONS.items() for key, name in keys}
        section_of["references"] = "[loop.references]"

        def locate(p: str) -> str:
            head = p.split(" ", 1)[0].split(".", 1)[0]
            return f"{where} {section_of[head]}: {p}" if head in section_of and "loop" in doc else f"{where}: {p}"

        raise InputError([locate(p) for p in exc.problems]) from None


def is_recipe_file(path: str | Path) -> bool:
    """Whether a TOML file is a loop recipe (it has the ``[loop]`` table), not a system description."""
    try:
        doc = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        return False
    return isinstance(doc.get("loop"), Mapping)


def load_recipe(path: str | Path) -> LoopRecipe:
    """Read a recipe TOML file (relative FMU paths are resolved against its folder).

    Raises
    ------
    InputError
        Missing file, invalid TOML, or any problem of the recipe (all listed, naming section and key).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"recipe '{path}' does not exist")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"recipe '{path}': not valid TOML: {exc}") from None
    return recipe_from_dict(doc, where=path.name, base=path.parent)


@dataclass(frozen=True)
class Loop:
    """A built closed loop: the wired simulation, its recipe, the designs and the plant model.

    Parameters
    ----------
    simulation : Simulation
        The wired master; every result records ``recipe`` in ``metadata["recipe"]``.
    recipe : LoopRecipe
        What it was built from.
    designs : mapping
        Design results (``"lqr"``: LQRDesign, ``"kalman"``: KalmanDesign, ``"lqi"``: IntegralLQRDesign,
        ``"delayed_pi"``: gains).
    model : PlantModel
        The plant model (names, units, operating point).
    fmu_path : Path
        The plant FMU.
    signals : mapping of str to str
        What the result records, by role: ``x.<state>`` (the plant's states), ``u.<control>`` (the controls
        applied to the plant, after saturation), ``y.<output>`` (the measurements as the controller sees them:
        after noise and encoder), ``xhat.<state>`` (the estimates, extra states included), ``int.<output>``
        (the integral states of lqi / delayed PI), ``d.<disturbance>`` (the disturbance applied) -> the
        result's signal name (``"plant.phi"``, ``"u_sat.v_phi"``, ``"encoder.phi"``, ...). Also in
        ``SimResult.metadata["signals"]``.
    """

    simulation: Any
    recipe: LoopRecipe
    designs: Mapping[str, Any]
    model: Any
    fmu_path: Path
    signals: Mapping[str, str] = field(default_factory=dict)

    @property
    def controller(self) -> str:
        """The recipe's controller kind."""
        return self.recipe.controller

    def run(self, *, t_final_s: float | None = None, seed: int | None = None, engine: str | None = None):
        """Run the loop (defaults: the recipe's ``t_final_s``, ``seed``, ``engine``); the result records the
        recipe with the values actually used."""
        changes = {k: v for k, v in (("t_final_s", t_final_s), ("seed", seed), ("engine", engine)) if v is not None}
        used = replace(self.recipe, **changes) if changes else self.recipe
        self.simulation.metadata["recipe"] = used.to_dict()
        return self.simulation.run(t_final_s=used.t_final_s, seed=used.seed, engine=used.engine)


def rerun(result) -> Any:
    """Run the recipe a :class:`~labsuite.cosim.SimResult` recorded again (same seed: the identical result).

    Raises
    ------
    InputError
        The result carries no recipe (it did not come from :func:`build_loop_simulation`).
    """
    recipe = result.recipe
    if recipe is None:
        raise InputError("the result records no loop recipe (metadata['recipe']); only loops built by "
                         "build_loop_simulation can be rerun")
    return build_loop_simulation(recipe_from_dict(recipe)).run()


def _matrix(value, default: np.ndarray, n: int, name: str, problems: list[str]) -> np.ndarray:
    if value is None:
        return default
    a = np.asarray(value, dtype=float)
    if a.ndim == 1:
        a = np.diag(a)
    if a.shape != (n, n):
        problems.append(f"{name}: expected {n} diagonal values or a {n}x{n} matrix, got shape {a.shape}")
        return default
    return a


#: The plant FMU of each model this process has built a loop of (``ensure_fmu`` hashes the model each call).
_FMU_PATHS: dict[tuple[str, str, str, int], Path] = {}


def _labsuite_fmu(model, fmi_version: int) -> Path:
    """labsuite's FMU of ``model`` (:func:`labsuite.fmu.ensure_fmu`, looked up once per process)."""
    import json

    key = (model.name, json.dumps(dict(model.variant), sort_keys=True),
           json.dumps({k: float(v) for k, v in model.parameter_values.items()}, sort_keys=True), int(fmi_version))
    path = _FMU_PATHS.get(key)
    if path is None or not path.is_file():
        from labsuite.fmu import ensure_fmu

        path = _FMU_PATHS[key] = Path(ensure_fmu(model, fmi_version=fmi_version))
    return path


def _given(value, shape: tuple[int, int], name: str, what: str, problems: list[str]) -> np.ndarray | None:
    """A given gain or observer matrix of the expected shape (None when not given)."""
    if value is None:
        return None
    a = np.asarray(value, dtype=float)
    if a.shape != shape:
        problems.append(f"{name}: expected a {shape[0]}x{shape[1]} matrix ({what}), got shape {a.shape}")
        return None
    return a


def _named_vector(values: Mapping[str, float] | None, names: Sequence[str], default: np.ndarray, field_name: str,
                  what: str, problems: list[str]) -> np.ndarray:
    """``x_op`` / ``u_op``: every name given (absolute values), in the model's order."""
    if values is None:
        return np.asarray(default, float).copy()
    unknown = [k for k in values if k not in names]
    missing = [k for k in names if k not in values]
    problems += [f"{field_name}: unknown {what} '{k}'{suggest(k, names)}" for k in unknown]
    if missing:
        problems.append(f"{field_name}: expected every {what} by name; missing {', '.join(missing)}")
    return np.array([float(values.get(k, d)) for k, d in zip(names, default, strict=True)])


def _controller_op(r: LoopRecipe, model, op_kwargs: Mapping[str, float]):
    """``(op, x_op, u_op, u_all)``: the design point (``operating_point`` keywords, or the default) and the
    controller's operating point (``x_op``, ``u_op`` when given; then ``op`` is that point, with zero
    disturbance inputs)."""
    states = model.state_names
    ci = list(model.control_indices)
    cnames = [model.inputs[i].name for i in ci]
    try:
        op = model.operating_point(**op_kwargs) if op_kwargs else model.default_operating_point()
    except TypeError as exc:
        raise InputError(f"operating_point = {dict(op_kwargs)!r}: {exc}") from None
    problems: list[str] = []
    x_op = _named_vector(r.x_op, states, op.x0, "x_op", "state", problems)
    u_op = _named_vector(r.u_op, cnames, np.asarray(op.u0, float)[ci], "u_op", "control", problems)
    if problems:
        raise InputError(problems)
    u_all = np.zeros(len(model.inputs))
    u_all[ci] = u_op
    if r.x_op is not None or r.u_op is not None:
        from labsuite.models.base import OperatingPoint

        op = OperatingPoint(x_op, u_all, "given")
    return op, x_op, u_op, u_all


def derived_observer(recipe: LoopRecipe, model) -> LoopRecipe:
    """The recipe with its given estimator matrices (``observer = "matrices"``) replaced by the declarative
    form they are: ``"linearization"`` (no extra states) or ``"input-disturbance"`` (the extra states
    ``d_<control>`` in the controls' units, ``K_extra`` the identity or not needed), when the given
    ``observer_A`` ... ``observer_D`` are exactly (bit for bit) what the recipe derives from ``model`` at its
    operating point; otherwise the recipe unchanged. The loop it builds is the same (the same matrices)."""
    r = recipe
    if r.observer != "matrices" or r.controller == "delayed-pi":
        return r
    from labsuite.control.design import augment_disturbance, linearize

    op, *_ = _controller_op(r, model, dict(r.operating_point))
    lin = linearize(model, op)
    given = [np.asarray(getattr(r, f"observer_{k}"), float) for k in "ABCD"]
    ci = list(model.control_indices)
    m, p = len(ci), len(model.output_names)
    cnames = tuple(model.inputs[i].name for i in ci)
    cunits = tuple(model.inputs[i].unit for i in ci)
    if not r.extra_states:
        derived, changes = (lin.A, lin.B, lin.C, lin.D), {"observer": "linearization"}
    elif (r.extra_states == tuple(f"d_{c}" for c in cnames) and r.extra_units == cunits
          and (r.K_extra is None or np.array_equal(np.asarray(r.K_extra, float), np.eye(m)))):
        derived = (*augment_disturbance(lin.A, lin.B, lin.C), np.zeros((p, m)))
        changes = {"observer": "input-disturbance", "extra_states": (), "extra_units": (), "K_extra": None}
    else:
        return r
    if not all(a.shape == b.shape and np.array_equal(a, b) for a, b in zip(given, derived, strict=True)):
        return r
    return replace(r, observer_A=None, observer_B=None, observer_C=None, observer_D=None, **changes)


def build_loop_simulation(recipe: LoopRecipe | Mapping[str, Any], *, model=None, controller_block=None,
                          plant_block=None) -> Loop:
    """Build the closed loop a recipe describes (the one place where labsuite's loops are assembled).

    Parameters
    ----------
    recipe : LoopRecipe or mapping
        The recipe (a mapping is read with :func:`recipe_from_dict`).
    model : PlantModel, optional
        The plant model, when the caller has it (must be the recipe's plant; default built with
        :func:`labsuite.models.get_plant` from the recipe's name, variant and parameters).
    controller_block : Block, optional
        For ``controller = "block"``: the user's controller block (inputs named like the plant states,
        ``y_<output>`` for the measurements; outputs the plant's controls).
    plant_block : callable, optional
        ``plant_block(fmu_block) -> Block``: a stand-in for the plant FMU block with the same signals (the
        grader's CVODES-integrated CasADi model); its ``description`` is recorded as ``metadata["plant"]``.

    Returns
    -------
    Loop

    Raises
    ------
    InputError
        Names that the plant does not have (states, outputs, controls, disturbance inputs, parameters),
        wrong matrix sizes, a plant FMU without the model's variables; every problem listed, naming the field.
    """
    from labsuite.control.blocks import (
        DelayedPI,
        FrequencySweep,
        IntegralStateFeedback,
        KalmanFilter,
        MeasurementNoise,
        Quantizer,
        Reference,
        Saturation,
        StateFeedback,
        Sum,
        WhiteNoise,
    )
    from labsuite.control.design import kalman, linearize, lqi, lqr
    from labsuite.cosim import FMUBlock, Simulation

    if not isinstance(recipe, LoopRecipe):
        recipe = recipe_from_dict(recipe)
    r = recipe
    if model is None:
        from labsuite.models import get_plant

        model = get_plant(r.plant, variant=r.variant, parameters=dict(r.parameters) or None)
    elif model.name != r.plant:
        raise InputError(f"model '{model.name}' is not the recipe's plant '{r.plant}'")
    problems: list[str] = []
    states, outs = model.state_names, model.output_names
    sunits = [v.unit for v in model.states]
    ounits = [v.unit for v in model.outputs]
    ci = list(model.control_indices)
    controls = [model.inputs[i] for i in ci]
    cnames = [c.name for c in controls]
    cunits = [c.unit for c in controls]
    dist = [model.inputs[i] for i in model.disturbance_indices]
    for fname, valid, what in (("initial_state", states, "state"), ("xhat0", states, "state"),
                               ("disturbances", [d.name for d in dist], "disturbance input"),
                               ("references", outs if r.controller == "lqi" else states,
                                "output" if r.controller == "lqi" else "state"),
                               ("u_steps", cnames, "control"),
                               ("true_parameters", model.parameter_names, "parameter")):
        for key in getattr(r, fname):
            if key not in valid:
                problems.append(f"{fname}: unknown {what} '{key}' of {model.name}{suggest(key, valid)}; expected one "
                                f"of {', '.join(valid)}")
    if r.controller == "delayed-pi" and r.K0 is None and model.name not in ("helicopter-3dof", "twin-rotor"):
        problems.append(f"K0, K1: default delayed-PI gains exist for helicopter-3dof (the paper's) and twin-rotor "
                        f"(designed); give K0 and K1 for {model.name}")
    if r.controller == "block" and controller_block is None:
        problems.append("controller = 'block' needs the user's block: build_loop_simulation(recipe, "
                        "controller_block=...)")
    weights = default_weights(model)
    n, m, p, nd = len(states), len(ci), len(outs), len(dist)
    Q = _matrix(r.Q, weights["Q"], n, "Q", problems)
    R = _matrix(r.R, weights["R"], m, "R", problems)
    W = _matrix(r.W, weights["W"], nd, "W", problems)
    V = _matrix(r.V, weights["V"], p, "V", problems)
    Qi = _matrix(r.Qi, np.eye(p), p, "Qi", problems)
    Wd = _matrix(r.Wd, np.eye(m), m, "Wd", problems)
    K_given = _given(r.K, (m, n), "K", "controls x states", problems)
    Ki_given = _given(r.Ki, (m, p), "Ki", "controls x outputs", problems)
    est = r.estimator_used
    extra: tuple[str, ...] = tuple(r.extra_states)
    extra_units: tuple[str, ...] = tuple(r.extra_units)
    if r.observer == "input-disturbance":
        extra = extra or tuple(f"d_{c}" for c in cnames)
        extra_units = extra_units or tuple(cunits)
        if len(extra) != m:
            problems.append(f"extra_states: the input-disturbance estimator has one state per control ({m}), got "
                            f"{len(extra)}")
    clash = [e for e in extra if e in states]
    if clash:
        problems.append(f"extra_states: {clash} are already states of {model.name}")
    ne = len(extra)
    L_given = _given(r.L, (n + ne, p), "L", "estimator states x outputs", problems)
    obs_given = None
    if r.observer == "matrices":
        shapes = {"observer_A": (n + ne, n + ne), "observer_B": (n + ne, m), "observer_C": (p, n + ne),
                  "observer_D": (p, m)}
        obs_given = {k[-1]: _given(getattr(r, k), sh, k, "estimator model", problems) for k, sh in shapes.items()}
    K_extra = _given(r.K_extra, (m, ne), "K_extra", "controls x extra states", problems)
    if K_extra is None and ne and r.observer == "input-disturbance" and est == "kalman" \
            and r.controller in ("lqr", "lqg"):
        K_extra = np.eye(m)  # u = u_op - K dxhat - d_hat: the estimated input disturbance is cancelled
    if problems:
        raise InputError(problems)

    # operating point: the design point of operating_point (or the default), the controller's x_op / u_op
    op_kwargs = dict(r.operating_point)
    twin_pi = None
    if r.controller == "delayed-pi" and r.K0 is None and model.name == "twin-rotor":
        from labsuite.control.design.twin_delay import H_S, PHI0_RAD, design_twin_delayed_pi

        phi0 = float(op_kwargs.get("phi0_rad", PHI0_RAD))
        twin_pi = design_twin_delayed_pi(phi0_rad=phi0, h_s=H_S if r.delay_s is None else float(r.delay_s),
                                         variant=dict(model.variant), parameters=dict(model.parameter_values))
        op_kwargs = {"phi0_rad": phi0, **op_kwargs}
    op, x_op, u_op, u_all = _controller_op(r, model, op_kwargs)
    dt_s = float(r.dt_s)
    sample_time_s = r.sample_time_s
    if r.controller == "delayed-pi" and sample_time_s is None:
        ratio = 0.01 / dt_s
        sample_time_s = 0.01 if abs(ratio - round(ratio)) < 1e-9 and ratio >= 1 else dt_s
    Ts = float(dt_s if sample_time_s is None else sample_time_s)

    # the plant FMU
    fmu_path = Path(r.plant_fmu) if r.plant_fmu is not None else _labsuite_fmu(model, r.fmi_version)
    start = {k: float(v) for k, v in r.start_values.items()}
    start.update({k: float(v) for k, v in r.true_parameters.items()})
    start.update({k: float(v) for k, v in r.initial_state.items()})
    plant = FMUBlock(fmu_path, name="plant", start_values=start, interface=r.interface)
    missing = [v for v in (*states, *model.input_names) if v not in {s.name for s in (*plant.outputs, *plant.inputs)}]
    if missing:
        raise InputError(f"plant_fmu '{fmu_path.name}' lacks the model's variables {missing} (states must be "
                         "exposed for state feedback)")
    metadata: dict[str, Any] = {}
    if plant_block is not None:
        plant = plant_block(plant)
        metadata["plant"] = getattr(plant, "description", type(plant).__name__)
    blocks: list[Any] = [plant]
    wires: list[str] = []
    designs: dict[str, Any] = {}
    signals: dict[str, str] = {f"x.{s}": f"plant.{s}" for s in states}
    lin_cache: list[Any] = []

    def lin():
        if not lin_cache:
            lin_cache.append(linearize(model, op))
        return lin_cache[0]

    # measurement chain: plant -> noise (V, per-sample variance) -> encoder; the measurements are recorded
    # whether or not the controller reads them
    y_src = {o: f"plant.{o}" for o in outs}
    if r.measurement_noise:
        blocks.append(MeasurementNoise(list(zip(outs, ounits, strict=True)), V, sample_time_s=Ts, kind=V_KIND,
                                       name="meas"))
        wires += [f"plant.{o} -> meas.{o}" for o in outs]
        y_src = {o: f"meas.{o}" for o in outs}
    x_src = {s: f"plant.{s}" for s in states}  # what the delayed PI law reads of the states
    if r.quantize:
        res = encoder_resolutions(model)
        if r.quant_rad is not None:
            res = {k: float(r.quant_rad) for k in res}
        angles = [o for o in outs if o in res]
        if r.controller == "delayed-pi":  # the law reads every encoder angle quantized
            angles += [s for s in states if s in res and s not in angles]
        units = dict(zip(states, sunits, strict=True)) | dict(zip(outs, ounits, strict=True))
        blocks.append(Quantizer({a: (units[a], res[a]) for a in angles}, name="encoder"))
        wires += [f"{y_src[a] if a in y_src else 'plant.' + a} -> encoder.{a}" for a in angles]
        y_src.update({o: f"encoder.{o}" for o in outs if o in angles})
        if r.controller == "delayed-pi":
            x_src.update({s: f"encoder.{s}" for s in states if s in angles})
    signals |= {f"y.{o}": y_src[o] for o in outs}

    # disturbances: process noise (W, PSD), the sweep and step disturbances into the FMU's disturbance inputs
    sources: list[tuple[str, list[str]]] = []
    if r.process_noise and dist:
        blocks.append(WhiteNoise([(d.name, d.unit) for d in dist], W, sample_time_s=Ts, kind=W_KIND, name="pnoise"))
        sources.append(("pnoise", [d.name for d in dist]))
    if r.sweep is not None and dist:
        kw = dict(r.sweep)
        if "intervals" in kw:
            kw["intervals"] = [tuple(float(x) for x in iv) for iv in kw["intervals"]]
        try:
            blocks.append(FrequencySweep([(d.name, d.unit) for d in dist], name="sweep", **kw))
        except TypeError as exc:
            raise InputError(f"sweep: {exc}") from None
        sources.append(("sweep", [d.name for d in dist]))
    if r.disturbances:
        units = {d.name: d.unit for d in dist}
        blocks.append(Reference({k: (units[k], list(v)) for k, v in r.disturbances.items()}, name="dsteps"))
        sources.append(("dsteps", list(r.disturbances)))
    feeding = {d.name: [s for s, sig in sources if d.name in sig] for d in dist}
    for d in dist:
        if len(feeding[d.name]) == 1:
            wires.append(f"{feeding[d.name][0]}.{d.name} -> plant.{d.name}")
    multi = [d for d in dist if len(feeding[d.name]) > 1]
    if multi:
        k_terms = max(len(feeding[d.name]) for d in multi)
        blocks.append(Sum([(d.name, d.unit) for d in multi], n_terms=k_terms, name="dist"))
        for d in multi:
            fed_by = feeding[d.name]
            wires += [f"{s}.{d.name} -> dist.{d.name}_{j}" for j, s in enumerate(fed_by, start=1)]
            wires.append(f"dist.{d.name} -> plant.{d.name}")
            if len(fed_by) < k_terms:  # the missing terms are zero
                zero = f"zero_{d.name}"
                blocks.append(Reference({d.name: (d.unit, [(-np.inf, 0.0)])}, name=zero))
                wires += [f"{zero}.{d.name} -> dist.{d.name}_{j}" for j in range(len(fed_by) + 1, k_terms + 1)]
    for d in dist:
        if feeding[d.name]:
            signals[f"d.{d.name}"] = (f"{feeding[d.name][0]}.{d.name}" if len(feeding[d.name]) == 1
                                      else f"dist.{d.name}")
    limits = model.input_limits if r.saturate else None

    ctrl = None  # name of a state-feedback controller block that reads the states (true or estimated)
    u_src: dict[str, str] = {}
    ref_block: tuple[dict, list[str]] | None = None
    if r.controller == "open-loop":
        table = {c: (u, [(-np.inf, float(u_op[j])), *[(float(t), float(v)) for t, v in r.u_steps.get(c, ())]])
                 for j, (c, u) in enumerate(zip(cnames, cunits, strict=True))}
        blocks.append(Reference(table, name="u0"))
        u_src = {c: f"u0.{c}" for c in cnames}
        sig = list(zip(cnames, cunits, strict=True))
        if K_given is not None:  # open-loop steps plus a feedback term (e.g. a yaw hold during step tests)
            blocks.append(StateFeedback(K_given, state_names=states, state_units=sunits, control_names=cnames,
                                        control_units=cunits, x0=x_op, u0=np.zeros(m), name="hold",
                                        sample_time_s=Ts))
            wires += [f"plant.{s} -> hold.{s}" for s in states]
            blocks.append(Sum(sig, n_terms=2, name="u_sum"))
            wires += [f"u0.{c} -> u_sum.{c}_1" for c in cnames] + [f"hold.{c} -> u_sum.{c}_2" for c in cnames]
            u_src = {c: f"u_sum.{c}" for c in cnames}
            designs["hold"] = {"K": K_given.tolist()}
        if limits:
            lim = {c: (u, *limits[c]) for c, u in sig if c in limits}
            blocks.append(Saturation(lim, name="u_sat"))
            wires += [f"{u_src[c]} -> u_sat.{c}" for c in lim]
            u_src.update({c: f"u_sat.{c}" for c in lim})
    elif r.controller in ("lqr", "lqg"):
        if K_given is None:
            design = lqr(lin().A, lin().B, Q, R)
            designs["lqr"] = design
            K = design.K
        else:
            K = K_given
            designs["lqr"] = {"K": K.tolist()}
        refs = dict(r.references)
        fb = ne and est == "kalman"  # the estimated extra states (input disturbances) are fed back too
        blocks.append(StateFeedback(np.hstack([K, K_extra]) if fb else K,
                                    state_names=(*states, *extra) if fb else states,
                                    state_units=(*sunits, *extra_units) if fb else sunits, control_names=cnames,
                                    control_units=cunits, x0=np.r_[x_op, np.zeros(ne)] if fb else x_op, u0=u_op,
                                    name="lqr", sample_time_s=Ts, limits=limits, reference_states=tuple(refs)))
        if refs:
            units = dict(zip(states, sunits, strict=True))
            ref_block = ({f"{k}_ref": (units[k], list(v)) for k, v in refs.items()},
                         [f"ref.{k}_ref -> lqr.ref_{k}" for k in refs])
        ctrl = "lqr"
    elif r.controller == "lqi":
        if K_given is None:
            design = lqi(lin().A, lin().B, lin().C, Q, R, Qi, state_names=states)
            designs["lqi"] = design
            Kx, Ki = design.Kx, design.Ki
        else:
            Kx, Ki = K_given, Ki_given
            designs["lqi"] = {"Kx": Kx.tolist(), "Ki": Ki.tolist()}
        refs = dict(r.references)
        blocks.append(IntegralStateFeedback(Kx, Ki, state_names=states, state_units=sunits, output_names=outs,
                                            output_units=ounits, control_names=cnames, control_units=cunits,
                                            x0=x_op, u0=u_op, sample_time_s=Ts, limits=limits,
                                            aw_time_s=r.aw_time_s, references=bool(refs),
                                            ref_weight=float(r.ref_weight), name="lqi"))
        wires += [f"{y_src[o]} -> lqi.y_{o}" for o in outs]
        signals |= {f"int.{o}": f"lqi.int_{o}" for o in outs}
        if refs:
            y0 = model.eval_h(op.x0, op.u0)
            ref_block = ({f"{k}_ref": (u, list(r.references.get(k, [(-np.inf, float(yv))])))
                          for k, u, yv in zip(outs, ounits, y0, strict=True)},
                         [f"ref.{k}_ref -> lqi.ref_{k}" for k in outs])
        ctrl = "lqi"
    elif r.controller == "delayed-pi":
        K0, K1 = r.K0, r.K1
        if twin_pi is not None:
            K0, K1 = twin_pi.gains_for(model.state_names)
            designs["twin_delay"] = twin_pi
        elif K0 is None:
            from labsuite.models.helicopter import PAPER_K0, PAPER_K1

            K0, K1 = PAPER_K0, PAPER_K1
        h = 0.01 if r.delay_s is None else float(r.delay_s)
        blocks.append(DelayedPI(K0, K1, delay_s=h, sample_time_s=Ts, state_names=states, state_units=sunits,
                                output_names=outs, output_units=ounits, control_names=cnames, control_units=cunits,
                                x0=x_op, u0=u_op, limits=limits, name="delayed_pi"))
        designs["delayed_pi"] = {"K0": np.asarray(K0).tolist(), "K1": np.asarray(K1).tolist(), "delay_s": h}
        wires += [f"{x_src[s]} -> delayed_pi.{s}" for s in states]
        wires += [f"{y_src[o]} -> delayed_pi.y_{o}" for o in outs]
        wires += [f"delayed_pi.{c} -> plant.{c}" for c in cnames]
        u_src = {c: f"delayed_pi.{c}" for c in cnames}
        signals |= {f"int.{o}": f"delayed_pi.int_{o}" for o in outs}
    else:  # a controller FMU or a user block: wired by name
        blk = (FMUBlock(Path(r.controller_fmu), name="controller") if r.controller == "fmu" else controller_block)
        ctrl_name = blk.name
        problems = []
        for s in blk.inputs:
            if s.name in outs or (s.name.startswith("y_") and s.name[2:] in outs):
                o = s.name if s.name in outs else s.name[2:]
                wires.append(f"{y_src[o]} -> {ctrl_name}.{s.name}")
            elif s.name in states:
                wires.append(f"plant.{s.name} -> {ctrl_name}.{s.name}")
            else:
                problems.append(f"controller {ctrl_name}: input '{s.name}' is neither a plant output (or y_<output>) "
                                f"nor a plant state of {model.name}")
        provided = {s.name for s in blk.outputs}
        problems += [f"controller {ctrl_name}: no output '{c}' (the plant's control)" for c in cnames
                     if c not in provided]
        if problems:
            raise InputError(problems)
        blocks.append(blk)
        wires += [f"{ctrl_name}.{c} -> plant.{c}" for c in cnames]
        u_src = {c: f"{ctrl_name}.{c}" for c in cnames}
    if r.controller == "open-loop":
        wires += [f"{u_src[c]} -> plant.{c}" for c in cnames]
    if ctrl is not None:
        u_src = {c: f"{ctrl}.{c}" for c in cnames}
        wires += [f"{ctrl}.{c} -> plant.{c}" for c in cnames]
        if est in ("true-state", "kalman-monitor"):
            wires += [f"plant.{s} -> {ctrl}.{s}" for s in states]
    signals |= {f"u.{c}": u_src[c] for c in cnames}
    if ref_block is not None:
        blocks.append(Reference(ref_block[0], name="ref"))
        wires += ref_block[1]
    if est in ("kalman", "kalman-monitor"):
        xh0 = x_op.copy()
        for k, v in r.xhat0.items():
            xh0[states.index(k)] = float(v)
        y0 = model.eval_h(x_op, u_all)
        names_e, units_e = (*states, *extra), (*sunits, *extra_units)
        x0_e = np.r_[x_op, np.zeros(ne)]
        if r.observer == "matrices":
            A_o, B_o, C_o, D_o = (obs_given[k] for k in "ABCD")
        elif r.observer == "input-disturbance":
            from labsuite.control.design import augment_disturbance

            A_o, B_o, C_o = augment_disturbance(lin().A, lin().B, lin().C)
            D_o = np.zeros((p, m))
        else:
            A_o, B_o, C_o, D_o = lin().A, lin().B, lin().C, lin().D
        L = L_given
        if L is not None:
            designs["kalman"] = {"L": L.tolist()}
        elif r.observer == "input-disturbance":
            from labsuite.control.design import kalman_disturbance

            designs["kalman"] = kalman_disturbance(lin().A, lin().B, lin().C, lin().G, W, V, Wd)
            L = designs["kalman"].L
        else:  # the steady-state design (the discrete mode computes its own gain from W and V at run time)
            designs["kalman"] = kalman(lin().A, lin().C, lin().G, W, V, H=lin().H)
            L = designs["kalman"].L
        blocks.append(KalmanFilter(A_o, B_o, C_o, D_o, x0=x0_e, u0=u_op, y0=y0, state_names=names_e,
                                   state_units=units_e, control_names=cnames, control_units=cunits,
                                   output_names=outs, output_units=ounits, sample_time_s=Ts, L=L,
                                   G=lin().G if r.kalman_mode == "discrete" else None,
                                   W=W if r.kalman_mode == "discrete" else None,
                                   V=V if r.kalman_mode == "discrete" else None,
                                   xhat0=np.r_[xh0, np.zeros(ne)], mode=r.kalman_mode, name="kalman"))
        wires += [f"{u_src[c]} -> kalman.u_{c}" for c in cnames]
        wires += [f"{y_src[o]} -> kalman.y_{o}" for o in outs]
        signals |= {f"xhat.{s}": f"kalman.{s}_hat" for s in names_e}
        if est == "kalman" and ctrl is not None:
            fed = names_e if (ctrl == "lqr" and ne) else states
            wires += [f"kalman.{s}_hat -> {ctrl}.{s}" for s in fed]
    bounds = ({f"plant.{o.name}": 2.0 for o in model.outputs if o.unit == "rad"} if r.divergence_bounds is None
              else dict(r.divergence_bounds))
    sim = Simulation(blocks, wires, dt_s=dt_s, divergence_bounds=bounds,
                     metadata={"recipe": r.to_dict(), "signals": dict(signals), **metadata})
    return Loop(sim, r, designs, model, Path(fmu_path), signals)
