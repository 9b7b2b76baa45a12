"""The verdict API: criteria parsing (defaults + spec override), evaluation, Context.verdict, serialization."""

from __future__ import annotations

import math

import pytest

from labsuite.errors import InputError
from labsuite.experiments.context import Context
from labsuite.experiments.registry import KINDS, kind, load_kinds
from labsuite.experiments.results import ExperimentResult
from labsuite.experiments.spec import parse_spec
from labsuite.experiments.store import load_result, write_result
from labsuite.experiments.verdicts import Criterion, evaluate, parse_criteria

BASE = {"name": "t", "kind": "test.verdicts", "section": "s", "title_key": "k", "seed": 1, "plant": "twin-rotor"}


@pytest.fixture(scope="module", autouse=True)
def _test_kind():
    load_kinds()

    @kind("test.verdicts", criteria={"small": {"op": "<=", "threshold": 0.02, "unit": "rad",
                                               "description": "max |e| over the last 20 % of the run"}})
    def _fn(ctx):  # pragma: no cover - never run
        pass

    yield
    KINDS.pop("test.verdicts", None)


@pytest.mark.parametrize(("op", "value", "expected"), [
    ("<", 0.01, True), ("<", 0.02, False), ("<=", 0.02, True), (">", 0.02, False), (">=", 0.02, True),
    ("<", math.nan, False), (">", math.nan, False), ("<", math.inf, False), (">", math.inf, True),
    ("<=", "not a number", False), ("<=", None, False),
])
def test_evaluate_exact_comparisons_never_raise(op, value, expected):
    assert evaluate(Criterion("c", op, 0.02), value) is expected


def test_parse_criteria_collects_every_problem():
    problems: list[str] = []
    out = parse_criteria({"a": {"op": "=", "threshold": 1}, "b": {"threshold": "x", "op": "<"},
                          "c": {"op": "<"}, "d": 3, "e": {"op": "<", "threshold": 1, "colour": "red"}},
                         where="x.toml: [criteria]", problems=problems)
    text = "\n".join(problems)
    assert "x.toml: [criteria].a.op = '='" in text
    assert "[criteria].b.threshold = 'x': expected a number" in text
    assert "[criteria].c: missing field 'threshold'" in text
    assert "[criteria].d = 3" in text
    assert "unknown field 'colour'" in text
    assert out == {}


def test_spec_criteria_merge_over_kind_defaults_and_enter_digest():
    plain = parse_spec(BASE)
    assert plain.criteria["small"] == Criterion("small", "<=", 0.02, "rad", "max |e| over the last 20 % of the run")
    tuned = parse_spec(BASE | {"criteria": {"small": {"threshold": 0.05}, "fast": {"op": "<", "threshold": 8,
                                                                                    "unit": "s"}}})
    assert tuned.criteria["small"].threshold == 0.05 and tuned.criteria["small"].unit == "rad"
    assert tuned.criteria["fast"] == Criterion("fast", "<", 8.0, "s", "")
    assert tuned.digest() != plain.digest()
    assert parse_spec(tuned.to_dict()).criteria == tuned.criteria  # round trip through to_dict
    with pytest.raises(InputError) as exc:
        parse_spec(BASE | {"criteria": {"small": {"op": "=="}}}, source="y.toml")
    assert "y.toml: [criteria].small.op" in str(exc.value)


def test_context_verdict_records_numbers_and_rejects_undeclared(tmp_path):
    ctx = Context(parse_spec(BASE))
    assert ctx.verdict("q1.small", "small", 0.01) is True
    assert ctx.verdict("q2.small", "small", float("nan")) is False
    assert ctx.numbers["q1.small"] is True and ctx.numbers["q1.small_value"] == 0.01
    assert ctx.verdicts[0].op == "<=" and ctx.verdicts[0].threshold == 0.02 and ctx.verdicts[0].unit == "rad"
    with pytest.raises(InputError, match="experiment 't': criterion 'smal'.*did you mean 'small'"):
        ctx.verdict("q3", "smal", 0.0)
    with pytest.raises(InputError, match="recorded twice"):
        ctx.verdict("q1.small", "small", 0.0)
    res = ExperimentResult(name="t", title_key="k", section="s", numbers=ctx.numbers, verdicts=tuple(ctx.verdicts))
    assert res.to_json_dict()["verdicts"][1]["value"] is None  # NaN -> null in JSON
    back = load_result(write_result(res, tmp_path / "r"))
    assert back.verdicts[0] == ctx.verdicts[0]
    assert math.isnan(back.verdicts[1].value) and back.verdicts[1].passed is False


def test_docs_list_every_criterion_of_every_shipped_spec():
    # docs/experiments.md's criteria section is generated from the specs; regenerate it with
    # `python -m labsuite.experiments.verdicts --write docs/experiments.md` after changing a criterion
    from pathlib import Path

    from labsuite.experiments.verdicts import update_doc

    doc = Path(__file__).resolve().parents[3] / "docs" / "experiments.md"
    assert update_doc(str(doc), write=False), "docs/experiments.md criteria section is stale"
