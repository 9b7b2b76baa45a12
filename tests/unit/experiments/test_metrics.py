"""Metrics and the exact linear simulation, against closed forms."""

from __future__ import annotations

import numpy as np

from labsuite.experiments.library._metrics import cost_J, rms, settling_time_s, trapezoid
from labsuite.experiments.library._sim import simulate_linear, steps_to_array


def test_cost_J_constant_deviation():
    t = np.linspace(0.0, 2.0, 201)
    x = np.tile([1.0, 2.0], (t.size, 1))
    u = np.tile([3.0], (t.size, 1))
    Q = np.diag([2.0, 1.0])
    R = np.array([[0.5]])
    # (2*1 + 1*4 + 0.5*9) * 2 s = 21, exact for constants (trapezoid); rtol at round-off level
    np.testing.assert_allclose(cost_J(t, x, u, np.zeros(2), np.zeros(1), Q, R), 21.0, rtol=1e-12)


def test_cost_J_exponential_matches_integral():
    t = np.linspace(0.0, 10.0, 10001)
    x = np.exp(-t)[:, None]
    # int_0^10 e^{-2t} dt = (1 - e^{-20}) / 2; trapezoid error ~ h^2/12 * 2 ~ 2e-7 relative
    val = cost_J(t, x, np.zeros((t.size, 1)), np.zeros(1), np.zeros(1), np.eye(1), np.eye(1))
    np.testing.assert_allclose(val, (1 - np.exp(-20)) / 2, rtol=1e-6)


def test_settling_time():
    t = np.arange(0.0, 10.0, 0.1)
    y = np.exp(-t)
    ts = settling_time_s(t, y, 0.0, band=0.05)
    # first sample after which |y| <= 0.05 stays: t = ln(20) = 2.996 -> next grid point 3.0
    np.testing.assert_allclose(ts, 3.0, atol=1e-9)
    assert np.isnan(settling_time_s(t, np.ones_like(t), 0.0, band=0.1))
    assert settling_time_s(t, np.zeros_like(t), 0.0, band=0.1) == 0.0


def test_simulate_linear_first_order_step():
    t = np.linspace(0.0, 5.0, 501)
    A = np.array([[-2.0]])
    B = np.array([[4.0]])
    du = np.ones((t.size, 1))
    x = simulate_linear(A, B, np.array([1.0]), t, du)
    exact = 2.0 + (1.0 - 2.0) * np.exp(-2.0 * t)
    # exact ZOH discretization of a constant input: round-off only
    np.testing.assert_allclose(x[:, 0], exact, rtol=1e-10, atol=1e-12)


def test_steps_to_array_and_helpers():
    t = np.arange(0.0, 3.0, 0.5)
    u = steps_to_array(t, ("a", "b"), np.array([1.0, 2.0]), [(1.0, {"b": 5.0}), (2.0, {"a": 0.0})])
    np.testing.assert_array_equal(u[:, 1], [2, 2, 5, 5, 5, 5])
    np.testing.assert_array_equal(u[:, 0], [1, 1, 1, 1, 0, 0])
    np.testing.assert_allclose(trapezoid(np.ones(3), np.array([0.0, 1.0, 3.0])), 3.0, rtol=1e-15)
    np.testing.assert_allclose(rms(np.array([3.0, -3.0])), 3.0, rtol=1e-15)
