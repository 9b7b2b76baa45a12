"""Assignment specs and per-student variants."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from labsuite.errors import InputError
from labsuite.grading.spec import load_assignment, parse_assignment
from labsuite.grading.variants import read_secret, student_parameters, student_rng


@pytest.mark.parametrize("name", ["twin-rotor-lqg", "helicopter-delay"])
def test_shipped_assignments_load(name):
    spec = load_assignment(name)
    assert spec.plant in ("twin-rotor", "helicopter-3dof")
    assert spec.max_score == sum(t.points for t in spec.tasks) > 0


def test_bad_spec_lists_every_problem(twin_raw):
    raw = copy.deepcopy(twin_raw)
    raw["assignment"]["plnt"] = "x"
    raw["variants"]["spread"]["K_ph"] = 0.1
    raw["design"]["Q"] = [1.0, 2.0]
    raw["tasks"][0]["kind"] = "operating_pt"
    loop = next(t for t in raw["tasks"] if t["kind"] == "closed_loop")
    loop["checks"]["stable"]["points"] = 99
    with pytest.raises(InputError) as exc:
        parse_assignment(raw, source="bad.toml")
    text = str(exc.value)
    assert len(exc.value.problems) >= 5
    for fragment in ("unknown key 'plnt'", "did you mean 'K_phi'", "Q: shape (2, 2)", "unknown kind 'operating_pt'",
                     "add up to"):
        assert fragment in text


def test_variants_deterministic_and_distinct(secret):
    spec = load_assignment("twin-rotor-lqg")
    a1, a2 = student_parameters(spec, "s001", secret), student_parameters(spec, "s001", secret)
    b = student_parameters(spec, "s002", secret)
    c = student_parameters(spec, "s001", secret + b"x")
    assert a1 == a2
    nominal = spec.plant_model().parameter_values
    for name, spread in spec.spread.items():
        assert a1[name] != b[name] and a1[name] != c[name]
        # rtol 0: the perturbation factor is 1 + s*U(-1, 1), bounded by construction
        assert abs(a1[name] / nominal[name] - 1.0) <= spread
    assert all(a1[k] == nominal[k] for k in nominal if k not in spec.spread)


def test_rng_is_hmac_of_id_and_assignment(secret):
    x = student_rng("a", "s1", secret).uniform(size=3)
    assert not np.array_equal(x, student_rng("b", "s1", secret).uniform(size=3))
    with pytest.raises(InputError, match="at least 16"):
        student_rng("a", "s1", b"short")
    with pytest.raises(InputError, match="student id"):
        student_rng("a", "../etc", secret)


def test_read_secret(tmp_path):
    with pytest.raises(InputError, match="LABSUITE_GRADING_SECRET"):
        read_secret(env={})
    assert read_secret(env={"LABSUITE_GRADING_SECRET": "x" * 20}) == b"x" * 20
    f = tmp_path / "s"
    f.write_text("y" * 20 + "\n")
    assert read_secret(env={}, secret_file=f) == b"y" * 20
