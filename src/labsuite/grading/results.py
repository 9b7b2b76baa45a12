"""Grading results: per-test records, Gradescope ``results.json`` and the class summary CSV."""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["TestResult", "GradeResult", "write_results_json", "write_class_csv", "write_atomic"]


def write_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically: a temporary file in the same folder, then ``os.replace``.

    A reader (Gradescope, the instructor) sees the old file or the complete new one, never a partial file; the
    grader writes its outputs only after the submission's sandboxes are gone, so no student process can race it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


@dataclass(frozen=True)
class TestResult:
    """One graded test (a task).

    Parameters
    ----------
    name : str
        ``"<task id>: <title>"``.
    score, max_score : float
        Points obtained and available.
    output : str
        Feedback lines (what was checked, the numbers, what was wrong).
    visibility : str
        Gradescope visibility (``"visible"``).
    task_id : str
        The task's id.
    """

    name: str
    score: float
    max_score: float
    output: str
    visibility: str = "visible"
    task_id: str = ""

    def to_gradescope(self) -> dict[str, Any]:
        """The Gradescope ``tests[]`` entry."""
        return {"name": self.name, "score": round(self.score, 6), "max_score": self.max_score,
                "output": self.output, "visibility": self.visibility}


@dataclass(frozen=True)
class GradeResult:
    """The grade of one submission.

    Parameters
    ----------
    student_id, assignment : str
        Who and what.
    tests : tuple of TestResult
        One per task.
    problems : tuple of str
        Submission-level problems (missing files, bad archive).
    execution_time_s : float
        Grading wall time in s.
    meta : dict
        Isolation summary, labsuite version, notes.
    traces : dict
        Closed-loop trajectories per task (for the feedback plots; not written to results.json).
    """

    student_id: str
    assignment: str
    tests: tuple[TestResult, ...]
    problems: tuple[str, ...] = ()
    execution_time_s: float = 0.0
    meta: dict = field(default_factory=dict)
    traces: dict = field(default_factory=dict, repr=False)

    @property
    def score(self) -> float:
        """Total points."""
        return float(sum(t.score for t in self.tests))

    @property
    def max_score(self) -> float:
        """Total available points."""
        return float(sum(t.max_score for t in self.tests))

    def to_gradescope(self) -> dict[str, Any]:
        """Gradescope-compatible results (``score``, ``execution_time``, ``output``, ``tests``)."""
        lines = [f"{self.assignment}: {self.score:g} / {self.max_score:g} points"]
        lines += [f"submission: {p}" for p in self.problems]
        lines += [f"note: {n}" for n in self.meta.get("notes", [])]
        return {"score": round(self.score, 6), "execution_time": round(self.execution_time_s, 3),
                "output": "\n".join(lines), "visibility": "visible", "stdout_visibility": "hidden",
                "tests": [t.to_gradescope() for t in self.tests],
                "extra_data": {"student_id": self.student_id, "assignment": self.assignment,
                               "max_score": self.max_score, "isolation": self.meta.get("isolation", ""),
                               "unsafe_no_isolation": bool(self.meta.get("unsafe_no_isolation", False)),
                               "not_graded": list(self.meta.get("not_graded", []))}}


def write_results_json(result: GradeResult, path: str | Path) -> Path:
    """Write ``results.json`` (atomically)."""
    return write_atomic(path, json.dumps(result.to_gradescope(), indent=2))


def write_class_csv(rows: Sequence[dict[str, Any]], task_ids: Sequence[str], path: str | Path) -> Path:
    """Write the class summary (atomically): one row per student (id, score, max, per-task scores, status,
    problems)."""
    columns = ["student_id", "score", "max_score", *task_ids, "status", "problems"]
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore")
    w.writeheader()
    for row in rows:
        w.writerow(row)
    return write_atomic(path, buf.getvalue())
