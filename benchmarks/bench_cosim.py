"""Benchmark: closed-loop LQG of the Twin Rotor, 20 s at 1 kHz, labsuite master vs. the usual fmpy loop.

Both loops run the same closed loop on the same FMI 2.0 co-simulation FMU (labsuite.fmu.ensure_fmu):
process noise (guide W, PSD) on the torque disturbances, measurement noise (guide V), the
continuous Kalman filter discretized exactly at 1 kHz, LQR on the estimate with saturation.

* "labsuite": a loop recipe, :func:`labsuite.control.recipe.build_loop_simulation` and
  :class:`labsuite.cosim.Simulation`, with the
  default engine (the compiled step loop when every block has a compiled form) and, for reference,
  ``engine="python"`` (the generated Python loop).
* "baseline": the loop as usually written, ``fmpy.fmi2.FMU2Slave`` with ``setReal`` / ``doStep`` /
  ``getReal`` and numpy for the filter and the controller.

Prints us/step and the real-time factor of both, their ratio, and checks that the two loops give the
same trajectory without noise (so the comparison is like for like). Run:
``python benchmarks/bench_cosim.py [--t-final 20] [--dt 1e-3] [--repeat 3] [--profile]``.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time

import numpy as np


def baseline_loop(fmu_path, model, design_K, kd_L, lin, op, *, dt_s, t_final_s, W, V, seed, noise=True,
                  phi0_rad=0.3):
    """The usual hand-written fmpy loop (FMU2Slave getReal/setReal/doStep + numpy)."""
    import fmpy
    from fmpy.fmi2 import FMU2Slave

    from labsuite.control.design import discretize_observer

    md = fmpy.read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = tempfile.mkdtemp(prefix="bench-")
    fmpy.extract(str(fmu_path), unzip)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="plant")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.setReal([vr["phi"]], [phi0_rad])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    ci = list(model.control_indices)
    u_names = [model.inputs[i].name for i in ci]
    d_names = [model.inputs[i].name for i in model.disturbance_indices]
    y_names = list(model.output_names)
    x_names = list(model.state_names)
    vr_u = [vr[n] for n in u_names]
    vr_d = [vr[n] for n in d_names]
    vr_y = [vr[n] for n in y_names]
    vr_x = [vr[n] for n in x_names]
    obs = discretize_observer(lin.A, lin.B, lin.C, lin.D, kd_L, dt_s)
    x0, u0 = op.x0, np.asarray(op.u0)[ci]
    y0 = model.eval_h(op.x0, op.u0)
    lo = np.array([model.input_limits[n][0] for n in u_names])
    hi = np.array([model.input_limits[n][1] for n in u_names])
    rng = np.random.default_rng(seed)
    Sw = np.linalg.cholesky(W / dt_s)
    Sv = np.linalg.cholesky(V)
    n = int(round(t_final_s / dt_s))
    X = np.empty((n + 1, len(x_names)))
    U = np.empty((n + 1, len(u_names)))
    XH = np.empty((n + 1, len(x_names)))
    dxhat = np.zeros(len(x_names))
    u = u0.copy()
    y_prev = None
    for k in range(n + 1):
        t = k * dt_s
        y = np.array(fmu.getReal(vr_y))
        X[k] = fmu.getReal(vr_x)
        if noise:
            y = y + Sv @ rng.standard_normal(len(y_names))
        if y_prev is not None:
            dxhat = obs.Ad @ dxhat + obs.Bu @ (u - u0) + obs.By @ (y_prev - y0)
        y_prev = y
        xhat = dxhat + x0
        u = np.clip(u0 - design_K @ (xhat - x0), lo, hi)
        XH[k], U[k] = xhat, u
        if k == n:
            break
        fmu.setReal(vr_u, list(u))
        if noise:
            fmu.setReal(vr_d, list(Sw @ rng.standard_normal(len(d_names))))
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt_s)
    fmu.terminate()
    fmu.freeInstance()
    fmu.freeLibrary()
    shutil.rmtree(unzip, ignore_errors=True)
    return {"x": X, "u": U, "xhat": XH}


def main(argv=None) -> int:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=20.0)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="cProfile one labsuite run (python engine)")
    args = ap.parse_args(argv)

    from labsuite.control.blocks import GUIDE_V, GUIDE_W
    from labsuite.control.design import kalman, linearize
    from labsuite.control.recipe import LoopRecipe, build_loop_simulation
    from labsuite.fmu import ensure_fmu
    from labsuite.models import get_plant

    model = get_plant("twin-rotor")
    fmu_path = ensure_fmu(model, fmi_version=2)
    op = model.default_operating_point()
    lin = linearize(model, op)
    n = int(round(args.t_final / args.dt))

    recipe = LoopRecipe(plant=model.name, plant_fmu=str(fmu_path), controller="lqg", dt_s=args.dt,
                        initial_state={"phi": 0.3}, t_final_s=args.t_final)
    loop = build_loop_simulation(recipe, model=model)
    K = loop.designs["lqr"].K
    kd = kalman(lin.A, lin.C, lin.G, GUIDE_W, GUIDE_V, H=lin.H)

    # like-for-like check without noise
    quiet = build_loop_simulation(recipe.with_run(process_noise=False, measurement_noise=False), model=model)
    r_q = quiet.run(t_final_s=min(args.t_final, 2.0), seed=0)
    b_q = baseline_loop(fmu_path, model, K, kd.L, lin, op, dt_s=args.dt, t_final_s=min(args.t_final, 2.0),
                        W=GUIDE_W, V=GUIDE_V, seed=0, noise=False)
    diff = max(float(np.max(np.abs(r_q[f"plant.{s}"] - b_q["x"][:, i])))
               / max(1.0, float(np.max(np.abs(b_q["x"][:, i])))) for i, s in enumerate(model.state_names))
    print(f"like-for-like check (no noise, 2 s): max relative state difference = {diff:.2e}")

    wall = {"lab": [], "py": [], "base": []}
    cpu = {"lab": [], "py": [], "base": []}
    for rep in range(args.repeat):
        for key, engine in (("lab", "auto"), ("py", "python")):
            t, c = time.perf_counter(), time.process_time()
            res = loop.simulation.run(t_final_s=args.t_final, seed=rep, engine=engine)
            wall[key].append(time.perf_counter() - t)
            cpu[key].append(time.process_time() - c)
            assert res.ok, res.message
            if key == "lab":
                used = res.metadata["engine"]
        t, c = time.perf_counter(), time.process_time()
        baseline_loop(fmu_path, model, K, kd.L, lin, op, dt_s=args.dt, t_final_s=args.t_final, W=GUIDE_W, V=GUIDE_V,
                      seed=rep)
        wall["base"].append(time.perf_counter() - t)
        cpu["base"].append(time.process_time() - c)
    print(f"closed-loop LQG Twin Rotor, {args.t_final:g} s at {1 / args.dt:g} Hz ({n} steps), best of {args.repeat} "
          "(wall clock; CPU time of this process in brackets, less sensitive to a loaded machine):")
    for key, label in (("lab", f"labsuite master ({used})"), ("py", "labsuite, engine=python"),
                       ("base", "fmpy FMU2Slave + numpy")):
        tw, tc = min(wall[key]), min(cpu[key])
        print(f"  {label:26s} {1e6 * tw / n:8.2f} us/step [{1e6 * tc / n:6.2f}]   real-time factor "
              f"{args.t_final / tw:7.1f}x [{args.t_final / tc:6.1f}x]")
    print(f"  speed-up labsuite / baseline: {min(wall['base']) / min(wall['lab']):.2f}x wall, "
          f"{min(cpu['base']) / min(cpu['lab']):.2f}x CPU (python engine: "
          f"{min(wall['base']) / min(wall['py']):.2f}x wall, {min(cpu['base']) / min(cpu['py']):.2f}x CPU)")
    if args.profile:
        import cProfile
        import pstats

        prof = cProfile.Profile()
        prof.enable()
        loop.simulation.run(t_final_s=args.t_final, seed=0, engine="python")
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(12)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
