"""Plant registry: the one place that lists the plants (adding a plant = adding one module here)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from types import ModuleType

from labsuite.errors import InputError, suggest
from labsuite.models import helicopter, twin_rotor
from labsuite.models.base import PlantModel, load_parameter_file

__all__ = ["PLANTS", "get_plant", "plant_module", "list_plants", "parameter_file_path"]

#: Registry name -> plant module (each has NAME, TITLE, PARAMETERS, DECISIONS, PRESETS, build()).
PLANTS: dict[str, ModuleType] = {twin_rotor.NAME: twin_rotor, helicopter.NAME: helicopter}

_DATA = Path(__file__).parent / "data"


def list_plants() -> list[tuple[str, str]]:
    """Return ``(name, title)`` of every registered plant."""
    return [(name, mod.TITLE) for name, mod in PLANTS.items()]


def plant_module(name: str) -> ModuleType:
    """Return the module of plant ``name``.

    Raises
    ------
    InputError
        Unknown name, with the nearest valid name suggested.
    """
    if name not in PLANTS:
        raise InputError(f"unknown plant '{name}'{suggest(name, PLANTS)}; expected one of {', '.join(PLANTS)}")
    return PLANTS[name]


def parameter_file_path(name: str) -> Path:
    """Path of the shipped parameter TOML file of plant ``name``."""
    plant_module(name)
    return _DATA / f"{name}.toml"


def get_plant(name: str, *, variant: str | Mapping[str, str] | None = None,
              parameters: Mapping[str, float] | None = None,
              parameter_file: str | Path | None = None) -> PlantModel:
    """Build plant ``name``.

    Parameters
    ----------
    name : str
        Registry name (``"twin-rotor"``, ``"helicopter-3dof"``).
    variant : str or mapping, optional
        Preset name or decision -> choice mapping (see the plant's ``DECISIONS``).
    parameters : mapping, optional
        Parameter overrides in SI units (applied after ``parameter_file``).
    parameter_file : str or Path, optional
        A complete parameter TOML file (validated: unknown keys, missing keys, NaN, non-positive).

    Returns
    -------
    PlantModel
    """
    mod = plant_module(name)
    values: dict[str, float] = {}
    if parameter_file is not None:
        values.update(load_parameter_file(parameter_file, mod.PARAMETERS, require_all=True))
    if parameters:
        values.update(parameters)
    build: Callable[..., PlantModel] = mod.build
    return build(variant=variant, parameters=values or None)
