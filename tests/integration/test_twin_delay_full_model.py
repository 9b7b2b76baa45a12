"""The delayed PI designed on the reduced Twin Rotor, run on the full 8-state nonlinear FMU (committed, read only).

The certificate (bound (18)) is proven for the reduced linear model only; here it is checked by simulation on the
full nonlinear plant with the delay h and the paper's frequency sweep on both disturbance torques. Also the
closed-loop reduction error of the guide's LQG (full FMU against reduced FMU).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from labsuite.control.design.delay_lmi import disturbance_gamma, sweep_disturbance
from labsuite.control.design.twin_delay import H_S, PHI0_RAD, design_twin_delayed_pi
from labsuite.control.recipe import LoopRecipe, build_loop_simulation
from labsuite.models import get_plant

FMUS = Path(__file__).resolve().parents[2] / "fmus"
REDUCED = {"motor_dynamics": "quasi-static"}
SWEEP = {"amplitude": 0.003, "intervals": [(5.0, np.inf)], "T_rec_s": 40.0}
OFFSET_RAD = 0.1


@pytest.fixture(scope="module")
def design():
    return design_twin_delayed_pi()


def _start(model):
    op = model.operating_point(phi0_rad=PHI0_RAD)
    x = dict(zip(model.state_names, op.x0.tolist(), strict=True))
    x["phi"] += OFFSET_RAD
    return x


def _run(model, fmu, controller, **kw):
    recipe = LoopRecipe(plant=model.name, variant=dict(model.variant), plant_fmu=str(fmu), controller=controller,
                        dt_s=0.002, sample_time_s=0.002, process_noise=False, measurement_noise=False,
                        operating_point={"phi0_rad": PHI0_RAD}, initial_state=_start(model), t_final_s=40.0, seed=0,
                        **kw)
    res = build_loop_simulation(recipe, model=model).run()
    assert res.ok, res.message
    return res


def test_bound_18_holds_on_the_full_nonlinear_fmu_with_the_sweep(design):
    full = get_plant("twin-rotor")
    K0, K1 = design.gains_for(full.state_names)
    res = _run(full, FMUS / "twin-rotor-fmi2.fmu", "delayed-pi", K0=K0, K1=K1, delay_s=H_S, sweep=SWEEP)
    lm, d = design.linear, design.design
    z = np.column_stack([*(res[f"plant.{s}"] - lm.x0[i] for i, s in enumerate(lm.state_names)),
                         *(res[f"delayed_pi.int_{o}"] for o in lm.output_names)])
    # gamma of the applied disturbance: sup ||G-hat tau(t)|| with the sweep on both torques (0.003 N.m)
    t = np.arange(0.0, 40.0, 0.002)
    sw = sweep_disturbance(t, G=0.003, T_rec_s=40.0)
    Gh = np.vstack([lm.G, np.zeros((2, 2))])
    gamma = disturbance_gamma(np.column_stack([sw, sw]) @ Gh.T)
    bound = d.stability.bound(res.time_s, gamma, OFFSET_RAD)
    znorm = np.linalg.norm(z, axis=1)
    np.testing.assert_allclose(znorm[0], OFFSET_RAD, rtol=1e-12)  # z(0) = the phi offset only
    assert np.all(znorm <= bound)  # measured: at most 0.017 of the bound (it is conservative: mu = 1264)
    assert np.max(np.abs(res["sweep.tau_d_phi"])) > 0.9 * 0.003  # the disturbance was really applied


@pytest.mark.parametrize("controller", ["lqg", "delayed-pi"])
def test_closed_loop_reduction_error(design, controller):
    # The same closed-loop run on the full and on the reduced FMU (each model's own LQG design; the same
    # delayed-PI gains): angles within 1e-4 rad over 40 s (measured 3.9e-6 rad for the LQG and 3.0e-6 rad for
    # the delayed PI over 150 s in the experiment twin-delay-pi).
    runs = []
    for variant, fmu in ((None, "twin-rotor-fmi2.fmu"), (REDUCED, "twin-rotor-reduced-fmi2.fmu")):
        model = get_plant("twin-rotor", variant=variant)
        kw = {}
        if controller == "delayed-pi":
            K0, K1 = design.gains_for(model.state_names)
            kw = {"K0": K0, "K1": K1, "delay_s": H_S}
        else:
            Q = np.diag([200.0, 1.0, 100.0, 1.0] + [0.0] * (len(model.state_names) - 4))
            kw = {"Q": Q, "R": np.eye(2)}
        runs.append(_run(model, FMUS / fmu, controller, **kw))
    err = max(float(np.max(np.abs(runs[0][f"plant.{o}"] - runs[1][f"plant.{o}"]))) for o in ("phi", "theta"))
    assert err <= 1e-4
    assert float(np.ptp(runs[0]["plant.phi"])) > 0.05  # the run moves (not trivial)
