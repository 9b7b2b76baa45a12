"""Benchmark of the delay-LMI design on the reduced Twin Rotor (issue 17), against the helicopter in the same run.

Budgets: Proposition 1 (plain and mu-minimizing) on the reduced Twin Rotor at sigma = 0.2, h = 0.01 <= 1 s, the
(sigma, h) map <= 30 s. The helicopter's Proposition 1 at the paper's values (same LMI size: 8 x 8 augmented
state, 2 inputs) is timed alongside as the baseline, so the ratio says whether the Twin Rotor is harder for the
solver. Every timing is wall time of a fresh call including the cvxpy compilation. Also times forward Euler on
the reduced ME FMU against its CS (fmpy). Run::

    python benchmarks/bench_twin_delay.py [--grid 12] [--repeat 3]

Exit status 1 when a budget is exceeded.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from bench_design import _best  # the same best-of-n timer (benchmarks/ is on sys.path when run as a script)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=12, help="points per axis of the (sigma, h) map")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)

    import cvxpy  # noqa: F401  (import time kept out of the measurements)

    from labsuite.control.design import delay_lmi as dl
    from labsuite.control.design import linearize
    from labsuite.control.design.twin_delay import H_S, PHI0_RAD, SIGMA, reduced_twin_rotor
    from labsuite.models import get_plant
    from labsuite.models.helicopter import PAPER_RESULTS

    tr = linearize(reduced_twin_rotor(), {"phi0_rad": PHI0_RAD})
    he = linearize(get_plant("helicopter-3dof"))
    dl.proposition1(he.A, he.B, he.C, PAPER_RESULTS["h_s"], PAPER_RESULTS["sigma"])  # warm-up
    he_best, _, _ = _best(lambda: dl.proposition1(he.A, he.B, he.C, PAPER_RESULTS["h_s"], PAPER_RESULTS["sigma"]),
                          args.repeat)
    p1_best, p1_worst, _ = _best(lambda: dl.proposition1(tr.A, tr.B, tr.C, H_S, SIGMA), args.repeat)
    mu_best, mu_worst, d = _best(lambda: dl.minimize_mu(tr.A, tr.B, tr.C, H_S, SIGMA), args.repeat)
    sig = np.linspace(0.05, 1.0, args.grid)
    hs = np.linspace(0.005, 0.5, args.grid)
    Gh = np.vstack([tr.G, np.zeros((2, 2))])
    t = np.arange(0.0, 500.0, 0.01)
    sw = dl.sweep_disturbance(t)
    gamma = dl.disturbance_gamma(np.column_stack([sw, sw]) @ Gh.T)
    t0, c0 = time.perf_counter(), time.process_time()
    mp = dl.lmi_map(tr.A, tr.B, tr.C, sigmas=sig, hs_s=hs, gamma=gamma)
    t_map, c_map = time.perf_counter() - t0, time.process_time() - c0
    print(f"helicopter Proposition 1 (baseline): {he_best:.3f} s")
    print(f"twin rotor (reduced) Proposition 1: best {p1_best:.3f} s, worst {p1_worst:.3f} s "
          f"(x{p1_best / he_best:.2f} the helicopter); budget 1 s")
    print(f"twin rotor (reduced) minimize_mu: best {mu_best:.3f} s, worst {mu_worst:.3f} s "
          f"(x{mu_best / he_best:.2f}); budget 1 s; kappa {d.kappa:.4g}, mu {d.stability.mu_bound(gamma):.4g}")
    print(f"(sigma, h) map {args.grid} x {args.grid} = {mp.feasible.size} points: {t_map:.2f} s "
          f"({t_map / mp.feasible.size * 1e3:.0f} ms per point, x{t_map / mp.feasible.size / he_best:.2f} the "
          f"helicopter's single solve), CPU {c_map:.2f} s; {int(mp.feasible.sum())} feasible; budget 30 s")

    try:
        import fmpy

        from labsuite.fmu import ensure_fmu

        path = str(ensure_fmu("twin-rotor", variant={"motor_dynamics": "quasi-static"}))
        t0 = time.perf_counter()
        fmpy.simulate_fmu(path, fmi_type="CoSimulation", stop_time=10.0, step_size=1e-3, output_interval=1e-3)
        t_cs = time.perf_counter() - t0
        for h in (1e-3, 1e-2):
            t0 = time.perf_counter()
            fmpy.simulate_fmu(path, fmi_type="ModelExchange", solver="Euler", step_size=h, output_interval=h,
                              stop_time=10.0)
            print(f"reduced FMU, 10 s: ME forward Euler h = {h * 1e3:g} ms {time.perf_counter() - t0:.2f} s "
                  f"(CS at 1 ms, the baseline: {t_cs:.2f} s)")
    except ImportError as exc:
        print(f"fmpy part skipped: {exc}")
    over = p1_worst > 1.0 or mu_worst > 1.0 or t_map > 30.0
    return 1 if over else 0


if __name__ == "__main__":
    sys.exit(main())
