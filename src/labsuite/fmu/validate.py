"""Validation of a built FMU: fmpy's checks plus labsuite's own consistency checks."""

from __future__ import annotations

import shutil
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from labsuite.models.base import PlantModel

__all__ = ["ValidationReport", "validate"]


@dataclass(frozen=True)
class ValidationReport:
    """Result of :func:`validate`.

    Parameters
    ----------
    path : Path
        The FMU.
    problems : tuple of str
        Every problem found (empty when the FMU is valid).
    """

    path: Path
    problems: tuple[str, ...]

    @property
    def ok(self) -> bool:
        """True when no problem was found."""
        return not self.problems


def validate(path: str | Path, *, model: PlantModel | None = None, atol_derivative: float = 1e-9) -> ValidationReport:
    """Validate an FMU with ``fmpy.validation.validate_fmu`` and, given the model, against it.

    With ``model``, checks that the variable names, units and start values match the model and its
    default operating point, that the binary exists for this platform, and that the FMU's derivatives
    at the start values (ModelExchange, through the C API) equal ``model.eval_f`` within
    ``atol_derivative`` (state-derivative units) plus a 1e-12 relative term (round-off of the
    compiled expression).

    Parameters
    ----------
    path : str or Path
        The ``.fmu``.
    model : PlantModel, optional
        The plant the FMU should represent.
    atol_derivative : float
        Absolute tolerance of the derivative comparison.

    Returns
    -------
    ValidationReport
    """
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    path = Path(path)
    problems: list[str] = []
    if not zipfile.is_zipfile(path):
        return ValidationReport(path, (f"{path}: not a zip file",))
    problems.extend(f"fmpy: {p}" for p in validate_fmu(str(path)))
    if model is None or problems:
        return ValidationReport(path, tuple(problems))
    md = read_model_description(str(path))
    by_name = {v.name: v for v in md.modelVariables}
    op = model.default_operating_point()
    for group, values in (("states", op.x0), ("inputs", op.u0)):
        for var, start in zip(getattr(model, group), values, strict=True):
            v = by_name.get(var.name)
            if v is None:
                problems.append(f"variable '{var.name}' ({group}) missing")
                continue
            if v.unit != var.unit:
                problems.append(f"variable '{var.name}': unit '{v.unit}', expected '{var.unit}'")
            if v.start is None or not np.isclose(float(v.start), start, rtol=0, atol=0):
                problems.append(f"variable '{var.name}': start {v.start}, expected {start!r}")
    for q in model.parameters:
        v = by_name.get(q.name)
        if v is None or v.causality != "parameter":
            problems.append(f"parameter '{q.name}' missing")
        elif float(v.start) != model.parameter_values[q.name]:
            problems.append(f"parameter '{q.name}': start {v.start}, expected {model.parameter_values[q.name]!r}")
    for name in model.output_names:
        if name not in by_name or by_name[name].causality != "output":
            problems.append(f"output '{name}' missing or not causality output")
    if not problems:
        problems.extend(_check_derivatives(path, model, op, atol_derivative))
    return ValidationReport(path, tuple(problems))


def _check_derivatives(path: Path, model: PlantModel, op, atol: float) -> list[str]:
    from fmpy import extract, instantiate_fmu, read_model_description

    md = read_model_description(str(path))
    vrs = [v.valueReference for v in md.modelVariables if v.name in {f"der({n})" for n in model.state_names}]
    unzipdir = extract(str(path))
    fmu = instantiate_fmu(unzipdir, md, fmi_type="ModelExchange")
    try:
        if md.fmiVersion.startswith("2"):
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            xdot = np.array(fmu.getReal(vrs))
        else:
            fmu.enterInitializationMode(startTime=0.0)
            fmu.exitInitializationMode()
            xdot = np.array(fmu.getFloat64(vrs))
        fmu.terminate()
    finally:
        fmu.freeInstance()
        shutil.rmtree(unzipdir, ignore_errors=True)
    ref = model.eval_f(op.x0, op.u0)
    bad = np.abs(xdot - ref) > atol + 1e-12 * np.abs(ref)
    return [f"der({model.state_names[i]}) = {xdot[i]!r} at the start values, model gives {ref[i]!r}"
            for i in np.flatnonzero(bad)]
