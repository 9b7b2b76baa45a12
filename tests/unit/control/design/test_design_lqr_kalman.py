"""Known-answer and cross-check tests of lqr, kalman and discretize_observer."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import scipy.signal as ss

from labsuite.control.design import discretize_observer, kalman, linearize, lqr
from labsuite.errors import DesignError, InputError
from labsuite.models import get_plant

GUIDE_V = np.diag([8.6e-4, 3.0e-4])
GUIDE_W = np.diag([1.3e-6, 1.7e-6])


@pytest.mark.parametrize(("q1", "q2", "r"), [(1.0, 0.0, 1.0), (4.0, 2.0, 0.5), (100.0, 1.0, 0.01)])
def test_lqr_double_integrator_closed_form(q1, q2, r):
    # ARE of x1' = x2, x2' = u: p2 = sqrt(q1 r), p3 = sqrt(r (q2 + 2 p2)), p1 = p2 p3 / r.
    p2 = np.sqrt(q1 * r)
    p3 = np.sqrt(r * (q2 + 2 * p2))
    P = np.array([[p2 * p3 / r, p2], [p2, p3]])
    d = lqr([[0, 1], [0, 0]], [[0], [1]], np.diag([q1, q2]), [[r]])
    # rtol 1e-9: the Schur-based ARE solver is accurate to ~1e-12 on this well-conditioned 2x2.
    np.testing.assert_allclose(d.P, P, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(d.K, P[1:, :] / r, rtol=1e-9, atol=1e-12)
    assert np.all(d.poles.real < 0)


def test_lqr_matches_python_control_on_twin_rotor():
    lm = linearize(get_plant("twin-rotor"), {"phi0_rad": 0.1, "dtheta0_rad_s": 0.5})
    Q = np.diag([10, 1, 10, 1, 0, 0, 0, 0])
    R = np.eye(2)
    d = lqr(lm.A, lm.B, Q, R)
    K, S, _ = ct.lqr(lm.A, lm.B, Q, R)
    # rtol 1e-6: two ARE solvers on a stiff model (poles at -9300 rad/s) agree to about 1e-8.
    np.testing.assert_allclose(d.K, K, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(d.P, S, rtol=1e-6, atol=1e-9)


def test_lqr_input_errors_list_every_problem():
    with pytest.raises(InputError) as exc:
        lqr([[0, 1], [0, 0]], [[0], [1]], [[1, 2], [0, 1]], [[-1]])
    msgs = " | ".join(exc.value.problems)
    assert "Q: not symmetric" in msgs and "R: must be positive definite" in msgs
    with pytest.raises(InputError, match="Q: shape"):
        lqr([[0, 1], [0, 0]], [[0], [1]], np.eye(3), [[1]])
    with pytest.raises(InputError, match="Q: must be positive semidefinite"):
        lqr([[0, 1], [0, 0]], [[0], [1]], np.diag([1, -1]), [[1]])


def test_lqr_not_stabilizable_names_the_mode():
    # x1' = x1 (unstable, no input), x2' = u.
    with pytest.raises(DesignError, match="not stabilizable.*1\\+0j"):
        lqr([[1, 0], [0, 0]], [[0], [1]], np.eye(2), [[1]])


@pytest.mark.parametrize(("a", "c", "g", "W", "V"), [(-1.0, 1.0, 1.0, 3.0, 1.0), (0.5, 2.0, 0.3, 1e-3, 1e-2),
                                                    (0.0, 1.0, 1.0, 1.3e-6, 8.6e-4)])
def test_kalman_scalar_closed_form(a, c, g, W, V):
    # 2 a P - P^2 c^2 / V + g^2 W = 0  ->  P = V (a + sqrt(a^2 + c^2 g^2 W / V)) / c^2, L = P c / V.
    root = np.sqrt(a**2 + c**2 * g**2 * W / V)
    P = V * (a + root) / c**2
    d = kalman([[a]], [[c]], [[g]], [[W]], [[V]])
    # rtol 1e-9: scalar Riccati, solver accuracy ~1e-14.
    np.testing.assert_allclose(d.P[0, 0], P, rtol=1e-9)
    np.testing.assert_allclose(d.L[0, 0], P * c / V, rtol=1e-9)
    np.testing.assert_allclose(d.poles[0].real, -root, rtol=1e-9)


def test_kalman_matches_python_control_lqe_on_twin_rotor():
    lm = linearize(get_plant("twin-rotor"))
    d = kalman(lm.A, lm.C, lm.G, GUIDE_W, GUIDE_V)
    L, P, _ = ct.lqe(lm.A, lm.G, lm.C, GUIDE_W, GUIDE_V)
    # rtol 1e-6 with atol 1e-9: same Riccati equation, two solvers; entries of L for the decoupled tail
    # motor are ~1e-11 (numerically zero) and only atol applies to them.
    np.testing.assert_allclose(d.L, L, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(d.P, P, rtol=1e-6, atol=1e-12)
    assert d.poles[-1].real < 0


def test_kalman_with_feedthrough_matches_matlab_convention():
    # y = C x + H w + v: Rb = V + H W H', Nb = G W H' (MATLAB kalman). Independent check: remove the cross
    # term, A' = A - Nb Rb^-1 C, Qb' = G W G' - Nb Rb^-1 Nb', solve with python-control's lqe, and
    # rebuild L = (P C' + Nb) Rb^-1.
    rng = np.random.default_rng(3)
    A = np.array([[-1.0, 2.0], [0.0, -3.0]])
    C = np.array([[1.0, 0.0]])
    G = np.array([[1.0], [0.5]])
    H = np.array([[0.2]])
    W = np.array([[0.7]])
    V = np.array([[0.1 + rng.uniform()]])
    d = kalman(A, C, G, W, V, H=H)
    Rb = V + H @ W @ H.T
    Nb = G @ W @ H.T
    A2 = A - Nb @ np.linalg.solve(Rb, C)
    Q2 = G @ W @ G.T - Nb @ np.linalg.solve(Rb, Nb.T)
    _, P, _ = ct.lqe(A2, np.eye(2), C, 0.5 * (Q2 + Q2.T), Rb)
    L = (P @ C.T + Nb) @ np.linalg.inv(Rb)
    # rtol 1e-9: small well-conditioned problem.
    np.testing.assert_allclose(d.P, P, rtol=1e-9)
    np.testing.assert_allclose(d.L, L, rtol=1e-9)


def test_kalman_errors():
    with pytest.raises(InputError) as exc:
        kalman([[0.0]], [[1.0]], [[1.0]], [[-1.0]], [[0.0]])
    msgs = " | ".join(exc.value.problems)
    assert "W: must be positive semidefinite" in msgs and "V: must be positive definite" in msgs
    with pytest.raises(DesignError, match="not detectable"):
        kalman([[1.0, 0], [0, -1]], [[0.0, 1.0]], np.eye(2), np.eye(2), [[1.0]])


def test_discretize_observer_matches_cont2discrete_and_is_stable():
    lm = linearize(get_plant("twin-rotor"))
    d = kalman(lm.A, lm.C, lm.G, GUIDE_W, GUIDE_V)
    dt_s = 0.002
    obs = discretize_observer(lm.A, lm.B, lm.C, lm.D, d.L, dt_s)
    F = lm.A - d.L @ lm.C
    E = np.hstack([lm.B - d.L @ lm.D, d.L])
    Ad, Bd, *_ = ss.cont2discrete((F, E, np.eye(8), np.zeros((8, 4))), dt_s, method="zoh")
    # rtol 1e-9: both are the same matrix exponential; scaling-and-squaring error ~1e-13.
    np.testing.assert_allclose(obs.Ad, Ad, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(obs.Bd, Bd, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(obs.poles)) < 1.0
    # Fixed point for constant inputs equals the continuous steady state -F^-1 E [u; y].
    u = np.array([0.1, -0.2])
    y = np.array([0.05, 0.3])
    x_ss = -np.linalg.solve(F, E @ np.concatenate([u, y]))
    # rtol 1e-8: the fixed point of the exact discretization equals the continuous equilibrium exactly.
    np.testing.assert_allclose(obs.step(x_ss, u, y), x_ss, rtol=1e-8, atol=1e-12)


def test_discretize_observer_rejects_bad_inputs():
    with pytest.raises(InputError) as exc:
        discretize_observer(np.eye(2), np.ones((2, 1)), np.ones((1, 3)), [[0.0]], np.ones((2, 1)), -1.0)
    msgs = " | ".join(exc.value.problems)
    assert "C: shape" in msgs and "dt_s" in msgs


def test_helicopter_lqr_and_kalman_regression():
    # Regression on the paper's helicopter model: LQR vs python-control, and the filter vs lqe with W on the
    # three acceleration disturbances and V from the encoder quantization (res^2 / 12).
    from labsuite.models.helicopter import ENCODER_RESOLUTION_RAD

    lm = linearize(get_plant("helicopter-3dof"))
    Q = np.diag([100, 10, 10, 1, 1, 1])
    R = np.eye(2)
    d = lqr(lm.A, lm.B, Q, R)
    K, _, E = ct.lqr(lm.A, lm.B, Q, R)
    # rtol 1e-7: same Riccati equation, two solvers, well conditioned (no stiffness).
    np.testing.assert_allclose(d.K, K, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(np.sort_complex(d.poles), np.sort_complex(E), rtol=1e-7)
    V = np.diag([ENCODER_RESOLUTION_RAD[n] ** 2 / 12 for n in lm.output_names])
    W = 0.003**2 * np.eye(3)
    k = kalman(lm.A, lm.C, lm.G, W, V)
    L, P, _ = ct.lqe(lm.A, lm.G, lm.C, W, V)
    np.testing.assert_allclose(k.L, L, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(k.P, P, rtol=1e-7, atol=1e-14)


def test_lqr_cross_term_matches_python_control():
    A = np.array([[0.0, 1.0], [-2.0, -0.1]])
    B = np.array([[0.0], [1.0]])
    Q = np.diag([3.0, 1.0])
    R = np.array([[0.5]])
    N = np.array([[0.2], [0.1]])
    d = lqr(A, B, Q, R, N=N)
    K, S, _ = ct.lqr(A, B, Q, R, N)
    # rtol 1e-9: small well-conditioned problem, same equation.
    np.testing.assert_allclose(d.K, K, rtol=1e-9)
    np.testing.assert_allclose(d.P, S, rtol=1e-9)
    with pytest.raises(InputError, match="must be positive semidefinite"):
        lqr(A, B, Q, R, N=np.array([[5.0], [0.0]]))


def test_linearize_accepts_trim_result():
    from labsuite.control.design import trim_point

    model = get_plant("twin-rotor")
    tr = trim_point(model, phi0_rad=0.2)
    lm = linearize(model, tr)
    # Same point as the closed form (rtol 1e-9: Newton-converged trim).
    np.testing.assert_allclose(lm.A, linearize(model, {"phi0_rad": 0.2}).A, rtol=1e-9, atol=1e-9)


def test_riccati_existence_conditions_name_the_mode():
    # Double integrator with the position unweighted: the integrator mode is unobservable from Q^1/2.
    with pytest.raises(DesignError, match=r"0\+0j \(states pos\).*not weighted by Q"):
        lqr([[0, 1], [0, 0]], [[0], [1]], np.diag([0.0, 1.0]), [[1.0]], state_names=["pos", "vel"])
    # Noise only on the position equation: the velocity integrator is never excited.
    with pytest.raises(DesignError, match=r"states vel\).*not excited by the process noise"):
        kalman([[0, 1], [0, 0]], [[1, 0]], [[1], [0]], [[1.0]], [[1.0]], state_names=["pos", "vel"])
