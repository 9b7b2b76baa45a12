"""Model-only experiments of the Twin Rotor (guide §3.2 items 1, 3, 4).

Nothing here simulates: every number comes from the CasADi model (``labsuite.models``) and the
design layer's linearization (``labsuite.control.design``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from labsuite.experiments.context import Context, line, panel
from labsuite.experiments.library._common import matrix_rows, twin_op_kwargs
from labsuite.experiments.registry import kind

_OP = {"phi0_rad": 0.0, "theta0_rad": 0.0, "dtheta0_rad_s": 0.0}


def _named_rhs(model):
    """The right-hand side ``f`` with the variables' own names as CasADi symbols."""
    xs = [ca.SX.sym(n) for n in model.state_names]
    us = [ca.SX.sym(n) for n in model.input_names]
    ps = [ca.SX.sym(n) for n in model.parameter_names]
    X, U, P = ca.vertcat(*xs), ca.vertcat(*us), ca.vertcat(*ps)
    f = ca.substitute(model.xdot_expr, ca.vertcat(model.x, model.u, model.p), ca.vertcat(X, U, P))
    return f, X, U, P


@kind("twin.state_space", plant="twin-rotor", defaults={"n_check_points": 200, "max_expr_chars": 160},
      criteria={"derivations_agree": {"op": "<=", "threshold": 1e-9, "unit": "rad/s^2", "description":
                                      "max |matrix form (45) - Lagrange (47)-(53)| of the angular accelerations "
                                      "over the random states"}})
def state_space(ctx: Context) -> None:
    """Guide §3.2 item 1: dx/dt = f(x, u) with the 8 states, shown, and checked against Lagrange."""
    from labsuite.models.twin_rotor import lagrange_function

    model = ctx.plant()
    f, X, U, P = _named_rhs(model)
    limit = int(ctx.params["max_expr_chars"])
    rows = []
    for i, v in enumerate(model.states):
        text = str(f[i])
        short = len(text) <= limit
        rows.append((v.name, f"d{v.name}/dt", text if short else "@matrix_form", v.unit + "/s" if v.unit != "1"
                     else "1/s"))
    ctx.table("equations", "tab.twin.state_equations", ("x_i", "dx_i/dt", "f_i(x, u)", "unit"), rows)
    ctx.table("states", "tab.twin.states", ("name", "unit", "description"),
              [(v.name, v.unit, v.description) for v in model.states])
    ctx.table("inputs", "tab.twin.inputs", ("name", "unit", "kind", "description"),
              [(v.name, v.unit, v.kind, v.description) for v in model.inputs])
    ctx.number("n_states", len(model.states))
    ctx.number("n_controls", len(model.control_indices))
    ctx.number("n_disturbances", len(model.disturbance_indices))
    ctx.number("n_outputs", len(model.outputs))
    # Two derivations of the angular accelerations must agree (matrix form (45) vs Lagrange (47)-(53)).
    lag = lagrange_function(model)
    n = int(ctx.params["n_check_points"])
    worst = 0.0
    scale = 0.0
    lo = np.array([-1.2, -3, -np.pi, -3, -300, -300, -1, -1])
    hi = -lo
    for _ in range(n):
        x = ctx.rng.uniform(lo, hi)
        u = np.r_[ctx.rng.uniform(-10, 10, 2), ctx.rng.uniform(-0.01, 0.01, 2)]
        a = model.eval_f(x, u)[[1, 3]]
        b = np.asarray(lag(x, u, model.p_nominal), float).ravel()
        worst = max(worst, float(np.max(np.abs(a - b))))
        scale = max(scale, float(np.max(np.abs(a))))
    ctx.number("lagrange_vs_matrix_max_abs_diff_rad_s2", worst)
    ctx.number("angular_accel_max_abs_rad_s2", scale)
    agree = ctx.verdict("derivations_agree", "derivations_agree", worst)
    ctx.finding("model.two_derivations_agree" if agree else "model.two_derivations_disagree", max_diff=worst,
                n_points=n, derivations_agree=agree, verdict="derivations_agree")
    op = model.default_operating_point()
    ctx.number("default_op_residual", op.residual)
    ctx.meta["variant"] = dict(model.variant)


@kind("twin.operating_point", plant="twin-rotor",
      defaults=_OP | {"phi0_sweep_rad": [-0.6, 0.6], "n_sweep": 61},
      criteria={"equilibrium": {"op": "<=", "threshold": 1e-9, "unit": "1", "description":
                                "residual ||f(x0, u0)||_inf of the operating point (SI units)"},
                "tail_idle": {"op": "<=", "threshold": 1e-9, "unit": "rad/s", "description":
                              "|omega_theta0|, the tail-rotor speed at the operating point"}})
def operating_point(ctx: Context) -> None:
    """Guide §3.2 item 3: the operating point x0, u0 for phi0, theta0 (f(x0, u0) = 0), and its trend in phi0."""
    model = ctx.plant()
    op = model.operating_point(**twin_op_kwargs(ctx.params))
    for name, v, val in zip(model.state_names, model.states, op.x0, strict=True):
        ctx.number(f"x0.{name}_{_unit_tag(v.unit)}", float(val))
    for name, v, val in zip(model.input_names, model.inputs, op.u0, strict=True):
        ctx.number(f"u0.{name}_{_unit_tag(v.unit)}", float(val))
    ctx.number("residual_inf", op.residual)
    if not ctx.verdict("equilibrium", "equilibrium", op.residual):
        ctx.finding("op.not_equilibrium", residual=op.residual, label=op.label, verdict="equilibrium")
    ctx.meta["op_label"] = op.label
    ctx.table("op", "tab.twin.operating_point", ("variable", "value", "unit"),
              [(n, float(f"{x:.6g}"), v.unit) for n, v, x in zip(model.state_names, model.states, op.x0,
                                                                    strict=True)]
              + [(n, float(f"{x:.6g}"), v.unit) for n, v, x in zip(model.input_names, model.inputs, op.u0,
                                                                     strict=True)],
              label=op.label)
    lo, hi = ctx.params["phi0_sweep_rad"]
    phis = np.linspace(lo, hi, int(ctx.params["n_sweep"]))
    vphi, vth, wphi, wth, res = [], [], [], [], []
    kw = twin_op_kwargs(ctx.params)
    for p0 in phis:
        o = model.operating_point(**(kw | {"phi0_rad": float(p0)}))
        vth.append(o.u0[0])
        vphi.append(o.u0[1])
        wphi.append(o.x0[4])
        wth.append(o.x0[5])
        res.append(o.residual)
    ctx.number("sweep_max_residual", float(np.max(res)))
    ctx.figure("u0_vs_phi0", "fig.twin.op_sweep", [
        panel([line(phis, vphi, "v_phi0"), line(phis, vth, "v_theta0", "--")], "φ0 [rad]", "u0 [V]"),
        panel([line(phis, wphi, "ω_phi0"), line(phis, wth, "ω_theta0", "--")], "φ0 [rad]", "ω0 [rad/s]"),
    ], ncols=2)
    i0 = int(np.argmin(np.abs(phis)))
    ctx.finding("op.hover_voltages", phi0_rad=float(phis[i0]), v_phi0_V=float(vphi[i0]),
                v_theta0_V=float(vth[i0]))
    if ctx.verdict("tail_idle", "tail_idle", abs(float(op.x0[model.state_names.index("w_theta")]))):
        ctx.finding("op.tail_rotor_idle", phi0_rad=float(op.x0[0]), tail_idle=True, verdict="tail_idle")


def _structured(ctx: Context, model, op_kw, limit: int) -> None:
    """The structured symbolic form of A, B: entries through named intermediates, each printed separately."""
    from labsuite.control.design.structured import structured_linearization

    sl = structured_linearization(model, op_kw)
    rows = [(q.name, q.latex, q.expr, q.expr_latex, float(f"{q.value:.6g}"), q.unit, q.description)
            for q in sl.intermediates]
    ctx.table("intermediates", "tab.twin.structured_intermediates",
              ("name", "symbol", "expression", "latex", "value", "unit", "description"), rows, label=sl.label)
    rows = []
    for mat in ("A", "B"):
        cols = sl.state_names if mat == "A" else sl.control_names
        for (r, c), expr in sl.entries[mat].items():
            val = sl.values[mat][sl.state_names.index(r), cols.index(c)]
            rows.append((mat, r, c, expr, sl.latex[mat][(r, c)], sl.entries_op[mat].get((r, c), "0"),
                         sl.latex_op[mat].get((r, c), "0"), float(f"{val:.6g}")))
    ctx.table("structured", "tab.twin.structured_entries",
              ("matrix", "row", "column", "expression", "latex", "expression at the point", "latex at the point",
               "value"), rows, label=sl.label)
    ctx.number("structured.max_rel_error", sl.max_rel_error)
    ctx.number("structured.max_entry_chars", sl.max_entry_chars)
    ctx.number("structured.max_intermediate_chars", max(len(q.expr) for q in sl.intermediates))
    ctx.number("structured.n_intermediates", len(sl.intermediates))
    ctx.number("structured.n_entries_over_limit", sum(len(e) > limit for d in sl.entries.values() for e in d.values()))
    ok = ctx.verdict("structured_matches", "structured_matches", sl.max_rel_error)
    ctx.finding("lin.structured_matches_numeric" if ok else "lin.structured_mismatch", max_rel_error=sl.max_rel_error,
                n_intermediates=len(sl.intermediates), max_entry_chars=sl.max_entry_chars, structured_matches=ok,
                verdict="structured_matches")


def _unit_tag(unit: str) -> str:
    return {"rad": "rad", "rad/s": "rad_s", "A": "A", "V": "V", "N.m": "N_m"}.get(unit, unit.replace("/", "_"))


@kind("twin.linearization", plant="twin-rotor", defaults=_OP | {"max_expr_chars": 400},
      criteria={"symbolic_matches": {"op": "<=", "threshold": 1e-9, "unit": "1", "description":
                                     "max |symbolic Jacobian - numerical Jacobian| over the entries of A and B"},
                "structured_matches": {"op": "<=", "threshold": 1e-9, "unit": "1", "description":
                                       "max relative error of the structured form against the numerical Jacobian"},
                "lightly_damped": {"op": "<=", "threshold": 0.05, "unit": "1", "description":
                                   "damping ratio of the complex open-loop mode (the elevation pendulum)"},
                "tail_zero_gain": {"op": "<=", "threshold": 1e-12, "unit": "1/s^2", "description":
                                   "|A[dtheta, w_theta]|, the linear effect of the tail-rotor speed on the yaw"}})
def linearization(ctx: Context) -> None:
    """Guide §3.2 item 4: symbolic linearization A, B (entries as expressions of the parameters)."""
    from labsuite.control.design import linearize, symbolic_linearization

    model = ctx.plant()
    kw = twin_op_kwargs(ctx.params)
    lm = linearize(model, kw)
    sym_general = symbolic_linearization(model, None, matrices=("A", "B"))
    sym_op = symbolic_linearization(model, kw, matrices=("A", "B", "G", "C"))
    limit = int(ctx.params["max_expr_chars"])
    rows = []
    max_diff = 0.0
    for mat in ("A", "B"):
        numeric = getattr(lm, mat)
        from_sym = sym_op.evaluate(mat, lm.x0, lm.u0, model.p_nominal)
        from_general = sym_general.evaluate(mat, lm.x0, lm.u0, model.p_nominal)
        max_diff = max(max_diff, float(np.max(np.abs(numeric - from_sym))),
                       float(np.max(np.abs(numeric - from_general))))
        rnames, cnames = lm.names(mat)
        for (r, c), expr in sym_op.entries[mat].items():
            val = numeric[rnames.index(r), cnames.index(c)]
            ctx.number(f"{mat}.{r}.{c}", float(val))
            latex = sym_op.latex[mat][(r, c)]
            rows.append((mat, r, c, expr if len(expr) <= limit else "@long_expression",
                         latex if len(latex) <= limit else "@long_expression", float(f"{val:.6g}")))
    ctx.table("entries", "tab.twin.jacobian_entries", ("matrix", "row", "column", "expression", "latex",
                                                       "value"), rows, label=lm.label)
    ctx.table("A", "tab.twin.A_numeric", ("", *lm.state_names), matrix_rows(lm.A, lm.state_names, lm.state_names),
              label=lm.label)
    ctx.table("B", "tab.twin.B_numeric", ("", *lm.control_names),
              matrix_rows(lm.B, lm.state_names, lm.control_names), label=lm.label)
    ctx.number("symbolic_vs_numeric_max_abs_diff", max_diff)
    eig = np.linalg.eigvals(lm.A)
    eig = eig[np.argsort(-eig.real)]
    ctx.table("eig_A", "tab.twin.open_loop_poles", ("re [1/s]", "im [rad/s]"),
              [(float(f"{z.real:.6g}"), float(f"{z.imag:.6g}")) for z in eig])
    ctx.number("open_loop_max_real_1_s", float(eig[0].real))
    slow = eig[np.abs(eig) < 100.0]
    ctx.figure("poles", "fig.twin.open_loop_poles", [
        panel([line(slow.real, slow.imag, "λ(A), |λ| < 100 1/s", ".")], "Re λ [1/s]", "Im λ [rad/s]")],
        label=lm.label, n_fast=int(np.sum(np.abs(eig) >= 100.0)))
    pend = [z for z in eig if abs(z.imag) > 1e-6]
    if pend:
        ctx.number("pendulum_wn_rad_s", float(abs(pend[0])))
        zeta = float(-pend[0].real / abs(pend[0]))
        ctx.number("pendulum_zeta", zeta)
        light = ctx.verdict("pendulum.lightly_damped", "lightly_damped", zeta)
        ctx.finding("lin.pendulum_mode", wn_rad_s=float(abs(pend[0])), zeta=zeta, lightly_damped=light,
                    verdict="pendulum.lightly_damped")
    _structured(ctx, model, kw, limit)
    ctx.number("n_nonzero_A", len(sym_op.entries["A"]))
    ctx.number("n_nonzero_B", len(sym_op.entries["B"]))
    ok = ctx.verdict("symbolic_matches", "symbolic_matches", max_diff)
    ctx.finding("lin.symbolic_matches_numeric" if ok else "lin.symbolic_mismatch", max_diff=max_diff,
                symbolic_matches=ok, verdict="symbolic_matches")
    gain = abs(float(lm.A[lm.state_index("dtheta"), lm.state_index("w_theta")]))
    ctx.number("A_dtheta_w_theta_abs", gain)
    if ctx.verdict("tail_zero_gain", "tail_zero_gain", gain):
        ctx.finding("lin.tail_thrust_zero_gain", phi0_rad=kw["phi0_rad"], tail_zero_gain=True,
                    verdict="tail_zero_gain")
    ctx.meta["op_label"] = lm.label
