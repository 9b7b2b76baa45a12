"""PlantModel -> FMU variable table and C sources (CasADi code generation + labsuite's runtime).

The value-reference layout is fixed here and in ``runtime/model.h`` (``LS_VR_*``): 0 = time,
then the states, the state derivatives ``der(x)``, the inputs, the parameters and the computed
outputs, each in model order. An output named like a state must equal that state and is exposed as
the state (causality ``output``), as the plants define them; any other output is a computed output
``y = h(x, u, p)`` with its own value reference (causality ``output``, ``initial="calculated"``),
e.g. the control voltages of an exported controller (:mod:`labsuite.control.export`).
"""

from __future__ import annotations

import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from labsuite.errors import BuildError
from labsuite.models.base import PlantModel

__all__ = [
    "GENERATOR_VERSION",
    "INTERNAL_STEP_MAX_S",
    "RUNTIME_DIR",
    "FIXED_PARAMETER_UNITS",
    "FmuVariable",
    "VariableTable",
    "variable_table",
    "generate_model_sources",
    "runtime_sources",
]

#: Bumped whenever generated code, runtime or model description change meaning.
GENERATOR_VERSION = "2"
#: Maximum internal step of the co-simulation Radau IIA integrator (s).
INTERNAL_STEP_MAX_S = 1e-3
RUNTIME_DIR = Path(__file__).parent / "runtime"
#: Parameters with these units (masses, lengths, inertias, gravity: the rig's geometry) are
#: ``fixed`` parameters; all others (motor, aerodynamic and friction constants) are ``tunable``.
FIXED_PARAMETER_UNITS = frozenset({"kg", "m", "kg.m2", "m/s2"})

_RUNTIME_FILES = {
    2: ("model.h", "engine.h", "engine.c", "fmi2Functions.c", "fmi2Functions.h", "fmi2FunctionTypes.h",
        "fmi2TypesPlatform.h"),
    3: ("model.h", "engine.h", "engine.c", "fmi3Functions.c", "fmi3Functions.h", "fmi3FunctionTypes.h",
        "fmi3PlatformTypes.h"),
}


@dataclass(frozen=True)
class FmuVariable:
    """One scalar FMU variable.

    Parameters
    ----------
    name : str
        Variable name (model name; derivatives ``der(name)``).
    vr : int
        Value reference.
    kind : str
        ``"time"``, ``"state"``, ``"derivative"``, ``"input"``, ``"parameter"`` or ``"output"``
        (a computed output, not a state).
    causality, variability : str
        FMI attributes.
    initial : str or None
        FMI ``initial`` attribute (None: not written).
    start : float or None
        Start value in ``unit`` (None: no start attribute).
    unit : str
        SI unit string.
    description : str
        Description.
    derivative_of : int or None
        For derivatives: the value reference of the state.
    """

    name: str
    vr: int
    kind: str
    causality: str
    variability: str
    initial: str | None
    start: float | None
    unit: str
    description: str
    derivative_of: int | None = None


@dataclass(frozen=True)
class VariableTable:
    """All FMU variables of a model and its structural dependencies.

    Parameters
    ----------
    variables : tuple of FmuVariable
        In value-reference order (``variables[k].vr == k``).
    derivative_deps : dict of int to tuple of int
        Value reference of ``der(x_i)`` -> value references of the states and inputs it depends on
        (structural non-zeros of ``[df/dx, df/du]``).
    output_deps : dict of int to tuple of int
        Output value reference (the state's, or the computed output's) -> states and inputs it
        depends on (``[dh/dx, dh/du]``), in increasing value-reference order.
    initial_deps : dict of int to tuple of int
        ``der(x_i)`` and computed outputs -> states, inputs and parameters they depend on at
        initialization, in increasing value-reference order.
    output_states : tuple of int
        For each model output, the index of the state it equals, or -1 for a computed output.
    """

    variables: tuple[FmuVariable, ...]
    derivative_deps: dict[int, tuple[int, ...]]
    output_deps: dict[int, tuple[int, ...]]
    initial_deps: dict[int, tuple[int, ...]]
    output_states: tuple[int, ...]

    def by_name(self, name: str) -> FmuVariable:
        """Return the variable called ``name``."""
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)


def _output_states(model: PlantModel) -> tuple[int, ...]:
    """Per output: the index of the state it equals, or -1 for a computed output (checked)."""
    problems, out = [], []
    taken = {*model.input_names, *model.parameter_names, "time", *(f"der({n})" for n in model.state_names)}
    for k, var in enumerate(model.outputs):
        if var.name not in model.state_names:
            if var.name in taken:
                problems.append(f"{model.name}: output '{var.name}' has the name of another FMU variable")
            out.append(-1)
            continue
        j = model.state_names.index(var.name)
        if not ca.is_equal(ca.simplify(model.y_expr[k] - model.x[j]), ca.SX(0)):
            problems.append(f"{model.name}: output '{var.name}' is not equal to state '{var.name}' (an output "
                            f"named like a state must be that state; name a computed output differently)")
        out.append(j)
    if len(set(model.output_names)) != len(model.output_names):
        problems.append(f"{model.name}: output names are not unique: {', '.join(model.output_names)}")
    if problems:
        raise BuildError("; ".join(problems))
    return tuple(out)


def _structure(expr: ca.SX, wrt: ca.SX) -> list[list[int]]:
    """Column indices of the structural non-zeros of ``d expr / d wrt``, per row."""
    sp = ca.jacobian(expr, wrt).sparsity()
    rows, cols = sp.get_triplet()
    per_row: list[list[int]] = [[] for _ in range(expr.shape[0])]
    for r, c in zip(rows, cols, strict=True):
        per_row[r].append(c)
    return [sorted(v) for v in per_row]


def variable_table(model: PlantModel) -> VariableTable:
    """Build the FMU variable table of ``model`` (start values = the default operating point).

    Parameters
    ----------
    model : PlantModel
        The plant.

    Returns
    -------
    VariableTable

    Raises
    ------
    BuildError
        If an output named like a state is not that state, an output name clashes with another
        variable, or the default operating point is not finite.
    """
    output_states = _output_states(model)
    op = model.default_operating_point()
    if not (np.all(np.isfinite(op.x0)) and np.all(np.isfinite(op.u0))):
        raise BuildError(f"{model.name}: the default operating point is not finite")
    nx, nu = len(model.states), len(model.inputs)
    out_names = set(model.output_names)
    variables = [FmuVariable("time", 0, "time", "independent", "continuous", None, None, "s",
                             "simulation time")]
    for i, s in enumerate(model.states):
        variables.append(FmuVariable(s.name, 1 + i, "state", "output" if s.name in out_names else "local",
                                     "continuous", "exact", float(op.x0[i]), s.unit, s.description))
    for i, s in enumerate(model.states):
        variables.append(FmuVariable(f"der({s.name})", 1 + nx + i, "derivative", "local", "continuous", None,
                                     None, _der_unit(s.unit), f"time derivative of {s.name}",
                                     derivative_of=1 + i))
    for i, u in enumerate(model.inputs):
        desc = f"{u.description} ({u.kind} input)" if u.kind else u.description
        variables.append(FmuVariable(u.name, 1 + 2 * nx + i, "input", "input", "continuous", None,
                                     float(op.u0[i]), u.unit, desc))
    for i, q in enumerate(model.parameters):
        var = "fixed" if q.unit in FIXED_PARAMETER_UNITS else "tunable"
        variables.append(FmuVariable(q.name, 1 + 2 * nx + nu + i, "parameter", "parameter", var, "exact",
                                     float(model.parameter_values[q.name]), q.unit,
                                     f"{q.description} [{q.source}]"))
    np_ = len(model.parameters)
    computed_vr = {}
    for k, o in enumerate(model.outputs):
        if output_states[k] < 0:
            computed_vr[k] = 1 + 2 * nx + nu + np_ + len(computed_vr)
            variables.append(FmuVariable(o.name, computed_vr[k], "output", "output", "continuous", "calculated",
                                         None, o.unit, o.description))
    xu = ca.vertcat(model.x, model.u)
    xup = ca.vertcat(model.x, model.u, model.p)

    def vr_of(col: int) -> int:  # column of [x; u; p] -> value reference
        return 1 + col if col < nx else 1 + nx + col

    der = {1 + nx + i: tuple(vr_of(c) for c in cols) for i, cols in enumerate(_structure(model.xdot_expr, xu))}
    ini = {1 + nx + i: tuple(vr_of(c) for c in cols) for i, cols in enumerate(_structure(model.xdot_expr, xup))}
    outs = {(computed_vr[k] if k in computed_vr else 1 + output_states[k]): tuple(vr_of(c) for c in cols)
            for k, cols in enumerate(_structure(model.y_expr, xu))}
    ini.update({computed_vr[k]: tuple(vr_of(c) for c in cols)
                for k, cols in enumerate(_structure(model.y_expr, xup)) if k in computed_vr})
    return VariableTable(tuple(variables), der, dict(sorted(outs.items())), dict(sorted(ini.items())),
                         output_states)


def _der_unit(unit: str) -> str:
    """Unit of the time derivative of a quantity in ``unit``."""
    if unit.endswith("/s"):
        return unit + "2"
    if unit.endswith("/s2"):
        return unit[:-1] + "3"
    return unit + "/s" if unit not in ("", "1") else "1/s"


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_double(v: float) -> str:
    return format(float(v), ".17g")


def generate_model_sources(model: PlantModel, *, model_identifier: str, instantiation_token: str,
                           table: VariableTable) -> dict[str, str]:
    """Generate ``config.h``, ``model_data.c``, ``model_eqs.c`` and ``model_eqs.h`` for ``model``.

    Parameters
    ----------
    model : PlantModel
        The plant.
    model_identifier : str
        C identifier of the FMU (also the prefix of the generated CasADi functions).
    instantiation_token : str
        GUID / instantiation token written into the model description.
    table : VariableTable
        The variable table (:func:`variable_table`).

    Returns
    -------
    dict of str to str
        File name -> content.
    """
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", model_identifier):
        raise BuildError(f"model_identifier '{model_identifier}' is not a C identifier")
    pre = f"{model_identifier}_"
    x, u, p = model.x, model.u, model.p
    # common-subexpression elimination makes f ~18 % cheaper (398 -> 327 instructions, twin rotor)
    opts = {"cse": True}
    funcs = [
        ca.Function(pre + "f", [x, u, p], [ca.densify(model.xdot_expr)], ["x", "u", "p"], ["xdot"], opts),
        ca.Function(pre + "jac_f", [x, u, p], [ca.densify(ca.jacobian(model.xdot_expr, x)),
                                               ca.densify(ca.jacobian(model.xdot_expr, u))],
                    ["x", "u", "p"], ["A", "B"], opts),
        ca.Function(pre + "h", [x, u, p], [ca.densify(model.y_expr)], ["x", "u", "p"], ["y"], opts),
        ca.Function(pre + "jac_h", [x, u, p], [ca.densify(ca.jacobian(model.y_expr, x)),
                                               ca.densify(ca.jacobian(model.y_expr, u))],
                    ["x", "u", "p"], ["C", "D"], opts),
    ]
    gen = ca.CodeGenerator("model_eqs.c", {"with_header": True, "casadi_real": "double", "with_export": False,
                                           "prefix": pre})
    for fn in funcs:
        gen.add(fn)
    with tempfile.TemporaryDirectory() as tmp:
        gen.generate(tmp + "/")
        eqs_c = Path(tmp, "model_eqs.c").read_text()
        eqs_h = Path(tmp, "model_eqs.h").read_text()
    nx, nu, np_, ny = len(model.states), len(model.inputs), len(model.parameters), len(model.outputs)
    computed = [k for k, j in enumerate(table.output_states) if j < 0]
    config = "\n".join([
        f"/* config.h - generated by labsuite FMU generator {GENERATOR_VERSION} for {model.name}. */",
        "#ifndef LS_CONFIG_H", "#define LS_CONFIG_H",
        f"#define LS_MODEL_IDENTIFIER {_c_string(model_identifier)}",
        f"#define LS_INSTANTIATION_TOKEN {_c_string(instantiation_token)}",
        f"#define LS_NX {nx}", f"#define LS_NU {nu}", f"#define LS_NP {np_}", f"#define LS_NY {ny}",
        f"#define LS_NYC {len(computed)}",
        f"#define LS_H_MAX_S {_c_double(INTERNAL_STEP_MAX_S)}",
        "#endif", ""])
    params = [v for v in table.variables if v.kind == "parameter"]

    def arr(ctype: str, name: str, size: str, items: list[str]) -> str:
        return f"const {ctype} {name}[{size}] = {{{', '.join(items)}}};"

    wrappers = []
    for fname, ins, outs in (("f", "x, u, p", ["xdot"]), ("jac_f", "x, u, p", ["A", "B"]),
                             ("h", "x, u, p", ["y"]), ("jac_h", "x, u, p", ["C", "D"])):
        cf = pre + fname
        sig = ", ".join(f"double *{o}" for o in outs)
        res = "\n".join(f"    res[{k}] = {o};" for k, o in enumerate(outs))
        wrappers.append(f"""int ls_eval_{fname}(const double *x, const double *u, const double *p, {sig}) {{
    const casadi_real *arg[{cf}_SZ_ARG + 1];
    casadi_real *res[{cf}_SZ_RES + 1];
    casadi_int iw[{cf}_SZ_IW + 1];
    casadi_real w[{cf}_SZ_W + 1];
    arg[0] = x;
    arg[1] = u;
    arg[2] = p;
{res}
    return {cf}(arg, res, iw, w, 0);
}}
""")
        del ins
    data = "\n".join([
        f"/* model_data.c - generated by labsuite FMU generator {GENERATOR_VERSION}: variable tables of "
        f"{model.name}. */",
        '#include "model.h"', '#include "model_eqs.h"', "",
        arr("char *const", "ls_state_names", "LS_NX", [_c_string(s) for s in model.state_names]),
        arr("char *const", "ls_input_names", "LS_NU", [_c_string(s) for s in model.input_names]),
        arr("char *const", "ls_param_names", "LS_NP", [_c_string(s) for s in model.parameter_names]),
        arr("double", "ls_x_start", "LS_NX",
            [_c_double(v.start) for v in table.variables if v.kind == "state"]),  # type: ignore[arg-type]
        arr("double", "ls_u_start", "LS_NU",
            [_c_double(v.start) for v in table.variables if v.kind == "input"]),  # type: ignore[arg-type]
        arr("double", "ls_p_start", "LS_NP", [_c_double(v.start) for v in params]),  # type: ignore[arg-type]
        arr("int", "ls_p_tunable", "LS_NP", ["1" if v.variability == "tunable" else "0" for v in params]),
        arr("int", "ls_p_positive", "LS_NP", ["1" if q.positive else "0" for q in model.parameters]),
        arr("char *const", "ls_output_names", "LS_NY", [_c_string(s) for s in model.output_names]),
        arr("int", "ls_output_state", "LS_NY", [str(j) for j in table.output_states]),
        arr("int", "ls_computed_output", "LS_NYC > 0 ? LS_NYC : 1", [str(k) for k in computed] or ["-1"]),
        "", *wrappers])
    return {"config.h": config, "model_data.c": data, "model_eqs.c": eqs_c, "model_eqs.h": eqs_h}


def runtime_sources(fmi_version: int) -> dict[str, str]:
    """The shared runtime files needed for FMI ``fmi_version`` (file name -> content)."""
    return {name: (RUNTIME_DIR / name).read_text() for name in _RUNTIME_FILES[fmi_version]}


def c_source_files(fmi_version: int) -> tuple[str, ...]:
    """The C translation units of an FMU's sources, in compile order."""
    return (f"fmi{fmi_version}Functions.c", "engine.c", "model_data.c", "model_eqs.c")
