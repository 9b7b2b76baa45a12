"""The paper's delay LMI on the reduced Twin Rotor: certificate re-verified independently, embedding, limits."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.control.design.delay_lmi import (
    disturbance_gamma,
    simulate_delay_system,
    sweep_disturbance,
    verify_gains,
)
from labsuite.control.design.twin_delay import H_S, SIGMA, design_twin_delayed_pi, embed_gains
from labsuite.errors import DesignError, InputError
from labsuite.models import get_plant


@pytest.fixture(scope="module")
def twin():
    return design_twin_delayed_pi()


@pytest.fixture(scope="module")
def twin_feasibility():
    return design_twin_delayed_pi(method="feasibility")


@pytest.mark.parametrize("which", ["twin", "twin_feasibility"])
def test_lmi_certificate_re_verified_from_the_raw_variables(request, which):
    # The LMI (14) assembled here from Q0, Q1, Y0, Y1 and the augmented plant, independently of the module's
    # own _lmi_matrix: every eigenvalue < 0, Q0 >= I (normalization, up to the solver's 1e-7), Q1 > 0.
    d = request.getfixturevalue(which).design
    A, B, Q0, Q1, Y0, Y1 = d.Ahat, d.Bhat, d.Q0, d.Q1, d.Y0, d.Y1
    tl = A @ Q0 + Q0 @ A.T + B @ Y0 + Y0.T @ B.T + Q1 + 2 * SIGMA * Q0
    M = np.block([[tl, B @ Y1], [(B @ Y1).T, -np.exp(-2 * SIGMA * H_S) * Q1]])
    M = 0.5 * (M + M.T)
    assert np.max(np.linalg.eigvalsh(M)) < 0.0
    assert np.min(np.linalg.eigvalsh(Q0)) >= 1.0 - 1e-7 and np.min(np.linalg.eigvalsh(Q1)) > 0.0
    np.testing.assert_allclose(d.K0 @ Q0, Y0, rtol=1e-9, atol=1e-9)  # K0 = Y0 Q0^-1
    np.testing.assert_allclose(d.K1 @ Q0, Y1, rtol=1e-9, atol=1e-9)
    assert d.Ahat.shape == (8, 8) and d.K0.shape == (2, 8)  # 6 reduced states + 2 integrals


def test_certificate_in_the_analysis_coordinates(twin):
    # The congruence of the proof of Proposition 1: P = Q0^-1, Q = Q0^-1 Q1 Q0^-1 must satisfy Theorem 1's
    # M(P, Q) + 2 sigma N(P) < 0 for the closed loop A0 = Ahat + Bhat K0, A1 = Bhat K1 (assembled here).
    d = twin.design
    P = np.linalg.inv(d.Q0)
    Q = P @ d.Q1 @ P
    A0, A1 = d.Ahat + d.Bhat @ d.K0, d.Bhat @ d.K1
    M = np.block([[P @ A0 + A0.T @ P + Q + 2 * SIGMA * P, P @ A1], [A1.T @ P, -np.exp(-2 * SIGMA * H_S) * Q]])
    assert np.max(np.linalg.eigvalsh(0.5 * (M + M.T))) < 0.0
    assert np.min(np.linalg.eigvalsh(0.5 * (Q + Q.T))) > 0.0


@pytest.mark.parametrize(("which", "sigma_factor"), [("twin_feasibility", 1.0), ("twin", 0.8)])
def test_closed_loop_certified_by_theorem1_and_by_the_spectrum(request, which, sigma_factor):
    # Theorem 1 re-solved on the closed loop (a second LMI, in P, Q, solved from scratch). The mu-minimizing
    # design sits on the boundary of the design LMI (kappa polished to 1e-3 above the optimum, K1 = 0), so a
    # fresh analysis solve near sigma ends 'optimal_inaccurate' (measured at 0.9 sigma); at 0.8 sigma it is
    # certified. The feasibility design is central and is certified at sigma itself.
    lm, d = request.getfixturevalue(which).linear, request.getfixturevalue(which).design
    v = verify_gains(lm.A, lm.B, lm.C, d.K0, d.K1, H_S, sigma_factor * SIGMA)
    assert v.lmi_status == "certified"
    # a certified decay sigma implies every characteristic root has Re <= -sigma (root residuals ~1e-12)
    assert v.spectrum.abscissa <= -SIGMA + 1e-6
    assert v.spectrum.residuals.max() < 1e-9


def test_mu_minimizing_design_is_not_worse_than_feasibility(twin, twin_feasibility):
    assert twin.design.kappa <= twin_feasibility.design.kappa * (1 + 1e-6)


def test_bound_18_holds_on_the_reduced_linear_delay_system(twin):
    # The practical-stability bound on the linear reduced loop with the paper's sweep on both torque inputs
    # (amplitude 0.003 N.m): ||z(t)|| <= bound(t) on the whole run, and <= mu after T (mu = 1.01 mu_bound).
    lm, d = twin.linear, twin.design
    Gh = np.vstack([lm.G, np.zeros((2, lm.G.shape[1]))])
    t = np.linspace(0.0, 500.0, 100001)
    sw = sweep_disturbance(t)
    gamma = disturbance_gamma(np.column_stack([sw, sw]) @ Gh.T)
    A0, A1 = d.Ahat + d.Bhat @ d.K0, d.Bhat @ d.K1
    phi = np.zeros(8)
    phi[0] = 0.2
    mu = 1.01 * d.stability.mu_bound(gamma)
    T = d.stability.settling_time_s(gamma, 0.2, mu)
    ts, z = simulate_delay_system(A0, A1, H_S, phi, t_final_s=max(T, 5.0) + 5.0,
                                  eta=lambda tt: Gh @ np.array([sweep_disturbance(tt)] * 2))
    norm = np.linalg.norm(z, axis=1)
    assert np.all(norm <= d.stability.bound(ts, gamma, 0.2))
    assert norm[ts >= T].max() <= mu


def test_hover_is_infeasible_with_a_named_status():
    # at phi0 = 0 the tail thrust K w|w| has zero slope: the augmented pair is not stabilizable
    with pytest.raises(DesignError, match="infeasible"):
        design_twin_delayed_pi(phi0_rad=0.0)


def test_gains_embed_by_name_into_the_full_model(twin):
    full = get_plant("twin-rotor")
    K0, K1 = twin.gains_for(full.state_names)
    assert K0.shape == (2, 10)
    i = [full.state_names.index(s) for s in ("i_phi", "i_theta")]
    assert np.all(K0[:, i] == 0.0) and np.all(K1[:, i] == 0.0)
    np.testing.assert_array_equal(K0[:, :6], twin.design.K0[:, :6])
    np.testing.assert_array_equal(K0[:, 8:], twin.design.K0[:, 6:])
    with pytest.raises(InputError, match="lacks the design states"):
        embed_gains(twin.design.K0, twin.linear.state_names, ("phi", "theta"), n_integrals=2)
    with pytest.raises(InputError, match="method"):
        design_twin_delayed_pi(method="fastest")


def test_full_model_closed_loop_is_stable_with_the_reduced_design(twin):
    # The reduced design on the full 8-state linearization (currents back in, gains zero on them): the
    # rightmost root of the delay loop moves by < 1e-3 1/s (singular perturbation, O(L_a/R_a)).
    from labsuite.control.design import linearize
    from labsuite.control.design.delay_lmi import augment, delay_spectrum

    full = linearize(get_plant("twin-rotor"), {"phi0_rad": 0.2})
    K0, K1 = twin.gains_for(full.state_names)
    Ah, Bh = augment(full.A, full.B, full.C)
    s_full = delay_spectrum(Ah + Bh @ K0, Bh @ K1, H_S)
    d = twin.design
    s_red = delay_spectrum(d.Ahat + d.Bhat @ d.K0, d.Bhat @ d.K1, H_S)
    assert abs(s_full.abscissa - s_red.abscissa) < 1e-3
    assert s_full.abscissa <= -SIGMA + 1e-3
