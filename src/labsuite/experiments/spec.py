"""Experiment specifications: TOML files -> frozen, validated :class:`ExperimentSpec`.

A spec file looks like::

    name = "guide-3.2.7-lqr-sweep"      # unique experiment name
    kind = "twin.lqr_sweep"             # registered experiment function (see ``labsuite experiments``)
    section = "guide 3.2 item 7"
    title_key = "exp.guide_3_2_7.title"
    seed = 7                            # every random draw comes from numpy.random.default_rng(seed)
    plant = "twin-rotor"
    variant = "physical"                # preset name, or a table decision -> choice

    [parameters]                        # plant parameter overrides (SI units)
    [params]                            # the experiment kind's own options (defaults in the registry)
    [criteria]                          # pass/fail criteria of the verdicts (merged over the kind's)
    regulates = { op = "<=", threshold = 0.02, unit = "rad", description = "max |e| over the last 20 %" }

Every problem (unknown key with the nearest valid one, wrong type, bad plant) is collected and
raised once as :class:`labsuite.errors.InputError`.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labsuite.errors import InputError, suggest

__all__ = ["ExperimentSpec", "load_spec", "parse_spec", "TOP_LEVEL_KEYS", "canonical_json"]

#: Keys allowed at the top level of a spec file, with their expected Python types.
TOP_LEVEL_KEYS: dict[str, tuple[type, ...]] = {
    "name": (str,), "kind": (str,), "section": (str,), "title_key": (str,), "seed": (int,),
    "plant": (str,), "variant": (str, dict), "parameters": (dict,), "params": (dict,), "description": (str,),
    "based_on": (str,),
    "uses": (list,),
    "criteria": (dict,),
}
REQUIRED_KEYS = ("name", "kind", "section", "title_key", "seed", "plant")


@dataclass(frozen=True)
class ExperimentSpec:
    """A validated experiment specification.

    Parameters
    ----------
    name : str
        Unique experiment name (``"guide-3.2.7-lqr-sweep"``).
    kind : str
        Registered experiment function.
    section : str
        Document section implemented (``"guide 3.2 item 7"``).
    title_key : str
        Message key of the title (report catalogs).
    seed : int
        Seed of the experiment's ``numpy.random.Generator``.
    plant : str
        Plant registry name.
    variant : str or mapping or None
        Plant variant (preset or decision -> choice).
    parameters : mapping
        Plant parameter overrides in SI units.
    params : mapping
        The kind's options, with every default filled in.
    description : str
        Free text.
    uses : tuple of str
        Results of earlier experiments this one reads, ``"<experiment>:<number key>"`` (e.g.
        ``"guide-3.3.3-rig-observers:chosen.vw_ratio_factor"``): the runner runs (or loads) the upstream
        experiment first, hands the values to the context (:meth:`Context.upstream`) and puts them in the
        cache key, so a changed upstream result re-runs this experiment.
    criteria : mapping
        Criterion name -> :class:`~labsuite.experiments.verdicts.Criterion`: the kind's defaults with the
        spec's ``[criteria]`` merged over them (part of :meth:`to_dict` and :meth:`digest`).
    source : str
        Where the spec came from (file path or ``"<dict>"``).
    based_on : str or None
        For a student's copy (``labsuite experiments --copy``): the shipped experiment it derives from;
        the report places it (and replaces that experiment) there, under its own name.
    """

    name: str
    kind: str
    section: str
    title_key: str
    seed: int
    plant: str
    variant: Any = None
    parameters: Mapping[str, float] = field(default_factory=dict)
    params: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""
    source: str = "<dict>"
    based_on: str | None = None
    uses: tuple[str, ...] = ()
    criteria: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The spec as a plain dict (TOML-able; ``source`` excluded)."""
        out: dict[str, Any] = {"name": self.name, "kind": self.kind, "section": self.section,
                               "title_key": self.title_key, "seed": self.seed, "plant": self.plant,
                               "parameters": dict(self.parameters), "params": copy.deepcopy(dict(self.params))}
        if self.variant is not None:
            out["variant"] = copy.deepcopy(self.variant)
        if self.description:
            out["description"] = self.description
        if self.based_on is not None:
            out["based_on"] = self.based_on
        if self.uses:
            out["uses"] = list(self.uses)
        if self.criteria:
            out["criteria"] = {name: c.to_dict() for name, c in self.criteria.items()}
        return out

    def upstream_names(self) -> tuple[str, ...]:
        """Names of the experiments listed in :attr:`uses` (each once, in order)."""
        return tuple(dict.fromkeys(u.split(":", 1)[0] for u in self.uses))

    def digest(self) -> str:
        """SHA-256 of the canonical JSON of :meth:`to_dict`."""
        return hashlib.sha256(canonical_json(self.to_dict()).encode()).hexdigest()

    def with_params(self, **overrides: Any) -> ExperimentSpec:
        """A copy with some ``params`` replaced (validated against the kind's schema)."""
        data = self.to_dict()
        data["params"] = {**data["params"], **overrides}
        return parse_spec(data, source=self.source)


def canonical_json(obj: Any) -> str:
    """Deterministic JSON (sorted keys, no whitespace) used for hashing."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def _type_name(types: tuple[type, ...]) -> str:
    names = {str: "string", int: "integer", float: "number", bool: "boolean", dict: "table", list: "array"}
    return " or ".join(names.get(t, t.__name__) for t in types)


def _finite(value: int | float) -> bool:
    """Whether a TOML number is a finite float (an integer beyond the float range is not)."""
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


#: Spec params that are durations of a simulation (s): each > 0; ``t_final_s / dt_s`` is bounded.
DURATION_KEYS = ("t_final_s", "dt_s", "ctrl_dt_s")


def check_physical_params(plant: str, params: Mapping[str, Any], *, source: str) -> list[str]:
    """Problems of a spec's ``[params]`` that type checks cannot see (every problem listed).

    * operating-point keywords (``phi0_rad``, ``eps0_rad``, also with a prefix such as ``design_phi0_rad``)
      inside the plant's physical ``operating_ranges`` (e.g. ``phi0_rad = 3``, a typo for 0.3, is an
      inverted Twin Rotor beam and is refused);
    * durations (:data:`DURATION_KEYS`) > 0, and at most ``max_steps()`` simulation steps
      (``t_final_s / dt_s``; the bound is ``$LABSUITE_MAX_STEPS`` or 2e6).

    Parameters
    ----------
    plant : str
        Plant registry name.
    params : mapping
        The type-checked params.
    source : str
        Origin used in the messages.
    """
    from labsuite.models.registry import PLANTS

    problems: list[str] = []
    ranges = {r.keyword: r for r in getattr(PLANTS.get(plant), "OPERATING_RANGES", ())}
    for key, value in params.items():
        if isinstance(value, bool) or not isinstance(value, int | float) or not _finite(value):
            continue
        rng = next((r for kw, r in ranges.items() if key == kw or key.endswith("_" + kw)), None)
        if rng is not None and rng.problem(float(value)):
            problems.append(f"{source}: params.{key} = {value!r}: outside the rig's range [{rng.low:g}, "
                            f"{rng.high:g}] {rng.unit} of {rng.keyword} ({rng.source})")
    durations = {k: params[k] for k in DURATION_KEYS if isinstance(params.get(k), int | float)
                 and not isinstance(params.get(k), bool) and _finite(params[k])}
    for key, value in durations.items():
        if not value > 0:
            problems.append(f"{source}: params.{key} = {value!r}: expected a duration > 0 s")
    t_final, dt = durations.get("t_final_s"), durations.get("dt_s")
    if t_final and dt and t_final > 0 and dt > 0:
        from labsuite.control.blocks.loops import max_steps

        limit = max_steps()
        if t_final / dt > limit:
            problems.append(f"{source}: params.t_final_s / params.dt_s = {t_final:g} / {dt:g} = {t_final / dt:.3g} "
                            f"steps, more than {limit} (every step is recorded in memory); shorten t_final_s, "
                            "enlarge dt_s, or raise $LABSUITE_MAX_STEPS")
    return problems


def _check_value(problems: list[str], where: str, value: Any, default: Any) -> Any:
    """Check ``value`` against the type of ``default``; return the (normalized) value."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            problems.append(f"{where} = {value!r}: expected a boolean (true/false)")
        return value
    if isinstance(default, int | float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            problems.append(f"{where} = {value!r}: expected a number")
            return value
        if isinstance(default, int) and not isinstance(default, bool) and not isinstance(value, int):
            problems.append(f"{where} = {value!r}: expected an integer")
            return value
        if not _finite(value) and _finite(default):
            problems.append(f"{where} = {value!r}: expected a finite number")
            return value
        return float(value) if isinstance(default, float) else value
    if isinstance(default, str):
        if not isinstance(value, str):
            problems.append(f"{where} = {value!r}: expected a string")
        return value
    if isinstance(default, list):
        if not isinstance(value, list):
            problems.append(f"{where} = {value!r}: expected an array like {default!r}")
            return value
        if default and all(isinstance(d, int | float) and not isinstance(d, bool) for d in default):
            bad = [v for v in value if isinstance(v, bool) or not isinstance(v, int | float)]
            if bad:
                problems.append(f"{where}: entries {bad!r} are not numbers (expected an array of numbers)")
                return value
            bad = [v for v in value if not _finite(v)]
            if bad:
                problems.append(f"{where}: entries {bad!r} are not finite (expected an array of finite numbers)")
                return value
            return [float(v) for v in value]
        return value
    if isinstance(default, dict):
        if not isinstance(value, dict):
            problems.append(f"{where} = {value!r}: expected a table")
        return value
    return value


def parse_spec(data: Mapping[str, Any], *, source: str = "<dict>") -> ExperimentSpec:
    """Validate a spec mapping and fill in the kind's defaults.

    Parameters
    ----------
    data : mapping
        The parsed TOML.
    source : str
        Origin used in the error messages.

    Returns
    -------
    ExperimentSpec

    Raises
    ------
    InputError
        Listing every problem (unknown keys with suggestions, missing keys, wrong types, unknown
        kind or plant, unknown params).
    """
    from labsuite.experiments.registry import KINDS, load_kinds
    from labsuite.models.registry import PLANTS

    load_kinds()
    problems: list[str] = []
    for key in data:
        if key not in TOP_LEVEL_KEYS:
            problems.append(f"{source}: unknown key '{key}'{suggest(key, TOP_LEVEL_KEYS)}; expected one of "
                            f"{', '.join(TOP_LEVEL_KEYS)}")
    for key in REQUIRED_KEYS:
        if key not in data:
            problems.append(f"{source}: missing key '{key}' ({_type_name(TOP_LEVEL_KEYS[key])})")
    for key, types in TOP_LEVEL_KEYS.items():
        if key in data:
            value = data[key]
            if isinstance(value, bool) or not isinstance(value, types):
                problems.append(f"{source}: '{key}' = {value!r}: expected a {_type_name(types)}")
    kind = data.get("kind")
    params_in = data.get("params", {}) if isinstance(data.get("params", {}), dict) else {}
    params: dict[str, Any] = {}
    if isinstance(kind, str):
        if kind not in KINDS:
            problems.append(f"{source}: unknown kind '{kind}'{suggest(kind, KINDS)}; see `labsuite experiments "
                            "--kinds`")
        else:
            schema = KINDS[kind].defaults
            for key, value in params_in.items():
                if key not in schema:
                    problems.append(f"{source}: [params] unknown key '{key}'{suggest(key, schema)} for kind "
                                    f"'{kind}'; expected one of {', '.join(schema) or '(none)'}")
                    continue
                params[key] = _check_value(problems, f"{source}: params.{key}", value, schema[key])
            for key, default in schema.items():
                params.setdefault(key, copy.deepcopy(default))
            plant_req = KINDS[kind].plant
            if plant_req and isinstance(data.get("plant"), str) and data["plant"] != plant_req:
                problems.append(f"{source}: kind '{kind}' needs plant '{plant_req}', got '{data['plant']}'")
    plant = data.get("plant")
    if isinstance(plant, str) and plant not in PLANTS:
        problems.append(f"{source}: unknown plant '{plant}'{suggest(plant, PLANTS)}; expected one of "
                        f"{', '.join(PLANTS)}")
    elif isinstance(plant, str):
        problems += check_physical_params(plant, params, source=source)
        variant = data.get("variant")
        if isinstance(variant, str | dict) and not isinstance(variant, bool):
            try:
                PLANTS[plant].resolve_variant(variant)
            except InputError as exc:
                problems += [f"{source}: variant: {p}" for p in exc.problems]
    seed = data.get("seed")
    if isinstance(seed, int) and not isinstance(seed, bool) and seed < 0:
        problems.append(f"{source}: seed = {seed}: expected an integer >= 0")
    criteria = _parse_criteria(data, kind, source, problems)
    overrides = data.get("parameters", {})
    if isinstance(overrides, dict) and isinstance(plant, str) and plant in PLANTS:
        from labsuite.models.base import validate_parameter_values

        problems += validate_parameter_values(PLANTS[plant].PARAMETERS, overrides, require_all=False,
                                              origin=f"{source}: [parameters]")
    uses = data.get("uses", [])
    if isinstance(uses, list):
        for u in uses:
            if not (isinstance(u, str) and u.count(":") == 1 and all(u.split(":"))):
                problems.append(f"{source}: uses entry {u!r}: expected '<experiment name>:<number key>', e.g. "
                                "'guide-3.3.3-rig-observers:chosen.vw_ratio_factor'")
            elif u.split(":")[0] == data.get("name"):
                problems.append(f"{source}: uses entry {u!r}: an experiment cannot use its own result")
    if problems:
        raise InputError(problems)
    return ExperimentSpec(name=data["name"], kind=kind, section=data["section"], title_key=data["title_key"],
                          seed=int(data["seed"]), plant=plant, variant=data.get("variant"),
                          parameters={k: float(v) for k, v in overrides.items()}, params=params,
                          description=data.get("description", ""), source=source, criteria=criteria,
                          based_on=data.get("based_on"), uses=tuple(uses) if isinstance(uses, list) else ())


def _parse_criteria(data: Mapping[str, Any], kind: Any, source: str, problems: list[str]) -> dict[str, Any]:
    """The kind's default criteria with the spec's ``[criteria]`` table merged over them."""
    from labsuite.experiments.registry import KINDS
    from labsuite.experiments.verdicts import parse_criteria

    defaults = KINDS[kind].criteria if isinstance(kind, str) and kind in KINDS else {}
    table = data.get("criteria")
    return parse_criteria(table if isinstance(table, dict) else None, where=f"{source}: [criteria]",
                          problems=problems, defaults=defaults)


def load_spec(path: str | Path) -> ExperimentSpec:
    """Load and validate a spec TOML file.

    Raises
    ------
    InputError
        Missing, unreadable or non-UTF-8 file, a directory, invalid TOML, or any validation problem (all
        listed).
    """
    from labsuite.models.base import read_toml

    path = Path(path)
    return parse_spec(read_toml(path, what="spec file"), source=path.name)
