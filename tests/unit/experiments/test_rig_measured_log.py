"""Guide §3.3 item 2 on measured data: the offline observer on a logged (u, y) reproduces the runtime
Kalman block's estimate, and the experiment runs on a CSV log (rig.virtual = false)."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.errors import InputError
from labsuite.experiments.library import twin_rig
from labsuite.experiments.registry import get_spec
from labsuite.experiments.runner import execute


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    """One short virtual-rig LQG run (noise, quantization, mismatch), written as a measured log."""
    from labsuite.experiments.context import Context

    spec = get_spec("guide-3.3.2-rig-kalman").with_params(t_final_s=3.0)
    ctx = Context(spec, workers=1)
    model, lm, Q, R, K, L = twin_rig._designs(ctx)
    tr, = twin_rig.run_on_rig(ctx, [twin_rig.rig_run(ctx, lm, model, K=K, L=L)])
    assert tr.status == "ok"
    path = twin_rig.write_log_csv(tmp_path_factory.mktemp("log") / "log.csv", tr.t_s, tr.control("v_theta"),
                                  tr.control("v_phi"), tr.y[:, 0], tr.y[:, 1])
    return lm, L, tr, path


def test_offline_observer_reproduces_the_runtime_block(logged):
    lm, L, tr, path = logged
    data = twin_rig.load_log_csv(path)
    u = np.column_stack([data["v_theta_V"], data["v_phi_V"]])
    y = np.column_stack([data["phi_rad"], data["theta_rad"]])
    xhat = twin_rig.observer_offline(lm, L, data["t_s"], u, y)
    # same recursion on the same samples (the CSV keeps 17 digits): agreement to round-off accumulated over
    # 1500 steps of a stiff observer; atol 1e-9 in the states' units
    np.testing.assert_allclose(xhat, tr.xhat, atol=1e-9)


def test_rig_kalman_kind_on_a_measured_log(logged):
    lm, L, tr, path = logged
    res = execute(get_spec("guide-3.3.2-rig-kalman").with_params(csv_path=str(path), transient_s=1.0))
    assert res.status == "ok", res.error
    assert res.numbers["rig.virtual"] is False
    k = tr.t_s >= tr.t_s[-1] - 0.2 * (tr.t_s[-1] - tr.t_s[0]) - 1e-12  # the last 20 % (ss_window_fraction)
    inn = tr.y[k, 0] - tr.est("phi")[k]
    # the innovation a real user measures equals the one of the online filter (same data): rtol 1e-9
    np.testing.assert_allclose(res.numbers["measured.innov_rms_phi_rad"], np.sqrt(np.mean(inn ** 2)), rtol=1e-9)
    np.testing.assert_allclose(res.numbers["measured.innov_mean_phi_rad"], np.mean(inn), rtol=1e-9)
    keys = [f.key for f in res.findings]
    assert keys[0] == "rig.kalman_on_measured" and "rig.kalman_bias" in keys and "rig.kalman_bias_fix" in keys
    assert "rig.virtual_label" not in keys
    assert not any(k.startswith("measured.est_rms") for k in res.numbers)  # no truth on measured data


def test_log_csv_errors(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,v_phi_V,phi_rad\n0,1,2\n", encoding="utf-8")
    with pytest.raises(InputError) as exc:
        twin_rig.load_log_csv(bad)
    assert "v_theta_V" in str(exc.value) and "theta_rad" in str(exc.value)
    t = np.r_[np.arange(0.0, 0.1, 0.01), 0.2]
    uneven = twin_rig.write_log_csv(tmp_path / "u.csv", t, t, t, t, t)
    with pytest.raises(InputError, match="uniformly"):
        twin_rig.load_log_csv(uneven)
    with pytest.raises(InputError, match="does not exist"):
        twin_rig.load_log_csv(tmp_path / "none.csv")
