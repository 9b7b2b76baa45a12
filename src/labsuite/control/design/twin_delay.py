"""The paper's delayed PI law (Theorem 1 / Proposition 1) designed for the guide's Twin Rotor.

The delay LMI (14) is solved on the **reduced** Twin Rotor (decision ``motor_dynamics = "quasi-static"``:
6 states, the armature currents quasi-static), linearized at the guide's design point ``phi0 = 0.2 rad``
(at hover, ``phi0 = 0``, the tail thrust ``K w|w|`` has zero slope and the LMI is infeasible: measured
in the (sigma, h) map of the experiment ``twin-delay-pi``). On the full 8-state model the LMI is not
reliable: the electrical poles at ``-R_a/L_a = -9302 rad/s`` make it ill-conditioned.

The gains act on ``z = [x_r - x0_r, int (y - y0)]`` of the reduced model; :func:`embed_gains` maps them by
state name onto any Twin Rotor variant (zero columns for the currents of the full model), so the same law
runs on the full plant FMU. Defaults (:data:`SIGMA`, :data:`H_S`, :data:`PHI0_RAD`) are the ones the
experiment's map justifies (docs/experiments.md, ``twin-delay-pi``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from labsuite.control.design.delay_lmi import Proposition1Result, minimize_mu, proposition1
from labsuite.control.design.linear import LinearModel, linearize
from labsuite.errors import InputError

__all__ = ["SIGMA", "H_S", "PHI0_RAD", "REDUCED_VARIANT", "TwinDelayedPI", "design_twin_delayed_pi",
           "embed_gains", "reduced_twin_rotor"]

#: Decay rate of the default design (1/s): the largest of the map's sigmas whose minimal mu is within a
#: factor 2 of the smallest (experiment ``twin-delay-pi``); 5 s time constant.
SIGMA = 0.2
#: Delay of the default design (s): the paper's h, one 10 ms controller sample.
H_S = 0.01
#: Elevation of the design point (rad), the guide's LQR/LQG design point.
PHI0_RAD = 0.2
#: The decision choice of the reduced model the LMI is solved on.
REDUCED_VARIANT = {"motor_dynamics": "quasi-static"}


@dataclass(frozen=True)
class TwinDelayedPI:
    """A delayed PI design for the Twin Rotor.

    Parameters
    ----------
    design : Proposition1Result
        The LMI result on the reduced model (``K0``, ``K1`` on ``[x_r, int y]``, certificate, practical
        stability quantities).
    linear : LinearModel
        The reduced model's linearization at the design point.
    method : str
        ``"min_mu"`` (the mu-minimizing LMI) or ``"feasibility"`` (plain Proposition 1).
    """

    design: Proposition1Result
    linear: LinearModel
    method: str

    @property
    def z_names(self) -> tuple[str, ...]:
        """Names of ``z``: the reduced states, then ``int_<output>``."""
        return (*self.linear.state_names, *[f"int_{o}" for o in self.linear.output_names])

    def gains_for(self, state_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """``(K0, K1)`` for a plant with these states (see :func:`embed_gains`)."""
        names = self.linear.state_names
        ni = self.design.K0.shape[1] - len(names)
        return (embed_gains(self.design.K0, names, state_names, n_integrals=ni),
                embed_gains(self.design.K1, names, state_names, n_integrals=ni))


def embed_gains(K, from_states: Sequence[str], to_states: Sequence[str], *, n_integrals: int) -> np.ndarray:
    """Gain columns mapped by state name; states absent from ``from_states`` get zero columns.

    Parameters
    ----------
    K : array_like, shape (m, len(from_states) + n_integrals)
        Gains on ``[x_from, int y]``.
    from_states, to_states : sequence of str
        State names of the design model and of the plant the law runs on.
    n_integrals : int
        Number of integral columns (kept last).

    Returns
    -------
    ndarray, shape (m, len(to_states) + n_integrals)

    Raises
    ------
    InputError
        A design state the plant lacks, or a shape mismatch.
    """
    K = np.asarray(K, float)
    nf = len(from_states)
    problems = []
    if K.ndim != 2 or K.shape[1] != nf + n_integrals:
        problems.append(f"K: shape {K.shape}, expected (m, {nf + n_integrals})")
    missing = [s for s in from_states if s not in to_states]
    if missing:
        problems.append(f"the plant lacks the design states {missing}")
    if problems:
        raise InputError(problems)
    out = np.zeros((K.shape[0], len(to_states) + n_integrals))
    for j, s in enumerate(from_states):
        out[:, list(to_states).index(s)] = K[:, j]
    out[:, len(to_states):] = K[:, nf:]
    return out


def reduced_twin_rotor(variant: Mapping[str, str] | str | None = None, parameters: Mapping[str, float] | None = None):
    """The reduced Twin Rotor with the other decisions of ``variant`` (a mapping or preset) kept."""
    from labsuite.models import get_plant

    if isinstance(variant, str):
        variant = {"preset": variant}
    choices = {k: v for k, v in dict(variant or {}).items() if k != "motor_dynamics"} | REDUCED_VARIANT
    return get_plant("twin-rotor", variant=choices, parameters=parameters)


def design_twin_delayed_pi(*, sigma: float = SIGMA, h_s: float = H_S, phi0_rad: float = PHI0_RAD,
                           method: str = "min_mu", variant: Mapping[str, str] | str | None = None,
                           parameters: Mapping[str, float] | None = None) -> TwinDelayedPI:
    """Proposition 1 (or the mu-minimizing LMI) on the reduced Twin Rotor at elevation ``phi0_rad``.

    Parameters
    ----------
    sigma : float
        Decay rate in 1/s.
    h_s : float
        Delay in s.
    phi0_rad : float
        Elevation of the design point (rad); the tail rotor must be loaded (``phi0 != 0``).
    method : {"min_mu", "feasibility"}
        Which LMI.
    variant : mapping or str, optional
        Other decisions of the plant (``motor_dynamics`` is forced to ``"quasi-static"``).
    parameters : mapping, optional
        Parameter overrides (SI).

    Returns
    -------
    TwinDelayedPI

    Raises
    ------
    InputError
        Unknown method.
    DesignError
        The LMI is infeasible or its certificate fails (status named).
    """
    if method not in ("min_mu", "feasibility"):
        raise InputError(f"method = {method!r}: expected 'min_mu' or 'feasibility'")
    model = reduced_twin_rotor(variant, parameters)
    lm = linearize(model, {"phi0_rad": float(phi0_rad)})
    solve = minimize_mu if method == "min_mu" else proposition1
    return TwinDelayedPI(design=solve(lm.A, lm.B, lm.C, float(h_s), float(sigma)), linear=lm, method=method)
