"""``labsuite export-controller PLANT --controller lqr|lqg|lqi [--fmi-version 2|3] [--out FILE] [--q-diag ...] ...``."""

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
        export_controller(plant, fmi_version=args.fmi_version, out_dir=tmp.parent, file_name=tmp.name, kind=args.controller,
                          measurement_prefix=args.input_prefix, xhat0=xhat0 or None, **weights)

    print(write_output_file(out, write, is_ours=is_ours))
    return 0


def register(sub) -> None:
    """Register ``export-controller``."""
    from labsuite.control.export import CONTROLLER_KINDS
    from labsuite.models.commands import add_plant_arguments

    p = sub.add_parser("export-controller",
                       help="write a designed controller (LQR, LQG, integral-action LQG) of a plant as an FMI 2.0/3.0 FMU "
                            "(ME + CS)")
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
