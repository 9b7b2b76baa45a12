"""The conclusions chapter, computed from the experiments' verdicts and results (never templated claims).

What worked (experiments whose every verdict passed), what did not (each failed verdict with its measured
value and requirement, each failed experiment with its error), the choices the pipeline made (numbers named
``selected.*`` / ``chosen.*``) and, for the rig chapter, the differences between model and rig with their
explanation: the findings that state a verdict (``params["verdict"]``) of the rig experiments.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from markupsafe import Markup

from labsuite.experiments.results import ExperimentResult

__all__ = ["Conclusions", "build_conclusions"]


@dataclass
class Conclusions:
    """What the conclusions template shows (views of :mod:`labsuite.report.render`)."""

    n_experiments: int
    n_failed_experiments: int
    n_verdicts: int
    n_failed_verdicts: int
    #: (experiment view, number of verdicts) of the experiments whose every verdict passed
    worked: list[tuple[Any, int]] = field(default_factory=list)
    #: experiment views without verdicts that completed (shown as "completed, no criterion")
    no_criteria: list[Any] = field(default_factory=list)
    #: (experiment view, [criteria rows of the failed verdicts])
    did_not: list[tuple[Any, list[list[Markup]]]] = field(default_factory=list)
    failed_experiments: list[Any] = field(default_factory=list)
    #: (experiment view, number key, value) of the choices made
    choices: list[tuple[Any, str, Any]] = field(default_factory=list)
    #: (experiment view, finding HTML, verdict passed or None) of the rig chapter
    rig_vs_model: list[tuple[Any, Markup, bool | None]] = field(default_factory=list)


def build_conclusions(results: Mapping[str, ExperimentResult], views: Mapping[str, Any], *,
                      chapter_of_view: Mapping[str, str], verdict_cells) -> Conclusions:
    """Compute the conclusions from ``results`` (the views give titles, anchors and translated findings).

    Parameters
    ----------
    results : mapping
        Experiment name -> result.
    views : mapping
        Experiment name -> :class:`~labsuite.report.render.ExperimentView`.
    chapter_of_view : mapping
        Experiment name -> chapter key.
    verdict_cells : callable
        ``verdict_cells(verdict) -> [key, criterion, value, requirement]`` (formatted cells).
    """
    names = [n for n in views if n in results]
    verdicts = [v for n in names for v in results[n].verdicts]
    out = Conclusions(n_experiments=len(names), n_failed_experiments=sum(results[n].status != "ok" for n in names),
                      n_verdicts=len(verdicts), n_failed_verdicts=sum(not v.passed for v in verdicts))
    for n in names:
        r, ev = results[n], views[n]
        if r.status != "ok":
            out.failed_experiments.append(ev)
        if r.verdicts:
            bad = [verdict_cells(v) for v in r.verdicts if not v.passed]
            if bad:
                out.did_not.append((ev, bad))
            elif r.status == "ok":
                out.worked.append((ev, len(r.verdicts)))
        elif r.status == "ok":
            out.no_criteria.append(ev)
        for k, v in r.numbers.items():
            head = k.split(".")[0]
            if head in ("selected", "chosen") and not isinstance(v, Sequence | Mapping):
                out.choices.append((ev, k, v))
        if chapter_of_view.get(n) == "rig":
            by_key = {v.key: v.passed for v in r.verdicts}
            for f, html in zip(r.findings, ev.findings, strict=False):
                key = f.params.get("verdict") if isinstance(f.params, Mapping) else None
                if isinstance(key, str):
                    out.rig_vs_model.append((ev, html, by_key.get(key)))
    return out
