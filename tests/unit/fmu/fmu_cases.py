"""Shared constants and helpers of the FMU tests (plants, versions, the voltage-step scenario)."""

from __future__ import annotations

PLANTS = ("twin-rotor", "helicopter-3dof")
VERSIONS = (2, 3)
CASES = [(p, v) for p in PLANTS for v in VERSIONS]

#: Open-loop voltage steps (V) on top of the default operating point, applied at t = 0.
VOLTAGE_STEPS = {"twin-rotor": {"v_theta": 0.3, "v_phi": 0.5}, "helicopter-3dof": {"V_f": 0.05, "V_t": -0.03}}
STOP_TIME_S = 10.0


def step_inputs(model) -> dict[str, float]:
    """All inputs of the voltage-step run (operating-point inputs plus the steps)."""
    op = model.default_operating_point()
    u = dict(zip(model.input_names, op.u0.tolist(), strict=True))
    for k, dv in VOLTAGE_STEPS[model.name].items():
        u[k] += dv
    return u
