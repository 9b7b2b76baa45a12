"""Integral action (LQI) and the input-disturbance Kalman filter: structure, offset-free steady states, errors."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.control.design import augment_disturbance, augment_integral, kalman_disturbance, linearize, lqi, lqr
from labsuite.errors import DesignError, InputError
from labsuite.models import get_plant


@pytest.fixture(scope="module")
def lm():
    return linearize(get_plant("twin-rotor"), {"phi0_rad": 0.2})


def test_augmented_model_structure(lm):
    Aa, Ba = augment_integral(lm.A, lm.B, lm.C)
    n, p = lm.n_states, lm.C.shape[0]
    assert Aa.shape == (n + p, n + p) and Ba.shape == (n + p, 2)
    np.testing.assert_array_equal(Aa[n:, :n], lm.C)  # z' = y (exact copy, no arithmetic)
    assert not Aa[:, n:].any() and not Ba[n:].any()
    Ad, Bd, Cd = augment_disturbance(lm.A, lm.B, lm.C)
    np.testing.assert_array_equal(Ad[:n, n:], lm.B)
    assert not Ad[n:].any() and not Cd[:, n:].any()


def test_lqi_is_the_lqr_of_the_augmented_model_and_removes_constant_offsets(lm):
    Q = np.diag([200.0, 1, 100, 1, 0, 0, 0, 0])
    R = np.eye(2)
    Qi = np.diag([1e3, 1e4])
    d = lqi(lm.A, lm.B, lm.C, Q, R, Qi)
    Aa, Ba = augment_integral(lm.A, lm.B, lm.C)
    ref = lqr(Aa, Ba, np.block([[Q, np.zeros((8, 2))], [np.zeros((2, 8)), Qi]]), R)
    # same Riccati problem solved twice: round-off only (rtol 1e-10 of the gains)
    np.testing.assert_allclose(d.K, ref.K, rtol=1e-10, atol=1e-10 * np.max(np.abs(ref.K)))
    assert np.all(d.poles.real < 0)
    # closed loop with a constant input disturbance dist (V): the equilibrium has y = C x = 0 exactly
    dist = np.array([0.3, -0.2])
    M = np.block([[lm.A - lm.B @ d.Kx, -lm.B @ d.Ki], [lm.C, np.zeros((2, 2))]])
    xz = np.linalg.solve(M, np.r_[-lm.B @ dist, 0, 0])
    np.testing.assert_allclose(lm.C @ xz[:8], 0.0, atol=1e-12)  # linear solve: round-off
    # while the plain LQR settles off: the offset integral action removes
    K = lqr(lm.A, lm.B, Q, R).K
    x_plain = np.linalg.solve(lm.A - lm.B @ K, -lm.B @ dist)
    assert np.max(np.abs(lm.C @ x_plain)) > 1e-3


def test_lqi_refuses_uncontrollable_integrators():
    # one input, two integrated outputs: rank [[A, B], [C, 0]] < n + p
    A = np.array([[0.0, 1.0], [-1.0, -1.0]])
    B = np.array([[0.0], [1.0]])
    with pytest.raises(DesignError, match=r"rank \[\[A, B\], \[C, 0\]\] = 3 < n \+ p = 4"):
        lqi(A, B, np.eye(2), np.eye(2), np.eye(1), np.eye(2))
    with pytest.raises(InputError, match="Qi"):
        lqi(A, B, np.eye(2)[:1], np.eye(2), np.eye(1), np.eye(2))


def test_disturbance_kalman_filter_settles_without_bias(lm):
    W = np.diag([1.3e-6, 1.7e-6])
    V = np.diag([8.6e-4, 3.0e-4])
    kd = kalman_disturbance(lm.A, lm.B, lm.C, lm.G, W, V, np.eye(2))
    assert np.all(kd.poles.real < 0)
    # plant held at an equilibrium dx with the input du + dist; the observer only knows du
    K = lqr(lm.A, lm.B, np.diag([200.0, 1, 100, 1, 0, 0, 0, 0]), np.eye(2)).K
    dist = np.array([0.2, -0.4])
    n = lm.n_states
    # closed loop u = -K xhat, observer on [x; d]: solve the joint linear equilibrium
    Aa, Ba, Ca, L = kd.A, kd.B, kd.C, kd.L
    Kf = np.hstack([K, np.eye(2)])  # feed-forward of the estimated offsets
    top = np.hstack([lm.A, -lm.B @ Kf])
    bot = np.hstack([L @ lm.C, Aa - Ba @ Kf - L @ Ca])
    sol = np.linalg.solve(np.vstack([top, bot]), np.r_[-lm.B @ dist, np.zeros(n + 2)])
    x, xa = sol[:n], sol[n:]
    # linear solves: agreement to round-off (atol 1e-9 in rad and V)
    np.testing.assert_allclose(lm.C @ x, Ca @ xa, atol=1e-9)  # zero mean innovation
    np.testing.assert_allclose(xa[n:], dist, atol=1e-9)  # the offsets are estimated exactly
    np.testing.assert_allclose(lm.C @ x, 0.0, atol=1e-9)  # and cancelled: no steady-state error
