"""Loading and validating a submission (a folder or a zip) without trusting anything in it.

Layout (see ``docs/grading.md``)::

    answers.toml | answers.json      required, exactly one
    controller.py | controller.fmu   optional, at most one (closed-loop tasks)

A zip may hold these files at its root or inside one top-level folder. Archives are inspected member by
member: absolute paths, ``..`` components, symlinks and other non-regular entries, too many members, too
large members (the size is enforced while reading, never trusted from the header), and suspicious
compression ratios are refused with a specific message. Nothing is ever extracted to disk except the
controller file, written by the grader under a fresh name.
"""

from __future__ import annotations

import json
import math
import stat
import tomllib
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

__all__ = ["SubmissionLimits", "Submission", "load_submission"]

ANSWER_FILES = ("answers.toml", "answers.json")
CONTROLLER_FILES = ("controller.py", "controller.fmu")


@dataclass(frozen=True)
class SubmissionLimits:
    """Size limits of a submission.

    Parameters
    ----------
    max_answers_bytes : int
        Largest answers file in bytes.
    max_controller_bytes : int
        Largest controller file in bytes.
    max_total_bytes : int
        Largest total uncompressed size of an archive in bytes.
    max_members : int
        Most entries in an archive.
    max_ratio : float
        Largest compression ratio of a member larger than 1 MiB (zip-bomb guard).
    """

    max_answers_bytes: int = 256 << 10
    max_controller_bytes: int = 4 << 20
    max_total_bytes: int = 16 << 20
    max_members: int = 64
    max_ratio: float = 200.0


@dataclass(frozen=True)
class Submission:
    """A loaded submission.

    Parameters
    ----------
    answers : dict or None
        The parsed answers (None when missing or unreadable).
    controller_name : str or None
        ``"controller.py"`` or ``"controller.fmu"`` when given.
    controller_bytes : bytes or None
        The controller file's content.
    problems : tuple of str
        Everything wrong with the submission as a whole (each a specific feedback line).
    notes : tuple of str
        Harmless remarks (ignored extra files).
    """

    answers: dict | None
    controller_name: str | None = None
    controller_bytes: bytes | None = field(default=None, repr=False)
    problems: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()


def _read_capped(fh, cap: int) -> bytes | None:
    data = fh.read(cap + 1)
    return None if len(data) > cap else data


def _collect_zip(path: Path, limits: SubmissionLimits, problems: list[str], notes: list[str]) -> dict[str, bytes]:
    files: dict[str, bytes] = {}
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        problems.append(f"{path.name}: not a readable zip archive ({exc})")
        return files
    with zf:
        infos = zf.infolist()
        if len(infos) > limits.max_members:
            problems.append(f"{path.name}: {len(infos)} entries, at most {limits.max_members} allowed")
            return files
        total = 0
        tops = {PurePosixPath(i.filename).parts[0] for i in infos if PurePosixPath(i.filename).parts}
        prefix = ""
        if len(tops) == 1 and not any(i.filename.rstrip("/") in ANSWER_FILES + CONTROLLER_FILES for i in infos):
            prefix = tops.pop() + "/"
        for info in infos:
            name = info.filename
            pure = PurePosixPath(name.replace("\\", "/"))
            mode = (info.external_attr >> 16) & 0o170000
            if name.startswith(("/", "\\")) or (len(name) > 1 and name[1] == ":") or ".." in pure.parts:
                problems.append(f"{path.name}: entry '{name}' has an absolute path or '..' (path traversal); "
                                "the archive was rejected")
                return {}
            if mode == stat.S_IFLNK:
                problems.append(f"{path.name}: entry '{name}' is a symbolic link; links are not accepted")
                return {}
            if info.is_dir():
                continue
            if mode not in (0, stat.S_IFREG):
                problems.append(f"{path.name}: entry '{name}' is not a regular file")
                return {}
            rel = name[len(prefix):] if prefix and name.startswith(prefix) else name
            if rel not in ANSWER_FILES + CONTROLLER_FILES:
                notes.append(f"{path.name}: ignored extra file '{name}'")
                continue
            cap = limits.max_answers_bytes if rel in ANSWER_FILES else limits.max_controller_bytes
            ratio = info.file_size / info.compress_size if info.compress_size else float(info.file_size > 0) * 1e9
            if info.file_size > 1 << 20 and ratio > limits.max_ratio:
                problems.append(f"{path.name}: entry '{name}' has compression ratio "
                                f"{ratio:.0f} (zip bomb?); rejected")
                continue
            try:
                with zf.open(info) as fh:
                    data = _read_capped(fh, cap)
            except (zipfile.BadZipFile, OSError, RuntimeError, NotImplementedError) as exc:
                problems.append(f"{path.name}: entry '{name}' cannot be read ({exc})")
                continue
            if data is None:
                problems.append(f"{rel}: larger than the limit of {cap} bytes; not graded")
                continue
            total += len(data)
            if total > limits.max_total_bytes:
                problems.append(f"{path.name}: more than {limits.max_total_bytes} bytes uncompressed; rejected")
                return {}
            files[rel] = data
    return files


def _collect_dir(path: Path, limits: SubmissionLimits, problems: list[str], notes: list[str]) -> dict[str, bytes]:
    files: dict[str, bytes] = {}
    for entry in sorted(path.iterdir()):
        st = entry.lstat()
        if stat.S_ISLNK(st.st_mode):
            problems.append(f"{entry.name}: is a symbolic link; links are not accepted")
            continue
        if entry.name not in ANSWER_FILES + CONTROLLER_FILES:
            notes.append(f"ignored extra file '{entry.name}'")
            continue
        if not stat.S_ISREG(st.st_mode):
            problems.append(f"{entry.name}: is not a regular file")
            continue
        cap = limits.max_answers_bytes if entry.name in ANSWER_FILES else limits.max_controller_bytes
        try:
            with open(entry, "rb") as fh:
                data = _read_capped(fh, cap)
        except OSError as exc:
            problems.append(f"{entry.name}: cannot be read ({exc.strerror})")
            continue
        if data is None:
            problems.append(f"{entry.name}: larger than the limit of {cap} bytes; not graded")
            continue
        files[entry.name] = data
    return files


def _reject_nonfinite(value, where: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where}: {value} is not a finite number")
    if isinstance(value, dict):
        for k, v in value.items():
            _reject_nonfinite(v, f"{where}.{k}" if where else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _reject_nonfinite(v, f"{where}[{i}]")


def parse_answers(name: str, data: bytes) -> tuple[dict | None, str | None]:
    """Parse an answers file; returns ``(answers, None)`` or ``(None, problem)``.

    NaN and infinities are kept (they are reported per task, where the field is known).
    """
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        return None, f"{name}: not UTF-8 text ({exc.reason} at byte {exc.start})"
    kind = "TOML" if name.endswith(".toml") else "JSON"
    try:
        answers = tomllib.loads(text) if kind == "TOML" else json.loads(text)
    except RecursionError:
        return None, f"{name}: nested too deeply to be read (answers are tables of numbers, lists and matrices)"
    except (ValueError, OverflowError) as exc:  # TOMLDecodeError and JSONDecodeError are ValueErrors
        # Python refuses integers of more than 4300 digits ("Exceeds the limit ..."): a clear line, not a crash
        return None, f"{name}: invalid {kind} syntax: {str(exc)[:300]}"
    if not isinstance(answers, dict):
        return None, f"{name}: the top level must be a table/object of task answers"
    return answers, None


def load_submission(path: str | Path, *, limits: SubmissionLimits | None = None) -> Submission:
    """Load a submission folder or zip; every problem becomes a feedback line (this never raises on bad input).

    Parameters
    ----------
    path : str or Path
        Folder or ``.zip`` file.
    limits : SubmissionLimits, optional
        Size limits.
    """
    limits = limits or SubmissionLimits()
    path = Path(path)
    problems: list[str] = []
    notes: list[str] = []
    if path.is_symlink():
        return Submission(None, problems=(f"{path.name}: the submission is a symbolic link",))
    if path.is_dir():
        try:
            files = _collect_dir(path, limits, problems, notes)
        except OSError as exc:
            return Submission(None, problems=(f"{path.name}: the folder cannot be read ({exc.strerror})",))
    elif path.is_file() and path.suffix.lower() == ".zip":
        files = _collect_zip(path, limits, problems, notes)
    elif path.exists():
        return Submission(None, problems=(f"{path.name}: a submission is a folder or a .zip file",))
    else:
        return Submission(None, problems=(f"{path}: does not exist",))
    answers = None
    present = [n for n in ANSWER_FILES if n in files]
    if len(present) == 2:
        problems.append("both answers.toml and answers.json were submitted; submit exactly one")
    elif not present:
        if not any("answers" in p for p in problems):
            problems.append("no answers.toml or answers.json found (see the submission format)")
    else:
        answers, problem = parse_answers(present[0], files[present[0]])
        if problem:
            problems.append(problem)
    ctrl = [n for n in CONTROLLER_FILES if n in files]
    if len(ctrl) == 2:
        problems.append("both controller.py and controller.fmu were submitted; submit at most one")
        ctrl = []
    return Submission(answers, controller_name=ctrl[0] if ctrl else None,
                      controller_bytes=files[ctrl[0]] if ctrl else None, problems=tuple(problems), notes=tuple(notes))
