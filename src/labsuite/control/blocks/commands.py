"""``labsuite simulate PLANT --controller ...``, ``labsuite simulate RECIPE.toml | SYSTEM.toml | LOOP.ssp``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from labsuite.errors import InputError, SimulationError
from labsuite.outputs import check_output_file, write_output_file


def _cmd_simulate_system(args) -> int:
    """Run a TOML system description (any FMUs wired to labsuite's blocks, see docs/cosim.md)."""
    from labsuite.control.blocks.system import BLOCK_TYPES
    from labsuite.cosim.system import load_system

    return _run_system(load_system(args.plant, block_types=BLOCK_TYPES), args)


def _run_system(system, args) -> int:
    """Run a loaded :class:`~labsuite.cosim.System` (TOML description or SSP)."""
    out = Path(args.out) if args.out else system.out
    if out is not None and out.suffix not in (".csv", ".npz"):
        raise InputError(f"--out {out}: expected a .csv or .npz file")
    if out is not None:
        check_output_file(out, is_ours=_is_simresult_file)  # before simulating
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


def _recipe_from_args(args):
    """The loop recipe of ``labsuite simulate PLANT --controller ... `` (every problem listed)."""
    from labsuite.control.recipe import LoopRecipe
    from labsuite.models.commands import parse_assignments, parse_variant, plant_from_args

    model = plant_from_args(args)
    problems = []
    try:
        initial = parse_assignments(args.initial, what="--initial", names=model.state_names)
    except InputError as exc:
        problems += exc.problems
        initial = {}
    sweep = None
    if args.sweep_window_s:
        intervals = []
        for item in args.sweep_window_s:
            a, sep, b = item.partition(":")
            try:
                intervals.append((float(a), float(b) if b else np.inf))
            except ValueError:
                problems.append(f"--sweep-window-s '{item}': expected START:END in s (END may be empty)")
        sweep = {"intervals": intervals}
    if problems:
        raise InputError(problems)
    params = parse_assignments(args.set, finite=False) if args.set else {}
    if args.parameters:
        params = {**dict(model.parameter_values), **params}
    return LoopRecipe(plant=model.name, variant=parse_variant(args.variant), parameters=params,
                      plant_fmu=str(Path(args.fmu).resolve()) if args.fmu else None, fmi_version=args.fmi_version,
                      interface=args.interface, initial_state=initial, controller=args.controller,
                      controller_fmu=str(Path(args.controller_fmu).resolve()) if args.controller_fmu else None,
                      sample_time_s=args.sample_time_s, process_noise=not args.no_noise,
                      measurement_noise=not args.no_noise, seed=args.seed, quantize=args.quantize, sweep=sweep,
                      dt_s=1e-3 if args.dt_s is None else args.dt_s,
                      t_final_s=10.0 if args.t_final_s is None else args.t_final_s, engine=args.engine), model


def _cmd_simulate(args) -> int:
    from labsuite.control.recipe import build_loop_simulation, is_recipe_file, load_recipe

    source = str(args.plant)
    if source.endswith(".ssp"):
        from labsuite.control.ssp import load_ssp

        system = load_ssp(source, t_final_s=args.t_final_s, dt_s=args.dt_s)
        return _run_system(system, args)
    if source.endswith(".toml") and not is_recipe_file(source):
        return _cmd_simulate_system(args)
    from labsuite.control.blocks.loops import max_steps

    if source.endswith(".toml"):
        recipe, model = load_recipe(source), None
    else:
        recipe, model = _recipe_from_args(args)
    problems = []
    limit = args.max_steps if args.max_steps is not None else max_steps()
    n_steps = recipe.t_final_s / recipe.dt_s
    if n_steps > limit:
        problems.append(f"--t-final-s {recipe.t_final_s:g} with --dt-s {recipe.dt_s:g} is {n_steps:.3g} steps, "
                        f"more than --max-steps {limit} (every step is recorded in memory); give a shorter "
                        "--t-final-s, a larger --dt-s, or raise --max-steps (or $LABSUITE_MAX_STEPS)")
    out = Path(args.out) if args.out else None
    if out is not None and out.suffix not in (".csv", ".npz"):
        problems.append(f"--out {args.out}: expected a .csv or .npz file")
    save = Path(args.save_recipe) if args.save_recipe else None
    if save is not None and save.suffix != ".toml":
        problems.append(f"--save-recipe {args.save_recipe}: expected a .toml file")
    if problems:
        raise InputError(problems)
    if out is not None:
        check_output_file(out, is_ours=_is_simresult_file)  # before simulating
    if save is not None:
        check_output_file(save, is_ours=_is_recipe_ours)
        write_output_file(save, recipe.save, is_ours=_is_recipe_ours)
        print(f"  wrote the recipe {save}")
    loop = build_loop_simulation(recipe, model=model)
    model = loop.model
    try:
        res = loop.run()
    except SimulationError as exc:  # keep the partial result: it is what the user needs to see the fault
        if out is not None and exc.partial is not None and len(exc.partial.time_s):
            _write(exc.partial, out)
            print(f"  wrote the partial result ({len(exc.partial.time_s)} samples, status failed) to {out}")
        raise
    detail = res.message[len(res.status):].strip() if res.message.startswith(res.status) else res.message
    print(f"{model.name} / {recipe.controller}: {res.status}" + (f" ({detail})" if detail else ""))
    print(f"  {res.metadata['steps_done']} steps of {recipe.dt_s:g} s ({res.metadata['engine']} engine), "
          f"{res.metadata['us_per_step']:.1f} us/step, "
          f"real-time factor {res.time_s[-1] / max(res.metadata['wall_time_s'], 1e-12):.0f}x, seed {recipe.seed}")
    for o in model.output_names:
        key = f"plant.{o}"
        print(f"  {key:14s} final {res[key][-1]: .6g} {res.unit(key)}   max |.| {np.max(np.abs(res[key])):.6g}")
    if out is not None:
        _write(res, out)
        print(f"  wrote {out}")
    return 0 if res.ok else 1


def _is_recipe_ours(path: Path) -> bool:
    """Whether ``path`` is a loop recipe (labsuite's format): it may be replaced."""
    from labsuite.control.recipe import is_recipe_file

    return is_recipe_file(path)


def _is_simresult_file(path: Path) -> bool:
    """Whether ``path`` is a result labsuite wrote (``SimResult.to_csv``/``to_npz``): it may be replaced."""
    import json

    if path.suffix == ".csv":
        with open(path, encoding="utf-8") as fh:
            first, second = fh.readline(), fh.readline()
        return (first.startswith("# {") and {"status", "message", "metadata"} <= set(json.loads(first[2:]))
                and second.startswith("time [s]"))
    with np.load(path, allow_pickle=False) as z:
        return {"time_s", "names", "units", "meta_json"} <= set(z.files)


def _write(res, out: Path) -> None:
    write_output_file(out, res.to_csv if out.suffix == ".csv" else res.to_npz, is_ours=_is_simresult_file)


def register(sub) -> None:
    """Register ``simulate``."""
    from labsuite.control.blocks.loops import CONTROLLERS, DEFAULT_MAX_STEPS
    from labsuite.models.commands import add_plant_arguments, nonnegative_int, positive_float, positive_int

    p = sub.add_parser("simulate", help="closed-loop co-simulation of a plant FMU (open loop, LQR, LQG, delayed PI, "
                       "LQI, a controller FMU), of a loop recipe (PLANT = FILE.toml with a [loop] table), of a TOML "
                       "system description (FILE.toml: any FMUs wired to labsuite's blocks) or of an SSP system "
                       "(FILE.ssp); a file's run settings come from it, --out overrides its output")
    add_plant_arguments(p)
    p.add_argument("--controller", choices=[c for c in CONTROLLERS if c != "block"], default="lqg",
                   help="the controller in the loop")
    p.add_argument("--t-final-s", type=positive_float, default=None, metavar="S",
                   help="final time in s (default: 10, or an SSP's DefaultExperiment stop time)")
    p.add_argument("--dt-s", type=positive_float, default=None, metavar="S",
                   help="master step in s (default: 0.001, or an SSP's labsuite master annotation)")
    p.add_argument("--max-steps", type=positive_int, default=None, metavar="N",
                   help="refuse runs longer than N master steps, each recorded in memory (default: "
                        f"$LABSUITE_MAX_STEPS or {DEFAULT_MAX_STEPS})")
    p.add_argument("--sample-time-s", type=positive_float, default=None, metavar="S",
                   help="controller/estimator sample time in s, a multiple of --dt-s (default: --dt-s)")
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="N", help="seed of the noise")
    p.add_argument("--out", default=None, metavar="FILE", help="write the result (.csv or .npz)")
    p.add_argument("--initial", action="append", default=[], metavar="STATE=VALUE[,STATE=VALUE...]",
                   help="initial plant state by name (SI units), e.g. phi=0.3 (default: the operating point); "
                        "repeatable")
    p.add_argument("--no-noise", action="store_true", help="no process or measurement noise")
    p.add_argument("--quantize", action="store_true", help="encoder quantization of the measurements")
    p.add_argument("--sweep-window-s", action="append", default=[], metavar="START:END",
                   help="apply the paper's frequency-sweep disturbance on [START, END] s; repeatable")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, help="FMI version of labsuite's FMU")
    p.add_argument("--fmu", default=None, metavar="FILE", help="use this FMU instead of labsuite's")
    p.add_argument("--controller-fmu", default=None, metavar="FILE",
                   help="--controller fmu: the controller FMU (inputs y_<output> and/or plant states, outputs the "
                        "plant's controls)")
    p.add_argument("--save-recipe", default=None, metavar="FILE",
                   help="write the loop recipe of this run (.toml; `labsuite simulate FILE.toml` reruns it)")
    p.add_argument("--interface", choices=("auto", "cs", "me"), default="auto",
                   help="FMU interface: co-simulation, model exchange, or the FMU's preferred one")
    p.add_argument("--engine", choices=("auto", "python", "c"), default="auto",
                   help="step loop: compiled (c), generated Python, or c when every block allows it")
    p.set_defaults(func=_cmd_simulate)
