"""``labsuite simulate PLANT --controller lqr|lqg|delayed-pi|open-loop ...`` or ``labsuite simulate SYSTEM.toml``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from labsuite.errors import InputError, SimulationError


def _cmd_simulate_system(args) -> int:
    """Run a TOML system description (any FMUs wired to labsuite's blocks, see docs/cosim.md)."""
    from labsuite.control.blocks.system import BLOCK_TYPES
    from labsuite.cosim.system import load_system

    system = load_system(args.plant, block_types=BLOCK_TYPES)
    out = Path(args.out) if args.out else system.out
    if out is not None and out.suffix not in (".csv", ".npz"):
        raise InputError(f"--out {out}: expected a .csv or .npz file")
    try:
        res = system.run()
    except SimulationError as exc:
        if out is not None and exc.partial is not None and len(exc.partial.time_s):
            _write(exc.partial, out)
            print(f"  wrote the partial result ({len(exc.partial.time_s)} samples, status failed) to {out}")
        raise
    print(f"{system.path.name}: {res.status} {res.message}".rstrip())
    print(f"  {res.metadata['steps_done']} steps of {system.simulation.dt_s:g} s ({res.metadata['engine']} engine), "
          f"{res.metadata['us_per_step']:.1f} us/step")
    for key in list(res.signals)[:20]:
        print(f"  {key:24s} final {res[key][-1]: .6g} {res.unit(key)}")
    if len(res.signals) > 20:
        print(f"  ... {len(res.signals) - 20} more signals")
    if out is not None:
        _write(res, out)
        print(f"  wrote {out}")
    return 0 if res.ok else 1


def _cmd_simulate(args) -> int:
    if str(args.plant).endswith(".toml"):
        return _cmd_simulate_system(args)
    from labsuite.control.blocks.loops import build_loop
    from labsuite.fmu import ensure_fmu
    from labsuite.models.commands import parse_assignments, plant_from_args

    model = plant_from_args(args)
    problems = []
    if not args.t_final > 0:
        problems.append(f"--t-final {args.t_final}: expected > 0 s")
    if not args.dt > 0:
        problems.append(f"--dt {args.dt}: expected > 0 s")
    out = Path(args.out) if args.out else None
    if out is not None and out.suffix not in (".csv", ".npz"):
        problems.append(f"--out {args.out}: expected a .csv or .npz file")
    if problems:
        raise InputError(problems)
    initial = parse_assignments(args.initial, what="--initial")
    sweep = None
    if args.sweep:
        intervals = []
        for item in args.sweep:
            a, sep, b = item.partition(":")
            try:
                intervals.append((float(a), float(b) if b else np.inf))
            except ValueError:
                raise InputError(f"--sweep '{item}': expected START:END in s (END may be empty)") from None
        sweep = {"intervals": intervals}
    fmu = Path(args.fmu) if args.fmu else ensure_fmu(model, fmi_version=args.fmi_version)
    loop = build_loop(model, fmu, controller=args.controller, dt_s=args.dt, sample_time_s=args.sample_time,
                      initial_state=initial or None, process_noise=not args.no_noise,
                      measurement_noise=not args.no_noise, quantize=args.quantize, sweep=sweep,
                      interface=args.interface)
    try:
        res = loop.run(t_final_s=args.t_final, seed=args.seed, engine=args.engine)
    except SimulationError as exc:  # keep the partial result: it is what the user needs to see the fault
        if out is not None and exc.partial is not None and len(exc.partial.time_s):
            _write(exc.partial, out)
            print(f"  wrote the partial result ({len(exc.partial.time_s)} samples, status failed) to {out}")
        raise
    print(f"{model.name} / {args.controller}: {res.status} {res.message}".rstrip())
    print(f"  {res.metadata['steps_done']} steps of {args.dt:g} s ({res.metadata['engine']} engine), "
          f"{res.metadata['us_per_step']:.1f} us/step, "
          f"real-time factor {res.time_s[-1] / max(res.metadata['wall_time_s'], 1e-12):.0f}x, seed {args.seed}")
    for o in model.output_names:
        key = f"plant.{o}"
        print(f"  {key:14s} final {res[key][-1]: .6g} {res.unit(key)}   max |.| {np.max(np.abs(res[key])):.6g}")
    if out is not None:
        _write(res, out)
        print(f"  wrote {out}")
    return 0 if res.ok else 1


def _write(res, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    (res.to_csv if out.suffix == ".csv" else res.to_npz)(out)


def register(sub) -> None:
    """Register ``simulate``."""
    from labsuite.control.blocks.loops import CONTROLLERS
    from labsuite.models.commands import add_plant_arguments

    p = sub.add_parser("simulate", help="closed-loop co-simulation of a plant FMU (open loop, LQR, LQG, delayed PI), "
                       "or of a TOML system description (PLANT = FILE.toml: any FMUs wired to labsuite's blocks; "
                       "the run settings come from the file, --out overrides its output)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_plant_arguments(p)
    p.add_argument("--controller", choices=CONTROLLERS, default="lqg")
    p.add_argument("--t-final", type=float, default=10.0, metavar="S", help="final time in s")
    p.add_argument("--dt", type=float, default=1e-3, metavar="S", help="master step in s")
    p.add_argument("--sample-time", type=float, default=None, metavar="S",
                   help="controller/estimator sample time in s (a multiple of --dt; default --dt)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the noise")
    p.add_argument("--out", default=None, metavar="FILE", help="write the result (.csv or .npz)")
    p.add_argument("--initial", action="append", default=[], metavar="STATE=VALUE",
                   help="initial plant state (SI units), e.g. phi=0.3; repeatable")
    p.add_argument("--no-noise", action="store_true", help="no process or measurement noise")
    p.add_argument("--quantize", action="store_true", help="encoder quantization of the measurements")
    p.add_argument("--sweep", action="append", default=[], metavar="START:END",
                   help="apply the paper's frequency-sweep disturbance on [START, END] s; repeatable")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=2)
    p.add_argument("--fmu", default=None, metavar="FILE", help="use this FMU instead of labsuite's")
    p.add_argument("--interface", choices=("auto", "cs", "me"), default="auto")
    p.add_argument("--engine", choices=("auto", "python", "c"), default="auto",
                   help="step loop: compiled (c), generated Python, or c when every block allows it")
    p.set_defaults(func=_cmd_simulate)
