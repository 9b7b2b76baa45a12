"""Runtime blocks, each checked against an independent computation."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import cumulative_trapezoid

from labsuite.control.blocks import (
    PAPER_SWEEP,
    DelayedPI,
    FrequencySweep,
    KalmanFilter,
    MeasurementNoise,
    Quantizer,
    Reference,
    StateFeedback,
    WhiteNoise,
    sweep_frequency,
    sweep_phase,
)
from labsuite.control.design import kalman, linearize
from labsuite.cosim import Simulation
from labsuite.errors import InputError
from labsuite.models import get_plant


@pytest.fixture(scope="module")
def tr():
    m = get_plant("twin-rotor")
    op = m.default_operating_point()
    return m, op, linearize(m, op)


def test_state_feedback_formula_saturation_and_reference(tr, rng):
    m, op, lin = tr
    K = rng.normal(size=(2, 8))
    fb = StateFeedback.from_model(m, K, op, reference_states=("phi",))
    fb.reset(rng=rng, t0_s=0.0)
    x = op.x0 + 1e-3 * rng.normal(size=8)
    ref = 0.05
    u = fb.step(0.0, np.concatenate([x, [ref]]))
    xr = op.x0.copy()
    xr[0] = ref
    expected = np.clip(op.u0[:2] - K @ (x - xr), -10, 10)
    np.testing.assert_allclose(u, expected, rtol=1e-13, atol=1e-13)  # same formula, rounding only
    big = fb.step(0.0, np.concatenate([x + 100.0, [0.0]]))
    assert set(np.abs(big)) <= {10.0}  # saturated at model.input_limits (+-10 V)
    assert [s.name for s in fb.outputs] == ["v_theta", "v_phi"] and fb.inputs[-1].name == "ref_phi"
    with pytest.raises(InputError) as info:
        StateFeedback(np.ones((2, 3)), state_names=["a", "b"], state_units=["rad", "rad"], control_names=["u"],
                      control_units=["V"], x0=[0, 0], u0=[0], limits={"uu": (1, 0)})
    assert "K: shape (2, 3), expected (1, 2)" in str(info.value) and "unknown signal 'uu'" in str(info.value)


def test_kalman_continuous_matches_exact_discretization_of_the_observer_ode(tr, rng):
    m, op, lin = tr
    W, V = np.diag([1.3e-6, 1.7e-6]), np.diag([8.6e-4, 3.0e-4])
    kd = kalman(lin.A, lin.C, lin.G, W, V)
    Ts = 1e-3
    kf = KalmanFilter.from_model(m, lin, op, sample_time_s=Ts, L=kd.L)
    assert kf.feedthrough == frozenset()  # predictor form: no algebraic loop with the controller
    xh = kf.reset(rng=rng, t0_s=0.0)
    np.testing.assert_array_equal(xh, op.x0)
    # independent check: integrate the continuous observer ODE with u, y held over each sample
    F = lin.A - kd.L @ lin.C
    us = op.u0[:2] + 0.1 * rng.normal(size=(6, 2))
    ys = 0.01 * rng.normal(size=(6, 2))
    dx = np.zeros(8)
    out = [kf.step(0.0, np.concatenate([us[0], ys[0]]))]
    for k in range(1, 6):
        # the block at step k receives u[k-1] (held from the previous step) and y[k]
        out.append(kf.step(k * Ts, np.concatenate([us[k - 1], ys[k]])))
    for k in range(1, 6):
        e = lin.B @ (us[k - 1] - op.u0[:2]) + kd.L @ ys[k - 1]
        # exact solution of dx' = F dx + e over Ts: expm(F Ts) dx + F^-1 (expm(F Ts) - I) e
        E = sla.expm(F * Ts)
        dx = E @ dx + np.linalg.solve(F, (E - np.eye(8)) @ e)
        # the currents' poles (-9300 rad/s) make F^-1 (E - I) ill-conditioned: 1e-9 absolute on tiny deviations
        np.testing.assert_allclose(out[k], op.x0 + dx, rtol=1e-7, atol=1e-9)


def test_kalman_discrete_covariance_converges_to_the_dare(tr, rng):
    m, op, lin = tr
    W, V, Ts = np.diag([1.3e-6, 1.7e-6]), np.diag([8.6e-4, 3.0e-4]), 5e-2
    kf = KalmanFilter.from_model(m, lin, op, sample_time_s=Ts, W=W, V=V, mode="discrete", P0=1e-2 * np.eye(8))
    assert kf.feedthrough == frozenset({"y_phi", "y_theta"})
    kf.reset(rng=rng, t0_s=0.0)
    y = m.eval_h(op.x0, op.u0)
    for k in range(6000):
        kf.step(k * Ts, np.concatenate([op.u0[:2], y]))
    # a priori covariance from the DARE of (Phi, C, Qd, Rd); the filter holds the a posteriori one
    Pp = sla.solve_discrete_are(kf.Phi.T, lin.C.T, kf.Qd, kf.Rd)
    Kk = Pp @ lin.C.T @ np.linalg.inv(lin.C @ Pp @ lin.C.T + kf.Rd)
    P_post = (np.eye(8) - Kk @ lin.C) @ Pp
    # 6000 Riccati iterations (300 s) from P0 converge below this tolerance (slowest filter mode ~0.1 rad/s);
    # atol 1e-10 of the largest entry: the DARE solver leaves ~1e-15 where the exact entries are 0
    np.testing.assert_allclose(kf.P, P_post, rtol=1e-5, atol=1e-10 * np.max(np.abs(P_post)))
    # Van Loan Qd against a fine quadrature of expm(A s) G W G' expm(A' s)
    s = np.linspace(0, Ts, 1001)
    integrand = np.array([sla.expm(lin.A * si) @ lin.G @ W @ lin.G.T @ sla.expm(lin.A.T * si) for si in s])
    from scipy.integrate import simpson

    Qd_num = simpson(integrand, x=s, axis=0)
    np.testing.assert_allclose(kf.Qd, Qd_num, rtol=1e-6, atol=1e-9 * np.max(np.abs(Qd_num)))  # Simpson error


def test_delayed_pi_uses_the_exact_delayed_sample_and_integrates_y(rng):
    h = get_plant("helicopter-3dof")
    op = h.default_operating_point()
    n = 6
    K0 = np.zeros((2, 8))
    K1 = np.zeros((2, 8))
    K1[0, 0] = 1.0   # u1 - u0 = eps(t - h)
    K0[1, 6] = 2.0   # u2 - u0 = 2 int (eps - 0)
    Ts, delay = 0.01, 0.03
    pi = DelayedPI.from_model(h, K0, K1, op, delay_s=delay, sample_time_s=Ts, saturate=False)
    assert pi.delay_samples == 3
    pi.reset(rng=rng, t0_s=0.0)
    eps = rng.normal(size=20)
    outs = []
    for k in range(20):
        x = op.x0.copy()
        x[0] = eps[k]
        outs.append(pi.step(k * Ts, np.concatenate([x, [eps[k], 0.0]])))
    outs = np.array(outs)
    delayed = np.array([eps[max(k - 3, 0)] if k >= 3 else eps[0] for k in range(20)])  # initial-function history
    np.testing.assert_allclose(outs[:, 0] - op.u0[0], delayed, rtol=0, atol=1e-14)  # a copy: exact up to +-u0
    integral = np.concatenate([[0.0], np.cumsum(eps[:-1]) * Ts])  # held y: rectangle rule is exact
    np.testing.assert_allclose(outs[:, 1] - op.u0[1], 2 * integral, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(outs[:, 2], integral, rtol=1e-13, atol=1e-15)  # recorded integral state
    with pytest.raises(InputError, match="not an integer multiple of sample_time_s"):
        DelayedPI.from_model(h, K0, K1, op, delay_s=0.015, sample_time_s=Ts)
    del n


def test_frequency_sweep_closed_form_phase_and_intervals():
    t = np.linspace(0.0, 500.0, 200001)
    w = sweep_frequency(t, **{k: PAPER_SWEEP[k] for k in ("T_rec_s", "omega_min_rad_s", "omega_max_rad_s", "q1",
                                                           "q2")})
    th = sweep_phase(t, **{k: PAPER_SWEEP[k] for k in ("T_rec_s", "omega_min_rad_s", "omega_max_rad_s", "q1", "q2")})
    # closed form vs. trapezoid integral of omega (h = 2.5 ms: error ~ h^2 * max|omega''| * T / 12 << 1e-3 rad)
    np.testing.assert_allclose(th, cumulative_trapezoid(w, t, initial=0.0), rtol=0, atol=1e-3)
    assert w[0] == pytest.approx(0.3, abs=1e-15)
    # the paper's formula (seed 000, section 4.1) written out: omega = w_min + q2 (e^(q1 t / T_rec) - 1) (w_max - w_min)
    # with q1 = 4, q2 = 0.0187, T_rec = 500 s, w_min = 0.3, w_max = 12 rad/s; expm1 vs exp - 1: rounding only
    w_paper = 0.3 + 0.0187 * (np.exp(4.0 * t / 500.0) - 1.0) * (12.0 - 0.3)
    np.testing.assert_allclose(w, w_paper, rtol=1e-13, atol=0)
    assert PAPER_SWEEP["amplitude"] == 0.003  # G_j = 0.003 (paper, section 5)
    # Q_w(T_rec) = 0.0187 (e^4 - 1) = 1.0023: the sweep ends at w_max (0.3 + 1.0023 * 11.7 = 12.03 rad/s)
    assert w[-1] == pytest.approx(0.3 + 0.0187 * np.expm1(4.0) * 11.7, rel=1e-12)
    sw = FrequencySweep([("eta_eps", "rad/s2"), ("eta_phi", "rad/s2")], intervals=[(1.0, 2.0), (3.0, np.inf)])
    sim = Simulation([sw], [], dt_s=0.01)
    r = sim.run(t_final_s=4.0)
    inside = ((r.time_s >= 1.0 - 1e-12) & (r.time_s <= 2.0 + 1e-12)) | (r.time_s >= 3.0 - 1e-12)
    assert np.all(r["sweep.eta_eps"][~inside] == 0.0)
    expected = 0.003 * np.sin(sweep_phase(r.time_s, **sw.sweep))
    np.testing.assert_allclose(r["sweep.eta_eps"][inside], expected[inside], rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(r["sweep.eta_eps"], r["sweep.eta_phi"])  # eta_1 = eta_2 as in the paper


def test_white_noise_psd_scaling_and_measurement_noise_statistics():
    W = np.array([[1.3e-6, 0.0], [0.0, 1.7e-6]])
    Ts = 1e-3
    pn = WhiteNoise([("tau_d_phi", "N.m"), ("tau_d_theta", "N.m")], W, sample_time_s=Ts)
    mn = MeasurementNoise([("phi", "rad")], [[8.6e-4]], sample_time_s=Ts)
    src = Reference({"phi": ("rad", [(0.0, 0.25)])})
    sim = Simulation([pn, mn, src], ["ref.phi -> meas_noise.phi"], dt_s=Ts)
    r = sim.run(t_final_s=40.0, seed=11)
    N = len(r.time_s) - 1
    samples = np.column_stack([r["noise.tau_d_phi"][1:], r["noise.tau_d_theta"][1:]])
    # PSD W held over Ts: per-sample variance W / Ts; 40000 samples -> relative std of a variance ~ 0.7 %
    np.testing.assert_allclose(np.var(samples, axis=0), np.diag(W) / Ts, rtol=0.04)
    assert abs(np.mean(samples[:, 0])) < 4 * np.sqrt(W[0, 0] / Ts / N)
    v = r["meas_noise.phi"] - 0.25
    np.testing.assert_allclose(np.var(v), 8.6e-4, rtol=0.04)  # per-sample variance V (guide's sensor V)


def test_quantizer_and_reference_steps():
    q = 2 * np.pi / 4096
    qb = Quantizer({"eps": ("rad", q)})
    x = np.linspace(-0.3, 0.3, 1001)
    y = np.array([qb.step(0.0, np.array([v]))[0] for v in x])
    np.testing.assert_allclose(y / q, np.round(y / q), rtol=0, atol=1e-9)  # integer counts
    assert np.max(np.abs(y - x)) <= q / 2 + 1e-15
    ref = Reference.steps("ref", "phi_ref", "rad", initial=0.0, times_s=[1.0, 2.0], values=[0.2, -0.1])
    vals = [ref.step(t, np.empty(0))[0] for t in (0.0, 0.999, 1.0, 1.5, 2.0, 5.0)]
    assert vals == [0.0, 0.0, 0.2, 0.2, -0.1, -0.1]
    with pytest.raises(InputError, match="expected > 0"):
        Quantizer({"eps": ("rad", 0.0)})


def test_fast_kernels_do_exactly_what_step_does(tr, rng):
    """The in-place kernels used by the master against the reference step() of the same blocks."""
    m, op, lin = tr
    kd = kalman(lin.A, lin.C, lin.G, np.diag([1.3e-6, 1.7e-6]), np.diag([8.6e-4, 3.0e-4]))
    xh0 = op.x0 + 0.01 * rng.normal(size=8)

    K = rng.normal(size=(2, 8))

    def make():
        return [KalmanFilter.from_model(m, lin, op, sample_time_s=1e-3, L=kd.L, xhat0=xh0),
                StateFeedback.from_model(m, K, op),
                WhiteNoise([("a", "N.m"), ("b", "N.m")], np.diag([1e-6, 2e-6]), sample_time_s=1e-3),
                MeasurementNoise([("phi", "rad"), ("theta", "rad")], [1e-4, 2e-4], sample_time_s=1e-3)]

    ref_blocks, fast_blocks = make(), make()
    inputs = [10 * rng.normal(size=len(b.inputs)) + (0 if i else 1.0) for i, b in enumerate(ref_blocks)]
    for i, (a, b) in enumerate(zip(ref_blocks, fast_blocks, strict=True)):
        a.reset(rng=np.random.default_rng(4), t0_s=0.0)
        b.reset(rng=np.random.default_rng(4), t0_s=0.0)
        u = np.empty(len(b.inputs))
        y = np.empty(len(b.outputs))
        run = b.kernel(u, y)
        for k in range(2100):  # > 2 noise chunks of 1024 samples
            uk = inputs[i] * np.cos(0.1 * k)
            u[:] = uk
            run(k * 1e-3)
            # the Kalman kernel works in absolute coordinates (rounding of x0 + dx only); the rest is identical
            np.testing.assert_allclose(y, a.step(k * 1e-3, uk), rtol=1e-12, atol=1e-12, err_msg=type(a).__name__)


def test_kalman_discrete_starts_from_xhat0_and_p0(tr, rng):
    # the first two samples of the discrete filter against the textbook recursion written out here
    m, op, lin = tr
    W, V, Ts = np.diag([1.3e-6, 1.7e-6]), np.diag([8.6e-4, 3.0e-4]), 1e-2
    P0 = np.diag(rng.uniform(1e-4, 1e-2, size=8))
    xhat0 = op.x0 + 0.05 * rng.normal(size=8)
    kf = KalmanFilter.from_model(m, lin, op, sample_time_s=Ts, W=W, V=V, mode="discrete", P0=P0, xhat0=xhat0)
    np.testing.assert_array_equal(kf.reset(rng=rng, t0_s=0.0), xhat0)  # held before the first hit (a copy)
    np.testing.assert_array_equal(kf.P, P0)
    # Phi = expm(A Ts); Gamma = int_0^Ts expm(A s) ds B by Simpson (independent of the block's augmented expm)
    np.testing.assert_allclose(kf.Phi, sla.expm(lin.A * Ts), rtol=1e-12, atol=1e-14)  # same expm: round-off
    from scipy.integrate import simpson

    s = np.linspace(0.0, Ts, 2001)
    Gam = simpson(np.array([sla.expm(lin.A * si) for si in s]), x=s, axis=0) @ lin.B
    # Simpson error on the -9300 rad/s current modes at h = 5 us: ~1e-9 of the largest entry
    np.testing.assert_allclose(kf.Gam, Gam, rtol=1e-6, atol=1e-9 * np.max(np.abs(Gam)))
    y0 = m.eval_h(op.x0, op.u0)
    u0 = op.u0[:2]
    C, Rd = lin.C, V / Ts
    us = u0 + 0.1 * rng.normal(size=(2, 2))
    ys = y0 + 0.01 * rng.normal(size=(2, 2))
    # k = 0: update only, from (xhat0, P0)
    dx, P = xhat0 - op.x0, P0
    K = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rd)
    dx = dx + K @ (ys[0] - y0 - C @ dx)
    P = (np.eye(8) - K @ C) @ P
    got0 = kf.step(0.0, np.concatenate([us[0], ys[0]]))
    # a handful of 8x8 products and one 2x2 inverse: round-off relative to the state scale
    np.testing.assert_allclose(got0, op.x0 + dx, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(kf.P, P, rtol=1e-9, atol=1e-12 * np.max(P))
    # k = 1: predict with u held over [t0, t1) (the u input at k = 1), then update
    dx = kf.Phi @ dx + Gam @ (us[1] - u0)
    P = kf.Phi @ P @ kf.Phi.T + kf.Qd
    K = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rd)
    dx = dx + K @ (ys[1] - y0 - C @ dx)
    got1 = kf.step(Ts, np.concatenate([us[1], ys[1]]))
    # Gamma from Simpson (above, ~1e-6 relative) enters through a 0.1 V input deviation
    np.testing.assert_allclose(got1, op.x0 + dx, rtol=1e-6, atol=1e-9)
    assert np.max(np.abs(got1 - got0)) > 1e-4  # the update moved the estimate (the check is not trivial)
    with pytest.raises(InputError, match="P0 is only used by mode='discrete'"):
        KalmanFilter.from_model(m, lin, op, sample_time_s=Ts, L=np.zeros((8, 2)), P0=P0)


def test_delayed_pi_zero_history_and_no_delay(rng):
    h = get_plant("helicopter-3dof")
    op = h.default_operating_point()
    K0, K1 = np.zeros((2, 8)), np.zeros((2, 8))
    K1[0, 0] = 1.0  # u1 - u0 = eps(t - h)
    eps = 0.1 + rng.uniform(size=8)  # > 0: a zero in the output can only come from the history
    for history, delay_s, expected in (("zero", 0.02, [0.0, 0.0, *eps[:6]]),  # z = 0 before t0 + h
                                       ("initial", 0.0, list(eps))):  # h = 0: z(t - 0) = z(t)
        pi = DelayedPI.from_model(h, K0, K1, op, delay_s=delay_s, sample_time_s=0.01, saturate=False,
                                  history=history)
        pi.reset(rng=rng, t0_s=0.0)
        got = []
        for k in range(8):
            x = op.x0.copy()
            x[0] = eps[k]
            got.append(pi.step(k * 0.01, np.concatenate([x, [eps[k], 0.0]]))[0] - op.u0[0])
        # a buffered copy of eps plus and minus u0: exact up to the rounding of u0
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-14, err_msg=history)
