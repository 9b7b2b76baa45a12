"""FMI 2.0 / 3.0 ``modelDescription.xml`` and FMI 3 ``buildDescription.xml`` writers."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from labsuite.fmu.codegen import VariableTable
from labsuite.fmu.units import base_unit_exponents

__all__ = ["model_description", "build_description", "LOG_CATEGORIES", "DEFAULT_EXPERIMENT"]

LOG_CATEGORIES = (
    ("logStatusError", "errors: calls in the wrong state, unknown value references, rejected values"),
    ("logStatusWarning", "warnings"),
    ("logCalls", "debug: instantiation and set calls"),
)
#: startTime, stopTime (s), stepSize (s), tolerance.
DEFAULT_EXPERIMENT = {"startTime": "0", "stopTime": "10", "stepSize": "0.001", "tolerance": "1e-06"}


def _num(v: float) -> str:
    return repr(float(v))


def _units(table: VariableTable, parent: ET.Element) -> None:
    units = sorted({v.unit for v in table.variables})
    ud = ET.SubElement(parent, "UnitDefinitions")
    for name in units:
        unit = ET.SubElement(ud, "Unit", name=name)
        exps = base_unit_exponents(name)
        if exps:
            ET.SubElement(unit, "BaseUnit", {k: str(v) for k, v in exps.items()})


def _log_categories(parent: ET.Element) -> None:
    lc = ET.SubElement(parent, "LogCategories")
    for name, desc in LOG_CATEGORIES:
        ET.SubElement(lc, "Category", name=name, description=desc)


def _deps(vrs, index) -> str:
    return " ".join(str(index(r)) for r in vrs)


def model_description(*, fmi_version: int, model_name: str, description: str, model_identifier: str,
                      token: str, generation_tool: str, table: VariableTable,
                      source_files: tuple[str, ...]) -> str:
    """Return the ``modelDescription.xml`` text.

    Parameters
    ----------
    fmi_version : {2, 3}
        FMI version.
    model_name, description, model_identifier, token, generation_tool : str
        Identity (``token`` is the FMI 2 GUID / FMI 3 instantiation token).
    table : VariableTable
        Variables and dependencies.
    source_files : tuple of str
        C files in ``sources/`` (listed in FMI 2's ``SourceFiles``).
    """
    root = ET.Element("fmiModelDescription")
    common = {"modelName": model_name, "description": description, "generationTool": generation_tool,
              "variableNamingConvention": "structured"}
    nx = sum(1 for v in table.variables if v.kind == "state")
    if fmi_version == 2:
        root.attrib.update({"fmiVersion": "2.0", **common, "guid": token, "numberOfEventIndicators": "0"})
        flags = {"canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
                 "providesDirectionalDerivative": "true", "canNotUseMemoryManagementFunctions": "false"}
        me = ET.SubElement(root, "ModelExchange", modelIdentifier=model_identifier,
                           completedIntegratorStepNotNeeded="true", **flags)
        cs = ET.SubElement(root, "CoSimulation", modelIdentifier=model_identifier,
                           canHandleVariableCommunicationStepSize="true", canInterpolateInputs="false",
                           maxOutputDerivativeOrder="0", **flags)
        for elem in (me, cs):
            sf = ET.SubElement(elem, "SourceFiles")
            for name in source_files:
                ET.SubElement(sf, "File", name=name)
        _units(table, root)
        _log_categories(root)
        ET.SubElement(root, "DefaultExperiment", DEFAULT_EXPERIMENT)
        mv = ET.SubElement(root, "ModelVariables")
        for v in table.variables:
            sv = ET.SubElement(mv, "ScalarVariable", name=v.name, valueReference=str(v.vr),
                               description=v.description, causality=v.causality, variability=v.variability)
            if v.initial:
                sv.set("initial", v.initial)
            real = ET.SubElement(sv, "Real", unit=v.unit)
            if v.derivative_of is not None:
                real.set("derivative", str(v.derivative_of + 1))
            if v.start is not None:
                real.set("start", _num(v.start))
        ms = ET.SubElement(root, "ModelStructure")

        def index(vr: int) -> int:
            return vr + 1

        outs = ET.SubElement(ms, "Outputs")
        for vr, deps in table.output_deps.items():
            ET.SubElement(outs, "Unknown", index=str(index(vr)), dependencies=_deps(deps, index))
        if table.derivative_deps:  # a stateless model (e.g. the LQR controller) has no Derivatives element
            ders = ET.SubElement(ms, "Derivatives")
            for vr, deps in table.derivative_deps.items():
                ET.SubElement(ders, "Unknown", index=str(index(vr)), dependencies=_deps(deps, index))
        if table.initial_deps:
            ini = ET.SubElement(ms, "InitialUnknowns")
            for vr, deps in table.initial_deps.items():
                ET.SubElement(ini, "Unknown", index=str(index(vr)), dependencies=_deps(deps, index))
    else:
        root.attrib.update({"fmiVersion": "3.0", **common, "instantiationToken": token})
        flags = {"canGetAndSetFMUState": "true", "canSerializeFMUState": "true",
                 "providesDirectionalDerivatives": "true", "providesAdjointDerivatives": "true"}
        ET.SubElement(root, "ModelExchange", modelIdentifier=model_identifier,
                      needsCompletedIntegratorStep="false", **flags)
        ET.SubElement(root, "CoSimulation", modelIdentifier=model_identifier,
                      canHandleVariableCommunicationStepSize="true", maxOutputDerivativeOrder="0",
                      hasEventMode="false", **flags)
        _units(table, root)
        _log_categories(root)
        ET.SubElement(root, "DefaultExperiment", DEFAULT_EXPERIMENT)
        mv = ET.SubElement(root, "ModelVariables")
        for v in table.variables:
            fv = ET.SubElement(mv, "Float64", name=v.name, valueReference=str(v.vr), description=v.description,
                               causality=v.causality, variability=v.variability)
            if v.initial:
                fv.set("initial", v.initial)
            fv.set("unit", v.unit)
            if v.derivative_of is not None:
                fv.set("derivative", str(v.derivative_of))
            if v.start is not None:
                fv.set("start", _num(v.start))
        ms = ET.SubElement(root, "ModelStructure")
        for vr, deps in table.output_deps.items():
            ET.SubElement(ms, "Output", valueReference=str(vr), dependencies=_deps(deps, int))
        for vr, deps in table.derivative_deps.items():
            ET.SubElement(ms, "ContinuousStateDerivative", valueReference=str(vr), dependencies=_deps(deps, int))
        for vr, deps in table.initial_deps.items():
            ET.SubElement(ms, "InitialUnknown", valueReference=str(vr), dependencies=_deps(deps, int))
    del nx
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def build_description(*, model_identifier: str, source_files: tuple[str, ...]) -> str:
    """Return FMI 3's ``sources/buildDescription.xml`` (C99 sources, link with libm)."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    bc = ET.SubElement(root, "BuildConfiguration", modelIdentifier=model_identifier,
                       description="cc -O2 -fPIC -shared -fvisibility=hidden *.c -lm")
    sfs = ET.SubElement(bc, "SourceFileSet", language="C99")
    for name in source_files:
        ET.SubElement(sfs, "SourceFile", name=name)
    ET.SubElement(bc, "Library", name="m", description="the C math library (libm)")
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
