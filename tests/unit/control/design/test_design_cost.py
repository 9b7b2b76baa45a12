"""Performance index J vs x0' P x0, and LQR margins (two ways)."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla

from labsuite.control.design import linearize, lqr
from labsuite.control.design.cost import cost_J, lqr_margins, theoretical_cost
from labsuite.errors import InputError
from labsuite.models import get_plant


def _closed_loop(A, B, K, x0, dt_s, n_steps):
    Phi = sla.expm((A - B @ K) * dt_s)
    X = np.empty((n_steps, A.shape[0]))
    X[0] = x0
    for k in range(1, n_steps):
        X[k] = Phi @ X[k - 1]
    return X, -X @ K.T


def test_J_on_exact_trajectory_equals_x0_P_x0_double_integrator():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    Q, R = np.diag([2.0, 0.5]), np.array([[0.3]])
    d = lqr(A, B, Q, R)
    x0 = np.array([1.0, -0.5])
    X, U = _closed_loop(A, B, d.K, x0, 1e-3, 30001)  # 30 s: e^{-2 * 30 * min|Re p|} negligible
    J = cost_J(X, U, Q, R, dt_s=1e-3)
    # Trapezoid error O(dt^2) ~ 1e-7 relative; the truncated tail after 30 s is < 1e-12.
    np.testing.assert_allclose(J.J, theoretical_cost(d.P, x0), rtol=1e-6)
    np.testing.assert_allclose(J.J, J.J_x + J.J_u, rtol=1e-15)


def test_J_on_twin_rotor_linear_loop_equals_x0_P_x0():
    lm = linearize(get_plant("twin-rotor"), {"dtheta0_rad_s": 0.5})
    Q = np.diag([10, 1, 10, 1, 0, 0, 0, 0])
    R = np.eye(2)
    d = lqr(lm.A, lm.B, Q, R)
    x0 = np.zeros(8)
    x0[0] = 0.2  # phi(0) != 0 as the guide asks
    slowest = -np.max(d.poles.real)
    t_final = 25.0 / slowest
    dt = 2e-3
    X, U = _closed_loop(lm.A, lm.B, d.K, x0, dt, int(t_final / dt) + 1)
    J = cost_J(X, U, Q, R, t_s=np.arange(X.shape[0]) * dt)
    # rtol 1e-4: trapezoid on a 2 ms grid of a response whose fastest *weighted* part is ~2 rad/s
    # (the -9300 rad/s poles carry almost no weight), error ~ (dt w)^2 / 12.
    np.testing.assert_allclose(J.J, theoretical_cost(d.P, x0), rtol=1e-4)


def test_cost_J_input_errors():
    with pytest.raises(InputError) as exc:
        cost_J(np.zeros((5, 2)), np.zeros((4, 1)), np.eye(3), [[1.0]])
    assert any("du: shape" in p for p in exc.value.problems)
    assert any("exactly one of dt_s" in p for p in exc.value.problems)
    with pytest.raises(InputError, match="strictly increasing"):
        cost_J(np.zeros((3, 1)), np.zeros((3, 1)), [[1.0]], [[1.0]], t_s=[0.0, 0.0, 1.0])


def test_lqr_margins_match_python_control_and_kalman_bound():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    d = lqr(A, B, np.diag([1.0, 0.0]), [[1.0]])
    mg = lqr_margins(A, B, d.K)
    gm, pm, _, _, wpm, _ = ct.stability_margins(ct.ss(A, B, d.K, 0))
    # rtol 1e-8: both refine the same crossing of the same exact frequency response.
    np.testing.assert_allclose(mg.channels[0].phase_margin_deg, pm, rtol=1e-8)
    np.testing.assert_allclose(mg.channels[0].crossover_rad_s, wpm, rtol=1e-8)
    assert np.isinf(mg.channels[0].gain_margin_upper) and np.isinf(gm)
    # Kalman's inequality: sigma_min(I + L) >= 1 for R = r I (round-off 1e-12).
    assert mg.min_return_difference >= 1 - 1e-12
    assert mg.disk_phase_margin_deg >= 60 - 1e-6


def test_lqr_margins_twin_rotor_satisfy_lqr_guarantees():
    lm = linearize(get_plant("twin-rotor"), {"dtheta0_rad_s": 0.5})
    d = lqr(lm.A, lm.B, np.diag([10, 1, 10, 1, 0, 0, 0, 0]), np.eye(2))
    mg = lqr_margins(lm.A, lm.B, d.K, input_names=lm.control_names)
    assert mg.min_return_difference >= 1 - 1e-9
    for ch in mg.channels:
        assert ch.gain_margin_lower <= 0.5 + 1e-9
        assert np.isinf(ch.phase_margin_deg) or ch.phase_margin_deg >= 60 - 1e-6
