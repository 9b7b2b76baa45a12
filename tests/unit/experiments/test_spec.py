"""Spec loading and validation: every problem listed, nearest keys suggested, defaults filled in."""

from __future__ import annotations

import pytest

from labsuite.errors import InputError
from labsuite.experiments.registry import KINDS, get_spec, load_kinds, shipped_specs
from labsuite.experiments.spec import load_spec, parse_spec

BASE = {"name": "t", "kind": "twin.operating_point", "section": "s", "title_key": "k", "seed": 1,
        "plant": "twin-rotor"}


def test_every_shipped_spec_loads_and_names_are_unique():
    specs = shipped_specs()
    # guide 3.1, 3.2.1-9, 3.3.1-8, paper 4.1-3, the paper's method on the guide's plant (twin-delay-pi)
    assert len(specs) == 1 + 9 + 8 + 3 + 1
    for name, path in specs.items():
        spec = load_spec(path)
        assert spec.name == name
        assert spec.kind in KINDS
        assert set(spec.params) == set(KINDS[spec.kind].defaults), name


def test_defaults_filled_and_types_normalized():
    spec = parse_spec(BASE | {"params": {"phi0_rad": 0}})
    assert isinstance(spec.params["phi0_rad"], float)
    assert spec.params["n_sweep"] == KINDS["twin.operating_point"].defaults["n_sweep"]


def test_unknown_keys_are_all_listed_with_suggestions():
    data = BASE | {"seeed": 3, "params": {"phi0_ra": 0.1, "n_sweep": "many"}}
    with pytest.raises(InputError) as exc:
        parse_spec(data, source="x.toml")
    text = str(exc.value)
    assert len(exc.value.problems) == 3
    assert "did you mean 'seed'" in text
    assert "did you mean 'phi0_rad'" in text
    assert "params.n_sweep" in text and "expected a number" in text


def test_missing_keys_unknown_kind_and_plant():
    with pytest.raises(InputError) as exc:
        parse_spec({"name": "t", "kind": "twin.lqr_swep", "plant": "twin-rotr"})
    text = str(exc.value)
    assert "missing key 'section'" in text and "missing key 'seed'" in text
    assert "did you mean 'twin.lqr_sweep'" in text
    assert "did you mean 'twin-rotor'" in text


def test_wrong_plant_for_kind_and_bad_parameter_override():
    with pytest.raises(InputError) as exc:
        parse_spec(BASE | {"plant": "helicopter-3dof", "parameters": {"K_f": -1.0}})
    text = str(exc.value)
    assert "needs plant 'twin-rotor'" in text
    assert "K_f" in text


def test_negative_seed_and_bool_for_number():
    with pytest.raises(InputError) as exc:
        parse_spec(BASE | {"seed": -1, "params": {"phi0_rad": True}})
    assert len(exc.value.problems) == 2


def test_toml_errors(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_spec(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [", encoding="utf-8")
    with pytest.raises(InputError, match="invalid TOML"):
        load_spec(bad)


def test_digest_stable_and_sensitive():
    a = get_spec("guide-3.2.3-operating-point")
    b = get_spec("guide-3.2.3-operating-point")
    assert a.digest() == b.digest()
    c = a.with_params(phi0_rad=0.1)
    assert c.digest() != a.digest()
    assert c.params["phi0_rad"] == 0.1


def test_unknown_experiment_name_suggests():
    with pytest.raises(InputError, match="did you mean 'guide-3.2.7-lqr-sweep'"):
        get_spec("guide-3.2.7-lqr-swep")


def test_kinds_all_registered():
    kinds = load_kinds()
    assert {"twin.lqr_sweep", "twin.kalman", "twin.lqg", "heli.lmi", "heli.sim", "twin.rig_step"} <= set(kinds)


def test_copy_names_and_user_specs(tmp_path):
    from labsuite.experiments.registry import copy_name, load_user_spec, shipped_specs

    base = "guide-3.2.9-lqg"
    assert copy_name(base, "my-lqg.toml") == f"{base}--my-lqg"
    assert copy_name(base, f"{base}.toml") == f"{base}--copy"
    assert copy_name(base, "dir/mi diseño (v2).toml") == f"{base}--mi-dise-o-v2"
    assert copy_name(base, f"{base}--v3.toml") == f"{base}--v3"
    assert load_user_spec(shipped_specs()[base]).name == base  # the shipped file itself is unchanged
    text = shipped_specs()[base].read_text(encoding="utf-8")
    p = tmp_path / "kept-name.toml"
    p.write_text(text, encoding="utf-8")
    spec = load_user_spec(p)
    assert (spec.name, spec.based_on) == (f"{base}--kept-name", base)
    assert spec.to_dict()["based_on"] == base
    p.write_text(text.replace(f'name = "{base}"', 'name = "x"\nbased_on = "guide-3.2.9-lgq"'), encoding="utf-8")
    with pytest.raises(InputError, match=r"based_on = 'guide-3.2.9-lgq': not a shipped experiment \(did you mean "
                                         r"'guide-3.2.9-lqg'"):
        load_user_spec(p)
