"""Control design and analysis on the symbolic plant models (no FMU, no co-simulation).

Operating points and linearization, controllability/observability analysis, LQR, steady-state Kalman
filter and its exact discrete equivalent, the performance index J and LQR margins, and the delay LMIs of
the helicopter paper. Every result is a frozen dataclass.
"""

from __future__ import annotations

from labsuite.control.design.cost import (
    ChannelMargins,
    CostIndex,
    LoopMargins,
    cost_J,
    lqr_margins,
    theoretical_cost,
)
from labsuite.control.design.delay_lmi import (
    Certificate,
    DelaySpectrum,
    GainVerification,
    LMIMap,
    PracticalStability,
    Proposition1Result,
    Theorem1Result,
    augment,
    delay_spectrum,
    disturbance_gamma,
    lmi_map,
    minimize_mu,
    proposition1,
    simulate_delay_system,
    sweep_disturbance,
    theorem1,
    verify_gains,
    verify_map,
)
from labsuite.control.design.kalman import DiscreteObserver, KalmanDesign, discretize_observer, kalman
from labsuite.control.design.linear import (
    LinearModel,
    SymbolicLinearization,
    linearize,
    symbolic_linearization,
)
from labsuite.control.design.lqr import LQRDesign, lqr
from labsuite.control.design.structure import (
    ModeInfo,
    Note,
    RankTest,
    StructureReport,
    SweepResult,
    analyze_structure,
    state_scaling,
    sweep_structure,
)
from labsuite.control.design.trim import TrimResult, trim, trim_point

__all__ = [
    "LQRDesign",
    "lqr",
    "KalmanDesign",
    "kalman",
    "DiscreteObserver",
    "discretize_observer",
    "LinearModel",
    "linearize",
    "SymbolicLinearization",
    "symbolic_linearization",
    "TrimResult",
    "trim",
    "trim_point",
    "ModeInfo",
    "Note",
    "RankTest",
    "StructureReport",
    "SweepResult",
    "analyze_structure",
    "state_scaling",
    "sweep_structure",
    "CostIndex",
    "cost_J",
    "theoretical_cost",
    "ChannelMargins",
    "LoopMargins",
    "lqr_margins",
    "Certificate",
    "PracticalStability",
    "Theorem1Result",
    "Proposition1Result",
    "LMIMap",
    "DelaySpectrum",
    "GainVerification",
    "theorem1",
    "proposition1",
    "minimize_mu",
    "lmi_map",
    "verify_map",
    "augment",
    "delay_spectrum",
    "verify_gains",
    "sweep_disturbance",
    "disturbance_gamma",
    "simulate_delay_system",
]
