"""Graded-assignment autochecking: per-student variants, sandboxed controllers, Gradescope results.

Public API: :func:`load_assignment`, :func:`student_parameters`, :func:`compute_reference`,
:func:`load_submission`, :func:`grade_submission`, :func:`grade_all`, :func:`make_handouts`,
:func:`write_reference_submission`, :func:`write_gradescope_package`. CLI: ``labsuite assignment make``,
``labsuite assignment gradescope``, ``labsuite grade``, ``labsuite grade-all``.
"""

from labsuite.grading.grade import grade_all, grade_submission
from labsuite.grading.gradescope import write_gradescope_package
from labsuite.grading.handout import make_handouts
from labsuite.grading.reference import compute_reference
from labsuite.grading.results import GradeResult, TestResult
from labsuite.grading.solution import write_reference_submission
from labsuite.grading.spec import AssignmentSpec, TaskSpec, load_assignment
from labsuite.grading.submission import load_submission
from labsuite.grading.variants import student_parameters

__all__ = ["AssignmentSpec", "TaskSpec", "load_assignment", "student_parameters", "compute_reference",
           "load_submission", "grade_submission", "grade_all", "make_handouts", "write_reference_submission",
           "GradeResult", "TestResult", "write_gradescope_package"]
