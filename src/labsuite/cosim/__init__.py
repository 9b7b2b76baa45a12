"""labsuite.cosim: fixed-step co-simulation of FMUs with Python blocks.

* :class:`Block` / :class:`ContinuousBlock`: the block protocols (named, unit-carrying signals).
* :class:`FMUBlock`: any FMI 2.0 / 3.0 FMU, co-simulation or model exchange through the master's
  stiff integrator (time, state and step events), variables of every type by type.
* :func:`load_system`: a TOML system description (FMUs + blocks + wires) -> :class:`System`.
* :class:`Simulation`: wiring by name (``"plant.phi -> kalman.y_phi"``), checked before the run, and
  the fixed-step sample-and-hold master (``t = t0 + k*dt``).
* :class:`SimResult`: time + named signals with units, metadata, CSV/NPZ export.

This layer knows nothing about control (see :mod:`labsuite.control.blocks`).
"""

from __future__ import annotations

from labsuite.cosim.block import Block, ContinuousBlock, Signal, kinds_compatible, signals, units_compatible
from labsuite.cosim.fmu_block import EVENT_TIME_TOL_S, FMUBlock, FMUTermination, fmu_sha256
from labsuite.cosim.master import (
    DEFAULT_DIVERGENCE_BOUND,
    DIVERGENCE_CHECK_STEPS,
    Connection,
    Simulation,
    parse_connection,
)
from labsuite.cosim.result import SimResult, load_npz
from labsuite.cosim.system import System, load_system

__all__ = [
    "Block",
    "ContinuousBlock",
    "Signal",
    "signals",
    "units_compatible",
    "kinds_compatible",
    "FMUBlock",
    "FMUTermination",
    "EVENT_TIME_TOL_S",
    "fmu_sha256",
    "Simulation",
    "Connection",
    "parse_connection",
    "DEFAULT_DIVERGENCE_BOUND",
    "DIVERGENCE_CHECK_STEPS",
    "SimResult",
    "load_npz",
    "System",
    "load_system",
]
