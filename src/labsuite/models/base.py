"""The plant abstraction every downstream layer uses.

A :class:`PlantModel` holds the CasADi symbols of one plant (states ``x``, inputs ``u``,
parameters ``p``), the right-hand side ``f(x, u, p)`` and the output map ``h(x, u, p)`` as
CasADi expressions and Functions, the named and unit-carrying variable lists, the recorded
modelling decisions and the default operating point. It is the one source of truth: the
FMU's C code, the linearization (A, B, C, D, G are Jacobians of ``f`` and ``h``), the report
and the grader all derive from it.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from labsuite.errors import InputError, ModelError, suggest

__all__ = [
    "Variable",
    "Parameter",
    "Decision",
    "OperatingPoint",
    "OperatingRange",
    "PlantModel",
    "load_parameter_file",
    "read_toml",
    "validate_parameter_values",
    "resolve_variant",
    "check_overrides",
    "make_symbols",
    "QuasiSteadyReduction",
    "quasi_steady_reduction",
]


@dataclass(frozen=True)
class Variable:
    """A named, unit-carrying model variable (state, input or output).

    Parameters
    ----------
    name : str
        Identifier used everywhere (FMU variable name, result column), e.g. ``"phi"``.
    unit : str
        SI unit string as written in the FMU (``"rad"``, ``"rad/s"``, ``"A"``, ``"V"``, ``"N.m"``).
    description : str
        Human-readable description.
    kind : str
        For inputs: ``"control"`` (manipulated variable) or ``"disturbance"``; empty otherwise.
    symbol : str
        LaTeX symbol for reports.
    """

    name: str
    unit: str
    description: str
    kind: str = ""
    symbol: str = ""


@dataclass(frozen=True)
class Parameter:
    """A physical parameter with value, unit and provenance.

    Parameters
    ----------
    name : str
        Identifier (``"J_m"``, ``"L_a"``).
    value : float
        Value in SI units (converted from the document where it uses e.g. mH).
    unit : str
        SI unit of ``value``.
    description : str
        What it is.
    source : str
        Where the value comes from (document, table, equation).
    symbol : str
        LaTeX symbol.
    positive : bool
        Whether the value must be strictly positive (masses, lengths, inertias).
    """

    name: str
    value: float
    unit: str
    description: str
    source: str
    symbol: str = ""
    positive: bool = True


@dataclass(frozen=True)
class Decision:
    """One recorded decision on a typo or ambiguity of the source documents.

    Parameters
    ----------
    key : str
        Variant option name (``"offset_torque_sign"``); selectable via ``variant={key: choice}``.
    title : str
        Short title.
    equations : str
        Equation numbers / sections of the document concerned.
    document_says : str
        What the text literally says.
    physics_says : str
        What the derivation from first principles gives.
    choices : tuple of str
        Selectable options; the first one is the default.
    default : str
        The default choice.
    justification : str
        Why the default was chosen and how it is checked.
    """

    key: str
    title: str
    equations: str
    document_says: str
    physics_says: str
    choices: tuple[str, ...]
    default: str
    justification: str


@dataclass(frozen=True)
class OperatingPoint:
    """An equilibrium (or relative equilibrium) ``f(x0, u0, p) = 0``.

    Parameters
    ----------
    x0 : ndarray, shape (n,)
        State in the model's state order and units.
    u0 : ndarray, shape (m,)
        All inputs (controls and disturbances, disturbances normally zero).
    label : str
        Description, e.g. ``"hover at phi0 = 0 rad"``.
    residual : float
        Infinity norm of ``f(x0, u0, p)`` in state-derivative units (relative equilibria
        exclude the cyclic coordinate's rate).
    """

    x0: np.ndarray
    u0: np.ndarray
    label: str
    residual: float = 0.0


@dataclass(frozen=True)
class OperatingRange:
    """The physical range of one operating-point keyword (a rig's mechanical stops).

    Parameters
    ----------
    keyword : str
        Operating-point keyword (``"phi0_rad"``), as accepted by :meth:`PlantModel.operating_point`.
    low, high : float
        Closed range in the keyword's unit; a point outside is refused (:class:`~labsuite.errors.InputError`).
    unit : str
        Unit of ``low`` and ``high``.
    source : str
        Where the range comes from (document, manual, or the labsuite assumption and its reason).
    """

    keyword: str
    low: float
    high: float
    unit: str
    source: str

    def problem(self, value: float) -> str | None:
        """The message for a value outside the range, or None."""
        if self.low <= value <= self.high:
            return None
        return (f"{self.keyword} = {value:g}: outside the rig's range [{self.low:g}, {self.high:g}] {self.unit} "
                f"({self.source})")


class PlantModel:
    """A plant defined symbolically with CasADi.

    Parameters
    ----------
    name : str
        Registry name (``"twin-rotor"``).
    title : str
        Human-readable title.
    states, inputs, outputs : sequence of Variable
        Named variables in vector order.
    parameters : sequence of Parameter
        Parameter definitions in vector order; their ``value`` is the nominal value.
    x, u, p : casadi.SX
        Column symbols for states, inputs and parameters.
    xdot : casadi.SX
        Right-hand side ``f(x, u, p)``.
    y : casadi.SX
        Output map ``h(x, u, p)``.
    variant : mapping of str to str
        The chosen option for every decision.
    decisions : sequence of Decision
        The recorded decisions.
    operating_point : callable
        ``operating_point(model, p_values, **kwargs) -> OperatingPoint``, closed form per plant,
        which also computes the residual.
    energy : casadi.SX, optional
        Total mechanical energy ``E(x, p)`` in J (for conservation checks).
    parameter_values : mapping, optional
        Overrides of the nominal values (already validated).
    description : str
        Equation summary (markdown) for ``labsuite model`` and the report.
    default_operating_point_kwargs : mapping, optional
        Keywords of the default operating point.
    input_limits : mapping, optional
        Input name -> (low, high) actuator limits in the input's unit.
    operating_ranges : sequence of OperatingRange, optional
        Physical ranges of the operating-point keywords; points outside are refused.
    """

    def __init__(self, *, name: str, title: str, states: Sequence[Variable], inputs: Sequence[Variable],
                 outputs: Sequence[Variable], parameters: Sequence[Parameter], x: ca.SX, u: ca.SX,
                 p: ca.SX, xdot: ca.SX, y: ca.SX, variant: Mapping[str, str],
                 decisions: Sequence[Decision], operating_point, energy: ca.SX | None = None,
                 parameter_values: Mapping[str, float] | None = None, description: str = "",
                 default_operating_point_kwargs: Mapping[str, Any] | None = None,
                 input_limits: Mapping[str, tuple[float, float]] | None = None,
                 operating_ranges: Sequence[OperatingRange] = ()):
        self.name = name
        self.title = title
        self.states = tuple(states)
        self.inputs = tuple(inputs)
        self.outputs = tuple(outputs)
        self.parameters = tuple(parameters)
        self.x, self.u, self.p = x, u, p
        self.xdot_expr, self.y_expr = xdot, y
        self.variant = dict(variant)
        self.decisions = tuple(decisions)
        self._operating_point = operating_point
        self._op_kwargs = dict(default_operating_point_kwargs or {})
        self.description = description
        self.input_limits = dict(input_limits or {})
        self.operating_ranges = {r.keyword: r for r in operating_ranges}
        if x.shape != (len(self.states), 1) or u.shape != (len(self.inputs), 1):
            raise ModelError(f"{name}: symbol sizes do not match the variable lists")
        if p.shape != (len(self.parameters), 1) or xdot.shape != x.shape:
            raise ModelError(f"{name}: parameter or right-hand-side size mismatch")
        if y.shape != (len(self.outputs), 1):
            raise ModelError(f"{name}: output size mismatch")
        values = {q.name: q.value for q in self.parameters}
        if parameter_values:
            values.update(parameter_values)
        self.parameter_values: dict[str, float] = values
        self.p_nominal = np.array([values[q.name] for q in self.parameters], dtype=float)
        self.f = ca.Function("f", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])
        self.h = ca.Function("h", [x, u, p], [y], ["x", "u", "p"], ["y"])
        self.jac_f = ca.Function("jac_f", [x, u, p], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)],
                                 ["x", "u", "p"], ["A", "B_all"])
        self.jac_h = ca.Function("jac_h", [x, u, p], [ca.jacobian(y, x), ca.jacobian(y, u)],
                                 ["x", "u", "p"], ["C", "D_all"])
        self.energy_expr = energy
        self.energy = (ca.Function("energy", [x, p], [energy], ["x", "p"], ["E"])
                       if energy is not None else None)

    # -- names -------------------------------------------------------------------------
    @property
    def state_names(self) -> tuple[str, ...]:
        """State names in vector order."""
        return tuple(v.name for v in self.states)

    @property
    def input_names(self) -> tuple[str, ...]:
        """Input names (controls then disturbances) in vector order."""
        return tuple(v.name for v in self.inputs)

    @property
    def output_names(self) -> tuple[str, ...]:
        """Output names in vector order."""
        return tuple(v.name for v in self.outputs)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Parameter names in vector order."""
        return tuple(q.name for q in self.parameters)

    @property
    def control_indices(self) -> tuple[int, ...]:
        """Indices of the manipulated inputs in ``u``."""
        return tuple(i for i, v in enumerate(self.inputs) if v.kind == "control")

    @property
    def disturbance_indices(self) -> tuple[int, ...]:
        """Indices of the disturbance inputs in ``u``."""
        return tuple(i for i, v in enumerate(self.inputs) if v.kind == "disturbance")

    def index(self, group: str, name: str) -> int:
        """Return the index of ``name`` in ``group`` (``"states"``, ``"inputs"``, ``"outputs"``, ``"parameters"``).

        Raises
        ------
        InputError
            If the name is unknown (the nearest valid name is suggested).
        """
        names = {"states": self.state_names, "inputs": self.input_names, "outputs": self.output_names,
                 "parameters": self.parameter_names}[group]
        if name not in names:
            raise InputError(f"{self.name}: unknown {group[:-1]} '{name}'{suggest(name, names)}; "
                             f"expected one of {', '.join(names)}")
        return names.index(name)

    # -- numeric evaluation ------------------------------------------------------------
    def p_vector(self, overrides: Mapping[str, float] | None = None) -> np.ndarray:
        """Parameter vector (nominal values of this instance, with optional overrides)."""
        if not overrides:
            return self.p_nominal.copy()
        values = dict(self.parameter_values)
        problems = validate_parameter_values(self, overrides, require_all=False)
        if problems:
            raise InputError(problems)
        values.update({k: float(v) for k, v in overrides.items()})
        return np.array([values[q.name] for q in self.parameters], dtype=float)

    def eval_f(self, x, u, p=None) -> np.ndarray:
        """Evaluate ``f(x, u, p)`` numerically; ``p`` defaults to this instance's values."""
        p = self.p_nominal if p is None else p
        return np.asarray(self.f(x, u, p), dtype=float).ravel()

    def eval_h(self, x, u, p=None) -> np.ndarray:
        """Evaluate ``h(x, u, p)`` numerically."""
        p = self.p_nominal if p is None else p
        return np.asarray(self.h(x, u, p), dtype=float).ravel()

    def operating_point_problems(self, kwargs: Mapping[str, Any]) -> list[str]:
        """Every problem of operating-point keywords: not a finite number, outside :attr:`operating_ranges`.

        Unknown keywords are left to the plant's ``operating_point`` (and to ``trim_point``), which name
        the valid ones.
        """
        problems = []
        for key, value in kwargs.items():
            if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
                problems.append(f"{self.name}: {key} = {value!r}: expected a number")
            elif not math.isfinite(float(value)):
                problems.append(f"{self.name}: {key} = {value!r}: expected a finite number")
            elif key in self.operating_ranges:
                msg = self.operating_ranges[key].problem(float(value))
                if msg:
                    problems.append(f"{self.name}: {msg}")
        return problems

    def operating_point(self, p=None, **kwargs) -> OperatingPoint:
        """Closed-form operating point of the plant (see the plant module for the keywords).

        Raises
        ------
        InputError
            A keyword that is not a finite number or lies outside the rig's :attr:`operating_ranges`.
        """
        problems = self.operating_point_problems(kwargs)
        if problems:
            raise InputError(problems)
        p = self.p_nominal if p is None else np.asarray(p, dtype=float)
        return self._operating_point(self, p, **kwargs)

    def default_operating_point(self) -> OperatingPoint:
        """The default operating point (FMU start values, design point of the guide/paper)."""
        return self.operating_point(**self._op_kwargs)

    def linearize(self, x0, u0, p=None) -> dict[str, np.ndarray]:
        """Jacobians at ``(x0, u0)``: ``A``, ``B`` (controls), ``G`` (disturbances), ``C``, ``D``, ``H``."""
        p = self.p_nominal if p is None else p
        A, B_all = (np.asarray(m, float) for m in self.jac_f(x0, u0, p))
        C, D_all = (np.asarray(m, float) for m in self.jac_h(x0, u0, p))
        ci, di = list(self.control_indices), list(self.disturbance_indices)
        return {"A": A, "B": B_all[:, ci], "G": B_all[:, di], "C": C, "D": D_all[:, ci], "H": D_all[:, di]}

    def summary(self) -> dict[str, Any]:
        """A JSON-serializable description (names, units, parameters, variant, decisions)."""
        op = self.default_operating_point()
        return {
            "name": self.name,
            "title": self.title,
            "states": _as_dicts(self.states),
            "inputs": _as_dicts(self.inputs),
            "outputs": _as_dicts(self.outputs),
            "parameters": [
                {"name": q.name, "symbol": q.symbol, "value": self.parameter_values[q.name], "unit": q.unit,
                 "description": q.description, "source": q.source} for q in self.parameters
            ],
            "variant": dict(self.variant),
            "decisions": [dict(vars(d)) | {"choices": list(d.choices), "selected": self.variant[d.key]}
                          for d in self.decisions],
            "default_operating_point": {
                "label": op.label,
                "x0": dict(zip(self.state_names, op.x0.tolist(), strict=True)),
                "u0": dict(zip(self.input_names, op.u0.tolist(), strict=True)),
                "residual": op.residual,
            },
            "input_limits": {k: list(v) for k, v in self.input_limits.items()},
            "operating_ranges": {k: {"low": r.low, "high": r.high, "unit": r.unit, "source": r.source}
                                 for k, r in self.operating_ranges.items()},
        }


def _as_dicts(variables: Sequence[Variable]) -> list[dict[str, str]]:
    return [{"name": v.name, "unit": v.unit, "description": v.description, "kind": v.kind,
             "symbol": v.symbol} for v in variables]


def validate_parameter_values(definitions: PlantModel | Sequence[Parameter], values: Mapping[str, Any], *,
                              require_all: bool, origin: str = "parameters") -> list[str]:
    """Check parameter values; return every problem found (empty list when valid).

    Parameters
    ----------
    definitions : PlantModel or sequence of Parameter
        The valid parameters.
    values : mapping
        Name -> value to check.
    require_all : bool
        Whether a missing parameter is a problem.
    origin : str
        Where the values come from (file name), used in the messages.
    """
    params = definitions.parameters if isinstance(definitions, PlantModel) else tuple(definitions)
    by_name = {q.name: q for q in params}
    problems: list[str] = []
    for key, value in values.items():
        if key not in by_name:
            problems.append(f"{origin}: unknown parameter '{key}'{suggest(key, by_name)}")
            continue
        q = by_name[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            problems.append(f"{origin}: parameter '{key}' = {value!r} is not a number (expected {q.unit})")
            continue
        try:
            v = float(value)
        except OverflowError:  # a TOML integer beyond the float range
            v = math.inf
        if not math.isfinite(v):
            problems.append(f"{origin}: parameter '{key}' = {value!r} is not finite (expected a finite "
                            f"value in {q.unit})")
        elif q.positive and v <= 0.0:
            problems.append(f"{origin}: parameter '{key}' = {value!r} must be > 0 ({q.description}, {q.unit})")
    if require_all:
        for q in params:
            if q.name not in values:
                problems.append(f"{origin}: missing parameter '{q.name}' ({q.description}, {q.unit})")
    return problems


def read_toml(path: str | Path, *, what: str) -> dict[str, Any]:
    """Read a UTF-8 TOML file given by the user.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file is, for the messages (``"parameter file"``, ``"spec file"``).

    Raises
    ------
    InputError
        The file is missing, a directory, unreadable, not UTF-8 or not valid TOML (the message names the
        file and what was expected).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{what} '{path}' does not exist") from None
    except IsADirectoryError:
        raise InputError(f"{what} '{path}' is a directory; expected a TOML file") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{what} '{path}' is not UTF-8 text (byte {exc.start}); expected a UTF-8 TOML "
                         "file") from None
    except OSError as exc:
        raise InputError(f"{what} '{path}' cannot be read: {exc.strerror or exc}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{what} '{path}': invalid TOML: {exc}") from None


def load_parameter_file(path: str | Path, parameters: Sequence[Parameter], *, require_all: bool = True
                        ) -> dict[str, float]:
    """Load and validate a parameter TOML file.

    The file holds a ``[parameters]`` table of ``name = value`` (SI units), or
    ``name = {value = ..., unit = "..."}`` entries; the unit, when given, must match.

    Parameters
    ----------
    path : str or Path
        The TOML file.
    parameters : sequence of Parameter
        The plant's parameter definitions.
    require_all : bool
        Whether every parameter must be present.

    Returns
    -------
    dict
        Name -> value in SI units.

    Raises
    ------
    InputError
        Listing every problem (unknown key with suggestion, missing key, NaN, non-positive).
    """
    path = Path(path)
    data = read_toml(path, what="parameter file")
    table = data.get("parameters", data)
    if not isinstance(table, dict):
        raise InputError(f"{path.name}: 'parameters' = {table!r}: expected a table of name = value (SI units)")
    by_name = {q.name: q for q in parameters}
    values: dict[str, Any] = {}
    problems: list[str] = []
    for key, entry in table.items():
        if key in ("plant", "variant", "title"):
            continue
        if isinstance(entry, dict):
            unit = entry.get("unit")
            if key in by_name and unit is not None and unit != by_name[key].unit:
                problems.append(f"{path.name}: parameter '{key}' has unit '{unit}', expected "
                                f"'{by_name[key].unit}'")
            entry = entry.get("value")
        values[key] = entry
    problems += validate_parameter_values(parameters, values, require_all=require_all, origin=path.name)
    if problems:
        raise InputError(problems)
    return {k: float(v) for k, v in values.items()}


def resolve_variant(plant: str, decisions: Sequence[Decision], presets: Mapping[str, Mapping[str, str]],
                    default_preset: str, variant: str | Mapping[str, str] | None) -> dict[str, str]:
    """Full decision -> choice map for a preset name or a partial mapping (optionally with ``"preset"``).

    Parameters
    ----------
    plant : str
        Plant name used in messages.
    decisions : sequence of Decision
        The plant's decisions.
    presets : mapping
        Preset name -> full choice map.
    default_preset : str
        Preset used when ``variant`` is None or a mapping without ``"preset"``.
    variant : str, mapping or None
        What the user asked for.

    Raises
    ------
    InputError
        Unknown preset, decision key or choice (every problem listed, nearest names suggested).
    """
    if variant is None:
        return dict(presets[default_preset])
    if isinstance(variant, str):
        if variant not in presets:
            raise InputError(f"{plant}: unknown variant preset '{variant}'{suggest(variant, presets)}; "
                             f"expected one of {', '.join(presets)}")
        return dict(presets[variant])
    if not isinstance(variant, Mapping):
        raise InputError(f"{plant}: variant = {variant!r}: expected a preset name ({', '.join(presets)}) or a "
                         "table decision = choice")
    problems = []
    preset = variant.get("preset", default_preset)
    if not isinstance(preset, str) or preset not in presets:
        problems.append(f"{plant} variant: unknown preset {preset!r}"
                        f"{suggest(preset, presets) if isinstance(preset, str) else ''}; expected one of "
                        f"{', '.join(presets)}")
        preset = default_preset
    out = dict(presets[preset])
    by_key = {d.key: d for d in decisions}
    for key, choice in variant.items():
        if key == "preset":
            continue
        if key not in by_key:
            problems.append(f"{plant} variant: unknown decision '{key}'{suggest(key, by_key)}")
        elif not isinstance(choice, str) or choice not in by_key[key].choices:
            problems.append(f"{plant} variant: '{key}' = {choice!r} is not one of {', '.join(by_key[key].choices)}")
        else:
            out[key] = choice
    if problems:
        raise InputError(problems)
    return out


def check_overrides(parameters: Sequence[Parameter], overrides: Mapping[str, Any] | None) -> None:
    """Raise :class:`InputError` listing every problem of a parameter-override mapping (None is fine)."""
    if overrides:
        problems = validate_parameter_values(parameters, overrides, require_all=False)
        if problems:
            raise InputError(problems)


def make_symbols(states: Sequence[Variable], inputs: Sequence[Variable], parameters: Sequence[Parameter]):
    """CasADi column symbols ``x``, ``u``, ``p`` of a plant and the name -> parameter-symbol map ``P``."""
    x = ca.SX.sym("x", len(states))
    u = ca.SX.sym("u", len(inputs))
    p = ca.SX.sym("p", len(parameters))
    return x, u, p, {q.name: p[i] for i, q in enumerate(parameters)}


@dataclass(frozen=True)
class QuasiSteadyReduction:
    """A model reduced by singular perturbation: fast states replaced by their quasi-steady values.

    Parameters
    ----------
    x_slow : casadi.SX
        Fresh column symbol of the kept (slow) states.
    xdot_slow : casadi.SX
        Right-hand side of the slow states in ``(x_slow, u, p)``.
    fast_expr : casadi.SX
        The quasi-steady fast states ``z*(x_slow, u, p)`` (the root of the fast equations).
    slow_indices, fast_indices : tuple of int
        Positions of the kept and the eliminated states in the full state vector.
    fast_jacobian : casadi.SX
        ``d f_fast / d z`` (constant in ``z``: the fast equations are affine in ``z``); its eigenvalues are
        the boundary-layer poles, which must have negative real parts for the reduction to be valid
        (Tikhonov).
    x_full : casadi.SX
        The full state symbol the reduction was made from.
    """

    x_slow: ca.SX
    xdot_slow: ca.SX
    fast_expr: ca.SX
    slow_indices: tuple[int, ...]
    fast_indices: tuple[int, ...]
    fast_jacobian: ca.SX
    x_full: ca.SX

    def substitute(self, expr: ca.SX) -> ca.SX:
        """An expression of the full state rewritten in ``(x_slow, u, p)`` (fast states at quasi-steady state)."""
        z = ca.vertcat(*[self.x_full[i] for i in self.fast_indices])
        xs = ca.vertcat(*[self.x_full[i] for i in self.slow_indices])
        out = ca.substitute(expr, z, self.fast_expr_full)
        return ca.substitute(out, xs, self.x_slow)

    @property
    def fast_expr_full(self) -> ca.SX:
        """``z*`` in terms of the full state's slow symbols (before renaming to ``x_slow``)."""
        xs = ca.vertcat(*[self.x_full[i] for i in self.slow_indices])
        return ca.substitute(self.fast_expr, self.x_slow, xs)


def quasi_steady_reduction(x: ca.SX, xdot: ca.SX, fast: Sequence[int]) -> QuasiSteadyReduction:
    """Singular-perturbation reduction: set the fast equations to zero and solve them for the fast states.

    With ``eps z' = g(x_s, z, u, p)`` and ``eps -> 0`` the fast states follow ``g = 0``. The model's own
    expressions ``g = xdot[fast]`` are solved symbolically: they must be affine in ``z`` (checked), so
    ``z* = -(dg/dz)^-1 g(x_s, 0, u, p)`` is exact; ``z*`` is then substituted into the slow equations.
    Nothing is retyped.

    Parameters
    ----------
    x : casadi.SX
        Full state column symbol.
    xdot : casadi.SX
        Full right-hand side.
    fast : sequence of int
        Indices of the fast states to eliminate.

    Returns
    -------
    QuasiSteadyReduction

    Raises
    ------
    ModelError
        Bad indices, fast equations not affine in the fast states, or a structurally singular ``dg/dz``.
    """
    n = x.shape[0]
    fast = tuple(int(i) for i in fast)
    if not fast or len(set(fast)) != len(fast) or any(not 0 <= i < n for i in fast):
        raise ModelError(f"quasi_steady_reduction: fast = {fast}: expected distinct state indices in [0, {n})")
    slow = tuple(i for i in range(n) if i not in fast)
    z = ca.vertcat(*[x[i] for i in fast])
    g = ca.vertcat(*[xdot[i] for i in fast])
    Jz = ca.jacobian(g, z)
    if ca.depends_on(Jz, z):
        raise ModelError("quasi_steady_reduction: the fast equations are not affine in the fast states; "
                         "no closed-form quasi-steady state")
    if ca.sprank(Jz) < len(fast):
        raise ModelError("quasi_steady_reduction: d f_fast / d z is structurally singular")
    g0 = ca.substitute(g, z, ca.SX.zeros(len(fast)))
    z_star = -ca.mtimes(ca.inv(Jz), g0)
    xs_old = ca.vertcat(*[x[i] for i in slow])
    x_slow = ca.SX.sym("x", len(slow))
    rhs = ca.substitute(ca.vertcat(*[xdot[i] for i in slow]), z, z_star)
    rhs = ca.substitute(rhs, xs_old, x_slow)
    return QuasiSteadyReduction(x_slow=x_slow, xdot_slow=rhs, fast_expr=ca.substitute(z_star, xs_old, x_slow),
                                slow_indices=slow, fast_indices=fast,
                                fast_jacobian=ca.substitute(Jz, xs_old, x_slow), x_full=x)
