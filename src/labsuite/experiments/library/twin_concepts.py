"""Structure and concepts on this lab's Twin Rotor model (guide §3.2 item 5 and §3.1).

Nothing here simulates: the numbers come from the design layer on the actual linearizations and
the actual LQR/Kalman designs of the closed-loop experiments (same default weights).
"""

from __future__ import annotations

import numpy as np

from labsuite.experiments.context import Context, grid, line, panel
from labsuite.experiments.library._common import diag_matrix, twin_op_kwargs
from labsuite.experiments.library.twin_control import CL_DEFAULTS, KF_DEFAULTS
from labsuite.experiments.registry import kind

#: Criteria of the structure tests (guide 3.2.5 and 3.1); each rank statement names its test and tolerance.
STRUCTURE_CRITERIA = {
    "kalman_rank_full": {"op": "<=", "threshold": 0.0, "unit": "states", "description":
                         "n - numerical rank of the raw Kalman matrix of the unscaled model (SVD tolerance "
                         "max(size) eps sigma_max)"},
    "pbh_full": {"op": "<=", "threshold": 0.0, "unit": "modes", "description":
                 "modes failing the PBH test sigma_min([A - lambda I, B]) > 1e-9 ||[A, B]|| (resp. [A - lambda I; C]) "
                 "on the balanced model"},
    "stabilizable": {"op": "<=", "threshold": 0.0, "unit": "modes", "description":
                     "uncontrollable PBH modes with Re lambda >= 0"},
    "detectable": {"op": "<=", "threshold": 0.0, "unit": "modes", "description":
                   "unobservable PBH modes with Re lambda >= 0"},
    "mode_stable": {"op": "<", "threshold": 0.0, "unit": "1/s", "description": "real part of the mode's eigenvalue"},
    "input_effective": {"op": ">=", "threshold": 1e-6, "unit": "1", "description":
                        "largest Hankel singular value of the input's channel relative to the strongest input"},
}


def structure_verdicts(ctx: Context, prefix: str, rep, label: str) -> dict[str, bool]:
    """The rank statements of one linearization as verdicts, one finding per test family that names which test
    each number comes from and reconciles them (raw Kalman rank with its tolerance against the scaled PBH test).
    """
    out: dict[str, bool] = {}
    for test, raw, scaled, bad, verdict_name in (
            ("ctrb", rep.kalman_ctrb, rep.scaled_ctrb, rep.uncontrollable_modes, "stabilizable"),
            ("obsv", rep.kalman_obsv, rep.scaled_obsv, rep.unobservable_modes, "detectable")):
        k_full = ctx.verdict(f"{prefix}.{test}.kalman_rank_full", "kalman_rank_full", float(raw.n - raw.rank))
        p_full = ctx.verdict(f"{prefix}.{test}.pbh_full", "pbh_full", float(len(bad)))
        n_unstable = sum(not m.stable for m in bad)
        ok = ctx.verdict(f"{prefix}.{verdict_name}", verdict_name, float(n_unstable))
        out[test] = p_full
        out[verdict_name] = ok
        ctx.number(f"{prefix}.{test}.kalman_tol", float(raw.tol))
        ctx.number(f"{prefix}.n_modes", len(rep.modes))
        ctx.number(f"{prefix}.{test}.kalman_cond", float(raw.condition) if np.isfinite(raw.condition) else None)
        ctx.finding("structure.rank_tests", test=test, label=label, n=raw.n, kalman_rank=raw.rank,
                    kalman_tol=float(raw.tol), kalman_cond=float(raw.condition) if np.isfinite(raw.condition)
                    else None, cond_infinite=not np.isfinite(raw.condition), scaled_rank=scaled.rank,
                    scaled_rank_full=scaled.rank == raw.n,
                    n_modes=len(rep.modes), n_fail=len(bad),
                    kalman_rank_full=k_full, pbh_full=p_full, **{verdict_name: ok}, property_ok=ok,
                    n_unstable=n_unstable,
                    ill_conditioned=bool(not np.isfinite(raw.condition) or raw.condition > 1.0 / np.finfo(float).eps),
                    verdicts=[f"{prefix}.{test}.kalman_rank_full", f"{prefix}.{test}.pbh_full",
                              f"{prefix}.{verdict_name}"])
        for i, m in enumerate(bad):
            key = f"{prefix}.{test}.mode{i}.stable"
            st = ctx.verdict(key, "mode_stable", float(m.eigenvalue.real))
            structural = m.structural_ctrb if test == "ctrb" else m.structural_obsv
            ctx.finding(f"structure.un{test}_mode", eigenvalue=[m.eigenvalue.real, m.eigenvalue.imag],
                        states=list(m.states), pbh=m.pbh_ctrb if test == "ctrb" else m.pbh_obsv, stable=st,
                        structural=not structural, verdict=key)
    return out


def _structure_numbers(ctx: Context, prefix: str, rep) -> None:
    ctx.number(f"{prefix}.kalman_ctrb_rank", rep.kalman_ctrb.rank)
    ctx.number(f"{prefix}.kalman_obsv_rank", rep.kalman_obsv.rank)
    ctx.number(f"{prefix}.scaled_ctrb_rank", rep.scaled_ctrb.rank)
    ctx.number(f"{prefix}.scaled_obsv_rank", rep.scaled_obsv.rank)
    ctx.number(f"{prefix}.controllable", rep.controllable)
    ctx.number(f"{prefix}.observable", rep.observable)
    ctx.number(f"{prefix}.stabilizable", rep.stabilizable)
    ctx.number(f"{prefix}.detectable", rep.detectable)
    ctx.number(f"{prefix}.min_modal_ctrb", rep.min_modal_ctrb)
    ctx.number(f"{prefix}.min_modal_obsv", rep.min_modal_obsv)
    ctx.number(f"{prefix}.gramian_ctrb_cond", rep.gramian_ctrb_cond)
    ctx.number(f"{prefix}.gramian_obsv_cond", rep.gramian_obsv_cond)
    ctx.number(f"{prefix}.n_uncontrollable_modes", len(rep.uncontrollable_modes))
    ctx.number(f"{prefix}.n_unobservable_modes", len(rep.unobservable_modes))
    for k, v in rep.input_effect.items():
        ctx.number(f"{prefix}.input_effect_{k}", float(v))


def _modes_table(ctx: Context, key: str, rep, label: str) -> None:
    rows = []
    for m in rep.modes:
        rows.append((float(f"{m.eigenvalue.real:.6g}"), float(f"{m.eigenvalue.imag:.6g}"), m.multiplicity,
                     ",".join(m.states), float(f"{m.pbh_ctrb:.3g}"), float(f"{m.pbh_obsv:.3g}"),
                     "yes" if m.controllable else "no", "yes" if m.observable else "no"))
    ctx.table(key, "tab.structure.modes", ("Re λ", "Im λ", "mult.", "states", "PBH ctrb", "PBH obsv",
                                           "controllable", "observable"), rows,
              units=("1/s", "rad/s", "", "", "1", "1", "", ""), label=label)


def _pbh_dims(rep) -> dict[str, int]:
    """(co, c_no, nc_o, nc_no) dimensions counted from the PBH verdicts of the modes."""
    dims = {"co": 0, "c_no": 0, "nc_o": 0, "nc_no": 0}
    for m in rep.modes:
        key = {(True, True): "co", (True, False): "c_no", (False, True): "nc_o", (False, False): "nc_no"}[
            (m.controllable, m.observable)]
        dims[key] += m.multiplicity
    return dims


def _fmt_eig(z: complex) -> str:
    return f"{z.real:.4g}" if abs(z.imag) < 1e-9 * max(1.0, abs(z)) else f"{z.real:.4g}{z.imag:+.4g}j"


def _kalman_decomposition(ctx: Context, prefix: str, lm, rep, model) -> dict[str, int]:
    """Kalman decomposition of ``lm``: numbers, a table of the four subspaces, the PBH cross-check."""
    from labsuite.control.design.decomposition import PARTS, kalman_decomposition

    kd = kalman_decomposition(lm, input_limits=model.input_limits)
    pbh = _pbh_dims(rep)
    for p in PARTS:
        ctx.number(f"{prefix}.{p}", kd.dims[p])
        ctx.number(f"{prefix}.pbh_{p}", pbh[p])
    ctx.number(f"{prefix}.structure_residual", kd.structure_residual)
    ctx.number(f"{prefix}.T_condition", kd.T_condition)
    ctx.number(f"{prefix}.rtol", kd.rtol)
    rows = [(p, kd.dims[p], ", ".join(kd.dominant_states[p]) or "-",
             ", ".join(_fmt_eig(z) for z in kd.eigenvalues[p]) or "-", pbh[p]) for p in PARTS]
    ctx.table(prefix.replace(".", "_"), "tab.concepts.kalman_decomposition",
              ("part", "dimension", "dominant states", "eigenvalues", "PBH count"), rows,
              units=("", "", "", "1/s", ""), label=lm.label)
    for test, n_st, n_pbh, modes, attr in (
            ("ctrb", kd.dims["nc_o"] + kd.dims["nc_no"], pbh["nc_o"] + pbh["nc_no"], rep.uncontrollable_modes,
             "pbh_ctrb"),
            ("obsv", kd.dims["c_no"] + kd.dims["nc_no"], pbh["c_no"] + pbh["nc_no"], rep.unobservable_modes,
             "pbh_obsv")):
        key = f"{prefix}.{test}.matches_pbh"
        if not ctx.verdict(key, "decomposition_matches_pbh", float(abs(n_st - n_pbh))):
            idx = [getattr(m, attr) for m in modes]
            stable_keys = [f"{prefix}.{test}.mode{i}.stable" for i in range(len(modes))]
            stable = [ctx.verdict(k, "mode_stable", float(m.eigenvalue.real))
                      for k, m in zip(stable_keys, modes, strict=True)]
            ctx.finding("concepts.decomposition_vs_pbh", test=test, label=lm.label, n_staircase=n_st, n_pbh=n_pbh,
                        max_pbh_index=float(max(idx)) if idx else None, rtol=kd.rtol,
                        states=sorted({s for m in modes for s in m.states}), all_stable=all(stable),
                        decomposition_matches_pbh=False, verdicts=[key, *stable_keys])
    return dict(kd.dims)


def _iterate(ctx: Context, model, sw, band: float) -> None:
    """Guide §3.2 item 5, "iterate towards better indicators": grids of the same size centred on the best
    point so far with half the spacing, ``n_iterations`` times (positions within ``iterate_bounds_rad``,
    rates within the first grid's span)."""
    from labsuite.control.design.structure import sweep_structure

    P = ctx.params
    lo, hi = (float(v) for v in P["iterate_bounds_rad"])
    pos, rat = np.asarray(sw.positions, float), np.asarray(sw.rates, float)
    r_lo, r_hi = float(rat.min()), float(rat.max())
    dp = float(np.ptp(pos)) / max(pos.size - 1, 1)
    dr = float(np.ptp(rat)) / max(rat.size - 1, 1)
    best = sw.ranking[0]
    first = best["score"]
    rows = [(0, best[sw.position_name], best[sw.rate_name], best["score"], dp, dr)]
    for it in range(1, int(P["n_iterations"]) + 1):
        dp, dr = dp / 2, dr / 2
        c_p, c_r = best[sw.position_name], best[sw.rate_name]
        new_p = np.unique(np.clip(c_p + dp * (np.arange(pos.size) - (pos.size - 1) / 2), lo, hi))
        new_r = np.unique(np.clip(c_r + dr * (np.arange(rat.size) - (rat.size - 1) / 2), r_lo, r_hi))
        swi = sweep_structure(model, positions=new_p, rates=new_r, bandwidth_rad_s=band)
        if swi.ranking and (swi.ranking[0]["score"] or 0.0) > (best["score"] or 0.0):
            best = swi.ranking[0]
        rows.append((it, best[sw.position_name], best[sw.rate_name], best["score"], dp, dr))
        ctx.number(f"iterate.{it}.phi0_rad", best[sw.position_name])
        ctx.number(f"iterate.{it}.dtheta0_rad_s", best[sw.rate_name])
        ctx.number(f"iterate.{it}.score", best["score"])
    ctx.table("iterations", "tab.structure.iterations", ("iteration", "φ0", "dθ0/dt", "score", "Δφ0", "Δ(dθ0/dt)"),
              rows, units=("", "rad", "rad/s", "1", "rad", "rad/s"))
    ctx.finding("structure.iteration", n_iterations=int(P["n_iterations"]), phi0_rad=best[sw.position_name],
                dtheta0_rad_s=best[sw.rate_name], score=best["score"], score_first=first)


@kind("twin.structure", plant="twin-rotor",
      criteria=STRUCTURE_CRITERIA | {"unique_best": {"op": ">", "threshold": 0.01, "unit": "1", "description":
                                                     "relative margin of the best score of the grid over the "
                                                     "second best"}},
      defaults={"phi0_rad": 0.0, "theta0_rad": 0.0, "dtheta0_rad_s": 0.0,
                "positions_rad": [-0.4, -0.2, 0.0, 0.2, 0.4], "rates_rad_s": [0.0, 0.5, 1.0],
                "bandwidth_rad_s": 100.0, "n_iterations": 2, "iterate_bounds_rad": [-0.8, 0.8]})
def structure(ctx: Context) -> None:
    """Guide §3.2 item 5: controllability/observability with y = [phi, theta]; other points; iterate."""
    from labsuite.control.design import linearize
    from labsuite.control.design.structure import analyze_structure, sweep_structure

    P = ctx.params
    model = ctx.plant()
    lm = linearize(model, twin_op_kwargs(P))
    rep = analyze_structure(lm, input_limits=model.input_limits)
    _structure_numbers(ctx, "op", rep)
    _modes_table(ctx, "modes", rep, lm.label)
    structure_verdicts(ctx, "op", rep, lm.label)
    replaced = ("structure.ctrb_disagree", "structure.obsv_disagree", "structure.unctrb_mode",
                "structure.unobsv_mode", "structure.verdict", "structure.input_ineffective")
    for nm, eff in rep.input_effect.items():
        key = f"op.input_effect.{nm}"
        if not ctx.verdict(key, "input_effective", float(eff)):
            idle = nm == "v_theta" and abs(float(lm.x0[lm.state_index("w_theta")])) <= 1e-9
            ctx.finding("structure.input_ineffective", input=nm, relative_hankel=float(eff), input_effective=False,
                        tail_idle=idle, verdict=key)
    for note in rep.notes:
        if note.key not in replaced:
            ctx.finding(note.key, **dict(note.params))
    band = float(P["bandwidth_rad_s"])
    sw = sweep_structure(model, positions=P["positions_rad"], rates=P["rates_rad_s"], bandwidth_rad_s=band)
    ind = sw.indicators
    gl = grid(sw.rates, sw.positions)
    # Band-limited indices (modes with |lambda| <= band): the all-mode minimum is set by the electrical modes
    # (~1e-11 observability at every point) and does not discriminate between operating points.
    ctx.figure("sweep", "fig.structure.sweep", [
        panel([gl], "dθ0/dt [rad/s]", "φ0 [rad]", kind="heatmap", z=np.asarray(ind["band_modal_ctrb"], float),
              title=f"min modal ctrb, |λ| ≤ {band:g} 1/s [1]"),
        panel([gl], "dθ0/dt [rad/s]", "φ0 [rad]", kind="heatmap", z=np.asarray(ind["band_modal_obsv"], float),
              title=f"min modal obsv, |λ| ≤ {band:g} 1/s [1]"),
    ], ncols=2, positions=list(map(float, sw.positions)), rates=list(map(float, sw.rates)), bandwidth_rad_s=band)
    for k in ("min_modal_obsv", "band_modal_ctrb", "band_modal_obsv"):
        v = np.asarray(ind[k], float)
        v = v[np.isfinite(v) & (v > 0)]
        ctx.number(f"sweep.{k}_decades", float(np.log10(v.max() / v.min())) if v.size else None)
    rows = []
    for r in sw.ranking:
        rows.append((r[sw.position_name], r[sw.rate_name], r["score"], r["band_modal_ctrb"], r["band_modal_obsv"],
                     r["min_modal_obsv"], r["gramian_ctrb_cond"], r["kalman_ctrb_rank"], r["kalman_obsv_rank"]))
    ctx.table("ranking", "tab.structure.ranking", ("φ0", "dθ0/dt", "score", "band modal ctrb", "band modal obsv",
                                                   "min modal obsv (all modes)", "cond Wc", "rank ctrb",
                                                   "rank obsv"), rows,
              units=("rad", "rad/s", "1", "1", "1", "1", "1", "", ""), bandwidth_rad_s=band)
    ctx.number("sweep.n_points", int(sw.positions.size * sw.rates.size))
    ctx.number("sweep.n_failures", len(sw.failures))
    if sw.ranking:
        best = sw.ranking[0]
        ctx.number("best.phi0_rad", best[sw.position_name])
        ctx.number("best.dtheta0_rad_s", best[sw.rate_name])
        ctx.number("best.score", best["score"])
        here = [r for r in sw.ranking if abs(r[sw.position_name] - lm.x0[0]) < 1e-12
                and abs(r[sw.rate_name] - float(P["dtheta0_rad_s"])) < 1e-12]
        second = sw.ranking[1]["score"] if len(sw.ranking) > 1 else 0.0
        margin = (best["score"] - second) / best["score"] if best["score"] else float("nan")
        ctx.number("best.second_score", second)
        unique = ctx.verdict("best.unique", "unique_best", margin)
        on_edge = bool(best[sw.position_name] in (float(np.min(sw.positions)), float(np.max(sw.positions)))
                       or best[sw.rate_name] in (float(np.min(sw.rates)), float(np.max(sw.rates))))
        ctx.number("best.on_grid_edge", on_edge)
        ctx.finding("structure.best_point" if unique else "structure.no_unique_best",
                    phi0_rad=best[sw.position_name], dtheta0_rad_s=best[sw.rate_name], score=best["score"],
                    score_second=second, margin=margin, score_here=here[0]["score"] if here else None,
                    unique_best=unique, on_edge=on_edge, verdict="best.unique")
        _iterate(ctx, model, sw, band)
    ctx.meta["op_label"] = lm.label


@kind("twin.concepts", plant="twin-rotor",
      criteria=STRUCTURE_CRITERIA | {
          "decomposition_matches_pbh": {"op": "<=", "threshold": 0.0, "unit": "states", "description":
                                        "|staircase count - PBH count| of the uncontrollable (unobservable) states"},
          "separation": {"op": "<=", "threshold": 1e-8, "unit": "1", "description":
                         "max relative difference between eig of the LQG loop and eig(A - BK) with eig(A - LC)"},
          "return_difference": {"op": ">=", "threshold": 0.999999, "unit": "1", "description":
                                "min over omega of sigma_min(I + L(j omega)) of the actual LQR at the plant input"},
          "phase_margin": {"op": ">=", "threshold": 60.0, "unit": "deg", "description":
                           "smallest single-loop phase margin of the actual LQR over the inputs"},
          "ltr_recovers": {"op": "<", "threshold": 0.5, "unit": "1", "description":
                           "max relative loop error ||L_LQG - L_LQR|| / ||L_LQR|| up to ltr_band_rad_s at the "
                           "largest q"},
          "ltr_monotone": {"op": "<=", "threshold": 1.000001, "unit": "1", "description":
                           "largest ratio of the loop errors of successive q (<= 1: decreasing)"}},
      defaults=CL_DEFAULTS | KF_DEFAULTS | {"ltr_q": [0.0, 1e1, 1e2, 1e3, 1e4], "ltr_band_rad_s": 10.0,
                                            "n_omega": 400})
def concepts(ctx: Context) -> None:
    """Guide §3.1 on this lab's model: stabilizability, detectability, Kalman decomposition, separation
    principle, LQR gain/phase margins of the actual design and loop-transfer recovery of the actual LQG."""
    from labsuite.control.design import kalman, linearize, lqr
    from labsuite.control.design.cost import lqr_margins
    from labsuite.control.design.structure import analyze_structure
    from labsuite.errors import DesignError

    P = ctx.params
    model = ctx.plant()
    lm = linearize(model, twin_op_kwargs(P))
    rep = analyze_structure(lm, input_limits=model.input_limits)
    _structure_numbers(ctx, "design_op", rep)
    _modes_table(ctx, "modes", rep, lm.label)
    # Kalman decomposition (orthogonal staircases on the scaled model), cross-checked by PBH mode counts.
    dims = _kalman_decomposition(ctx, "kalman_decomposition", lm, rep, model)
    v = structure_verdicts(ctx, "design_op", rep, lm.label)
    ctx.finding("concepts.stabilizable" if v["stabilizable"] else "concepts.not_stabilizable",
                n_uncontrollable=len(rep.uncontrollable_modes), stabilizable=v["stabilizable"],
                verdict="design_op.stabilizable")
    ctx.finding("concepts.detectable" if v["detectable"] else "concepts.not_detectable",
                n_unobservable=len(rep.unobservable_modes), detectable=v["detectable"], verdict="design_op.detectable")
    ctx.finding("concepts.kalman_decomposition", **dims, rtol=ctx.numbers["kalman_decomposition.rtol"])
    # The guide's own point phi0 = 0 for comparison.
    lm0 = linearize(model, twin_op_kwargs(P) | {"phi0_rad": 0.0})
    rep0 = analyze_structure(lm0, input_limits=model.input_limits)
    _structure_numbers(ctx, "hover_op", rep0)
    _kalman_decomposition(ctx, "kalman_decomposition.hover", lm0, rep0, model)
    Q = diag_matrix("Q_diag", P["Q_diag"], lm.n_states)
    R = diag_matrix("R_diag", P["R_diag"], len(lm.control_names))
    V = diag_matrix("V_diag", P["V_diag"], len(lm.output_names))
    W = diag_matrix("W_diag", P["W_diag"], len(lm.disturbance_names))
    d = lqr(lm.A, lm.B, Q, R)
    kf = kalman(lm.A, lm.C, lm.G, W, V)
    # Separation principle: the LQG loop's eigenvalues are those of A - BK and A - LC.
    n = lm.n_states
    Acl = np.block([[lm.A, -lm.B @ d.K], [kf.L @ lm.C, lm.A - lm.B @ d.K - kf.L @ lm.C]])
    eig_cl = np.sort_complex(np.linalg.eigvals(Acl))
    eig_sep = np.sort_complex(np.concatenate([d.poles, kf.poles]))
    sep_err = float(np.max(np.abs(eig_cl - eig_sep)) / max(1.0, float(np.max(np.abs(eig_sep)))))
    ctx.number("separation.max_rel_eig_diff", sep_err)
    sep = ctx.verdict("separation.holds", "separation", sep_err)
    ctx.finding("concepts.separation" if sep else "concepts.separation_fails", max_rel_diff=sep_err, n=2 * n,
                separation=sep, verdict="separation.holds")
    # LQR margins of the actual design.
    mg = lqr_margins(lm.A, lm.B, d.K, input_names=lm.control_names)
    rows = []
    for c in mg.channels:
        ctx.number(f"margins.{c.input}.gain_upper", c.gain_margin_upper)
        ctx.number(f"margins.{c.input}.gain_lower", c.gain_margin_lower)
        ctx.number(f"margins.{c.input}.phase_deg", c.phase_margin_deg)
        ctx.number(f"margins.{c.input}.crossover_rad_s", c.crossover_rad_s)
        rows.append((c.input, c.gain_margin_lower, c.gain_margin_upper, c.phase_margin_deg, c.crossover_rad_s))
    ctx.table("margins", "tab.concepts.lqr_margins", ("input", "GM low", "GM up", "PM", "ω_c"), rows,
              units=("", "1", "1", "deg", "rad/s"))
    ctx.number("margins.min_return_difference", mg.min_return_difference)
    ctx.number("margins.disk_phase_deg", mg.disk_phase_margin_deg)
    ctx.number("margins.disk_gain_low", mg.disk_gain_margin[0])
    ctx.number("margins.disk_gain_up", mg.disk_gain_margin[1])
    pm = min(c.phase_margin_deg for c in mg.channels)
    ctx.number("margins.min_phase_deg", pm)
    rd = ctx.verdict("margins.return_difference", "return_difference", mg.min_return_difference)
    pmv = ctx.verdict("margins.phase_margin", "phase_margin", pm)
    ctx.finding("concepts.lqr_margins", min_phase_deg=pm, min_return_difference=mg.min_return_difference,
                r_is_scalar=bool(np.allclose(R, R[0, 0] * np.eye(R.shape[0]))), return_difference=rd,
                phase_margin=pmv, verdicts=["margins.return_difference", "margins.phase_margin"])
    ctx.figure("return_difference", "fig.concepts.return_difference", [
        panel([line(mg.omega_rad_s, mg.sigma_min, "σ_min(I + L(jω))")], "ω [rad/s]", "σ_min [1]",
              kind="loglog", hlines=((1.0, "1"),))])
    # Loop-transfer recovery (Doyle-Stein): Kalman with W -> W + q^2 B B' (fictitious noise on the inputs).
    w = np.logspace(-2, 3, int(P["n_omega"]))
    I_n = np.eye(n)
    L_lqr = [d.K @ np.linalg.solve(1j * wk * I_n - lm.A, lm.B) for wk in w]
    sig_lqr = np.array([np.linalg.svd(M, compute_uv=False)[0] for M in L_lqr])
    Gx = np.hstack([lm.G, lm.B])
    lines = [line(w, sig_lqr, "LQR", "-")]
    rows = []
    for q in P["ltr_q"]:
        Wx = np.block([[W, np.zeros((W.shape[0], lm.B.shape[1]))],
                       [np.zeros((lm.B.shape[1], W.shape[0])), (q ** 2) * np.eye(lm.B.shape[1])]])
        try:
            kq = kf if q == 0 else kalman(lm.A, lm.C, Gx, Wx, V)
        except DesignError as exc:
            # q^2 B B' so large that G W G' vanishes below round-off: the design layer refuses it
            ctx.number(f"ltr.q{q:g}.design_failed", True)
            ctx.finding("concepts.ltr_limit", q=q, error=str(exc))
            continue
        Ac = lm.A - lm.B @ d.K - kq.L @ lm.C
        err, sig = [], []
        for wk, Ml in zip(w, L_lqr, strict=True):
            Kc = d.K @ np.linalg.solve(1j * wk * I_n - Ac, kq.L)
            Gp = lm.C @ np.linalg.solve(1j * wk * I_n - lm.A, lm.B)
            Lq = Kc @ Gp
            sig.append(np.linalg.svd(Lq, compute_uv=False)[0])
            err.append(np.linalg.svd(Lq - Ml, compute_uv=False)[0] / max(np.linalg.svd(Ml, compute_uv=False)[0],
                                                                         1e-300))
        # recovery over the band up to ltr_band_rad_s (around and below the LQR crossover)
        band = w <= float(P["ltr_band_rad_s"])
        e = float(np.max(np.asarray(err)[band])) if np.any(band) else float("nan")
        ctx.number(f"ltr.q{q:g}.max_rel_loop_error", e)
        ctx.number(f"ltr.q{q:g}.observer_slowest_pole_1_s", float(kq.poles[-1].real))
        rows.append((q, e, float(kq.poles[-1].real)))
        lines.append(line(w, np.asarray(sig), f"LQG q = {q:g}", "--"))
    ctx.table("ltr", "tab.concepts.ltr", ("q", "max ‖L_LQG − L_LQR‖/‖L_LQR‖", "slowest observer pole"), rows,
              units=("", "1", "1/s"))
    ctx.figure("ltr", "fig.concepts.ltr", [panel(lines, "ω [rad/s]", "σ_max(L(jω)) [1]", kind="loglog")])
    errs = [r[1] for r in rows]
    ratios = [b / a for a, b in zip(errs, errs[1:], strict=False) if a > 0]
    worst = max(ratios) if ratios else float("nan")
    ctx.number("ltr.max_error_ratio", worst)
    rec = ctx.verdict("ltr.recovers", "ltr_recovers", errs[-1])
    mono = ctx.verdict("ltr.monotone", "ltr_monotone", worst)
    i_up = int(np.argmax(ratios)) if ratios else 0
    ctx.finding("concepts.ltr", q_first=rows[0][0], err_first=errs[0], q_last=rows[-1][0], err_last=errs[-1],
                band_rad_s=float(P["ltr_band_rad_s"]), monotone=mono, ltr_recovers=rec, ltr_monotone=mono,
                worst_ratio=worst, q_up_from=rows[i_up][0], q_up_to=rows[i_up + 1][0] if ratios else rows[0][0],
                verdicts=["ltr.recovers", "ltr.monotone"])
    ctx.meta["op_label"] = lm.label
