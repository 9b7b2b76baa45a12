"""Grade one submission, or a whole class (local process pool or a Dask cluster)."""

from __future__ import annotations

import dataclasses
import os
import reprlib
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

from labsuite.errors import InputError
from labsuite.grading.checks import grade_numeric
from labsuite.grading.reference import compute_reference
from labsuite.grading.results import GradeResult, TestResult, write_class_csv, write_results_json
from labsuite.grading.sandbox import SandboxLimits, isolation_status
from labsuite.grading.spec import AssignmentSpec, load_assignment
from labsuite.grading.submission import SubmissionLimits, load_submission
from labsuite.grading.variants import student_parameters, validate_student_id

__all__ = ["grade_submission", "grade_all", "controller_info", "find_submissions", "safe_repr"]

_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlevel = 3


def safe_repr(value) -> str:
    """A short ``repr`` of untrusted data (bounded depth and length; never raises on huge or deep values)."""
    try:
        return _REPR.repr(value)
    except (ValueError, RecursionError, OverflowError):
        return f"<{type(value).__name__}>"


def controller_info(spec: AssignmentSpec, task, parameters) -> dict:
    """What the controller's constructor receives (``Controller(info)``): only public data."""
    m = spec.plant_model(parameters)
    return {"plant": spec.plant, "task": task.id, "measured": list(task.option("measured")),
            "controls": [m.input_names[i] for i in m.control_indices],
            "sample_time_s": float(task.option("sample_time_s")), "t_final_s": float(task.option("t_final_s")),
            "parameters": dict(parameters), "operating_point": dict(spec.operating_point),
            "x0_offset": dict(spec.design.get("x0_offset", {})),
            "input_limits": {k: list(v) for k, v in m.input_limits.items()}}


def grade_submission(path: str | Path, spec: AssignmentSpec | str | Path, *, secret: bytes, student_id: str,
                     out_dir: str | Path | None = None, limits: SandboxLimits | None = None,
                     submission_limits: SubmissionLimits | None = None, feedback: bool = True) -> GradeResult:
    """Grade one submission folder or zip.

    Parameters
    ----------
    path : str or Path
        The submission (folder or zip).
    spec : AssignmentSpec or path
        The assignment.
    secret : bytes
        Instructor secret (to recompute the student's parameters; never passed to student code).
    student_id : str
        The student's id (the variant's seed).
    out_dir : path, optional
        Where to write ``results.json`` and ``feedback.html``.
    limits, submission_limits : optional
        Sandbox and submission size limits.
    feedback : bool
        Whether to write the HTML feedback (when ``out_dir`` is given).

    Returns
    -------
    GradeResult
    """
    t0 = time.monotonic()
    if not isinstance(spec, AssignmentSpec):
        spec = load_assignment(spec)
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        raise InputError(f"submission '{path}' does not exist (expected a folder or a .zip file)")
    validate_student_id(student_id)
    limits = dataclasses.replace(limits or SandboxLimits(), expose_labsuite=spec.labsuite_in_sandbox)
    params = student_parameters(spec, student_id, secret)
    ref = compute_reference(spec, params)
    sub = load_submission(path, limits=submission_limits)
    answers = sub.answers or {}
    tests: list[TestResult] = []
    traces: dict = {}
    notes = list(sub.notes)
    not_graded: list[str] = []
    if sub.answers is not None and "student_id" in answers and answers["student_id"] != student_id:
        notes.append(f"answers say student_id = {safe_repr(answers['student_id'])}; graded as {student_id!r}")
    iso = isolation_status()
    unsafe = limits.unsafe_no_isolation and not iso.available
    with tempfile.TemporaryDirectory(prefix="labsuite-sub-") as tmp:
        ctrl_path = None
        if sub.controller_name:
            ctrl_path = Path(tmp) / sub.controller_name
            ctrl_path.write_bytes(sub.controller_bytes)
        for task in spec.tasks:
            if task.kind == "closed_loop":
                from labsuite.grading.closed_loop import grade_closed_loop

                score, lines, tr = grade_closed_loop(task, ref, spec, ctrl_path, limits=limits, student_id=student_id,
                                                     info=controller_info(spec, task, params))
                traces[task.id] = tr
                if lines and lines[0].startswith("NOT GRADED"):
                    not_graded.append(task.id)
            elif sub.answers is None:
                score, lines = 0.0, [f"no readable answers ({'; '.join(sub.problems)}); 0 points"]
            else:
                score, lines = grade_numeric(task, answers.get(task.id), ref, spec)
            tests.append(TestResult(name=f"{task.id}: {task.title}", score=float(score), max_score=task.points,
                                    output="\n".join(lines), task_id=task.id))
    meta = {"isolation": iso.summary(unsafe=unsafe), "notes": notes, "unsafe_no_isolation": unsafe,
            "not_graded": not_graded}
    if not_graded:
        notes.append(f"tasks {', '.join(not_graded)} were NOT graded: the grader cannot isolate student code on "
                     "this machine; the instructor has been told (this is not a problem of your submission)")
    if unsafe:
        notes.append("graded WITHOUT operating-system isolation (--unsafe-no-isolation)")
    result = GradeResult(student_id=student_id, assignment=spec.name, tests=tuple(tests), problems=sub.problems,
                         execution_time_s=time.monotonic() - t0, meta=meta, traces=traces)
    if out_dir is not None:
        # written here, by the grader, after every sandbox of this submission is gone (atomically)
        out = Path(out_dir)
        write_results_json(result, out / "results.json")
        if feedback:
            from labsuite.grading.feedback import write_feedback

            write_feedback(result, spec, ref, out / "feedback.html")
    return result


def find_submissions(directory: str | Path) -> dict[str, Path]:
    """Submissions in a class folder: each sub-folder or ``.zip`` is one student (its name is the id).

    Raises
    ------
    InputError
        The folder does not exist, or two entries give the same id (``alice/`` and ``alice.zip``): every
        duplicate is listed; nothing is silently dropped.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"class folder '{directory}' does not exist or is not a folder")
    out: dict[str, Path] = {}
    dups: dict[str, list[str]] = {}
    for entry in sorted(directory.iterdir()):
        if entry.name.startswith("."):
            continue
        sid = entry.stem if entry.suffix.lower() == ".zip" else entry.name
        if entry.is_dir() or entry.suffix.lower() == ".zip":
            if sid in out:
                dups.setdefault(sid, [out[sid].name]).append(entry.name)
            out[sid] = entry
    if dups:
        raise InputError([f"{directory}: student id '{sid}' is given by {' and '.join(names)}; keep exactly one"
                          for sid, names in sorted(dups.items())])
    return out


def _grade_one(args) -> dict:
    path, spec_path, secret, sid, out_dir, limits = args
    try:
        r = grade_submission(path, spec_path, secret=secret, student_id=sid, out_dir=Path(out_dir) / sid,
                             limits=limits)
    except Exception as exc:  # the grader's own failure for this student: recorded, the class run continues
        return {"student_id": sid, "score": 0.0, "max_score": "", "status": "grader-error",
                "problems": f"{type(exc).__name__}: {exc}"[:500]}
    row = {"student_id": sid, "score": r.score, "max_score": r.max_score,
           "status": "not-graded" if r.meta.get("not_graded") else "graded", "problems": " | ".join(r.problems)}
    row.update({t.task_id: t.score for t in r.tests})
    return row


def _grade_child(args, conn) -> None:  # pragma: no cover - runs in a forkserver child
    try:
        conn.send(_grade_one(args))
    finally:
        conn.close()


def _grade_isolated(ctx, args, timeout_s: float) -> dict:
    """Grade one submission in its own process: whatever happens to it costs only this student's grade."""
    sid = args[3]
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_grade_child, args=(args, send), name=f"labsuite-grade-{sid}")
    proc.start()
    send.close()
    row = None
    try:
        if recv.poll(timeout_s):
            row = recv.recv()
    except (EOFError, OSError):
        row = None
    finally:
        recv.close()
        proc.join(5)
        if proc.is_alive():
            proc.kill()
            proc.join()
    if isinstance(row, dict):
        return row
    why = f"exit status {proc.exitcode}" if proc.exitcode is not None else f"no result within {timeout_s:g} s"
    return {"student_id": sid, "score": 0.0, "max_score": "", "status": "grader-error",
            "problems": f"the grading process of this submission died ({why})"}


def grade_all(directory: str | Path, spec_path: str | Path, *, secret: bytes, out_dir: str | Path,
              workers: int | None = None, scheduler: str | None = None, limits: SandboxLimits | None = None,
              progress: Callable[[int, int, dict], None] | None = None) -> list[dict]:
    """Grade every submission in ``directory``; writes per-student outputs and ``class_summary.csv``.

    Locally, every submission is graded in its own process (a ``forkserver`` child with the grader
    preloaded), ``workers`` at a time: a submission that crashes or kills its grading process costs only
    its own grade (``status = grader-error``), and the CSV is always written, atomically, after every
    submission's processes are gone.

    Parameters
    ----------
    directory : path
        Class folder (one sub-folder or zip per student).
    spec_path : path
        Assignment file (re-loaded in each worker).
    secret : bytes
        Instructor secret.
    out_dir : path
        Output folder (``<id>/results.json``, ``<id>/feedback.html``, ``class_summary.csv``).
    workers : int, optional
        Concurrent grading processes (default: the number of cores).
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``); requires the ``grading-dask`` extra.
    limits : SandboxLimits, optional
        Sandbox limits of every controller process.
    progress : callable, optional
        ``progress(done, total, row)`` after each submission.

    Returns
    -------
    list of dict
        One summary row per student.

    Raises
    ------
    InputError
        The class folder is missing or holds two submissions with the same id.
    """
    spec = load_assignment(spec_path)
    subs = find_submissions(directory)
    jobs = [(str(p), str(spec.source), secret, sid, str(out_dir), limits) for sid, p in subs.items()]
    rows: list[dict] = []
    try:
        if scheduler:
            try:
                from dask.distributed import Client
                from dask.distributed import as_completed as dask_completed
            except ImportError as exc:
                raise InputError("--scheduler needs dask.distributed: pip install 'labsuite[grading-dask]'") from exc
            try:
                client = Client(scheduler, timeout="15s")
            except (OSError, TimeoutError) as exc:
                raise InputError(f"--scheduler {scheduler}: cannot connect to the Dask scheduler ({exc})") from None
            with client:
                futures = client.map(_grade_one, jobs, pure=False)
                for fut in dask_completed(futures):
                    rows.append(fut.result())
                    if progress:
                        progress(len(rows), len(jobs), rows[-1])
        elif jobs:
            import multiprocessing

            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(["labsuite.grading.grade", "labsuite.grading.closed_loop"])
            lim = limits or SandboxLimits()
            n_loops = sum(t.kind == "closed_loop" for t in spec.tasks)
            timeout_s = 300.0 + n_loops * 2 * lim.wall_s
            with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
                futures = [pool.submit(_grade_isolated, ctx, j, timeout_s) for j in jobs]
                for fut in as_completed(futures):
                    rows.append(fut.result())
                    if progress:
                        progress(len(rows), len(jobs), rows[-1])
    finally:
        done = {r["student_id"] for r in rows}
        rows += [{"student_id": sid, "score": 0.0, "max_score": "", "status": "grader-error",
                  "problems": "not graded (the class run was interrupted)"} for sid in subs if sid not in done]
        rows.sort(key=lambda r: r["student_id"])
        write_class_csv(rows, [t.id for t in spec.tasks], Path(out_dir) / "class_summary.csv")
    return rows


def print_progress(done: int, total: int, row: dict) -> None:
    """Default progress line on stderr."""
    print(f"[{done}/{total}] {row['student_id']}: {row['score']:g} / {row['max_score']} ({row['status']})",
          file=sys.stderr, flush=True)
