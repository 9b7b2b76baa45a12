"""Trim (two ways: numerical vs closed form) and the controllability/observability report."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.control.design import linearize
from labsuite.control.design.structure import analyze_structure, sweep_structure
from labsuite.control.design.trim import trim, trim_point
from labsuite.errors import DesignError, InputError
from labsuite.models import get_plant


@pytest.mark.parametrize("kw", [{}, {"phi0_rad": 0.3}, {"phi0_rad": -0.2, "dtheta0_rad_s": 0.5},
                                {"phi0_rad": 0.1, "theta0_rad": 1.0, "dtheta0_rad_s": -1.0}])
def test_twin_rotor_numerical_trim_matches_closed_form(kw):
    model = get_plant("twin-rotor")
    tr = trim_point(model, **kw)
    op = model.operating_point(**kw)
    # Newton on the exact Jacobian: converged to ~1e-13; rtol/atol 1e-8 is far above that and far below any
    # physically different point (w_phi ~ 124 rad/s).
    np.testing.assert_allclose(tr.op.x0, op.x0, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(tr.op.u0, op.u0, rtol=1e-8, atol=1e-10)
    assert tr.residual < 1e-9
    assert tr.excluded_rows == (("theta",) if kw.get("dtheta0_rad_s") else ())


def test_twin_rotor_hover_trim_is_singular_in_the_tail():
    # At hover w_theta = 0, where d(K w|w|)/dw = 0: the yaw balance has a zero derivative w.r.t. w_theta.
    tr = trim_point(get_plant("twin-rotor"))
    assert tr.jacobian_rank == len(tr.free_names) - 1
    tr = trim_point(get_plant("twin-rotor"), dtheta0_rad_s=0.5)
    assert tr.jacobian_rank == len(tr.free_names)


def test_trim_reports_why_no_equilibrium():
    with pytest.raises(DesignError, match="no (physical )?equilibrium"):  # which one depends on the BLAS kernel
        trim(get_plant("twin-rotor"), fixed={"phi": np.pi / 2, "dphi": 0.0, "theta": 0.0, "dtheta": 1.0},
             excluded_rows=("theta",))
    with pytest.raises(InputError, match=r"phi0_rad = 1.5708: outside the rig's range \[-1, 1\] rad"):
        trim_point(get_plant("twin-rotor"), phi0_rad=np.pi / 2, dtheta0_rad_s=1.0)
    with pytest.raises(DesignError, match="dpsi' do not depend on the free variables"):
        trim_point(get_plant("helicopter-3dof"), phi0_rad=0.1)
    with pytest.raises(InputError, match="did you mean 'phi0_rad'"):
        trim_point(get_plant("twin-rotor"), phi_0rad=0.1)
    with pytest.raises(InputError, match="unknown state"):
        trim(get_plant("twin-rotor"), fixed={"psi": 0.0})


def test_helicopter_trim_matches_closed_form_and_relative_equilibrium():
    model = get_plant("helicopter-3dof", variant="physical")
    tr = trim_point(model, eps0_rad=0.3, dpsi0_rad_s=0.2)
    op = model.operating_point(eps0_rad=0.3)
    # rtol 1e-9: Newton converged; closed form V = -b cos(eps0) / (2a).
    np.testing.assert_allclose(tr.op.u0[:2], op.u0[:2], rtol=1e-9)
    assert tr.op.x0[model.index("states", "dpsi")] == 0.2


def test_structure_twin_rotor_hover_findings():
    model = get_plant("twin-rotor")
    rep = analyze_structure(linearize(model), input_limits=model.input_limits)
    assert rep.stabilizable and rep.detectable
    assert rep.controllable and not rep.observable
    # The raw Kalman controllability matrix is numerically rank deficient though PBH says controllable.
    # Its singular values span 1e30 .. 1e-2; the small ones are below the rounding noise (~eps * s_max),
    # so their computed values (and the condition number) depend on the BLAS kernel. Invariant: the rank
    # is < 8 and the condition exceeds 1e12 (a backward-stable SVD gives s_min <= ~1e3 * eps * s_max).
    assert rep.kalman_ctrb.rank < 8 and rep.kalman_ctrb.condition > 1e12
    assert any(n.key == "structure.ctrb_disagree" for n in rep.notes)
    # The tail motor (w_theta, i_theta) is exactly unobservable at hover and v_theta has no linear effect.
    exact = {m.states[0] for m in rep.unobservable_modes if not m.structural_obsv}
    assert exact == {"w_theta", "i_theta"}
    assert rep.input_effect["v_theta"] < 1e-10 and rep.input_effect["v_phi"] == 1.0
    # Yaw is reached through the main rotor only (offset torque d F_phi phi).
    yaw = [m for m in rep.modes if m.states == ("theta",)][0]
    assert yaw.ctrb_by_input["v_theta"] == 0.0 and yaw.ctrb_by_input["v_phi"] > 1e-4


def test_structure_relative_equilibrium_makes_the_tail_effective():
    model = get_plant("twin-rotor")
    rep = analyze_structure(linearize(model, {"dtheta0_rad_s": 0.5}), input_limits=model.input_limits)
    assert rep.input_effect["v_theta"] > 1e-2
    assert all(m.structural_obsv for m in rep.modes)
    tail = [m for m in rep.modes if m.states == ("w_theta",)][0]
    assert tail.observable


def test_structure_known_uncontrollable_system():
    # Two decoupled integrators-with-damping, input only on the first, output only on the second.
    from labsuite.control.design.linear import LinearModel

    A = np.array([[-1.0, 0.0], [0.0, 2.0]])
    lm = LinearModel(A=A, B=np.array([[1.0], [0.0]]), G=np.zeros((2, 0)), C=np.array([[0.0, 1.0]]),
                     D=np.zeros((1, 1)), H=np.zeros((1, 0)), state_names=("a", "b"), control_names=("u",),
                     disturbance_names=(), output_names=("b",), state_units=("1", "1"), control_units=("1",),
                     disturbance_units=(), output_units=("1",), x0=np.zeros(2), u0=np.zeros(1),
                     input_names=("u",))
    rep = analyze_structure(lm)
    # b (lambda = 2) is unstable and unreachable; a (lambda = -1) is stable and unseen.
    assert not rep.stabilizable and rep.detectable
    assert [m.states for m in rep.uncontrollable_modes] == [("b",)]
    assert [m.states for m in rep.unobservable_modes] == [("a",)]


def test_sweep_ranks_relative_equilibria_above_hover():
    model = get_plant("twin-rotor")
    sw = sweep_structure(model, positions=[0.0, 0.3], rates=[0.0, 0.5, 1.0])
    assert sw.indicators["effect_v_theta"].shape == (2, 3)
    # With a yaw rate the tail becomes effective: its effect grows from 0 with |dtheta0|. At phi0 = 0.3
    # the tail must already balance the offset torque d F_phi sin(phi0), so it is effective at rest too.
    eff = sw.indicators["effect_v_theta"]
    assert eff[0, 0] < 1e-10 and eff[1, 0] > 1e-3
    assert eff[0, 2] > eff[0, 1] > 1e-3
    # Hover (phi0 = 0, no yaw rate) ranks last: its tail-motor modes are exactly unobservable (score 0).
    last = sw.ranking[-1]
    assert (last["phi0_rad"], last["dtheta0_rad_s"]) == (0.0, 0.0) and last["score"] == 0.0
    assert sw.ranking[0]["score"] > 1e-4
    assert len(sw.ranking) == 6 and not sw.failures
