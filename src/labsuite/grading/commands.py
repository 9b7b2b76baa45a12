"""``labsuite assignment make|gradescope``, ``labsuite grade`` and ``labsuite grade-all``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from labsuite.outputs import claim_output_dir, prepare_output_files, record_output_files


def _secret(args, spec) -> bytes:
    from labsuite.grading.variants import read_secret

    return read_secret(variable=spec.secret_env, secret_file=args.secret_file)


def _read_roster(path: str) -> list[str]:
    from labsuite.errors import InputError

    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"roster '{path}': {exc.strerror}") from None
    ids = []
    for line in text.splitlines():
        item = line.split(",")[0].strip()
        if item and not item.startswith("#") and item.lower() not in ("student_id", "id"):
            ids.append(item)
    if not ids:
        raise InputError(f"roster '{path}': no student ids (one per line, or the first CSV column)")
    return ids


def _cmd_make(args) -> int:
    from labsuite.grading.handout import make_handouts
    from labsuite.grading.spec import load_assignment

    spec = load_assignment(args.assignment)
    ids = _read_roster(args.roster)
    claim_output_dir(args.out, command="labsuite assignment make")
    folders = make_handouts(spec, ids, secret=_secret(args, spec), out_dir=args.out, fmu=not args.no_fmu,
                            fmi_version=args.fmi_version)
    print(f"wrote {len(folders)} handouts to {args.out} (parameters{'' if args.no_fmu else ' + plant FMU'}; "
          "no answers)")
    return 0


def _cmd_gradescope(args) -> int:
    from labsuite.grading.gradescope import write_gradescope_package
    from labsuite.grading.spec import load_assignment

    spec = load_assignment(args.assignment)
    claim_output_dir(args.out, command="labsuite assignment gradescope")
    pkg = write_gradescope_package(spec, args.out, wheel=args.wheel, secret_file=args.secret_file,
                                   fmu=not args.no_fmu)
    print(f"wrote {pkg.folder} and {pkg.zip} (wheel {pkg.wheel.name}"
          + (f", FMU {pkg.fmu.name}" if pkg.fmu else ", FMU built by setup.sh") + ")")
    if pkg.has_secret:
        print("the zip contains the instructor secret: upload it to Gradescope only, keep it out of any handout")
    else:
        print(f"no secret bundled: the autograder needs {spec.secret_env} in its environment", file=sys.stderr)
    return 0


def gradescope_student_id(path: str | Path) -> str:
    """The student id from Gradescope's ``submission_metadata.json``: the first user's ``sid``, else ``email``.

    Raises
    ------
    InputError
        If the file is missing, not JSON, or names no user with an id.
    """
    import json

    from labsuite.errors import InputError

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"Gradescope metadata '{path}': cannot be read ({exc})") from None
    users = data.get("users") if isinstance(data, dict) else None
    if not users or not isinstance(users[0], dict):
        raise InputError(f"Gradescope metadata '{path}': no 'users' list")
    sid = users[0].get("sid") or users[0].get("email")
    if not sid:
        raise InputError(f"Gradescope metadata '{path}': the first user has neither 'sid' nor 'email'")
    return str(sid)


def _cmd_grade(args) -> int:
    from labsuite.grading.grade import grade_submission
    from labsuite.grading.spec import load_assignment

    spec = load_assignment(args.assignment)
    sub = Path(args.submission)
    if args.metadata:
        sid = gradescope_student_id(args.metadata)
    else:
        sid = args.student or (sub.stem if sub.suffix.lower() == ".zip" else sub.name)
    out = Path(args.out) if args.out else None
    written = ("results.json", "feedback.html")
    if out is not None:
        prepare_output_files(out, written, command="labsuite grade")
    r = grade_submission(sub, spec, secret=_secret(args, spec), student_id=sid, out_dir=out, limits=_limits(args))
    if out is not None:
        record_output_files(out, written, command="labsuite grade")
    for t in r.tests:
        print(f"{t.score:6g} / {t.max_score:<4g} {t.name}")
        if args.verbose:
            print("         " + t.output.replace("\n", "\n         "))
    for p in r.problems:
        print(f"submission: {p}")
    print(f"total: {r.score:g} / {r.max_score:g}  ({r.execution_time_s:.1f} s)")
    if out:
        print(f"wrote {out / 'results.json'} and {out / 'feedback.html'}")
    return _isolation_exit(r.meta.get("not_graded"))


def _isolation_exit(not_graded) -> int:
    """Exit status 3 and the instructor's message when code-running tasks could not be graded (fail closed)."""
    if not not_graded:
        return 0
    from labsuite.grading.sandbox import isolation_status

    why = isolation_status().problem or "the sandbox could not be started (the task's feedback line says why)"
    print(f"labsuite: tasks {', '.join(sorted(set(not_graded)))} were NOT graded: {why}", file=sys.stderr)
    return 3


def _cmd_grade_all(args) -> int:
    from labsuite.grading.grade import grade_all, print_progress
    from labsuite.grading.spec import load_assignment

    spec = load_assignment(args.assignment)
    claim_output_dir(args.out, command="labsuite grade-all")
    rows = grade_all(args.directory, spec.source, secret=_secret(args, spec), out_dir=args.out, workers=args.jobs,
                     scheduler=args.scheduler, limits=_limits(args), progress=None if args.quiet else print_progress)
    errors = sum(r["status"] == "grader-error" for r in rows)
    print(f"graded {len(rows)} submissions -> {Path(args.out) / 'class_summary.csv'}"
          + (f" ({errors} grader errors)" if errors else ""), file=sys.stderr)
    if any(r["status"] == "not-graded" for r in rows):
        return _isolation_exit([t.id for t in spec.tasks if t.kind == "closed_loop"])
    return 1 if errors else 0


def _limits(args):
    from labsuite.grading.sandbox import SandboxLimits

    return SandboxLimits(allow_native_same_uid=args.allow_native_fmu, unsafe_no_isolation=args.unsafe_no_isolation)


def _sandbox_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--unsafe-no-isolation", action="store_true",
                   help="when the OS sandbox (bubblewrap, user namespaces) is unavailable, run student code as a "
                        "plain process anyway; trusted code only; recorded in the feedback and results.json")
    p.add_argument("--allow-native-fmu", action="store_true",
                   help="with --unsafe-no-isolation: run controller.fmu submissions even when the process cannot "
                        "drop to an unprivileged uid (native code)")


def _secret_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--secret-file", default=None, metavar="FILE",
                   help="instructor secret (default: the assignment's secret_env variable, LABSUITE_GRADING_SECRET)")


def register(sub) -> None:
    """Register ``assignment`` (``make``, ``gradescope``), ``grade`` and ``grade-all``."""
    from labsuite.models.commands import positive_int

    p = sub.add_parser("assignment", help="graded assignments: per-student handouts")
    asub = p.add_subparsers(dest="assignment_command", metavar="ACTION", required=True)
    mk = asub.add_parser("make", help="write each student's handout (parameters + plant FMU; never answers)")
    mk.add_argument("assignment", metavar="FILE", help="assignment TOML (or a shipped name: twin-rotor-lqg, "
                                                       "helicopter-delay)")
    mk.add_argument("--roster", required=True, metavar="FILE", help="student ids, one per line (or first CSV column)")
    mk.add_argument("--out", required=True, metavar="DIR", help="output folder (one sub-folder per student)")
    mk.add_argument("--no-fmu", action="store_true", help="skip building the plant FMUs")
    mk.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, help="FMI version of the plant FMU")
    _secret_option(mk)
    mk.set_defaults(func=_cmd_make)

    gs = asub.add_parser("gradescope", help="write a Gradescope autograder (folder + zip: setup.sh, run_autograder, "
                                            "the assignment, a labsuite wheel, the plant FMU)")
    gs.add_argument("assignment", metavar="FILE", help="assignment TOML (or a shipped name)")
    gs.add_argument("--out", required=True, metavar="DIR", help="writes DIR/autograder/ and DIR/autograder.zip")
    gs.add_argument("--wheel", default=None, metavar="WHEEL",
                    help="labsuite wheel to bundle (default: build one from this checkout with pip wheel)")
    gs.add_argument("--secret-file", default=None, metavar="FILE",
                    help="bundle this instructor secret (default: none; the autograder then needs the "
                         "assignment's secret variable in its environment)")
    gs.add_argument("--no-fmu", action="store_true", help="do not bundle the plant FMU (setup.sh builds it)")
    gs.set_defaults(func=_cmd_gradescope)

    g = sub.add_parser("grade", help="grade one submission (folder or zip)")
    g.add_argument("submission", metavar="SUBMISSION", help="the submission folder or zip")
    g.add_argument("--assignment", required=True, metavar="FILE",
                   help="assignment TOML (or a shipped name: twin-rotor-lqg, helicopter-delay)")
    g.add_argument("--student", default=None, metavar="ID", help="student id (default: the submission's name)")
    g.add_argument("--metadata", default=None, metavar="FILE",
                   help="Gradescope submission_metadata.json: take the student id from it (users[0].sid or email)")
    g.add_argument("--out", default=None, metavar="DIR", help="write results.json and feedback.html here")
    g.add_argument("-v", "--verbose", action="store_true", help="print every feedback line")
    _secret_option(g)
    _sandbox_options(g)
    g.set_defaults(func=_cmd_grade)

    ga = sub.add_parser("grade-all", help="grade a class folder (one sub-folder or zip per student)")
    ga.add_argument("directory", metavar="DIR", help="the class folder (one sub-folder or zip per student)")
    ga.add_argument("--assignment", required=True, metavar="FILE",
                    help="assignment TOML (or a shipped name: twin-rotor-lqg, helicopter-delay)")
    ga.add_argument("--out", required=True, metavar="DIR",
                    help="output folder (per-student results.json and feedback.html, class_summary.csv)")
    ga.add_argument("--jobs", "-j", type=positive_int, default=None, metavar="N",
                    help="local worker processes (default: the local cores)")
    ga.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="Dask scheduler address (tcp://host:8786); needs the grading-dask extra")
    ga.add_argument("--quiet", action="store_true", help="no progress lines")
    _secret_option(ga)
    _sandbox_options(ga)
    ga.set_defaults(func=_cmd_grade_all)
