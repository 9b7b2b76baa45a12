"""The object an experiment function receives: spec, seeded RNG, plants, parallel map, result builder."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from labsuite.experiments.results import FigureSpec, Finding, Line, Panel, Table
from labsuite.experiments.spec import ExperimentSpec
from labsuite.experiments.verdicts import Verdict, evaluate
from labsuite.processes import process_pool

__all__ = ["Context", "line", "grid", "panel", "figure", "default_workers"]


def default_workers() -> int:
    """Local cores available to this process (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


class Context:
    """Everything an experiment function needs.

    Parameters
    ----------
    spec : ExperimentSpec
        The validated spec.
    workers : int
        Processes available for :meth:`map` (1: run sweep points serially in this process).
    upstream : mapping, optional
        Values of the earlier results listed in ``spec.uses`` (see :meth:`upstream`).

    Attributes
    ----------
    params : mapping
        ``spec.params`` (all defaults filled in).
    rng : numpy.random.Generator
        ``default_rng(spec.seed)``; sweep points get :meth:`point_seeds` instead, so results do not
        depend on the order or parallelism of their execution.
    numbers, tables, figures, findings, verdicts, meta
        The result being built (a failing experiment keeps what it had already computed).
    """

    def __init__(self, spec: ExperimentSpec, *, workers: int = 1, upstream: Mapping[str, Any] | None = None):
        self.spec = spec
        self._upstream = dict(upstream or {})
        self.params: Mapping[str, Any] = spec.params
        self.rng = np.random.default_rng(spec.seed)
        self.workers = max(1, int(workers))
        self.numbers: dict[str, Any] = {}
        self.tables: list[Table] = []
        self.figures: list[FigureSpec] = []
        self.findings: list[Finding] = []
        self.verdicts: list[Verdict] = []
        self.meta: dict[str, Any] = {}
        self._plants: dict[str, Any] = {}

    # -- plant -----------------------------------------------------------------------------
    def plant(self, *, variant: Any = "spec", parameters: Mapping[str, float] | None = None):
        """The spec's plant (or another variant / parameter set), built once and memoized."""
        from labsuite.experiments.spec import canonical_json
        from labsuite.models.registry import get_plant

        var = self.spec.variant if variant == "spec" else variant
        pars = dict(self.spec.parameters) if parameters is None else dict(parameters)
        key = canonical_json([var, pars])
        if key not in self._plants:
            self._plants[key] = get_plant(self.spec.plant, variant=var, parameters=pars or None)
        return self._plants[key]

    # -- results of earlier experiments (spec.uses) ---------------------------------------------
    def upstream(self, ref: str) -> Any:
        """The value of an earlier experiment's number listed in ``spec.uses`` (``"<experiment>:<key>"``).

        Raises
        ------
        InputError
            ``ref`` is not in ``spec.uses``, or the runner did not provide it.
        """
        from labsuite.errors import InputError

        if ref not in self.spec.uses:
            raise InputError(f"experiment '{self.spec.name}' reads '{ref}', which its spec does not list in `uses`")
        if ref not in self._upstream:
            raise InputError(f"experiment '{self.spec.name}': the value of '{ref}' was not provided (run it through "
                             "labsuite.experiments.run_experiment / run_many, which run the upstream experiment)")
        return self._upstream[ref]

    def uses(self, ref: str) -> bool:
        """Whether ``ref`` is listed in ``spec.uses``."""
        return ref in self.spec.uses

    # -- randomness and parallelism -----------------------------------------------------------
    def point_seeds(self, n: int, *, stream: int = 0) -> list[int]:
        """``n`` independent integer seeds derived from ``(spec.seed, stream)`` (SeedSequence.spawn)."""
        children = np.random.SeedSequence([self.spec.seed, stream]).spawn(n)
        return [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        """``[fn(item) for item in items]``, on up to :attr:`workers` processes.

        ``fn`` must be a module-level function and items picklable. Exceptions propagate.
        """
        items = list(items)
        if self.workers <= 1 or len(items) <= 1:
            return [fn(it) for it in items]
        with process_pool(min(self.workers, len(items))) as pool:
            return list(pool.map(fn, items))

    # -- result builder --------------------------------------------------------------------
    def number(self, key: str, value: Any) -> Any:
        """Record one number under a stable key (units in the key); returns ``value``."""
        if isinstance(value, np.generic):
            value = value.item()
        self.numbers[key] = value
        return value

    def update_numbers(self, values: Mapping[str, Any], *, prefix: str = "") -> None:
        """Record several numbers (``prefix`` prepended to each key)."""
        for k, v in values.items():
            self.number(prefix + k, v)

    def verdict(self, key: str, criterion: str, value: Any) -> bool:
        """Apply the spec's criterion ``criterion`` to ``value`` and record the outcome.

        Records a :class:`~labsuite.experiments.verdicts.Verdict` in :attr:`verdicts`,
        ``numbers[key] = passed`` and ``numbers[key + "_value"] = value``.

        Parameters
        ----------
        key : str
            Numbers key of the outcome (``"q1.regulates"``), unique within the experiment.
        criterion : str
            Name of a criterion of ``spec.criteria`` (the kind's defaults merged with the spec's ``[criteria]``).
        value : float
            The measured value, in the criterion's unit (NaN: not measurable, fails).

        Returns
        -------
        bool
            Whether the criterion holds.

        Raises
        ------
        InputError
            ``criterion`` is not declared for this experiment, or ``key`` was already recorded.
        """
        from labsuite.errors import InputError, suggest

        crit = self.spec.criteria.get(criterion)
        if crit is None:
            declared = ", ".join(self.spec.criteria) or "(none)"
            hint = suggest(criterion, self.spec.criteria)
            raise InputError(f"experiment '{self.spec.name}': criterion '{criterion}'{hint}"
                             f" is not declared by kind '{self.spec.kind}' nor in the spec's [criteria]; "
                             f"declared: {declared}")
        if any(v.key == key for v in self.verdicts):
            raise InputError(f"experiment '{self.spec.name}': verdict key '{key}' recorded twice")
        if isinstance(value, np.generic):
            value = value.item()
        try:
            fval = float(value)
        except (TypeError, ValueError):
            fval = float("nan")
        passed = bool(evaluate(crit, fval))
        self.verdicts.append(Verdict(key=key, criterion=criterion, value=fval, op=crit.op,
                                     threshold=float(crit.threshold), unit=crit.unit, passed=passed))
        self.numbers[key] = passed
        self.numbers[key + "_value"] = fval
        return passed

    def table(self, key: str, caption_key: str, columns: Sequence[str], rows: Iterable[Sequence[Any]], *,
              units: Sequence[str] = (), **caption_params: Any) -> Table:
        """Add a table."""
        def cell(v):
            return v.item() if isinstance(v, np.generic) else v

        t = Table(key=key, caption_key=caption_key, columns=tuple(columns),
                  rows=tuple(tuple(cell(c) for c in r) for r in rows), units=tuple(units),
                  caption_params=dict(caption_params))
        self.tables.append(t)
        return t

    def figure(self, key: str, caption_key: str, panels: Sequence[Panel], *, ncols: int = 1,
               **caption_params: Any) -> FigureSpec:
        """Add a figure."""
        f = FigureSpec(key=key, caption_key=caption_key, panels=tuple(panels), ncols=ncols,
                       caption_params=dict(caption_params))
        self.figures.append(f)
        return f

    def finding(self, key: str, **params: Any) -> Finding:
        """Add a computed discussion sentence (message key + parameters)."""
        clean = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in params.items()}
        f = Finding(key, clean)
        self.findings.append(f)
        return f


def line(x, y, label: str = "", style: str = "-", *, max_points: int = 2000) -> Line:
    """A :class:`Line`, decimated to at most ``max_points`` (keeps the report data small)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.size > max_points:
        idx = np.unique(np.linspace(0, x.size - 1, max_points).round().astype(int))
        x, y = x[idx], y[idx]
    return Line(x=x, y=y, label=label, style=style)


def grid(x_values, y_values) -> Line:
    """The axes grids of a heatmap panel (columns ``x_values``, rows ``y_values``), as the renderer expects."""
    return Line(x=np.asarray(x_values, dtype=float), y=np.asarray(y_values, dtype=float), label="grid")


def panel(lines: Sequence[Line], xlabel: str = "t [s]", ylabel: str = "", **kw: Any) -> Panel:
    """A :class:`Panel` (keyword options as in :class:`Panel`)."""
    return Panel(lines=tuple(lines), xlabel=xlabel, ylabel=ylabel, **kw)


def figure(key: str, caption_key: str, panels: Sequence[Panel], **kw: Any) -> FigureSpec:
    """A free-standing :class:`FigureSpec`."""
    return FigureSpec(key=key, caption_key=caption_key, panels=tuple(panels), **kw)
