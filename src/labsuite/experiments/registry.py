"""Registry of experiment kinds (functions) and of the shipped experiment specs.

An experiment *kind* is a function ``fn(ctx: Context) -> None`` that fills the context's result
builder (numbers, tables, figures, findings); it is registered with :func:`kind` together with
the defaults of its ``[params]`` (which are also the validation schema of the spec files).
The shipped specs live in ``labsuite/experiments/specs/*.toml``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labsuite.errors import InputError, suggest

__all__ = ["Kind", "KINDS", "kind", "load_kinds", "SPEC_DIR", "shipped_specs", "get_spec", "spec_names"]

#: Modules that register kinds (imported lazily by :func:`load_kinds`).
LIBRARY_MODULES = (
    "labsuite.experiments.library.twin_model",
    "labsuite.experiments.library.twin_sim",
    "labsuite.experiments.library.twin_control",
    "labsuite.experiments.library.twin_concepts",
    "labsuite.experiments.library.twin_rig",
    "labsuite.experiments.library.heli",
)

SPEC_DIR = Path(__file__).parent / "specs"


@dataclass(frozen=True)
class Kind:
    """A registered experiment function.

    Parameters
    ----------
    name : str
        Kind name (``"twin.lqr_sweep"``).
    fn : callable
        ``fn(ctx) -> None``.
    defaults : mapping
        Default ``[params]`` (schema: a spec may only set these keys, with the same types).
    plant : str
        Required plant registry name (empty: any).
    uses_fmu : bool
        Whether it simulates the plant FMU (the FMU's hash then enters the cache key).
    doc : str
        First docstring line.
    cost : float
        Rough relative run time (schedules long experiments first).
    criteria : mapping
        Default pass/fail criteria of the kind's verdicts (name -> :class:`~labsuite.experiments.verdicts.Criterion`);
        a spec's ``[criteria]`` table is merged over them.
    """

    name: str
    fn: Callable[..., None]
    defaults: Mapping[str, Any] = field(default_factory=dict)
    plant: str = ""
    uses_fmu: bool = False
    doc: str = ""
    cost: float = 1.0
    criteria: Mapping[str, Any] = field(default_factory=dict)


KINDS: dict[str, Kind] = {}
_LOADED = False


def kind(name: str, *, defaults: Mapping[str, Any] | None = None, plant: str = "", uses_fmu: bool = False,
         cost: float = 1.0, criteria: Mapping[str, Any] | None = None):
    """Decorator registering an experiment function under ``name``.

    ``criteria`` maps a criterion name to ``{op, threshold, unit, description}`` (see
    :mod:`labsuite.experiments.verdicts`); an invalid table is a programming error (``ValueError``).
    """
    from labsuite.experiments.verdicts import parse_criteria

    problems: list[str] = []
    parsed = parse_criteria(criteria or {}, where=f"kind '{name}': criteria", problems=problems)
    if problems:
        raise ValueError("; ".join(problems))

    def wrap(fn):
        doc = (fn.__doc__ or "").strip().splitlines()[0] if fn.__doc__ else ""
        KINDS[name] = Kind(name=name, fn=fn, defaults=dict(defaults or {}), plant=plant, uses_fmu=uses_fmu,
                           doc=doc, cost=cost, criteria=parsed)
        return fn

    return wrap


def load_kinds() -> dict[str, Kind]:
    """Import every library module (registering its kinds) once; return :data:`KINDS`."""
    global _LOADED
    if not _LOADED:
        _LOADED = True
        for mod in LIBRARY_MODULES:
            importlib.import_module(mod)
    return KINDS


def shipped_specs() -> dict[str, Path]:
    """Experiment name -> spec file of every shipped spec (sorted by file name)."""
    import tomllib

    out: dict[str, Path] = {}
    for path in sorted(SPEC_DIR.glob("*.toml")):
        data = tomllib.loads(path.read_text(encoding="utf-8"))
        out[str(data.get("name", path.stem))] = path
    return out


def spec_names() -> list[str]:
    """Names of the shipped experiments, in order."""
    return list(shipped_specs())


def get_spec(name: str):
    """Load the shipped spec ``name``.

    Raises
    ------
    InputError
        Unknown name (the nearest one suggested).
    """
    from labsuite.experiments.spec import load_spec

    specs = shipped_specs()
    if name not in specs:
        raise InputError(f"unknown experiment '{name}'{suggest(name, specs)}; see `labsuite experiments`")
    return load_spec(specs[name])


#: Separator between the shipped experiment's name and the copy's own part (``guide-3.2.9-lqg--my-lqg``).
COPY_SEPARATOR = "--"


def copy_name(base: str, path: str | Path) -> str:
    """The name of a student's copy of the shipped experiment ``base`` written to ``path``.

    ``<base>--<file stem>`` (the stem reduced to ``[A-Za-z0-9._-]``), or ``<base>--copy`` when the stem
    is empty or ``base`` itself; a stem that already starts with ``<base>--`` is used as it is.
    """
    import re

    stem = re.sub(r"[^A-Za-z0-9._-]+", "-", Path(path).stem).strip("-.")
    if stem.startswith(base + COPY_SEPARATOR):
        return stem
    return f"{base}{COPY_SEPARATOR}{stem if stem and stem != base else 'copy'}"


def load_user_spec(path: str | Path):
    """Load a student's spec file; it never runs under a shipped experiment's name.

    A copy from ``labsuite experiments --copy`` already has its own name and ``based_on``. A file that
    keeps a shipped name (an older copy, a hand edit) is given :func:`copy_name` and ``based_on`` that
    experiment, so its results, cache entry and output directory never replace the official ones.
    The shipped spec files themselves load unchanged.

    Raises
    ------
    InputError
        The file is invalid, or ``based_on`` names no shipped experiment.
    """
    from dataclasses import replace

    from labsuite.experiments.spec import load_spec

    spec = load_spec(path)
    shipped = shipped_specs()
    if spec.based_on is not None and spec.based_on not in shipped:
        raise InputError(f"{Path(path).name}: based_on = '{spec.based_on}': not a shipped experiment"
                         f"{suggest(spec.based_on, shipped)}; see `labsuite experiments`")
    if spec.name in shipped and Path(path).resolve() != shipped[spec.name].resolve():
        spec = replace(spec, name=copy_name(spec.name, path), based_on=spec.based_on or spec.name)
    return spec
