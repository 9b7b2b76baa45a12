"""The recipe's given gains, observers, operating point, open-loop steps and quantization step: TOML round trip
and validation (every problem listed, naming the field). No FMU is run here (tests/integration/test_recipe_given.py
runs the loops)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labsuite.control.recipe import LoopRecipe, build_loop_simulation, load_recipe, recipe_from_dict
from labsuite.errors import InputError

N, M, P = 8, 2, 2  # twin rotor: states, controls, outputs
RNG = np.random.default_rng(15)


def _matrix(rows: int, cols: int) -> list[list[float]]:
    return RNG.standard_normal((rows, cols)).tolist()


def _given_lqg() -> LoopRecipe:
    """Every new field at a non-default value (an LQG on an input-disturbance estimator given as matrices)."""
    return LoopRecipe(controller="lqg", true_parameters={"K_phi": 0.0123}, K=_matrix(M, N), x_op={
        "phi": 0.2, "dphi": 0.0, "theta": 0.0, "dtheta": 0.0, "w_phi": 300.0, "w_theta": 0.0, "i_phi": 0.5,
        "i_theta": 0.0}, u_op={"v_theta": 0.0, "v_phi": 5.1}, L=_matrix(N + M, P), observer="matrices",
        observer_A=_matrix(N + M, N + M), observer_B=_matrix(N + M, M), observer_C=_matrix(P, N + M),
        observer_D=[[0.0, 0.0], [0.0, 0.0]], extra_states=("d_v_theta", "d_v_phi"), extra_units=("V", "V"),
        K_extra=[[1.0, 0.0], [0.0, 1.0]], quantize=True, quant_rad=2 * math.pi / 4096,
        xhat0={"phi": 0.25}, references={"phi": [(-math.inf, 0.2), (5.0, 0.3)]})


def test_new_fields_round_trip_through_toml_unchanged(tmp_path):
    for r in (_given_lqg(),
              LoopRecipe(controller="open-loop", K=_matrix(M, N), u_op={"v_theta": 0.0, "v_phi": 4.3},
                         u_steps={"v_phi": [(0.0, 4.3), (10.0, 4.6)]}, estimator="kalman-monitor",
                         observer="input-disturbance", Wd=[2.0, 3.0]),
              LoopRecipe(controller="lqi", K=_matrix(M, N), Ki=_matrix(M, P), ref_weight=0.0, aw_time_s=0.2,
                         estimator="kalman-monitor", L=_matrix(N, P)),
              LoopRecipe(plant="helicopter-3dof", controller="delayed-pi", K0=_matrix(2, 8), K1=_matrix(2, 8),
                         delay_s=0.01, x_op=dict.fromkeys(("eps", "phi", "psi", "deps", "dphi", "dpsi"), 0.0),
                         u_op={"V_f": 3.0, "V_b": 3.0}, quantize=True)):
        path = r.save(tmp_path / "loop.toml")
        text = path.read_text()
        back = load_recipe(path)
        assert back == r  # every field (floats written with repr: exact)
        assert back.to_toml() == text  # TOML -> recipe -> TOML unchanged
        assert recipe_from_dict(r.to_dict()) == r
    assert "[loop.estimator]" in text and "K0 = [[" in text


def test_old_recipe_files_still_load(tmp_path):
    """A recipe written before these fields (no [loop.estimator], no new keys) reads with the defaults."""
    path = tmp_path / "old.toml"
    path.write_text('[loop]\nrecipe = 1\n[loop.plant]\nname = "twin-rotor"\n[loop.controller]\nkind = "lqg"\n'
                    'Q = [100.0, 1.0, 100.0, 1.0, 0.0001, 0.0001, 0.0001, 0.0001]\n[loop.noise]\nseed = 3\n')
    r = load_recipe(path)
    assert (r.K, r.L, r.observer, r.x_op, r.u_steps, r.true_parameters) == (None, None, "linearization", None, {}, {})


def test_given_field_problems_are_all_listed_naming_the_field():
    with pytest.raises(InputError) as info:
        LoopRecipe(controller="delayed-pi", K=[[1.0]], Ki=[[1.0]], ref_weight=2.0, u_steps={"v_phi": [(0.0, 1.0)]},
                   observer="augmented", L=[1.0, 2.0], K_extra=[[1.0]], quant_rad=0.01, Wd=[1.0],
                   extra_states=("d",), x_op={"phi": "a"})
    text = "\n".join(info.value.problems)
    for needle in ("K is the gain of the lqr, lqg, lqi (Kx) and open-loop (hold) controllers, not 'delayed-pi'",
                   "Ki is the integral gain of the lqi controller", "ref_weight = 2.0: expected a number in [0, 1]",
                   "u_steps are the control steps of the open-loop controller",
                   "observer = 'augmented': unknown", "L = [1.0, 2.0]: expected a matrix",
                   "K_extra: the gain on the extra estimated states", "quant_rad = 0.01: the quantization step "
                   "needs quantize = true", "Wd: the disturbance-state intensity", "x_op = {'phi': 'a'}"):
        assert needle in text, needle
    with pytest.raises(InputError) as info:
        LoopRecipe(controller="lqg", K=[[1.0] * N] * M, Q=[1.0] * N, observer="matrices", observer_A=[[1.0]],
                   kalman_mode="discrete", L=[[1.0] * P] * N)
    text = "\n".join(info.value.problems)
    for needle in ("Q: not used when the gain K is given", "missing observer_B, observer_C, observer_D",
                   "L: a given observer gain runs in kalman_mode = 'continuous'"):
        assert needle in text, needle
    with pytest.raises(InputError, match="the lqi controller takes both given gains"):
        LoopRecipe(controller="lqi", K=[[1.0] * N] * M)
    with pytest.raises(InputError, match="the Kalman filter runs with estimator = 'kalman' or 'kalman-monitor'"):
        LoopRecipe(controller="lqr", L=[[1.0] * P] * N)
    with pytest.raises(InputError, match=r"observer_A: given matrices need observer = 'matrices'"):
        LoopRecipe(controller="lqg", observer_A=[[1.0]])


def test_toml_errors_of_the_new_keys_name_section_and_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[loop]\nrecipe = 1\n[loop.controller]\nkind = "lqg"\nK = [1.0, 2.0]\n'
                    '[loop.estimator]\nmodel = "linearisation"\nLL = 1\n')
    with pytest.raises(InputError) as info:
        load_recipe(path)
    text = "\n".join(info.value.problems)
    assert "bad.toml [loop.estimator]: unknown key 'LL' (did you mean 'L'?)" in text
    path.write_text('[loop]\nrecipe = 1\n[loop.controller]\nkind = "lqg"\nK = [1.0, 2.0]\n'
                    '[loop.estimator]\nmodel = "linearisation"\n')
    with pytest.raises(InputError) as info:
        load_recipe(path)
    text = "\n".join(info.value.problems)
    assert "bad.toml [loop.controller] K: K = " in text
    assert ("bad.toml [loop.estimator] model: observer = 'linearisation': unknown (did you mean 'linearization'?)"
            in text)


def test_sizes_and_names_are_checked_against_the_plant():
    """Before any FMU is opened: the given matrices' shapes and the names of x_op, u_op, u_steps, true_parameters."""
    r = LoopRecipe(controller="lqg", K=[[1.0] * 7] * M, L=[[1.0] * P] * N, x_op={"phi": 0.2, "ph": 0.0},
                   u_op={"v_theta": 0.0, "v_phi": 5.0}, true_parameters={"K_ph": 1.0})
    with pytest.raises(InputError) as info:
        build_loop_simulation(r)
    text = "\n".join(info.value.problems)
    for needle in ("K: expected a 2x8 matrix (controls x states), got shape (2, 7)",
                   "true_parameters: unknown parameter 'K_ph' of twin-rotor (did you mean 'K_phi'?)"):
        assert needle in text, needle
    r = LoopRecipe(controller="lqr", x_op={"phi": 0.2, "ph": 0.0}, u_op={"v_theta": 0.0})
    with pytest.raises(InputError) as info:
        build_loop_simulation(r)
    text = "\n".join(info.value.problems)
    for needle in ("x_op: unknown state 'ph' (did you mean 'phi'?)", "x_op: expected every state by name; missing "
                   "dphi, theta", "u_op: expected every control by name; missing v_phi"):
        assert needle in text, needle
    with pytest.raises(InputError, match="u_steps: unknown control 'v_ph' of twin-rotor"):
        build_loop_simulation(LoopRecipe(controller="open-loop", u_steps={"v_ph": [(0.0, 1.0)]}))
    with pytest.raises(InputError, match=r"L: expected a 10x2 matrix \(estimator states x outputs\)"):
        build_loop_simulation(LoopRecipe(controller="lqg", observer="input-disturbance", L=[[1.0] * P] * N))
