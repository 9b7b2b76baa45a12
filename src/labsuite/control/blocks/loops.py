"""Defaults of labsuite's standard closed loops: controller kinds, weights and noise, the step bound.

The loops themselves are described by a :class:`labsuite.control.recipe.LoopRecipe` and built by
:func:`labsuite.control.recipe.build_loop_simulation` (the one place where they are assembled).
"""

from __future__ import annotations

import numpy as np

from labsuite.errors import InputError

__all__ = ["CONTROLLERS", "default_weights", "encoder_resolutions", "GUIDE_W", "GUIDE_V", "DEFAULT_MAX_STEPS",
           "max_steps"]

#: Controller kinds of a loop recipe: ``lqi`` is the integral-action LQR/LQG, ``fmu`` a controller FMU,
#: ``block`` a user's Python block (Python API only).
CONTROLLERS = ("open-loop", "lqr", "lqg", "delayed-pi", "lqi", "fmu", "block")

#: Bound on the master steps of one run given by a user (``labsuite simulate``, a spec's t_final_s / dt_s):
#: every step is recorded in memory (about 100 bytes a step for these loops, so 2e6 steps ~ 200 MB), and a
#: typo like ``--t-final-s 1e7`` would otherwise try to allocate hundreds of GiB.
DEFAULT_MAX_STEPS = 2_000_000


def max_steps() -> int:
    """The step bound: ``$LABSUITE_MAX_STEPS`` when set (a positive integer), else :data:`DEFAULT_MAX_STEPS`.

    Raises
    ------
    InputError
        ``LABSUITE_MAX_STEPS`` is not a positive integer.
    """
    import os

    text = os.environ.get("LABSUITE_MAX_STEPS", "").strip()
    if not text:
        return DEFAULT_MAX_STEPS
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise InputError(f"LABSUITE_MAX_STEPS = {text!r}: expected a positive integer (master steps)")
    return value

#: The guide's noise intensities (§3.2 item 7): torque disturbances (N.m)^2 s and angle noise rad^2.
GUIDE_W = np.diag([1.3e-6, 1.7e-6])
GUIDE_V = np.diag([8.6e-4, 3.0e-4])


def default_weights(model) -> dict[str, np.ndarray]:
    """Default Q, R, W, V for a plant (documented choices, see docs/cosim.md).

    Twin Rotor: ``Q = diag(100, 1, 100, 1, 1e-4 x 4)`` on ``[phi, dphi, theta, dtheta, w, i]``,
    ``R = I``; the guide's W and V. Helicopter: ``Q = diag(100, 10, 100, 1, 1, 1)``, ``R = I``;
    ``W = (1e-4)^2 I`` on the three acceleration disturbances and ``V`` the encoder quantization
    variance ``q^2 / 12`` (labsuite assumptions: the paper gives no noise model).
    """
    if model.name == "twin-rotor":
        return {"Q": np.diag([100.0, 1.0, 100.0, 1.0, 1e-4, 1e-4, 1e-4, 1e-4]), "R": np.eye(2),
                "W": GUIDE_W.copy(), "V": GUIDE_V.copy()}
    n, nd, p = len(model.states), len(model.disturbance_indices), len(model.outputs)
    Q = np.eye(n)
    if model.name == "helicopter-3dof":
        from labsuite.models.helicopter import ENCODER_RESOLUTION_RAD

        Q = np.diag([100.0, 10.0, 100.0, 1.0, 1.0, 1.0])
        V = np.diag([ENCODER_RESOLUTION_RAD[o] ** 2 / 12 for o in model.output_names])
    else:
        V = 1e-6 * np.eye(p)
    return {"Q": Q, "R": np.eye(len(model.control_indices)), "W": 1e-8 * np.eye(nd), "V": V}


def encoder_resolutions(model) -> dict[str, float]:
    """Encoder resolution of each plant output in rad (helicopter: the paper's; twin rotor: 4096 counts/rev)."""
    if model.name == "helicopter-3dof":
        from labsuite.models.helicopter import ENCODER_RESOLUTION_RAD

        return dict(ENCODER_RESOLUTION_RAD)
    # The guide gives no encoder for the Twin Rotor; assume 4096 counts per revolution (labsuite assumption).
    return {o.name: 2 * np.pi / 4096 for o in model.outputs}

