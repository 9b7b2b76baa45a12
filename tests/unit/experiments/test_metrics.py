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


def test_oscillation_centre_period_and_damping_of_a_known_signal():
    from labsuite.experiments.library._metrics import oscillation

    # y = c + A exp(-zeta wn t) cos(wd t): centre c, period 2 pi / wd, log decrement 2 pi zeta / sqrt(1 - zeta^2)
    zeta, wn, c = 0.02, 2.0, 0.15
    wd = wn * np.sqrt(1 - zeta ** 2)
    t = np.arange(0, 40001) * 1e-3  # t = k dt from an integer step count
    y = c + 1.2 * np.exp(-zeta * wn * t) * np.cos(wd * t)
    osc = oscillation(t, y, t_from_s=1.0)
    assert osc["n_periods"] == 3
    # peaks on a 1 ms grid: the period to the grid step, zeta to ~1 % (the sampled peaks sit up to 0.5 ms off)
    np.testing.assert_allclose(osc["period_s"], 2 * np.pi / wd, atol=1e-3)
    np.testing.assert_allclose(osc["zeta"], zeta, rtol=1e-2)
    # the time average over 3 decaying periods is within a few % of the amplitude from c, the last sample is not
    assert abs(osc["centre"] - c) < 0.05 * 1.2 * np.exp(-zeta * wn * osc["window_start_s"])
    assert osc["window_start_s"] < osc["window_end_s"] <= t[-1]


def test_oscillation_without_two_peaks_is_nan():
    from labsuite.experiments.library._metrics import oscillation, tail_max_abs

    t = np.linspace(0, 1, 101)
    osc = oscillation(t, t ** 2)
    assert osc["n_periods"] == 0 and np.isnan(osc["centre"]) and np.isnan(osc["zeta"])
    assert tail_max_abs(t, -t) == 1.0 and tail_max_abs(t[:0], t[:0]) != tail_max_abs(t[:0], t[:0])  # NaN
