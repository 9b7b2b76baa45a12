"""``labsuite build-fmus [--plant NAME] [--fmi-version 2|3] [--out DIR] [--force]``."""

from __future__ import annotations

import time

from labsuite.outputs import claim_output_dir


def _cmd_build_fmus(args) -> int:
    from labsuite.fmu.build import build_fmu, default_fmu_dir, ensure_fmu, published_models
    from labsuite.models import get_plant, list_plants

    plants = [args.plant] if args.plant else [name for name, _ in list_plants()]
    versions = [args.fmi_version] if args.fmi_version else [2, 3]
    # an explicit --out follows labsuite.outputs (a folder of the user's is refused); the default is the
    # package's own fmus/ folder
    out = claim_output_dir(args.out, command="labsuite build-fmus") if args.out else default_fmu_dir()
    for name in plants:
        get_plant(name)  # a clear error for an unknown plant name
        for stem, ident, model in published_models(name):  # the default model and the published variants
            for v in versions:
                t0 = time.perf_counter()
                if args.force:
                    path = build_fmu(model, fmi_version=v, out_dir=out, model_identifier=ident,
                                     file_name=f"{stem}-fmi{v}.fmu")
                else:
                    path = ensure_fmu(model, fmi_version=v, out_dir=out)
                print(f"{path}  ({time.perf_counter() - t0:.2f} s)")
    return 0


def register(sub) -> None:
    """Register ``build-fmus``."""
    p = sub.add_parser("build-fmus", help="build the plants' FMI 2.0 and 3.0 FMUs (ModelExchange + CoSimulation)")
    p.add_argument("--plant", default=None, metavar="NAME", help="only this plant (default: all)")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=None,
                   help="only this FMI version (default: both)")
    p.add_argument("--out", default=None, metavar="DIR", help="output folder (default: the repository's fmus/)")
    p.add_argument("--force", action="store_true", help="rebuild even when the cached FMU is up to date")
    p.set_defaults(func=_cmd_build_fmus)
