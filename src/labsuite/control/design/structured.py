"""Structured symbolic linearization of the Twin Rotor (guide §3.2 item 4).

"Realice la linealización de las expresiones simbólicas ... no reemplace las constantes por sus valores":
the plain symbolic Jacobian of the two angular accelerations is thousands of characters long, because
the inertia tensor ``J(phi)``, the gravity torque and their derivatives are expanded in every entry. Here
the entries of ``A`` and ``B`` are written through named intermediate quantities of the model instead,
each given separately as its own expression in the parameters:

* ``I_yy, I_yz, I_zz, I_xy, I_zx`` (inertia-tensor entries about the pivot, functions of ``phi``) and
  their derivatives ``dI_yy/dphi`` ... ,
* ``T_g`` (gravity torque) and ``dT_g/dphi``,
* ``det_J = I_yy I_zz - I_yz^2`` and ``ddet_J/dphi``,
* the thrusts ``F_phi = K_phi w_phi |w_phi|``, ``F_theta`` and their slopes ``dF/dw = 2 K |w|``.

With ``r_1 = -s I_zx dtheta^2 + T_g + tau_phi`` and ``r_2 = s (I_xy dphi^2 + 2 I_zx dphi dtheta) + tau_theta``
(``s`` the Coriolis sign of the variant), the accelerations are ``phi_dd = (I_zz r_1 + I_yz r_2) / det_J``,
``theta_dd = (I_yz r_1 + I_yy r_2) / det_J`` (the matrix form (45), ``J = [[I_yy, -I_yz], [-I_yz, I_zz]]``).
Their Jacobian follows by the chain rule, ``d/dphi = partial/partial phi + sum_q (partial/partial q) dq/dphi``
over the intermediates ``q``, and ``d/dw = (partial/partial F) dF/dw``. In the ``phi`` column ``r_1`` and ``r_2``
are named intermediates too, with their total derivatives ``dr_1/dphi``, ``dr_2/dphi``: the entry is then
``(det_J (I_zz dr_1/dphi + r_1 dI_zz/dphi + ...) - ddet_J/dphi (I_zz r_1 + I_yz r_2)) / det_J^2`` instead of
``r_1`` and ``r_2`` written out twice each. Every entry and intermediate is printed collected when that is
shorter (:func:`_entry_latex`).

The rows of the kinematics and of the motors are the model's own symbolic Jacobian (already short). The
structured form is checked against the numeric CasADi Jacobian of the model (:func:`linearize`) at the
point: :attr:`StructuredLinearization.max_rel_error`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from labsuite.control.design.linear import _resolve_op, linearize
from labsuite.errors import InputError

__all__ = ["Intermediate", "StructuredLinearization", "structured_linearization", "STRUCTURED_RTOL"]

#: Agreement required between the structured form and the numeric Jacobian (relative to each row's scale).
STRUCTURED_RTOL = 1e-12


@dataclass(frozen=True)
class Intermediate:
    """A named intermediate quantity of the structured linearization.

    Parameters
    ----------
    name : str
        Identifier used in the entries (e.g. ``I_yy``, ``dI_yy_dphi``, ``kF_phi``).
    latex : str
        LaTeX symbol (e.g. ``I_{yy}``, ``\\frac{dI_{yy}}{d\\varphi}``).
    expr : str
        Its expression (CasADi syntax) in the states and parameters, or in earlier intermediates.
    expr_latex : str
        The same in LaTeX.
    value : float
        Value at the operating point with the nominal parameters (SI).
    unit : str
        SI unit.
    description : str
        What it is.
    """

    name: str
    latex: str
    expr: str
    expr_latex: str
    value: float
    unit: str
    description: str


@dataclass(frozen=True)
class StructuredLinearization:
    """Result of :func:`structured_linearization`.

    Parameters
    ----------
    intermediates : tuple of Intermediate
        The named quantities, in dependency order.
    entries : dict
        ``{"A"|"B": {(row, col): text}}``: every structurally non-zero entry, in the states, the parameters
        and the intermediates (CasADi syntax).
    latex : dict
        The same entries in LaTeX.
    entries_op, latex_op : dict
        The entries with the operating point's states and inputs substituted (parameters and intermediates
        symbolic); entries that vanish at the point (e.g. terms in ``dphi0 = 0``) are left out.
    values : dict
        ``{"A"|"B": ndarray}`` the structured form evaluated at the point.
    numeric : dict
        ``{"A"|"B": ndarray}`` the numeric Jacobians of :func:`linearize` at the point.
    max_rel_error : float
        ``max |structured - numeric| / max(row scale)`` over both matrices (each row's scale is its largest
        absolute numeric entry).
    max_entry_chars : int
        Length of the longest entry expression.
    label : str
        Operating point.
    state_names, control_names : tuple of str
        Row/column names.
    """

    intermediates: tuple[Intermediate, ...]
    entries: Mapping[str, Mapping[tuple[str, str], str]]
    latex: Mapping[str, Mapping[tuple[str, str], str]]
    entries_op: Mapping[str, Mapping[tuple[str, str], str]]
    latex_op: Mapping[str, Mapping[tuple[str, str], str]]
    values: Mapping[str, np.ndarray]
    numeric: Mapping[str, np.ndarray]
    max_rel_error: float
    max_entry_chars: int
    label: str
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    meta: Mapping[str, object] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-serializable form."""
        return {"label": self.label, "max_rel_error": self.max_rel_error, "max_entry_chars": self.max_entry_chars,
                "intermediates": [{"name": q.name, "latex": q.latex, "expr": q.expr, "expr_latex": q.expr_latex,
                                   "value": q.value, "unit": q.unit, "description": q.description}
                                  for q in self.intermediates],
                "entries": {k: [{"row": r, "col": c, "expr": e, "latex": self.latex[k][(r, c)],
                                 "expr_op": self.entries_op[k].get((r, c)), "latex_op": self.latex_op[k].get((r, c))}
                                for (r, c), e in v.items()] for k, v in self.entries.items()}}


_INERTIA = ("I_yy", "I_yz", "I_zz", "I_xy", "I_zx")
_TEX = {"I_yy": "I_{yy}", "I_yz": "I_{yz}", "I_zz": "I_{zz}", "I_xy": "I_{xy}", "I_zx": "I_{zx}", "T_g": "T_g",
        "det_J": r"\det J", "F_phi": r"F_\varphi", "F_theta": r"F_\theta",
        "kF_phi": r"\frac{dF_\varphi}{d\omega_\varphi}", "kF_theta": r"\frac{dF_\theta}{d\omega_\theta}",
        "r1": "r_1", "r2": "r_2"}


def _d_name(q: str) -> str:
    return f"d{q}_dphi"


def _d_tex(q: str) -> str:
    return rf"\frac{{d{_TEX[q]}}}{{d\varphi}}"


def _constant_in_phi(exprs: Mapping[str, ca.SX], phi: ca.SX, P: ca.SX, p_nominal: np.ndarray) -> set[str]:
    """Names whose derivative in ``phi`` vanishes (to round-off) at 7 x 4 deterministic points of
    ``phi`` in [-3, 3] rad and of the parameters (nominal values scaled by factors in [0.7, 1.3])."""
    phis = np.linspace(-3.0, 3.0, 7)
    k = np.arange(p_nominal.size)
    p_sets = [p_nominal * (1.0 + 0.3 * np.sin((j + 1) * (k + 1.0))) for j in range(4)]
    out = set()
    for name, e in exprs.items():
        f = ca.Function("q", [phi, P], [e, ca.jacobian(e, phi)])
        worst, scale = 0.0, 0.0
        for pv in p_sets:
            for x in phis:
                val, der = (float(v) for v in f(x, pv))
                worst, scale = max(worst, abs(der)), max(scale, abs(val))
        if worst <= 1e-13 * max(scale, 1e-300):
            out.add(name)
    return out


#: Agreement required between a collected expression and CasADi's (relative to its largest sampled value).
COLLECTED_RTOL = 1e-12


def _entry_latex(e: ca.SX, symbols: Mapping[str, str], variables: Mapping[str, ca.SX]) -> str:
    """LaTeX of one entry: collected (``_collect``) when that is shorter and agrees numerically, else direct.

    The collected form is an independent rewrite of the expression (expanded, like terms combined,
    ``sin^2 + cos^2 = 1``); it is used only when it equals CasADi's expression at 16 deterministic sample
    points of all its symbols (uniform in [-2, 2]; a polynomial identity holds everywhere) to
    ``COLLECTED_RTOL`` of the largest sampled magnitude (a sum of ~20 terms in double precision agrees to
    ~1e-15).
    """
    from labsuite.control.design._collect import collected
    from labsuite.control.design._latex import casadi_to_latex

    direct = casadi_to_latex(e, symbols)
    both = collected(e, symbols, variables)
    if both is None or len(both[0]) >= len(direct):
        return direct
    text, rebuilt = both
    syms = ca.symvar(e)
    if not syms:
        return direct
    fn = ca.Function("c", [ca.vertcat(*syms)], [e, rebuilt])
    rng = np.random.default_rng(20261217)
    ref, err = 0.0, 0.0
    for _ in range(16):
        a, b = fn(rng.uniform(-2.0, 2.0, len(syms)))
        ref, err = max(ref, abs(float(a))), max(err, abs(float(a) - float(b)))
    return text if err <= COLLECTED_RTOL * max(ref, 1e-300) else direct


def structured_linearization(model, op=None, *, parameters: Mapping[str, float] | None = None
                             ) -> StructuredLinearization:
    """Entries of ``A`` and ``B`` of the Twin Rotor through named intermediates (see the module docstring).

    Parameters
    ----------
    model : PlantModel
        The Twin Rotor (``get_plant("twin-rotor", variant=...)``); every model variant is handled.
    op : OperatingPoint, TrimResult or mapping, optional
        Where the values and the numeric check are computed (as for :func:`linearize`); the entries keep
        the states symbolic.
    parameters : mapping, optional
        Parameter overrides (SI) for the values and the check.

    Returns
    -------
    StructuredLinearization

    Raises
    ------
    InputError
        The plant is not the Twin Rotor.
    """
    from labsuite.models import twin_rotor as tr

    if model.name != tr.NAME:
        raise InputError(f"structured_linearization: plant '{model.name}' is not supported; expected '{tr.NAME}' "
                         "(use symbolic_linearization for other plants)")
    v = model.variant
    p_num = model.p_vector(parameters) if parameters else model.p_nominal
    point = _resolve_op(model, op, p_num)
    lm = linearize(model, point, parameters=parameters)
    xs = {n: ca.SX.sym(n) for n in model.state_names}
    us = {n: ca.SX.sym(n) for n in model.input_names}
    ps = {q.name: ca.SX.sym(q.name) for q in model.parameters}
    X = ca.vertcat(*xs.values())
    U = ca.vertcat(*us.values())
    Pv = ca.vertcat(*ps.values())
    phi, dphi, dtheta = xs["phi"], xs["dphi"], xs["dtheta"]
    w_phi, w_theta = xs["w_phi"], xs["w_theta"]

    # --- intermediates as expressions of (phi, w, parameters) -------------------------------------------------
    inertia = tr.inertia_terms(phi, ps, v)
    expr_of: dict[str, ca.SX] = {q: inertia[q] for q in _INERTIA}
    expr_of["T_g"] = tr.gravity_torque(phi, ps, v)
    F_phi_e, F_theta_e = tr.thrusts(w_phi, w_theta, ps)
    # --- the same quantities as free symbols -------------------------------------------------------------------
    q_sym = {q: ca.SX.sym(q) for q in (*_INERTIA, "T_g", "det_J", "F_phi", "F_theta")}
    d_sym = {q: ca.SX.sym(_d_name(q)) for q in (*_INERTIA, "T_g", "det_J")}
    k_sym = {"F_phi": ca.SX.sym("kF_phi"), "F_theta": ca.SX.sym("kF_theta")}
    S = q_sym
    # generalized torques except gravity and the quadratic terms: the model's own function with F as a symbol
    # (K -> F, w -> 1 so that K w |w| = F), everything else (friction, offset, lever, reaction) unchanged
    ps_F = dict(ps) | {"K_phi": S["F_phi"], "K_theta": S["F_theta"]}
    x_F = ca.vertcat(phi, dphi, xs["theta"], dtheta, 1.0, 1.0, xs["i_phi"], xs["i_theta"])
    tau_phi, tau_theta = tr._external_torques(x_F, U, ps_F, v)
    sgn = 1.0 if v["coriolis_signs"] == "lagrange" else -1.0
    r1 = sgn * (-S["I_zx"] * dtheta**2) + S["T_g"] + tau_phi
    r2 = sgn * (S["I_xy"] * dphi**2 + 2 * S["I_zx"] * dphi * dtheta) + tau_theta
    acc = {"dphi": (S["I_zz"] * r1 + S["I_yz"] * r2) / S["det_J"],
           "dtheta": (S["I_yz"] * r1 + S["I_yy"] * r2) / S["det_J"]}
    # the phi column goes through r_1, r_2 as named quantities too (their phi-derivatives are intermediates):
    # d/dphi of (I r_1 + I r_2)/det_J is then a few terms instead of r_1, r_2 written out twice each
    R = {"r1": ca.SX.sym("r1"), "r2": ca.SX.sym("r2")}
    dR = {k: ca.SX.sym(_d_name(k)) for k in R}
    r_expr = {"r1": r1, "r2": r2}
    acc_R = {"dphi": (S["I_zz"] * R["r1"] + S["I_yz"] * R["r2"]) / S["det_J"],
             "dtheta": (S["I_yz"] * R["r1"] + S["I_yy"] * R["r2"]) / S["det_J"]}
    det_in_q = S["I_yy"] * S["I_zz"] - S["I_yz"] ** 2
    ddet_in_q = d_sym["I_yy"] * S["I_zz"] + S["I_yy"] * d_sym["I_zz"] - 2 * S["I_yz"] * d_sym["I_yz"]

    # intermediates that do not depend on phi (e.g. I_yy: the elevation inertia is the same at every angle):
    # their derivative is identically zero, checked at deterministic sample points of phi and of the
    # parameters (nominal values scaled by 0.7 ... 1.3); they are written at phi = 0 and drop out of the chain
    constant = _constant_in_phi({q: expr_of[q] for q in (*_INERTIA, "T_g")}, phi, Pv, np.asarray(p_num, float))
    for q in constant:
        expr_of[q] = ca.simplify(ca.substitute(expr_of[q], phi, ca.DM(0.0)))
        ddet_in_q = ca.substitute(ddet_in_q, d_sym[q], ca.DM(0.0))

    ci = list(model.control_indices)
    controls = tuple(model.input_names[i] for i in ci)
    phi_dep = [q for q in (*_INERTIA, "T_g", "det_J") if q not in constant]
    structured: dict[str, dict[tuple[str, str], ca.SX]] = {"A": {}, "B": {}}
    # total phi-derivatives of r_1, r_2: explicit (tau_theta's sin/cos phi) plus through the intermediates
    dr_expr = {}
    for k, e_r in r_expr.items():
        de_r = ca.jacobian(e_r, phi)
        for q in phi_dep:
            de_r = de_r + ca.jacobian(e_r, S[q]) * d_sym[q]
        dr_expr[k] = ca.simplify(de_r)
    for row, a in acc.items():
        for col in model.state_names:
            e = ca.jacobian(a, xs[col])
            if col == "phi":
                aR = acc_R[row]
                e = sum((ca.jacobian(aR, R[k]) * dR[k] for k in R), ca.SX(0))
                for q in phi_dep:
                    e = e + ca.jacobian(aR, S[q]) * d_sym[q]
            elif col == "w_phi":
                e = e + ca.jacobian(a, S["F_phi"]) * k_sym["F_phi"]
            elif col == "w_theta":
                e = e + ca.jacobian(a, S["F_theta"]) * k_sym["F_theta"]
            e = ca.simplify(e)
            if not e.is_zero():
                structured["A"][(row, col)] = e
        for col in controls:
            e = ca.simplify(ca.jacobian(a, us[col]))
            if not e.is_zero():
                structured["B"][(row, col)] = e
    # the other rows: the model's own Jacobian (kinematics and motors), with the variables' names
    f = ca.substitute(model.xdot_expr, ca.vertcat(model.x, model.u, model.p), ca.vertcat(X, U, Pv))
    for i, row in enumerate(model.state_names):
        if row in acc:
            continue
        for col in model.state_names:
            e = ca.jacobian(f[i], xs[col])
            if not e.is_zero():
                structured["A"][(row, col)] = e
        for col in controls:
            e = ca.jacobian(f[i], us[col])
            if not e.is_zero():
                structured["B"][(row, col)] = e

    # --- numeric values of the intermediates at the point -------------------------------------------------------
    x0 = np.asarray(point.x0, float)
    u0 = np.asarray(point.u0, float)
    base = ca.vertcat(X, U, Pv)
    base_val = np.concatenate([x0, u0, np.asarray(p_num, float)])

    def at_point(e: ca.SX) -> float:
        return float(ca.Function("q", [base], [e])(base_val))

    val = {q: at_point(expr_of[q]) for q in (*_INERTIA, "T_g")}
    dval = {q: at_point(ca.jacobian(expr_of[q], phi)) for q in (*_INERTIA, "T_g")}
    val["det_J"] = val["I_yy"] * val["I_zz"] - val["I_yz"] ** 2
    dval["det_J"] = dval["I_yy"] * val["I_zz"] + val["I_yy"] * dval["I_zz"] - 2 * val["I_yz"] * dval["I_yz"]
    val["F_phi"] = at_point(F_phi_e)
    val["F_theta"] = at_point(F_theta_e)
    kval = {"F_phi": at_point(2 * ps["K_phi"] * ca.fabs(w_phi)),
            "F_theta": at_point(2 * ps["K_theta"] * ca.fabs(w_theta))}

    symbols = {vv.name: (vv.symbol or vv.name) for vv in (*model.states, *model.inputs)}
    symbols.update({q.name: (q.symbol or q.name) for q in model.parameters})
    symbols.update(_TEX)
    symbols.update({_d_name(q): _d_tex(q) for q in d_sym})
    symbols.update({"kF_phi": _TEX["kF_phi"], "kF_theta": _TEX["kF_theta"]})
    symbols.update({_d_name(k): _d_tex(k) for k in R})

    # r_1, r_2 and their phi-derivatives at the point, from the intermediates' values (the structured form's
    # check against the numeric Jacobian covers them)
    for q in constant:
        dval[q] = 0.0
    qdk_syms = [*q_sym.values(), *d_sym.values(), *k_sym.values()]
    qdk_vals = [val[q] for q in q_sym] + [dval[q] for q in d_sym] + [kval[q] for q in k_sym]

    def at_point_q(e: ca.SX) -> float:
        return float(ca.Function("r", [base, *qdk_syms], [e])(base_val, *qdk_vals))

    rval = {k: at_point_q(e_r) for k, e_r in r_expr.items()}
    drval = {k: at_point_q(e_r) for k, e_r in dr_expr.items()}

    every_sym = {str(sv): sv for sv in (*xs.values(), *us.values(), *ps.values(), *q_sym.values(),
                                         *d_sym.values(), *k_sym.values(), *R.values(), *dR.values())}

    def tex(e: ca.SX) -> str:
        return _entry_latex(e, symbols, every_sym)

    units_I = "kg.m^2"
    inter: list[Intermediate] = []
    descr = {"I_yy": "inertia about the elevation axis", "I_yz": "product of inertia (elevation-yaw coupling)",
             "I_zz": "inertia about the yaw axis", "I_xy": "product of inertia (Coriolis term of the yaw torque)",
             "I_zx": "product of inertia (centrifugal term of the elevation torque)"}
    for q in _INERTIA:
        e = expr_of[q]
        extra = " (independent of phi)" if q in constant else ""
        inter.append(Intermediate(q, _TEX[q], str(e), tex(e), val[q], units_I,
                                  descr[q] + extra))
        if q in constant:
            continue
        de = ca.jacobian(e, phi)
        inter.append(Intermediate(_d_name(q), _d_tex(q), str(de), tex(de), dval[q],
                                  units_I + "/rad", f"derivative of {q} with respect to phi"))
    e = expr_of["T_g"]
    inter.append(Intermediate("T_g", "T_g", str(e), tex(e), val["T_g"], "N.m",
                              "gravity torque on the elevation axis (44)"))
    de = ca.jacobian(e, phi)
    inter.append(Intermediate(_d_name("T_g"), _d_tex("T_g"), str(de), tex(de), dval["T_g"],
                              "N.m/rad", "derivative of T_g with respect to phi"))
    inter.append(Intermediate("det_J", _TEX["det_J"], str(det_in_q), tex(det_in_q), val["det_J"],
                              "kg^2.m^4", "determinant of the inertia matrix J(phi) of (45)"))
    inter.append(Intermediate(_d_name("det_J"), _d_tex("det_J"), str(ddet_in_q), tex(ddet_in_q),
                              dval["det_J"], "kg^2.m^4/rad", "derivative of det_J with respect to phi"))
    for F, w, K in (("F_phi", w_phi, "K_phi"), ("F_theta", w_theta, "K_theta")):
        e = ps[K] * w * ca.fabs(w)
        inter.append(Intermediate(F, _TEX[F], str(e), tex(e), val[F], "N",
                                  f"thrust K w |w| of the {'main' if F == 'F_phi' else 'tail'} rotor (27)-(28)"))
        ke = 2 * ps[K] * ca.fabs(w)
        kn = "kF_phi" if F == "F_phi" else "kF_theta"
        inter.append(Intermediate(kn, _TEX[kn], str(ke), tex(ke), kval[F], "N.s/rad",
                                  f"thrust slope dF/dw = 2 K |w| of the {'main' if F == 'F_phi' else 'tail'} rotor"))

    names = {"r1": ("elevation", "(45): gravity, main-rotor thrust, friction, disturbance and the centrifugal term"),
             "r2": ("azimuth", "(45): tail thrust, offset, friction, disturbance and the Coriolis terms")}
    for k in R:
        inter.append(Intermediate(k, _TEX[k], str(r_expr[k]), tex(r_expr[k]), rval[k], "N.m",
                                  f"generalized torque on the {names[k][0]} axis, right-hand side {names[k][1]}"))
        inter.append(Intermediate(_d_name(k), _d_tex(k), str(dr_expr[k]), tex(dr_expr[k]), drval[k], "N.m/rad",
                                  f"derivative of {_TEX[k].replace('_', '')} with respect to phi (through the "
                                  "intermediates)"))

    # --- evaluate the structured form and compare with the numeric Jacobian ------------------------------------
    all_syms = [*qdk_syms, *R.values(), *dR.values()]
    all_vals = qdk_vals + [rval[k] for k in R] + [drval[k] for k in R]
    values: dict[str, np.ndarray] = {}
    numeric = {"A": np.asarray(lm.A, float), "B": np.asarray(lm.B, float)}
    cols = {"A": model.state_names, "B": controls}
    for k in ("A", "B"):
        M = np.zeros_like(numeric[k])
        for (r, c), e in structured[k].items():
            fn = ca.Function("e", [base, ca.vertcat(*all_syms)], [e])
            M[model.state_names.index(r), cols[k].index(c)] = float(fn(base_val, np.asarray(all_vals)))
        values[k] = M
    err = 0.0
    for k in ("A", "B"):
        scale = np.maximum(np.max(np.abs(numeric["A"]), axis=1), np.max(np.abs(numeric["B"]), axis=1))
        scale = np.where(scale > 0, scale, 1.0)
        err = max(err, float(np.max(np.abs(values[k] - numeric[k]) / scale[:, None])))
    entries = {k: {rc: str(e) for rc, e in structured[k].items()} for k in ("A", "B")}
    latex = {k: {rc: tex(e) for rc, e in structured[k].items()} for k in ("A", "B")}
    # at the point: states and inputs substituted (CasADi folds sin(phi0), dphi0 = 0, ...); parameters and
    # intermediates stay symbolic
    xu = ca.vertcat(X, U)
    xu_val = ca.DM(np.concatenate([x0, u0]))
    at_op = {k: {rc: ca.Function("s", [xu, Pv, *all_syms], [e])(xu_val, Pv, *all_syms)
                 for rc, e in structured[k].items()} for k in ("A", "B")}
    entries_op = {k: {rc: str(e) for rc, e in at_op[k].items() if not e.is_zero()} for k in ("A", "B")}
    latex_op = {k: {rc: tex(e) for rc, e in at_op[k].items() if not e.is_zero()}
                for k in ("A", "B")}
    longest = max((len(t) for d in entries.values() for t in d.values()), default=0)
    return StructuredLinearization(intermediates=tuple(inter), entries=entries, latex=latex, entries_op=entries_op,
                                   latex_op=latex_op, values=values,
                                   numeric=numeric, max_rel_error=err, max_entry_chars=longest, label=point.label,
                                   state_names=model.state_names, control_names=controls,
                                   meta={"variant": dict(v), "rtol_required": STRUCTURED_RTOL})
