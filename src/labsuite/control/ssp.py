"""SSP 1.0 (System Structure and Parameterization): export a loop recipe as an ``.ssp``, import any ``.ssp``.

Export (:func:`export_ssp`, ``labsuite export-system RECIPE --out loop.ssp``) writes a zip archive with

* ``SystemStructure.ssd``: one system ``loop`` with the components ``plant`` (the plant FMU),
  ``controller`` (the recipe's controller as an FMU: LQR, LQG, integral-action LQG from
  :func:`labsuite.control.export.export_controller`, the paper's delayed PI from
  :func:`labsuite.control.export.export_delayed_pi` (the exact ``DelayedPI`` block the recipe builds), or the
  recipe's own controller FMU) and ``sources`` (:func:`export_sources`: the step disturbances, the frequency
  sweep and the references as one small deterministic FMU in C), their connectors with types and units, the
  connections, the SSD units (SI base exponents), the default experiment (start and stop time; the master step
  in a ``org.labsuite.master`` annotation) and the recipe itself (TOML, ``org.labsuite.recipe`` annotation, so
  labsuite can rebuild it exactly);
* ``resources/plant.fmu``, ``resources/controller.fmu``, ``resources/sources.fmu``;
* ``resources/parameters.ssv``: the parameter values (the plant's initial state and start values, and for
  the open loop the operating-point controls), bound at the system level (names ``plant.<variable>``).

References reach the LQR and LQG controller FMUs through their ``ref_<state>`` inputs. What SSP does not carry
of a recipe is left out and listed (returned, printed by the CLI and recorded in the ``org.labsuite.left-out``
annotation): the seeded process and measurement noise (labsuite draws it from numpy's generator; a C source
could only give another, statistically equivalent realization, so the archive would no longer be the recipe's
loop sample by sample: docs/ssp.md), encoder quantization, the references of the integral-action LQG (its FMU
has no reference inputs) and a sampled LQG/LQR/LQI (their FMUs are continuous-time). The delayed PI's sample time
and delay are in its FMU. User blocks (Python) are refused.

Import (:func:`load_ssp`, ``labsuite simulate loop.ssp``) reads SSP 1.0 archives with FMU components
(FMI 2 or 3) in one flat system, connections between components, parameter bindings given as ``.ssv`` files
in the archive or inline; every FMU becomes an :class:`~labsuite.cosim.FMUBlock` with the bound values as
start values, and the connections go through the master's checks (units, sample times, algebraic loops).
Unsupported features (nested systems, signal dictionaries, connector transformations, parameter mappings,
connections to system connectors, non-FMU components) are reported, all at once, as an
:class:`~labsuite.errors.InputError`.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

from labsuite.control.recipe import LoopRecipe, recipe_from_dict
from labsuite.errors import InputError

__all__ = ["SSD", "SSC", "SSV", "SSPExport", "LoopFMU", "export_ssp", "export_loop_fmu", "load_ssp", "read_ssp_recipe",
           "loop_parts"]

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
LS = "https://labsuite.readthedocs.io/ssp"  # namespace of labsuite's annotations (an identifier, not fetched)
ET.register_namespace("ssd", SSD)
ET.register_namespace("ssc", SSC)
ET.register_namespace("ssv", SSV)
ET.register_namespace("labsuite", LS)

_FMU_TYPE = "application/x-fmu-sharedlibrary"
#: The recipe inside a closed-loop FMU written by :func:`export_loop_fmu`.
LOOP_FMU_RECIPE = "resources/labsuite-recipe.toml"


@dataclass(frozen=True)
class SSPExport:
    """Result of :func:`export_ssp`.

    Parameters
    ----------
    path : Path
        The ``.ssp`` archive.
    left_out : tuple of str
        The recipe's parts SSP does not carry (noise, references, ...), one phrase each.
    connections : tuple of str
        The connections, ``"plant.phi -> controller.y_phi"``.
    """

    path: Path
    left_out: tuple[str, ...]
    connections: tuple[str, ...]


def _left_out(r: LoopRecipe) -> list[str]:
    out = []
    if r.process_noise:
        out.append("process noise (W, seeded white noise on the disturbance inputs)")
    if r.measurement_noise and r.controller != "lqr":
        out.append("measurement noise (V)")
    if r.quantize:
        out.append("encoder quantization")
    if r.references and r.controller == "lqi":
        out.append("references (the lqi controller FMU has no reference inputs)")
    if r.controller != "delayed-pi" and (r.kalman_mode == "discrete" or r.sample_time_s not in (None, r.dt_s)):
        out.append("sampled controller (the controller FMU is continuous-time)")
    return out


def _not_exportable(r: LoopRecipe) -> list[tuple[str, str]]:
    """The recipe fields the exported controller FMUs cannot carry: ``(field, why)``, empty when exportable."""
    out = []
    if r.K is not None or r.Ki is not None or r.K_extra is not None:
        out.append(("K / Ki / K_extra", "given gains: the controller FMUs are designed from Q and R"))
    if r.L is not None or r.observer != "linearization" or r.extra_states:
        out.append(("estimator", "a given gain L or an augmented (disturbance-state) observer: the LQG/LQI FMUs "
                                 "carry the linearization's Kalman filter"))
    if r.estimator == "kalman-monitor":
        out.append(("estimator = 'kalman-monitor'", "a filter that only records its estimate"))
    if r.u_steps:
        out.append(("u_steps", "open-loop control steps (and a hold term) are not a controller FMU"))
    return out


def loop_parts(recipe: LoopRecipe, work: Path, *, fmi_version: int = 2):
    """The FMUs, connections and start values of a recipe's deterministic loop (for SSP and container export).

    Returns
    -------
    tuple
        ``(model, plant_fmu, controller_fmu or None, connections [(from_el, from_var, to_el, to_var)],
        start_values {element: {variable: value}}, left_out, sources_fmu or None)``.

    Raises
    ------
    InputError
        The controller cannot be an FMU (a user block), or the recipe uses fields the controller FMUs cannot
        carry (given gains, augmented observers, open-loop steps; all listed).
    """
    from labsuite.control.export import export_controller
    from labsuite.models import get_plant

    r = recipe
    if r.controller == "block":
        raise InputError("controller = 'block': a user block is Python, it has no FMU; SSP and container export "
                         "support open-loop, lqr, lqg, lqi, delayed-pi and fmu")
    unsupported = _not_exportable(r)
    if unsupported:
        raise InputError([f"{what}: not exportable to SSP or a loop FMU yet ({why}); remove it, or simulate the "
                          "recipe in labsuite" for what, why in unsupported])
    model = get_plant(r.plant, variant=r.variant, parameters=dict(r.parameters) or None)
    if r.plant_fmu is not None:
        plant_fmu = Path(r.plant_fmu)
    else:
        from labsuite.fmu import ensure_fmu

        plant_fmu = ensure_fmu(model, fmi_version=fmi_version)
    from labsuite.control.recipe import _controller_op

    op, *_ = _controller_op(r, model, dict(r.operating_point))  # x_op / u_op when given, as the loop builder
    states, outs = model.state_names, model.output_names
    controls = [model.inputs[i].name for i in model.control_indices]
    start: dict[str, dict[str, float]] = {"plant": {k: float(v) for k, v in r.start_values.items()}}
    start["plant"].update({k: float(v) for k, v in r.initial_state.items()})
    start["plant"].update({k: float(v) for k, v in r.true_parameters.items()})  # the simulated plant's values
    conns: list[tuple[str, str, str, str]] = []
    ctrl = None
    if r.controller == "open-loop":
        start["plant"].update({c: float(op.u0[i]) for c, i in zip(controls, model.control_indices, strict=True)})
    elif r.controller == "fmu":
        ctrl = Path(r.controller_fmu)
    elif r.controller == "delayed-pi":
        from dataclasses import replace

        from labsuite.control.export import _delayed_pi_info, export_delayed_pi
        from labsuite.control.recipe import build_loop_simulation

        # the block labsuite simulates for this recipe (gains, h, Ts, operating point, limits): exactly that law
        loop = build_loop_simulation(replace(r, process_noise=False, measurement_noise=False, quantize=False,
                                             disturbances={}, sweep=None), model=model)
        ctrl = export_delayed_pi(loop.simulation.blocks["delayed_pi"], plant=model, fmi_version=fmi_version,
                                 out_dir=work, file_name="controller.fmu", info=_delayed_pi_info(loop))
    else:
        kind = "lqg" if (r.controller == "lqr" and r.estimator_used == "kalman") else r.controller
        if r.controller == "lqg" and r.estimator_used == "true-state":
            kind = "lqr"
        xhat0 = {k: float(v) - float(op.x0[states.index(k)]) for k, v in r.xhat0.items()} if kind != "lqr" else None
        refs = tuple(r.references) if kind in ("lqr", "lqg") else ()
        ctrl = export_controller(model, fmi_version=fmi_version, out_dir=work, file_name="controller.fmu", kind=kind,
                                 Q=r.Q, R=r.R, W=r.W, V=r.V, Qi=r.Qi, aw_time_s=r.aw_time_s, xhat0=xhat0 or None,
                                 op=op, reference_states=refs)
    if ctrl is not None:
        from fmpy import read_model_description

        md = read_model_description(str(ctrl), validate=False)
        ins = [v.name for v in md.modelVariables if v.causality == "input"]
        outs_c = {v.name for v in md.modelVariables if v.causality == "output"}
        problems = []
        for name in ins:
            if name.startswith("ref_") and name[4:] in r.references:
                continue  # from the sources FMU (below)
            if name in outs or (name.startswith("y_") and name[2:] in outs):
                conns.append(("plant", name if name in outs else name[2:], "controller", name))
            elif name in states:
                conns.append(("plant", name, "controller", name))
            else:
                problems.append(f"controller FMU input '{name}' is neither a plant output (or y_<output>) nor a "
                                f"plant state of {model.name}")
        problems += [f"controller FMU has no output '{c}' (the plant's control)" for c in controls if c not in outs_c]
        if problems:
            raise InputError(problems)
        conns += [("controller", c, "plant", c) for c in controls]
    src = None
    refs = tuple(r.references) if r.controller in ("lqr", "lqg") else ()
    if r.disturbances or r.sweep is not None or refs:
        src = export_sources(r, model, work / "sources.fmu", fmi_version=fmi_version, references=refs)
        from fmpy import read_model_description

        md = read_model_description(str(src), validate=False)
        for v in md.modelVariables:
            if v.causality == "output":
                conns.append(("sources", v.name, "controller", f"ref_{v.name[:-4]}") if v.name.endswith("_ref")
                             and v.name[:-4] in refs else ("sources", v.name, "plant", v.name))
    return model, Path(plant_fmu), ctrl, conns, start, _left_out(r), src


def export_sources(recipe: LoopRecipe, model, out: Path, *, fmi_version: int = 2,
                   references: tuple[str, ...] = ()) -> Path:
    """The recipe's deterministic sources as one Co-Simulation FMU (hand-written C, no inputs).

    One output per plant disturbance input that has a step table (``recipe.disturbances``) or the frequency
    sweep (``recipe.sweep``): the step value (labsuite's :class:`~labsuite.control.blocks.Reference`) plus
    ``G_j sin(theta(t - t0))`` inside the sweep's intervals (:class:`~labsuite.control.blocks.FrequencySweep`
    with the recipe's options, its defaults the paper's), evaluated at each communication point as the blocks
    are at each master step; and one output ``<state>_ref`` per referenced state (the recipe's reference
    table, as labsuite's ``ref`` block). The seeded noise is not in it (see docs/ssp.md).

    Parameters
    ----------
    recipe : LoopRecipe
        The loop.
    model : PlantModel
        Its plant (names and units of the disturbance inputs).
    out : Path
        The ``.fmu`` to write.
    fmi_version : {2, 3}
        FMI version.
    references : tuple of str
        The referenced states to include (``recipe.references`` keys).

    Returns
    -------
    Path

    Raises
    ------
    InputError
        Unknown disturbance names or bad sweep options (as the loop builder reports them).
    """
    import numpy as np

    from labsuite.control.blocks import FrequencySweep, Reference
    from labsuite.fmu.sampled import SampledVariable, build_sampled_fmu, c_array, c_double

    dist = [model.inputs[i] for i in model.disturbance_indices]
    units = {d.name: d.unit for d in dist}
    bad = [k for k in recipe.disturbances if k not in units]
    if bad:
        raise InputError([f"disturbances: unknown disturbance input '{k}' of {model.name}; expected one of "
                          f"{', '.join(units)}" for k in bad])
    sweep = None
    if recipe.sweep is not None and dist:
        kw = dict(recipe.sweep)
        if "intervals" in kw:
            kw["intervals"] = [tuple(float(x) for x in iv) for iv in kw["intervals"]]
        try:
            sweep = FrequencySweep([(d.name, d.unit) for d in dist], name="sweep", **kw)
        except TypeError as exc:
            raise InputError(f"sweep: {exc}") from None
    steps = (Reference({k: (units[k], list(v)) for k, v in recipe.disturbances.items()}, name="dsteps")
             if recipe.disturbances else None)
    tables = {}
    if steps is not None:
        for sig, (ts, vs) in zip(steps.outputs, steps._tables, strict=True):
            tables[sig.name] = (ts, vs)
    names = [d.name for d in dist if d.name in tables or sweep is not None]
    swept = {nm: sweep is not None for nm in names}
    s_units = {v.name: v.unit for v in model.states}
    if references:
        ref = Reference({f"{k}_ref": (s_units[k], list(recipe.references[k])) for k in references}, name="ref")
        for sig, tab in zip(ref.outputs, ref._tables, strict=True):
            tables[sig.name] = tab
            units[sig.name] = sig.unit
            names.append(sig.name)
            swept[sig.name] = False
    variables, off, tt, tv = [], [], [], []
    for nm in names:
        what = " + ".join(x for x, on in (("frequency sweep", swept[nm]), ("steps", nm in tables)) if on)
        variables.append(SampledVariable(nm, "output", units[nm], f"reference {nm[:-4]}" if nm.endswith("_ref")
                                         and not swept[nm] and nm not in [d.name for d in dist]
                                         else f"disturbance {nm}: {what}"))
        ts, vs = tables.get(nm, ((), ()))
        off.append(len(tt))
        tt += list(ts)
        tv += list(vs)
    sw = sweep.sweep if sweep is not None else {"T_rec_s": 1.0, "omega_min_rad_s": 0.0, "omega_max_rad_s": 1.0,
                                                  "q1": 1.0, "q2": 0.0}
    iv = sweep.intervals if sweep is not None else ()
    amp = [float(sweep.G[[d.name for d in dist].index(nm)]) if swept[nm] else 0.0 for nm in names]
    consts = (f"#define SRC_NS {len(names)}\n#define SRC_HAS_SWEEP {int(sweep is not None)}\n#define SRC_NI {len(iv)}\n"
              + "".join(f"#define SRC_{k} {c_double(sw[v])}\n" for k, v in (
                  ("T_REC", "T_rec_s"), ("WMIN", "omega_min_rad_s"), ("WMAX", "omega_max_rad_s"), ("Q1", "q1"),
                  ("Q2", "q2")))
              + c_array("int", "src_vr", range(1, len(names) + 1))
              + c_array("int", "src_tab_off", off)
              + c_array("int", "src_tab_len", [len(tables.get(nm, ((),))[0]) for nm in names])
              + c_array("double", "src_tab_t", tt) + c_array("double", "src_tab_v", tv)
              + c_array("int", "src_sweep", [int(swept[nm]) for nm in names])
              + c_array("double", "src_amp", amp)
              + c_array("double", "src_iv_a", [a for a, _ in iv]) + c_array("double", "src_iv_b", [b for _, b in iv]))
    import json
    import math

    def finite(v):  # standard JSON: infinite times as "inf" / "-inf"
        if isinstance(v, float) and not math.isfinite(v):
            return "inf" if v > 0 else "-inf"
        return [finite(x) for x in v] if isinstance(v, list) else (
            {k: finite(x) for k, x in v.items()} if isinstance(v, dict) else v)

    desc = finite({"steps": {k: np.asarray(v, float).tolist() for k, v in recipe.disturbances.items()},
                   "references": {k: np.asarray(recipe.references[k], float).tolist() for k in references},
                   "sweep": (sweep.parameters() if sweep is not None else None)})

    return build_sampled_fmu(model_file="sampled_source.c", variables=variables, constants_c=consts,
                             model_name=f"{model.name}-sources",
                             description=f"deterministic sources of a labsuite loop of {model.name} (step "
                                         "disturbances, the paper's frequency sweep, references)",
                             model_identifier="labsuite_sources", fmi_version=fmi_version, out_path=out,
                             step_s=float(recipe.dt_s),
                             resources={"resources/labsuite-sources.json": (json.dumps(desc, indent=2, sort_keys=True,
                                                                                       allow_nan=False)
                                                                            + "\n").encode()})


def _variables(fmu: Path) -> dict[str, object]:
    from fmpy import read_model_description

    return {v.name: v for v in read_model_description(str(fmu), validate=False).modelVariables}


def _unit_element(units_el, unit: str) -> None:
    from labsuite.fmu.units import BASE_UNITS, base_unit_exponents

    exps = base_unit_exponents(unit)
    u = ET.SubElement(units_el, f"{{{SSC}}}Unit", name=unit)
    ET.SubElement(u, f"{{{SSC}}}BaseUnit", {b: str(exps[b]) for b in BASE_UNITS if exps.get(b)})


def _connector(parent, name: str, kind: str, var) -> str:
    c = ET.SubElement(parent, f"{{{SSD}}}Connector", name=name, kind=kind)
    unit = getattr(var, "unit", None) or (getattr(var.declaredType, "unit", None) if getattr(var, "declaredType", None)
                                          else None)
    t = {"Real": "Real", "Float64": "Real", "Float32": "Real", "Integer": "Integer", "Int32": "Integer",
         "Boolean": "Boolean", "String": "String"}.get(var.type, "Real")
    attrs = {"unit": unit} if (unit and t == "Real") else {}
    ET.SubElement(c, f"{{{SSC}}}{t}", attrs)
    return unit or ""


def export_ssp(recipe: LoopRecipe, out: str | Path, *, fmi_version: int = 2) -> SSPExport:
    """Write the recipe's deterministic loop as an SSP 1.0 archive (see the module docstring).

    Parameters
    ----------
    recipe : LoopRecipe
        The loop.
    out : str or Path
        The ``.ssp`` file (written as is: the caller checks that it may be, see :mod:`labsuite.outputs`).
    fmi_version : {2, 3}
        FMI version of the plant and controller FMUs labsuite builds (FMPy's SSP simulator needs 2).

    Returns
    -------
    SSPExport

    Raises
    ------
    InputError
        A controller without FMU (delayed PI, user block), or a controller FMU that does not fit the plant.
    """
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix="labsuite-ssp-") as tmp:
        model, plant_fmu, ctrl_fmu, conns, start, left, src_fmu = loop_parts(recipe, Path(tmp),
                                                                             fmi_version=fmi_version)
        fmus = ({"plant": plant_fmu} | ({"controller": ctrl_fmu} if ctrl_fmu is not None else {})
                | ({"sources": src_fmu} if src_fmu is not None else {}))
        variables = {el: _variables(p) for el, p in fmus.items()}
        root = ET.Element(f"{{{SSD}}}SystemStructureDescription", version="1.0", name=f"{recipe.plant}-"
                          f"{recipe.controller}-loop", generationTool="labsuite")
        system = ET.SubElement(root, f"{{{SSD}}}System", name="loop", description=f"closed loop of {recipe.plant} "
                               f"with the {recipe.controller} controller (a labsuite loop recipe)")
        params = [(f"{el}.{k}", v, getattr(variables[el].get(k), "unit", None)) for el, table in start.items()
                  for k, v in table.items()]
        if params:  # ParameterBindings come before Elements in a system (SSD schema)
            pb = ET.SubElement(system, f"{{{SSD}}}ParameterBindings")
            ET.SubElement(pb, f"{{{SSD}}}ParameterBinding", type="application/x-ssp-parameter-set",
                          source="resources/parameters.ssv")
        elements = ET.SubElement(system, f"{{{SSD}}}Elements")
        units: set[str] = set()
        for el in fmus:
            comp = ET.SubElement(elements, f"{{{SSD}}}Component", name=el, type=_FMU_TYPE,
                                 source=f"resources/{el}.fmu")
            cons = ET.SubElement(comp, f"{{{SSD}}}Connectors")
            wired = [(v, "output") for (a, v, _, _) in conns if a == el] + [(v, "input") for (_, _, b, v) in conns
                                                                         if b == el]
            if el == "plant":  # every plant output and state is visible, so the result can be compared
                for v in (*model.output_names, *model.state_names):
                    if (v, "output") not in wired and getattr(variables[el].get(v), "causality", "") == "output":
                        wired.append((v, "output"))
            seen = set()
            for name, kind in wired:
                if (name, kind) in seen:
                    continue
                seen.add((name, kind))
                units.add(_connector(cons, name, kind, variables[el][name]))
        if conns:
            cs = ET.SubElement(system, f"{{{SSD}}}Connections")
            for a, va, b, vb in conns:
                ET.SubElement(cs, f"{{{SSD}}}Connection", startElement=a, startConnector=va, endElement=b,
                              endConnector=vb)
        if units - {""}:
            units_el = ET.SubElement(root, f"{{{SSD}}}Units")
            for u in sorted(units - {""}):
                _unit_element(units_el, u)
        de = ET.SubElement(root, f"{{{SSD}}}DefaultExperiment", startTime="0.0", stopTime=repr(float(recipe.t_final_s)))
        ann = ET.SubElement(ET.SubElement(de, f"{{{SSD}}}Annotations"), f"{{{SSC}}}Annotation",
                            type="org.labsuite.master")
        ET.SubElement(ann, f"{{{LS}}}master", stepSize_s=repr(float(recipe.dt_s)), coupling="sequential",
                      description="labsuite's fixed-step sample-and-hold master")
        anns = ET.SubElement(root, f"{{{SSD}}}Annotations")
        rec = ET.SubElement(ET.SubElement(anns, f"{{{SSC}}}Annotation", type="org.labsuite.recipe"),
                            f"{{{LS}}}recipe", format="toml")
        rec.text = recipe.to_toml()
        lo = ET.SubElement(ET.SubElement(anns, f"{{{SSC}}}Annotation", type="org.labsuite.left-out"),
                           f"{{{LS}}}leftOut")
        for item in left:
            ET.SubElement(lo, f"{{{LS}}}item").text = item
        ssv = None
        if params:
            ps = ET.Element(f"{{{SSV}}}ParameterSet", version="1.0", name="parameters")
            plist = ET.SubElement(ps, f"{{{SSV}}}Parameters")
            for name, value, unit in params:
                p = ET.SubElement(plist, f"{{{SSV}}}Parameter", name=name)
                ET.SubElement(p, f"{{{SSV}}}Real", {"value": repr(float(value))} | ({"unit": unit} if unit else {}))
            ssv = ET.tostring(ps, encoding="utf-8", xml_declaration=True)
        ssd = ET.tostring(root, encoding="utf-8", xml_declaration=True)
        out.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("SystemStructure.ssd", ssd)
            for el, path in fmus.items():
                zf.write(path, f"resources/{el}.fmu")
            if ssv is not None:
                zf.writestr("resources/parameters.ssv", ssv)
    return SSPExport(out, tuple(left), tuple(f"{a}.{va} -> {b}.{vb}" for a, va, b, vb in conns))


# -- import ---------------------------------------------------------------------------------------------------------
def _tag(el) -> tuple[str, str]:
    ns, _, local = el.tag[1:].partition("}") if el.tag.startswith("{") else ("", "", el.tag)
    return ns, local


def _read_ssv(data: bytes, where: str, problems: list[str]) -> dict[str, float]:
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        problems.append(f"{where}: not well-formed XML: {exc}")
        return {}
    return _ssv_values(root, where, problems)


def _ssv_values(root, where: str, problems: list[str]) -> dict[str, float]:
    values: dict[str, float] = {}
    for p in root.iter(f"{{{SSV}}}Parameter"):
        name = p.get("name", "")
        typed = [c for c in p if _tag(c)[0] == SSV]
        if not typed:
            problems.append(f"{where}: parameter '{name}' has no value")
            continue
        kind = _tag(typed[0])[1]
        if kind not in ("Real", "Integer", "Boolean"):
            problems.append(f"{where}: parameter '{name}': {kind} values are not supported (Real, Integer, Boolean)")
            continue
        text = typed[0].get("value", "")
        try:
            values[name] = float(text in ("true", "1")) if kind == "Boolean" else float(text)
        except ValueError:
            problems.append(f"{where}: parameter '{name}' = {text!r}: expected a number")
    return values


def read_ssp_recipe(path: str | Path) -> LoopRecipe | None:
    """The loop recipe a labsuite SSP records (``org.labsuite.recipe`` annotation), or None (another tool's SSP)."""
    import tomllib

    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    for ann in root.iter(f"{{{SSC}}}Annotation"):
        if ann.get("type") == "org.labsuite.recipe":
            rec = ann.find(f"{{{LS}}}recipe")
            if rec is not None and rec.text:
                return recipe_from_dict(tomllib.loads(rec.text), where=f"{Path(path).name} (recipe annotation)")
    return None


def load_ssp(path: str | Path, *, t_final_s: float | None = None, dt_s: float | None = None):
    """Read an SSP 1.0 archive and build its :class:`~labsuite.cosim.System` (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The ``.ssp`` archive.
    t_final_s : float, optional
        Final time in s (default: the SSD's ``DefaultExperiment stopTime``).
    dt_s : float, optional
        Master step in s (default: labsuite's ``org.labsuite.master`` annotation; required otherwise).

    Returns
    -------
    System

    Raises
    ------
    InputError
        Not an SSP archive, unsupported SSP features, missing step or final time, and every problem of the FMUs
        and of the wiring (the master's checks), all listed at once.
    """
    from labsuite.cosim import FMUBlock, Simulation, System

    path = Path(path)
    name = path.name
    if not path.is_file():
        raise InputError(f"SSP '{path}' does not exist")
    try:
        zf = zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        raise InputError(f"SSP '{path}': not a zip archive (an .ssp is a zip with SystemStructure.ssd)") from None
    problems: list[str] = []
    with zf:
        if "SystemStructure.ssd" not in zf.namelist():
            raise InputError(f"{name}: no SystemStructure.ssd in the archive")
        try:
            root = ET.fromstring(zf.read("SystemStructure.ssd"))
        except ET.ParseError as exc:
            raise InputError(f"{name}: SystemStructure.ssd is not well-formed XML: {exc}") from None
        if _tag(root) != (SSD, "SystemStructureDescription"):
            raise InputError(f"{name}: the root element is {root.tag}, expected SystemStructureDescription in the "
                             f"SSP 1.0 namespace {SSD}")
        if not str(root.get("version", "")).startswith("1."):
            problems.append(f"{name}: SSD version {root.get('version')!r}: only SSP 1.x is supported")
        system = root.find(f"{{{SSD}}}System")
        if system is None:
            raise InputError(f"{name}: no <System>")
        sys_name = system.get("name", "")
        if system.find(f"{{{SSD}}}Connectors") is not None:
            problems.append(f"{name}: system '{sys_name}' has its own connectors (system inputs/outputs): not "
                            "supported, the system must be closed (every input connected or set by a parameter)")
        if system.find(f"{{{SSD}}}SignalDictionaries") is not None:
            problems.append(f"{name}: signal dictionaries are not supported")
        tmp = Path(tempfile.mkdtemp(prefix="labsuite-ssp-"))
        atexit.register(shutil.rmtree, tmp, True)
        comps: dict[str, Path] = {}
        declared: dict[str, dict[str, tuple[str, str | None]]] = {}
        starts: dict[str, dict[str, float]] = {}
        elements = system.find(f"{{{SSD}}}Elements")
        for el in (list(elements) if elements is not None else []):
            ns, local = _tag(el)
            ename = el.get("name", "?")
            if local == "System":
                problems.append(f"{name}: nested system '{ename}': not supported (flatten the system)")
                continue
            if local != "Component":
                problems.append(f"{name}: element {local} '{ename}': not supported")
                continue
            ctype = el.get("type", _FMU_TYPE)
            if ctype != _FMU_TYPE:
                problems.append(f"{name}: component '{ename}' of type {ctype!r}: only FMUs ({_FMU_TYPE}) are "
                                "supported")
                continue
            if el.get("implementation", "any") not in ("any", "CoSimulation", "ModelExchange"):
                problems.append(f"{name}: component '{ename}': implementation {el.get('implementation')!r}")
            src = el.get("source", "")
            if src.startswith("file:"):
                src = src[5:]
            if src not in zf.namelist():
                problems.append(f"{name}: component '{ename}': source '{src}' is not in the archive (external FMUs "
                                "are not supported)")
                continue
            target = tmp / f"{ename}.fmu"
            target.write_bytes(zf.read(src))
            comps[ename] = target
            declared[ename] = {}
            for c in el.iter(f"{{{SSD}}}Connector"):
                typed = [t for t in c if _tag(t)[0] == SSC]
                unit = typed[0].get("unit") if typed else None
                declared[ename][c.get("name", "")] = (c.get("kind", ""), unit)
            for pb in el.iter(f"{{{SSD}}}ParameterBinding"):
                problems += _binding(pb, zf, name, f"component '{ename}'", starts.setdefault(ename, {}), "")
        bound: dict[str, float] = {}
        for pb in system.findall(f"{{{SSD}}}ParameterBindings/{{{SSD}}}ParameterBinding"):
            problems += _binding(pb, zf, name, f"system '{sys_name}'", bound, pb.get("prefix", ""))
        for key, value in bound.items():
            el, _, var = key.partition(".")
            if el not in comps:
                problems.append(f"{name}: parameter '{key}': no component '{el}'")
            else:
                starts.setdefault(el, {})[var] = value
        wires = []
        for c in system.findall(f"{{{SSD}}}Connections/{{{SSD}}}Connection"):
            a, b = c.get("startElement"), c.get("endElement")
            va, vb = c.get("startConnector"), c.get("endConnector")
            text = f"{a}.{va} -> {b}.{vb}"
            if a is None or b is None:
                problems.append(f"{name}: connection {text}: connections to system connectors are not supported")
                continue
            if any(_tag(t)[1] in ("LinearTransformation", "BooleanMappingTransformation",
                                  "IntegerMappingTransformation", "EnumerationMappingTransformation") for t in c):
                problems.append(f"{name}: connection {text}: connector transformations are not supported")
                continue
            for el, v in ((a, va), (b, vb)):
                if el in comps and v not in declared[el]:
                    problems.append(f"{name}: connection {text}: component '{el}' declares no connector '{v}'")
            wires.append(text)
        de = root.find(f"{{{SSD}}}DefaultExperiment")
        step = None
        for m in root.iter(f"{{{LS}}}master"):
            step = float(m.get("stepSize_s"))
        if dt_s is None:
            dt_s = step
            if dt_s is None:
                problems.append(f"{name}: no master step (labsuite's org.labsuite.master annotation): give --dt-s")
        if t_final_s is None:
            stop = de.get("stopTime") if de is not None else None
            if stop is None:
                problems.append(f"{name}: no DefaultExperiment stopTime: give --t-final-s")
            else:
                t_final_s = float(stop) - float(de.get("startTime", "0.0"))
        t0_s = float(de.get("startTime", "0.0")) if de is not None else 0.0
    blocks = []
    for el, fmu in comps.items():
        try:
            blk = FMUBlock(fmu, name=el, start_values=starts.get(el) or None)
        except InputError as exc:
            problems += [f"{name}: component '{el}': {p}" for p in exc.problems]
            continue
        sigs = {s.name: s for s in (*blk.inputs, *blk.outputs)}
        for cname, (kind, unit) in declared[el].items():
            sig = sigs.get(cname)
            if sig is None:
                if kind in ("input", "output"):
                    problems.append(f"{name}: component '{el}': connector '{cname}' ({kind}) is not an {kind} of "
                                    f"its FMU")
                continue
            if unit is not None and (sig.unit or "") != unit:
                problems.append(f"{name}: component '{el}': connector '{cname}' has unit '{unit}', its FMU variable "
                                f"'{sig.unit}'")
        blocks.append(blk)
    if problems:
        raise InputError(problems)
    try:
        sim = Simulation(blocks, wires, dt_s=float(dt_s), t0_s=t0_s)
    except InputError as exc:
        raise InputError([f"{name}: {p}" for p in exc.problems]) from None
    return System(sim, float(t_final_s), 0, "auto", None, path)


def _binding(pb, zf, name: str, where: str, into: dict[str, float], prefix: str) -> list[str]:
    problems: list[str] = []
    if pb.find(f"{{{SSD}}}ParameterMapping") is not None:
        problems.append(f"{name}: {where}: parameter mappings are not supported")
    src = pb.get("source")
    values: dict[str, float] = {}
    if src is not None:
        if src.startswith("file:"):
            src = src[5:]
        if src not in zf.namelist():
            problems.append(f"{name}: {where}: parameter set '{src}' is not in the archive")
        else:
            values = _read_ssv(zf.read(src), f"{name} {src}", problems)
    else:
        inline = pb.find(f"{{{SSD}}}ParameterValues")
        if inline is not None:
            values = _ssv_values(inline, f"{name} {where} inline values", problems)
    into.update({(k[len(prefix):] if prefix and k.startswith(prefix) else k): v for k, v in values.items()})
    return problems




def _expose_states(fmu: Path, names: set[str], out: Path) -> None:
    """Copy an FMI 2 plant FMU with the continuous states in ``names`` made outputs (the container links only
    outputs; the delayed PI and the LQR feed back every state, and a plant may expose only its measured angles).

    Only ``modelDescription.xml`` changes: ``causality="output"`` on those states and an ``Outputs`` entry each
    (a state output depends on itself); the binary reads any variable by value reference, so it is untouched.
    """
    with zipfile.ZipFile(fmu) as zf:
        md = zf.read("modelDescription.xml").decode()
        root = ET.fromstring(md)
        svs = root.findall("ModelVariables/ScalarVariable")
        changed = []
        for i, sv in enumerate(svs, start=1):
            if sv.get("name") in names and sv.get("causality") == "local":
                sv.set("causality", "output")
                changed.append(i)
        if not changed:
            shutil.copyfile(fmu, out)
            return
        outs = root.find("ModelStructure/Outputs")
        if outs is None:
            outs = ET.Element("Outputs")
            root.find("ModelStructure").insert(0, outs)
        entries = {int(u.get("index")): u for u in outs.findall("Unknown")}
        for i in changed:
            entries[i] = ET.Element("Unknown", index=str(i), dependencies=str(i))
        for u in list(outs):
            outs.remove(u)
        for i in sorted(entries):  # in the order of the variables
            outs.append(entries[i])
        text = '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode")
        with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as zo:
            for item in zf.infolist():
                zo.writestr(item, text if item.filename == "modelDescription.xml" else zf.read(item.filename))


# -- one FMU for the whole loop ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LoopFMU:
    """Result of :func:`export_loop_fmu`.

    Parameters
    ----------
    path : Path
        The container FMU.
    inputs : tuple of str
        Its inputs (the plant's unconnected inputs, i.e. the disturbance inputs, named ``<variable>``).
    outputs : tuple of str
        Its outputs (the plant's outputs and states, the controls, named ``<variable>``).
    left_out : tuple of str
        The recipe's parts not in the FMU (as for SSP).
    """

    path: Path
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    left_out: tuple[str, ...]


def export_loop_fmu(recipe: LoopRecipe, out: str | Path, *, fmi_version: int = 2) -> LoopFMU:
    """Write the recipe's deterministic loop as ONE co-simulation FMU (an FMU container of the FMU Manipulation
    Toolbox: the plant and controller FMUs inside, coupled at the recipe's master step ``dt_s``).

    Parameters
    ----------
    recipe : LoopRecipe
        The loop (controllers as for :func:`export_ssp`).
    out : str or Path
        The ``.fmu`` file (the caller checks that it may be written).
    fmi_version : {2, 3}
        FMI version of the container interface; the embedded FMUs are FMI 2.

    Returns
    -------
    LoopFMU

    Raises
    ------
    InputError
        As :func:`export_ssp`; ``fmu-manipulation-toolbox`` not installed.
    """
    try:
        from fmu_manipulation_toolbox.assembly import AssemblyNode
    except ImportError:
        raise InputError("the single-FMU export needs the FMU Manipulation Toolbox: pip install "
                         "fmu-manipulation-toolbox") from None
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix="labsuite-loopfmu-") as tmp:
        work = Path(tmp)
        model, plant_fmu, ctrl_fmu, conns, start, left, src_fmu = loop_parts(recipe, work, fmi_version=2)
        needed = {va for (a, va, _, _) in conns if a == "plant"}
        _expose_states(plant_fmu, needed, work / "plant.fmu")
        if ctrl_fmu is not None and Path(ctrl_fmu) != work / "controller.fmu":
            shutil.copyfile(ctrl_fmu, work / "controller.fmu")
        node = AssemblyNode(out.name, step_size=float(recipe.dt_s), auto_link=False, auto_input=False,
                            auto_output=False, sequential=True)
        if src_fmu is not None:  # written by loop_parts as work/sources.fmu; first: the topological order
            node.add_fmu("sources.fmu")
        node.add_fmu("plant.fmu")
        if ctrl_fmu is not None:
            node.add_fmu("controller.fmu")
        for a, va, b, vb in conns:
            node.add_link(f"{a}.fmu", va, f"{b}.fmu", vb)
        for el, table in start.items():
            for k, v in table.items():
                node.add_start_value(f"{el}.fmu", k, repr(float(v)))
        variables = _variables(plant_fmu)
        connected = {vb for (_, _, b, vb) in conns if b == "plant"}
        inputs = [v for v in model.input_names if v not in connected and v not in start["plant"]
                  and getattr(variables.get(v), "causality", "") == "input"]
        for v in inputs:
            node.add_input(v, "plant.fmu", v)
        outputs = [v for v in dict.fromkeys((*model.output_names, *model.state_names))
                   if getattr(variables.get(v), "causality", "") == "output"]
        for v in outputs:
            node.add_output("plant.fmu", v, v)
        controls = [model.inputs[i].name for i in model.control_indices]
        if ctrl_fmu is not None:
            for c in controls:
                node.add_output("controller.fmu", c, c)
            outputs += controls
        try:
            node.make_fmu(work, fmi_version=fmi_version)
        except Exception as exc:  # noqa: BLE001 - the toolbox raises its own exception types
            raise InputError(f"the FMU container could not be built: {type(exc).__name__}: {exc}") from None
        with zipfile.ZipFile(work / out.name, "a", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(LOOP_FMU_RECIPE, recipe.to_toml())  # what it was built from (and labsuite's mark)
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(work / out.name), out)
    return LoopFMU(out, tuple(inputs), tuple(outputs), tuple(left))
