"""Linearization and symbolic Jacobians."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.control.design import linearize, symbolic_linearization
from labsuite.errors import InputError
from labsuite.models import get_plant


def test_linearize_named_entries_helicopter_closed_form():
    model = get_plant("helicopter-3dof")
    lm = linearize(model)
    P = model.parameter_values
    # Closed form of (26): a = K_f L_a / J_eps, c = K_f L_h / J_phi, d = -K_p L_a / J_psi.
    # rtol 1e-12: exact AD Jacobian of the same expression.
    np.testing.assert_allclose(lm.entry("B", "deps", "V_t"), P["K_f"] * P["L_a"] / P["J_eps"], rtol=1e-12)
    np.testing.assert_allclose(lm.entry("B", "dphi", "V_t"), -P["K_f"] * P["L_h"] / P["J_phi"], rtol=1e-12)
    np.testing.assert_allclose(lm.entry("A", "dpsi", "phi"), -P["K_p"] * P["L_a"] / P["J_psi"], rtol=1e-12)
    assert lm.output_names == ("eps", "psi")
    with pytest.raises(InputError, match="did you mean 'dpsi'"):
        lm.entry("A", "dpsii", "phi")


def test_linearize_matches_finite_differences_twin_rotor():
    model = get_plant("twin-rotor")
    lm = linearize(model, {"phi0_rad": 0.2, "dtheta0_rad_s": 0.4})
    assert lm.residual < 1e-9
    x0, u0 = lm.x0, lm.u0
    A_fd = np.zeros_like(lm.A)
    for j in range(len(x0)):
        hstep = 1e-6 * max(1.0, abs(x0[j]))
        e = np.zeros_like(x0)
        e[j] = hstep
        A_fd[:, j] = (model.eval_f(x0 + e, u0) - model.eval_f(x0 - e, u0)) / (2 * hstep)
    # Central differences: truncation O(h^2) ~ 1e-12 relative, round-off ~ eps/h ~ 1e-10 times the
    # largest entry (9300); atol 1e-5 covers it.
    np.testing.assert_allclose(lm.A, A_fd, rtol=1e-6, atol=1e-5)


@pytest.mark.parametrize("plant", ["twin-rotor", "helicopter-3dof"])
def test_symbolic_linearization_evaluates_to_numeric(plant):
    model = get_plant(plant)
    lm = linearize(model)
    sym = symbolic_linearization(model)
    sym_op = symbolic_linearization(model, model.default_operating_point())
    for k in ("A", "B", "G", "C"):
        # rtol 1e-12: the same CasADi expression graph, evaluated in two ways.
        np.testing.assert_allclose(sym.evaluate(k, lm.x0, lm.u0, model.p_nominal), getattr(lm, k),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(sym_op.evaluate(k, lm.x0, lm.u0, model.p_nominal), getattr(lm, k),
                                   rtol=1e-12, atol=1e-12)
    assert all(sym.latex[k].keys() == sym.entries[k].keys() for k in sym.entries)


def test_symbolic_linearization_helicopter_text():
    sym = symbolic_linearization(get_plant("helicopter-3dof"))
    assert sym.entries["B"][("deps", "V_f")] == "((K_f*L_a)/J_eps)"
    assert sym.latex["A"][("dpsi", "phi")] == r"-\frac{K_p \, L_a}{J_\psi} \, \cos\left(\phi\right)"
