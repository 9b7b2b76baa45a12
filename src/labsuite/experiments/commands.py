"""``labsuite experiments`` and ``labsuite run NAME | --all``."""

from __future__ import annotations

import json
import sys
import time

from labsuite.errors import InputError
from labsuite.outputs import write_output_file


def _cmd_experiments(args) -> int:
    from labsuite.experiments.registry import KINDS, load_kinds, shipped_specs
    from labsuite.experiments.spec import load_spec

    load_kinds()
    if args.copy:
        return _copy_spec(args.copy, args.to)
    if args.kinds:
        rows = [{"kind": k.name, "plant": k.plant, "uses_fmu": k.uses_fmu, "doc": k.doc,
                 "params": dict(k.defaults)} for k in KINDS.values()]
        if args.json:
            print(json.dumps(rows, indent=2))
        else:
            for r in rows:
                print(f"{r['kind']:26s} {r['plant']:16s} {r['doc']}")
        return 0
    rows = []
    for name, path in shipped_specs().items():
        spec = load_spec(path)
        rows.append({"name": name, "section": spec.section, "kind": spec.kind, "plant": spec.plant,
                     "spec_file": str(path)})
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        for r in rows:
            print(f"{r['name']:40s} {r['section']:22s} {r['kind']}")
        print(f"\n{len(rows)} experiments; `labsuite run NAME` runs one, `labsuite run --all` runs them all; "
              "`labsuite experiments --copy NAME` writes an editable copy of a spec; pass it with --spec to "
              "`labsuite run` or `labsuite report`.")
    return 0


class _Progress:
    """One line per finished experiment; a live counter on a terminal."""

    def __init__(self, total: int, stream=sys.stderr):
        self.total = total
        self.stream = stream
        self.t0 = time.perf_counter()
        self.failed = 0

    def __call__(self, done: int, total: int, rep) -> None:
        r = rep.result
        if r.status != "ok":
            self.failed += 1
        tag = "cached" if rep.cached else f"{rep.wall_time_s:6.2f} s"
        width = 24
        filled = int(width * done / max(total, 1))
        bar = "#" * filled + "." * (width - filled)
        msg = f"[{bar}] {done:2d}/{total} {r.name:40s} {r.status:6s} {tag}"
        if r.status != "ok":
            msg += f"\n      error: {r.error}"
        print(msg, file=self.stream, flush=True)


def _cmd_run(args) -> int:
    from labsuite.experiments.registry import get_spec, load_user_spec, spec_names
    from labsuite.experiments.runner import run_experiment, run_many

    if args.all and (args.name or args.spec):
        raise InputError("run: give either --all or NAME/--spec, not both")
    out_dir = args.out
    cache = args.cache_dir
    if args.all:
        specs = [get_spec(n) for n in spec_names()]
        progress = _Progress(len(specs))
        t0 = time.perf_counter()
        reports = run_many(specs, cache_dir=cache, out_dir=out_dir, use_cache=not args.no_cache,
                           workers=args.jobs, progress=progress)
        n_ok = sum(r.result.status == "ok" for r in reports)
        n_cached = sum(r.cached for r in reports)
        print(f"{n_ok}/{len(reports)} ok ({n_cached} from the cache) in {time.perf_counter() - t0:.1f} s; "
              f"results in {out_dir}", file=sys.stderr)
        if args.json:
            print(json.dumps([{"name": r.result.name, "status": r.result.status, "error": r.result.error,
                               "cached": r.cached} for r in reports], indent=2))
        return 0 if n_ok == len(reports) else 1
    if args.spec:
        spec = load_user_spec(args.spec)
        if args.name and args.name not in (spec.name, spec.based_on):
            raise InputError(f"run: NAME '{args.name}' differs from the spec file's name '{spec.name}'")
    elif args.name:
        spec = get_spec(args.name)
    else:
        raise InputError("run: give an experiment NAME (see `labsuite experiments`), --spec FILE or --all")
    rep = run_experiment(spec, cache_dir=cache, out_dir=out_dir, use_cache=not args.no_cache, workers=args.jobs)
    r = rep.result
    if args.json:
        print(json.dumps(r.to_json_dict(), indent=2, ensure_ascii=False))
    else:
        print(f"{r.name} [{r.section}]: {r.status} ({'cached' if rep.cached else f'{rep.wall_time_s:.2f} s'})")
        if r.error:
            print(f"  error: {r.error}")
        for k, v in r.numbers.items():
            print(f"  {k:48s} = {v}")
        for f in r.findings:
            print(f"  finding {f.key} {dict(f.params)}")
        print(f"  results in {rep.directory}")
    return 0 if r.status == "ok" else 1


def _copy_spec(name: str, to: str | None) -> int:
    """Write an editable copy of the shipped spec ``name`` under its own name (never overwrites a file).

    The copy is named ``<name>--<file stem>`` (:func:`~labsuite.experiments.registry.copy_name`) and
    records ``based_on = "<name>"``: its results, cache entry and output directory are its own, and the
    report shows it in place of ``name``.
    """
    import re
    import tomllib
    from pathlib import Path

    from labsuite.errors import InputError, suggest
    from labsuite.experiments.registry import copy_name, shipped_specs
    from labsuite.experiments.spec import parse_spec

    specs = shipped_specs()
    if name not in specs:
        raise InputError(f"--copy '{name}': unknown experiment{suggest(name, specs)}; see `labsuite experiments`")
    target = Path(to) if to else Path(f"{name}.toml")
    new_name = copy_name(name, target)
    text, n = re.subn(rf'^name\s*=\s*"{re.escape(name)}"[ \t]*$',
                      f'name = "{new_name}"  # your copy: its own results, cache and output directory\n'
                      f'based_on = "{name}"  # the shipped experiment it replaces in the report',
                      specs[name].read_text(encoding="utf-8"), count=1, flags=re.MULTILINE)

    copied = parse_spec(tomllib.loads(text), source=str(target)) if n == 1 else None
    if copied is None or copied.name != new_name or copied.based_on != name:  # pragma: no cover - spec layout
        raise InputError(f"--copy '{name}': cannot rename the copy (no 'name = \"{name}\"' line in the spec)")
    # never overwrites an existing file (even one labsuite wrote: it may hold the student's edits)
    write_output_file(target, lambda tmp: tmp.write_text(text, encoding="utf-8"), option="--to",
                      create_parents=False)
    print(f"wrote {target} (experiment '{new_name}', based on '{name}'): edit it (e.g. Q, R, V, W), then "
          f"`labsuite run --spec {target}` or `labsuite report --spec {target}`")
    return 0


def _cmd_rig_log(args) -> int:
    """Write example rig logs made with the virtual rig (never overwrites a file)."""
    from pathlib import Path

    from labsuite.experiments.library.twin_rig import make_example_logs

    out = Path(args.out)
    existing = [str(out / n) for n in ("rig_steps.csv", "rig_lqg.csv") if (out / n).exists()]
    if existing:
        raise InputError(f"rig-log: {', '.join(existing)} exist already (choose another --out or delete them)")
    if not args.t_final > 0:
        raise InputError(f"rig-log: --t-final = {args.t_final}: expected a duration > 0 s")
    paths = make_example_logs(out, t_final_s=args.t_final, level_s=args.level)
    for kind, path in paths.items():
        print(f"wrote {path} ({kind}; VIRTUAL rig)")
    print("use them as measured data: `labsuite experiments --copy guide-3.3.4-rig-lqg`, set "
          f"params.csv_path = \"{paths['lqg']}\" (3.3.1: {paths['steps']}), then `labsuite run --spec FILE`")
    return 0


def register(sub) -> None:
    """Register ``experiments``, ``run`` and ``rig-log``."""
    from labsuite.models.commands import positive_int

    p = sub.add_parser("experiments", help="list the experiments (guide 3.1-3.3, paper 4)")
    p.add_argument("--kinds", action="store_true", help="list the experiment kinds and their params instead")
    p.add_argument("--json", action="store_true", help="machine-readable output (JSON on stdout)")
    p.add_argument("--copy", metavar="NAME", default=None, help="write an editable copy of the spec NAME")
    p.add_argument("--to", metavar="FILE", default=None, help="with --copy: the file to write (default: NAME.toml)")
    p.set_defaults(func=_cmd_experiments)
    p = sub.add_parser("run", help="run one experiment (NAME or --spec FILE) or all (--all), through the cache")
    p.add_argument("name", nargs="?", metavar="NAME", help="experiment name (see `labsuite experiments`)")
    p.add_argument("--spec", metavar="FILE", help="a spec TOML file (e.g. a modified copy of a shipped one)")
    p.add_argument("--all", action="store_true", help="run every shipped experiment in parallel")
    p.add_argument("--out", default="reports/experiments", metavar="DIR",
                   help="output directory (one sub-directory per experiment)")
    p.add_argument("--cache-dir", default=None, metavar="DIR",
                   help="experiment cache directory (default: $LABSUITE_CACHE_DIR or .labsuite-cache)")
    p.add_argument("--no-cache", action="store_true", help="recompute even if a cached result exists")
    p.add_argument("--jobs", "-j", type=positive_int, default=None, metavar="N",
                   help="worker processes (default: the local cores)")
    p.add_argument("--json", action="store_true", help="machine-readable output (JSON on stdout)")
    p.set_defaults(func=_cmd_run)
    p = sub.add_parser("rig-log", help="write example Twin Rotor logs (CSV, documented header) made with the "
                                       "virtual rig, the format measured logs of guide 3.3 use")
    p.add_argument("--out", default="rig-logs", metavar="DIR", help="directory to write (default rig-logs)")
    p.add_argument("--t-final", type=float, default=53.0, metavar="S",
                   help="duration of the closed-loop log in s (default 53: the reference steps of 3.3.6)")
    p.add_argument("--level", type=float, default=15.0, metavar="S", help="duration of each step test in s")
    p.set_defaults(func=_cmd_rig_log)
