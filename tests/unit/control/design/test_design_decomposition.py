"""Kalman decomposition by orthogonal staircases: a constructed system with known subspaces, the Twin
Rotor's actual linearizations against the PBH verdicts, and input validation."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.control.design import linearize
from labsuite.control.design.decomposition import PARTS, kalman_decomposition
from labsuite.control.design.linear import LinearModel
from labsuite.errors import InputError
from labsuite.models import get_plant


def _lm(A, B, C) -> LinearModel:
    n, m = B.shape
    p = C.shape[0]
    z = np.zeros
    return LinearModel(A=A, B=B, G=z((n, 0)), C=C, D=z((p, m)), H=z((p, 0)),
                       state_names=tuple(f"x{i}" for i in range(n)), control_names=tuple(f"u{j}" for j in range(m)),
                       disturbance_names=(), output_names=tuple(f"y{k}" for k in range(p)),
                       state_units=("1",) * n, control_units=("1",) * m, disturbance_units=(),
                       output_units=("1",) * p, x0=z(n), u0=z(m), input_names=tuple(f"u{j}" for j in range(m)))


def _known_system(rng):
    """Modes -1, -2 (co), -3 (c_no), -4 (nc_o), -5 (nc_no), hidden by a random orthogonal similarity."""
    A0 = np.diag([-1.0, -2.0, -3.0, -4.0, -5.0])
    B0 = np.array([[1.0], [1.0], [1.0], [0.0], [0.0]])
    C0 = np.array([[1.0, 1.0, 0.0, 1.0, 0.0]])
    Q = np.linalg.qr(rng.standard_normal((5, 5)))[0]
    return A0, B0, C0, Q @ A0 @ Q.T, Q @ B0, C0 @ Q.T


def test_constructed_system_dimensions_structure_and_transfer_function():
    rng = np.random.default_rng(20261214)
    A0, B0, C0, A, B, C = _known_system(rng)
    kd = kalman_decomposition(_lm(A, B, C), state_scale=np.ones(5))
    assert kd.dims == {"co": 2, "c_no": 1, "nc_o": 1, "nc_no": 1}
    # the block pattern holds to round-off (orthonormal bases of a 5-state model: ~1e-15)
    assert kd.structure_residual < 1e-12
    # each part carries its own eigenvalues (distinct, well separated: rtol 1e-10 of round-off size)
    expect = {"co": [-2.0, -1.0], "c_no": [-3.0], "nc_o": [-4.0], "nc_no": [-5.0]}
    for p in PARTS:
        np.testing.assert_allclose(np.sort(kd.eigenvalues[p].real), expect[p], rtol=1e-10)
    # the transfer function is that of the co part alone (exact identity; rtol 1e-10 for round-off)
    Aco, Bco, Cco = kd.blocks["A_co"], kd.blocks["B_co"], kd.blocks["C_co"]
    for s in (0.3j, 1.0 + 2.0j, 10.0j):
        full = C @ np.linalg.solve(s * np.eye(5) - A, B)
        part = Cco @ np.linalg.solve(s * np.eye(2) - Aco, Bco)
        np.testing.assert_allclose(part, full, rtol=1e-10)
    # T maps the new coordinates back: A T = T A~ (rtol 1e-12: one product of O(1) matrices)
    np.testing.assert_allclose(A @ kd.T, kd.T @ kd.A, atol=1e-12)
    # a second way: the PBH verdicts per mode give the same counts on this well-conditioned model
    from labsuite.control.design.structure import analyze_structure

    rep = analyze_structure(_lm(A, B, C), state_scale=np.ones(5))
    counts = {p: 0 for p in PARTS}
    for mm in rep.modes:
        counts[{(True, True): "co", (True, False): "c_no", (False, True): "nc_o",
                (False, False): "nc_no"}[(mm.controllable, mm.observable)]] += mm.multiplicity
    assert counts == kd.dims
    # Xc ∩ Xno (unique) is the direction of the mode -3: an eigenvector (round-off size residual)
    v = kd.bases["c_no"][:, 0]
    np.testing.assert_allclose(A @ v, -3.0 * v, atol=1e-12)


def test_controllable_observable_system_is_one_part():
    rng = np.random.default_rng(7)
    A = rng.standard_normal((4, 4)) - 3 * np.eye(4)
    B = rng.standard_normal((4, 1))
    C = rng.standard_normal((1, 4))
    kd = kalman_decomposition(_lm(A, B, C), state_scale=np.ones(4))
    assert kd.dims == {"co": 4, "c_no": 0, "nc_o": 0, "nc_no": 0}
    assert kd.T_condition < 1 + 1e-12  # one orthonormal basis


def test_twin_rotor_hover_tail_chain_is_controllable_but_unobservable():
    model = get_plant("twin-rotor")
    lm = linearize(model, {"phi0_rad": 0.0})
    kd = kalman_decomposition(lm, input_limits=model.input_limits)
    # at hover the tail rotor is at rest: its thrust K w|w| has zero slope, so the tail motor (w_theta,
    # i_theta) is driven by v_theta but reaches neither angle: exactly two controllable, unobservable states
    assert kd.dims == {"co": 6, "c_no": 2, "nc_o": 0, "nc_no": 0}
    assert set(kd.dominant_states["c_no"]) == {"w_theta", "i_theta"}
    # its eigenvalues are those of the tail motor (29)-(32) alone, written here from the parameters
    P = model.parameter_values
    motor = np.array([[-P["B_theta"] / P["J_m_theta"], P["G_theta"] / P["J_m_theta"]],
                      [-P["G_theta"] / P["L_a_theta"], -P["R_a_theta"] / P["L_a_theta"]]])
    expect = np.sort(np.linalg.eigvals(motor).real)
    got = np.sort(kd.eigenvalues["c_no"].real)
    # a stiff 2x2 block (ratio ~1.6e4) recovered through an 8-state similarity: rtol 1e-8
    np.testing.assert_allclose(got, expect, rtol=1e-8)
    assert kd.structure_residual < 1e-12


def test_twin_rotor_design_point_fully_controllable_and_observable():
    model = get_plant("twin-rotor")
    lm = linearize(model, {"phi0_rad": 0.2})
    kd = kalman_decomposition(lm, input_limits=model.input_limits)
    assert kd.dims["co"] == 8 and kd.n_controllable == 8 and kd.n_observable == 8
    d = kd.to_dict()
    assert d["dims"]["co"] == 8 and len(d["T"]) == 8


def test_bad_options_are_listed_together():
    lm = linearize(get_plant("twin-rotor"), {"phi0_rad": 0.2})
    with pytest.raises(InputError) as exc:
        kalman_decomposition(lm, rtol=2.0, state_scale={"nope": 1.0})
    text = str(exc.value)
    assert "rtol" in text and "nope" in text
