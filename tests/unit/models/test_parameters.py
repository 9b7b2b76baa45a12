"""Parameter files: shipped files load, user mistakes give one error listing every problem."""

from __future__ import annotations

import pytest

from labsuite.errors import InputError
from labsuite.models import PLANTS, get_plant, load_parameter_file, parameter_file_path


@pytest.mark.parametrize("name", list(PLANTS))
def test_shipped_parameter_file_matches_nominal_values(name):
    mod = PLANTS[name]
    values = load_parameter_file(parameter_file_path(name), mod.PARAMETERS)
    assert values == {q.name: q.value for q in mod.PARAMETERS}  # same literals, exact


def test_bad_parameter_file_lists_every_problem(tmp_path):
    text = parameter_file_path("twin-rotor").read_text(encoding="utf-8")
    text = text.replace("m_er = { value = 0.228", "m_er = { value = -0.228")
    text = text.replace("L_e = { value = 0.24", "L_e = { value = nan")
    text = text.replace("d = { value = 0.05, unit = \"m\" }", "d = { value = 0.05, unit = \"mm\" }")
    text = "\n".join(line for line in text.splitlines() if not line.startswith("K_theta"))
    text += "\nK_phy = 1.0\n"
    path = tmp_path / "mine.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(InputError) as err:
        get_plant("twin-rotor", parameter_file=path)
    msg = str(err.value)
    assert len(err.value.problems) == 5, msg
    assert "'m_er' = -0.228 must be > 0" in msg
    assert "'L_e' = nan is not finite" in msg
    assert "unit 'mm', expected 'm'" in msg
    assert "missing parameter 'K_theta'" in msg
    assert "unknown parameter 'K_phy' (did you mean 'K_phi'?)" in msg


def test_invalid_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[parameters\n", encoding="utf-8")
    with pytest.raises(InputError, match="invalid TOML"):
        get_plant("twin-rotor", parameter_file=bad)
    with pytest.raises(InputError, match="does not exist"):
        get_plant("twin-rotor", parameter_file=tmp_path / "nope.toml")


def test_overrides_change_the_model():
    heavy = get_plant("twin-rotor", parameters={"m_er": 0.3})
    nominal = get_plant("twin-rotor")
    assert heavy.default_operating_point().x0[4] > nominal.default_operating_point().x0[4]
    with pytest.raises(InputError, match="unknown plant 'twin-rotr' \\(did you mean 'twin-rotor'\\?\\)"):
        get_plant("twin-rotr")
