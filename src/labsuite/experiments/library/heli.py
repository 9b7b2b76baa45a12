"""The paper's section 4 on the 3-DOF helicopter (items 1-3).

1. the rebuilt linear model (27)-(28) and the augmented system (13)-(19),
2. the LMI (14) of Proposition 1 at sigma = 0.30, h = 0.01: feasibility, K0, K1, mu, T next to the
   paper's values; the mu-minimizing design; the (sigma, h) feasibility map,
3. nonlinear simulation of the delayed PI law without and with the frequency-sweep disturbance,
   ||x(t)|| against the bound (18), with the designed and with the paper's printed gains.
"""

from __future__ import annotations

import numpy as np

from labsuite.experiments.context import Context, grid, line, panel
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


@kind("heli.model", plant="helicopter-3dof", defaults={"eps0_rad": 0.0})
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
    ctx.finding("heli.augmented_controllable" if rh == Ah.shape[0] else "heli.augmented_not_controllable",
                rank=rh, n=Ah.shape[0], outputs=",".join(lm.output_names))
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


@kind("heli.lmi", plant="helicopter-3dof", cost=3.0,
      defaults=SWEEP_DEFAULTS | {"sigma": 0.30, "h_s": 0.01, "gamma_source": "applied",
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
    if P["gamma_source"] not in ("applied", "paper"):
        raise InputError(f"params.gamma_source = {P['gamma_source']!r}: expected 'applied' or 'paper'")
    gamma = g_applied if P["gamma_source"] == "applied" else g_paper
    ctx.number("gamma_applied", g_applied)
    ctx.number("gamma_paper", g_paper)
    ctx.number("gamma_used", gamma)
    x_init = np.asarray(P["x_init"], float)
    if x_init.shape != (lm.n_states,):
        raise InputError(f"params.x_init: {x_init.size} entries, expected {lm.n_states} ({', '.join(lm.state_names)})")
    phi_norm = float(np.linalg.norm(np.r_[x_init, np.zeros(len(lm.output_names))]))
    ctx.number("phi_norm", phi_norm)
    zn = (*lm.state_names, *[f"int_{y}" for y in lm.output_names])
    designs = {"feasibility": proposition1(lm.A, lm.B, lm.C, h, sigma),
               "min_mu": minimize_mu(lm.A, lm.B, lm.C, h, sigma)}
    # Like-for-like with the paper's reported values (first, so that these exact keys are found first):
    # the mu-minimizing design with the paper's gamma = G.
    dmu = designs["min_mu"]
    mb_p = dmu.stability.mu_bound(g_paper)
    ctx.number("sigma", sigma)
    ctx.number("h_s", h)
    ctx.number("mu", mb_p)
    ctx.number("T_s", dmu.stability.settling_time_s(g_paper, phi_norm, 1.01 * mb_p))
    ctx.number("G_j", float(P["G"]))
    ctx.number("T_rec_s", float(P["T_rec_s"]))
    ctx.number("omega_min_rad_s", float(P["omega_min_rad_s"]))
    ctx.number("omega_max_rad_s", float(P["omega_max_rad_s"]))
    ctx.number("q1", float(P["q1"]))
    ctx.number("q2", float(P["q2"]))
    ctx.number("gamma_bound", g_applied)
    rows = []
    for label, d in designs.items():
        mb = d.stability.mu_bound(gamma)
        T = d.stability.settling_time_s(gamma, phi_norm, 1.01 * mb)
        ctx.number(f"{label}.feasible", bool(d.certificate.valid))
        ctx.number(f"{label}.lmi_max_eig", d.certificate.lmi_max_eig)
        ctx.number(f"{label}.solver_status", d.certificate.status)
        ctx.number(f"{label}.kappa_Q0", d.kappa)
        ctx.number(f"{label}.mu", mb)
        ctx.number(f"{label}.mu_paper_gamma", d.stability.mu_bound(g_paper))
        ctx.number(f"{label}.T_s", T)
        ctx.number(f"{label}.K0_max_abs_diff_paper", float(np.max(np.abs(d.K0 - PAPER_K0))))
        ctx.number(f"{label}.K1_max_abs_diff_paper", float(np.max(np.abs(d.K1 - PAPER_K1))))
        ctx.table(f"K0_{label}", "tab.heli.K0", ("", *zn),
                  [(c, *[float(f"{v:.4g}") for v in d.K0[i]]) for i, c in enumerate(lm.control_names)],
                  design=label)
        ctx.table(f"K1_{label}", "tab.heli.K1", ("", *zn),
                  [(c, *[float(f"{v:.4g}") for v in d.K1[i]]) for i, c in enumerate(lm.control_names)],
                  design=label)
        rows.append((label, bool(d.certificate.valid), round(d.kappa, 4), round(mb, 4), round(T, 3)))
    ver = verify_gains(lm.A, lm.B, lm.C, PAPER_K0, PAPER_K1, h, sigma)
    ctx.number("paper_gains.lmi_certified", ver.lmi is not None)
    ctx.number("paper_gains.spectral_abscissa_1_s", float(ver.spectrum.abscissa))
    ctx.number("paper_gains.delay_free_abscissa_1_s", ver.delay_free_abscissa)
    if ver.lmi is not None:
        mbp = ver.lmi.stability.mu_bound(gamma)
        ctx.number("paper_gains.mu", mbp)
        ctx.number("paper_gains.T_s", ver.lmi.stability.settling_time_s(gamma, phi_norm, 1.01 * mbp))
        rows.append(("paper gains (Theorem 1)", True, None, round(mbp, 4), None))
    rows.append(("paper (printed)", True, None, PAPER_RESULTS["mu"], PAPER_RESULTS["T_s"]))
    ctx.table("summary", "tab.heli.lmi_summary", ("design", "feasible", "κ(Q0)", "μ", "T"), rows,
              units=("", "", "1", "1", "s"), sigma=sigma, h_s=h, gamma=gamma)
    ctx.table("K0_paper", "tab.heli.K0", ("", *zn),
              [(c, *[float(v) for v in PAPER_K0[i]]) for i, c in enumerate(lm.control_names)], design="paper")
    ctx.finding("lmi.feasible", sigma=sigma, h_s=h, gamma=gamma)
    ctx.finding("lmi.mu_vs_paper", mu=dmu.stability.mu_bound(g_paper), mu_paper=PAPER_RESULTS["mu"],
                pct=100 * (dmu.stability.mu_bound(g_paper) - PAPER_RESULTS["mu"]) / PAPER_RESULTS["mu"])
    ctx.finding("lmi.gamma_applied_vs_paper", gamma_applied=g_applied, gamma_paper=g_paper,
                ratio=g_applied / g_paper)
    ctx.finding("lmi.paper_gains_verified" if ver.lmi is not None else "lmi.paper_gains_not_certified",
                abscissa_1_s=float(ver.spectrum.abscissa))
    mp = lmi_map(lm.A, lm.B, lm.C, sigmas=P["map_sigmas"], hs_s=P["map_hs_s"], gamma=gamma)
    ctx.number("map.n_feasible", int(np.sum(mp.feasible)))
    ctx.number("map.n_points", int(mp.feasible.size))
    ctx.number("map.elapsed_s", mp.elapsed_s)
    ctx.figure("map", "fig.heli.lmi_map", [
        panel([grid(np.log10(mp.hs_s), mp.sigmas)], "log10(h / 1 s) [1]", "σ [1/s]", kind="heatmap",
              z=np.where(mp.feasible, mp.mu, np.nan), title="μ (blank: infeasible)"),
    ], sigmas=list(map(float, mp.sigmas)), hs_s=list(map(float, mp.hs_s)))
    ctx.table("map", "tab.heli.lmi_map", ("σ \\ h", *[f"{v:g}" for v in mp.hs_s]),
              [(float(s), *[(round(float(v), 4) if f else "infeasible") for v, f in zip(mp.mu[i], mp.feasible[i],
                                                                                        strict=True)])
               for i, s in enumerate(mp.sigmas)], units=("1/s", *["s"] * len(mp.hs_s)))
    i_best = np.unravel_index(np.nanargmin(np.where(mp.feasible, mp.mu, np.nan)), mp.mu.shape)
    ctx.finding("lmi.map_best", sigma=float(mp.sigmas[i_best[0]]), h_s=float(mp.hs_s[i_best[1]]),
                mu=float(mp.mu[i_best]), n_feasible=int(np.sum(mp.feasible)), n=int(mp.feasible.size))
    ctx.meta["solver"] = dmu.certificate.solver


@kind("heli.sim", plant="helicopter-3dof", uses_fmu=True, cost=5.0,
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
            held = bool(ratio <= 1.0)
            ctx.number(f"{tag}.bound_max_ratio", ratio)
            ctx.number(f"{tag}.bound_worst_time_s", t_worst)
            ctx.number(f"{tag}.bound_judged_until_s", float(tr.t_s[judged][-1]) if np.any(judged) else 0.0)
            ctx.number(f"{tag}.bound_held", held)
            ctx.number(f"{tag}.mu_bound", st.mu_bound(gamma))
            ctx.finding("heli.bound_verdict", gains=gname, disturbance=dist, held=held, max_ratio=ratio,
                        mu=st.mu_bound(gamma))
            panels.append(panel([line(tr.t_s, zn, "‖z(t)‖"), line(tr.t_s, xn, "‖x(t)‖", "--"),
                                 line(tr.t_s, bound, "bound (18)", ":")], "t [s]", "norm [1]", kind="semilogy",
                                hlines=((st.mu_bound(gamma), "μ"),) if gamma > 0 else ()))
        else:
            ctx.finding("heli.no_bound_for_gains", gains=gname)
        ctx.figure(f"{tag}", "fig.heli.sim", panels, ncols=2, gains=gname, disturbance=dist,
                   intervals_s=sweep["intervals_s"] if dist else [])
    ctx.meta["design"] = P["design"]


def _heli_point(args):
    from labsuite.experiments.library._sim import run_heli
    from labsuite.experiments.library.twin_sim import plant_for

    spec, run = args
    return run_heli(plant_for(spec), run)
