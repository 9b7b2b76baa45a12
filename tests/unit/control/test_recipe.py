"""The loop recipe: validation (every problem, naming the field), TOML round trip, recipe vs system description."""

from __future__ import annotations

import math

import pytest

from labsuite.control.recipe import LoopRecipe, is_recipe_file, load_recipe, recipe_from_dict
from labsuite.errors import InputError


def _full() -> LoopRecipe:
    return LoopRecipe(plant="helicopter-3dof", variant="paper", parameters={"m_h_kg": 1.2}, fmi_version=3,
                      interface="cs", initial_state={"eps": 0.1}, start_values={"psi": 0.0}, controller="lqi",
                      Q=[100.0, 10.0, 100.0, 1.0, 1.0, 1.0], R=[[1.0, 0.0], [0.0, 2.0]], Qi=[3.0, 4.0],
                      aw_time_s=0.5, estimator="kalman", kalman_mode="discrete", xhat0={"eps": 0.05},
                      saturate=False, sample_time_s=0.002, process_noise=False, measurement_noise=True,
                      W=[1e-8, 1e-8, 1e-8], V=[1e-6, 2e-6], seed=7, quantize=True,
                      references={"eps": [(0.0, 0.0), (2.0, 0.1)]}, disturbances={"eta_eps": [(1.0, 1e-3)]},
                      sweep={"intervals": [(5.0, math.inf)], "amplitude": 0.002}, dt_s=0.001, t_final_s=4.0,
                      engine="python", divergence_bounds={"plant.eps": 1.0})


def test_recipe_round_trips_through_toml_unchanged(tmp_path):
    r = _full()
    path = r.save(tmp_path / "loop.toml")
    assert is_recipe_file(path)
    back = load_recipe(path)
    assert back == r  # every field, including inf in the sweep and the matrices
    assert recipe_from_dict(r.to_dict()) == r  # and through the flat dict a result records
    assert LoopRecipe().to_toml() == load_recipe(LoopRecipe().save(tmp_path / "d.toml")).to_toml()


def test_every_problem_is_listed_naming_the_field():
    with pytest.raises(InputError) as info:
        LoopRecipe(controller="lqx", dt_s=-1.0, seed=-2, interface="fmi", Q="abc", quantize="yes",
                   references={"phi": [(0.0,)]}, controller_fmu="ctrl.txt")
    text = "\n".join(info.value.problems)
    for needle in ("controller = 'lqx'", "did you mean 'lqr'?", "dt_s = -1.0", "seed = -2", "interface = 'fmi'",
                   "Q = 'abc'", "quantize = 'yes'", "references.phi", "controller_fmu = 'ctrl.txt'"):
        assert needle in text, needle
    assert len(info.value.problems) >= 9


def test_toml_errors_name_the_section_and_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[loop]\nrecipe = 1\n[loop.controller]\nkind = "lqg"\nQq = [1.0]\n[loop.run]\ndt_s = 0.0\n'
                    '[loop.nois]\nseed = 1\n')
    with pytest.raises(InputError) as info:
        load_recipe(path)
    text = "\n".join(info.value.problems)
    assert "bad.toml [loop.controller]: unknown key 'Qq' (did you mean 'Q'?)" in text
    assert "bad.toml [loop]: unknown key 'nois' (did you mean 'noise'?)" in text
    path.write_text('[loop]\nrecipe = 1\n[loop.run]\ndt_s = 0.0\n')
    with pytest.raises(InputError, match=r"bad.toml \[loop.run\] dt_s: dt_s = 0.0: expected a finite time > 0 s"):
        load_recipe(path)
    path.write_text('[loop]\nrecipe = 2\n')
    with pytest.raises(InputError, match="recipe = 2: expected 1"):
        load_recipe(path)


def test_a_system_description_is_not_a_recipe(tmp_path):
    path = tmp_path / "system.toml"
    path.write_text('[simulation]\ndt_s = 0.01\nt_final_s = 1.0\n')
    assert not is_recipe_file(path)


def test_relative_fmu_paths_resolve_against_the_recipe(tmp_path):
    path = tmp_path / "sub" / "r.toml"
    path.parent.mkdir()
    path.write_text('[loop]\nrecipe = 1\n[loop.plant]\nfmu = "plant.fmu"\n[loop.controller]\nkind = "fmu"\n'
                    'fmu = "../ctrl.fmu"\n')
    r = load_recipe(path)
    assert r.plant_fmu == str(tmp_path / "sub" / "plant.fmu")
    assert r.controller_fmu == str(tmp_path / "sub" / "../ctrl.fmu")
