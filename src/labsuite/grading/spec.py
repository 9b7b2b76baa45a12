"""Assignment specifications (TOML): plant, per-student parameter spread, design data and graded tasks.

An assignment file has four parts (see ``docs/grading.md`` and the shipped examples in
``labsuite/grading/data/``)::

    [assignment]      name, title, plant, variant, secret_env
    [operating_point] keyword arguments of the plant's ``operating_point`` (e.g. phi0_rad = 0.0)
    [variants]        spread = {PARAM = relative half-width, ...}
    [design]          Q, R (LQR weights), W, V (noise intensities), x0_offset = {state = value}, delay data
    [[tasks]]         id, kind, points, tolerances (one table per graded task)

Everything is validated when loaded; every problem is listed in one :class:`~labsuite.errors.InputError`.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from labsuite.errors import InputError, suggest

__all__ = ["TASK_KINDS", "AssignmentSpec", "TaskSpec", "load_assignment", "shipped_assignments"]

#: Task kinds and the keys each accepts besides ``id``, ``kind``, ``points``, ``title``.
TASK_KINDS: dict[str, tuple[str, ...]] = {
    "operating_point": ("rtol",),
    "matrix": ("quantity", "rtol"),
    "ranks": ("rtol",),
    "lqr": ("rtol", "eig_rtol"),
    "kalman": ("rtol", "eig_rtol"),
    "cost": ("rtol",),
    "delay_lmi": ("eig_tol", "mu_rtol", "mu_margin"),
    "closed_loop": ("measured", "sample_time_s", "t_final_s", "checks", "seed", "measurement_psd", "process_psd",
                    "plant"),
}
#: Quantities of a ``matrix`` task.
MATRIX_QUANTITIES = ("A", "B", "C")
#: Checks a ``closed_loop`` task can award points for.
CLOSED_LOOP_CHECKS = ("stable", "settling_time", "overshoot", "cost", "input_limits")

_TOP_KEYS = ("assignment", "operating_point", "variants", "design", "tasks")
_ASSIGNMENT_KEYS = ("name", "title", "plant", "variant", "secret_env", "description", "reveal_expected", "feedback",
                    "labsuite_in_sandbox")
#: Values of ``[assignment] feedback``: pass/fail with the tolerance band, or also the exact relative errors.
FEEDBACK_LEVELS = ("band", "relative-error")
_DESIGN_KEYS = ("Q", "R", "W", "V", "x0_offset", "sigma", "h_s", "gamma", "mu_max")


@dataclass(frozen=True)
class TaskSpec:
    """One graded task.

    Parameters
    ----------
    id : str
        Stable identifier; the key of the student's answers table (``[answers.<id>]``).
    kind : str
        One of :data:`TASK_KINDS`.
    points : float
        Maximum score.
    title : str
        Human-readable name shown in the feedback.
    options : mapping
        The kind's options (tolerances, closed-loop checks), validated.
    """

    id: str
    kind: str
    points: float
    title: str
    options: Mapping[str, Any] = field(default_factory=dict)

    def option(self, key: str, default=None):
        """The option ``key`` (or ``default``)."""
        return self.options.get(key, default)


@dataclass(frozen=True)
class AssignmentSpec:
    """A validated assignment.

    Parameters
    ----------
    name, title : str
        Identifier and title.
    plant : str
        Registry name of the plant (``"twin-rotor"``, ``"helicopter-3dof"``).
    variant : str or mapping or None
        Model variant passed to ``get_plant``.
    operating_point : mapping
        Keyword arguments of the plant's ``operating_point``.
    spread : mapping of str to float
        Per-student relative half-width of the uniform perturbation of each listed parameter.
    design : mapping
        Design data (Q, R, W, V as float arrays, ``x0_offset`` as a state -> deviation mapping, delay data).
    tasks : tuple of TaskSpec
        Graded tasks in order.
    secret_env : str
        Environment variable holding the instructor secret.
    source : str
        File the spec was loaded from.
    description : str
        Free text.
    reveal_expected : bool
        Whether feedback may show the reference values (off by default: with resubmissions allowed, e.g. on
        Gradescope, showing them would hand out the answers).
    feedback : str
        ``"band"`` (default): per check passed / not passed, the tolerance band and what to check;
        ``"relative-error"``: also the exact relative error of a wrong entry (which, with resubmissions,
        converges on the answer in a few tries).
    labsuite_in_sandbox : bool
        Whether a controller may ``import labsuite`` (default False: students do the computation themselves).
    """

    name: str
    title: str
    plant: str
    variant: Any
    operating_point: Mapping[str, float]
    spread: Mapping[str, float]
    design: Mapping[str, Any]
    tasks: tuple[TaskSpec, ...]
    secret_env: str = "LABSUITE_GRADING_SECRET"
    source: str = ""
    description: str = ""
    reveal_expected: bool = False
    feedback: str = "band"
    labsuite_in_sandbox: bool = False

    @property
    def max_score(self) -> float:
        """Sum of the tasks' points."""
        return float(sum(t.points for t in self.tasks))

    def task(self, task_id: str) -> TaskSpec:
        """The task with ``task_id``."""
        for t in self.tasks:
            if t.id == task_id:
                return t
        raise InputError(f"assignment '{self.name}': no task '{task_id}'{suggest(task_id, [t.id for t in self.tasks])}")

    def plant_model(self, parameters: Mapping[str, float] | None = None):
        """The plant model with ``parameters`` (a student's variant) applied."""
        from labsuite.models import get_plant

        return get_plant(self.plant, variant=self.variant, parameters=dict(parameters) if parameters else None)


def shipped_assignments() -> dict[str, Path]:
    """The example assignments shipped in ``labsuite/grading/data`` (name -> path)."""
    root = resources.files("labsuite.grading") / "data"
    return {p.name.removesuffix(".toml"): Path(str(p)) for p in root.iterdir() if p.name.endswith(".toml")}


def load_assignment(path: str | Path) -> AssignmentSpec:
    """Load and validate an assignment TOML file (or the name of a shipped example).

    Parameters
    ----------
    path : str or Path
        File path, or the name of a shipped assignment (``"twin-rotor-lqg"``, ``"helicopter-delay"``).

    Returns
    -------
    AssignmentSpec

    Raises
    ------
    InputError
        Listing every problem of the file.
    """
    p = Path(path)
    if not p.exists():
        shipped = shipped_assignments()
        if str(path) in shipped:
            p = shipped[str(path)]
        else:
            raise InputError(f"assignment file '{path}' does not exist "
                             f"(shipped examples: {', '.join(sorted(shipped))})")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"assignment '{p.name}': invalid TOML: {exc}") from None
    return parse_assignment(data, source=str(p))


def _unknown(problems: list[str], where: str, keys, valid) -> None:
    for k in keys:
        if k not in valid:
            problems.append(f"{where}: unknown key '{k}'{suggest(k, valid)}; expected one of {', '.join(valid)}")


def _matrix(problems: list[str], where: str, value) -> np.ndarray | None:
    """A square float matrix; a 1-D list is read as a diagonal."""
    try:
        M = np.array(value, dtype=float)
    except (TypeError, ValueError):
        problems.append(f"{where}: expected a number matrix or a list (diagonal), got {value!r}")
        return None
    if M.ndim == 1:
        M = np.diag(M)
    if M.ndim != 2 or M.shape[0] != M.shape[1] or not np.all(np.isfinite(M)):
        problems.append(f"{where}: expected a finite square matrix or a diagonal list, got shape {M.shape}")
        return None
    return M


def parse_assignment(data: Mapping[str, Any], *, source: str = "<dict>") -> AssignmentSpec:
    """Validate a parsed assignment table (see :func:`load_assignment`)."""
    from labsuite.models import PLANTS, get_plant

    name = Path(source).name
    problems: list[str] = []
    _unknown(problems, name, data, _TOP_KEYS)
    a = data.get("assignment", {})
    _unknown(problems, f"{name} [assignment]", a, _ASSIGNMENT_KEYS)
    for key in ("name", "plant"):
        if not isinstance(a.get(key), str) or not a.get(key):
            problems.append(f"{name} [assignment]: '{key}' is required (a non-empty string)")
    for key in ("reveal_expected", "labsuite_in_sandbox"):
        if not isinstance(a.get(key, False), bool):
            problems.append(f"{name} [assignment]: '{key}' must be true or false")
    if a.get("feedback", "band") not in FEEDBACK_LEVELS:
        problems.append(f"{name} [assignment]: 'feedback' = {a.get('feedback')!r} must be one of "
                        f"{', '.join(FEEDBACK_LEVELS)}")
    plant = a.get("plant")
    model = None
    if isinstance(plant, str) and plant:
        if plant not in PLANTS:
            problems.append(f"{name} [assignment]: unknown plant '{plant}'{suggest(plant, PLANTS)}")
        else:
            try:
                model = get_plant(plant, variant=a.get("variant"))
            except InputError as exc:
                problems.extend(f"{name} [assignment] variant: {q}" for q in exc.problems)
    op = dict(data.get("operating_point", {}))
    for k, v in op.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            problems.append(f"{name} [operating_point]: '{k}' = {v!r} must be a finite number")
    if model is not None and not problems:
        try:
            model.operating_point(**op)
        except TypeError as exc:
            problems.append(f"{name} [operating_point]: {exc}")
    spread = dict(data.get("variants", {}).get("spread", {}))
    _unknown(problems, f"{name} [variants]", data.get("variants", {}), ("spread",))
    for k, v in spread.items():
        if model is not None and k not in model.parameter_names:
            problems.append(f"{name} [variants.spread]: unknown parameter '{k}'{suggest(k, model.parameter_names)}")
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 <= float(v) < 0.5:
            problems.append(f"{name} [variants.spread]: '{k}' = {v!r} must be a relative half-width in [0, 0.5)")
    design_raw = dict(data.get("design", {}))
    _unknown(problems, f"{name} [design]", design_raw, _DESIGN_KEYS)
    design: dict[str, Any] = {}
    for key in ("Q", "R", "W", "V"):
        if key in design_raw:
            M = _matrix(problems, f"{name} [design] {key}", design_raw[key])
            if M is not None:
                design[key] = M
    if model is not None:
        n, m = len(model.states), len(model.control_indices)
        sizes = {"Q": n, "R": m, "W": len(model.disturbance_indices), "V": len(model.outputs)}
        for key, size in sizes.items():
            if key in design and design[key].shape != (size, size):
                problems.append(f"{name} [design] {key}: shape {design[key].shape}, expected ({size}, {size})")
        off = dict(design_raw.get("x0_offset", {}))
        for k in off:
            if k not in model.state_names:
                problems.append(f"{name} [design] x0_offset: unknown state '{k}'{suggest(k, model.state_names)}")
        design["x0_offset"] = off
    for key in ("sigma", "h_s", "gamma", "mu_max"):
        if key in design_raw:
            v = design_raw[key]
            if isinstance(v, bool) or not isinstance(v, int | float) or not float(v) > 0:
                problems.append(f"{name} [design] {key} = {v!r}: expected a positive number")
            else:
                design[key] = float(v)
    tasks = _parse_tasks(problems, name, data.get("tasks", []), design, model)
    if problems:
        raise InputError(problems)
    return AssignmentSpec(name=a["name"], title=a.get("title", a["name"]), plant=plant, variant=a.get("variant"),
                          operating_point=op, spread={k: float(v) for k, v in spread.items()}, design=design,
                          tasks=tuple(tasks), secret_env=a.get("secret_env", "LABSUITE_GRADING_SECRET"),
                          source=source, description=a.get("description", ""),
                          reveal_expected=bool(a.get("reveal_expected", False)),
                          feedback=a.get("feedback", "band"),
                          labsuite_in_sandbox=bool(a.get("labsuite_in_sandbox", False)))


def _parse_tasks(problems: list[str], name: str, raw, design, model=None) -> list[TaskSpec]:
    tasks: list[TaskSpec] = []
    seen: set[str] = set()
    if not isinstance(raw, list) or not raw:
        problems.append(f"{name}: at least one [[tasks]] table is required")
        return tasks
    needs = {"lqr": ("Q", "R"), "cost": ("Q", "R"), "kalman": ("W", "V"), "delay_lmi": ("sigma", "h_s", "gamma")}
    for i, t in enumerate(raw):
        where = f"{name} tasks[{i}]"
        tid, kind, points = t.get("id"), t.get("kind"), t.get("points")
        if not isinstance(tid, str) or not tid.isidentifier():
            problems.append(f"{where}: 'id' = {tid!r} must be an identifier (letters, digits, _)")
            continue
        where = f"{name} task '{tid}'"
        if tid in seen:
            problems.append(f"{where}: duplicate id")
        seen.add(tid)
        if kind not in TASK_KINDS:
            problems.append(f"{where}: unknown kind {kind!r}{suggest(str(kind), TASK_KINDS)}; "
                            f"expected one of {', '.join(TASK_KINDS)}")
            continue
        if isinstance(points, bool) or not isinstance(points, int | float) or points < 0:
            problems.append(f"{where}: 'points' = {points!r} must be a number >= 0")
            continue
        options = {k: v for k, v in t.items() if k not in ("id", "kind", "points", "title")}
        _unknown(problems, where, options, TASK_KINDS[kind])
        for key in needs.get(kind, ()):
            if key not in design:
                problems.append(f"{where}: kind '{kind}' needs [design] {key}")
        for key in ("rtol", "eig_rtol", "eig_tol", "mu_rtol", "mu_margin", "sample_time_s", "t_final_s"):
            if key in options and (isinstance(options[key], bool) or not isinstance(options[key], int | float)
                                   or not options[key] > 0):
                problems.append(f"{where}: '{key}' = {options[key]!r} must be a positive number")
        if kind == "matrix" and options.get("quantity") not in MATRIX_QUANTITIES:
            problems.append(f"{where}: 'quantity' = {options.get('quantity')!r} must be one of "
                            f"{', '.join(MATRIX_QUANTITIES)}")
        if kind == "closed_loop":
            if options.get("plant", "fmu") not in ("fmu", "model"):
                problems.append(f"{where}: 'plant' = {options['plant']!r} must be 'fmu' or 'model'")
            _check_closed_loop(problems, where, options)
            _check_noise(problems, where, options, model)
            if "cost" in options.get("checks", {}) and not {"Q", "R"} <= set(design):
                problems.append(f"{where}: the 'cost' check needs [design] Q and R")
            total = options.pop("_checks_total", None)
            if total is not None and abs(total - float(points)) > 1e-9:
                problems.append(f"{where}: the checks' points add up to {total:g}, but the task has {points:g}")
        tasks.append(TaskSpec(id=tid, kind=kind, points=float(points), title=t.get("title", tid), options=options))
    return tasks


def _check_noise(problems: list[str], where: str, options, model) -> None:
    if model is None:
        return
    valid = {"measurement_psd": set(model.state_names) | set(model.output_names),
             "process_psd": {model.input_names[i] for i in model.disturbance_indices}}
    for key, names in valid.items():
        for k, v in dict(options.get(key, {})).items():
            if k not in names:
                problems.append(f"{where} {key}: unknown signal '{k}'{suggest(k, names)}")
            if isinstance(v, bool) or not isinstance(v, int | float) or v < 0:
                problems.append(f"{where} {key}.{k} = {v!r}: expected a noise intensity >= 0")
    for name in options.get("measured", []):
        if name not in valid["measurement_psd"]:
            problems.append(f"{where} measured: unknown signal '{name}'{suggest(name, valid['measurement_psd'])}")


def _check_closed_loop(problems: list[str], where: str, options) -> None:
    for key in ("measured", "sample_time_s", "t_final_s", "checks"):
        if key not in options:
            problems.append(f"{where}: closed_loop task needs '{key}'")
    checks = options.get("checks", {})
    if not isinstance(checks, dict) or not checks:
        problems.append(f"{where}: 'checks' must be a table of check -> {{points, ...}}")
        return
    _unknown(problems, f"{where} checks", checks, CLOSED_LOOP_CHECKS)
    total = 0.0
    for key, c in checks.items():
        if not isinstance(c, dict) or not isinstance(c.get("points"), int | float):
            problems.append(f"{where} checks.{key}: needs 'points' (a number)")
            continue
        total += float(c["points"])
        if key in ("settling_time", "overshoot") and "signal" not in c:
            problems.append(f"{where} checks.{key}: needs 'signal' (a state name)")
        limits = {"settling_time": "max_s", "overshoot": "max_pct", "cost": "margin"}
        if key in limits and limits[key] not in c:
            problems.append(f"{where} checks.{key}: needs '{limits[key]}'")
    options["_checks_total"] = total
