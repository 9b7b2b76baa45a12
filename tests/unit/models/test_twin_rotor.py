"""Twin Rotor model: two independent derivations, energy conservation, AD vs finite differences, decisions."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from labsuite.errors import InputError
from labsuite.models import get_plant
from labsuite.models import twin_rotor as tr

STATE_SCALE = np.array([1.0, 2.0, 3.0, 2.0, 150.0, 150.0, 1.0, 1.0])


def _random_points(rng, n=25):
    for _ in range(n):
        yield rng.normal(size=8) * STATE_SCALE, rng.normal(size=4) * np.array([5.0, 5.0, 0.01, 0.01])


@pytest.mark.parametrize("variant", [
    "physical",
    {"local_inertia": "fixed"},
    {"offset_torque_sign": "geometry", "tail_torque_cos": "geometry", "reaction_torque": "on"},
    {"friction_assignment": "labels"},
])
def test_matrix_form_equals_independent_lagrange(variant, rng):
    model = get_plant("twin-rotor", variant=variant)
    lag = tr.lagrange_function(model)
    worst = 0.0
    for x, u in _random_points(rng):
        a = np.asarray(lag(x, u, model.p_nominal)).ravel()
        b = model.eval_f(x, u)[[1, 3]]
        worst = max(worst, float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b))))))
    # Both are exact symbolic derivations evaluated in double precision: agreement to round-off
    # (the issue asks ~1e-12; observed ~1e-15).
    assert worst < 1e-12


def test_guide_literal_and_printed_euler_signs_disagree_with_lagrange(rng):
    """The documents' literal variants are not consistent with the energy derivation (that is the point)."""
    for variant in ({"coriolis_signs": "euler-printed"}, {"offset_torque_sign": "guide"}):
        model = get_plant("twin-rotor", variant=variant)
        ref = get_plant("twin-rotor")
        lag = tr.lagrange_function(ref)
        diffs = [np.max(np.abs(np.asarray(lag(x, u, ref.p_nominal)).ravel() - model.eval_f(x, u)[[1, 3]]))
                 for x, u in _random_points(rng, 10)]
        assert max(diffs) > 1e-3  # a real modelling difference, far above round-off


def _frictionless(model):
    p = model.p_vector({"zeta_phi": 1e-300, "zeta_theta": 1e-300})
    return p


@pytest.mark.parametrize("variant", ["physical", {"local_inertia": "fixed"}])
def test_energy_conserved_without_friction_and_thrust(variant):
    model = get_plant("twin-rotor", variant=variant)
    p = _frictionless(model)
    u = np.zeros(4)
    x0 = np.array([0.6, 1.5, 0.2, 2.0, 0.0, 0.0, 0.0, 0.0])  # rotors at rest: no thrust, no motor torque
    f = ca.Function("f", [model.x], [model.f(model.x, u, p)])
    sol = solve_ivp(lambda t, x: np.asarray(f(x)).ravel(), (0.0, 10.0), x0, method="DOP853",
                    rtol=1e-11, atol=1e-12, dense_output=False, t_eval=np.linspace(0, 10, 201))
    assert sol.success
    E = np.array([float(model.energy(x, p)) for x in sol.y.T])
    # DOP853 at rtol 1e-11 over 10 s: energy drift ~1e-10 J relative to ~0.3 J swings; 1e-8 leaves margin.
    assert np.max(np.abs(E - E[0])) < 1e-8
    assert np.ptp(sol.y[0]) > 0.5  # the pendulum really moved


def test_printed_euler_signs_violate_energy_conservation():
    model = get_plant("twin-rotor", variant={"coriolis_signs": "euler-printed"})
    p = _frictionless(model)
    u = np.zeros(4)
    x0 = np.array([0.6, 1.5, 0.2, 2.0, 0.0, 0.0, 0.0, 0.0])
    f = ca.Function("f", [model.x], [model.f(model.x, u, p)])
    sol = solve_ivp(lambda t, x: np.asarray(f(x)).ravel(), (0.0, 10.0), x0, method="DOP853", rtol=1e-11,
                    atol=1e-12)
    E = np.array([float(model.energy(x, p)) for x in sol.y.T])
    assert np.max(np.abs(E - E[0])) > 1e-4  # orders of magnitude above the integration error


def test_jacobians_match_finite_differences(rng):
    model = get_plant("twin-rotor")
    for x, u in _random_points(rng, 5):
        x[4:6] += np.sign(x[4:6]) * 20.0  # keep away from the w|w| kink at w = 0
        lin = model.linearize(x, u)
        h = 1e-6 * np.maximum(1.0, np.abs(x))
        A_fd = np.column_stack([(model.eval_f(x + h[j] * e, u) - model.eval_f(x - h[j] * e, u)) / (2 * h[j])
                                for j, e in enumerate(np.eye(8))])
        # Central differences: truncation O(h^2 f''') and round-off O(eps |f| / h); relative 1e-6 of the
        # largest entry (~1e4 from the electrical dynamics) is well above both.
        np.testing.assert_allclose(lin["A"], A_fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(A_fd)))
        hu = 1e-6
        B_fd = np.column_stack([(model.eval_f(x, u + hu * e) - model.eval_f(x, u - hu * e)) / (2 * hu)
                                for e in np.eye(4)])
        np.testing.assert_allclose(np.hstack([lin["B"], lin["G"]]), B_fd, rtol=1e-6, atol=1e-6)


def test_hover_operating_point_and_its_physics():
    model = get_plant("twin-rotor")
    op = model.default_operating_point()
    assert op.residual < 1e-9  # closed form: residual is round-off of ~1e4-sized terms
    x0 = dict(zip(model.state_names, op.x0, strict=True))
    u0 = dict(zip(model.input_names, op.u0, strict=True))
    P = model.parameter_values
    # Hand check of (44) at phi = 0: thrust torque balances the unbalanced weight of the arms.
    tail = (P["m_t"] / 2 + P["m_tr"] + P["m_ts"]) * P["L_t"]
    main = (P["m_e"] / 2 + P["m_er"] + P["m_es"]) * P["L_e"]
    tg0 = P["g"] * (tail - main)
    w = np.sqrt(-tg0 / (P["L_e"] * P["K_phi"]))
    np.testing.assert_allclose(x0["w_phi"], w, rtol=1e-12)  # same formula, exact up to round-off
    np.testing.assert_allclose(x0["i_phi"], P["B_phi"] * w / P["G_phi"], rtol=1e-12)
    np.testing.assert_allclose(u0["v_phi"], P["R_a_phi"] * x0["i_phi"] + P["G_phi"] * w, rtol=1e-12)
    assert x0["w_theta"] == 0.0 and u0["v_theta"] == 0.0
    # Electrical poles R/L ~ 9302 rad/s as the issue states.
    ev = np.linalg.eigvals(model.linearize(op.x0, op.u0)["A"])
    np.testing.assert_allclose(np.min(ev.real), -9302.0, rtol=1e-3)


@pytest.mark.parametrize("phi0", [-0.4, 0.3])
def test_tilted_and_spinning_operating_points_are_equilibria(phi0):
    model = get_plant("twin-rotor", variant={"reaction_torque": "on"})
    op = model.operating_point(phi0_rad=phi0, dtheta0_rad_s=0.5)
    assert op.residual < 1e-9
    assert op.x0[5] != 0.0  # the tail rotor must spin to hold the yaw rate against friction


def test_variants_presets_and_errors():
    guide = get_plant("twin-rotor", variant="guide")
    assert guide.variant["offset_torque_sign"] == "guide"
    assert guide.variant["local_inertia"] == "fixed"
    with pytest.raises(InputError) as err:
        get_plant("twin-rotor", variant={"ofset_torque_sign": "guide", "local_inertia": "wobbly"})
    assert len(err.value.problems) == 2
    assert "offset_torque_sign" in str(err.value)  # nearest name suggested
    with pytest.raises(InputError, match="unknown variant preset"):
        get_plant("twin-rotor", variant="guid")


def test_every_decision_has_default_first_and_documented_fields():
    for d in tr.DECISIONS:
        assert d.choices[0] == d.default
        assert d.equations and d.document_says and d.physics_says and d.justification
        assert tr.PRESETS["physical"][d.key] == d.default

