"""Hand-written C FMUs (Co-Simulation only, Real variables): sampled controllers and deterministic sources.

The CasADi generator (:mod:`labsuite.fmu.codegen`) writes continuous-time models. A sampled law with an exact
delay buffer (the paper's delayed PI) or a time table (references, step disturbances, the frequency sweep) is
written in C instead: ``runtime/sampled_fmi.c`` is the FMI 2.0 / 3.0 Co-Simulation glue, ``runtime/
sampled_model.h`` its contract with a model file (``runtime/sampled_delayed_pi.c``, ``runtime/
sampled_source.c``), and :func:`build_sampled_fmu` writes the model's ``sampled_data.h`` (variables, start
values, constants), the model description, compiles and zips. Every variable is a scalar Real (FMI 3
Float64) whose value reference is its index (0 = ``time``). No Python runs inside the FMU.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
import uuid
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from labsuite.errors import InputError
from labsuite.fmu.build import _write_zip, compile_c, platform_dir
from labsuite.fmu.codegen import RUNTIME_DIR
from labsuite.fmu.description import DEFAULT_EXPERIMENT, LOG_CATEGORIES, build_description
from labsuite.fmu.units import base_unit_exponents

__all__ = ["SAMPLED_GENERATOR_VERSION", "SampledVariable", "build_sampled_fmu", "c_array", "c_double"]

#: Bumped whenever the glue, a model file or the description writer change meaning.
SAMPLED_GENERATOR_VERSION = "1"
_CAUSALITY_CODE = {"independent": "LS_INDEPENDENT", "input": "LS_INPUT", "output": "LS_OUTPUT"}
_GLUE = ("sampled_fmi.c", "sampled_model.h")
_HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
            3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}
_MODEL_FILES = ("sampled_delayed_pi.c", "sampled_source.c")


@dataclass(frozen=True)
class SampledVariable:
    """One scalar Real variable of a hand-written FMU.

    Parameters
    ----------
    name : str
        FMU variable name.
    causality : {"input", "output", "parameter"}
        FMI causality.
    unit : str
        Unit (labsuite's unit strings, e.g. ``"rad"``, ``"V"``, ``"s"``; ``""`` dimensionless).
    description : str
        Description.
    start : float
        Start value (inputs, parameters; ignored for outputs, which are calculated).
    variability : {"continuous", "discrete", "tunable", "fixed"}
        ``discrete`` for a sampled output (piecewise constant), ``tunable`` / ``fixed`` for a parameter.
    depends_on : tuple of str, optional
        Outputs: the inputs they depend on at the same communication point (direct feedthrough).
    """

    name: str
    causality: str
    unit: str
    description: str
    start: float = 0.0
    variability: str = "continuous"
    depends_on: tuple[str, ...] = ()


def c_double(v: float) -> str:
    """A C double literal (``INFINITY`` for infinities; exact round trip through ``repr``)."""
    v = float(v)
    if v != v:
        raise InputError("a NaN cannot be written into an FMU's constants")
    if v in (float("inf"), float("-inf")):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    return repr(v)


def c_array(ctype: str, name: str, values: Sequence, *, fmt=None) -> str:
    """``static const <ctype> name[] = {...};`` (at least one element: C forbids empty arrays)."""
    fmt = fmt or (c_double if ctype == "double" else str)
    vals = [fmt(v) for v in values] or ["0"]
    return f"static const {ctype} {name}[{len(vals)}] = {{{', '.join(vals)}}};\n"


def _unit_defs(parent: ET.Element, units: set[str]) -> None:
    ud = ET.SubElement(parent, "UnitDefinitions")
    for name in sorted(units):
        unit = ET.SubElement(ud, "Unit", name=name)
        exps = base_unit_exponents(name)
        if exps:
            ET.SubElement(unit, "BaseUnit", {k: str(v) for k, v in exps.items()})


def _model_description(*, fmi_version: int, model_name: str, description: str, ident: str, token: str,
                       tool: str, variables: Sequence[SampledVariable], step_s: float) -> str:
    allv = [SampledVariable("time", "independent", "s", "simulation time")] + list(variables)
    vr = {v.name: k for k, v in enumerate(allv)}
    root = ET.Element("fmiModelDescription")
    common = {"modelName": model_name, "description": description, "generationTool": tool,
              "variableNamingConvention": "structured"}
    units = {v.unit for v in allv if v.unit}
    experiment = DEFAULT_EXPERIMENT | {"stepSize": repr(float(step_s))}
    experiment.pop("tolerance", None)
    outputs = [v for v in allv if v.causality == "output"]

    def attrs(v: SampledVariable) -> dict[str, str]:
        a = {"name": v.name, "valueReference": str(vr[v.name]), "description": v.description,
             "causality": v.causality, "variability": v.variability}
        if v.causality == "parameter":
            a["initial"] = "exact"
        elif v.causality == "output":
            a["initial"] = "calculated"
        return a

    def common_elements() -> None:  # after the interface element, in both versions' schema order
        _unit_defs(root, units)
        lc = ET.SubElement(root, "LogCategories")
        for name, desc in LOG_CATEGORIES:
            ET.SubElement(lc, "Category", name=name, description=desc)
        ET.SubElement(root, "DefaultExperiment", experiment)

    if fmi_version == 2:
        root.attrib.update({"fmiVersion": "2.0", **common, "guid": token, "numberOfEventIndicators": "0"})
        cs = ET.SubElement(root, "CoSimulation", modelIdentifier=ident, canHandleVariableCommunicationStepSize="true",
                           canInterpolateInputs="false", maxOutputDerivativeOrder="0", canGetAndSetFMUstate="false",
                           canSerializeFMUstate="false", providesDirectionalDerivative="false",
                           canNotUseMemoryManagementFunctions="false")
        sf = ET.SubElement(cs, "SourceFiles")
        ET.SubElement(sf, "File", name="sampled_fmi.c")
        common_elements()
        mv = ET.SubElement(root, "ModelVariables")
        for v in allv:
            sv = ET.SubElement(mv, "ScalarVariable", attrs(v))
            real = ET.SubElement(sv, "Real", {"unit": v.unit} if v.unit else {})
            if v.causality in ("input", "parameter"):
                real.set("start", repr(float(v.start)))
        ms = ET.SubElement(root, "ModelStructure")
        if outputs:
            outs = ET.SubElement(ms, "Outputs")
            for v in outputs:
                ET.SubElement(outs, "Unknown", index=str(vr[v.name] + 1),
                              dependencies=" ".join(str(vr[d] + 1) for d in v.depends_on))
            ini = ET.SubElement(ms, "InitialUnknowns")
            for v in outputs:
                deps = [vr[d] + 1 for d in v.depends_on]
                deps += [vr[p.name] + 1 for p in allv if p.causality == "parameter"]
                ET.SubElement(ini, "Unknown", index=str(vr[v.name] + 1), dependencies=" ".join(map(str, sorted(deps))))
    else:
        root.attrib.update({"fmiVersion": "3.0", **common, "instantiationToken": token})
        ET.SubElement(root, "CoSimulation", modelIdentifier=ident, canHandleVariableCommunicationStepSize="true",
                      maxOutputDerivativeOrder="0", hasEventMode="false", canGetAndSetFMUState="false",
                      canSerializeFMUState="false", providesDirectionalDerivatives="false",
                      providesAdjointDerivatives="false")
        common_elements()
        mv = ET.SubElement(root, "ModelVariables")
        for v in allv:
            fv = ET.SubElement(mv, "Float64", attrs(v))
            if v.unit:
                fv.set("unit", v.unit)
            if v.causality in ("input", "parameter"):
                fv.set("start", repr(float(v.start)))
        ms = ET.SubElement(root, "ModelStructure")
        for v in outputs:
            ET.SubElement(ms, "Output", valueReference=str(vr[v.name]),
                          dependencies=" ".join(str(vr[d]) for d in v.depends_on))
        for v in outputs:
            deps = [vr[d] for d in v.depends_on] + [vr[p.name] for p in allv if p.causality == "parameter"]
            ET.SubElement(ms, "InitialUnknown", valueReference=str(vr[v.name]),
                          dependencies=" ".join(map(str, sorted(deps))))
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _check_variables(variables: Sequence[SampledVariable]) -> list[str]:
    problems, seen = [], {"time"}
    names = {v.name for v in variables}
    for v in variables:
        if v.name in seen:
            problems.append(f"variable '{v.name}': name used twice")
        seen.add(v.name)
        ok = {"input": ("continuous",), "output": ("continuous", "discrete"), "parameter": ("tunable", "fixed")}
        if v.causality not in ok or v.variability not in ok[v.causality]:
            problems.append(f"variable '{v.name}': causality {v.causality!r} with variability {v.variability!r} "
                            "(expected input/continuous, output/continuous|discrete, parameter/tunable|fixed)")
        for d in v.depends_on:
            if d not in names or next(x for x in variables if x.name == d).causality != "input":
                problems.append(f"variable '{v.name}': depends on '{d}', which is not an input")
    return problems


def build_sampled_fmu(*, model_file: str, variables: Sequence[SampledVariable], constants_c: str, model_name: str,
                      description: str, model_identifier: str, fmi_version: int, out_path: str | Path,
                      step_s: float = 1e-3, resources: Mapping[str, bytes] | None = None) -> Path:
    """Write a hand-written C FMU (Co-Simulation, FMI 2.0 or 3.0).

    Parameters
    ----------
    model_file : str
        The model's C file in ``runtime/`` (``"sampled_delayed_pi.c"`` or ``"sampled_source.c"``).
    variables : sequence of SampledVariable
        The variables after ``time`` (value references 1, 2, ... in this order).
    constants_c : str
        C text appended to ``sampled_data.h``: the model's constants (sizes, value-reference tables, gains).
        The names ``LS_VR_<name>`` are not defined for it; it refers to value references by number.
    model_name, description, model_identifier : str
        Identity (the identifier is the shared library's name, a C identifier).
    fmi_version : {2, 3}
        FMI version.
    out_path : str or Path
        The ``.fmu`` to write.
    step_s : float
        ``DefaultExperiment stepSize`` in s.
    resources : mapping of str to bytes, optional
        Extra files (``resources/...`` paths) to put into the FMU.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        Bad variables or FMI version.
    BuildError
        Compilation failed.
    """
    import re

    from labsuite import __version__

    problems = _check_variables(variables)
    if fmi_version not in (2, 3):
        problems.append(f"fmi_version = {fmi_version!r}: expected 2 or 3")
    if model_file not in _MODEL_FILES:
        problems.append(f"model_file = {model_file!r}: expected one of {', '.join(_MODEL_FILES)}")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", model_identifier):
        problems.append(f"model_identifier = {model_identifier!r}: expected a C identifier")
    if problems:
        raise InputError(problems)
    glue = {name: (RUNTIME_DIR / name).read_text() for name in (*_GLUE, model_file, *_HEADERS[fmi_version])}
    payload = json.dumps({"v": SAMPLED_GENERATOR_VERSION, "fmi": fmi_version, "name": model_name,
                          "id": model_identifier, "vars": [vars(v) for v in variables], "c": constants_c,
                          "glue": glue}, sort_keys=True, default=list)
    token = "{" + str(uuid.UUID(hashlib.sha256(payload.encode()).hexdigest()[:32])) + "}"
    codes = [_CAUSALITY_CODE.get(v.causality, "LS_FIXED" if v.variability == "fixed" else "LS_TUNABLE")
             for v in variables]
    data = ("/* sampled_data.h - generated by labsuite.fmu.sampled for " + model_name + " */\n"
            "#ifndef LS_SAMPLED_DATA_H\n#define LS_SAMPLED_DATA_H\n#include <math.h>\n"
            f"#define LS_FMI {fmi_version}\n#define LS_MODEL_FILE \"{model_file}\"\n#define LS_TOKEN \"{token}\"\n"
            f"#define LS_NV {len(variables) + 1}\n"
            + c_array("int", "ls_causality", ["LS_INDEPENDENT", *codes])
            + c_array("double", "ls_start", [0.0, *[v.start if v.causality != "output" else 0.0 for v in variables]])
            + "/* value references: " + ", ".join(f"{k + 1} {v.name}" for k, v in enumerate(variables)) + " */\n"
            + constants_c + "#endif\n")
    sources = glue | {"sampled_data.h": data}
    tool = f"labsuite {__version__} (sampled FMU generator {SAMPLED_GENERATOR_VERSION})"
    md = _model_description(fmi_version=fmi_version, model_name=model_name, description=description,
                            ident=model_identifier, token=token, tool=tool, variables=variables, step_s=step_s)
    files: dict[str, bytes] = {"modelDescription.xml": md.encode()}
    for name, text in sources.items():
        files[f"sources/{name}"] = text.encode()
    if fmi_version == 3:
        files["sources/buildDescription.xml"] = build_description(model_identifier=model_identifier,
                                                                  source_files=("sampled_fmi.c",)).encode()
    for name, blob in (resources or {}).items():
        files[name] = blob
    with tempfile.TemporaryDirectory(prefix="labsuite-sampled-") as tmp:
        src = Path(tmp, "sources")
        src.mkdir()
        for name, text in sources.items():
            (src / name).write_text(text)
        so = Path(tmp, f"{model_identifier}.so")
        compile_c([src / "sampled_fmi.c"], so, include=src, extra_flags=("-std=c99", "-Wall"),
                  warnings_are_errors=True)
        files[f"binaries/{platform_dir(fmi_version)}/{model_identifier}.so"] = so.read_bytes()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    _write_zip(out, files)
    return out
