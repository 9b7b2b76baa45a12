"""Twin Rotor MIMO system (lab guide IEE2683 "Experiencia 4", sections 2.4 and 6).

The only place the Twin Rotor's equations are written. Everything is derived with CasADi
from the geometry of the guide:

* mass vector (39) ``M = [m_tr m_ts m_t m_b m_m m_e m_er m_es]``,
* relative positions (40) ``P_r`` (x along the beam, main rotor at +L_e; y = -d offset;
  z up, counterweight below),
* rotations (41) ``P = R_theta R_phi P_r`` (``phi`` elevation/pitch, ``theta`` azimuth/yaw),
* principal inertias ``I'_xx, I'_yy, I'_zz`` of each element,
* gravity torque (44), the matrix form (45)/(46), DC motors (29)-(32), thrust (27)-(28).

:func:`lagrange_accelerations` is an independent Lagrange derivation (47)-(53) from the
kinetic energy of every point mass and rigid element and the potential energy, with the
external generalized forces from virtual work of the actual thrust force vectors; the tests
check that it agrees with the matrix form.

State ``x = [phi, dphi, theta, dtheta, w_phi, w_theta, i_phi, i_theta]``, input
``u = [v_theta, v_phi, tau_d_phi, tau_d_theta]`` (the guide's order of the two voltages, then the
disturbance torques on the two axes, where the guide's process noise enters, section 3.2 item 8),
output ``y = [phi, theta]``.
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
    QuasiSteadyReduction,
    Variable,
    check_overrides,
    make_symbols,
    quasi_steady_reduction,
)
from labsuite.models.base import resolve_variant as _resolve_variant

NAME = "twin-rotor"
TITLE = "Twin Rotor MIMO system (8 states)"

_G6 = "guide §6.1 (one value for both motors)"
_T6 = "guide §6.2"
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("J_m_phi", 1.272e-4, "kg.m2", "main (elevation) rotor motor shaft + rotor inertia", _G6, r"J_{m,\phi}"),
    Parameter("J_m_theta", 1.272e-4, "kg.m2", "tail (yaw) rotor motor shaft + rotor inertia", _G6, r"J_{m,\theta}"),
    Parameter("L_a_phi", 0.86e-3, "H", "main motor armature inductance (0.86 mH)", _G6, r"L_{a,\phi}"),
    Parameter("L_a_theta", 0.86e-3, "H", "tail motor armature inductance (0.86 mH)", _G6, r"L_{a,\theta}"),
    Parameter("R_a_phi", 8.0, "Ohm", "main motor armature resistance", _G6, r"R_{a,\phi}"),
    Parameter("R_a_theta", 8.0, "Ohm", "tail motor armature resistance", _G6, r"R_{a,\theta}"),
    Parameter("G_phi", 0.0202, "N.m/A", "main motor torque (and back-emf) constant", _G6, r"G_\phi"),
    Parameter("G_theta", 0.0202, "N.m/A", "tail motor torque (and back-emf) constant", _G6, r"G_\theta"),
    Parameter("B_phi", 4.5e-5, "N.m.s/rad", "main (elevation) rotor motor viscous friction; see decision "
              "'friction_assignment'", "guide §6.1 (subscript phi; the label says 'rotación')", r"B_\phi"),
    Parameter("B_theta", 2.3e-5, "N.m.s/rad", "tail (yaw) rotor motor viscous friction; see decision "
              "'friction_assignment'", "guide §6.1 (subscript theta; the label says 'elevación')", r"B_\theta"),
    Parameter("m_tr", 0.206, "kg", "tail rotor (including motor)", _T6, r"m_{tr}"),
    Parameter("m_ts", 0.165, "kg", "tail shield (frame)", _T6, r"m_{ts}"),
    Parameter("m_t", 0.0155, "kg", "tail rotor beam", _T6, r"m_t"),
    Parameter("m_b", 0.022, "kg", "counterweight beam", _T6, r"m_b"),
    Parameter("m_m", 0.068, "kg", "counterweight", _T6, r"m_m"),
    Parameter("m_e", 0.0145, "kg", "main (elevation) rotor beam", _T6, r"m_e"),
    Parameter("m_er", 0.228, "kg", "main rotor (including motor)", _T6, r"m_{er}"),
    Parameter("m_es", 0.255, "kg", "main shield (frame)", _T6, r"m_{es}"),
    Parameter("L_e", 0.24, "m", "main rotor beam length", _T6, r"L_e"),
    Parameter("L_t", 0.25, "m", "tail rotor beam length", _T6, r"L_t"),
    Parameter("L_b", 0.26, "m", "counterweight beam length", _T6, r"L_b"),
    Parameter("L_m", 0.26, "m", "distance counterweight - pivot", _T6, r"L_m"),
    Parameter("r_es", 0.155, "m", "main shield radius", _T6, r"r_{es}"),
    Parameter("r_ts", 0.1, "m", "tail shield radius", _T6, r"r_{ts}"),
    Parameter("d", 0.05, "m", "offset between the beam and the yaw axis", _T6, r"d"),
    Parameter("g", 9.81, "m/s2", "gravitational acceleration", _T6, r"g"),
    Parameter("zeta_phi", 2.0e-4, "N.m.s/rad", "elevation axis viscous friction (the appendix's unit "
              "N.m/rad lacks the s of a viscous coefficient)", _T6, r"\varsigma_\phi"),
    Parameter("zeta_theta", 1.0e-4, "N.m.s/rad", "yaw axis viscous friction (unit as zeta_phi)", _T6,
              r"\varsigma_\theta"),
    Parameter("K_phi", 6.08e-5, "N.s2/rad2", "main rotor thrust constant (27)", _T6, r"K_\phi"),
    Parameter("K_theta", 3.6e-5, "N.s2/rad2", "tail rotor thrust constant (28)", _T6, r"K_\theta"),
    Parameter("c_react", 1.0, "1", "fraction of the main motor torque G_phi*i_phi reacting on the yaw axis "
              "(only with variant reaction_torque='on'; sign = rotor spin sense)",
              "labsuite (guide §3.3 item 8, bonus)", r"c_r", positive=False),
)

STATES = (
    Variable("phi", "rad", "elevation (pitch) angle, positive lifts the main rotor", symbol=r"\phi"),
    Variable("dphi", "rad/s", "elevation rate", symbol=r"\dot\phi"),
    Variable("theta", "rad", "azimuth (yaw) angle", symbol=r"\theta"),
    Variable("dtheta", "rad/s", "azimuth rate", symbol=r"\dot\theta"),
    Variable("w_phi", "rad/s", "main rotor speed", symbol=r"\omega_\phi"),
    Variable("w_theta", "rad/s", "tail rotor speed", symbol=r"\omega_\theta"),
    Variable("i_phi", "A", "main motor armature current", symbol=r"i_\phi"),
    Variable("i_theta", "A", "tail motor armature current", symbol=r"i_\theta"),
)
INPUTS = (
    Variable("v_theta", "V", "tail motor armature voltage", "control", r"v_\theta"),
    Variable("v_phi", "V", "main motor armature voltage", "control", r"v_\phi"),
    Variable("tau_d_phi", "N.m", "disturbance torque on the elevation axis (process noise)", "disturbance",
             r"\tau_{d,\phi}"),
    Variable("tau_d_theta", "N.m", "disturbance torque on the yaw axis (process noise)", "disturbance",
             r"\tau_{d,\theta}"),
)
OUTPUTS = (
    Variable("phi", "rad", "measured elevation (encoder)", symbol=r"\phi"),
    Variable("theta", "rad", "measured azimuth (encoder)", symbol=r"\theta"),
)

#: Input limits of the power amplifier (an assumption: the guide gives none).
INPUT_LIMITS = {"v_theta": (-10.0, 10.0), "v_phi": (-10.0, 10.0)}

#: Physical range of the operating point (an assumption: the guide gives none). The beam's elevation is
#: bounded by the rig's mechanical stops, well inside |phi| < pi/2 where the main rotor's lever turns
#: vertical and an equilibrium becomes an inverted one (phi0 = 3 rad is a typo, not a design point); the
#: shipped experiments use |phi0| <= 0.8 rad. The yaw angle and rate are not bounded here (the input limits
#: bound the steady yaw rate, see ``trim``).
OPERATING_RANGES = (
    OperatingRange("phi0_rad", -1.0, 1.0, "rad", "labsuite assumption: the TRMS beam's mechanical elevation "
                   "stops, about +-57 deg; the guide gives no range"),
)

DECISIONS: tuple[Decision, ...] = (
    Decision(
        key="friction_assignment",
        title="Which motor viscous-friction constant belongs to which motor",
        equations="(29)-(30), appendix 6.1",
        document_says="B_theta = 2.3e-5 is labelled 'motor de elevación' and B_phi = 4.5e-5 'motor de "
                      "rotación', but the guide's own axes make phi the elevation and theta the yaw.",
        physics_says="The main (elevation) rotor is the larger propeller (K_phi = 6.08e-5 > K_theta = 3.6e-5), "
                     "so it has the larger aerodynamic drag: the larger constant belongs to the main motor, as "
                     "the subscripts say.",
        choices=("subscripts", "labels"),
        default="subscripts",
        justification="Subscripts agree with eq. (29)-(30) and with the rotor sizes; 'labels' swaps them.",
    ),
    Decision(
        key="offset_torque_sign",
        title="Sign of the offset term d F_phi sin(phi) in the yaw torque",
        equations="(43), (45) M_p, against (40)-(41)",
        document_says="Sum T_z = ... - d K_phi sign(w_phi) w_phi^2 sin(phi) ...",
        physics_says="Virtual work of the main thrust (along R_theta R_phi e_z, applied at (L_e, -d, 0)) gives "
                     "Q_theta = + d F_phi sin(phi) for the rotation sense of R_theta in (41).",
        choices=("geometry", "guide"),
        default="geometry",
        justification="The default follows the guide's own geometry (40)-(41); checked against the "
                      "independent Lagrange derivation with virtual-work forces (tests/unit/models).",
    ),
    Decision(
        key="tail_torque_cos",
        title="Whether the tail-rotor torque on the yaw axis carries cos(phi)",
        equations="(43), (45) M_p",
        document_says="L_t K_theta sign(w_theta) w_theta^2, independent of phi.",
        physics_says="The tail thrust is horizontal and applied at (-L_t, -d, 0) rotated by R_phi: its lever "
                     "arm about the vertical axis is L_t cos(phi).",
        choices=("geometry", "guide"),
        default="geometry",
        justification="Geometry; the difference is second order at phi = 0 (cos 0 = 1), so linearizations "
                      "at hover coincide.",
    ),
    Decision(
        key="local_inertia",
        title="Whether the elements' own (principal) inertias rotate with phi",
        equations="I'_xx, I'_yy, I'_zz after (41) (the text lists I'_yy twice: the third row is I'_zz), (49)",
        document_says="I_zz = sum(I'_zz,i + M_i (P_x^2 + P_y^2)): the local inertias are added unrotated.",
        physics_says="Each element rotates with the beam, so its inertia in the yaw frame is "
                     "R_phi I'_i R_phi^T: it adds sin^2/cos^2 terms to I_zz and a product term to I_zx.",
        choices=("rotating", "fixed"),
        default="rotating",
        justification="Rigid-body kinematics; 'fixed' reproduces the guide literally. Both variants are "
                      "energy-consistent (each is checked against its own Lagrangian).",
    ),
    Decision(
        key="coriolis_signs",
        title="Signs of the quadratic (centrifugal/Coriolis) terms",
        equations="(36)-(38) against (45) and (52)-(53)",
        document_says="(37) has -I_zx dtheta^2 and (38) +2 I_zx dphi dtheta + I_xy dphi^2 on the torque side, "
                      "which moved to the right-hand side contradicts T_c of (45).",
        physics_says="The Lagrange equations (52) give J qdd = T_c [dphi^2, dtheta^2, dphi dtheta] + ... with "
                     "T_c = [[0, -I_zx, 0], [I_xy, 0, 2 I_zx]] exactly as (45)/(53).",
        choices=("lagrange", "euler-printed"),
        default="lagrange",
        justification="(45) = (53) = our own Lagrange derivation to 1e-12; 'euler-printed' (the signs of "
                      "(37)-(38)) violates energy conservation, which the tests show.",
    ),
    Decision(
        key="gravity_lever",
        title="Counterweight lever in the gravity torque",
        equations="(44) against (40)",
        document_says="(44) uses (m_b/2 + m_m) g L_b sin(phi): the counterweight at L_b.",
        physics_says="(40) places the counterweight at -L_m: the lever is m_b L_b/2 + m_m L_m.",
        choices=("geometry", "guide"),
        default="geometry",
        justification="Numerically identical with the appendix (L_m = L_b = 0.26 m); differs only for "
                      "user parameter sets.",
    ),
    Decision(
        key="reaction_torque",
        title="Main-rotor reaction torque on the yaw axis (unmodelled force, bonus item 8)",
        equations="§3.3 item 8 (not in the guide's model)",
        document_says="Not modelled.",
        physics_says="The main motor's torque G_phi i_phi acts on the rotor and reacts on the beam about the "
                     "rotor axis R_phi e_z, whose vertical component is cos(phi): "
                     "tau_react = -c_react G_phi i_phi cos(phi) on the yaw axis.",
        choices=("off", "on"),
        default="off",
        justification="Off reproduces the guide's model; the virtual rig switches it on as the force the "
                      "model lacks.",
    ),
    Decision(
        key="motor_dynamics",
        title="Motor electrical dynamics: armature currents as states or quasi-static (singular perturbation)",
        equations="(31)-(32)",
        document_says="L_a di/dt = v - R_a i - G w: the two armature currents are states (8 states).",
        physics_says="The electrical time constant L_a/R_a = 0.11 ms (poles at -R_a/L_a = -9302 rad/s) is four "
                     "orders of magnitude below the mechanical ones (|lambda| <= 2 rad/s): with L_a di/dt -> 0 "
                     "the currents follow the algebraic root of the model's own current equations, "
                     "i = (v - G w)/R_a (Tikhonov; the boundary layer -R_a/L_a is stable), and the model has 6 "
                     "states.",
        choices=("full", "quasi-static"),
        default="full",
        justification="'full' is the guide's model. 'quasi-static' is derived symbolically from it "
                      "(models.base.quasi_steady_reduction: the current equations solved for i and substituted, "
                      "nothing retyped); it removes the stiffness, so its model-exchange FMU runs with fixed-step "
                      "explicit solvers and the delay LMI is well conditioned. Its error against the full model "
                      "is bounded in tests (docs/models.md).",
    ),
)

#: Published variants whose FMUs are committed in ``fmus/`` next to the default model's:
#: file-name suffix -> decision choices (``fmus/twin-rotor-reduced-fmi2.fmu``, ...).
FMU_VARIANTS: dict[str, dict[str, str]] = {"reduced": {"motor_dynamics": "quasi-static"}}

#: Title of the reduced variant.
TITLE_REDUCED = "Twin Rotor MIMO system (6 states, quasi-static motor currents)"

#: Named presets of the decisions.
PRESETS: dict[str, dict[str, str]] = {
    "physical": {d.key: d.default for d in DECISIONS},
    "guide": {"friction_assignment": "subscripts", "offset_torque_sign": "guide", "tail_torque_cos": "guide",
              "local_inertia": "fixed", "coriolis_signs": "lagrange", "gravity_lever": "guide",
              "reaction_torque": "off", "motor_dynamics": "full"},
}


def resolve_variant(variant: str | Mapping[str, str] | None) -> dict[str, str]:
    """Full decision choice map for a preset name or a partial mapping (see :func:`models.base.resolve_variant`)."""
    return _resolve_variant(NAME, DECISIONS, PRESETS, "physical", variant)


# ---------------------------------------------------------------------------------------
# Geometry (39)-(41)
# ---------------------------------------------------------------------------------------
def _rot_phi(phi):
    """R_phi of (41)."""
    c, s = ca.cos(phi), ca.sin(phi)
    return ca.vertcat(ca.horzcat(c, 0, -s), ca.horzcat(0, 1, 0), ca.horzcat(s, 0, c))


def _rot_theta(theta):
    """R_theta of (41)."""
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(ca.horzcat(c, s, 0), ca.horzcat(-s, c, 0), ca.horzcat(0, 0, 1))


def _geometry(P: dict, variant: Mapping[str, str]):
    """Masses (39), relative positions (40) and principal inertias of the eight elements."""
    masses = [P["m_tr"], P["m_ts"], P["m_t"], P["m_b"], P["m_m"], P["m_e"], P["m_er"], P["m_es"]]
    Lt, Le, Lb, d = P["L_t"], P["L_e"], P["L_b"], P["d"]
    Lm = P["L_m"] if variant["gravity_lever"] == "geometry" else P["L_b"]
    pr = [
        (-Lt, -d, 0), (-Lt, -d, 0), (-Lt / 2, -d, 0), (0, -d, -Lb / 2),
        (0, -d, -Lm), (Le / 2, -d, 0), (Le, -d, 0), (Le, -d, 0),
    ]
    mts, rts, mes, res = P["m_ts"], P["r_ts"], P["m_es"], P["r_es"]
    mb, mt, me = P["m_b"], P["m_t"], P["m_e"]
    Ixx = [0, mts * rts**2 / 2, 0, mb * Lb**2 / 12, 0, 0, 0, mes * res**2 / 2]
    Iyy = [0, mts * rts**2, mt * Lt**2 / 12, mb * Lb**2 / 12, 0, me * Le**2 / 12, 0, mes * res**2 / 2]
    Izz = [0, mts * rts**2 / 2, mt * Lt**2 / 12, 0, 0, me * Le**2 / 12, 0, mes * res**2]
    return masses, pr, (Ixx, Iyy, Izz)


def inertia_terms(phi, P: dict, variant: Mapping[str, str]) -> dict[str, ca.SX]:
    """Inertia-tensor entries about the pivot in the yaw frame as functions of ``phi``.

    Returns ``I_xx, I_yy, I_zz`` and the products ``I_xy, I_yz, I_zx`` with the sign convention of
    (34) (tensor = [[I_xx, -I_xy, -I_zx], [-I_xy, I_yy, -I_yz], [-I_zx, -I_yz, I_zz]]).
    """
    masses, pr, (lxx, lyy, lzz) = _geometry(P, variant)
    R = _rot_phi(phi)
    tensor = ca.SX.zeros(3, 3)
    for m, r, a, b, c in zip(masses, pr, lxx, lyy, lzz, strict=True):
        pos = ca.mtimes(R, ca.vertcat(*r))
        tensor += m * (ca.dot(pos, pos) * ca.SX.eye(3) - ca.mtimes(pos, pos.T))
        local = ca.diag(ca.vertcat(a, b, c))
        tensor += ca.mtimes([R, local, R.T]) if variant["local_inertia"] == "rotating" else local
    return {"I_xx": tensor[0, 0], "I_yy": tensor[1, 1], "I_zz": tensor[2, 2],
            "I_xy": -tensor[0, 1], "I_yz": -tensor[1, 2], "I_zx": -tensor[0, 2]}


def gravity_torque(phi, P: dict, variant: Mapping[str, str]):
    """Gravity torque T_g(phi) of (44): ``-[1 0 0] (R_phi P_r) M g`` (horizontal lever arms)."""
    masses, pr, _ = _geometry(P, variant)
    R = _rot_phi(phi)
    return -P["g"] * sum(m * ca.mtimes(R, ca.vertcat(*r))[0] for m, r in zip(masses, pr, strict=True))


def thrusts(w_phi, w_theta, P: dict):
    """Thrust forces (27)-(28), ``K sign(w) w^2`` written as ``K w |w|``."""
    return P["K_phi"] * w_phi * ca.fabs(w_phi), P["K_theta"] * w_theta * ca.fabs(w_theta)


def _external_torques(x, u, P: dict, variant: Mapping[str, str]):
    """Generalized external torques on (phi, theta) except gravity: thrust, friction, disturbances."""
    phi, dphi, dtheta = x[0], x[1], x[3]
    w_phi, w_theta, i_phi = x[4], x[5], x[6]
    F_phi, F_theta = thrusts(w_phi, w_theta, P)
    off = 1.0 if variant["offset_torque_sign"] == "geometry" else -1.0
    lever_t = P["L_t"] * (ca.cos(phi) if variant["tail_torque_cos"] == "geometry" else 1.0)
    tau_phi = P["L_e"] * F_phi - P["zeta_phi"] * dphi + u[2]
    tau_theta = off * P["d"] * F_phi * ca.sin(phi) + lever_t * F_theta - P["zeta_theta"] * dtheta + u[3]
    if variant["reaction_torque"] == "on":
        tau_theta += -P["c_react"] * P["G_phi"] * i_phi * ca.cos(phi)
    return tau_phi, tau_theta


def _motor_rhs(x, u, P: dict, variant: Mapping[str, str]):
    """DC motors (29)-(32); returns d/dt [w_phi, w_theta, i_phi, i_theta]."""
    w_phi, w_theta, i_phi, i_theta = x[4], x[5], x[6], x[7]
    v_theta, v_phi = u[0], u[1]
    B_main, B_tail = ((P["B_phi"], P["B_theta"]) if variant["friction_assignment"] == "subscripts"
                      else (P["B_theta"], P["B_phi"]))
    return ca.vertcat(
        (P["G_phi"] * i_phi - B_main * w_phi) / P["J_m_phi"],
        (P["G_theta"] * i_theta - B_tail * w_theta) / P["J_m_theta"],
        (v_phi - P["R_a_phi"] * i_phi - P["G_phi"] * w_phi) / P["L_a_phi"],
        (v_theta - P["R_a_theta"] * i_theta - P["G_theta"] * w_theta) / P["L_a_theta"],
    )


def matrix_form_accelerations(x, u, P: dict, variant: Mapping[str, str]):
    """Angular accelerations from the matrix form (45)/(46).

    ``J(phi) [phi_dd, theta_dd] = T_c(phi) [dphi^2, dtheta^2, dphi dtheta] + M_g(phi) - zeta [dphi, dtheta]
    + M_p(phi, w_phi, w_theta)``, solved with the explicit 2x2 inverse.
    """
    phi, dphi, dtheta = x[0], x[1], x[3]
    I = inertia_terms(phi, P, variant)
    J11, J12, J22 = I["I_yy"], -I["I_yz"], I["I_zz"]
    sgn = 1.0 if variant["coriolis_signs"] == "lagrange" else -1.0
    quad1 = sgn * (-I["I_zx"] * dtheta**2)
    quad2 = sgn * (I["I_xy"] * dphi**2 + 2 * I["I_zx"] * dphi * dtheta)
    tau_phi, tau_theta = _external_torques(x, u, P, variant)
    r1 = quad1 + gravity_torque(phi, P, variant) + tau_phi
    r2 = quad2 + tau_theta
    det = J11 * J22 - J12 * J12
    return (J22 * r1 - J12 * r2) / det, (-J12 * r1 + J11 * r2) / det


def lagrange_accelerations(x, u, P: dict, variant: Mapping[str, str]):
    """Independent Lagrange derivation (47)-(53) of the angular accelerations.

    Kinetic energy: ``1/2 sum(M_i |v_i|^2)`` of the element centres, with ``v_i`` the time derivative
    of ``R_theta R_phi P_r,i``, plus each element's rotational energy ``1/2 w_b' I'_i w_b`` with the
    body angular velocity ``w_b = vee(R' dR/dt)`` (or, for ``local_inertia = "fixed"``, the guide's (49)
    ``1/2 (I'_yy dphi^2 + I'_zz dtheta^2)``). Potential energy (48): ``g sum(M_i z_i)``. External
    generalized forces from the virtual work of the thrust vectors (main rotor along
    ``R_theta R_phi e_z`` at element 7, tail rotor along ``R_theta R_phi e_y`` at element 1), viscous
    friction and the disturbance torques. Only valid for the ``coriolis_signs = "lagrange"`` variant.
    """
    q = ca.SX.sym("q", 2)
    qd = ca.SX.sym("qd", 2)
    masses, pr, (lxx, lyy, lzz) = _geometry(P, variant)
    R = ca.mtimes(_rot_theta(q[1]), _rot_phi(q[0]))
    T = 0
    V = 0
    for m, r, a, b, c in zip(masses, pr, lxx, lyy, lzz, strict=True):
        pos = ca.mtimes(R, ca.vertcat(*r))
        vel = ca.mtimes(ca.jacobian(pos, q), qd)
        T += 0.5 * m * ca.dot(vel, vel)
        V += P["g"] * m * pos[2]
        if variant["local_inertia"] == "rotating":
            Rdot = sum(ca.jacobian(ca.vec(R), q[k]).reshape((3, 3)) * qd[k] for k in range(2))
            W = ca.mtimes(R.T, Rdot)
            wb = ca.vertcat(W[2, 1], W[0, 2], W[1, 0])
            T += 0.5 * ca.mtimes([wb.T, ca.diag(ca.vertcat(a, b, c)), wb])
        else:
            T += 0.5 * (b * qd[0] ** 2 + c * qd[1] ** 2)
    L = T - V
    # Virtual work of the thrust force vectors.
    F_phi, F_theta = thrusts(x[4], x[5], P)
    main_pos = ca.mtimes(R, ca.vertcat(*pr[6]))
    tail_pos = ca.mtimes(R, ca.vertcat(*pr[0]))
    f_main = F_phi * ca.mtimes(R, ca.DM([0, 0, 1]))
    e_y = ca.DM([0, 1, 0])
    f_tail = F_theta * ca.mtimes(R, e_y)
    Q = ca.mtimes(ca.jacobian(main_pos, q).T, f_main) + ca.mtimes(ca.jacobian(tail_pos, q).T, f_tail)
    Q += ca.vertcat(-P["zeta_phi"] * qd[0] + u[2], -P["zeta_theta"] * qd[1] + u[3])
    if variant["reaction_torque"] == "on":
        Q[1] += -P["c_react"] * P["G_phi"] * x[6] * ca.cos(q[0])
    dL_dqd = ca.gradient(L, qd)
    M = ca.jacobian(dL_dqd, qd)
    rhs = Q - ca.mtimes(ca.jacobian(dL_dqd, q), qd) + ca.gradient(L, q)
    qdd = ca.solve(M, rhs)
    sub = ca.substitute(qdd, ca.vertcat(q, qd), ca.vertcat(x[0], x[2], x[1], x[3]))
    return sub[0], sub[1]


def mechanical_energy(x, P: dict, variant: Mapping[str, str]):
    """Kinetic + potential energy of the frame, ``1/2 qd' J(phi) qd + g sum(M_i z_i)`` in J."""
    phi, dphi, dtheta = x[0], x[1], x[3]
    I = inertia_terms(phi, P, variant)
    T = 0.5 * (I["I_yy"] * dphi**2 - 2 * I["I_yz"] * dphi * dtheta + I["I_zz"] * dtheta**2)
    masses, pr, _ = _geometry(P, variant)
    R = _rot_phi(phi)
    V = P["g"] * sum(m * ca.mtimes(R, ca.vertcat(*r))[2] for m, r in zip(masses, pr, strict=True))
    return T + V


def _operating_point(model: PlantModel, p: np.ndarray, *, phi0_rad: float = 0.0, theta0_rad: float = 0.0,
                     dtheta0_rad_s: float = 0.0, w_theta_sign: float = 1.0) -> OperatingPoint:
    """Closed-form (relative) equilibrium at elevation ``phi0_rad`` and steady yaw rate ``dtheta0_rad_s``.

    Torque balance on the elevation axis fixes the main rotor speed, on the yaw axis the tail
    rotor speed; the motors' steady state (29)-(32) then gives currents and voltages. With a
    non-zero yaw rate the point is a relative equilibrium (theta is cyclic): the residual excludes
    d(theta)/dt = dtheta0.
    """
    from labsuite.errors import InputError

    P = dict(zip(model.parameter_names, (float(v) for v in p), strict=True))
    v = model.variant
    f_num = {k: ca.Function(k, [model.x[0]], [e]) for k, e in
             (("tg", gravity_torque(model.x[0], P, v)),
              ("izx", inertia_terms(model.x[0], P, v)["I_zx"]))}
    phi0 = float(phi0_rad)
    sgn = 1.0 if v["coriolis_signs"] == "lagrange" else -1.0
    need_phi = -(float(f_num["tg"](phi0)) + sgn * (-float(f_num["izx"](phi0)) * dtheta0_rad_s**2))
    F_phi = need_phi / P["L_e"]
    w_phi = float(np.sign(F_phi) * np.sqrt(abs(F_phi) / P["K_phi"]))
    i_phi = 0.0
    B_main, B_tail = ((P["B_phi"], P["B_theta"]) if v["friction_assignment"] == "subscripts"
                      else (P["B_theta"], P["B_phi"]))
    i_phi = B_main * w_phi / P["G_phi"]
    off = 1.0 if v["offset_torque_sign"] == "geometry" else -1.0
    lever_t = P["L_t"] * (np.cos(phi0) if v["tail_torque_cos"] == "geometry" else 1.0)
    react = -P["c_react"] * P["G_phi"] * i_phi * np.cos(phi0) if v["reaction_torque"] == "on" else 0.0
    need_theta = P["zeta_theta"] * dtheta0_rad_s - off * P["d"] * F_phi * np.sin(phi0) - react
    if abs(lever_t) < 1e-12:
        raise InputError(f"twin-rotor: no equilibrium at phi0 = {phi0} rad: the tail rotor has no lever arm")
    F_theta = need_theta / lever_t
    w_theta = float(np.sign(F_theta) * np.sqrt(abs(F_theta) / P["K_theta"]))
    i_theta = B_tail * w_theta / P["G_theta"]
    v_phi = P["R_a_phi"] * i_phi + P["G_phi"] * w_phi
    v_theta = P["R_a_theta"] * i_theta + P["G_theta"] * w_theta
    x_full = dict(zip((v.name for v in STATES),
                      (phi0, 0.0, theta0_rad, dtheta0_rad_s, w_phi, w_theta, i_phi, i_theta), strict=True))
    x0 = np.array([x_full[name] for name in model.state_names])  # the reduced model has no current states
    u0 = np.array([v_theta, v_phi, 0.0, 0.0])
    res = model.eval_f(x0, u0, p)
    res[model.state_names.index("theta")] -= dtheta0_rad_s
    label = f"phi0 = {phi0:g} rad, theta0 = {theta0_rad:g} rad"
    if dtheta0_rad_s:
        label += f", steady yaw rate {dtheta0_rad_s:g} rad/s (relative equilibrium)"
    del w_theta_sign
    return OperatingPoint(x0, u0, label, float(np.max(np.abs(res))))


#: The fast states of the singular-perturbation reduction (decision ``motor_dynamics``).
CURRENT_STATES = ("i_phi", "i_theta")


def reduce_motor_currents(x, xdot) -> QuasiSteadyReduction:
    """The quasi-static-current reduction of the full model's ``(x, xdot)`` (``L_a di/dt -> 0``).

    The current equations (31)-(32) of ``xdot`` are solved for ``i_phi, i_theta`` symbolically
    (:func:`labsuite.models.base.quasi_steady_reduction`) and substituted into the other six.
    """
    names = [v.name for v in STATES]
    return quasi_steady_reduction(x, xdot, [names.index(c) for c in CURRENT_STATES])


def build(*, variant: str | Mapping[str, str] | None = None,
          parameters: Mapping[str, float] | None = None) -> PlantModel:
    """Build the Twin Rotor model.

    Parameters
    ----------
    variant : str or mapping, optional
        A preset (``"physical"``, the default, or ``"guide"``) or a mapping ``decision -> choice``
        (optionally with ``"preset"``), see :data:`DECISIONS`.
    parameters : mapping, optional
        Parameter overrides (SI units), validated.

    Returns
    -------
    PlantModel
    """
    choice = resolve_variant(variant)
    check_overrides(PARAMETERS, parameters)
    x, u, p, P = make_symbols(STATES, INPUTS, PARAMETERS)
    phidd, thetadd = matrix_form_accelerations(x, u, P, choice)
    xdot = ca.vertcat(x[1], phidd, x[3], thetadd, _motor_rhs(x, u, P, choice))
    y = ca.vertcat(x[0], x[2])
    energy = mechanical_energy(x, P, choice)
    states, title = STATES, TITLE
    if choice["motor_dynamics"] == "quasi-static":
        red = reduce_motor_currents(x, xdot)
        x, xdot = red.x_slow, red.xdot_slow
        y, energy = red.substitute(y), red.substitute(energy)
        states = tuple(STATES[i] for i in red.slow_indices)
        title = TITLE_REDUCED
    return PlantModel(
        name=NAME, title=title, states=states, inputs=INPUTS, outputs=OUTPUTS, parameters=PARAMETERS,
        x=x, u=u, p=p, xdot=xdot, y=y, variant=choice, decisions=DECISIONS,
        operating_point=_operating_point, energy=energy,
        parameter_values=parameters, description=__doc__ or "", input_limits=INPUT_LIMITS,
        default_operating_point_kwargs={"phi0_rad": 0.0}, operating_ranges=OPERATING_RANGES,
    )


def lagrange_function(model: PlantModel) -> ca.Function:
    """CasADi Function ``(x, u, p) -> [phi_dd, theta_dd]`` of the independent Lagrange derivation."""
    P = {q.name: model.p[i] for i, q in enumerate(model.parameters)}
    a1, a2 = lagrange_accelerations(model.x, model.u, P, model.variant)
    return ca.Function("lagrange", [model.x, model.u, model.p], [ca.vertcat(a1, a2)])


#: Further typos of the guide that need no variant (equation, what is printed, what labsuite uses).
TEXT_NOTES: tuple[tuple[str, str, str], ...] = (
    ("(49)", "E_c = 1/2 sum(M_i v_i^2 + I'_yy,i dphi + I'_zz,i dtheta): rates not squared",
     "1/2 sum(M_i v_i^2) + 1/2 w_b' I'_i w_b (rates squared), see lagrange_accelerations"),
    ("principal inertias after (41)", "the list defines I'_yy twice", "the third row is I'_zz"),
    ("appendix 6.2", "viscous friction of the axes in N.m/rad", "N.m.s/rad (a viscous coefficient)"),
    ("appendix 6.1", "L_a = 0.86 mH", "0.86e-3 H (SI in the model and the FMU)"),
    ("(4), section 2", "V in R^{n x n}", "V in R^{p x p} (one entry per measured output)"),
    ("(11)", "A dx + B du - A dxhat - du - ...", "the B before the second du is missing; the result (A - LC) e holds"),
    ("(14)-(15)", "(R + H Q H')^-1 and H Q G' in the filter Riccati equation", "(V + H W H')^-1 and H W G' "
     "as in (13): the filter's weights are the noise covariances V, W"),
    ("(21)", "K(t) = -R^-1 B' P(t) with u = -K x", "K = R^-1 B' P (the sign is in u = -K x)"),
)
