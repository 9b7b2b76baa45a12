"""labsuite.cosim: fixed-step co-simulation of FMUs with Python blocks.

* :class:`Block` / :class:`ContinuousBlock`: the block protocols (named, unit-carrying signals).
* :class:`FMUBlock`: any FMI 2.0 / 3.0 FMU, co-simulation or model exchange through the master's
  stiff integrator.
* :class:`Simulation`: wiring by name (``"plant.phi -> kalman.y_phi"``), checked before the run, and
  the fixed-step sample-and-hold master (``t = t0 + k*dt``).
* :class:`SimResult`: time + named signals with units, metadata, CSV/NPZ export.

This layer knows nothing about control (see :mod:`labsuite.control.blocks`).
"""

from __future__ import annotations

from labsuite.cosim.block import Block, ContinuousBlock, Signal, signals, units_compatible
from labsuite.cosim.fmu_block import FMUBlock, fmu_sha256
from labsuite.cosim.master import (
    DEFAULT_DIVERGENCE_BOUND,
    DIVERGENCE_CHECK_STEPS,
    Connection,
    Simulation,
    parse_connection,
)
from labsuite.cosim.result import SimResult, load_npz

__all__ = [
    "Block",
    "ContinuousBlock",
    "Signal",
    "signals",
    "units_compatible",
    "FMUBlock",
    "fmu_sha256",
    "Simulation",
    "Connection",
    "parse_connection",
    "DEFAULT_DIVERGENCE_BOUND",
    "DIVERGENCE_CHECK_STEPS",
    "SimResult",
    "load_npz",
]
