"""Control design and analysis on the symbolic plant models (no FMU, no co-simulation).

Operating points and linearization, controllability/observability analysis, LQR, steady-state Kalman
filter and its exact discrete equivalent, the performance index J and LQR margins, and the delay LMIs of
the helicopter paper. Every result is a frozen dataclass.

Modules: :mod:`~labsuite.control.design.trim` (``trim``, ``trim_point``), :mod:`~labsuite.control.design.linear`
(``linearize``, ``symbolic_linearization``), :mod:`~labsuite.control.design.structured` (``structured_linearization``:
the Twin Rotor's A, B through named intermediates), :mod:`~labsuite.control.design.decomposition`
(``kalman_decomposition``), :mod:`~labsuite.control.design.structure` (``analyze_structure``,
``sweep_structure``), :mod:`~labsuite.control.design.lqr`,
:mod:`~labsuite.control.design.integral` (``lqi``, ``augment_integral``, ``kalman_disturbance``: integral action
and offset-free estimation), :mod:`~labsuite.control.design.kalman` (``kalman``, ``discretize_observer``),
:mod:`~labsuite.control.design.cost` (``cost_J``, ``theoretical_cost``,
``lqr_margins``), :mod:`~labsuite.control.design.delay_lmi` (``theorem1``, ``proposition1``, ``minimize_mu``,
``lmi_map``, ``verify_map``, ``verify_gains``, ``delay_spectrum``, ``sweep_disturbance``, ``disturbance_gamma``).
CLI: ``labsuite analyze | lqr | kalman | lmi`` (:mod:`~labsuite.control.design.commands`).

Example
-------
>>> import numpy as np
>>> from labsuite.models import get_plant
>>> from labsuite.control.design import kalman, linearize, lqr
>>> lm = linearize(get_plant("twin-rotor"), {"dtheta0_rad_s": 0.5})
>>> K = lqr(lm.A, lm.B, np.diag([10, 1, 10, 1, 0, 0, 0, 0]), np.eye(2)).K
>>> L = kalman(lm.A, lm.C, lm.G, np.diag([1.3e-6, 1.7e-6]), np.diag([8.6e-4, 3.0e-4])).L
>>> K.shape, L.shape
((2, 8), (8, 2))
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
from labsuite.control.design.decomposition import KalmanDecomposition, kalman_decomposition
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
from labsuite.control.design.integral import (
    DisturbanceKalmanDesign,
    IntegralLQRDesign,
    augment_disturbance,
    augment_integral,
    integral_rank,
    kalman_disturbance,
    lqi,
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
from labsuite.control.design.structured import Intermediate, StructuredLinearization, structured_linearization
from labsuite.control.design.trim import TrimResult, trim, trim_point

__all__ = [
    "LQRDesign",
    "lqr",
    "IntegralLQRDesign",
    "lqi",
    "augment_integral",
    "integral_rank",
    "DisturbanceKalmanDesign",
    "augment_disturbance",
    "kalman_disturbance",
    "KalmanDesign",
    "kalman",
    "DiscreteObserver",
    "discretize_observer",
    "LinearModel",
    "linearize",
    "SymbolicLinearization",
    "symbolic_linearization",
    "Intermediate",
    "StructuredLinearization",
    "structured_linearization",
    "KalmanDecomposition",
    "kalman_decomposition",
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
