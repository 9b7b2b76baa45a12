"""The experiments simulate noise with the convention of labsuite.control.blocks: W a PSD (per-sample
variance W / Ts), V a per-sample variance; checked on the blocks of an experiment's loop recipe, and on the samples."""

from __future__ import annotations

import numpy as np

from labsuite.control.recipe import V_KIND, W_KIND, build_loop_simulation
from labsuite.experiments.library._sim import TwinRun, twin_recipe
from labsuite.models import get_plant


def test_experiment_runs_draw_W_as_psd_and_V_as_variance():
    """The blocks an experiment's run gets (its loop recipe, built but not run)."""
    model = get_plant("twin-rotor")
    op = model.operating_point(phi0_rad=0.2)
    W = np.diag([1.3e-6, 1.7e-6])
    V = np.diag([8.6e-4, 3.0e-4])
    ts = 0.002
    run = TwinRun(t_final_s=1.0, dt_s=ts, x_init=tuple(op.x0), controller="state_feedback",
                  K=np.zeros((2, 8)), x_op=tuple(op.x0), u_op=tuple(op.u0[:2]), ctrl_dt_s=ts, W=W, V=V)
    blocks = build_loop_simulation(twin_recipe(model, run), model=model).simulation.blocks
    proc, meas = blocks["pnoise"], blocks["meas"]
    assert (proc.kind, meas.kind) == ("psd", "variance") == (W_KIND, V_KIND)
    # W / Ts and V exactly (one division): rtol 1e-15
    np.testing.assert_allclose(proc.sample_covariance, W / ts, rtol=1e-15)
    np.testing.assert_allclose(meas.sample_covariance, V, rtol=1e-15)


def test_psd_samples_have_the_integrated_effect_of_continuous_noise():
    """Held samples of variance W / Ts integrate over Ts to variance W Ts (what the Kalman design assumes)."""
    from labsuite.control.blocks.sources import WhiteNoise

    W, ts, n = 1.3e-6, 0.01, 20000
    blk = WhiteNoise([("tau", "N.m")], np.array([[W]]), sample_time_s=ts, kind="psd", name="w")
    rng = np.random.default_rng(12)
    samples = (rng.standard_normal((n, 1)) @ np.asarray(blk._S).T)[:, 0]
    integral_var = float(np.var(samples * ts))
    # sample variance of n Gaussian draws: relative standard error sqrt(2 / n) = 1 %; 5 sigma -> rtol 0.05
    np.testing.assert_allclose(integral_var, W * ts, rtol=0.05)
