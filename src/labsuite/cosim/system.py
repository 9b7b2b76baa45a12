"""System descriptions: FMUs and blocks wired by name, from a TOML file (``labsuite simulate FILE.toml``).

A system description lists the FMUs (any FMI 2.0 / 3.0 FMU, paths relative to the file), the
blocks (by type, from a registry given by the caller: this layer knows no controllers; the CLI
passes :data:`labsuite.control.blocks.system.BLOCK_TYPES`), the wires and the run settings::

    [simulation]
    dt_s = 0.01            # master step, s (required)
    t_final_s = 2.0        # s (required)
    t0_s = 0.0             # optional
    seed = 0               # optional (noise blocks)
    engine = "auto"        # optional: auto | python | c
    out = "result.csv"     # optional: .csv or .npz, relative to the file
    divergence_bound = 1e6 # optional
    divergence_bounds = { "ball.h" = 10.0 }

    [[fmu]]
    name = "ball"
    path = "BouncingBall.fmu"
    interface = "me"       # optional: auto | cs | me
    integrator = "Radau"   # optional (ME): Radau | BDF | LSODA
    rtol = 1e-6            # optional (ME)
    atol = 1e-9            # optional (ME)
    outputs = ["h", "v"]   # optional
    start_values = { e = 0.8 }

    [[block]]
    name = "ref"
    type = "reference"
    ...                    # the type's own keys

    [wiring]
    connections = ["ref.u -> ball.u"]

Every problem (unknown keys with the nearest one suggested, missing keys, wrong types, then the
FMUs' and blocks' own checks and the wiring checks) is reported in one
:class:`~labsuite.errors.InputError`, naming the file and the table.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from labsuite.cosim.fmu_block import FMUBlock
from labsuite.cosim.master import Simulation
from labsuite.errors import InputError, suggest

__all__ = ["System", "load_system"]

_SIM_KEYS = ("dt_s", "t_final_s", "t0_s", "seed", "engine", "out", "divergence_bound", "divergence_bounds")
_FMU_KEYS = ("name", "path", "interface", "integrator", "rtol", "atol", "outputs", "start_values")
_TOP_KEYS = ("simulation", "fmu", "block", "wiring")


@dataclass(frozen=True)
class System:
    """A loaded system description, ready to run.

    Attributes
    ----------
    simulation : Simulation
        The wired, checked simulation.
    t_final_s : float
        Final time in s.
    seed : int or None
        Run seed.
    engine : str
        ``"auto"``, ``"python"`` or ``"c"``.
    out : Path or None
        Result file (``.csv`` / ``.npz``), resolved relative to the description.
    path : Path
        The description file.
    """

    simulation: Simulation
    t_final_s: float
    seed: int | None
    engine: str
    out: Path | None
    path: Path

    def run(self):
        """Run the system; returns the :class:`~labsuite.cosim.SimResult`."""
        return self.simulation.run(t_final_s=self.t_final_s, seed=self.seed, engine=self.engine)


def _unknown(table: Mapping, valid: tuple[str, ...], where: str) -> list[str]:
    return [f"{where}: unknown key '{k}'{suggest(k, valid)}; expected {', '.join(valid)}" for k in table
            if k not in valid]


def _number(value, where: str, *, positive: bool = False) -> tuple[float | None, list[str]]:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None, [f"{where} = {value!r}: expected a finite number"]
    if positive and not value > 0:
        return None, [f"{where} = {value!r}: expected > 0"]
    return float(value), []


def load_system(path: str | Path, *, block_types: Mapping[str, Callable[..., Any]]) -> System:
    """Read a TOML system description and build its :class:`~labsuite.cosim.Simulation`.

    Parameters
    ----------
    path : str or Path
        The ``.toml`` file.
    block_types : mapping of str to callable
        Block factories by type name: ``factory(name=..., **table) -> Block`` (the table without
        ``name`` and ``type``); a factory raises :class:`~labsuite.errors.InputError` on bad keys.

    Returns
    -------
    System

    Raises
    ------
    InputError
        Every problem of the description, its FMUs, blocks and wiring, listed at once.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"system description '{path}' does not exist")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"system description '{path}': not valid TOML: {exc}") from None
    base = path.parent
    name = path.name
    problems: list[str] = _unknown(doc, _TOP_KEYS, name)
    sim = doc.get("simulation")
    if not isinstance(sim, dict):
        problems.append(f"{name}: missing table [simulation] (with dt_s and t_final_s)")
        sim = {}
    problems += _unknown(sim, _SIM_KEYS, f"{name} [simulation]")
    dt_s = t_final_s = None
    for key in ("dt_s", "t_final_s"):
        if key not in sim:
            problems.append(f"{name} [simulation]: missing '{key}' (s)")
    if "dt_s" in sim:
        dt_s, p = _number(sim["dt_s"], f"{name} [simulation] dt_s", positive=True)
        problems += p
    if "t_final_s" in sim:
        t_final_s, p = _number(sim["t_final_s"], f"{name} [simulation] t_final_s")
        problems += p
    t0_s, p = _number(sim.get("t0_s", 0.0), f"{name} [simulation] t0_s")
    problems += p
    seed = sim.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        problems.append(f"{name} [simulation] seed = {seed!r}: expected a non-negative integer")
    engine = sim.get("engine", "auto")
    if engine not in ("auto", "python", "c"):
        problems.append(f"{name} [simulation] engine = {engine!r}: expected auto, python or c")
    out = sim.get("out")
    if out is not None and (not isinstance(out, str) or Path(out).suffix not in (".csv", ".npz")):
        problems.append(f"{name} [simulation] out = {out!r}: expected a .csv or .npz file name")
    bound, p = _number(sim.get("divergence_bound", 1e6), f"{name} [simulation] divergence_bound", positive=True)
    problems += p
    bounds = sim.get("divergence_bounds", {})
    if not isinstance(bounds, dict):
        problems.append(f"{name} [simulation] divergence_bounds: expected a table of \"block.signal\" = bound")
        bounds = {}

    blocks: list[Any] = []
    fmus = doc.get("fmu", [])
    if not isinstance(fmus, list):
        problems.append(f"{name}: 'fmu' must be an array of tables ([[fmu]])")
        fmus = []
    for i, f in enumerate(fmus):
        where = f"{name} [[fmu]] #{i + 1}" + (f" ('{f.get('name')}')" if isinstance(f, dict) and "name" in f else "")
        if not isinstance(f, dict):
            problems.append(f"{where}: expected a table")
            continue
        problems += _unknown(f, _FMU_KEYS, where)
        missing = [k for k in ("name", "path") if k not in f]
        if missing:
            problems.append(f"{where}: missing {', '.join(repr(k) for k in missing)}")
            continue
        kw = {k: f[k] for k in ("interface", "integrator", "rtol", "atol", "outputs", "start_values") if k in f}
        try:
            blocks.append(FMUBlock(base / str(f["path"]), name=str(f["name"]), **kw))
        except InputError as exc:
            problems += [f"{where}: {p}" for p in exc.problems]
        except TypeError as exc:
            problems.append(f"{where}: {exc}")
    items = doc.get("block", [])
    if not isinstance(items, list):
        problems.append(f"{name}: 'block' must be an array of tables ([[block]])")
        items = []
    for i, b in enumerate(items):
        where = f"{name} [[block]] #{i + 1}" + (f" ('{b.get('name')}')" if isinstance(b, dict) and "name" in b else "")
        if not isinstance(b, dict) or "type" not in b or "name" not in b:
            problems.append(f"{where}: expected a table with 'name' and 'type'")
            continue
        kind = b["type"]
        factory = block_types.get(kind)
        if factory is None:
            problems.append(f"{where}: unknown block type '{kind}'{suggest(str(kind), list(block_types))}; "
                            f"expected one of {', '.join(block_types)}")
            continue
        params = {k: v for k, v in b.items() if k not in ("name", "type")}
        try:
            blocks.append(factory(name=str(b["name"]), **params))
        except InputError as exc:
            problems += [f"{where}: {p}" for p in exc.problems]
    wiring = doc.get("wiring", {})
    conns = wiring.get("connections", []) if isinstance(wiring, dict) else None
    if isinstance(wiring, dict):
        problems += _unknown(wiring, ("connections",), f"{name} [wiring]")
    if not isinstance(conns, list) or not all(isinstance(c, str) for c in conns):
        problems.append(f"{name} [wiring] connections: expected a list of \"block.signal -> block.signal\" strings")
        conns = []
    if problems:
        raise InputError(problems)
    try:
        simulation = Simulation(blocks, conns, dt_s=dt_s, t0_s=t0_s, divergence_bound=bound,
                                divergence_bounds=bounds)
    except InputError as exc:
        raise InputError([f"{name}: {p}" for p in exc.problems]) from None
    return System(simulation, float(t_final_s), seed, engine, (base / out) if out else None, path)
