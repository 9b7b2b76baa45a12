"""Hostile answer files never crash the grader: a specific feedback line or a clear CLI error (issue 13)."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from labsuite.cli import main
from labsuite.errors import InputError
from labsuite.grading.grade import find_submissions, grade_submission
from labsuite.grading.reference import compute_reference
from labsuite.grading.solution import reference_answers, to_toml
from labsuite.grading.submission import load_submission, parse_answers
from labsuite.grading.variants import student_parameters

HUGE = int("9" * 401)  # 401 digits: parses, but float(HUGE) raises OverflowError


@pytest.fixture(scope="module")
def answers(twin_numeric, secret):
    ref = compute_reference(twin_numeric, student_parameters(twin_numeric, "s007", secret))
    return reference_answers(twin_numeric, ref)


def _grade(spec, secret, tmp_path, name: str, text: str):
    sub = tmp_path / "sub"
    sub.mkdir(exist_ok=True)
    for old in sub.iterdir():
        old.unlink()
    (sub / name).write_text(text)
    out = tmp_path / "out"
    r = grade_submission(sub, spec, secret=secret, student_id="s007", out_dir=out, feedback=False)
    data = json.loads((out / "results.json").read_text())
    assert 0.0 <= data["score"] <= spec.max_score
    return r, {t.task_id: t for t in r.tests}


@pytest.mark.parametrize("fmt", ["toml", "json"])
def test_huge_integer_is_a_feedback_line(twin_numeric, secret, tmp_path, answers, fmt):
    a = json.loads(json.dumps(answers))
    a["op"]["x0"][4] = HUGE
    a["student_id"] = HUGE
    text = to_toml(a) if fmt == "toml" else json.dumps(a)
    r, tests = _grade(twin_numeric, secret, tmp_path, f"answers.{fmt}", text)
    assert tests["op"].score == 0.0 and "too large for a number" in tests["op"].output, tests["op"].output
    assert tests["lqr"].score == tests["lqr"].max_score  # the other tasks are graded
    assert any("graded as 's007'" in n for n in r.meta["notes"])


@pytest.mark.parametrize(("name", "text", "fragment"), [
    ("answers.json", '{"op": {"x0": ' + "9" * 5000 + "}}", "invalid JSON syntax"),  # Python's str-digits limit
    ("answers.toml", "[op]\nx0 = " + "9" * 5000 + "\n", "invalid TOML syntax"),
    ("answers.json", "[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ("answers.toml", "x = " + "[" * 100_000 + "]" * 100_000 + "\n", "nested too deeply"),
])
def test_unreadable_answers_are_a_submission_problem(twin_numeric, secret, tmp_path, name, text, fragment):
    r, tests = _grade(twin_numeric, secret, tmp_path, name, text)
    assert any(fragment in p for p in r.problems), r.problems
    assert r.score == 0.0 and all("no readable answers" in t.output for t in tests.values())


def test_deep_and_odd_values_in_a_field(twin_numeric, secret, tmp_path, answers):
    a = json.loads(json.dumps(answers))
    deep = 1.0
    for _ in range(500):
        deep = [deep]
    a["op"]["x0"] = deep
    a["lqr"]["K"] = [[{"a": 1}] * 8] * 2
    a["cost"]["J"] = float("nan")
    r, tests = _grade(twin_numeric, secret, tmp_path, "answers.json", json.dumps(a))
    assert tests["op"].score == 0.0 and "0 points" in tests["op"].output
    assert tests["lqr"].score == 0.0 and "expected a number, got dict" in tests["lqr"].output
    assert tests["cost"].score == 0.0 and "not a finite number" in tests["cost"].output


def test_duplicate_student_ids_are_an_error(tmp_path):
    (tmp_path / "alice").mkdir()
    (tmp_path / "alice.zip").write_bytes(b"PK")
    (tmp_path / "bob").mkdir()
    with pytest.raises(InputError) as exc:
        find_submissions(tmp_path)
    assert exc.value.problems == (f"{tmp_path}: student id 'alice' is given by alice and alice.zip; keep exactly one",)


def test_missing_paths_exit_nonzero(tmp_path, monkeypatch, capsys, secret):
    monkeypatch.setenv("LABSUITE_GRADING_SECRET", secret.decode())
    assert main(["grade", str(tmp_path / "nope"), "--assignment", "twin-rotor-lqg"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["grade-all", str(tmp_path / "nope"), "--assignment", "twin-rotor-lqg", "--out",
                 str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert load_submission(tmp_path / "nope").problems[0].endswith("does not exist")  # the API keeps a line


# -- fuzzing -------------------------------------------------------------------------------------------------
_scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.integers(min_value=-(10**420), max_value=10**420),
                     st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
_values = st.recursive(_scalars, lambda kids: st.lists(kids, max_size=9) | st.dictionaries(st.text(max_size=4), kids,
                                                                                           max_size=4), max_leaves=40)
_FIELDS = ["x0", "u0", "A", "B", "ctrb_rank", "obsv_rank", "unobservable_modes", "K", "P", "L", "J"]
_TASKS = ["op", "A", "B", "ranks", "lqr", "cost", "kalman", "student_id", "zz"]
_answers = st.dictionaries(st.sampled_from(_TASKS), st.dictionaries(st.sampled_from(_FIELDS), _values, max_size=4)
                           | _values, max_size=6)


def _assert_graded_or_input_error(spec, secret, tmp_path, name: str, data: bytes):
    sub = tmp_path / "fuzz"
    sub.mkdir(exist_ok=True)
    for old in sub.iterdir():
        old.unlink()
    (sub / name).write_bytes(data)
    out = tmp_path / "fuzz-out"
    (out / "results.json").unlink(missing_ok=True)
    try:
        r = grade_submission(sub, spec, secret=secret, student_id="s007", out_dir=out, feedback=False)
    except InputError:
        return
    res = json.loads((out / "results.json").read_text())
    assert math.isfinite(res["score"]) and 0.0 <= r.score <= spec.max_score


@seed(13)
@settings(max_examples=25, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(answers=_answers)
def test_fuzz_json_answers_always_graded(twin_numeric, secret, tmp_path, answers):
    text = json.dumps(answers, allow_nan=True).encode()
    _assert_graded_or_input_error(twin_numeric, secret, tmp_path, "answers.json", text)


@seed(13)
@settings(max_examples=25, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(cut=st.integers(min_value=0, max_value=4000), insert=st.text(max_size=12), keep=st.integers(0, 3))
def test_fuzz_toml_answers_always_graded(twin_numeric, secret, tmp_path, answers, cut, insert, keep):
    """The reference answers.toml with a random edit (truncation, insertion, deletion) at a random place."""
    text = to_toml(answers)
    i = cut % (len(text) + 1)
    text = text[:i] + insert + text[i + keep:]
    _assert_graded_or_input_error(twin_numeric, secret, tmp_path, "answers.toml", text.encode("utf-8", "replace"))
    assert parse_answers("answers.toml", text.encode("utf-8", "replace")) is not None
