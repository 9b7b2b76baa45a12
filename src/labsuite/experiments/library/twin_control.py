"""LQR, Kalman filter and LQG on the Twin Rotor FMU (guide §3.2 items 7, 8, 9)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from labsuite.experiments.context import Context, grid, line, panel
from labsuite.experiments.library._common import diag_matrix, pct_change, record_noise_convention, twin_op_kwargs
from labsuite.experiments.library._metrics import cost_J, rms, settling_time_s
from labsuite.experiments.library._sim import Traj, TwinRun
from labsuite.experiments.library.twin_sim import run_point
from labsuite.experiments.registry import kind

#: Defaults shared by the closed-loop kinds (design point, weights, initial condition, timing).
CL_DEFAULTS: dict[str, Any] = {
    "phi0_rad": 0.2, "theta0_rad": 0.0, "dtheta0_rad_s": 0.0,
    "Q_diag": [200.0, 1.0, 100.0, 1.0, 0.0, 0.0, 0.0, 0.0], "R_diag": [1.0, 1.0],
    "phi_init_offset_rad": 0.2, "theta_init_offset_rad": 0.0,
    "t_final_s": 10.0, "dt_s": 0.002, "ctrl_dt_s": 0.002, "settle_band_rad": 0.01,
    # The cost J of a design is always evaluated in the same conditions (so one design has one J wherever it
    # is evaluated): from the initial offset above, over the first J_horizon_s of the run, and -- when the run
    # has noise -- with the noise realization of noise_seed (the same in every experiment).
    "J_horizon_s": 15.0, "noise_seed": 2683,
}
KF_DEFAULTS: dict[str, Any] = {"V_diag": [8.6e-4, 3.0e-4], "W_diag": [1.3e-6, 1.7e-6]}

#: Criteria shared by the closed-loop kinds (overridable in a spec's [criteria]).
CL_CRITERIA: dict[str, dict[str, Any]] = {
    "completes": {"op": ">=", "threshold": 0.999, "unit": "1", "description":
                  "fraction of the planned horizon simulated before any divergence bound stopped the run"},
    "stable": {"op": "<", "threshold": 0.0, "unit": "1/s",
               "description": "largest real part of the linear closed-loop poles eig(A - BK) of the design"},
    "regulates": {"op": "<=", "threshold": 0.01, "unit": "rad",
                  "description": "max |phi - phi0| and |theta - theta0| over the last 20 % of the run"},
    "within_limits": {"op": "<=", "threshold": 0.0, "unit": "V",
                      "description": "largest excess of a commanded voltage over the plant's input limits"},
}


def design_point(ctx_or_params: Mapping[str, Any], model):
    """Linearization at the spec's operating point and the LQR weights."""
    from labsuite.control.design import linearize

    P = ctx_or_params
    lm = linearize(model, twin_op_kwargs(P))
    Q = diag_matrix("Q_diag", P["Q_diag"], lm.n_states)
    R = diag_matrix("R_diag", P["R_diag"], len(lm.control_names))
    return lm, Q, R


def initial_state(lm, P: Mapping[str, Any]) -> np.ndarray:
    """Absolute initial state: the operating point displaced in phi (and theta)."""
    x = lm.x0.copy()
    x[lm.state_index("phi")] += float(P["phi_init_offset_rad"])
    x[lm.state_index("theta")] += float(P["theta_init_offset_rad"])
    return x


def u_op_of(lm) -> np.ndarray:
    """Operating-point controls (model's control order)."""
    names = list(lm.input_names)
    return np.array([lm.u0[names.index(c)] for c in lm.control_names])


def observer_of(lm, L: np.ndarray) -> dict[str, Any]:
    """The estimator matrices handed to the co-simulation (deviation coordinates)."""
    return {"A": lm.A, "B": lm.B, "C": lm.C, "D": lm.D, "L": L}


def closed_loop_run(lm, P: Mapping[str, Any], *, K, controller: str = "state_feedback", L=None,
                    W=None, V=None, seed: int = 0, xhat_init=None, **kw) -> TwinRun:
    """A closed-loop :class:`TwinRun` from the spec's timing and initial condition (estimate starts at x0
    unless ``xhat_init`` is given)."""
    xh = tuple(lm.x0) if xhat_init is None else tuple(float(v) for v in xhat_init)
    return TwinRun(t_final_s=float(P["t_final_s"]), dt_s=float(P["dt_s"]), x_init=tuple(initial_state(lm, P)),
                   controller=controller, K=np.asarray(K), x_op=tuple(lm.x0), u_op=tuple(u_op_of(lm)),
                   observer=observer_of(lm, L) if L is not None else None, xhat_init=xh,
                   ctrl_dt_s=float(P["ctrl_dt_s"]), W=W, V=V, seed=seed, **kw)


def J_of(tr: Traj, lm, Q, R, horizon_s: float | None = None) -> float:
    """Guide eq. (20) on a run with the given weights, over ``t <= horizon_s`` (the whole run if None).

    NaN when the run diverged: a run that stopped early (``status`` not ``"ok"``, e.g. ``"unstable"``) has no
    finite cost over the horizon: its truncated integral (0 for a run that diverged in the first step) would read
    as a good design, so it is reported as NaN.
    """
    if tr.status != "ok":
        return float("nan")
    k = slice(None) if horizon_s is None else tr.t_s <= float(horizon_s) + 1e-9
    return cost_J(tr.t_s[k], tr.x[k], tr.u[k], lm.x0, u_op_of(lm), Q, R)


def J_conditions(ctx: Context, *, noise: bool) -> dict[str, Any]:
    """Record and return the conditions under which this experiment's J values are evaluated."""
    P = ctx.params
    cond = {"J_horizon_s": min(float(P["J_horizon_s"]), float(P["t_final_s"])),
            "phi_init_offset_rad": float(P["phi_init_offset_rad"]),
            "theta_init_offset_rad": float(P["theta_init_offset_rad"]), "noise": bool(noise),
            "noise_seed": int(P["noise_seed"]) if noise else None}
    ctx.update_numbers({k: v for k, v in cond.items() if v is not None}, prefix="J_conditions.")
    return cond


def regulation_error(tr: Traj, lm) -> float:
    """max |phi - phi0| and |theta - theta0| over the last 20 % of the run (rad)."""
    from labsuite.experiments.library._metrics import tail_max_abs

    return max(tail_max_abs(tr.t_s, tr.state(n) - lm.x0[lm.state_index(n)]) for n in ("phi", "theta"))


def limit_excess(tr: Traj, limits) -> float:
    """Largest excess (V) of an applied control over the plant's input limits (<= 0 when inside)."""
    worst = -np.inf
    for j, c in enumerate(tr.control_names):
        if c in limits:
            lo, hi = limits[c]
            worst = max(worst, float(np.max(tr.u[:, j])) - hi, lo - float(np.min(tr.u[:, j])))
    return float(worst) if np.isfinite(worst) else 0.0


def require_stable(trajs: Mapping[str, Traj], names: Sequence[str], *, what: str) -> None:
    """Raise :class:`~labsuite.errors.DesignError` when a nominal run of the experiment diverged.

    Called after the numbers are recorded (the runner keeps them in the failed result): an experiment whose
    nominal closed loop is unstable has no meaningful J and must not be reported as ``ok``.
    """
    from labsuite.errors import DesignError

    bad = [f"{n} ({trajs[n].status} at t = {float(trajs[n].t_s[-1]):.4g} s)" for n in names
           if trajs[n].status != "ok"]
    if bad:
        raise DesignError(f"{what}: the nominal closed loop diverged: {', '.join(bad)}; J is undefined (NaN). "
                          "Check the operating point and the weights (Q_diag, R_diag, V_diag, W_diag) of the spec")


def _settle(tr: Traj, lm, band: float) -> float:
    i = lm.state_index("phi")
    return settling_time_s(tr.t_s, tr.x[:, i], lm.x0[i], band=band)


def _within_limits(tr: Traj, limits) -> bool:
    """Whether every applied control stayed inside the plant's input limits."""
    for j, c in enumerate(tr.control_names):
        if c in limits:
            lo, hi = limits[c]
            if np.min(tr.u[:, j]) < lo or np.max(tr.u[:, j]) > hi:
                return False
    return True


def _peak_du(tr: Traj, lm) -> float:
    return float(np.max(np.abs(tr.u - u_op_of(lm))))


@kind("twin.lqr_sweep", plant="twin-rotor", uses_fmu=True, cost=8.0,
      criteria=CL_CRITERIA | {"only_ratio": {"op": "<=", "threshold": 1e-6, "unit": "1", "description":
                                             "max relative difference of K between (Q, R) pairs with the same "
                                             "ratio Q/R"}},
      defaults=CL_DEFAULTS | {"q_scales": [0.1, 1.0, 10.0], "r_scales": [0.1, 1.0, 10.0]})
def lqr_sweep(ctx: Context) -> None:
    """Guide §3.2 item 7: LQR for a 3 x 3 sweep of Q and R on the nonlinear FMU from phi(0) != 0."""
    from labsuite.control.design import lqr
    from labsuite.experiments.library.twin_sim import record_completion

    P = ctx.params
    model = ctx.plant()
    lm, Q0, R0 = design_point(P, model)
    qs, rs = [float(v) for v in P["q_scales"]], [float(v) for v in P["r_scales"]]
    designs, runs = [], []
    for qi, q in enumerate(qs):
        for ri, r in enumerate(rs):
            d = lqr(lm.A, lm.B, q * Q0, r * R0)
            designs.append((qi, ri, q, r, d))
            runs.append(closed_loop_run(lm, P, K=d.K, seed=ctx.spec.seed))
    trajs = ctx.map(run_point, [(ctx.spec, run, "spec") for run in runs])
    cond = J_conditions(ctx, noise=False)
    hz = cond["J_horizon_s"]
    x_dev0 = initial_state(lm, P) - lm.x0
    rows = []
    Jgrid = np.full((len(qs), len(rs)), np.nan)
    Tgrid = np.full((len(qs), len(rs)), np.nan)
    phi_lines = []
    limits = model.input_limits
    good: dict[tuple[int, int], bool] = {}
    for (qi, ri, q, r, d), tr in zip(designs, trajs, strict=True):
        tag = f"q{q:g}_r{r:g}"
        J_own = J_of(tr, lm, q * Q0, r * R0, hz)
        J_ref = J_of(tr, lm, Q0, R0, hz)
        J_pred = float(x_dev0 @ d.P @ x_dev0)
        ts = _settle(tr, lm, float(P["settle_band_rad"]))
        ctx.number(f"{tag}.J_own", J_own)
        ctx.number(f"{tag}.J_ref", J_ref)
        ctx.number(f"{tag}.J_linear_pred", J_pred)
        ctx.number(f"{tag}.settling_time_s", ts)
        ctx.number(f"{tag}.peak_du_V", _peak_du(tr, lm))
        ctx.number(f"{tag}.slowest_pole_1_s", float(d.poles[-1].real))
        done = record_completion(ctx, tag, tr, float(P["t_final_s"]))
        stable = ctx.verdict(f"{tag}.stable", "stable", float(np.max(d.poles.real)))
        reg = ctx.verdict(f"{tag}.regulates", "regulates", regulation_error(tr, lm))
        inside = ctx.verdict(f"{tag}.within_limits", "within_limits", limit_excess(tr, limits))
        good[(qi, ri)] = done and stable and reg and inside
        Jgrid[qi, ri] = J_ref
        Tgrid[qi, ri] = ts
        rows.append((q, r, round(J_own, 6), round(J_pred, 6), round(J_ref, 6), ts, round(_peak_du(tr, lm), 4),
                     round(float(d.poles[-1].real), 4), "ok" if tr.status == "ok" else tr.status))
        phi_lines.append(line(tr.t_s, tr.state("phi"), f"Q×{q:g} R×{r:g}"))
    by_tag = {f"q{q:g}_r{r:g}": tr for (_, _, q, r, _), tr in zip(designs, trajs, strict=True)}
    nominal = [t for t in ("q1_r1",) if t in by_tag] or list(by_tag)
    if all(by_tag[t].status != "ok" for t in nominal):
        require_stable(by_tag, nominal, what="LQR sweep")
    ctx.table("sweep", "tab.lqr.sweep", ("Q scale", "R scale", "J (own Q,R)", "J* = Δx0'PΔx0", "J (base Q,R)",
                                         "t_s(φ)", "max|Δu|", "max Re(pole)", "status"), rows,
              units=("1", "1", "", "", "", "s", "V", "1/s", ""), **_cond_params(cond))
    # the weights each design actually used (diagonals of q Q0 and r R0) and its gain K, row by row
    ctx.table("weights", "tab.lqr.weights", ("Q scale", "R scale", *(f"Q {s}" for s in lm.state_names),
                                             *(f"R {c}" for c in lm.control_names)),
              [(q, r, *(float(f"{v:.6g}") for v in np.diag(q * Q0)), *(float(f"{v:.6g}") for v in np.diag(r * R0)))
               for _, _, q, r, _ in designs])
    ctx.table("K_designs", "tab.lqr.K_designs", ("Q scale", "R scale", "", *lm.state_names),
              [(q, r, c, *(float(f"{v:.4g}") for v in d.K[i])) for _, _, q, r, d in designs
               for i, c in enumerate(lm.control_names)])
    # Selection: every verdict met (completes, stable, regulates, within the input limits), then the fastest phi
    # settling; ties broken by J_ref.
    cand = [(Tgrid[qi, ri], Jgrid[qi, ri], qi, ri) for (qi, ri, *_) in designs
            if good[(qi, ri)] and np.isfinite(Tgrid[qi, ri])]
    ctx.number("n_acceptable", len(cand))
    if not cand:
        worst = {c: sum(not ctx.numbers[f"q{q:g}_r{r:g}.{c}"] for _, _, q, r, _ in designs)
                 for c in ("completes", "stable", "regulates", "within_limits")}
        ctx.finding("lqr.no_acceptable_design", n_designs=len(designs), **{f"n_fail_{k}": v for k, v in worst.items()})
    else:
        ts_sel, J_sel, qi, ri = min(cand)
        tag = f"q{qs[qi]:g}_r{rs[ri]:g}"
        ctx.number("selected.q_scale", qs[qi])
        ctx.number("selected.r_scale", rs[ri])
        ctx.number("selected.settling_time_s", float(ts_sel))
        ctx.number("selected.J_ref", float(J_sel))
        d_sel = designs[qi * len(rs) + ri][4]
        ctx.table("K_selected", "tab.lqr.K_selected", ("", *lm.state_names),
                  [(c, *[float(f"{v:.5g}") for v in d_sel.K[i]]) for i, c in enumerate(lm.control_names)])
        ctx.finding("lqr.selected", q_scale=qs[qi], r_scale=rs[ri], settling_time_s=float(ts_sel),
                    J=float(J_sel), n_acceptable=len(cand), n_designs=len(designs), stable=True, regulates=True,
                    within_limits=True, completes=True,
                    verdicts=[f"{tag}.{c}" for c in ("completes", "stable", "regulates", "within_limits")],
                    **_cond_params(cond))
        tr = trajs[qi * len(rs) + ri]
        ctx.figure("selected", "fig.lqr.selected", [
            panel([line(tr.t_s, tr.state("phi"), "φ"), line(tr.t_s, tr.state("theta"), "θ", "--")], "t [s]",
                  "angle [rad]", hlines=((float(lm.x0[0]), "φ0"),)),
            panel([line(tr.t_s, tr.control("v_phi"), "v_φ"), line(tr.t_s, tr.control("v_theta"), "v_θ", "--")],
                  "t [s]", "u [V]"),
        ], ncols=2, q_scale=qs[qi], r_scale=rs[ri])
    for _, _, q, r, _ in designs:
        tag = f"q{q:g}_r{r:g}"
        if not ctx.numbers[f"{tag}.within_limits"]:
            ctx.finding("lqr.exceeds_limits", q_scale=q, r_scale=r, excess_V=ctx.numbers[f"{tag}.within_limits_value"],
                        peak_du_V=ctx.numbers[f"{tag}.peak_du_V"], within_limits=False, verdict=f"{tag}.within_limits")
        if not ctx.numbers[f"{tag}.regulates"]:
            ctx.finding("lqr.not_regulating", q_scale=q, r_scale=r, err_rad=ctx.numbers[f"{tag}.regulates_value"],
                        band_rad=ctx.spec.criteria["regulates"].threshold,
                        slowest_pole_1_s=ctx.numbers[f"{tag}.slowest_pole_1_s"], t_final_s=float(P["t_final_s"]),
                        regulates=False, verdict=f"{tag}.regulates")
    ctx.figure("phi_all", "fig.lqr.phi_all", [panel(phi_lines, "t [s]", "φ [rad]")])
    gl = grid(np.log10(rs), np.log10(qs))
    ctx.figure("grid", "fig.lqr.grid", [
        panel([gl], "log10(R scale) [1]", "log10(Q scale) [1]", kind="heatmap", z=Jgrid, title="J (base Q, R)"),
        panel([gl], "log10(R scale) [1]", "log10(Q scale) [1]", kind="heatmap", z=Tgrid, title="t_s(φ) [s]"),
    ], ncols=2, q_scales=qs, r_scales=rs)
    # Effects of Q and R (middle row/column against its neighbours), from the measured numbers.
    mid_q, mid_r = len(qs) // 2, len(rs) // 2
    if len(rs) >= 2:
        pct = pct_change(Jgrid[mid_q, -1], Jgrid[mid_q, 0])
        ctx.number("effect_R.J_change_pct", pct)
        ctx.finding("lqr.J_change_R", pct=pct, r_from=rs[0],
                    r_to=rs[-1], q=qs[mid_q], settle_from_s=float(Tgrid[mid_q, 0]),
                    settle_to_s=float(Tgrid[mid_q, -1]))
    if len(qs) >= 2:
        pct = pct_change(Jgrid[-1, mid_r], Jgrid[0, mid_r])
        ctx.number("effect_Q.J_change_pct", pct)
        ctx.finding("lqr.J_change_Q", pct=pct, q_from=qs[0],
                    q_to=qs[-1], r=rs[mid_r], settle_from_s=float(Tgrid[0, mid_r]),
                    settle_to_s=float(Tgrid[-1, mid_r]))
    # Only the ratio Q/R shapes the gain: K(cQ, cR) = K(Q, R).
    distinct: list[np.ndarray] = []
    for *_, d in designs:
        if not any(np.allclose(d.K, k, rtol=1e-6, atol=1e-9) for k in distinct):
            distinct.append(d.K)
    same_ratio = 0.0
    for i, (_, _, q1, r1, d1) in enumerate(designs):
        for _, _, q2, r2, d2 in designs[i + 1:]:
            if abs(q1 / r1 - q2 / r2) <= 1e-12 * abs(q1 / r1):
                same_ratio = max(same_ratio, float(np.linalg.norm(d1.K - d2.K) / np.linalg.norm(d1.K)))
    ctx.number("n_distinct_gains", len(distinct))
    only = ctx.verdict("only_ratio", "only_ratio", same_ratio)
    ctx.finding("lqr.only_ratio_matters", n_designs=len(designs), n_distinct=len(distinct), max_rel_diff=same_ratio,
                only_ratio=only, verdict="only_ratio")
    own = np.array([ctx.numbers[f"q{q:g}_r{r:g}.J_own"] for _, _, q, r, _ in designs])
    pred = np.array([ctx.numbers[f"q{q:g}_r{r:g}.J_linear_pred"] for _, _, q, r, _ in designs])
    rel = float(np.max(np.abs(own - pred) / np.abs(pred)))
    ctx.number("J_own_vs_linear_pred_max_rel_diff", rel)
    ctx.finding("lqr.nonlinear_vs_linear_J", max_rel_diff_pct=100 * rel, **_cond_params(cond))
    ctx.meta["op_label"] = lm.label


def _cond_params(cond: Mapping[str, Any]) -> dict[str, Any]:
    """The J evaluation conditions as caption / finding parameters."""
    return {"J_horizon_s": cond["J_horizon_s"], "dphi0_rad": cond["phi_init_offset_rad"],
            "noise": cond["noise"], "noise_seed": cond["noise_seed"]}


def _est_rms(tr: Traj, lm, names=("phi", "theta", "dphi", "dtheta"), t_from_s: float = 0.0) -> dict[str, float]:
    k = tr.t_s >= t_from_s
    return {n: rms(tr.state(n)[k] - tr.est(n)[k]) for n in names}


def _lqg_setup(ctx: Context):
    """Design point, LQR weights, the filter's V and W, the recorded noise convention and the LQR gain K."""
    from labsuite.control.design import lqr

    P = ctx.params
    lm, Q, R = design_point(P, ctx.plant())
    V = diag_matrix("V_diag", P["V_diag"], len(lm.output_names))
    W = diag_matrix("W_diag", P["W_diag"], len(lm.disturbance_names))
    record_noise_convention(ctx, float(P["ctrl_dt_s"]))
    return lm, Q, R, V, W, lqr(lm.A, lm.B, Q, R).K


@kind("twin.kalman", plant="twin-rotor", uses_fmu=True, cost=6.0,
      criteria={"completes": CL_CRITERIA["completes"],
                "filters": {"op": "<", "threshold": 1.0, "unit": "1", "description":
                            "RMS error of the phi estimate after transient_s / sqrt(V_phi), the RMS of the raw "
                            "measurement noise"},
                "adjusted_better": {"op": "<", "threshold": 0.0, "unit": "%", "description":
                                    "change of the RMS rate-estimation error under the strong noise when the filter "
                                    "is designed with W x W_adjust_scale"}},
      defaults=CL_DEFAULTS | KF_DEFAULTS | {"noise_scales": [1.0, 10.0], "W_adjust_scale": 10.0,
                                            "design_scales": [0.1, 10.0], "transient_s": 2.0})
def kalman_filter(ctx: Context) -> None:
    """Guide §3.2 item 8: Kalman filter with the guide's V, W; robustness; adjusted V, W; effect on J."""
    from labsuite.control.design import kalman
    from labsuite.experiments.library.twin_sim import record_completion

    P = ctx.params
    lm, Q, R, V, W, K = _lqg_setup(ctx)
    model = ctx.plant()
    kf = kalman(lm.A, lm.C, lm.G, W, V)
    ctx.table("L", "tab.kalman.L", ("", *lm.output_names),
              [(s, *[float(f"{v:.5g}") for v in kf.L[i]]) for i, s in enumerate(lm.state_names)])
    ctx.number("observer_slowest_pole_1_s", float(kf.poles[-1].real))
    seeds = ctx.point_seeds(16)
    runs: list[tuple[str, TwinRun]] = []
    # (a) estimation on the LQR loop (feedback on the true state) from a wrong initial estimate (x0),
    # (b) robustness: the filter started at the true state (only the noise acts) under the design noise
    # and stronger noise, (c) W adjusted for the strong noise.
    x_true0 = initial_state(lm, P)
    runs.append(("est_transient", closed_loop_run(lm, P, K=K, L=kf.L, W=W, V=V, seed=seeds[0])))
    for s in P["noise_scales"]:
        runs.append((f"est_noise{s:g}", closed_loop_run(lm, P, K=K, L=kf.L, W=s * W, V=s * V, seed=seeds[0],
                                                        xhat_init=x_true0)))
    s_max = float(max(P["noise_scales"]))
    kf_adj = kalman(lm.A, lm.C, lm.G, float(P["W_adjust_scale"]) * W, V)
    runs.append(("est_adjusted", closed_loop_run(lm, P, K=K, L=kf_adj.L, W=s_max * W, V=s_max * V,
                                                 seed=seeds[0], xhat_init=x_true0)))
    # (d) LQG with V or W of the design scaled: the effect on J, evaluated in the shared conditions
    # (noise_seed, J_horizon_s) so that the nominal LQG has the same J here as in guide 3.2.9.
    designs = {"nominal": kf}
    for s in P["design_scales"]:
        designs[f"V{s:g}"] = kalman(lm.A, lm.C, lm.G, W, s * V)
        designs[f"W{s:g}"] = kalman(lm.A, lm.C, lm.G, s * W, V)
    for label, d in designs.items():
        runs.append((f"lqg_{label}", closed_loop_run(lm, P, K=K, L=d.L, W=W, V=V, controller="lqg",
                                                     seed=int(P["noise_seed"]))))
    trajs = dict(zip([r[0] for r in runs], ctx.map(run_point, [(ctx.spec, r, "spec") for _, r in runs]),
                     strict=True))
    cond = J_conditions(ctx, noise=True)
    t_tr = float(P["transient_s"])
    for label, tr in trajs.items():
        if label.startswith("est"):
            for n, v in _est_rms(tr, lm, t_from_s=t_tr if label == "est_transient" else 0.0).items():
                ctx.number(f"{label}.rms_err_{n}", v)
        else:
            ctx.number(f"{label}.J", J_of(tr, lm, Q, R, cond["J_horizon_s"]))
        ctx.number(f"{label}.stable", tr.status == "ok")
        record_completion(ctx, label, tr, float(P["t_final_s"]))
    require_stable(trajs, ["lqg_nominal"], what="Kalman filter (LQG with the nominal V, W)")
    sd_phi = float(np.sqrt(V[0, 0]))
    ctx.number("V_phi_rms_rad", sd_phi)
    ratio = ctx.numbers["est_transient.rms_err_phi"] / sd_phi
    filt = ctx.verdict("est_transient.filters", "filters", ratio)
    ctx.finding("kalman.filters" if filt else "kalman.does_not_filter",
                rms_rad=ctx.numbers["est_transient.rms_err_phi"], sd_rad=sd_phi, ratio=ratio, t_from_s=t_tr,
                filters=filt, verdict="est_transient.filters")
    tr = trajs["est_transient"]
    ctx.figure("estimate", "fig.kalman.estimate", [
        panel([line(tr.t_s, tr.state(n), n), line(tr.t_s, tr.est(n), n + "_hat", "--")], "t [s]",
              f"{n} [{model.states[model.index('states', n)].unit}]")
        for n in ("phi", "dphi", "theta", "dtheta")], ncols=2)
    trb = trajs[f"est_noise{s_max:g}"]
    tra = trajs["est_adjusted"]
    ctx.figure("robustness", "fig.kalman.robustness", [
        panel([line(trb.t_s, trb.state("dphi"), "dphi"), line(trb.t_s, trb.est("dphi"), "dphi_hat (W)", "--"),
               line(tra.t_s, tra.est("dphi"), "dphi_hat (W adjusted)", ":")], "t [s]", "dφ/dt [rad/s]")],
        noise_scale=s_max, W_adjust_scale=float(P["W_adjust_scale"]))
    e_nom = ctx.numbers[f"est_noise{s_max:g}.rms_err_dphi"]
    e_adj = ctx.numbers["est_adjusted.rms_err_dphi"]
    growth = pct_change(e_nom, ctx.numbers[f"est_noise{P['noise_scales'][0]:g}.rms_err_dphi"])
    ctx.number("robustness.rms_growth_pct", growth)
    ctx.finding("kalman.robustness", noise_scale=s_max, rms_growth_pct=growth)
    change = pct_change(e_adj, e_nom)
    better = ctx.verdict("adjusted_better", "adjusted_better", change)
    ctx.finding("kalman.adjusted_W", W_scale=float(P["W_adjust_scale"]), rms_change_pct=change,
                adjusted_better=better, verdict="adjusted_better")
    J0 = ctx.numbers["lqg_nominal.J"]
    rows = [("nominal", 1.0, 1.0, round(J0, 6), 0.0)]
    for s in P["design_scales"]:
        for which in ("V", "W"):
            Jx = ctx.numbers[f"lqg_{which}{s:g}.J"]
            rows.append((f"{which}×{s:g}", s if which == "V" else 1.0, s if which == "W" else 1.0, round(Jx, 6),
                         round(pct_change(Jx, J0), 3)))
            ctx.number(f"lqg_{which}{s:g}.J_change_pct", pct_change(Jx, J0))
            ctx.finding(f"kalman.J_change_{which}", scale=s, pct=pct_change(Jx, J0))
    ctx.table("J_vs_VW", "tab.kalman.J_vs_VW", ("design", "V scale", "W scale", "J", "ΔJ"), rows,
              units=("", "1", "1", "", "%"), **_cond_params(cond))
    ctx.meta["op_label"] = lm.label


@kind("twin.lqg", plant="twin-rotor", uses_fmu=True, cost=7.0,
      criteria={"completes": CL_CRITERIA["completes"],
                "lqg_costlier": {"op": ">", "threshold": 0.0, "unit": "%", "description":
                                 "J of the nominal LQG relative to the LQR on the true state, same noise and horizon"},
                "ratio_only": {"op": "<=", "threshold": 1e-6, "unit": "1", "description":
                               "max relative change of L when W and V are scaled by the same factor"}},
      defaults=CL_DEFAULTS | KF_DEFAULTS | {"vw_changes_pct": [-50.0, 50.0, 100.0, 200.0]})
def lqg(ctx: Context) -> None:
    """Guide §3.2 item 9: LQG against LQR (J compared), with V and W changed by -50/+50/+100/+200 %."""
    from labsuite.control.design import kalman
    from labsuite.experiments.library.twin_sim import record_completion

    P = ctx.params
    lm, Q, R, V, W, K = _lqg_setup(ctx)
    seed = int(P["noise_seed"])
    # the LQR also without noise: the run of guide 3.2.7's base design (Q x 1, R x 1), same J
    runs = [("lqr_noiseless", closed_loop_run(lm, P, K=K, seed=ctx.spec.seed)),
            ("lqr", closed_loop_run(lm, P, K=K, W=W, V=V, seed=seed))]
    kf0 = kalman(lm.A, lm.C, lm.G, W, V)
    runs.append(("lqg_nominal", closed_loop_run(lm, P, K=K, L=kf0.L, W=W, V=V, controller="lqg", seed=seed)))
    gain_rel = {}
    for pct in P["vw_changes_pct"]:
        f = 1.0 + pct / 100.0
        for which, (Wd, Vd) in (("V", (W, f * V)), ("W", (f * W, V)), ("VW", (f * W, f * V))):
            d = kalman(lm.A, lm.C, lm.G, Wd, Vd)
            gain_rel[(which, pct)] = float(np.linalg.norm(d.L - kf0.L) / np.linalg.norm(kf0.L))
            if which == "VW":
                continue  # same L as nominal (only W/V matters): recorded, not re-simulated
            runs.append((f"lqg_{which}{pct:+g}", closed_loop_run(lm, P, K=K, L=d.L, W=W, V=V, controller="lqg",
                                                                 seed=seed)))
    trajs = dict(zip([r[0] for r in runs], ctx.map(run_point, [(ctx.spec, r, "spec") for _, r in runs]),
                     strict=True))
    cond = J_conditions(ctx, noise=True)
    J = {k: J_of(tr, lm, Q, R, cond["J_horizon_s"]) for k, tr in trajs.items()}
    for k, v in J.items():
        ctx.number(f"{k}.J", v)
        ctx.number(f"{k}.stable", trajs[k].status == "ok")
        record_completion(ctx, k, trajs[k], float(P["t_final_s"]))
    require_stable(trajs, ["lqr", "lqg_nominal"], what="LQG against LQR")
    pct_lqg = pct_change(J["lqg_nominal"], J["lqr"])
    ctx.number("lqg_vs_lqr_pct", pct_lqg)
    costlier = ctx.verdict("lqg_costlier", "lqg_costlier", pct_lqg)
    ctx.finding("lqg.vs_lqr" if costlier else "lqg.not_costlier", pct=pct_lqg, J_lqr=J["lqr"],
                J_lqg=J["lqg_nominal"], lqg_costlier=costlier, verdict="lqg_costlier", **_cond_params(cond))
    ctx.finding("lqg.noise_cost", J_lqr=J["lqr"], J_noiseless=J["lqr_noiseless"],
                pct=pct_change(J["lqr"], J["lqr_noiseless"]), **_cond_params(cond))
    ctx.number("lqr_noise_vs_noiseless_pct", pct_change(J["lqr"], J["lqr_noiseless"]))
    rows = [("LQR (true state, no noise)", "", "", "no", round(J["lqr_noiseless"], 6),
             round(pct_change(J["lqr_noiseless"], J["lqr"]), 3)),
            ("LQR (true state)", "", "", "yes", round(J["lqr"], 6), 0.0),
            ("LQG nominal", 0.0, 0.0, "yes", round(J["lqg_nominal"], 6), round(pct_lqg, 3))]
    for pct in P["vw_changes_pct"]:
        for which in ("V", "W"):
            key = f"lqg_{which}{pct:+g}"
            rows.append((f"LQG {which} {pct:+g} %", pct if which == "V" else 0.0, pct if which == "W" else 0.0,
                         "yes", round(J[key], 6), round(pct_change(J[key], J["lqr"]), 3)))
            ctx.number(f"{key}.L_rel_change", gain_rel[(which, pct)])
        ctx.number(f"lqg_VW{pct:+g}.L_rel_change", gain_rel[("VW", pct)])
    ctx.table("J", "tab.lqg.J", ("controller", "ΔV", "ΔW", "noise", "J", "J vs LQR"), rows,
              units=("", "%", "%", "", "", "%"), **_cond_params(cond))
    worst = max(gain_rel[("VW", p)] for p in P["vw_changes_pct"])
    only = ctx.verdict("ratio_only", "ratio_only", worst)
    ctx.finding("lqg.common_scaling_same_gain", max_rel_change=worst, ratio_only=only, verdict="ratio_only")
    span_V = [J[f"lqg_V{p:+g}"] for p in P["vw_changes_pct"]]
    span_W = [J[f"lqg_W{p:+g}"] for p in P["vw_changes_pct"]]
    for which, span in (("V", span_V), ("W", span_W)):
        lo, hi = pct_change(min(span), J["lqg_nominal"]), pct_change(max(span), J["lqg_nominal"])
        ctx.number(f"J_range_{which}.min_pct", lo)
        ctx.number(f"J_range_{which}.max_pct", hi)
        ctx.finding(f"lqg.J_range_{which}", min_pct=lo, max_pct=hi)
    a, b = trajs["lqr"], trajs["lqg_nominal"]
    ctx.figure("lqg_vs_lqr", "fig.lqg.vs_lqr", [
        panel([line(a.t_s, a.state("phi"), "φ LQR"), line(b.t_s, b.state("phi"), "φ LQG", "--")], "t [s]",
              "φ [rad]"),
        panel([line(a.t_s, a.state("theta"), "θ LQR"), line(b.t_s, b.state("theta"), "θ LQG", "--")], "t [s]",
              "θ [rad]"),
        panel([line(a.t_s, a.control("v_phi"), "v_φ LQR"), line(b.t_s, b.control("v_phi"), "v_φ LQG", "--")],
              "t [s]", "v_φ [V]"),
    ], ncols=2)
    short = ["LQR₀", "LQR", "LQG", *[f"{w}{p:+g}" for p in P["vw_changes_pct"] for w in ("V", "W")]]
    ctx.figure("J_bars", "fig.lqg.J_bars", [
        panel([line(np.arange(len(rows)), [r[4] for r in rows], "J")], "ΔV, ΔW [%]", "J", kind="bar",
              categories=tuple(short))], **_cond_params(cond))
    ctx.meta["op_label"] = lm.label
