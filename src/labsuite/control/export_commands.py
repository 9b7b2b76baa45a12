"""``labsuite export-controller PLANT --controller lqr|lqg|lqi|delayed-pi [--fmi-version 2|3] [--out FILE] ...``."""

from __future__ import annotations

from pathlib import Path

from labsuite.errors import InputError
from labsuite.outputs import check_output_file, write_output_file


def _is_controller_fmu(path: Path) -> bool:
    """Whether ``path`` is a controller FMU labsuite exported (it may then be replaced)."""
    from labsuite.control.export import read_controller_design

    return read_controller_design(path) is not None


def _cmd_export_controller(args) -> int:
    from labsuite.control.blocks.loops import default_weights
    from labsuite.control.design.commands import named_diag
    from labsuite.control.export import export_controller
    from labsuite.models.commands import parse_assignments, plant_from_args

    plant = plant_from_args(args)
    defaults = default_weights(plant)
    names = {"Q": plant.state_names, "R": tuple(plant.input_names[i] for i in plant.control_indices),
             "W": tuple(plant.input_names[i] for i in plant.disturbance_indices), "V": plant.output_names}
    problems: list[str] = []
    weights = {}
    for k in ("Q", "R", "W", "V"):
        opt = f"{k.lower()}_diag"
        try:
            weights[k] = (named_diag(getattr(args, opt), names[k], defaults[k], f"--{k.lower()}-diag",
                                     positive=k in ("R", "V")) if getattr(args, opt) else None)
        except InputError as exc:
            problems += exc.problems
    try:
        xhat0 = parse_assignments(args.xhat0, what="--xhat0", names=plant.state_names)
    except InputError as exc:
        problems += exc.problems
        xhat0 = {}
    out = Path(args.out) if args.out else Path(f"{plant.name}-{args.controller}-controller-fmi{args.fmi_version}.fmu")
    if out.suffix != ".fmu":
        problems.append(f"--out '{out}': expected a file name ending in .fmu")
    if problems:
        raise InputError(problems)
    is_ours = _is_controller_fmu
    check_output_file(out, is_ours=is_ours)  # before the design and the build

    def write(tmp: Path) -> None:
        export_controller(plant, fmi_version=args.fmi_version, out_dir=tmp.parent, file_name=tmp.name,
                          kind=args.controller, measurement_prefix=args.input_prefix, xhat0=xhat0 or None,
                          **weights)

    print(write_output_file(out, write, is_ours=is_ours))
    return 0


def register(sub) -> None:
    """Register ``export-controller``."""
    from labsuite.control.export import CONTROLLER_KINDS
    from labsuite.models.commands import add_plant_arguments

    p = sub.add_parser("export-controller",
                       help="write a designed controller (LQR, LQG, integral-action LQG: ME + CS; the paper's "
                            "delayed PI: CS) of a plant as an FMI 2.0/3.0 FMU")
    add_plant_arguments(p)
    p.add_argument("--controller", default="lqg", choices=CONTROLLER_KINDS, help="controller kind")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, help="FMI version")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="output .fmu (default: <plant>-<controller>-controller-fmi<v>.fmu here)")
    for name, what, who in (("q", "LQR state weights", "STATE"), ("r", "LQR control weights (> 0)", "INPUT"),
                            ("w", "process-noise intensities", "DISTURBANCE"),
                            ("v", "measurement-noise intensities (> 0)", "OUTPUT")):
        p.add_argument(f"--{name}-diag", action="append", default=[], metavar=f"{who}=VALUE[,{who}=VALUE...]",
                       help=f"{what} by name; unspecified names keep labsuite's default weights "
                            "(docs/cosim.md); repeatable")
    p.add_argument("--input-prefix", default="y_", metavar="PREFIX",
                   help="prefix of the measured-output inputs (y_phi, y_theta; '' for the grader's "
                        "controller.fmu protocol)")
    p.add_argument("--xhat0", action="append", default=[], metavar="STATE=VALUE[,STATE=VALUE...]",
                   help="initial estimate deviation of plant states (start values of xhat_<state>, state units); "
                        "repeatable")
    p.set_defaults(func=_cmd_export_controller)
    register_system(sub)


def _is_system_export(path: Path) -> bool:
    """Whether ``path`` is an SSP or a closed-loop FMU that labsuite wrote (it may then be replaced)."""
    import zipfile

    from labsuite.control.ssp import LOOP_FMU_RECIPE, read_ssp_recipe

    try:
        if path.suffix == ".ssp":
            return read_ssp_recipe(path) is not None
        with zipfile.ZipFile(path) as zf:
            return LOOP_FMU_RECIPE in zf.namelist()
    except (OSError, KeyError, zipfile.BadZipFile, ValueError, InputError):
        return False


def _cmd_export_system(args) -> int:
    from labsuite.control.recipe import load_recipe
    from labsuite.control.ssp import export_loop_fmu, export_ssp

    recipe = load_recipe(args.recipe)
    stem = Path(args.recipe).stem
    out = Path(args.out) if args.out else Path(f"{stem}.fmu" if args.fmu else f"{stem}.ssp")
    want = ".fmu" if args.fmu else ".ssp"
    if out.suffix != want:
        raise InputError(f"--out '{out}': expected a file name ending in {want}"
                         + (" (--fmu writes one FMU)" if args.fmu else " (without --fmu an SSP archive is written)"))
    check_output_file(out, is_ours=_is_system_export)
    result = {}

    def write(tmp: Path) -> None:
        if args.fmu:
            result["r"] = export_loop_fmu(recipe, tmp, fmi_version=args.fmi_version)
        else:
            result["r"] = export_ssp(recipe, tmp, fmi_version=args.fmi_version)

    path = write_output_file(out, write, is_ours=_is_system_export)
    r = result["r"]
    print(path)
    if args.fmu:
        print(f"  inputs:  {', '.join(r.inputs) or '(none)'}")
        print(f"  outputs: {', '.join(r.outputs)}")
    else:
        for c in r.connections:
            print(f"  {c}")
    for item in r.left_out:
        print(f"  left out (not representable in {'the FMU' if args.fmu else 'SSP'}): {item}")
    return 0


def register_system(sub) -> None:
    """Register ``export-system``."""
    p = sub.add_parser("export-system",
                       help="write a loop recipe's deterministic closed loop as an SSP archive (plant and controller "
                            "FMUs, connections with units, parameter values) or, with --fmu, as one FMU")
    p.add_argument("recipe", metavar="RECIPE", help="loop recipe (.toml with a [loop] table; see docs/cosim.md)")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="output .ssp, or .fmu with --fmu (default: RECIPE's name with .ssp or .fmu, here)")
    p.add_argument("--fmu", action="store_true",
                   help="one co-simulation FMU containing the whole loop (an FMU container) instead of an SSP")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=2,
                   help="FMI version of the FMUs (SSP: of the plant and controller; --fmu: of the container)")
    p.set_defaults(func=_cmd_export_system)
