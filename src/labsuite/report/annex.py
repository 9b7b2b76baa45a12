"""The files behind the report (guide §4: "adjunte ... el (los) modelo(s) ... como anexo"), copied into it.

:func:`annex_files` finds, for a set of experiment results, the plant FMUs they simulated (the same files the
runner hashed into each result's cache key, ``meta["cache_ingredients"]["fmu_sha256"]``), the spec files and
the plants' parameter files. The report copies them into ``annex/`` of its directory and lists them with their
SHA-256 (computed on the copied bytes) and links; an FMU whose current file no longer has the hash recorded by
the result is marked, never silently listed as the one used.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from labsuite.experiments.results import ExperimentResult

__all__ = ["AnnexFile", "annex_files", "file_sha256_bytes"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AnnexFile:
    """One file of the annex.

    Attributes
    ----------
    kind : {"fmu", "controller", "spec", "parameters"}
        What the file is (``controller``: a controller FMU of a design the report uses,
        :mod:`labsuite.report.controllers`).
    file : str
        Path inside the report directory (``annex/<kind>/<name>``), the link target.
    source : Path
        Where it was copied from.
    sha256 : str
        SHA-256 of the file's bytes (hex).
    size_bytes : int
        File size.
    used_by : tuple of str
        Experiments that used it.
    label : str
        ``plant`` / ``rig`` for FMUs (the runner's label), the plant or experiment name otherwise.
    recorded_sha256 : str or None
        For FMUs: the hash the results recorded (None for the other kinds).
    """

    kind: str
    file: str
    source: Path
    sha256: str
    size_bytes: int
    used_by: tuple[str, ...]
    label: str
    recorded_sha256: str | None = None

    @property
    def matches(self) -> bool:
        """Whether the file is the one the results recorded (always True for specs and parameter files)."""
        return self.recorded_sha256 is None or self.recorded_sha256 == self.sha256


def file_sha256_bytes(path: Path) -> tuple[str, int]:
    """SHA-256 (hex) and size of a file."""
    data = Path(path).read_bytes()
    return hashlib.sha256(data).hexdigest(), len(data)


def _spec_of(result: ExperimentResult):
    from labsuite.experiments.spec import parse_spec

    spec = result.meta.get("spec") if isinstance(result.meta, Mapping) else None
    if not isinstance(spec, Mapping):
        return None
    try:
        return parse_spec(dict(spec), source=result.name)
    except Exception as exc:  # noqa: BLE001 - an old or foreign result: listed without its FMU
        log.warning("annex: spec of %s not readable: %s", result.name, exc)
        return None


def _spec_file(result: ExperimentResult) -> Path | None:
    user = result.meta.get("user_spec") if isinstance(result.meta, Mapping) else None
    if isinstance(user, Mapping) and user.get("file"):
        p = Path(str(user["file"]))
        return p if p.is_file() else None
    from labsuite.experiments import registry

    p = Path(registry.__file__).resolve().parent / "specs" / f"{result.name}.toml"
    return p if p.is_file() else None


def annex_files(results: Mapping[str, ExperimentResult], *, controllers: Sequence[tuple[Any, Path]] = ()
                ) -> list[AnnexFile]:
    """The FMUs, spec files and parameter files behind ``results`` (failed results included), and the
    ``controllers`` (``(ControllerDesignInputs, FMU path)``, from
    :func:`labsuite.report.controllers.ensure_controller_fmus`)
    after the plant FMUs."""
    fmus: dict[Path, dict[str, Any]] = {}
    located: dict[tuple, dict[str, Path]] = {}  # results that recorded the same FMU hashes use the same files
    for r in results.values():
        recorded = ((r.meta.get("cache_ingredients") or {}).get("fmu_sha256") or {}) if isinstance(r.meta, Mapping) \
            else {}
        if not recorded:
            continue
        spec = _spec_of(r)
        if spec is None:
            continue
        key = (spec.plant, tuple(sorted((str(k), str(v)) for k, v in recorded.items())))
        if key not in located:
            try:
                from labsuite.experiments.runner import fmu_files

                located[key] = fmu_files(spec)
            except Exception as exc:  # noqa: BLE001 - the FMU layer is optional for the report
                log.warning("annex: FMUs of %s not located: %s", r.name, exc)
                continue
        paths = located[key]
        for label, path in paths.items():
            if label not in recorded:
                continue
            entry = fmus.setdefault(path.resolve(), {"label": label, "used_by": [], "recorded": str(recorded[label])})
            entry["used_by"].append(r.name)
    out: list[AnnexFile] = []
    for path, e in sorted(fmus.items(), key=lambda kv: (kv[1]["label"], kv[0].name)):
        sha, size = file_sha256_bytes(path)
        name = path.name if e["label"] == "plant" else f"{e['label']}-{path.name}"
        out.append(AnnexFile(kind="fmu", file=f"annex/fmu/{name}", source=path, sha256=sha, size_bytes=size,
                             used_by=tuple(e["used_by"]), label=e["label"], recorded_sha256=e["recorded"]))
    for design, path in controllers:
        sha, size = file_sha256_bytes(path)
        out.append(AnnexFile(kind="controller", file=f"annex/fmu/{path.name}", source=path, sha256=sha,
                             size_bytes=size, used_by=(design.experiment,), label=design.kind))
    plants: dict[str, list[str]] = {}
    for r in results.values():
        p = _spec_file(r)
        if p is not None:
            sha, size = file_sha256_bytes(p)
            out.append(AnnexFile(kind="spec", file=f"annex/specs/{p.name}", source=p, sha256=sha, size_bytes=size,
                                 used_by=(r.name,), label=r.name))
        spec = r.meta.get("spec") if isinstance(r.meta, Mapping) else None
        plant = spec.get("plant") if isinstance(spec, Mapping) else None
        if isinstance(plant, str):
            plants.setdefault(plant, []).append(r.name)
    from labsuite.models.registry import parameter_file_path

    for plant, used in sorted(plants.items()):
        try:
            p = parameter_file_path(plant)
        except Exception:  # noqa: BLE001 - an unknown plant has no parameter file
            continue
        if p.is_file():
            sha, size = file_sha256_bytes(p)
            out.append(AnnexFile(kind="parameters", file=f"annex/parameters/{p.name}", source=p, sha256=sha,
                                 size_bytes=size, used_by=tuple(used), label=plant))
    return out
