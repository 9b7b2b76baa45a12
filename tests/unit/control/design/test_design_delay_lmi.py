"""Delay LMI (paper §2-3): known answers, the paper's values, and two-way checks (LMI vs spectrum vs DDE)."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.control.design import linearize
from labsuite.control.design.delay_lmi import (
    delay_spectrum,
    disturbance_gamma,
    lmi_map,
    minimize_mu,
    proposition1,
    simulate_delay_system,
    sweep_disturbance,
    theorem1,
    verify_gains,
)
from labsuite.errors import DesignError, InputError
from labsuite.models import get_plant
from labsuite.models.helicopter import PAPER_K0, PAPER_K1, PAPER_RESULTS


@pytest.fixture(scope="module")
def heli():
    return linearize(get_plant("helicopter-3dof"))


@pytest.mark.parametrize("a", [1.0, 2.5])
def test_scalar_delay_stability_limit(a):
    # x' = -a x(t - h) is stable iff a h < pi / 2; at the limit the roots are s = +-j a.
    h_lim = np.pi / (2 * a)
    assert delay_spectrum([[0.0]], [[-a]], 0.9 * h_lim).abscissa < 0
    assert delay_spectrum([[0.0]], [[-a]], 1.1 * h_lim).abscissa > 0
    sp = delay_spectrum([[0.0]], [[-a]], h_lim)
    # Newton-polished root: |Re| and |Im - a| at round-off level (1e-10 allows for the exp evaluation).
    assert abs(sp.roots[0].real) < 1e-10
    np.testing.assert_allclose(abs(sp.roots[0].imag), a, rtol=1e-10)


def test_spectrum_matches_lambert_w_for_scalar_case():
    # Scalar x' = a0 x + a1 x(t - h): roots s = a0 + W_k(a1 h e^{-a0 h}) / h (branches k = 0, +-1, ...);
    # the principal pair is rightmost.
    from scipy.special import lambertw

    a0, a1, h = -1.0, -0.8, 0.7
    expected = [a0 + lambertw(a1 * h * np.exp(-a0 * h), k) / h for k in (0, -1, 1, -2, 2)]
    sp = delay_spectrum([[a0]], [[a1]], h)
    # rtol 1e-10: both are converged to round-off; compare as sets (conjugate order is arbitrary).
    for z in expected[:4]:
        assert np.min(np.abs(sp.roots - z)) < 1e-10 * abs(z)
    np.testing.assert_allclose(sp.abscissa, expected[0].real, rtol=1e-10)


def test_theorem1_scalar_feasible_and_certified_decay_matches_simulation():
    A0, A1, h, sigma = np.array([[-2.0]]), np.array([[0.5]]), 0.3, 0.5
    res = theorem1(A0, A1, h, sigma)
    assert res.certificate.valid and res.certificate.lmi_max_eig < 0
    t, x = simulate_delay_system(A0, A1, h, [1.0], t_final_s=10.0)
    bound = res.stability.bound(t, 0.0, 1.0)
    # gamma = 0: ||x(t)|| <= sqrt((lP + h lQ) / lP) e^{-sigma t} ||phi||; RK4 error ~1e-10.
    assert np.all(np.abs(x[:, 0]) <= bound + 1e-9)
    # The certified decay cannot exceed the true one: sigma <= -(spectral abscissa).
    assert sigma <= -delay_spectrum(A0, A1, h).abscissa


def test_theorem1_infeasible_names_status():
    with pytest.raises(DesignError, match="status 'infeasible"):
        theorem1([[1.0]], [[0.0]], 0.1, 0.1)
    with pytest.raises(InputError) as exc:
        theorem1([[1.0]], [[0.0, 1.0]], -0.1, 0.0)
    assert len(exc.value.problems) == 3


def test_paper_gains_verified_by_lmi_and_spectrum(heli):
    v = verify_gains(heli.A, heli.B, heli.C, PAPER_K0, PAPER_K1, PAPER_RESULTS["h_s"], PAPER_RESULTS["sigma"])
    assert v.lmi_status == "certified" and v.lmi.certificate.valid
    # The brief's figure: rightmost delay-free root about -0.37; with h = 0.01 and |K1| ~ 1e-3 the delay
    # moves it by < 1e-4 (checked against the pseudospectral + Newton roots).
    np.testing.assert_allclose(v.delay_free_abscissa, -0.37, atol=5e-3)
    np.testing.assert_allclose(v.spectrum.abscissa, v.delay_free_abscissa, atol=1e-4)
    assert v.spectrum.residuals.max() < 1e-10
    # A certified decay sigma implies every root has Re <= -sigma.
    assert v.spectrum.abscissa <= -PAPER_RESULTS["sigma"]


def test_proposition1_design_is_certified_and_decays(heli):
    sigma, h = PAPER_RESULTS["sigma"], PAPER_RESULTS["h_s"]
    d = proposition1(heli.A, heli.B, heli.C, h, sigma)
    assert d.certificate.valid and d.certificate.status == "optimal"
    np.testing.assert_allclose(d.K0 @ d.Q0, d.Y0, rtol=1e-9, atol=1e-9)  # K0 = Y0 Q0^-1
    v = verify_gains(heli.A, heli.B, heli.C, d.K0, d.K1, h, sigma)
    assert v.lmi_status == "certified"
    assert v.spectrum.abscissa <= -sigma + 1e-6


def test_minimize_mu_reproduces_paper_mu(heli):
    sigma, h, G = PAPER_RESULTS["sigma"], PAPER_RESULTS["h_s"], PAPER_RESULTS["G_j"]
    d = minimize_mu(heli.A, heli.B, heli.C, h, sigma)
    plain = proposition1(heli.A, heli.B, heli.C, h, sigma)
    assert d.kappa <= plain.kappa
    # With the paper's gamma = 0.003 the minimal certified mu is 0.496 (the paper prints 0.49); the SDP
    # optimum is unique to the solver tolerance ~1e-6 relative, atol 0.01 leaves room for solver versions.
    np.testing.assert_allclose(d.stability.mu_bound(G), PAPER_RESULTS["mu"], atol=0.01)
    # The gains have the paper's sign pattern (symmetric/antisymmetric columns for the two motors).
    assert np.all(np.sign(d.K0[0, [0, 3, 6]]) == np.sign(PAPER_K0[0, [0, 3, 6]]))


def test_gamma_from_applied_sweep_and_bound_18_holds(heli):
    sigma, h, G = PAPER_RESULTS["sigma"], PAPER_RESULTS["h_s"], PAPER_RESULTS["G_j"]
    t = np.linspace(0.0, PAPER_RESULTS["T_rec_s"], 200001)
    eta = sweep_disturbance(t)
    E = np.zeros((t.size, 8))
    E[:, 3:6] = eta[:, None]  # eta_1 = eta_2 = eta_3 on the three accelerations
    gamma = disturbance_gamma(E)
    # sup ||eta_hat|| = sqrt(3) G (|sin| reaches 1 to within the grid): not the 0.003 of the text.
    np.testing.assert_allclose(gamma, np.sqrt(3) * G, rtol=1e-6)
    d = minimize_mu(heli.A, heli.B, heli.C, h, sigma)
    A0, A1 = d.Ahat + d.Bhat @ d.K0, d.Bhat @ d.K1
    phi = np.zeros(8)
    phi[0] = 5.0  # large enough that ||phi|| > c1 and T > 0 (the system is linear)
    mu = 1.01 * d.stability.mu_bound(gamma)
    T = d.stability.settling_time_s(gamma, 5.0, mu)
    assert T > 0
    ts, z = simulate_delay_system(A0, A1, h, phi, t_final_s=T + 5.0,
                                  eta=lambda tt: np.r_[0, 0, 0, [sweep_disturbance(tt)] * 3, 0, 0])
    norm = np.linalg.norm(z, axis=1)
    bound = d.stability.bound(ts, gamma, float(np.linalg.norm(phi)))
    # The bound (18) holds along the whole simulated run (it is conservative by orders of magnitude).
    assert np.all(norm <= bound)
    assert norm[ts >= T].max() <= mu


def test_lmi_map_small_grid(heli):
    m = lmi_map(heli.A, heli.B, heli.C, sigmas=[0.1, 0.3, 0.6], hs_s=[0.01, 0.1], gamma=0.003)
    assert m.feasible.all()
    # mu = gamma kappa / sigma is smallest near the paper's sigma = 0.3 (kappa grows fast with sigma).
    assert np.argmin(m.mu[:, 0]) == 1
    # The undelayed gain is free, so feasibility and mu hardly depend on h (rtol 1e-3: solver tolerance).
    np.testing.assert_allclose(m.mu[:, 0], m.mu[:, 1], rtol=1e-3)


def test_clarabel_runs_single_threaded():
    """Clarabel's default thread pool does not survive fork(): an experiment worker forked after an LMI solve
    in the parent hung in its first solve (the combined test run of design + experiments). The LMIs are solved
    with max_threads = 1."""
    from labsuite.control.design import delay_lmi

    seen = {}

    class Prob:
        status = "optimal"

        def solve(self, **kw):
            seen.update(kw)

    name, status, _ = delay_lmi._solve(Prob(), "CLARABEL")
    assert (name, status) == ("CLARABEL", "optimal")
    assert seen == {"solver": "CLARABEL", "max_threads": 1}
