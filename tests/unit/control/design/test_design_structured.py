"""Structured symbolic linearization of the Twin Rotor: the entries through named intermediates equal the
numeric Jacobian (CasADi) and finite differences of f, every entry is printable, and the intermediates are
what their names say."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.control.design import linearize, symbolic_linearization
from labsuite.control.design.structured import STRUCTURED_RTOL, structured_linearization
from labsuite.errors import InputError
from labsuite.models import get_plant

POINTS = ({"phi0_rad": 0.2}, {"phi0_rad": 0.0}, {"phi0_rad": -0.3, "dtheta0_rad_s": 0.7})


@pytest.mark.parametrize("variant", ["physical", "guide", {"reaction_torque": "on"}])
@pytest.mark.parametrize("op", POINTS)
def test_structured_equals_numeric_jacobian(variant, op):
    model = get_plant("twin-rotor", variant=variant)
    sl = structured_linearization(model, op)
    # the chain rule through the intermediates is exact: agreement to round-off, required 1e-12 per row scale
    assert sl.max_rel_error < STRUCTURED_RTOL
    lm = linearize(model, op)
    np.testing.assert_allclose(sl.values["A"], lm.A, rtol=1e-12, atol=1e-12 * np.max(np.abs(lm.A)))
    np.testing.assert_allclose(sl.values["B"], lm.B, rtol=1e-12, atol=0)


def test_structured_equals_finite_differences_of_f():
    """A second way, independent of CasADi's Jacobian: central differences of eval_f."""
    model = get_plant("twin-rotor")
    op = {"phi0_rad": -0.3, "dtheta0_rad_s": 0.7}
    sl = structured_linearization(model, op)
    lm = linearize(model, op)
    x0, u0 = lm.x0, lm.u0
    scale = np.array([0.1, 0.1, 0.1, 0.1, 10.0, 10.0, 0.1, 0.1])
    for j, name in enumerate(model.state_names):
        h = 1e-6 * scale[j]
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        col = (model.eval_f(xp, u0) - model.eval_f(xm, u0)) / (2 * h)
        # central differences: truncation O(h^2) + round-off O(eps/h) -> rtol 1e-5 of the column scale
        np.testing.assert_allclose(sl.values["A"][:, j], col, atol=1e-5 * max(1.0, np.max(np.abs(col))),
                                   err_msg=name)


def test_every_entry_is_printable_and_shorter_than_the_plain_form():
    model = get_plant("twin-rotor")
    sl = structured_linearization(model, {"phi0_rad": 0.2})
    plain = symbolic_linearization(model, None, matrices=("A",))
    # the plain symbolic entry d(phi_dd)/d(phi) expands J(phi), T_g and their derivatives
    assert len(plain.entries["A"][("dphi", "phi")]) > 3 * sl.max_entry_chars
    assert sl.max_entry_chars < 600
    assert set(sl.entries["A"]) == set(plain.entries["A"])  # the same non-zero pattern
    for d in (sl.entries, sl.latex):
        assert all(isinstance(t, str) and t for m in d.values() for t in m.values())
    # every intermediate the entries use is defined
    names = {q.name for q in sl.intermediates}
    for q in ("I_yy", "I_yz", "I_zz", "I_xy", "I_zx", "T_g", "det_J", "kF_phi", "kF_theta", "dI_zz_dphi",
              "dT_g_dphi", "ddet_J_dphi"):
        assert q in names
    assert "det_J" in sl.entries["A"][("dphi", "dphi")] and "kF_phi" in sl.entries["A"][("dphi", "w_phi")]
    d = sl.to_dict()
    assert len(d["intermediates"]) == len(sl.intermediates) and d["entries"]["B"]


def test_intermediates_are_what_their_names_say():
    from labsuite.models.twin_rotor import inertia_terms

    model = get_plant("twin-rotor")
    phi0 = 0.2
    sl = structured_linearization(model, {"phi0_rad": phi0})
    q = {i.name: i.value for i in sl.intermediates}
    P = model.parameter_values
    inert = inertia_terms(phi0, P, model.variant)
    h = 1e-6
    up, dn = inertia_terms(phi0 + h, P, model.variant), inertia_terms(phi0 - h, P, model.variant)
    for k in ("I_yy", "I_yz", "I_zz", "I_xy", "I_zx"):
        np.testing.assert_allclose(q[k], float(inert[k]), rtol=1e-14)  # same function, same point
        fd = (float(up[k]) - float(dn[k])) / (2 * h)
        if f"d{k}_dphi" in q:
            # derivative by central differences: O(h^2) truncation, rtol 1e-7 (atol for a tiny derivative)
            np.testing.assert_allclose(q[f"d{k}_dphi"], fd, rtol=1e-7, atol=1e-10)
        else:  # reported as independent of phi: the quotient is round-off, eps * 0.06 / 2e-6 ~ 7e-12
            assert abs(fd) < 1e-9
    # I_yy (elevation inertia) does not depend on the elevation angle: same value at another angle, rtol 1e-13
    desc = {i.name: i.description for i in sl.intermediates}
    assert "independent of phi" in desc["I_yy"] and "dI_yy_dphi" not in q
    np.testing.assert_allclose(q["I_yy"], float(inertia_terms(1.1, P, model.variant)["I_yy"]), rtol=1e-13)
    np.testing.assert_allclose(q["det_J"], q["I_yy"] * q["I_zz"] - q["I_yz"] ** 2, rtol=1e-14)
    lm = linearize(model, {"phi0_rad": phi0})
    w = lm.x0[lm.state_index("w_phi")]
    np.testing.assert_allclose(q["kF_phi"], 2 * P["K_phi"] * abs(w), rtol=1e-14)
    # at the equilibrium the elevation torques balance: T_g + L_e F_phi = 0 (closed-form trim, rtol 1e-12)
    np.testing.assert_allclose(q["T_g"], -P["L_e"] * q["F_phi"], rtol=1e-12)


def test_other_plants_are_refused():
    with pytest.raises(InputError, match="twin-rotor"):
        structured_linearization(get_plant("helicopter-3dof"))


def test_the_phi_column_goes_through_named_r1_r2():
    """r_1, r_2 and their phi-derivatives are intermediates; the derivatives equal central differences in phi
    of r_1, r_2 computed from f and J(phi) (an independent way); the phi entries stay short."""
    import casadi as ca

    from labsuite.models import twin_rotor as tr

    model = get_plant("twin-rotor")
    op = {"phi0_rad": -0.3, "dtheta0_rad_s": 0.7}
    sl = structured_linearization(model, op)
    by = {q.name: q for q in sl.intermediates}
    assert {"r1", "r2", "dr1_dphi", "dr2_dphi"} <= set(by)
    lm = linearize(model, op)
    x0, u0 = np.asarray(lm.x0, float), np.asarray(lm.u0, float)
    ps = {q.name: ca.DM(float(v)) for q, v in zip(model.parameters, model.p_nominal, strict=True)}

    def r_of(phi: float) -> np.ndarray:
        # r_1, r_2 are the generalized torques: J(phi) [phi_dd, theta_dd] = [r_1, r_2] (45)
        x = x0.copy()
        x[0] = phi
        acc = np.asarray(model.eval_f(x, u0), float)[[1, 3]]
        inert = {k: float(v) for k, v in tr.inertia_terms(ca.DM(phi), ps, model.variant).items()}
        J = np.array([[inert["I_yy"], -inert["I_yz"]], [-inert["I_yz"], inert["I_zz"]]])
        return J @ acc

    # at the point: round-off of the accelerations times the inertias (~1e-15 of ~1e-1)
    np.testing.assert_allclose([by["r1"].value, by["r2"].value], r_of(x0[0]), rtol=1e-9, atol=1e-12)
    h = 1e-6
    dr = (r_of(x0[0] + h) - r_of(x0[0] - h)) / (2 * h)
    # central differences: truncation ~h^2 ~ 1e-12, round-off ~1e-16 / h ~ 1e-10
    np.testing.assert_allclose([by["dr1_dphi"].value, by["dr2_dphi"].value], dr, rtol=1e-6, atol=1e-8)
    for row in ("dphi", "dtheta"):
        text = sl.latex["A"][(row, "phi")]
        assert "r_1" in text and "r_2" in text and len(text) < 400  # was ~1100 characters, r_1, r_2 expanded
