"""The loop recipe: one declarative, validated description of a closed loop, and the one function that builds it.

A :class:`LoopRecipe` says which plant (registry name, variant, parameters, or a plant FMU), which
controller (open loop, LQR, LQG, the paper's delayed PI, the integral-action LQG ``lqi``, a controller
FMU, or a user block) with its design inputs, which estimator, which noise (W, V, seed), references,
disturbances (steps and the paper's frequency sweep), saturation, quantization, and the master step and
sample times. :func:`build_loop_simulation` turns it into a wired :class:`~labsuite.cosim.Simulation`;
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

    [loop.controller]
    kind = "lqg"                                # open-loop | lqr | lqg | delayed-pi | lqi | fmu
    Q = [100.0, 1.0, ...]                       # diagonal or full matrix; default: default_weights()
    R = [1.0, 1.0]
    sample_time_s = 0.001                       # default: the master step (delayed PI: 0.01 s)
    saturate = true

    [loop.noise]
    process = true                              # W on the disturbance inputs (PSD)
    measurement = true                          # V on the outputs (per-sample variance)
    W = [1.3e-6, 1.7e-6]
    V = [8.6e-4, 3.0e-4]
    seed = 0
    quantize = false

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
    kalman.<state>_hat -> lqr.<state>
    lqr.<controls> -> plant.<controls>                (saturated at model.input_limits)
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from labsuite.control.blocks.loops import CONTROLLERS, default_weights, encoder_resolutions
from labsuite.errors import InputError, suggest

__all__ = ["RECIPE_VERSION", "CONTROLLERS", "ESTIMATORS", "LoopRecipe", "Loop", "build_loop_simulation",
           "load_recipe", "is_recipe_file", "recipe_from_dict", "rerun", "SECTIONS"]

#: Format version written as ``[loop] recipe = 1``.
RECIPE_VERSION = 1
#: Estimators: ``kalman`` (the Kalman filter), ``true-state`` (the plant FMU's states, an ideal sensor).
ESTIMATORS = ("kalman", "true-state")

#: TOML section -> ((TOML key, field name), ...).
SECTIONS: dict[str, tuple[tuple[str, str], ...]] = {
    "plant": (("name", "plant"), ("variant", "variant"), ("parameters", "parameters"), ("fmu", "plant_fmu"),
              ("fmi_version", "fmi_version"), ("interface", "interface"), ("initial_state", "initial_state"),
              ("start_values", "start_values"), ("operating_point", "operating_point")),
    "controller": (("kind", "controller"), ("Q", "Q"), ("R", "R"), ("Qi", "Qi"), ("aw_time_s", "aw_time_s"),
                   ("K0", "K0"), ("K1", "K1"), ("delay_s", "delay_s"), ("fmu", "controller_fmu"),
                   ("estimator", "estimator"), ("kalman_mode", "kalman_mode"), ("xhat0", "xhat0"),
                   ("saturate", "saturate"), ("sample_time_s", "sample_time_s")),
    "noise": (("process", "process_noise"), ("measurement", "measurement_noise"), ("W", "W"), ("V", "V"),
              ("seed", "seed"), ("quantize", "quantize")),
    "disturbances": (("steps", "disturbances"), ("sweep", "sweep")),
    "run": (("dt_s", "dt_s"), ("t_final_s", "t_final_s"), ("engine", "engine"),
            ("divergence_bounds", "divergence_bounds")),
}
_MATRICES = ("Q", "R", "Qi", "W", "V", "K0", "K1")
_NAME_MAPS = ("parameters", "initial_state", "start_values", "operating_point", "xhat0", "divergence_bounds")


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
    estimator : {"kalman", "true-state"}, optional
        Default: ``kalman`` for ``lqg`` and ``lqi``, ``true-state`` for ``lqr``.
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
        if self.estimator == "kalman" and self.controller not in ("lqr", "lqg", "lqi"):
            problems.append(f"estimator = 'kalman' is for the lqr, lqg and lqi controllers, not '{self.controller}'")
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
        for name in ("sample_time_s", "delay_s", "aw_time_s"):
            v = getattr(self, name)
            if v is not None and (not _is_number(v) or not v > 0):
                problems.append(f"{name} = {v!r}: expected a finite time > 0 s (or leave it out)")
        for name in _NAME_MAPS:
            v = getattr(self, name)
            if v is None and name == "divergence_bounds":
                continue
            if not isinstance(v, Mapping) or not all(_is_number(x) for x in v.values()):
                problems.append(f"{name} = {v!r}: expected a table of name = finite number")
        for name in _MATRICES:
            v = getattr(self, name)
            if v is None:
                continue
            try:
                a = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                a = None
            if a is None or a.ndim not in (1, 2) or a.size == 0 or not np.all(np.isfinite(a)):
                problems.append(f"{name} = {v!r}: expected a list of finite numbers (diagonal) or a matrix")
        for name in ("references", "disturbances"):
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

    # -- derived ----------------------------------------------------------------------------------------------------
    @property
    def estimator_used(self) -> str | None:
        """The estimator in the loop: the given one, else ``kalman`` for lqg/lqi, ``true-state`` for lqr."""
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
    """

    simulation: Any
    recipe: LoopRecipe
    designs: Mapping[str, Any]
    model: Any
    fmu_path: Path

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


def build_loop_simulation(recipe: LoopRecipe | Mapping[str, Any], *, model=None, controller_block=None) -> Loop:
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

    Returns
    -------
    Loop

    Raises
    ------
    InputError
        Names that the plant does not have (states, outputs, disturbance inputs), wrong matrix sizes, a
        plant FMU without the model's variables; every problem listed, naming the field.
    """
    from labsuite.control.blocks import (
        DelayedPI,
        FrequencySweep,
        IntegralStateFeedback,
        KalmanFilter,
        MeasurementNoise,
        Quantizer,
        Reference,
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
    dist = [model.inputs[i] for i in model.disturbance_indices]
    for fname, valid, what in (("initial_state", states, "state"), ("xhat0", states, "state"),
                               ("disturbances", [d.name for d in dist], "disturbance input"),
                               ("references", outs if r.controller == "lqi" else states,
                                "output" if r.controller == "lqi" else "state")):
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
    n, m, p, nd = len(states), len(model.control_indices), len(outs), len(dist)
    Q = _matrix(r.Q, weights["Q"], n, "Q", problems)
    R = _matrix(r.R, weights["R"], m, "R", problems)
    W = _matrix(r.W, weights["W"], nd, "W", problems)
    V = _matrix(r.V, weights["V"], p, "V", problems)
    Qi = _matrix(r.Qi, np.eye(p), p, "Qi", problems)
    if problems:
        raise InputError(problems)

    op_kwargs = dict(r.operating_point)
    twin_pi = None
    if r.controller == "delayed-pi" and r.K0 is None and model.name == "twin-rotor":
        from labsuite.control.design.twin_delay import H_S, PHI0_RAD, design_twin_delayed_pi

        phi0 = float(op_kwargs.get("phi0_rad", PHI0_RAD))
        twin_pi = design_twin_delayed_pi(phi0_rad=phi0, h_s=H_S if r.delay_s is None else float(r.delay_s),
                                         variant=dict(model.variant), parameters=dict(model.parameter_values))
        op_kwargs = {"phi0_rad": phi0, **op_kwargs}
    try:
        op = model.operating_point(**op_kwargs) if op_kwargs else model.default_operating_point()
    except TypeError as exc:
        raise InputError(f"operating_point = {op_kwargs!r}: {exc}") from None
    dt_s = float(r.dt_s)
    sample_time_s = r.sample_time_s
    if r.controller == "delayed-pi" and sample_time_s is None:
        ratio = 0.01 / dt_s
        sample_time_s = 0.01 if abs(ratio - round(ratio)) < 1e-9 and ratio >= 1 else dt_s
    Ts = float(dt_s if sample_time_s is None else sample_time_s)
    if r.plant_fmu is not None:
        fmu_path = Path(r.plant_fmu)
    else:
        from labsuite.fmu import ensure_fmu

        fmu_path = ensure_fmu(model, fmi_version=r.fmi_version)
    start = {k: float(v) for k, v in r.start_values.items()}
    start.update({k: float(v) for k, v in r.initial_state.items()})
    plant = FMUBlock(fmu_path, name="plant", start_values=start, interface=r.interface)
    missing = [v for v in (*states, *model.input_names) if v not in {s.name for s in (*plant.outputs, *plant.inputs)}]
    if missing:
        raise InputError(f"plant_fmu '{fmu_path.name}' lacks the model's variables {missing} (states must be "
                         "exposed for state feedback)")
    blocks: list[Any] = [plant]
    wires: list[str] = []
    designs: dict[str, Any] = {}
    ci = list(model.control_indices)
    controls = [model.inputs[i] for i in ci]
    lin = linearize(model, op)

    # disturbances: process noise, the sweep and step disturbances into the FMU's disturbance inputs
    sources: list[tuple[str, list[str]]] = []
    if r.process_noise and dist:
        blocks.append(WhiteNoise([(d.name, d.unit) for d in dist], W, sample_time_s=Ts, kind="psd", name="pnoise"))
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
    for d in dist:
        feeding = [s for s, sig in sources if d.name in sig]
        if len(feeding) == 1:
            wires.append(f"{feeding[0]}.{d.name} -> plant.{d.name}")
    multi = [d for d in dist if sum(d.name in sig for _, sig in sources) > 1]
    if multi:
        k_terms = max(sum(d.name in sig for _, sig in sources) for d in multi)
        blocks.append(Sum([(d.name, d.unit) for d in multi], n_terms=k_terms, name="dist"))
        for d in multi:
            feeding = [s for s, sig in sources if d.name in sig]
            wires += [f"{s}.{d.name} -> dist.{d.name}_{j}" for j, s in enumerate(feeding, start=1)]
            wires.append(f"dist.{d.name} -> plant.{d.name}")
            if len(feeding) < k_terms:  # the missing terms are zero
                zero = f"zero_{d.name}"
                blocks.append(Reference({d.name: (d.unit, [(-np.inf, 0.0)])}, name=zero))
                wires += [f"{zero}.{d.name} -> dist.{d.name}_{j}" for j in range(len(feeding) + 1, k_terms + 1)]

    # measurement chain
    meas = "plant"
    measured = r.controller in ("lqg", "delayed-pi", "lqi", "fmu", "block") or r.estimator_used == "kalman"
    if r.measurement_noise and measured:
        blocks.append(MeasurementNoise([(o.name, o.unit) for o in model.outputs], V, sample_time_s=Ts, name="meas"))
        wires += [f"plant.{o} -> meas.{o}" for o in outs]
        meas = "meas"
    if r.quantize and measured:
        res = encoder_resolutions(model)
        blocks.append(Quantizer({o.name: (o.unit, res[o.name]) for o in model.outputs}, name="encoder"))
        wires += [f"{meas}.{o} -> encoder.{o}" for o in outs]
        meas = "encoder"

    ctrl = None  # name of the controller block
    if r.controller == "open-loop":
        blocks.append(Reference({c.name: (c.unit, [(-np.inf, float(op.u0[i]))]) for c, i in zip(controls, ci,
                                                                                             strict=True)},
                                name="u0"))
        wires += [f"u0.{c.name} -> plant.{c.name}" for c in controls]
    elif r.controller in ("lqr", "lqg"):
        design = lqr(lin.A, lin.B, Q, R)
        designs["lqr"] = design
        refs = dict(r.references)
        blocks.append(StateFeedback.from_model(model, design.K, op, name="lqr", sample_time_s=Ts, saturate=r.saturate,
                                               reference_states=tuple(refs)))
        if refs:
            units = {v.name: v.unit for v in model.states}
            blocks.append(Reference({f"{k}_ref": (units[k], list(v)) for k, v in refs.items()}, name="ref"))
            wires += [f"ref.{k}_ref -> lqr.ref_{k}" for k in refs]
        ctrl = "lqr"
    elif r.controller == "lqi":
        design = lqi(lin.A, lin.B, lin.C, Q, R, Qi, state_names=states)
        designs["lqi"] = design
        refs = dict(r.references)
        blocks.append(IntegralStateFeedback.from_model(model, design.Kx, design.Ki, op, sample_time_s=Ts, name="lqi",
                                                       saturate=r.saturate, aw_time_s=r.aw_time_s,
                                                       references=bool(refs)))
        wires += [f"{meas}.{o} -> lqi.y_{o}" for o in outs]
        if refs:
            units = {v.name: v.unit for v in model.outputs}
            blocks.append(Reference({f"{k}_ref": (units[k], list(r.references.get(k, [(-np.inf, float(y0)) ])))
                                     for k, y0 in zip(outs, model.eval_h(op.x0, op.u0), strict=True)}, name="ref"))
            wires += [f"ref.{k}_ref -> lqi.ref_{k}" for k in outs]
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
        blocks.append(DelayedPI.from_model(model, K0, K1, op, delay_s=h, sample_time_s=Ts, saturate=r.saturate))
        designs["delayed_pi"] = {"K0": np.asarray(K0).tolist(), "K1": np.asarray(K1).tolist(), "delay_s": h}
        wires += [f"plant.{s} -> delayed_pi.{s}" for s in states]
        wires += [f"{meas}.{o} -> delayed_pi.y_{o}" for o in outs]
        wires += [f"delayed_pi.{c.name} -> plant.{c.name}" for c in controls]
    else:  # a controller FMU or a user block: wired by name
        blk = (FMUBlock(Path(r.controller_fmu), name="controller") if r.controller == "fmu" else controller_block)
        ctrl_name = blk.name
        problems = []
        for s in blk.inputs:
            if s.name in outs or (s.name.startswith("y_") and s.name[2:] in outs):
                o = s.name if s.name in outs else s.name[2:]
                wires.append(f"{meas}.{o} -> {ctrl_name}.{s.name}")
            elif s.name in states:
                wires.append(f"plant.{s.name} -> {ctrl_name}.{s.name}")
            else:
                problems.append(f"controller {ctrl_name}: input '{s.name}' is neither a plant output (or y_<output>) "
                                f"nor a plant state of {model.name}")
        provided = {s.name for s in blk.outputs}
        problems += [f"controller {ctrl_name}: no output '{c.name}' (the plant's control)" for c in controls
                     if c.name not in provided]
        if problems:
            raise InputError(problems)
        blocks.append(blk)
        wires += [f"{ctrl_name}.{c.name} -> plant.{c.name}" for c in controls]

    if ctrl is not None:
        wires += [f"{ctrl}.{c.name} -> plant.{c.name}" for c in controls]
        if r.estimator_used == "true-state":
            wires += [f"plant.{s} -> {ctrl}.{s}" for s in states]
        else:
            kd = kalman(lin.A, lin.C, lin.G, W, V, H=lin.H)
            designs["kalman"] = kd
            x_init = op.x0.copy()
            for k, v in r.xhat0.items():
                x_init[states.index(k)] = float(v)
            blocks.append(KalmanFilter.from_model(model, lin, op, sample_time_s=Ts, L=kd.L, W=W, V=V, xhat0=x_init,
                                                  mode=r.kalman_mode, name="kalman"))
            wires += [f"{meas}.{o} -> kalman.y_{o}" for o in outs]
            wires += [f"{ctrl}.{c.name} -> kalman.u_{c.name}" for c in controls]
            wires += [f"kalman.{s}_hat -> {ctrl}.{s}" for s in states]
    bounds = ({f"plant.{o.name}": 2.0 for o in model.outputs if o.unit == "rad"} if r.divergence_bounds is None
              else dict(r.divergence_bounds))
    sim = Simulation(blocks, wires, dt_s=dt_s, divergence_bounds=bounds, metadata={"recipe": r.to_dict()})
    return Loop(sim, r, designs, model, Path(fmu_path))
