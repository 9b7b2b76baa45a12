"""The K_phi least-squares estimation and the CSV path, on synthetic data with known answers."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from labsuite.errors import InputError
from labsuite.experiments.library.twin_rig import (
    estimate_K_phi,
    load_step_csv,
    segment_centres,
    write_step_csv,
)
from labsuite.models import get_plant
from labsuite.models.twin_rotor import gravity_torque


def test_segment_centres_recovers_offset(rng):
    t = np.arange(0.0, 20.0, 0.01)
    v = np.where(t < 10.0, 4.0, 5.0)
    c = np.where(t < 10.0, -0.1, 0.2)
    phi = c + 0.05 * np.cos(1.8 * (t % 10.0) + 0.3) + rng.normal(0.0, 1e-3, t.size)
    segs = segment_centres(t, v, phi, settle_s=1.0, omega_grid=np.linspace(1.0, 3.0, 201))
    assert [s["v_V"] for s in segs] == [4.0, 5.0]
    for s, c0 in zip(segs, (-0.1, 0.2), strict=True):
        # noise 1e-3 over ~900 samples: the centre is known to ~1e-4; 5 sigma
        assert abs(s["phi_eq_rad"] - c0) < 5 * max(s["phi_eq_std_rad"], 1e-4)
        np.testing.assert_allclose(s["omega_rad_s"], 1.8, atol=0.011)  # grid step 0.01


def test_estimate_K_phi_exact_on_model_equilibria():
    model = get_plant("twin-rotor")
    segs = []
    for phi0 in (-0.2, 0.0, 0.2, 0.35):
        op = model.operating_point(phi0_rad=phi0)
        segs.append({"v_V": float(op.u0[1]), "phi_eq_rad": phi0})
    est = estimate_K_phi(model, segs)
    # equilibria of the model itself: the LS estimate is K_phi to round-off
    np.testing.assert_allclose(est["K_phi"], model.parameter_values["K_phi"], rtol=1e-9)
    assert est["K_phi_std"] < 1e-12
    assert est["n_segments"] == 4


def test_estimate_K_phi_needs_two_levels():
    with pytest.raises(InputError, match="at least 2"):
        estimate_K_phi(get_plant("twin-rotor"), [{"v_V": 4.7, "phi_eq_rad": 0.0}])


def test_csv_roundtrip_and_errors(tmp_path):
    t = np.linspace(0.0, 1.0, 20)
    p = write_step_csv(tmp_path / "d.csv", t, np.full(20, 4.5), np.sin(t))
    data = load_step_csv(p)
    np.testing.assert_allclose(data["phi_rad"], np.sin(t), rtol=1e-8)  # 9 significant digits written
    bad = tmp_path / "bad.csv"
    bad.write_text("time,v_phi_V\n0,1\n", encoding="utf-8")
    with pytest.raises(InputError) as exc:
        load_step_csv(bad)
    assert len(exc.value.problems) == 2 and "t_s" in str(exc.value)
    with pytest.raises(InputError, match="does not exist"):
        load_step_csv(tmp_path / "none.csv")


def test_gravity_torque_zero_at_rest_angle():
    # second way for the regressor: the gravity torque the estimator uses vanishes where the
    # model's zero-thrust equilibrium is (f(x, 0) = 0 with all speeds zero)
    from scipy.optimize import brentq

    model = get_plant("twin-rotor")
    phi = ca.SX.sym("phi")
    tg = ca.Function("tg", [phi], [gravity_torque(phi, dict(model.parameter_values), model.variant)])
    rest = brentq(lambda p: float(tg(p)), -1.5, 0.0)
    x = np.zeros(8)
    x[0] = rest
    # the elevation acceleration at rest with no input is zero (rtol: root tolerance of brentq)
    assert abs(model.eval_f(x, np.zeros(4))[1]) < 1e-9


def test_rig_step_kind_on_measured_csv(tmp_path, rng):
    """The CSV path: the same analysis on 'measured' data (here synthetic, from the model's equilibria)."""
    from labsuite.experiments.registry import get_spec
    from labsuite.experiments.runner import execute

    model = get_plant("twin-rotor")
    t_all, v_all, phi_all = [], [], []
    for k, phi0 in enumerate((-0.15, 0.05, 0.25)):
        op = model.operating_point(phi0_rad=phi0)
        t = np.arange(0.0, 15.0, 0.01)
        t_all.append(t + 15.0 * k)
        v_all.append(np.full(t.size, op.u0[1]))
        phi_all.append(phi0 + 0.03 * np.sin(1.8 * t) + rng.normal(0.0, 5e-4, t.size))
    p = write_step_csv(tmp_path / "measured.csv", np.concatenate(t_all), np.concatenate(v_all),
                       np.concatenate(phi_all))
    res = execute(get_spec("guide-3.3.1-rig-step").with_params(csv_path=str(p)))
    assert res.status == "ok", res.error
    assert res.numbers["rig.virtual"] is False
    # equilibria of the nominal model: the estimate is the nominal K_phi up to the fit noise
    np.testing.assert_allclose(res.numbers["estimate.K_phi"], model.parameter_values["K_phi"], rtol=2e-3)
    assert "rig.K_phi_true" not in res.numbers
    assert [f.key for f in res.findings] == ["rig.step_vs_model", "rig.K_phi_estimate_measured"]
    # the data are the nominal model's equilibria: the model's equilibrium angles match them up to the fit of
    # the oscillation centre (noise 5e-4 rad per sample, 1100 samples per level): atol 1e-3 rad
    assert res.numbers["model_eq.rms_diff_nominal_rad"] < 1e-3
    assert res.numbers["estimate.identifies"] is True
