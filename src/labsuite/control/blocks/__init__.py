"""Runtime control blocks on the :class:`labsuite.cosim.Block` protocol.

State feedback (LQR) with saturation, state feedback with integral action and anti-windup (LQI), the Kalman
filter (continuous design, exact discretization),
the paper's delayed PI law (15), references, seeded process/measurement noise, encoder
quantization, saturation, the paper's frequency-sweep disturbance, sums, and the standard closed
loops behind ``labsuite simulate`` (:func:`build_loop`).
"""

from __future__ import annotations

from labsuite.control.blocks.feedback import DelayedPI, StateFeedback
from labsuite.control.blocks.integral import IntegralStateFeedback
from labsuite.control.blocks.kalman import KalmanFilter
from labsuite.control.blocks.loops import CONTROLLERS, GUIDE_V, GUIDE_W, Loop, build_loop, default_weights
from labsuite.control.blocks.sources import (
    PAPER_SWEEP,
    FrequencySweep,
    MeasurementNoise,
    Quantizer,
    Reference,
    Saturation,
    Sum,
    WhiteNoise,
    sweep_frequency,
    sweep_phase,
)

__all__ = [
    "StateFeedback",
    "DelayedPI",
    "IntegralStateFeedback",
    "KalmanFilter",
    "Reference",
    "WhiteNoise",
    "MeasurementNoise",
    "Quantizer",
    "Saturation",
    "FrequencySweep",
    "Sum",
    "sweep_frequency",
    "sweep_phase",
    "PAPER_SWEEP",
    "CONTROLLERS",
    "GUIDE_W",
    "GUIDE_V",
    "Loop",
    "build_loop",
    "default_weights",
]
