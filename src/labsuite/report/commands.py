"""``labsuite report``: run (or reuse cached) experiments and write the HTML/PDF report."""

from __future__ import annotations

import re
import shlex
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path

from labsuite.errors import InputError, suggest
from labsuite.experiments.results import ExperimentResult
from labsuite.outputs import check_output_dir
from labsuite.report.catalog import LANGUAGES

__all__ = ["register", "collect_results", "default_out_dir", "reproduce_command"]


def default_out_dir(lang: str, only: Sequence[str] | None) -> Path:
    """``reports/lab-<lang>`` for the full report, ``reports/<names>-<lang>`` for a partial one."""
    if not only:
        return Path("reports") / f"lab-{lang}"
    stem = re.sub(r"[^A-Za-z0-9._+-]+", "_", "+".join(only))[:80]
    return Path("reports") / f"{stem}-{lang}"


def reproduce_command(*, lang: str, only: Sequence[str] | None, out: str | None, no_cache: bool,
                      no_pdf: bool = False, png: bool = False, specs: Sequence[str] = (),
                      title_args: Sequence[str] = ()) -> str:
    """The exact ``labsuite report`` command line that regenerates this report."""
    argv = ["labsuite", "report", "--lang", lang, *title_args]
    if only:
        argv += ["--only", *only]
    for spec in specs:
        argv += ["--spec", str(spec)]
    if out:
        argv += ["--out", out]
    if no_cache:
        argv.append("--no-cache")
    if no_pdf:
        argv.append("--no-pdf")
    if png:
        argv.append("--png")
    return shlex.join(argv)


def collect_results(names: Sequence[str] | None = None, *, cache: bool = True, cache_dir: str | Path | None = None,
                    workers: int | None = None, spec_files: Sequence[str | Path] = (),
                    progress: Callable[[int, int, object], None] | None = None) -> dict[str, ExperimentResult]:
    """Run (or load from the cache) the shipped experiments ``names`` (all when None), in spec order.

    Parameters
    ----------
    names : sequence of str, optional
        Experiment names (every problem listed, with the nearest valid name).
    cache : bool
        Reuse cached results.
    cache_dir : path, optional
        Experiment cache directory (default: the experiments layer's).
    workers : int, optional
        Processes (default: the local cores).
    spec_files : sequence of path
        User spec files (e.g. edited copies from ``labsuite experiments --copy``), loaded with
        :func:`~labsuite.experiments.registry.load_user_spec`: each replaces the shipped experiment it is
        based on (under its own name), or is added after them; their results carry
        ``meta["user_spec"] = {"file", "based_on"}``.
    progress : callable, optional
        ``progress(done, total, run_report)``.

    Returns
    -------
    dict of str to ExperimentResult
        Failed experiments included (status ``"failed"``).

    Raises
    ------
    InputError
        Unknown experiment names.
    """
    from labsuite.experiments import registry, runner

    valid = registry.spec_names()
    if names:
        problems = [f"--only '{n}': unknown experiment{suggest(n, valid)}" for n in names if n not in valid]
        if problems:
            raise InputError(problems)
        selected = [n for n in valid if n in set(names)]
    else:
        selected = valid
    specs = [registry.get_spec(n) for n in selected]
    user_files: dict[str, str] = {}
    if spec_files:
        # A student's spec replaces the shipped experiment it is based on, under its own name (its results
        # never overwrite the official ones); the report places it by its section, the base's.
        user = [registry.load_user_spec(f) for f in spec_files]
        user_files = {s.name: str(f) for s, f in zip(user, spec_files, strict=True)}
        bases = {s.based_on or s.name for s in user}
        specs = [s for s in specs if s.name not in bases] + user
    reports = runner.run_many(specs, cache_dir=cache_dir, use_cache=cache, workers=workers, progress=progress)
    out = {}
    for spec, rep in zip(specs, reports, strict=True):
        res = rep.result
        if spec.name in user_files:  # the report says which specs were the student's
            res = replace(res, meta=dict(res.meta) | {"user_spec": {"file": user_files[spec.name],
                                                                    "based_on": spec.based_on}})
        out[res.name] = res
    return out


def _progress(done: int, total: int, rep) -> None:
    res = rep.result
    state = "ok" if res.status == "ok" else "FAILED"
    how = " (cached)" if getattr(rep, "cached", False) else ""
    print(f"[{done}/{total}] {res.name}: {state}{how} {getattr(rep, 'wall_time_s', 0.0):.1f} s", file=sys.stderr)
    if res.status != "ok" and res.error:
        print(f"      error: {res.error}", file=sys.stderr)


#: Title-page fields of ``--report-config FILE`` (TOML) and their command-line options.
TITLE_FIELDS = ("authors", "course", "experiment", "institution", "date")


def report_info(*, config: str | None = None, authors: Sequence[str] = (), course: str | None = None,
                experiment: str | None = None, institution: str | None = None, date: str | None = None):
    """The title page's :class:`~labsuite.report.render.ReportInfo`: the TOML file ``config`` (keys
    :data:`TITLE_FIELDS`; ``authors`` a list of strings), overridden by the options given.

    Raises
    ------
    InputError
        Unreadable file, unknown keys or wrong types (every problem listed), a date not ``YYYY-MM-DD``.
    """
    import datetime as dt

    from labsuite.report.render import ReportInfo

    data: dict = {}
    problems: list[str] = []
    if config:
        from labsuite.models.base import read_toml

        data = dict(read_toml(Path(config), what="report config"))
        for k, v in data.items():
            if k not in TITLE_FIELDS:
                problems.append(f"--report-config {config}: unknown key '{k}'{suggest(k, TITLE_FIELDS)} "
                                f"(expected one of {', '.join(TITLE_FIELDS)})")
            elif k == "authors" and not (isinstance(v, list) and all(isinstance(a, str) for a in v)):
                problems.append(f"--report-config {config}: authors = {v!r}: expected a list of names")
            elif k != "authors" and not isinstance(v, str):
                problems.append(f"--report-config {config}: {k} = {v!r}: expected a string")
    given = {"course": course, "experiment": experiment, "institution": institution, "date": date}
    fields = {k: (given[k] if given[k] is not None else data.get(k)) for k in given}
    names = tuple(authors) if authors else tuple(data.get("authors") or ())
    if fields["date"] is not None:
        try:
            dt.date.fromisoformat(str(fields["date"]))
        except ValueError:
            problems.append(f"date {fields['date']!r}: expected YYYY-MM-DD")
    if any(not a.strip() for a in names):
        problems.append("--author '': expected a name")
    if problems:
        raise InputError(problems)
    return ReportInfo(authors=tuple(a.strip() for a in names), **{k: (str(v) if v is not None else None)
                                                                    for k, v in fields.items()})


def _title_args(args) -> list[str]:
    out: list[str] = []
    if args.report_config:
        out += ["--report-config", args.report_config]
    for a in args.author:
        out += ["--author", a]
    for opt, flag in (("course", "--course"), ("experiment", "--experiment-title"),
                      ("institution", "--institution"), ("date", "--date")):
        v = getattr(args, f"title_{opt}")
        if v is not None:
            out += [flag, v]
    return out


def _cmd_report(args) -> int:
    from labsuite.report.build import write_report

    if args.lang not in LANGUAGES:  # argparse choices already check; kept for programmatic calls
        raise InputError(f"--lang {args.lang!r}: expected one of {', '.join(LANGUAGES)}")
    out = Path(args.out) if args.out else default_out_dir(args.lang, args.only)
    check_output_dir(out)  # refuse a user's folder or a file before running anything
    info = report_info(config=args.report_config, authors=args.author, course=args.title_course,
                       experiment=args.title_experiment, institution=args.title_institution, date=args.title_date)
    t0 = time.perf_counter()
    results: Mapping[str, ExperimentResult] = collect_results(
        args.only or None, cache=not args.no_cache, cache_dir=args.cache_dir, workers=args.jobs,
        spec_files=args.spec, progress=None if args.quiet else _progress)
    t_exp = time.perf_counter() - t0
    command = reproduce_command(lang=args.lang, only=args.only, out=args.out, no_cache=args.no_cache,
                                no_pdf=args.no_pdf, png=args.png, specs=args.spec, title_args=_title_args(args))
    figure_cache = None if args.no_cache else out.parent / ".figure-cache"
    files = write_report(results, out, lang=args.lang, command=command, pdf=not args.no_pdf, png=args.png,
                         figure_cache=figure_cache, info=info,
                         controller_cache=None if args.no_cache else out.parent / ".controller-fmu-cache")
    t_all = time.perf_counter() - t0
    print(f"report written to {files.directory}/ ({len(results)} experiments, {len(files.figures)} figure files; "
          f"experiments {t_exp:.1f} s, rendering {t_all - t_exp:.1f} s)")
    for p in (files.html, files.pdf, files.results):
        if p is not None:
            print(f"  {p}")
    if files.output is not None and files.output.kept:
        print(files.output.summary())
    if files.missing_keys:
        print(f"warning: {len(files.missing_keys)} message keys missing from the '{args.lang}' catalog "
              f"(rendered as the key): {', '.join(files.missing_keys)}", file=sys.stderr)
    if files.failed:
        print(f"{len(files.failed)} experiment(s) failed (marked in the report, with the reason):",
              file=sys.stderr)
        for name in files.failed:
            error = results[name].error if name in results else ""
            print(f"  {name}: {error or 'failed'}", file=sys.stderr)
        return 1
    return 0


def register(sub) -> None:
    """Register ``report``."""
    p = sub.add_parser("report", help="run (or reuse cached) experiments and write the HTML/PDF lab report",
                       description="Run the experiments (reusing cached results) and write report.html "
                                   "(self-contained), report.pdf, results.json and the figures, atomically.")
    from labsuite.models.commands import positive_int

    p.add_argument("--lang", choices=LANGUAGES, default="es", help="report language")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output directory: new, empty or a previous labsuite report (default: reports/lab-<lang>, or "
                        "reports/<names>-<lang> with --only); files labsuite did not write are never touched")
    p.add_argument("--only", nargs="+", default=None, metavar="NAME", help="only these experiments")
    p.add_argument("--spec", action="append", default=[], metavar="FILE",
                   help="an edited spec (from `labsuite experiments --copy NAME`) replacing the shipped one of the "
                        "same name; repeatable")
    p.add_argument("--no-cache", action="store_true", help="recompute every experiment and figure")
    p.add_argument("--no-pdf", action="store_true", help="skip report.pdf (HTML, JSON and figures only)")
    p.add_argument("--png", action="store_true", help="also write every figure as PNG")
    p.add_argument("--cache-dir", default=None, metavar="DIR",
                   help="experiment cache directory (default: $LABSUITE_CACHE_DIR or .labsuite-cache)")
    p.add_argument("--jobs", "-j", type=positive_int, default=None, metavar="N",
                   help="worker processes for the experiments (default: the local cores)")
    p.add_argument("--quiet", action="store_true", help="no per-experiment progress lines")
    g = p.add_argument_group("title page")
    g.add_argument("--author", action="append", default=[], metavar="NAME",
                   help="an author of the report, repeatable, in order (default: none, the title page says so)")
    g.add_argument("--course", dest="title_course", default=None, metavar="TEXT",
                   help="course (default: the guide's, IEE2683 Laboratorio de Control Automático)")
    g.add_argument("--experiment-title", dest="title_experiment", default=None, metavar="TEXT",
                   help="experiment title (default: the guide's, Experiencia 4: Control Óptimo)")
    g.add_argument("--institution", dest="title_institution", default=None, metavar="TEXT",
                   help="institution (default: the guide's department)")
    g.add_argument("--date", dest="title_date", default=None, metavar="YYYY-MM-DD",
                   help="date on the title page (default: the generation date, UTC)")
    g.add_argument("--report-config", default=None, metavar="FILE",
                   help="a TOML file with authors = [...], course, experiment, institution, date; the options "
                        "above override it")
    p.set_defaults(func=_cmd_report)
