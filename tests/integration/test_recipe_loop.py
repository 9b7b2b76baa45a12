"""Loops built from recipes: exact reruns from a result's recorded recipe, the integral action, the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.control.recipe import LoopRecipe, build_loop_simulation, recipe_from_dict, rerun
from labsuite.cosim import load_npz
from labsuite.errors import InputError


def test_rerun_from_the_recorded_recipe_is_identical(tmp_path):
    r = LoopRecipe(plant="twin-rotor", controller="lqg", initial_state={"phi": 0.2}, t_final_s=0.5, seed=11,
                   disturbances={"tau_d_phi": [(0.2, 1e-3)]}, sweep={"intervals": [(0.1, 0.3)]})
    a = build_loop_simulation(r).run()
    path = a.to_npz(tmp_path / "a.npz")
    b = rerun(load_npz(path))  # the recipe survives the file (JSON metadata)
    assert recipe_from_dict(b.recipe) == r
    assert a.names == b.names
    for key in a.names:  # same seed, same blocks, same FMU: bit-identical
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    # the disturbance step and the sweep and the noise are summed into the plant's input
    k = int(round(0.25 / 1e-3))
    assert a["plant.tau_d_phi"][k] == pytest.approx(a["pnoise.tau_d_phi"][k] + a["sweep.tau_d_phi"][k] + 1e-3,
                                                     rel=1e-12)
    # a run with other settings records what it used
    c = build_loop_simulation(r).run(seed=12, t_final_s=0.2)
    assert c.recipe["seed"] == 12 and c.recipe["t_final_s"] == 0.2
    with pytest.raises(InputError, match="records no loop recipe"):
        from labsuite.cosim import SimResult

        rerun(SimResult(np.zeros(1), {}, {}))


def test_integral_action_removes_the_offset_of_a_constant_disturbance():
    # criterion: after 20 s with a constant torque disturbance the LQI's elevation error is < 10 % of the LQR's
    common = dict(plant="helicopter-3dof", process_noise=False, measurement_noise=False, t_final_s=20.0,
                  dt_s=2e-3, disturbances={"eta_eps": [(0.0, 0.05)]})
    lqr = build_loop_simulation(LoopRecipe(controller="lqr", **common)).run()
    lqi = build_loop_simulation(LoopRecipe(controller="lqi", estimator="true-state", Qi=[100.0, 100.0],
                                           **common)).run()
    assert lqr.ok and lqi.ok
    x0 = build_loop_simulation(LoopRecipe(controller="lqr", **common)).model.default_operating_point().x0[0]
    e_lqr = abs(lqr["plant.eps"][-1] - x0)
    e_lqi = abs(lqi["plant.eps"][-1] - x0)
    assert e_lqr > 1e-3 and e_lqi < 0.1 * e_lqr, (e_lqr, e_lqi)


def test_unknown_names_are_listed_for_the_plant():
    with pytest.raises(InputError) as info:
        build_loop_simulation(LoopRecipe(plant="twin-rotor", controller="lqr", initial_state={"ph": 0.1},
                                         disturbances={"tau": [(0.0, 1.0)]}, Q=[1.0, 2.0]))
    text = "\n".join(info.value.problems)
    assert "initial_state: unknown state 'ph'" in text and "did you mean 'phi'" in text
    assert "disturbances: unknown disturbance input 'tau'" in text and "Q: expected 8 diagonal values" in text


def test_cli_saves_the_recipe_and_runs_it_again(tmp_path, capsys):
    from labsuite.cli import main

    rec, a, b = tmp_path / "r.toml", tmp_path / "a.npz", tmp_path / "b.npz"
    assert main(["simulate", "helicopter-3dof", "--controller", "lqi", "--t-final-s", "0.3", "--seed", "4",
                 "--initial", "eps=0.05", "--save-recipe", str(rec), "--out", str(a)]) == 0
    assert main(["simulate", str(rec), "--out", str(b)]) == 0
    assert "helicopter-3dof / lqi: ok" in capsys.readouterr().out
    ra, rb = load_npz(a), load_npz(b)
    for key in ra.names:
        np.testing.assert_array_equal(ra[key], rb[key], err_msg=key)


def test_a_user_block_as_the_controller_is_wired_by_name():
    from labsuite.control.blocks import StateFeedback, default_weights
    from labsuite.control.design import linearize, lqr
    from labsuite.models import get_plant

    model = get_plant("twin-rotor")
    common = dict(plant="twin-rotor", initial_state={"phi": 0.3}, process_noise=False, measurement_noise=False,
                  t_final_s=0.5)
    ref = build_loop_simulation(LoopRecipe(controller="lqr", **common), model=model)
    op = model.default_operating_point()
    lin, w = linearize(model, op), default_weights(model)
    K = lqr(lin.A, lin.B, w["Q"], w["R"]).K
    user = StateFeedback.from_model(model, K, op, name="mine", sample_time_s=1e-3)
    loop = build_loop_simulation(LoopRecipe(controller="block", **common), model=model, controller_block=user)
    assert "plant.phi -> mine.phi" in [str(c) for c in loop.simulation.connections]
    a, b = ref.run(), loop.run()
    np.testing.assert_array_equal(a["plant.phi"], b["plant.phi"])  # the same block under another name
    with pytest.raises(InputError, match="needs the user's block"):
        build_loop_simulation(LoopRecipe(controller="block", **common), model=model)


def test_ssp_export_refuses_a_controller_without_fmu(tmp_path):
    from labsuite.control.ssp import export_ssp

    # the delayed PI has a controller FMU since issue 15 (test_ssp.py); a user block is Python
    with pytest.raises(InputError, match="a user block is Python, it has no FMU"):
        export_ssp(LoopRecipe(plant="helicopter-3dof", controller="block"), tmp_path / "x.ssp")
    assert not (tmp_path / "x.ssp").exists()


def test_ssp_export_names_every_field_the_controller_fmus_cannot_carry(tmp_path):
    """Given gains, an augmented observer and open-loop steps are refused at once, each field named; nothing is
    written (the export must not silently design a different controller than the recipe's)."""
    from labsuite.control.ssp import export_ssp

    r = LoopRecipe(plant="twin-rotor", controller="lqg", K=[[0.0] * 8, [0.0] * 8], observer="input-disturbance")
    with pytest.raises(InputError) as info:
        export_ssp(r, tmp_path / "x.ssp")
    text = str(info.value)
    assert "K / Ki / K_extra" in text and "estimator" in text
    assert not (tmp_path / "x.ssp").exists()
    with pytest.raises(InputError, match="u_steps"):
        export_ssp(LoopRecipe(plant="twin-rotor", controller="open-loop", u_steps={"v_phi": [[1.0, 0.1]]}),
                   tmp_path / "y.ssp")


def test_ssp_export_carries_true_parameters_as_plant_start_values(tmp_path):
    from labsuite.control.ssp import loop_parts

    r = LoopRecipe(plant="twin-rotor", controller="open-loop", true_parameters={"K_phi": 0.0136},
                   process_noise=False, measurement_noise=False)
    _model, _plant, ctrl, _conns, start, _left, _src = loop_parts(r, tmp_path)
    assert ctrl is None  # open loop: the controls are the plant's start values
    assert start["plant"]["K_phi"] == 0.0136  # exact: the value is copied, not computed
