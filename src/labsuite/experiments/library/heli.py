"""The paper's section 4 on the 3-DOF helicopter (items 1-3).

1. the rebuilt linear model (27)-(28) and the augmented system (13)-(19),
2. the LMI (14) of Proposition 1 at sigma = 0.30, h = 0.01: feasibility, K0, K1, mu, T next to the
   paper's values; the mu-minimizing design; the (sigma, h) feasibility map,
3. nonlinear simulation of the delayed PI law without and with the frequency-sweep disturbance,
   ||x(t)|| against the bound (18), with the designed and with the paper's printed gains.
"""

from __future__ import annotations

import numpy as np

from labsuite.experiments.context import Context, line, panel
from labsuite.experiments.library._common import matrix_rows
from labsuite.experiments.registry import kind


def augmented(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Â = [[A, 0], [C, 0]]``, ``B̂ = [[B], [0]]`` of Proposition 1 (integral of the outputs appended)."""
    n, m = B.shape
    p = C.shape[0]
    Ah = np.block([[A, np.zeros((n, p))], [C, np.zeros((p, p))]])
    Bh = np.vstack([B, np.zeros((p, m))])
    return Ah, Bh


def _ctrb_rank(A: np.ndarray, B: np.ndarray) -> tuple[int, float]:
    n = A.shape[0]
    blocks = [B]
    for _ in range(n - 1):
        blocks.append(A @ blocks[-1])
    M = np.hstack(blocks)
    s = np.linalg.svd(M, compute_uv=False)
    tol = max(M.shape) * np.finfo(float).eps * s[0]
    return int(np.sum(s > tol)), float(s[-1] / s[0]) if s[0] else 0.0


@kind("heli.model", plant="helicopter-3dof", defaults={"eps0_rad": 0.0},
      criteria={"ctrb_full": {"op": "<=", "threshold": 0.0, "unit": "states", "description":
                              "n - numerical rank of [B AB ... A^(n-1)B] of the augmented pair (SVD tolerance "
                              "max(size) eps sigma_max; the 8 x 16 matrix is well conditioned)"},
                "jacobian_matches": {"op": "<=", "threshold": 1e-12, "unit": "1", "description":
                                     "max |Jacobian of the model - matrices written out from (26)|"}})
def model(ctx: Context) -> None:
    """Paper §4 item 1: the rebuilt linear model (27)-(28) and the augmented system (13)-(19)."""
    from labsuite.control.design import linearize
    from labsuite.models.helicopter import coefficients

    plant = ctx.plant()
    lm = linearize(plant, {"eps0_rad": float(ctx.params["eps0_rad"])})
    a, b, c, d = coefficients(plant.parameter_values, plant.variant)
    for k, v in (("a_rad_s2_V", a), ("b_rad_s2", b), ("c_rad_s2_V", c), ("d_rad_s2", d)):
        ctx.number(f"coef.{k}", float(v))
    ctx.number("trim.V_f_V", float(lm.u0[0]))
    ctx.number("trim.V_t_V", float(lm.u0[1]))
    # Second derivation: the Jacobian of (26) written out by hand at x = 0.
    n = lm.A.shape[0]
    A_hand = np.zeros((n, n))
    A_hand[0, 3] = A_hand[1, 4] = A_hand[2, 5] = 1.0
    A_hand[5, 1] = d
    B_hand = np.zeros((n, 2))
    B_hand[3] = [a, a]
    B_hand[4] = [c, -c]
    diff = max(float(np.max(np.abs(A_hand - lm.A))), float(np.max(np.abs(B_hand - lm.B))))
    ctx.number("jacobian_vs_eq26_max_abs_diff", diff)
    ctx.verdict("jacobian_matches", "jacobian_matches", diff)
    Ah, Bh = augmented(lm.A, lm.B, lm.C)
    zn = (*lm.state_names, *[f"int_{y}" for y in lm.output_names])
    ctx.table("A", "tab.heli.A", ("", *lm.state_names), matrix_rows(lm.A, lm.state_names, lm.state_names))
    ctx.table("B", "tab.heli.B", ("", *lm.control_names), matrix_rows(lm.B, lm.state_names, lm.control_names))
    ctx.table("C", "tab.heli.C", ("", *lm.state_names), matrix_rows(lm.C, lm.output_names, lm.state_names))
    ctx.table("A_hat", "tab.heli.A_hat", ("", *zn), matrix_rows(Ah, zn, zn))
    ctx.table("B_hat", "tab.heli.B_hat", ("", *lm.control_names), matrix_rows(Bh, zn, lm.control_names))
    r, ratio = _ctrb_rank(lm.A, lm.B)
    rh, ratio_h = _ctrb_rank(Ah, Bh)
    ctx.number("rank_ctrb_A_B", r)
    ctx.number("rank_ctrb_Ahat_Bhat", rh)
    ctx.number("n_states", n)
    ctx.number("n_augmented", Ah.shape[0])
    ctx.number("ctrb_sv_ratio_Ahat_Bhat", ratio_h)
    ctx.number("ctrb_sv_ratio_A_B", ratio)
    eig = np.linalg.eigvals(Ah)
    ctx.number("Ahat_max_real_1_s", float(np.max(eig.real)))
    full = ctx.verdict("augmented.ctrb_full", "ctrb_full", float(Ah.shape[0] - rh))
    ctx.finding("heli.augmented_controllable" if full else "heli.augmented_not_controllable",
                rank=rh, n=Ah.shape[0], outputs=",".join(lm.output_names), ctrb_full=full, sv_ratio=ratio_h,
                verdict="augmented.ctrb_full")
    ctx.finding("heli.open_loop_integrators", n_zero_eigs=int(np.sum(np.abs(eig) < 1e-9)), n=Ah.shape[0])
    ctx.meta["outputs"] = list(lm.output_names)
    ctx.meta["variant"] = dict(plant.variant)


SWEEP_DEFAULTS = {"G": 0.003, "T_rec_s": 500.0, "omega_min_rad_s": 0.3, "omega_max_rad_s": 12.0, "q1": 4.0,
                  "q2": 0.0187}


def _gamma(P, *, t_final_s: float, dt_s: float) -> tuple[float, float]:
    """(gamma of the disturbance actually applied, gamma as the paper states it = G)."""
    from labsuite.control.design.delay_lmi import disturbance_gamma, sweep_disturbance

    t = np.arange(0.0, t_final_s + dt_s / 2, dt_s)
    sw = {k: float(P[k]) for k in ("T_rec_s", "omega_min_rad_s", "omega_max_rad_s", "q1", "q2")}
    eta = sweep_disturbance(t, G=float(P["G"]), **sw)
    n_aug = 8
    eta_hat = np.zeros((t.size, n_aug))
    eta_hat[:, 3:6] = eta[:, None]  # eta_1 = eta_2 = eta_3 on the three accelerations, 0 on the integrals
    return disturbance_gamma(eta_hat), float(P["G"])


LMI_CRITERIA = {
    "feasible": {"op": "<", "threshold": 0.0, "unit": "1", "description":
                 "largest eigenvalue of M(Q0, Q1) + 2 sigma N(Q0) of LMI (14), re-computed in numpy"},
    "K1_zero": {"op": "<=", "threshold": 1e-6, "unit": "1", "description":
                "max |K1| / max |K0| of the design (delayed gain negligible against the direct gain)"},
    "mu_independent_of_h": {"op": "<=", "threshold": 1e-3, "unit": "1", "description":
                            "largest relative spread (max - min) / min of the map's mu over h at a fixed sigma"},
    "unique_best": {"op": ">", "threshold": 1e-3, "unit": "1", "description":
                    "relative margin of the smallest mu of the map over the next smallest (at another grid point)"},
    "unique_best_sigma": {"op": ">", "threshold": 1e-3, "unit": "1", "description":
                          "relative margin of the smallest per-sigma mu of the map over the next sigma's"},
}


def _settling_inputs(stab, gamma: float, phi_norm: float, T_target_s: float) -> tuple[float, float]:
    """What T = T_target_s would need with this certificate: (margin of mu above its bound at this
    ||phi||_h, ||phi||_h at a 1 % margin). From (17): T = ln(c2) / sigma."""
    lm, lM, sig = stab.lam_min_P, stab.lam_max_P, stab.sigma
    alpha = float(np.sqrt(lm * (lM + stab.h_s * stab.lam_max_Q)))
    mb = stab.mu_bound(gamma)
    e = float(np.exp(sig * T_target_s))
    num = sig * alpha * phi_norm - gamma * lM
    mu_needed = (num / e + gamma * lM) / (sig * lm)
    phi_needed = (e * (sig * 1.01 * mb * lm - gamma * lM) + gamma * lM) / (sig * alpha)
    return float(mu_needed / mb - 1.0), float(phi_needed)


@kind("heli.lmi", plant="helicopter-3dof", cost=3.0, criteria=LMI_CRITERIA,
      defaults=SWEEP_DEFAULTS | {"sigma": 0.30, "h_s": 0.01, "gamma_source": "applied", "mu_margin": 0.01,
                                 "x_init": [0.2, 0.0, 0.3, 0.0, 0.0, 0.0],
                                 "map_sigmas": [0.1, 0.2, 0.3, 0.5, 0.8, 1.2],
                                 "map_hs_s": [0.005, 0.01, 0.05, 0.1, 0.2, 0.5]})
def lmi(ctx: Context) -> None:
    """Paper §4 item 2: LMI (14) at sigma = 0.30, h = 0.01 with gamma from the applied disturbance; K0, K1,
    mu, T next to the paper's values; the mu-minimizing design; the (sigma, h) map."""
    from labsuite.control.design import linearize
    from labsuite.control.design.delay_lmi import lmi_map, minimize_mu, proposition1, verify_gains
    from labsuite.errors import InputError
    from labsuite.models.helicopter import PAPER_K0, PAPER_K1, PAPER_RESULTS

    P = ctx.params
    plant = ctx.plant()
    lm = linearize(plant)
    sigma, h = float(P["sigma"]), float(P["h_s"])
    g_applied, g_paper = _gamma(P, t_final_s=float(P["T_rec_s"]), dt_s=0.01)
    problems = []
    if P["gamma_source"] not in ("applied", "paper"):
        problems.append(f"params.gamma_source = {P['gamma_source']!r}: expected 'applied' or 'paper'")
    if not float(P["mu_margin"]) > 0:
        problems.append(f"params.mu_margin = {P['mu_margin']!r}: expected > 0 (mu must exceed its bound (16))")
    x_init = np.asarray(P["x_init"], float)
    if x_init.shape != (lm.n_states,):
        problems.append(f"params.x_init: {x_init.size} entries, expected {lm.n_states} ({', '.join(lm.state_names)})")
    if problems:
        raise InputError(problems)
    # ONE gamma for the whole chapter: by default the bound (16)-(18) need, sup_t ||eta_hat(t)|| of the
    # disturbance actually applied (eta_1 = eta_2 = eta_3 = G sin(...): sqrt(3) G); "paper" uses G itself.
    gamma = g_applied if P["gamma_source"] == "applied" else g_paper
    margin = float(P["mu_margin"])
    ctx.number("gamma_applied", g_applied)
    ctx.number("gamma_paper", g_paper)
    ctx.number("gamma_used", gamma)
    ctx.number("gamma_bound", gamma)
    ctx.number("mu_margin", margin)
    # ||phi||_h = max over [-h, 0] of ||z(theta)||: the initial function is constant, x(theta) = x_init, and the
    # integrals of y start at 0, so it is the norm of [x_init, 0, 0].
    phi_norm = float(np.linalg.norm(np.r_[x_init, np.zeros(len(lm.output_names))]))
    ctx.number("phi_norm", phi_norm)
    zn = (*lm.state_names, *[f"int_{y}" for y in lm.output_names])
    designs = {"feasibility": proposition1(lm.A, lm.B, lm.C, h, sigma),
               "min_mu": minimize_mu(lm.A, lm.B, lm.C, h, sigma)}
    dmu = designs["min_mu"]
    mb = dmu.stability.mu_bound(gamma)
    T = dmu.stability.settling_time_s(gamma, phi_norm, (1.0 + margin) * mb)
    # the chapter's mu and T: the mu-minimizing design with the one gamma
    ctx.number("sigma", sigma)
    ctx.number("h_s", h)
    ctx.number("mu", mb)
    ctx.number("T_s", T)
    ctx.number("G_j", float(P["G"]))
    ctx.number("T_rec_s", float(P["T_rec_s"]))
    ctx.number("omega_min_rad_s", float(P["omega_min_rad_s"]))
    ctx.number("omega_max_rad_s", float(P["omega_max_rad_s"]))
    ctx.number("q1", float(P["q1"]))
    ctx.number("q2", float(P["q2"]))
    rows = []
    for label, d in designs.items():
        mbl = d.stability.mu_bound(gamma)
        Tl = d.stability.settling_time_s(gamma, phi_norm, (1.0 + margin) * mbl)
        ctx.verdict(f"{label}.feasible", "feasible", d.certificate.lmi_max_eig)
        ctx.number(f"{label}.lmi_max_eig", d.certificate.lmi_max_eig)
        ctx.number(f"{label}.solver_status", d.certificate.status)
        ctx.number(f"{label}.kappa_Q0", d.kappa)
        ctx.number(f"{label}.mu", mbl)
        ctx.number(f"{label}.mu_paper_gamma", d.stability.mu_bound(g_paper))
        ctx.number(f"{label}.T_s", Tl)
        ctx.number(f"{label}.c1", d.stability.c1(gamma))
        ctx.number(f"{label}.K0_max_abs_diff_paper", float(np.max(np.abs(d.K0 - PAPER_K0))))
        ctx.number(f"{label}.K1_max_abs_diff_paper", float(np.max(np.abs(d.K1 - PAPER_K1))))
        ctx.number(f"{label}.K1_max_abs", float(np.max(np.abs(d.K1))))
        ctx.number(f"{label}.Y1_max_abs", float(np.max(np.abs(d.Y1))))
        ctx.verdict(f"{label}.K1_zero", "K1_zero", float(np.max(np.abs(d.K1)) / np.max(np.abs(d.K0))))
        ctx.table(f"K0_{label}", "tab.heli.K0", ("", *zn),
                  [(c, *[float(f"{v:.4g}") for v in d.K0[i]]) for i, c in enumerate(lm.control_names)],
                  design=label)
        ctx.table(f"K1_{label}", "tab.heli.K1", ("", *zn),
                  [(c, *[float(f"{v:.4g}") for v in d.K1[i]]) for i, c in enumerate(lm.control_names)],
                  design=label)
        rows.append((label, bool(d.certificate.valid), round(d.kappa, 4), round(mbl, 4), round(Tl, 3)))
    ver = verify_gains(lm.A, lm.B, lm.C, PAPER_K0, PAPER_K1, h, sigma)
    ctx.number("paper_gains.lmi_certified", ver.lmi is not None)
    ctx.number("paper_gains.spectral_abscissa_1_s", float(ver.spectrum.abscissa))
    ctx.number("paper_gains.delay_free_abscissa_1_s", ver.delay_free_abscissa)
    ctx.number("paper_gains.K1_rel", float(np.max(np.abs(PAPER_K1)) / np.max(np.abs(PAPER_K0))))
    if ver.lmi is not None:
        mbp = ver.lmi.stability.mu_bound(gamma)
        ctx.number("paper_gains.mu", mbp)
        ctx.number("paper_gains.T_s", ver.lmi.stability.settling_time_s(gamma, phi_norm, (1.0 + margin) * mbp))
        rows.append(("paper gains (Theorem 1)", True, None, round(mbp, 4), round(ctx.numbers["paper_gains.T_s"], 3)))
    rows.append(("paper (printed)", True, None, PAPER_RESULTS["mu"], PAPER_RESULTS["T_s"]))
    ctx.table("summary", "tab.heli.lmi_summary", ("design", "feasible", "κ(Q0)", "μ", "T"), rows,
              units=("", "", "1", "1", "s"), sigma=sigma, h_s=h, gamma=gamma, phi_norm=phi_norm,
              mu_margin_pct=100 * margin)
    ctx.table("K0_paper", "tab.heli.K0", ("", *zn),
              [(c, *[float(v) for v in PAPER_K0[i]]) for i, c in enumerate(lm.control_names)], design="paper")
    feas = ctx.numbers["min_mu.feasible"] and ctx.numbers["feasibility.feasible"]
    ctx.finding("lmi.feasible" if feas else "lmi.infeasible", sigma=sigma, h_s=h, gamma=gamma,
                lmi_max_eig=dmu.certificate.lmi_max_eig, feasible=feas,
                verdicts=["min_mu.feasible", "feasibility.feasible"])
    ctx.number("gamma_applied_over_G", g_applied / g_paper)
    ctx.finding("lmi.gamma_choice", gamma=gamma, gamma_applied=g_applied, gamma_paper=g_paper,
                ratio=g_applied / g_paper, G=float(P["G"]), applied=P["gamma_source"] == "applied")
    mu_pg = dmu.stability.mu_bound(g_paper)
    ctx.number("mu_vs_paper_pct", 100 * (mb - PAPER_RESULTS["mu"]) / PAPER_RESULTS["mu"])
    ctx.number("mu_paper_gamma_vs_paper_pct", 100 * (mu_pg - PAPER_RESULTS["mu"]) / PAPER_RESULTS["mu"])
    ctx.finding("lmi.mu_vs_paper", mu=mb, gamma=gamma, kappa=dmu.kappa, mu_paper=PAPER_RESULTS["mu"],
                pct=ctx.numbers["mu_vs_paper_pct"], mu_paper_gamma=mu_pg, gamma_paper=g_paper,
                pct_paper_gamma=ctx.numbers["mu_paper_gamma_vs_paper_pct"])
    margin_paper, phi_paper = _settling_inputs(dmu.stability, gamma, phi_norm, PAPER_RESULTS["T_s"])
    ctx.number("T_paper.mu_margin_needed", margin_paper)
    ctx.number("T_paper.phi_norm_needed", phi_paper)
    T_pg = dmu.stability.settling_time_s(g_paper, phi_norm, (1.0 + margin) * mu_pg)
    ctx.number("min_mu.T_s_paper_gamma", T_pg)
    ctx.finding("lmi.T_vs_paper", T_s=T, T_paper_s=PAPER_RESULTS["T_s"], phi_norm=phi_norm, mu=mb,
                mu_margin_pct=100 * margin, margin_needed_pct=100 * margin_paper, phi_needed=phi_paper,
                T_paper_gamma_s=T_pg, gamma_paper=g_paper, c1=ctx.numbers["min_mu.c1"], sigma=sigma)
    ctx.finding("lmi.paper_gains_verified" if ver.lmi is not None else "lmi.paper_gains_not_certified",
                abscissa_1_s=float(ver.spectrum.abscissa))
    k1_zero = ctx.numbers["min_mu.K1_zero"] and ctx.numbers["feasibility.K1_zero"]
    ctx.finding("lmi.K1_zero" if k1_zero else "lmi.K1_nonzero",
                K1_rel_min_mu=ctx.numbers["min_mu.K1_zero_value"],
                K1_rel_feasibility=ctx.numbers["feasibility.K1_zero_value"],
                K1_rel_paper=ctx.numbers["paper_gains.K1_rel"], K1_zero=k1_zero,
                verdicts=["min_mu.K1_zero", "feasibility.K1_zero"])
    mp = lmi_map(lm.A, lm.B, lm.C, sigmas=P["map_sigmas"], hs_s=P["map_hs_s"], gamma=gamma)
    ctx.number("map.n_feasible", int(np.sum(mp.feasible)))
    ctx.number("map.n_points", int(mp.feasible.size))
    ctx.number("map.elapsed_s", mp.elapsed_s)
    ctx.figure("map", "fig.heli.lmi_map", [
        # categorical axes: the grid values are not evenly spaced (a value axis would overlap the cells)
        panel([], "h [s]", "σ [1/s]", kind="heatmap", z=np.where(mp.feasible, mp.mu, np.nan),
              categories=(*[f"{v:g}" for v in mp.hs_s], *[f"{v:g}" for v in mp.sigmas]),
              title="μ (blank: infeasible)"),
    ], sigmas=list(map(float, mp.sigmas)), hs_s=list(map(float, mp.hs_s)))
    ctx.table("map", "tab.heli.lmi_map", ("σ \\ h", *[f"{v:g}" for v in mp.hs_s]),
              [(float(s), *[(round(float(v), 4) if f else "infeasible") for v, f in zip(mp.mu[i], mp.feasible[i],
                                                                                        strict=True)])
               for i, s in enumerate(mp.sigmas)], units=("1/s", *["s"] * len(mp.hs_s)), gamma=gamma)
    _map_verdicts(ctx, mp)
    ctx.meta["solver"] = dmu.certificate.solver


def _map_verdicts(ctx: Context, mp) -> None:
    """Whether mu depends on h, and whether the map has a unique best point (or only a best sigma)."""
    mu = np.where(mp.feasible, mp.mu, np.nan)
    spreads = []
    for row in mu:
        r = row[np.isfinite(row)]
        if r.size >= 2:
            spreads.append(float((r.max() - r.min()) / r.min()))
    spread = max(spreads) if spreads else float("nan")
    ctx.number("map.mu_max_rel_spread_over_h", spread)
    indep = ctx.verdict("map.mu_independent_of_h", "mu_independent_of_h", spread)
    flat = np.sort(mu[np.isfinite(mu)])
    if flat.size == 0:
        ctx.finding("lmi.map_infeasible", n=int(mp.feasible.size))
        return
    i_best = np.unravel_index(np.nanargmin(mu), mu.shape)
    gap = float((flat[1] - flat[0]) / flat[0]) if flat.size > 1 else float("inf")
    ctx.number("map.best_mu", float(flat[0]))
    unique = ctx.verdict("map.unique_best", "unique_best", gap)
    per_sigma = np.array([np.nanmin(r) if np.any(np.isfinite(r)) else np.nan for r in mu])
    fs = np.sort(per_sigma[np.isfinite(per_sigma)])
    gap_s = float((fs[1] - fs[0]) / fs[0]) if fs.size > 1 else float("inf")
    unique_s = ctx.verdict("map.unique_best_sigma", "unique_best_sigma", gap_s)
    s_best = float(mp.sigmas[int(np.nanargmin(per_sigma))])
    ctx.number("map.best_sigma", s_best)
    common = {"n_feasible": int(np.sum(mp.feasible)), "n": int(mp.feasible.size), "spread": spread,
              "mu_independent_of_h": indep, "unique_best": unique, "unique_best_sigma": unique_s,
              "verdicts": ["map.mu_independent_of_h", "map.unique_best", "map.unique_best_sigma"]}
    if unique:
        ctx.number("map.best_h_s", float(mp.hs_s[i_best[1]]))
        ctx.finding("lmi.map_best", sigma=float(mp.sigmas[i_best[0]]), h_s=float(mp.hs_s[i_best[1]]),
                    mu=float(flat[0]), gap=gap, **common)
    else:
        ctx.finding("lmi.map_no_unique_best", sigma=s_best, mu=float(flat[0]), gap=gap, gap_sigma=gap_s, **common)


@kind("heli.sim", plant="helicopter-3dof", uses_fmu=True, cost=5.0,
      criteria={"bound_holds": {"op": "<=", "threshold": 1.0, "unit": "1", "description":
                                "max over the run of ||z(t)|| / bound (18), where either exceeds norm_floor"},
                "completes": {"op": ">=", "threshold": 0.999, "unit": "1", "description":
                              "fraction of the planned horizon simulated before any divergence bound stopped the run"}},
      defaults=SWEEP_DEFAULTS | {"sigma": 0.30, "h_s": 0.01, "design": "min_mu", "t_final_s": 150.0,
                                 "dt_s": 0.005, "x_init": [0.2, 0.0, 0.3, 0.0, 0.0, 0.0],
                                 "intervals_s": [[10.0, 40.0], [60.0, 90.0], [110.0, 1e9]],
                                 "sweep_T_rec_s": 150.0, "quantize": False, "saturate": True,
                                 "norm_floor": 1e-8})
def sim(ctx: Context) -> None:
    """Paper §4 item 3: nonlinear simulation without and with the frequency-sweep disturbance on
    [t1, t2], [t3, t4], [t5, inf); ||x(t)|| against the bound (18) with a verdict; the same with the
    paper's printed gains."""
    from labsuite.control.design import linearize
    from labsuite.control.design.delay_lmi import minimize_mu, proposition1, verify_gains
    from labsuite.errors import InputError
    from labsuite.experiments.library._sim import HeliRun
    from labsuite.models.helicopter import PAPER_K0, PAPER_K1

    P = ctx.params
    plant = ctx.plant()
    lm = linearize(plant)
    sigma, h = float(P["sigma"]), float(P["h_s"])
    if P["design"] not in ("min_mu", "feasibility"):
        raise InputError(f"params.design = {P['design']!r}: expected 'min_mu' or 'feasibility'")
    d = (minimize_mu if P["design"] == "min_mu" else proposition1)(lm.A, lm.B, lm.C, h, sigma)
    ver = verify_gains(lm.A, lm.B, lm.C, PAPER_K0, PAPER_K1, h, sigma)
    stab = {"designed": d.stability, "paper": ver.lmi.stability if ver.lmi is not None else None}
    gains = {"designed": (d.K0, d.K1), "paper": (PAPER_K0, PAPER_K1)}
    x_init = np.asarray(P["x_init"], float)
    sweep = {"G": float(P["G"]), "T_rec_s": float(P["sweep_T_rec_s"]), "omega_min_rad_s": float(P["omega_min_rad_s"]),
             "omega_max_rad_s": float(P["omega_max_rad_s"]), "q1": float(P["q1"]), "q2": float(P["q2"]),
             "intervals_s": [list(map(float, iv)) for iv in P["intervals_s"]]}
    ci = list(plant.control_indices)
    u_trim = tuple(float(v) for v in plant.default_operating_point().u0[ci])
    cases = []
    for gname, (K0, K1) in gains.items():
        for dist in (False, True):
            cases.append((gname, dist, HeliRun(t_final_s=float(P["t_final_s"]), dt_s=float(P["dt_s"]),
                                               x_init=tuple(x_init), K0=K0, K1=K1, h_s=h, u_trim=u_trim,
                                               sweep=sweep if dist else None, quant=bool(P["quantize"]),
                                               saturate=bool(P["saturate"]), seed=ctx.spec.seed)))
    trajs = ctx.map(_heli_point, [(ctx.spec, run) for _, _, run in cases])
    phi_norm = float(np.linalg.norm(np.r_[x_init, 0.0, 0.0]))
    g_applied = float(np.sqrt(3.0) * float(P["G"]))
    ctx.number("gamma_applied", g_applied)
    ctx.number("phi_norm", phi_norm)
    for (gname, dist, _run), tr in zip(cases, trajs, strict=True):
        tag = f"{gname}.{'sweep' if dist else 'nominal'}"
        z = np.column_stack([tr.x, *[tr.extra[f"int_{o}"] for o in lm.output_names]])
        zn = np.linalg.norm(z, axis=1)
        xn = np.linalg.norm(tr.x, axis=1)
        gamma = g_applied if dist else 0.0
        ctx.number(f"{tag}.stable", tr.status == "ok")
        from labsuite.experiments.library.twin_sim import record_completion

        record_completion(ctx, tag, tr, float(P["t_final_s"]))
        ctx.number(f"{tag}.z_norm_final", float(zn[-1]))
        ctx.number(f"{tag}.z_norm_max_after_30s", float(np.max(zn[tr.t_s >= 30.0])) if tr.t_s[-1] >= 30 else None)
        ctx.number(f"{tag}.u_max_abs_V", float(np.max(np.abs(tr.u))))
        for s in ("eps", "phi", "psi"):
            ctx.number(f"{tag}.{s}_final_rad", float(tr.state(s)[-1]))
        panels = [panel([line(tr.t_s, tr.state(s), s) for s in ("eps", "phi", "psi")], "t [s]", "angle [rad]"),
                  panel([line(tr.t_s, tr.state(s), s) for s in ("deps", "dphi", "dpsi")], "t [s]",
                        "rate [rad/s]"),
                  panel([line(tr.t_s, tr.control(c), c) for c in lm.control_names], "t [s]", "u [V]")]
        st = stab[gname]
        if st is not None:
            bound = st.bound(tr.t_s, gamma, phi_norm)
            # Below norm_floor both curves are numerical noise of the integration (~1e-17): not judged.
            judged = np.maximum(zn, bound) > float(P["norm_floor"])
            r_all = zn / bound
            ratio = float(np.max(r_all[judged])) if np.any(judged) else float("nan")
            t_worst = float(tr.t_s[judged][int(np.argmax(r_all[judged]))]) if np.any(judged) else float("nan")
            ctx.number(f"{tag}.bound_max_ratio", ratio)
            held = ctx.verdict(f"{tag}.bound_holds", "bound_holds", ratio)
            ctx.number(f"{tag}.bound_worst_time_s", t_worst)
            ctx.number(f"{tag}.bound_judged_until_s", float(tr.t_s[judged][-1]) if np.any(judged) else 0.0)
            ctx.number(f"{tag}.bound_held", held)
            ctx.number(f"{tag}.mu_bound", st.mu_bound(gamma))
            ctx.finding("heli.bound_verdict", gains=gname, disturbance=dist, held=held, max_ratio=ratio,
                        mu=st.mu_bound(gamma), bound_holds=held, verdict=f"{tag}.bound_holds", t_worst_s=t_worst)
            panels.append(panel([line(tr.t_s, zn, "‖z(t)‖"), line(tr.t_s, xn, "‖x(t)‖", "--"),
                                 line(tr.t_s, bound, "bound (18)", ":")], "t [s]", "norm [1]", kind="semilogy",
                                hlines=((st.mu_bound(gamma), "μ"),) if gamma > 0 else ()))
        else:
            ctx.finding("heli.no_bound_for_gains", gains=gname)
        ctx.figure(f"{tag}", "fig.heli.sim", panels, ncols=2, gains=gname, disturbance=dist,
                   intervals_s=sweep["intervals_s"] if dist else [])
    ctx.meta["design"] = P["design"]
    # the law the "designed" runs used, at full precision (the report's annex exports it as a controller FMU)
    ctx.meta["delayed_pi_law"] = {"K0": np.asarray(d.K0, float).tolist(), "K1": np.asarray(d.K1, float).tolist(),
                                  "delay_s": h, "sample_time_s": float(P["dt_s"]), "saturate": bool(P["saturate"]),
                                  "u_trim": list(u_trim), "design": P["design"], "sigma_per_s": sigma}


def _heli_point(args):
    from labsuite.experiments.library._sim import run_heli
    from labsuite.experiments.library.twin_sim import plant_for

    spec, run = args
    return run_heli(plant_for(spec), run)
