"""The recipe's given gains, observers, operating point, hold term, parameter mismatch, quantization step and
estimator monitor, each against a small expected behaviour on the Twin Rotor / helicopter FMUs (short runs)."""

from __future__ import annotations

import numpy as np

from labsuite.control.recipe import LoopRecipe, build_loop_simulation
from labsuite.models import get_plant

TWIN = get_plant("twin-rotor")
OP = TWIN.operating_point(phi0_rad=0.2)
COMMON = {"plant": "twin-rotor", "operating_point": {"phi0_rad": 0.2}, "initial_state": {"phi": 0.3}, "dt_s": 0.002,
          "sample_time_s": 0.002, "t_final_s": 1.0, "seed": 4}
Q = [200.0, 1.0, 100.0, 1.0, 0.0, 0.0, 0.0, 0.0]


def _run(**kw):
    loop = build_loop_simulation(LoopRecipe(**(COMMON | kw)), model=TWIN)
    return loop, loop.run()


def _same(a, b, names):
    for k in names:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)  # the same arithmetic: bit-identical


def test_given_gains_equal_the_designed_loop_when_they_are_the_design():
    designed, a = _run(controller="lqg", Q=Q)
    given, b = _run(controller="lqg", K=designed.designs["lqr"].K, L=designed.designs["kalman"].L)
    _same(a, b, [*(f"plant.{s}" for s in TWIN.state_names), "lqr.v_phi", "kalman.phi_hat", "meas.phi"])
    designed, a = _run(controller="lqi", Q=Q, Qi=[1000.0, 10000.0], aw_time_s=0.2)
    d = designed.designs["lqi"]
    given, b = _run(controller="lqi", K=d.Kx, Ki=d.Ki, L=designed.designs["kalman"].L, aw_time_s=0.2)
    _same(a, b, ["plant.phi", "plant.theta", "lqi.v_phi", "lqi.int_phi"])
    # the operating point given by name is the one of operating_point
    cnames = [TWIN.inputs[i].name for i in TWIN.control_indices]
    _, c = _run(controller="lqg", Q=Q, x_op=dict(zip(TWIN.state_names, OP.x0.tolist(), strict=True)),
                u_op={c: float(OP.u0[i]) for c, i in zip(cnames, TWIN.control_indices, strict=True)})
    _, a = _run(controller="lqg", Q=Q)
    _same(a, c, ["plant.phi", "plant.theta", "lqr.v_theta"])


def test_hold_term_is_summed_with_the_open_loop_steps_and_saturated():
    K = np.zeros((2, 8))
    K[0, TWIN.index("states", "theta")], K[0, TWIN.index("states", "dtheta")] = 2.0, 10.0
    x_op = dict(zip(TWIN.state_names, OP.x0.tolist(), strict=True))
    v0 = float(OP.u0[TWIN.index("inputs", "v_phi")])
    steps = {"v_phi": [(0.5, v0 + 0.3)], "v_theta": [(0.2, 0.2)]}
    loop, r = _run(controller="open-loop", K=K, x_op=x_op, u_steps=steps, process_noise=False,
                   measurement_noise=False, initial_state=x_op, t_final_s=5.0)
    assert loop.signals["u.v_theta"] == "u_sat.v_theta"
    x = np.column_stack([r[f"plant.{s}"] for s in TWIN.state_names])
    lo, hi = TWIN.input_limits["v_theta"]
    expect = np.clip(r["u0.v_theta"] - (x - OP.x0) @ K[0], lo, hi)  # hold sampled at every master step
    # the blocks compute u0 - (c - K x) with c = K x0: round-off of the 8-term dot product, |K x| <= ~10 V
    np.testing.assert_allclose(r["u_sat.v_theta"], expect, rtol=0, atol=1e-12)
    assert r["u0.v_theta"][-1] == 0.2 and r["u0.v_phi"][-1] == v0 + 0.3
    _, free = _run(controller="open-loop", x_op=x_op, u_steps=steps, process_noise=False, measurement_noise=False,
                   initial_state=x_op, t_final_s=5.0)
    # without the hold the beam yaws out of the 2 rad bound; the hold keeps it within 1 rad over the 5 s
    assert (free.status, r.status) == ("unstable", "ok")
    assert float(np.max(np.abs(r["plant.theta"]))) < 1.0


def test_kalman_monitor_estimates_without_feeding_back():
    _, fed_true = _run(controller="lqr", Q=Q, estimator="true-state")
    loop, mon = _run(controller="lqr", Q=Q, estimator="kalman-monitor")
    _same(fed_true, mon, [f"plant.{s}" for s in TWIN.state_names])  # the filter is added last: same noise streams
    assert loop.signals["xhat.phi"] == "kalman.phi_hat"
    # the recorded estimate is the continuous filter (exact ZOH) run on the recorded measurements and controls;
    # the controller runs before the monitor in a step, so the monitor reads the control of the current sample
    # (as the experiments' estimators always did, guide 3.2.8)
    from labsuite.control.design import discretize_observer, linearize

    lin = linearize(TWIN, OP)
    obs = discretize_observer(lin.A, lin.B, lin.C, lin.D, loop.designs["kalman"].L, COMMON["dt_s"])
    u = np.column_stack([mon[loop.signals[f"u.{c}"]] for c in lin.control_names]) - lin.u0[list(TWIN.control_indices)]
    y = np.column_stack([mon[loop.signals[f"y.{o}"]] for o in TWIN.output_names]) - OP.x0[[0, 2]]
    dx = np.zeros((len(u), 8))
    for k in range(1, len(u)):
        dx[k] = obs.Ad @ dx[k - 1] + obs.Bu @ u[k] + obs.By @ y[k - 1]
    xhat = np.column_stack([mon[f"kalman.{s}_hat"] for s in TWIN.state_names])
    # same recursion, other grouping of the sums (the block's absolute form): round-off, states up to ~300 rad/s
    np.testing.assert_allclose(xhat, dx + OP.x0, rtol=1e-9, atol=1e-9)


def test_input_disturbance_estimator_removes_the_offset_of_a_parameter_mismatch():
    mismatch = {"K_phi": 1.08 * TWIN.parameter_values["K_phi"], "K_theta": 0.93 * TWIN.parameter_values["K_theta"]}
    kw = {"controller": "lqg", "Q": Q, "process_noise": False, "measurement_noise": False, "t_final_s": 15.0,
          "true_parameters": mismatch}
    _, plain = _run(**kw)
    loop, dist = _run(observer="input-disturbance", **kw)
    tail = slice(-500, None)  # the last second
    off = {k: float(np.max(np.abs(v["plant.phi"][tail] - OP.x0[0]))) for k, v in (("plain", plain), ("dist", dist))}
    assert off["plain"] > 1e-3 and off["dist"] < 0.1 * off["plain"], off
    assert abs(dist["kalman.d_v_phi_hat"][-1]) > 1e-3  # the estimated input disturbance carries the mismatch
    # the same estimator given as matrices (augment_disturbance) and the designed gain: bit-identical
    from labsuite.control.design import augment_disturbance

    lin = loop.designs["kalman"]
    A, B, C = augment_disturbance(lin.A[:8, :8], lin.B[:8], lin.C[:, :8])
    _, given = _run(observer="matrices", observer_A=A, observer_B=B, observer_C=C, observer_D=np.zeros((2, 2)),
                    L=lin.L, extra_states=("d_v_theta", "d_v_phi"), extra_units=("V", "V"), K_extra=np.eye(2),
                    **kw)
    _same(dist, given, ["plant.phi", "plant.theta", "kalman.d_v_phi_hat", "lqr.v_phi"])


def test_true_parameters_change_the_plant_not_the_design():
    x_op = dict(zip(TWIN.state_names, OP.x0.tolist(), strict=True))
    kw = {"controller": "open-loop", "initial_state": x_op, "process_noise": False, "measurement_noise": False}
    nominal_loop, nominal = _run(**kw)
    mism_loop, mism = _run(true_parameters={"K_phi": 1.1 * TWIN.parameter_values["K_phi"]}, **kw)
    assert float(np.max(np.abs(nominal["plant.phi"] - 0.2))) < 1e-6  # the trim holds the nominal plant
    assert float(np.max(np.abs(mism["plant.phi"] - 0.2))) > 1e-3  # the stronger rotor lifts the beam
    np.testing.assert_array_equal(nominal["u0.v_phi"], mism["u0.v_phi"])  # the same (nominal) trim voltage


def test_quantization_step_and_the_delayed_pi_reads_the_encoder_angles():
    q = 2 * np.pi / 1024
    _, r = _run(controller="lqg", Q=Q, quantize=True, quant_rad=q, t_final_s=0.2)
    counts = r["encoder.phi"] / q
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-9)  # whole counts of quant_rad
    assert float(np.max(np.abs(r["encoder.phi"] - r["meas.phi"]))) <= q / 2 + 1e-15
    heli = get_plant("helicopter-3dof")
    loop = build_loop_simulation(LoopRecipe(plant="helicopter-3dof", controller="delayed-pi", quantize=True,
                                            process_noise=False, measurement_noise=False,
                                            initial_state={"eps": 0.2, "phi": 0.05}, dt_s=0.005,
                                            sample_time_s=0.005, t_final_s=0.2), model=heli)
    res = loop.run()
    # pitch is not an output (y = eps, psi): the encoder has it only because the law reads it quantized
    assert "encoder.phi" in res.names
    from labsuite.models.helicopter import ENCODER_RESOLUTION_RAD

    c = res["encoder.phi"] / ENCODER_RESOLUTION_RAD["phi"]
    np.testing.assert_allclose(c, np.round(c), rtol=0, atol=1e-9)
    assert loop.signals["y.eps"] == "encoder.eps" and loop.signals["int.eps"] == "delayed_pi.int_eps"
    assert all(v in res.names for v in loop.signals.values())
    assert res.metadata["signals"] == dict(loop.signals)


def test_an_experiment_run_is_a_recipe_that_reruns_exactly(tmp_path):
    """A virtual-rig run (reaction torque on, parameter mismatch, noise, encoder, the input-disturbance filter of
    the nominal design as matrices): its recipe survives TOML and ``rerun`` repeats the result bit for bit; on
    the nominal model the same observer is named by reference (``derived_observer``) and builds the same loop."""
    from labsuite.control.design import kalman_disturbance, linearize, lqr
    from labsuite.control.recipe import load_recipe, rerun
    from labsuite.experiments.library._sim import RIG_VARIANT, TwinRun, run_twin, twin_recipe

    lm = linearize(TWIN, {"phi0_rad": 0.2})
    W, V = np.diag([1.3e-6, 1.7e-6]), np.diag([8.6e-4, 3.0e-4])
    K = lqr(lm.A, lm.B, np.diag(Q), np.eye(2)).K
    kd = kalman_disturbance(lm.A, lm.B, lm.C, lm.G, W, V, np.eye(2))
    dob = {"A": kd.A, "B": kd.B, "C": kd.C, "D": np.zeros((2, 2)), "L": kd.L, "extra_states": ("d_v_theta", "d_v_phi"),
           "extra_units": ("V", "V"), "K_extra": np.eye(2)}
    u_op = tuple(lm.u0[list(TWIN.control_indices)])
    run = TwinRun(t_final_s=0.5, dt_s=0.002, x_init=tuple(lm.x0 + 0.05 * np.eye(8)[0]), controller="lqg", K=K,
                  x_op=tuple(lm.x0), u_op=u_op, observer=dob, ctrl_dt_s=0.002, W=W, V=V, quant_rad=2 * np.pi / 4096,
                  saturate=True, parameters={"K_phi": 1.08 * TWIN.parameter_values["K_phi"], "c_react": 1.0}, seed=9)
    rig = get_plant("twin-rotor", variant=RIG_VARIANT)
    recipe = twin_recipe(rig, run)
    assert recipe.observer == "matrices"  # the rig is not the design's model
    assert load_recipe(recipe.save(tmp_path / "rig.toml")) == recipe
    res = build_loop_simulation(recipe, model=rig).run()
    again = rerun(res)
    _same(res, again, res.names)
    nominal = twin_recipe(TWIN, run)
    assert nominal.observer == "input-disturbance" and nominal.observer_A is None
    forced = nominal.with_run(observer="matrices", **{f"observer_{k}": dob[k] for k in "ABCD"},
                              extra_states=dob["extra_states"], extra_units=("V", "V"), K_extra=np.eye(2))
    a = build_loop_simulation(nominal, model=TWIN).run()
    b = build_loop_simulation(forced, model=TWIN).run()
    _same(a, b, a.names)
    tr = run_twin(TWIN, run)  # the experiments' Traj, read by role
    np.testing.assert_array_equal(tr.x[:, 0], a["plant.phi"])
    np.testing.assert_array_equal(tr.y[:, 0], a["encoder.phi"])
    np.testing.assert_array_equal(tr.extra["d_v_phi_hat"], a["kalman.d_v_phi_hat"])
