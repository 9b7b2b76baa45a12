"""Benchmark of the delay-LMI design (paper §3-4) on the helicopter.

Budgets (issue 5): Proposition 1 at the paper's values (sigma = 0.3, h = 0.01) <= 1 s, the minimal-mu variant
<= 5 s, the (sigma, h) feasibility-and-mu map <= 30 s. Every timing is wall time of a fresh call including the
cvxpy compilation (the first call also pays the cvxpy/solver import, reported separately). Also times the
structure analysis and the operating-point sweep of the Twin Rotor. Run::

    python benchmarks/bench_design.py [--grid 12] [--repeat 3] [--figure map.png]

Exit status 1 when a budget is exceeded.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def _best(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), max(times), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=12, help="points per axis of the (sigma, h) map")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--figure", default=None, help="save a heat map of mu over (sigma, h) to this file")
    args = ap.parse_args(argv)

    from labsuite.control.design import delay_lmi as dl
    from labsuite.control.design import linearize
    from labsuite.models import get_plant
    from labsuite.models.helicopter import PAPER_RESULTS

    t0 = time.perf_counter()
    import cvxpy  # noqa: F401

    t_import = time.perf_counter() - t0
    lm = linearize(get_plant("helicopter-3dof"))
    s, h = PAPER_RESULTS["sigma"], PAPER_RESULTS["h_s"]
    t0 = time.perf_counter()
    dl.proposition1(lm.A, lm.B, lm.C, h, s)
    t_first = time.perf_counter() - t0
    p1_best, p1_worst, p1 = _best(lambda: dl.proposition1(lm.A, lm.B, lm.C, h, s), args.repeat)
    mu_best, mu_worst, mm = _best(lambda: dl.minimize_mu(lm.A, lm.B, lm.C, h, s), args.repeat)
    sig = np.linspace(0.05, 1.5, args.grid)
    hs = np.linspace(0.005, 0.5, args.grid)
    t0 = time.perf_counter()
    gamma = float(np.sqrt(3) * PAPER_RESULTS["G_j"])
    mp = dl.lmi_map(lm.A, lm.B, lm.C, sigmas=sig, hs_s=hs, gamma=gamma)
    t_map = time.perf_counter() - t0

    from labsuite.control.design.structure import analyze_structure, sweep_structure

    tr = get_plant("twin-rotor")
    st_best, _, _ = _best(lambda: analyze_structure(linearize(tr), input_limits=tr.input_limits), args.repeat)
    t0 = time.perf_counter()
    sw = sweep_structure(tr, positions=np.linspace(-0.4, 0.4, 5), rates=np.linspace(0.0, 2.0, 5))
    t_sweep = time.perf_counter() - t0

    rows = [
        ("cvxpy import", t_import, None),
        ("proposition1 first call (compile + solve)", t_first, 1.0),
        (f"proposition1 best/worst of {args.repeat}", p1_best, 1.0),
        (f"minimize_mu best/worst of {args.repeat}", mu_best, 5.0),
        (f"lmi_map {args.grid}x{args.grid} = {args.grid ** 2} SDPs", t_map, 30.0),
        ("twin-rotor analyze_structure", st_best, None),
        ("twin-rotor sweep 5x5 (trim + linearize + analyze)", t_sweep, None),
    ]
    worst = {"proposition1 best/worst of": p1_worst, "minimize_mu best/worst of": mu_worst}
    ok = True
    for name, t, budget in rows:
        extra = next((f" / {v:.3f} s" for k, v in worst.items() if name.startswith(k)), "")
        flag = "" if budget is None else ("  OK" if max(t, t_first if "first" in name else 0) <= budget else "  OVER")
        if budget is not None and t > budget:
            ok = False
        print(f"{name:52s} {t:8.3f} s{extra}{'' if budget is None else f'  (budget {budget:g} s)'}{flag}")
    print(f"\nproposition1: cond(Q0) = {p1.kappa:.4g}, certificate max eig {p1.certificate.lmi_max_eig:.2e}")
    print(f"minimize_mu:  cond(Q0) = {mm.kappa:.4g}, mu(gamma = 0.003) = {mm.stability.mu_bound(0.003):.4f}, "
          f"mu(gamma = {gamma:.5f}, applied sweep) = {mm.stability.mu_bound(gamma):.4f}")
    print(f"lmi_map: {int(mp.feasible.sum())}/{mp.feasible.size} feasible, min mu {np.nanmin(mp.mu):.4f} at "
          f"sigma = {sig[np.nanargmin(np.nanmin(mp.mu, axis=1))]:.3f}")
    print(f"sweep best point: {sw.ranking[0]}")
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        im = ax.pcolormesh(hs, sig, np.log10(mp.mu), shading="nearest")
        fig.colorbar(im, ax=ax, label="log10 mu")
        ax.set_xlabel("h [s]")
        ax.set_ylabel("sigma [1/s]")
        fig.savefig(args.figure, dpi=120, bbox_inches="tight")
        print(f"figure: {args.figure}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
