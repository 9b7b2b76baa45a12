"""Result records of an experiment: the contract between ``experiments/`` and ``report/``.

An experiment produces numbers (flat, JSON-serializable, stable keys), tables, declarative
figure specifications (rendered by ``report/figures.py``; no matplotlib here), and findings:
computed discussion sentences as message keys plus parameters, translated by the report's
message catalogs (language lives only in the report layer).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labsuite.experiments.verdicts import Verdict, verdict_to_dict

__all__ = ["Line", "Panel", "FigureSpec", "Table", "Finding", "ExperimentResult", "to_jsonable"]


@dataclass(frozen=True)
class Line:
    """One curve of a panel.

    Parameters
    ----------
    x, y : ndarray
        Data (same length); units are those of the panel's axis labels.
    label : str
        Legend label (language-neutral: symbols, design names such as ``"Q1 R2"``).
    style : str
        ``"-"`` solid, ``"--"`` dashed, ``":"`` dotted, ``"."`` markers, ``"step"`` staircase.
    """

    x: np.ndarray
    y: np.ndarray
    label: str = ""
    style: str = "-"


@dataclass(frozen=True)
class Panel:
    """One axes of a figure.

    Parameters
    ----------
    lines : sequence of Line
        Curves.
    xlabel, ylabel : str
        Language-neutral axis labels with units, e.g. ``"t [s]"``, ``"φ [rad]"``.
    title : str
        Optional short language-neutral title.
    kind : str
        ``"line"`` (default), ``"bar"`` (x = category positions, y = heights; ``categories`` labels),
        ``"heatmap"`` (``z`` matrix over ``x``/``y`` grids) or ``"semilogy"``/``"loglog"``.
    categories : sequence of str
        Category names for bars / heatmap ticks.
    z : ndarray, optional
        Heatmap values, shape (len(y), len(x)).
    hlines : sequence of (value, label)
        Horizontal reference lines (bounds, set-points).
    """

    lines: tuple[Line, ...] = ()
    xlabel: str = ""
    ylabel: str = ""
    title: str = ""
    kind: str = "line"
    categories: tuple[str, ...] = ()
    z: np.ndarray | None = None
    hlines: tuple[tuple[float, str], ...] = ()


@dataclass(frozen=True)
class FigureSpec:
    """A figure: panels in a grid plus a caption message key.

    Parameters
    ----------
    key : str
        Stable identifier, unique within the experiment (file name stem).
    caption_key : str
        Message key of the caption in the report catalogs.
    panels : sequence of Panel
        Panels, filled row by row.
    ncols : int
        Grid columns.
    caption_params : mapping
        Parameters formatted into the caption.
    """

    key: str
    caption_key: str
    panels: tuple[Panel, ...]
    ncols: int = 1
    caption_params: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Table:
    """A table with a caption message key.

    Parameters
    ----------
    key : str
        Stable identifier within the experiment.
    caption_key : str
        Message key of the caption.
    columns : sequence of str
        Column headers (language-neutral: symbols, or message keys prefixed with ``"@"``).
    rows : sequence of sequence
        Cells (numbers or strings).
    units : sequence of str
        Unit of each column (empty where none).
    caption_params : mapping
        Parameters formatted into the caption.
    """

    key: str
    caption_key: str
    columns: tuple[str, ...]
    rows: tuple[tuple[Any, ...], ...]
    units: tuple[str, ...] = ()
    caption_params: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Finding:
    """A computed discussion sentence: message key + parameters (e.g. ``("lqr.J_change_R", {"pct": 34.2})``)."""

    key: str
    params: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ExperimentResult:
    """Everything one experiment produced.

    Parameters
    ----------
    name : str
        Experiment name (``"guide-3.2.7-lqr-sweep"``).
    title_key : str
        Message key of the title.
    section : str
        Document section it implements (``"guide 3.2 item 7"``).
    status : str
        ``"ok"`` or ``"failed"``.
    error : str or None
        The error message of a failed experiment.
    numbers : mapping
        Flat ``key -> JSON scalar`` (stable, documented keys; units in the key names).
    tables, figures, findings : sequences
        See :class:`Table`, :class:`FigureSpec`, :class:`Finding`.
    verdicts : sequence of Verdict
        Every criterion evaluated (:mod:`labsuite.experiments.verdicts`), in evaluation order.
    meta : mapping
        Seed, spec, hashes, versions, wall time.
    """

    name: str
    title_key: str
    section: str
    status: str = "ok"
    error: str | None = None
    numbers: Mapping[str, Any] = field(default_factory=dict)
    tables: tuple[Table, ...] = ()
    figures: tuple[FigureSpec, ...] = ()
    findings: tuple[Finding, ...] = ()
    meta: Mapping[str, Any] = field(default_factory=dict)
    verdicts: tuple[Verdict, ...] = ()

    def to_json_dict(self) -> dict[str, Any]:
        """JSON-serializable dict (figure data omitted; arrays go to the NPZ file)."""
        return {
            "name": self.name, "title_key": self.title_key, "section": self.section, "status": self.status,
            "error": self.error, "numbers": to_jsonable(dict(self.numbers)),
            "tables": [to_jsonable(asdict(t)) for t in self.tables],
            "figures": [{"key": f.key, "caption_key": f.caption_key,
                         "caption_params": to_jsonable(dict(f.caption_params))} for f in self.figures],
            "findings": [{"key": f.key, "params": to_jsonable(dict(f.params))} for f in self.findings],
            "meta": to_jsonable(dict(self.meta)),
            "verdicts": [verdict_to_dict(v) for v in self.verdicts],
        }

    def write_json(self, path: str | Path) -> None:
        """Write :meth:`to_json_dict` to ``path`` (UTF-8, sorted keys, stable)."""
        Path(path).write_text(json.dumps(self.to_json_dict(), indent=2, sort_keys=True, ensure_ascii=False),
                              encoding="utf-8")


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, tuples and non-finite floats into JSON-safe values (NaN/inf -> None)."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, Sequence) and not isinstance(obj, str | bytes):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, complex):
        return {"re": to_jsonable(obj.real), "im": to_jsonable(obj.imag)}
    return obj
