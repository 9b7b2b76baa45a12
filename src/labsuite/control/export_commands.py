"""``labsuite export-controller PLANT --controller lqg [--fmi 2|3] [--out FILE] [--q ...] [--r ...] ...``."""

from __future__ import annotations

from pathlib import Path

from labsuite.errors import InputError
from labsuite.outputs import check_output_file, write_output_file


def _vector(text: str | None, what: str, problems: list[str]) -> list[float] | None:
    """``"20,1,20"`` -> ``[20.0, 1.0, 20.0]`` (the diagonal of a weight); None stays None."""
    if text is None:
        return None
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        problems.append(f"{what} '{text}': expected comma-separated numbers (the diagonal)")
        return None


def _is_controller_fmu(path: Path) -> bool:
    """Whether ``path`` is a controller FMU labsuite exported (it may then be replaced)."""
    from labsuite.control.export import read_controller_design

    return read_controller_design(path) is not None


def _cmd_export_controller(args) -> int:
    from labsuite.control.export import export_controller
    from labsuite.models.commands import parse_assignments, plant_from_args

    problems: list[str] = []
    weights = {k: _vector(getattr(args, k.lower()), f"--{k.lower()}", problems) for k in ("Q", "R", "W", "V")}
    try:
        xhat0 = parse_assignments(args.xhat0, what="--xhat0")
    except InputError as exc:
        problems.append(str(exc))
        xhat0 = {}
    if problems:
        raise InputError(problems)
    plant = plant_from_args(args)
    out = Path(args.out) if args.out else Path(f"{plant.name}-{args.controller}-controller-fmi{args.fmi}.fmu")
    if out.suffix != ".fmu":
        raise InputError(f"--out '{out}': expected a file name ending in .fmu")
    is_ours = _is_controller_fmu
    check_output_file(out, is_ours=is_ours)  # before the design and the build

    def write(tmp: Path) -> None:
        export_controller(plant, fmi_version=args.fmi, out_dir=tmp.parent, file_name=tmp.name, kind=args.controller,
                          measurement_prefix=args.input_prefix, xhat0=xhat0 or None, **weights)

    print(write_output_file(out, write, is_ours=is_ours))
    return 0


def register(sub) -> None:
    """Register ``export-controller``."""
    from labsuite.models.commands import add_plant_arguments

    p = sub.add_parser("export-controller",
                       help="write a designed controller (LQG) of a plant as an FMI 2.0/3.0 FMU (ME + CS)")
    add_plant_arguments(p)
    p.add_argument("--controller", default="lqg", help="controller kind (lqg)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version (default 2)")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="output .fmu (default <plant>-<controller>-controller-fmi<v>.fmu here)")
    for name, what in (("q", "LQR state weights"), ("r", "LQR control weights"),
                       ("w", "process-noise intensities on the disturbance inputs"),
                       ("v", "measurement-noise intensities on the outputs")):
        p.add_argument(f"--{name}", default=None, metavar="D1,D2,...",
                       help=f"diagonal of the {what} (default: labsuite's default weights)")
    p.add_argument("--input-prefix", default="y_", metavar="PREFIX",
                   help="prefix of the measured-output inputs (default y_: y_phi, y_theta; '' for the grader's "
                        "controller.fmu protocol)")
    p.add_argument("--xhat0", action="append", default=[], metavar="STATE=VALUE",
                   help="initial estimate deviation of a plant state (start value of xhat_<state>); repeatable")
    p.set_defaults(func=_cmd_export_controller)
