"""Build the conformance FMUs (FMI 2.0 and 3.0, ModelExchange + CoSimulation in one binary).

Each model is one C file (``<model>.c``, on the contract of ``cf_model.h``) compiled with the
shared glue ``cf_fmi.c`` against the FMI headers shipped in ``labsuite/fmu/runtime``; its model
description is written here from the variable table :data:`MODELS`. Compiled libraries are cached
by the SHA-256 of their sources and flags (``build_all(..., cache_dir=...)``), so a second session
only zips.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

HERE = Path(__file__).parent
SOURCES = ("cf_fmi.c", "cf_model.h", "cf_util.h")

FMI2_TYPE = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String",
             "Enumeration": "Enumeration"}


@dataclass(frozen=True)
class Var:
    """One model variable (FMI 3 type names; FMI 2 uses the mapped names of FMI2_TYPE)."""

    name: str
    vr: int
    type: str
    causality: str
    variability: str = "continuous"
    initial: str | None = None
    start: str | None = None
    derivative: str | None = None
    dims: tuple = ()  # ints (fixed sizes) or str (name of a structural parameter)
    unit: str | None = None


@dataclass(frozen=True)
class Model:
    name: str
    variables: tuple[Var, ...]
    versions: tuple[int, ...] = (2, 3)
    event_indicators: tuple[str, ...] = ()  # names of local Float64 variables (FMI 3)
    resources: dict = field(default_factory=dict)
    only_v3: tuple[str, ...] = ()  # variable names that exist only in FMI 3

    def vars_for(self, v: int) -> list[Var]:
        out = [x for x in self.variables if v == 3 or x.name not in self.only_v3]
        return out


def _ft_vars() -> tuple[list[tuple], list[tuple]]:
    # FMI 2 table: 1/2 Real, 3/4 discrete Real, 5/6 Integer, 7/8 Boolean, 9/10 String, 11/12 Enumeration
    v2 = [("f64", "Float64", "continuous", "0"), ("f64d", "Float64", "discrete", "0"),
          ("int", "Int32", "discrete", "0"),
          ("bool", "Boolean", "discrete", "false"), ("str", "String", "discrete", ""),
          ("enum", "Enumeration", "discrete", "1")]
    # FMI 3 table (value references of cf feedthrough.c)
    v3 = [("f64", "Float64", "continuous", "0"), ("f64d", "Float64", "discrete", "0"),
          ("f32", "Float32", "discrete", "0"), ("i8", "Int8", "discrete", "0"), ("u8", "UInt8", "discrete", "0"),
          ("i16", "Int16", "discrete", "0"), ("u16", "UInt16", "discrete", "0"), ("i32", "Int32", "discrete", "0"),
          ("u32", "UInt32", "discrete", "0"), ("i64", "Int64", "discrete", "0"), ("u64", "UInt64", "discrete", "0"),
          ("bool", "Boolean", "discrete", "false"), ("str", "String", "discrete", ""),
          ("enum", "Enumeration", "discrete", "1"), ("arr", "Float64", "continuous", "0 0 0"),
          ("vec", "Float64", "continuous", "0 0 0")]
    return v2, v3


def _feedthrough(v: int) -> tuple[Var, ...]:
    v2, v3 = _ft_vars()
    out: list[Var] = []
    if v == 3:
        out.append(Var("n", 33, "UInt64", "structuralParameter", "fixed", "exact", "3"))
    for k, (nm, typ, var, start) in enumerate(v2 if v == 2 else v3):
        dims: tuple = ()
        if nm == "arr":
            dims = (3,)
        elif nm == "vec":
            dims = ("n",)
        st = start if typ != "String" else ""
        out.append(Var(f"u_{nm}", 2 * k + 1, typ, "input", var, None, st, dims=dims))
        out.append(Var(f"y_{nm}", 2 * k + 2, typ, "output", var, None, None, dims=dims))
    if v == 3:
        out.append(Var("u_mat", 35, "Float64", "input", "continuous", None, "0 0 0 0 0 0", dims=(2, 3)))
        out.append(Var("y_mat", 36, "Float64", "output", "continuous", None, None, dims=(2, 3)))
    return tuple(out)


MODELS = {
    "stair": Model("stair", (
        Var("counter", 1, "Int32", "output", "discrete", "exact", "1"),
        Var("period", 2, "Float64", "parameter", "fixed", "exact", "1", unit="s"),
    )),
    "bouncing": Model("bouncing", (
        Var("h", 1, "Float64", "output", "continuous", "exact", "1", unit="m"),
        Var("der(h)", 2, "Float64", "local", "continuous", "calculated", derivative="h", unit="m/s"),
        Var("v", 3, "Float64", "output", "continuous", "exact", "0", unit="m/s"),
        Var("der(v)", 4, "Float64", "local", "continuous", "calculated", derivative="v", unit="m/s2"),
        Var("g", 5, "Float64", "parameter", "fixed", "exact", "9.81", unit="m/s2"),
        Var("e", 6, "Float64", "parameter", "tunable", "exact", "0.7"),
        Var("v_min", 7, "Float64", "parameter", "fixed", "exact", "0.1", unit="m/s"),
        Var("z", 8, "Float64", "local", "continuous", "calculated", unit="m"),
    ), event_indicators=("z",)),
    "terminate": Model("terminate", (
        Var("x", 1, "Float64", "output", "continuous", "exact", "0", unit="s"),
        Var("der(x)", 2, "Float64", "local", "continuous", "calculated", derivative="x"),
        Var("t_stop", 3, "Float64", "parameter", "fixed", "exact", "0.55", unit="s"),
        Var("steps", 4, "Int32", "output", "discrete", "exact", "0"),
    )),
    "stepevent": Model("stepevent", (
        Var("x", 1, "Float64", "output", "continuous", "exact", "0", unit="s"),
        Var("der(x)", 2, "Float64", "local", "continuous", "calculated", derivative="x"),
        Var("spacing", 3, "Float64", "parameter", "fixed", "exact", "0.25", unit="s"),
        Var("hits", 4, "Int32", "output", "discrete", "exact", "0"),
    )),
    "resource": Model("resource", (
        Var("value", 1, "Float64", "output", "constant", "exact", "0"),
        Var("count", 2, "Int32", "output", "constant", "exact", "0"),
    ), resources={"data.txt": "42.5 7\n"}),
    "alias": Model("alias", (
        Var("p", 0, "Float64", "parameter", "fixed", "exact", "1.5"),
        Var("k", 0, "Int32", "parameter", "fixed", "exact", "2"),
        Var("flag", 0, "Boolean", "parameter", "fixed", "exact", "false"),
        Var("u", 2, "Float64", "input", "continuous", None, "0"),
        Var("y_r", 1, "Float64", "output", "continuous", "calculated"),
        Var("y_k", 1, "Int32", "output", "discrete", "calculated"),
        Var("y_b", 1, "Boolean", "output", "discrete", "calculated"),
    ), versions=(2,)),
}


def model_description(model: Model, version: int, *, variables: tuple[Var, ...] | None = None,
                      interfaces: tuple[str, ...] = ("ME", "CS"), extra_cs: str = "") -> str:
    """The modelDescription.xml text of ``model`` for FMI ``version``."""
    vs = list(variables if variables is not None else
              (_feedthrough(version) if model.name == "feedthrough" else model.vars_for(version)))
    ident = model.name
    guid = "{" + hashlib.md5(f"{model.name}{version}".encode()).hexdigest() + "}"
    states = [x for x in vs if x.derivative]
    nz = len(model.event_indicators)
    enum = any(x.type == "Enumeration" for x in vs)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>']
    if version == 2:
        lines.append(f'<fmiModelDescription fmiVersion="2.0" modelName="{ident}" guid="{guid}" '
                     f'generationTool="labsuite conformance" numberOfEventIndicators="{nz}" '
                     'variableNamingConvention="structured">')
        if "ME" in interfaces:
            lines.append(f'  <ModelExchange modelIdentifier="{ident}" canNotUseMemoryManagementFunctions="true"/>')
        if "CS" in interfaces:
            lines.append(f'  <CoSimulation modelIdentifier="{ident}" canHandleVariableCommunicationStepSize="true" '
                         f'canNotUseMemoryManagementFunctions="true"{extra_cs}/>')
        units = sorted({x.unit for x in vs if x.unit})
        if units:
            lines.append("  <UnitDefinitions>" + "".join(f'<Unit name="{u}"/>' for u in units) + "</UnitDefinitions>")
        if enum:
            lines.append('  <TypeDefinitions><SimpleType name="Mode"><Enumeration><Item name="a" value="1"/>'
                         '<Item name="b" value="2"/><Item name="c" value="3"/></Enumeration></SimpleType>'
                         '</TypeDefinitions>')
        lines.append("  <ModelVariables>")
        index = {}
        for i, x in enumerate(vs, 1):
            index[x.name] = i
            attrs = f'name="{x.name}" valueReference="{x.vr}" causality="{x.causality}" variability="{x.variability}"'
            if x.initial and not (x.causality == "input"):
                attrs += f' initial="{x.initial}"'
            t = FMI2_TYPE[x.type]
            tattrs = ""
            if x.start is not None and (x.initial in ("exact", "approx") or x.causality in ("input", "parameter")):
                tattrs += f" start={quoteattr(x.start)}"
            if x.derivative:
                tattrs += f' derivative="{{{x.derivative}}}"'
            if t == "Enumeration":
                tattrs += ' declaredType="Mode"'
            if x.unit and t == "Real":
                tattrs += f' unit="{x.unit}"'
            lines.append(f"    <ScalarVariable {attrs}><{t}{tattrs}/></ScalarVariable>")
        lines.append("  </ModelVariables>")
        # resolve derivative="{name}" into indices
        text = "\n".join(lines)
        for nm, i in index.items():
            text = text.replace(f'derivative="{{{nm}}}"', f'derivative="{i}"')
        lines = [text]
        outs = [x for x in vs if x.causality == "output"]
        lines.append("  <ModelStructure>")
        if outs:
            lines.append("    <Outputs>" + "".join(f'<Unknown index="{index[x.name]}"/>' for x in outs) + "</Outputs>")
        if states:
            lines.append("    <Derivatives>" + "".join(f'<Unknown index="{index[x.name]}"/>' for x in states)
                         + "</Derivatives>")
        init = [x for x in vs if (x.causality == "output" and x.initial in (None, "calculated", "approx"))
                or (x.derivative and x.initial != "exact")]
        if init:
            lines.append("    <InitialUnknowns>" + "".join(f'<Unknown index="{index[x.name]}"/>' for x in init)
                         + "</InitialUnknowns>")
        lines.append("  </ModelStructure>")
        lines.append("</fmiModelDescription>")
        return "\n".join(lines) + "\n"
    # FMI 3
    lines.append(f'<fmiModelDescription fmiVersion="3.0" modelName="{ident}" instantiationToken="{guid}" '
                 'generationTool="labsuite conformance" variableNamingConvention="structured">')
    if "ME" in interfaces:
        lines.append(f'  <ModelExchange modelIdentifier="{ident}" needsCompletedIntegratorStep="true"/>')
    if "CS" in interfaces:
        lines.append(f'  <CoSimulation modelIdentifier="{ident}" canHandleVariableCommunicationStepSize="true"'
                     f'{extra_cs}/>')
    units = sorted({x.unit for x in vs if x.unit})
    if units:
        lines.append("  <UnitDefinitions>" + "".join(f'<Unit name="{u}"/>' for u in units) + "</UnitDefinitions>")
    if enum:
        lines.append('  <TypeDefinitions><EnumerationType name="Mode"><Item name="a" value="1"/>'
                     '<Item name="b" value="2"/><Item name="c" value="3"/></EnumerationType></TypeDefinitions>')
    lines.append("  <ModelVariables>")
    lines.append('    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>')
    byname = {x.name: x for x in vs}
    for x in vs:
        attrs = f'name="{x.name}" valueReference="{x.vr}" causality="{x.causality}" variability="{x.variability}"'
        if x.initial and x.causality not in ("input", "structuralParameter"):
            attrs += f' initial="{x.initial}"'
        if x.start is not None and (x.initial in ("exact", "approx") or x.causality in ("input", "parameter",
                                                                                       "structuralParameter")):
            attrs += f" start={quoteattr(x.start)}"
        if x.derivative:
            attrs += f' derivative="{byname[x.derivative].vr}"'
        if x.type == "Enumeration":
            attrs += ' declaredType="Mode"'
        if x.unit and x.type.startswith("Float"):
            attrs += f' unit="{x.unit}"'
        dims = "".join(f'<Dimension start="{d}"/>' if isinstance(d, int) else
                       f'<Dimension valueReference="{byname[d].vr}"/>' for d in x.dims)
        if x.type == "String" and x.start is not None:
            body = f"<Start value={quoteattr(x.start)}/>"
            attrs = attrs.replace(f" start={quoteattr(x.start)}", "")
            lines.append(f"    <String {attrs}>{body}</String>")
        elif dims:
            lines.append(f"    <{x.type} {attrs}>{dims}</{x.type}>")
        else:
            lines.append(f"    <{x.type} {attrs}/>")
    lines.append("  </ModelVariables>")
    lines.append("  <ModelStructure>")
    for x in vs:
        if x.causality == "output":
            lines.append(f'    <Output valueReference="{x.vr}"/>')
    for x in vs:
        if x.derivative:
            lines.append(f'    <ContinuousStateDerivative valueReference="{x.vr}"/>')
    for x in vs:
        if (x.causality == "output" and x.initial in (None, "calculated", "approx")) or (x.derivative
                                                                                           and x.initial != "exact"):
            lines.append(f'    <InitialUnknown valueReference="{x.vr}"/>')
    for nm in model.event_indicators:
        lines.append(f'    <EventIndicator valueReference="{byname[nm].vr}"/>')
    lines.append("  </ModelStructure>")
    lines.append("</fmiModelDescription>")
    return "\n".join(lines) + "\n"


def _compile(model: str, version: int, cache_dir: Path) -> Path:
    import labsuite.fmu

    include = Path(labsuite.fmu.__file__).parent / "runtime"
    cc = os.environ.get("CC", "gcc")
    flags = ["-O1", "-shared", "-fPIC", f"-DCF_FMI={version}", f'-DCF_MODEL="{model}.c"', "-I" + str(HERE),
             "-I" + str(include)]
    h = hashlib.sha256(" ".join([cc, *flags[:4]]).encode())
    for name in (*SOURCES, f"{model}.c"):
        h.update((HERE / name).read_bytes())
    h.update((include / ("fmi2Functions.h" if version == 2 else "fmi3Functions.h")).read_bytes())
    so = cache_dir / f"{model}_fmi{version}_{h.hexdigest()[:16]}.so"
    if not so.exists():
        tmp = so.with_suffix(f".{os.getpid()}.tmp")
        subprocess.run([cc, *flags, str(HERE / "cf_fmi.c"), "-o", str(tmp), "-lm"], check=True, capture_output=True,
                       text=True, timeout=120)
        os.replace(tmp, so)
    return so


def build_fmu(model: str, version: int, out_dir: Path, cache_dir: Path, *, xml: str | None = None,
              suffix: str = "", binary: bool = True) -> Path:
    """Compile (cached) and zip one conformance FMU; returns the ``.fmu`` path."""
    m = MODELS[model]
    fmu = out_dir / f"{model}{suffix}_fmi{version}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml if xml is not None else model_description(m, version))
        if binary:
            so = _compile(model, version, cache_dir)
            plat = "linux64" if version == 2 else "x86_64-linux"
            z.write(so, f"binaries/{plat}/{model}.so")
        for name, text in m.resources.items():
            z.writestr(f"resources/{name}", text)
    return fmu


def build_all(out_dir: Path, cache_dir: Path) -> dict[tuple[str, int], Path]:
    """Every model for each of its FMI versions: ``{(model, version): path}``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cache_dir.mkdir(parents=True, exist_ok=True)
    res = {}
    for name, m in {**MODELS, "feedthrough": Model("feedthrough", ())}.items():
        if name not in MODELS:
            MODELS[name] = m
        for v in m.versions:
            res[(name, v)] = build_fmu(name, v, out_dir, cache_dir)
    return res


if __name__ == "__main__":  # pragma: no cover - manual use
    import sys

    out = Path(sys.argv[1] if len(sys.argv) > 1 else "conformance-fmus")
    for key, p in build_all(out, out / ".cache").items():
        print(key, p)
    shutil.rmtree(out / ".cache", ignore_errors=True)
