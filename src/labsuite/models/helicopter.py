"""Quanser 3-DOF helicopter (paper "Estabilización práctica de un helicóptero de 3-GDL ...", §4.1, Table 1).

The only place the helicopter's equations are written. Model (21)/(26)::

    deps_dot = a (V_f + V_t) + b          a = K_f L_a / J_eps,  b = -T_g / J_eps
    dphi_dot = c (V_f - V_t)              c = K_f L_h / J_phi
    dpsi_dot = d sin(phi)                 d = -K_p L_a / J_psi   (eq. 26; eq. 21 has the opposite sign)

plus the disturbance accelerations ``eta`` of (29) on the three angular accelerations.
State ``x = [eps, phi, psi, deps, dphi, dpsi]`` (22), input ``u = [V_f, V_t, eta_eps, eta_phi, eta_psi]``.
The gravity offset ``b`` is cancelled by the trim input ``V_f = V_t = T_g / (2 K_f L_a)``.
The paper's matrices (28) are missing from the text: A, B, C are the Jacobians of this model at
the trim point; the two outputs are a variant (the printed gains have n + p = 8 columns, p = 2).
"""

from __future__ import annotations

from collections.abc import Mapping

import casadi as ca
import numpy as np

from labsuite.models.base import (
    Decision,
    OperatingPoint,
    OperatingRange,
    Parameter,
    PlantModel,
    Variable,
    check_overrides,
    make_symbols,
)
from labsuite.models.base import resolve_variant as _resolve_variant

NAME = "helicopter-3dof"
TITLE = "Quanser 3-DOF helicopter (6 states)"

_T1 = "paper Table 1"
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("J_eps", 0.9140, "kg.m2", "moment of inertia about the elevation axis", _T1, r"J_\epsilon"),
    Parameter("J_phi", 0.0364, "kg.m2", "moment of inertia about the pitch (direction) axis", _T1, r"J_\phi"),
    Parameter("J_psi", 0.9505, "kg.m2", "moment of inertia about the travel (rotation) axis", _T1, r"J_\psi"),
    Parameter("K_f", 0.1118, "N/V", "motor-propeller force constant", _T1, r"K_f"),
    Parameter("K_p", 1.7822, "N", "proportionality constant of the gravitational force", _T1, r"K_p"),
    Parameter("L_a", 0.6600, "m", "distance from the elevation/travel axis to the helicopter body", _T1, r"L_a"),
    Parameter("L_h", 0.1780, "m", "distance from the pitch axis to each motor", _T1, r"L_h"),
    Parameter("T_g", 0.5881, "N.m", "effective gravitational torque", _T1, r"T_g"),
)

STATES = (
    Variable("eps", "rad", "elevation angle", symbol=r"\epsilon"),
    Variable("phi", "rad", "pitch (direction) angle", symbol=r"\phi"),
    Variable("psi", "rad", "travel (rotation) angle", symbol=r"\psi"),
    Variable("deps", "rad/s", "elevation rate", symbol=r"\dot\epsilon"),
    Variable("dphi", "rad/s", "pitch rate", symbol=r"\dot\phi"),
    Variable("dpsi", "rad/s", "travel rate", symbol=r"\dot\psi"),
)
INPUTS = (
    Variable("V_f", "V", "front motor voltage", "control", r"V_f"),
    Variable("V_t", "V", "rear (tail) motor voltage", "control", r"V_t"),
    Variable("eta_eps", "rad/s2", "disturbance on the elevation acceleration (eta_1)", "disturbance", r"\eta_1"),
    Variable("eta_phi", "rad/s2", "disturbance on the pitch acceleration (eta_2)", "disturbance", r"\eta_2"),
    Variable("eta_psi", "rad/s2", "disturbance on the travel acceleration (eta_3)", "disturbance", r"\eta_3"),
)

#: Pittman 9234 peak voltage (paper §4.3.1).
INPUT_LIMITS = {"V_f": (-22.0, 22.0), "V_t": (-22.0, 22.0)}

#: Physical range of the operating point (an assumption: the paper gives none; it flies at eps0 = 0). The
#: arm's elevation is bounded by the table and the rig's stops; an elevation past about 30 deg either way is
#: a typo, not a design point. The travel psi is unbounded (slip ring).
OPERATING_RANGES = (
    OperatingRange("eps0_rad", -0.5, 0.5, "rad", "labsuite assumption: the Quanser arm's elevation travel, "
                   "about +-29 deg; the paper gives no range"),
)

#: Encoder resolutions (paper §4.3.2), in rad per count.
ENCODER_RESOLUTION_RAD = {"eps": 2 * np.pi / 4096, "phi": 2 * np.pi / 4096, "psi": 2 * np.pi / 8192}

OUTPUT_CHOICES = {"eps-psi": ("eps", "psi"), "eps-phi": ("eps", "phi")}

DECISIONS: tuple[Decision, ...] = (
    Decision(
        key="travel_sign",
        title="Sign of the travel acceleration d sin(phi)",
        equations="(21) against (26)",
        document_says="(21): J_psi psi_dd = + K_p L_a sin(phi); (26): d = - K_p L_a / J_psi.",
        physics_says="Only a sign convention of psi relative to phi; the printed gains K0 couple psi to "
                     "V_f - V_t with the sign that is stabilizing only for d < 0.",
        choices=("eq26", "eq21"),
        default="eq26",
        justification="With eq. (26) the paper's printed K0, K1 give a stable delay closed loop at h = 0.01 "
                      "(rightmost characteristic root checked in tests/unit/models); with eq. (21) they do not.",
    ),
    Decision(
        key="outputs",
        title="The two measured outputs y = C x of (27)",
        equations="(27)-(28) (matrices missing), (15), printed K0/K1",
        document_says="C is not printed; K0, K1 have n + p = 8 columns, so p = 2.",
        physics_says="The integral columns 7-8 of K0 act like the eps column (same sign on both motors) and "
                     "like the psi column (opposite signs): y = [eps, psi], the elevation and travel a pilot "
                     "commands.",
        choices=("eps-psi", "eps-phi"),
        default="eps-psi",
        justification="The closed loop with the printed gains is stable for y = [eps, psi] (checked by the "
                      "delay-system spectrum in tests); the integral of phi would fight the pitch needed to "
                      "hold a travel rate.",
    ),
    Decision(
        key="elevation_model",
        title="Elevation dynamics",
        equations="(21)/(26)",
        document_says="eps_dd = a (V_f + V_t) + b: gravity and thrust independent of the angles.",
        physics_says="On the Quanser rig (Apkarian 2006) thrust acts through cos(phi) and gravity through "
                     "cos(eps); the paper linearizes at 0 where both are 1.",
        choices=("paper", "quanser"),
        default="paper",
        justification="The paper's model is the specification; 'quanser' adds cos(phi) and cos(eps).",
    ),
    Decision(
        key="disturbance_vector",
        title="Dimension of the disturbance eta",
        equations="(29)",
        document_says="eta = [0 0 eta_1 eta_2 eta_3]^T (five entries for six states).",
        physics_says="The disturbance 'affects the angular velocities': it enters the three acceleration "
                     "equations, eta = [0 0 0 eta_1 eta_2 eta_3]^T.",
        choices=("accelerations",),
        default="accelerations",
        justification="The printed vector lost one zero in the conversion.",
    ),
)

PRESETS: dict[str, dict[str, str]] = {
    "paper": {d.key: d.default for d in DECISIONS},
    "physical": {d.key: d.default for d in DECISIONS} | {"elevation_model": "quanser"},
}


def resolve_variant(variant: str | Mapping[str, str] | None) -> dict[str, str]:
    """Full decision choice map for a preset name or a partial mapping (see :func:`models.base.resolve_variant`)."""
    return _resolve_variant(NAME, DECISIONS, PRESETS, "paper", variant)


def coefficients(P: Mapping, variant: Mapping[str, str]):
    """The coefficients a, b, c, d of (26)."""
    a = P["K_f"] * P["L_a"] / P["J_eps"]
    b = -P["T_g"] / P["J_eps"]
    c = P["K_f"] * P["L_h"] / P["J_phi"]
    d = (-1.0 if variant["travel_sign"] == "eq26" else 1.0) * P["K_p"] * P["L_a"] / P["J_psi"]
    return a, b, c, d


def _operating_point(model: PlantModel, p: np.ndarray, *, eps0_rad: float = 0.0, psi0_rad: float = 0.0
                     ) -> OperatingPoint:
    """Trim at elevation ``eps0_rad`` (phi = 0, rates 0): ``V_f = V_t = -b cos(eps0)^k / (2 a)``."""
    P = dict(zip(model.parameter_names, (float(v) for v in p), strict=True))
    a, b, _, _ = coefficients(P, model.variant)
    grav = np.cos(eps0_rad) if model.variant["elevation_model"] == "quanser" else 1.0
    v_each = -b * grav / (2 * a)
    x0 = np.array([eps0_rad, 0.0, psi0_rad, 0.0, 0.0, 0.0])
    u0 = np.array([v_each, v_each, 0.0, 0.0, 0.0])
    res = float(np.max(np.abs(model.eval_f(x0, u0, p))))
    return OperatingPoint(x0, u0, f"eps0 = {eps0_rad:g} rad, phi0 = 0 rad, psi0 = {psi0_rad:g} rad", res)


def build(*, variant: str | Mapping[str, str] | None = None,
          parameters: Mapping[str, float] | None = None) -> PlantModel:
    """Build the 3-DOF helicopter model.

    Parameters
    ----------
    variant : str or mapping, optional
        Preset ``"paper"`` (default) or ``"physical"``, or a mapping ``decision -> choice``.
    parameters : mapping, optional
        Parameter overrides (SI units), validated.

    Returns
    -------
    PlantModel
    """
    choice = resolve_variant(variant)
    check_overrides(PARAMETERS, parameters)
    x, u, p, P = make_symbols(STATES, INPUTS, PARAMETERS)
    a, b, c, d = coefficients(P, choice)
    eps, phi = x[0], x[1]
    thrust = u[0] + u[1]
    if choice["elevation_model"] == "quanser":
        deps_dot = a * ca.cos(phi) * thrust + b * ca.cos(eps)
    else:
        deps_dot = a * thrust + b
    xdot = ca.vertcat(x[3], x[4], x[5], deps_dot + u[2], c * (u[0] - u[1]) + u[3], d * ca.sin(phi) + u[4])
    out_names = OUTPUT_CHOICES[choice["outputs"]]
    idx = [[s.name for s in STATES].index(n) for n in out_names]
    y = ca.vertcat(*[x[i] for i in idx])
    outputs = tuple(Variable(s.name, s.unit, f"measured {s.description} (encoder)", symbol=s.symbol)
                    for s in STATES if s.name in out_names)
    outputs = tuple(sorted(outputs, key=lambda v: out_names.index(v.name)))
    return PlantModel(
        name=NAME, title=TITLE, states=STATES, inputs=INPUTS, outputs=outputs, parameters=PARAMETERS,
        x=x, u=u, p=p, xdot=xdot, y=y, variant=choice, decisions=DECISIONS,
        operating_point=_operating_point, parameter_values=parameters, description=__doc__ or "",
        input_limits=INPUT_LIMITS, default_operating_point_kwargs={"eps0_rad": 0.0},
        operating_ranges=OPERATING_RANGES,
    )


#: The paper's printed gains (§4.4), columns z = [eps, phi, psi, deps, dphi, dpsi, int y1, int y2].
#: K1's second row, fourth column is lost in the text conversion; 0.32e-3 (equal to the first row,
#: as every other column pair nearly is) is assumed.
PAPER_K0 = np.array([
    [-38.09, -9.88, 6.77, -19.13, -2.99, 8.95, -19.57, 1.92],
    [-38.72, 7.26, -4.51, -19.60, 1.05, -4.98, -19.97, -1.10],
])
PAPER_K1 = 1e-3 * np.array([
    [0.42, -0.07, 0.06, 0.32, -0.05, 0.12, 0.27, 0.02],
    [0.42, -0.06, 0.05, 0.32, -0.05, 0.10, 0.26, 0.02],
])

#: The paper's reported results (§4.4).
PAPER_RESULTS = {"sigma": 0.30, "h_s": 0.01, "mu": 0.49, "T_s": 31.11, "G_j": 0.003, "T_rec_s": 500.0,
                 "omega_min_rad_s": 0.3, "omega_max_rad_s": 12.0, "q1": 4.0, "q2": 0.0187,
                 "gamma_bound": 0.003}


#: Further typos of the paper that need no variant (equation, what is printed, what labsuite uses).
TEXT_NOTES: tuple[tuple[str, str, str], ...] = (
    ("(28)", "the matrices A, B, C are missing", "Jacobians of (26) at the trim point; C selects [eps, psi]"),
    ("Lemma 1, mu", "mu > k / (2 sigma sqrt(alpha_1))", "kappa (the same constant as in (3))"),
    ("Theorem 1", "'las matrices M(P,Q) y M(P)'", "M(P,Q) and N(P) as in (10)-(11)"),
    ("proof of Prop. 1", "-e^{-2 sigma h} Q in the transformed LMI", "-e^{-2 sigma h} Q1 (Q1 = P^-1 Q P^-1)"),
    ("(19)", "B K_pih z(t-h)", "Bhat K_pih z(t-h) (augmented input matrix)"),
    ("section 4.1, theta_j", "theta_j(t) = integral from 0 to T_rec of omega dt", "integral from 0 to t "
     "(a phase that grows with time)"),
    ("section 4.4, K1", "row 2 of column 4 lost in the conversion", "0.32e-3, equal to row 1 (assumption)"),
)
