"""Grading results: per-test records, Gradescope ``results.json`` and the class summary CSV."""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["TestResult", "GradeResult", "write_results_json", "write_class_csv"]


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
                               "max_score": self.max_score, "isolation": self.meta.get("isolation", "")}}


def write_results_json(result: GradeResult, path: str | Path) -> Path:
    """Write ``results.json``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result.to_gradescope(), indent=2), encoding="utf-8")
    return path


def write_class_csv(rows: Sequence[dict[str, Any]], task_ids: Sequence[str], path: str | Path) -> Path:
    """Write the class summary: one row per student (id, score, max, per-task scores, status, problems)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    columns = ["student_id", "score", "max_score", *task_ids, "status", "problems"]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow(row)
    return path
