"""``labsuite analyze | lqr | kalman | lmi``: the design layer's subcommands (text or ``--json``)."""

from __future__ import annotations

import json

import numpy as np

from labsuite.errors import InputError

#: Guide §3.2 item 8: measurement noise V (rad^2) and process noise W on the torque equations.
GUIDE_V = {"phi": 8.6e-4, "theta": 3.0e-4}
GUIDE_W = {"tau_d_phi": 1.3e-6, "tau_d_theta": 1.7e-6}


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, complex | np.complexfloating):
        return [float(obj.real), float(obj.imag)]
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def _print_json(data) -> None:
    print(json.dumps(_jsonable(data), indent=2, allow_nan=False))


def _matrix_text(M, rows, cols, *, fmt="{: .4g}") -> str:
    width = max(10, *(len(c) for c in cols))
    head = " " * 12 + "".join(f" {c:>{width}s}" for c in cols)
    lines = [head]
    for r, row in zip(rows, np.atleast_2d(M), strict=True):
        lines.append(f"{r:>12s}" + "".join(f" {fmt.format(v):>{width}s}" for v in row))
    return "\n".join(lines)


def _fmt_z(z) -> str:
    z = complex(z)
    return f"{z.real:.5g}" if abs(z.imag) < 1e-12 else f"{z.real:.5g}{z.imag:+.5g}j"


def _plant_and_point(args):
    from labsuite.control.design.linear import linearize
    from labsuite.control.design.trim import trim_point
    from labsuite.models.commands import parse_assignments, plant_from_args

    model = plant_from_args(args)
    at = parse_assignments(args.at, what="--at")
    tr = trim_point(model, **at)
    return model, tr, linearize(model, tr.op)


def named_diag(items, names, default, what: str, *, positive: bool = False) -> np.ndarray:
    """A diagonal weight from ``NAME=VALUE[,...]`` items by name; unspecified names keep ``default``.

    Parameters
    ----------
    items : sequence of str
        The option's values (``--q-diag phi=200,theta=100``).
    names : sequence of str
        The diagonal's names in order (states, controls, disturbances or outputs).
    default : mapping, float or array_like
        Default by name, one value for all, or the default diagonal (vector or matrix) in ``names`` order.
    what : str
        The option, for the messages.
    positive : bool
        Entries must be > 0 (R, V) instead of >= 0 (Q, W).

    Raises
    ------
    InputError
        Every bad item (see :func:`labsuite.models.commands.parse_assignments`) and every negative (or
        zero, with ``positive``) entry.
    """
    from labsuite.models.commands import parse_assignments

    names = list(names)
    vals = parse_assignments(items, what=what, names=names, value_name="WEIGHT")
    if isinstance(default, dict):
        base = [float(default.get(n, 0.0)) for n in names]
    elif np.ndim(default) == 0:
        base = [float(default)] * len(names)
    else:
        d = np.asarray(default, float)
        base = list(np.diag(d) if d.ndim == 2 else d)
    diag = [vals.get(n, b) for n, b in zip(names, base, strict=True)]
    bound = "> 0" if positive else ">= 0"
    bad = [f"{what} {n}={v:g}: expected a weight {bound}" for n, v in zip(names, diag, strict=True)
           if (v <= 0 if positive else v < 0)]
    if bad:
        raise InputError(bad)
    return np.diag(diag)


def _add_point_args(p) -> None:
    from labsuite.models.commands import add_plant_arguments

    add_plant_arguments(p)
    p.add_argument("--at", action="append", default=[], metavar="NAME=VALUE[,NAME=VALUE...]",
                   help="operating-point keywords (twin-rotor: phi0_rad, theta0_rad, dtheta0_rad_s; "
                        "helicopter-3dof: eps0_rad, psi0_rad, dpsi0_rad_s), inside the rig's range (`labsuite "
                        "model PLANT`) (default: the plant's default point); repeatable")
    p.add_argument("--json", action="store_true", help="machine-readable output (JSON on stdout)")


# -- analyze -------------------------------------------------------------------------------------------------
def _floats(text: str, what: str, *, positive: bool = False) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{what} '{text}': expected comma-separated numbers") from None
    if not vals:
        raise InputError(f"{what}: expected at least one number")
    bad = [v for v in vals if not np.isfinite(v) or (positive and v <= 0)]
    if bad:
        raise InputError(f"{what} '{text}': expected finite numbers{' > 0' if positive else ''}, got "
                         f"{', '.join(map(str, bad))}")
    return vals


def _cmd_sweep(args) -> int:
    from labsuite.control.design.structure import sweep_structure
    from labsuite.models.commands import parse_assignments, plant_from_args

    model = plant_from_args(args)
    sw = sweep_structure(model, positions=_floats(args.sweep_positions_rad, "--sweep-positions-rad"),
                         rates=_floats(args.sweep_rates_rad_s, "--sweep-rates-rad-s"),
                         fixed=parse_assignments(args.at, what="--at") or None)
    if args.json:
        _print_json({"plant": model.name, "sweep": sw.to_dict()})
        return 0
    print(f"operating-point sweep [{model.name}] over {sw.position_name} x {sw.rate_name}, ranked by the "
          "smallest in-band modal controllability/observability index (best first)")
    print(f"  {sw.position_name:>14s} {sw.rate_name:>14s} {'score':>10s} {'ctrb':>10s} {'obsv':>10s} "
          + " ".join(f"{k[7:]:>10s}" for k in sw.indicators if k.startswith("effect_")))
    for r in sw.ranking:
        def g(v):
            return f"{v:10.3g}" if v is not None else f"{'-':>10s}"
        eff = " ".join(g(r[k]) for k in sw.indicators if k.startswith("effect_"))
        print(f"  {r[sw.position_name]:14.4g} {r[sw.rate_name]:14.4g} {g(r['score'])} "
              f"{g(r['band_modal_ctrb'])} {g(r['band_modal_obsv'])} {eff}")
    for f in sw.failures:
        print(f"  no equilibrium: {f}")
    return 0


def _cmd_analyze(args) -> int:
    from labsuite.control.design.linear import symbolic_linearization
    from labsuite.control.design.structure import analyze_structure

    if args.sweep_positions_rad or args.sweep_rates_rad_s:
        if not (args.sweep_positions_rad and args.sweep_rates_rad_s):
            raise InputError("--sweep-positions-rad and --sweep-rates-rad-s must be given together")
        return _cmd_sweep(args)
    from labsuite.control.design.decomposition import PARTS, kalman_decomposition

    model, tr, lm = _plant_and_point(args)
    rep = analyze_structure(lm, input_limits=model.input_limits)
    kd = kalman_decomposition(lm, input_limits=model.input_limits)
    sym = symbolic_linearization(model, tr.op) if args.symbolic else None
    structured = None
    if args.structured:
        from labsuite.control.design.structured import structured_linearization

        structured = structured_linearization(model, tr.op)
    if args.json:
        out = {"plant": model.name, "operating_point": tr.to_dict(model), "linearization": lm.to_dict(),
               "structure": rep.to_dict(), "kalman_decomposition": kd.to_dict()}
        if sym is not None:
            out["symbolic"] = sym.to_dict()
        if structured is not None:
            out["structured"] = structured.to_dict()
        _print_json(out)
        return 0
    print(f"{model.title} [{model.name}]")
    print(f"operating point: {tr.op.label}  (residual {tr.residual:.2e}, Jacobian rank {tr.jacobian_rank} of "
          f"{len(tr.free_names)} unknowns)")
    for n, v, var in zip(model.state_names, tr.op.x0, model.states, strict=True):
        print(f"  x0.{n:10s} = {v: .6g} {var.unit}")
    for n, v, var in zip(model.input_names, tr.op.u0, model.inputs, strict=True):
        print(f"  u0.{n:10s} = {v: .6g} {var.unit}")
    for msg in tr.limit_violations:
        print(f"  warning: {msg}")
    for k in ("A", "B", "G", "C"):
        rows, cols = lm.names(k)
        print(f"\n{k} =\n{_matrix_text(getattr(lm, k), rows, cols)}")
    if sym is not None:
        print("\nsymbolic Jacobian entries at this point (parameters symbolic):")
        for k, entries in sym.entries.items():
            for (r, c), e in entries.items():
                print(f"  {k}[{r}, {c}] = {e}")
    if structured is not None:
        print("\nstructured symbolic linearization (entries through named intermediates; max rel. error vs the "
              f"numeric Jacobian {structured.max_rel_error:.1e}):")
        for q in structured.intermediates:
            print(f"  {q.name} = {q.expr}   [= {q.value:.6g} {q.unit}]")
        for k, entries in structured.entries.items():
            for (r, c), e in entries.items():
                print(f"  {k}[{r}, {c}] = {e}")
    print(f"\nKalman rank tests (tol = max(size) eps sigma_max): ctrb rank {rep.kalman_ctrb.rank}/{lm.n_states} "
          f"(cond {rep.kalman_ctrb.condition:.2e}), obsv rank {rep.kalman_obsv.rank}/{lm.n_states} "
          f"(cond {rep.kalman_obsv.condition:.2e})")
    print("modes (scaled PBH index, modal index; * = fails):")
    for m in rep.modes:
        print(f"  {_fmt_z(m.eigenvalue):>22s}  {','.join(m.states):14s}  ctrb {m.pbh_ctrb:.1e}/{m.modal_ctrb:.1e}"
              f"{'' if m.controllable else '*'}  obsv {m.pbh_obsv:.1e}/{m.modal_obsv:.1e}"
              f"{'' if m.observable else '*'}")
    print(f"Gramian condition (A - {rep.alpha_rad_s:.3g} I): ctrb {rep.gramian_ctrb_cond:.2e}, "
          f"obsv {rep.gramian_obsv_cond:.2e}")
    print("input effect (relative Hankel norm): "
          + ", ".join(f"{k} {v:.2e}" for k, v in rep.input_effect.items()))
    print(f"Kalman decomposition (orthogonal staircases, scaled model, rtol {kd.rtol:g}):")
    for part in PARTS:
        print(f"  {part:6s} dim {kd.dims[part]}  states {', '.join(kd.dominant_states[part]) or '-'}  "
              f"eigenvalues {', '.join(_fmt_z(z) for z in kd.eigenvalues[part]) or '-'}")
    print("findings:")
    for n in rep.notes:
        print(f"  - {n.text}")
    return 0


# -- lqr -----------------------------------------------------------------------------------------------------
def _default_Q(lm) -> dict:
    return {n: 1.0 for n in lm.output_names}


def _cmd_lqr(args) -> int:
    from labsuite.control.design.cost import lqr_margins, theoretical_cost
    from labsuite.control.design.lqr import lqr

    model, tr, lm = _plant_and_point(args)
    Q = named_diag(args.q_diag, lm.state_names, _default_Q(lm), "--q-diag")
    R = named_diag(args.r_diag, lm.control_names, 1.0, "--r-diag", positive=True)
    d = lqr(lm.A, lm.B, Q, R, state_names=lm.state_names)
    mg = lqr_margins(lm.A, lm.B, d.K, input_names=lm.control_names)
    x0 = np.zeros(lm.n_states)
    first = lm.output_names[0]
    x0[lm.state_index(first)] = args.dx0_rad
    J = theoretical_cost(d.P, x0)
    if args.json:
        _print_json({"plant": model.name, "operating_point": tr.to_dict(model),
                     "Q_diag": dict(zip(lm.state_names, np.diag(Q), strict=True)),
                     "R_diag": dict(zip(lm.control_names, np.diag(R), strict=True)),
                     "K": {"rows": lm.control_names, "cols": lm.state_names, "values": d.K},
                     "lqr": d.to_dict(), "margins": mg.to_dict(),
                     "J_theoretical": {"dx0": dict(zip(lm.state_names, x0, strict=True)), "J": J}})
        return 0
    print(f"LQR at {tr.op.label} [{model.name}], u = u0 - K (x - x0)")
    print("Q = diag(" + ", ".join(f"{n}={v:g}" for n, v in zip(lm.state_names, np.diag(Q), strict=True)) + ")")
    print("R = diag(" + ", ".join(f"{n}={v:g}" for n, v in zip(lm.control_names, np.diag(R), strict=True)) + ")")
    print(f"\nK =\n{_matrix_text(d.K, lm.control_names, lm.state_names)}")
    print("\nclosed-loop poles [rad/s]: " + ", ".join(_fmt_z(z) for z in d.poles))
    print(f"Riccati relative residual: {d.are_residual:.1e}")
    print(f"margins: min sigma(I + L) = {mg.min_return_difference:.4f}, disk PM {mg.disk_phase_margin_deg:.1f} deg")
    for c in mg.channels:
        print(f"  {c.input}: GM [{c.gain_margin_lower:.3g}, {c.gain_margin_upper:.3g}], PM {c.phase_margin_deg:.1f} "
              f"deg at {c.crossover_rad_s:.3g} rad/s")
    print(f"J* = dx0' P dx0 = {J:.6g} for dx0.{first} = {args.dx0_rad:g} rad (other deviations 0)")
    return 0


# -- kalman --------------------------------------------------------------------------------------------------
def _default_noise(model, lm):
    if model.name == "twin-rotor":
        return dict(GUIDE_W), dict(GUIDE_V)
    from labsuite.models.helicopter import ENCODER_RESOLUTION_RAD, PAPER_RESULTS

    V = {n: ENCODER_RESOLUTION_RAD[n] ** 2 / 12 for n in lm.output_names}  # quantization variance
    W = {n: PAPER_RESULTS["G_j"] ** 2 for n in lm.disturbance_names}
    return W, V


def _cmd_kalman(args) -> int:
    from labsuite.control.design.kalman import discretize_observer, kalman

    model, tr, lm = _plant_and_point(args)
    W0, V0 = _default_noise(model, lm)
    W = named_diag(args.w_diag, lm.disturbance_names, W0, "--w-diag")
    V = named_diag(args.v_diag, lm.output_names, V0, "--v-diag", positive=True)
    d = kalman(lm.A, lm.C, lm.G, W, V, H=lm.H, state_names=lm.state_names)
    obs = discretize_observer(lm.A, lm.B, lm.C, lm.D, d.L, args.dt_s) if args.dt_s is not None else None
    if args.json:
        out = {"plant": model.name, "operating_point": tr.to_dict(model),
               "W_diag": dict(zip(lm.disturbance_names, np.diag(W), strict=True)),
               "V_diag": dict(zip(lm.output_names, np.diag(V), strict=True)),
               "L": {"rows": lm.state_names, "cols": lm.output_names, "values": d.L}, "kalman": d.to_dict()}
        if obs is not None:
            out["discrete"] = {"dt_s": obs.dt_s, "Ad": obs.Ad, "Bu": obs.Bu, "By": obs.By,
                               "max_abs_pole": float(np.max(np.abs(obs.poles)))}
        _print_json(out)
        return 0
    print(f"Kalman filter at {tr.op.label} [{model.name}] (MATLAB kalman(ss(A,[B G],C,[D H]),W,V) convention)")
    print("W = diag(" + ", ".join(f"{n}={v:g}" for n, v in zip(lm.disturbance_names, np.diag(W), strict=True)) + ")")
    print("V = diag(" + ", ".join(f"{n}={v:g}" for n, v in zip(lm.output_names, np.diag(V), strict=True)) + ")")
    print(f"\nL =\n{_matrix_text(d.L, lm.state_names, lm.output_names)}")
    print("\nobserver poles [rad/s]: " + ", ".join(_fmt_z(z) for z in d.poles))
    print(f"Riccati relative residual: {d.are_residual:.1e}")
    if obs is not None:
        print(f"discrete (exact ZOH, dt = {obs.dt_s:g} s): max |pole| = {np.max(np.abs(obs.poles)):.6f}")
    return 0


# -- lmi -----------------------------------------------------------------------------------------------------
def _cmd_lmi(args) -> int:
    from labsuite.control.design import delay_lmi as dl
    from labsuite.models.helicopter import PAPER_K0, PAPER_K1, PAPER_RESULTS

    model, tr, lm = _plant_and_point(args)
    G = args.sweep_amplitude_rad_s2
    t = np.linspace(0.0, PAPER_RESULTS["T_rec_s"], 500001)
    eta_hat = np.zeros((t.size, lm.n_states + len(lm.output_names)))
    eta = dl.sweep_disturbance(t, G=G)
    for name in lm.disturbance_names:
        col = lm.G[:, lm.disturbance_names.index(name)]
        eta_hat[:, : lm.n_states] += np.outer(eta, col)
    gamma = args.gamma if args.gamma is not None else dl.disturbance_gamma(eta_hat)
    if args.mode == "design":
        res = dl.proposition1(lm.A, lm.B, lm.C, args.delay_s, args.sigma_per_s)
    else:
        res = dl.minimize_mu(lm.A, lm.B, lm.C, args.delay_s, args.sigma_per_s)
    mu_b = res.stability.mu_bound(gamma)
    T = res.stability.settling_time_s(gamma, args.phi_norm, args.mu_factor * mu_b)
    checks = {"designed": dl.verify_gains(lm.A, lm.B, lm.C, res.K0, res.K1, args.delay_s, args.sigma_per_s)}
    if model.name == "helicopter-3dof" and lm.n_states + len(lm.output_names) == PAPER_K0.shape[1]:
        checks["paper"] = dl.verify_gains(lm.A, lm.B, lm.C, PAPER_K0, PAPER_K1, args.delay_s, args.sigma_per_s)
    cols = list(lm.state_names) + [f"int_{n}" for n in lm.output_names]
    mp = None
    if args.map:
        sig = _floats(args.map_sigmas_per_s, "--map-sigmas-per-s", positive=True)
        hs = _floats(args.map_delays_s, "--map-delays-s", positive=True)
        mp = dl.lmi_map(lm.A, lm.B, lm.C, sigmas=sig, hs_s=hs, gamma=gamma)
    if args.json:
        _print_json({"plant": model.name, "mode": args.mode, "sigma": args.sigma_per_s, "h_s": args.delay_s,
                     "gamma": gamma, "gamma_source": "given" if args.gamma is not None else
                     f"sup ||eta_hat|| of the sweep with G_j = {G:g}",
                     "z": cols, "design": res.to_dict(gamma, args.phi_norm), "mu": args.mu_factor * mu_b,
                     "T_s": T, "phi_norm": args.phi_norm,
                     "verification": {k: v.to_dict(gamma) for k, v in checks.items()},
                     "map": mp.to_dict() if mp is not None else None})
        return 0
    print(f"delay LMI ({'Proposition 1' if args.mode == 'design' else 'minimal mu'}) [{model.name}] "
          f"sigma = {args.sigma_per_s:g} 1/s, h = {args.delay_s:g} s; u = K0 z(t) + K1 z(t - h)")
    print(f"certificate: max eig LMI {res.certificate.lmi_max_eig:.3e}, min eig Q0 {res.certificate.P_min_eig:.3e}, "
          f"Q1 {res.certificate.Q_min_eig:.3e} ({res.certificate.solver}, {res.certificate.status}, "
          f"{res.certificate.solve_time_s:.3f} s)")
    print(f"\nK0 =\n{_matrix_text(res.K0, lm.control_names, cols)}")
    print(f"\nK1 =\n{_matrix_text(res.K1, lm.control_names, cols)}")
    print(f"\ngamma = {gamma:.6g} ({'given' if args.gamma is not None else 'sup of the applied sweep'}), "
          f"cond(Q0) = {res.kappa:.4g}, mu > {mu_b:.4g}; with mu = {args.mu_factor:g} x bound and "
          f"||phi||_h = {args.phi_norm:g}: T = {T:.4g} s")
    for k, v in checks.items():
        print(f"{k} gains: LMI (20) {v.lmi_status if v.lmi_status == 'certified' else 'NOT certified'}; "
              f"rightmost root {_fmt_z(v.spectrum.roots[0])} (delay-free {v.delay_free_abscissa:.4g})")
    if mp is not None:
        print(f"\nminimal certified mu over (sigma, h) (gamma = {gamma:.5g}; '-' = not certified), "
              f"{mp.elapsed_s:.2f} s:")
        print(" " * 10 + "".join(f"{h:>10.4g}" for h in mp.hs_s))
        for i, sg in enumerate(mp.sigmas):
            print(f"{sg:>10.4g}" + "".join(f"{v:>10.4g}" if np.isfinite(v) else f"{'-':>10s}" for v in mp.mu[i]))
    return 0


def register(sub) -> None:
    """Register ``analyze``, ``lqr``, ``kalman`` and ``lmi``."""
    from labsuite.models.commands import finite_float, nonnegative_float, positive_float

    p = sub.add_parser("analyze", help="operating point, linearization, controllability/observability report")
    _add_point_args(p)
    p.add_argument("--symbolic", action="store_true", help="also print the symbolic Jacobian entries")
    p.add_argument("--structured", action="store_true",
                   help="also print A, B through named intermediates (twin-rotor only)")
    p.add_argument("--sweep-positions-rad", default=None, metavar="LIST",
                   help="sweep: comma-separated positions (phi0_rad / eps0_rad) instead of one point")
    p.add_argument("--sweep-rates-rad-s", default=None, metavar="LIST",
                   help="sweep: comma-separated cyclic rates (dtheta0_rad_s / dpsi0_rad_s)")
    p.set_defaults(func=_cmd_analyze)

    p = sub.add_parser("lqr", help="LQR design at an operating point (K, P, poles, margins)")
    _add_point_args(p)
    p.add_argument("--q-diag", action="append", default=[], metavar="STATE=WEIGHT[,STATE=WEIGHT...]",
                   help="state weights by name, e.g. phi=200,theta=100; unspecified states keep the default "
                        "(default: 1 on the measured states, 0 elsewhere); repeatable")
    p.add_argument("--r-diag", action="append", default=[], metavar="INPUT=WEIGHT[,INPUT=WEIGHT...]",
                   help="control weights (> 0) by name; unspecified inputs keep the default (default: 1); "
                        "repeatable")
    p.add_argument("--dx0-rad", type=finite_float, default=0.1, metavar="RAD",
                   help="initial deviation of the first output (phi / eps) for J* = dx0' P dx0, in rad")
    p.set_defaults(func=_cmd_lqr)

    p = sub.add_parser("kalman", help="steady-state Kalman filter at an operating point (L, P, poles)")
    _add_point_args(p)
    p.add_argument("--w-diag", action="append", default=[], metavar="DISTURBANCE=INTENSITY[,...]",
                   help="process-noise intensities by disturbance name; unspecified ones keep the default "
                        "(default: the guide's W for twin-rotor); repeatable")
    p.add_argument("--v-diag", action="append", default=[], metavar="OUTPUT=INTENSITY[,...]",
                   help="measurement-noise intensities (> 0) by output name; unspecified ones keep the default "
                        "(default: the guide's V for twin-rotor); repeatable")
    p.add_argument("--dt-s", type=positive_float, default=None, metavar="S",
                   help="also give the exact ZOH discrete observer for this sample time in s (> 0; without the "
                        "option only the continuous filter)")
    p.set_defaults(func=_cmd_kalman)

    p = sub.add_parser("lmi", help="delay LMI design (paper Proposition 1) and verification of gains")
    _add_point_args(p)
    p.add_argument("--sigma-per-s", type=positive_float, default=0.3, metavar="PER_S", help="decay rate sigma in 1/s")
    p.add_argument("--delay-s", type=positive_float, default=0.01, metavar="S", help="delay h in s")
    p.add_argument("--mode", choices=("design", "min-mu"), default="min-mu",
                   help="plain feasibility (Proposition 1) or minimal certified mu")
    p.add_argument("--sweep-amplitude-rad-s2", type=nonnegative_float, default=0.003, metavar="RAD_S2",
                   help="sweep amplitude G_j for gamma, in rad/s^2")
    p.add_argument("--gamma", type=nonnegative_float, default=None, metavar="X",
                   help="override gamma (the disturbance bound, state units) instead of computing it")
    p.add_argument("--phi-norm", type=nonnegative_float, default=1.0, metavar="X",
                   help="||phi||_h of the initial function for T (17), state units")
    p.add_argument("--mu-factor", type=positive_float, default=1.01, metavar="X",
                   help="mu = factor x certified bound for T (dimensionless)")
    p.add_argument("--map", action="store_true", help="also compute the minimal-mu map over (sigma, h)")
    p.add_argument("--map-sigmas-per-s", default="0.1,0.2,0.3,0.5,0.8,1.2", metavar="LIST",
                   help="map decay rates in 1/s")
    p.add_argument("--map-delays-s", default="0.005,0.01,0.05,0.1,0.5", metavar="LIST", help="map delays in s")
    p.set_defaults(func=_cmd_lmi)
