"""Exception hierarchy of labsuite.

Every labsuite error derives from :class:`LabsuiteError`; each also subclasses the
matching built-in so callers can catch either (python-control's pattern).
User mistakes raise :class:`InputError`, which carries the full list of problems
found (validators collect every problem before raising, FMPy's pattern).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Sequence


class LabsuiteError(Exception):
    """Base class of every labsuite error."""


class InputError(LabsuiteError, ValueError):
    """Bad user input (spec, parameter file, CLI argument, submission).

    Parameters
    ----------
    problems : str or sequence of str
        One message, or every problem found. Each names the field, the value
        received and what was expected.
    """

    def __init__(self, problems: str | Sequence[str]):
        if isinstance(problems, str):
            problems = [problems]
        self.problems: tuple[str, ...] = tuple(problems)
        if len(self.problems) == 1:
            msg = self.problems[0]
        else:
            msg = f"{len(self.problems)} problems:\n" + "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(msg)


class ModelError(LabsuiteError, RuntimeError):
    """A model cannot be built or evaluated (inconsistent definition, singular inertia, ...)."""


class BuildError(LabsuiteError, RuntimeError):
    """FMU generation, compilation or packaging failed."""


class SimulationError(LabsuiteError, RuntimeError):
    """A co-simulation failed; carries the time, block and signal, and the partial result."""

    def __init__(self, message: str, *, time_s: float | None = None, block: str | None = None,
                 signal: str | None = None, partial=None):
        self.time_s = time_s
        self.block = block
        self.signal = signal
        self.partial = partial
        super().__init__(message)


class DesignError(LabsuiteError, RuntimeError):
    """A control design failed (not stabilizable, LMI infeasible, solver status not accepted)."""


class GradingError(LabsuiteError, RuntimeError):
    """The grader itself failed (not a student's mistake, which becomes feedback)."""


def suggest(name: str, valid: Iterable[str]) -> str:
    """Return a ``" (did you mean 'x'?)"`` hint for an unknown name, or an empty string.

    Parameters
    ----------
    name : str
        The unknown name.
    valid : iterable of str
        The valid names.
    """
    close = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.5)
    return f" (did you mean '{close[0]}'?)" if close else ""
