"""Per-student handouts: each student's parameter file and plant FMU (never any answer)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from labsuite.grading.spec import AssignmentSpec
from labsuite.grading.variants import student_parameters, validate_student_id

__all__ = ["make_handouts", "parameter_toml"]


def parameter_toml(spec: AssignmentSpec, values) -> str:
    """A parameter file in the format of ``labsuite model --parameters`` (every parameter, SI units)."""
    m = spec.plant_model()
    lines = [f"# {spec.title}: your parameters (SI units). Use them for every task.",
             f'plant = "{spec.plant}"', "", "[parameters]"]
    for q in m.parameters:
        lines.append(f'{q.name} = {{ value = {values[q.name]!r}, unit = "{q.unit}" }}  # {q.description}')
    return "\n".join(lines) + "\n"


def make_handouts(spec: AssignmentSpec, student_ids: Sequence[str], *, secret: bytes, out_dir: str | Path,
                  fmu: bool = True, fmi_version: int = 2) -> list[Path]:
    """Write ``<out_dir>/<id>/parameters.toml``, ``assignment.toml`` and (optionally) ``<plant>.fmu``.

    Parameters
    ----------
    spec : AssignmentSpec
        The assignment.
    student_ids : sequence of str
        The roster.
    secret : bytes
        Instructor secret (determines the variants).
    out_dir : path
        Output folder.
    fmu : bool
        Whether to build each student's plant FMU with ``labsuite.fmu.build_fmu``.
    fmi_version : int
        FMI version of the FMUs (2 or 3).

    Returns
    -------
    list of Path
        The students' folders.
    """
    out = Path(out_dir)
    folders = []
    src = Path(spec.source).read_text(encoding="utf-8") if spec.source and Path(spec.source).exists() else ""
    for sid in student_ids:
        validate_student_id(sid)
        values = student_parameters(spec, sid, secret)
        d = out / sid
        d.mkdir(parents=True, exist_ok=True)
        (d / "parameters.toml").write_text(parameter_toml(spec, values), encoding="utf-8")
        if src:
            (d / "assignment.toml").write_text(src, encoding="utf-8")
        manifest = {"student_id": sid, "assignment": spec.name, "plant": spec.plant, "files": ["parameters.toml"]}
        if fmu:
            from labsuite.fmu import build_fmu

            path = build_fmu(spec.plant_model(values), fmi_version=fmi_version, out_dir=d)
            manifest["files"].append(Path(path).name)
        (d / "handout.json").write_text(json.dumps(manifest, indent=2), encoding="utf-8")
        folders.append(d)
    return folders
