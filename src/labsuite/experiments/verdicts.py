"""Computed verdicts: every qualitative claim of a finding follows from a stated criterion on a number.

A *criterion* is declared by an experiment kind (``@kind(..., criteria={...})``) and may be overridden
in a spec file's top-level ``[criteria]`` table::

    [criteria]
    regulates = { op = "<=", threshold = 0.02, unit = "rad", description = "max |e| over the last 20 % of the run" }

An experiment evaluates it with :meth:`labsuite.experiments.context.Context.verdict`, which records a
:class:`Verdict` (criterion, measured value, comparison, outcome) in the result; the report shows every
verdict in the experiment's criteria table, and findings choose their wording from the outcome.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from labsuite.errors import suggest

__all__ = ["Criterion", "Verdict", "OPS", "evaluate", "parse_criteria", "verdict_to_dict", "verdict_from_dict"]

#: The comparison operators a criterion may use (``value OP threshold`` passes).
OPS = ("<", "<=", ">", ">=")

_FIELDS = {"op": (str,), "threshold": (int, float), "unit": (str,), "description": (str,)}


@dataclass(frozen=True)
class Criterion:
    """A pass/fail rule on one measured number: ``value OP threshold``.

    Parameters
    ----------
    name : str
        Criterion name, unique within an experiment (``"regulates"``).
    op : str
        One of ``"<"``, ``"<="``, ``">"``, ``">="``.
    threshold : float
        The threshold, in ``unit``.
    unit : str
        Unit of the value and threshold (``"rad"``, ``"s"``, ``""`` for dimensionless).
    description : str
        One English line: what is measured and over which window.
    """

    name: str
    op: str
    threshold: float
    unit: str = ""
    description: str = ""

    def to_dict(self) -> dict[str, Any]:
        """The spec-file form (``{op, threshold, unit, description}``)."""
        return {"op": self.op, "threshold": float(self.threshold), "unit": self.unit,
                "description": self.description}


@dataclass(frozen=True)
class Verdict:
    """The outcome of one criterion on one measured value.

    Parameters
    ----------
    key : str
        Numbers key of the outcome (``"q1.regulates"``; the value is under ``key + "_value"``).
    criterion : str
        Name of the criterion applied.
    value : float
        Measured value, in ``unit`` (NaN when it could not be measured).
    op, threshold, unit
        Copied from the criterion.
    passed : bool
        ``evaluate(criterion, value)``.
    """

    key: str
    criterion: str
    value: float
    op: str
    threshold: float
    unit: str
    passed: bool


def evaluate(criterion: Criterion, value: float) -> bool:
    """Whether ``value OP threshold`` holds; NaN (and any non-number) fails; never raises.

    ``inf < threshold`` is False and ``inf > threshold`` True, as IEEE comparisons give.
    """
    try:
        v = float(value)
        t = float(criterion.threshold)
    except (TypeError, ValueError):
        return False
    if math.isnan(v) or math.isnan(t):
        return False
    op = criterion.op
    if op == "<":
        return v < t
    if op == "<=":
        return v <= t
    if op == ">":
        return v > t
    if op == ">=":
        return v >= t
    return False


def parse_criteria(data: Any, *, where: str, problems: list[str],
                   defaults: Mapping[str, Criterion] | None = None) -> dict[str, Criterion]:
    """Validate a ``[criteria]`` table (name -> ``{op, threshold, unit, description}``), merged over ``defaults``.

    An entry naming a default criterion may give only the fields it changes (``{ threshold = 0.03 }``);
    a new entry needs at least ``op`` and ``threshold``. Problems are appended to ``problems`` (each names
    ``where``, the criterion, the field, the value and what was expected); invalid entries are dropped.

    Parameters
    ----------
    data : mapping or None
        The parsed table (``None``: only the defaults).
    where : str
        Origin used in the messages (``"spec.toml: [criteria]"``).
    problems : list of str
        Collector of problems.
    defaults : mapping, optional
        The kind's criteria.

    Returns
    -------
    dict
        Name -> :class:`Criterion` (defaults first, in their order).
    """
    out: dict[str, Criterion] = dict(defaults or {})
    if data is None:
        return out
    if not isinstance(data, Mapping):
        problems.append(f"{where} = {data!r}: expected a table of name = {{ op, threshold, unit, description }}")
        return out
    for name, entry in data.items():
        if isinstance(entry, Criterion):
            entry = entry.to_dict()
        if not isinstance(entry, Mapping):
            problems.append(f"{where}.{name} = {entry!r}: expected a table {{ op = \"<=\", threshold = 0.02, "
                            "unit = \"rad\", description = \"...\" }")
            continue
        base = out.get(name)
        ok = True
        for key, value in entry.items():
            if key not in _FIELDS:
                problems.append(f"{where}.{name}: unknown field '{key}'{suggest(key, _FIELDS)}; expected one of "
                                f"{', '.join(_FIELDS)}")
                ok = False
                continue
            types = _FIELDS[key]
            if isinstance(value, bool) or not isinstance(value, types):
                expected = "a number" if key == "threshold" else "a string"
                problems.append(f"{where}.{name}.{key} = {value!r}: expected {expected}")
                ok = False
        op = entry.get("op", base.op if base else None)
        if isinstance(op, str) and op not in OPS:
            problems.append(f"{where}.{name}.op = {op!r}: expected one of {', '.join(repr(o) for o in OPS)}")
            ok = False
        if base is None:
            for key in ("op", "threshold"):
                if key not in entry:
                    problems.append(f"{where}.{name}: missing field '{key}' (a new criterion needs op and threshold)")
                    ok = False
        thr = entry.get("threshold", base.threshold if base else None)
        if ok and isinstance(thr, int | float) and not isinstance(thr, bool) and math.isnan(float(thr)):
            problems.append(f"{where}.{name}.threshold = nan: expected a finite number or +-inf")
            ok = False
        if not ok:
            continue
        out[name] = Criterion(name=str(name), op=str(op), threshold=float(thr),
                              unit=str(entry.get("unit", base.unit if base else "")),
                              description=str(entry.get("description", base.description if base else "")))
    return out


def verdict_to_dict(v: Verdict) -> dict[str, Any]:
    """JSON form of a verdict (non-finite value -> ``None``)."""
    val = float(v.value)
    thr = float(v.threshold)
    return {"key": v.key, "criterion": v.criterion, "value": val if math.isfinite(val) else None, "op": v.op,
            "threshold": thr if math.isfinite(thr) else (None if math.isnan(thr) else str(thr)), "unit": v.unit,
            "passed": bool(v.passed)}


def verdict_from_dict(d: Mapping[str, Any]) -> Verdict:
    """Inverse of :func:`verdict_to_dict` (``None`` value -> NaN)."""
    val = d.get("value")
    thr = d.get("threshold")
    return Verdict(key=str(d["key"]), criterion=str(d["criterion"]),
                   value=float("nan") if val is None else float(val), op=str(d["op"]),
                   threshold=float("nan") if thr is None else float(thr), unit=str(d.get("unit", "")),
                   passed=bool(d["passed"]))


#: Markers of the generated criteria section in docs/experiments.md.
DOC_BEGIN = ("<!-- criteria:begin (generated by `python -m labsuite.experiments.verdicts --write "
             "docs/experiments.md`) -->")
DOC_END = "<!-- criteria:end -->"

_OP_TEXT = {"<": "<", "<=": "≤", ">": ">", ">=": "≥"}


def criteria_markdown() -> str:
    """The criteria of every shipped spec (kind defaults merged with the spec's ``[criteria]``) as markdown:
    one table per experiment, ``criterion | passes when | unit | what is measured``."""
    from labsuite.experiments.registry import shipped_specs
    from labsuite.experiments.spec import load_spec

    out = []
    for name, path in shipped_specs().items():
        spec = load_spec(path)
        if not spec.criteria:
            continue
        out += [f"#### {name}", "", "| criterion | passes when | unit | what is measured |", "|---|---|---|---|"]
        for c in spec.criteria.values():
            desc = c.description.replace("|", "\\|")
            out.append(f"| `{c.name}` | value {_OP_TEXT.get(c.op, c.op)} {c.threshold:.10g} | {c.unit or '—'} | "
                       f"{desc} |")
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def update_doc(path: str, *, write: bool) -> bool:
    """Whether the generated section of ``path`` is current; with ``write``, rewrite it (returns True)."""
    from pathlib import Path

    p = Path(path)
    text = p.read_text(encoding="utf-8")
    head, sep1, rest = text.partition(DOC_BEGIN)
    _, sep2, tail = rest.partition(DOC_END)
    if not (sep1 and sep2):
        raise ValueError(f"{path}: markers {DOC_BEGIN!r} ... {DOC_END!r} not found")
    new = f"{head}{DOC_BEGIN}\n\n{criteria_markdown()}\n{DOC_END}{tail}"
    if write and new != text:
        p.write_text(new, encoding="utf-8")
        return True
    return new == text


if __name__ == "__main__":  # pragma: no cover - documentation helper
    import sys

    args = sys.argv[1:]
    if args[:1] == ["--write"] and len(args) == 2:
        update_doc(args[1], write=True)
    else:
        print(criteria_markdown(), end="")
