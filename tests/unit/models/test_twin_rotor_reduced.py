"""The quasi-static-current Twin Rotor (decision ``motor_dynamics``): derivation and reduction error."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from labsuite.errors import ModelError
from labsuite.models import get_plant
from labsuite.models.base import quasi_steady_reduction

REDUCED = {"motor_dynamics": "quasi-static"}


@pytest.fixture(scope="module")
def models():
    return get_plant("twin-rotor"), get_plant("twin-rotor", variant=REDUCED)


def test_reduced_model_has_the_six_slow_states(models):
    full, red = models
    assert red.state_names == ("phi", "dphi", "theta", "dtheta", "w_phi", "w_theta")
    assert red.input_names == full.input_names and red.output_names == full.output_names
    assert red.parameter_names == full.parameter_names  # same parameter files; L_a has no effect
    assert red.variant["motor_dynamics"] == "quasi-static" and full.variant["motor_dynamics"] == "full"
    # L_a cancels in i = ((v - G w)/L_a) / (R_a/L_a): changing it moves f only by round-off (rtol 1e-13)
    op = red.default_operating_point()
    x = op.x0 + 0.1
    p = red.p_vector({"L_a_phi": 5e-3, "L_a_theta": 1e-5})
    np.testing.assert_allclose(red.eval_f(x, op.u0, p), red.eval_f(x, op.u0), rtol=1e-13, atol=1e-15)


def test_quasi_static_currents_are_the_root_of_the_current_equations(models):
    # Independent check (written out here only, the model derives it): i = (v - G w) / R_a, and the slow
    # right-hand side equals the full one evaluated at that current. Random states, inputs and parameters;
    # rtol 1e-12: the two differ by the round-off of a few operations.
    full, red = models
    rng = np.random.default_rng(17)
    for _ in range(20):
        xs = rng.normal(size=6) * [0.5, 1.0, 1.0, 1.0, 100.0, 100.0]
        u = rng.normal(size=4) * [5.0, 5.0, 0.01, 0.01]
        p = full.p_nominal * rng.uniform(0.5, 1.5, size=full.p_nominal.size)
        P = dict(zip(full.parameter_names, p, strict=True))
        i_phi = (u[1] - P["G_phi"] * xs[4]) / P["R_a_phi"]
        i_theta = (u[0] - P["G_theta"] * xs[5]) / P["R_a_theta"]
        xf = np.r_[xs, i_phi, i_theta]
        fd = full.eval_f(xf, u, p)
        assert abs(fd[6]) <= 1e-9 * (abs(u[1]) / P["L_a_phi"]) and abs(fd[7]) <= 1e-9 * (abs(u[0]) / P["L_a_theta"])
        np.testing.assert_allclose(red.eval_f(xs, u, p), fd[:6], rtol=1e-12, atol=1e-12)


def test_boundary_layer_is_stable_and_slow_poles_are_kept(models):
    # Tikhonov's condition: the fast subsystem's poles -R_a/L_a < 0. The reduced linearization's poles equal
    # the full model's six slow poles to rtol 1e-3 (the O(L_a/R_a) = 1.1e-4 s correction, measured 4e-5).
    full, red = models
    red_sym = quasi_steady_reduction(full.x, full.xdot_expr, [6, 7])
    Jz = np.asarray(ca.Function("J", [red_sym.x_slow, full.u, full.p], [red_sym.fast_jacobian])(
        np.zeros(6), np.zeros(4), full.p_nominal), float)
    assert np.all(np.linalg.eigvals(Jz).real < -9000.0)
    for phi0 in (0.0, 0.2):
        lf = full.linearize(full.operating_point(phi0_rad=phi0).x0, full.operating_point(phi0_rad=phi0).u0)
        lr = red.linearize(red.operating_point(phi0_rad=phi0).x0, red.operating_point(phi0_rad=phi0).u0)
        ef = np.linalg.eigvals(lf["A"])
        slow = np.sort_complex(ef[np.abs(ef) < 100.0])
        er = np.sort_complex(np.linalg.eigvals(lr["A"]))
        assert slow.size == 6
        np.testing.assert_allclose(er, slow, rtol=1e-3, atol=1e-6)


def test_operating_points_agree(models):
    full, red = models
    for kw in ({"phi0_rad": 0.0}, {"phi0_rad": 0.2}, {"phi0_rad": 0.1, "dtheta0_rad_s": 0.5}):
        of, orr = full.operating_point(**kw), red.operating_point(**kw)
        np.testing.assert_array_equal(orr.x0, of.x0[:6])
        np.testing.assert_array_equal(orr.u0, of.u0)
        assert orr.residual < 1e-12


def test_open_loop_step_error_against_the_full_model(models):
    # Voltage step v_theta + 0.3 V, v_phi + 0.5 V from hover for 10 s (theta moves 9.4 rad): the full model by
    # Radau (stiff), the reduced one by DOP853, both rtol 1e-9. Measured max errors: phi 2.7e-5 rad, theta
    # 7.8e-5 rad, rotor speeds 1.05e-3 rad/s; bounds 5x above (docs/models.md).
    full, red = models
    of, orr = full.default_operating_point(), red.default_operating_point()
    u = of.u0 + np.array([0.3, 0.5, 0.0, 0.0])
    jac = ca.Function("jac_x", [full.x, full.u, full.p], [ca.jacobian(full.xdot_expr, full.x)])
    sf = solve_ivp(lambda t, x: full.eval_f(x, u), (0.0, 10.0), of.x0, method="Radau", rtol=1e-9, atol=1e-11,
                   jac=lambda t, x: np.asarray(jac(x, u, full.p_nominal)), dense_output=True)
    sr = solve_ivp(lambda t, x: red.eval_f(x, u), (0.0, 10.0), orr.x0, method="DOP853", rtol=1e-9, atol=1e-11,
                   dense_output=True)
    assert sf.success and sr.success
    t = np.arange(1001) * 0.01
    xf, xr = sf.sol(t), sr.sol(t)
    assert np.ptp(xf[2]) > 5.0  # the run is not trivial
    assert np.max(np.abs(xf[0] - xr[0])) < 1.5e-4
    assert np.max(np.abs(xf[2] - xr[2])) < 4e-4
    assert np.max(np.abs(xf[4:6] - xr[4:6])) < 5e-3


def test_reduction_refuses_non_affine_fast_equations():
    x = ca.SX.sym("x", 2)
    with pytest.raises(ModelError, match="not affine"):
        quasi_steady_reduction(x, ca.vertcat(x[1], -x[1] ** 3 + x[0]), [1])
    with pytest.raises(ModelError, match="distinct state indices"):
        quasi_steady_reduction(x, ca.vertcat(x[1], -x[1]), [2])
