"""3-DOF helicopter model: eq. (26), trim, rebuilt matrices (28), and the choice of outputs and signs."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.models import get_plant
from labsuite.models import helicopter as hel


def _augmented(model):
    op = model.default_operating_point()
    lin = model.linearize(op.x0, op.u0)
    A, B, C = lin["A"], lin["B"], lin["C"]
    n, p, m = A.shape[0], C.shape[0], B.shape[1]
    Ah = np.block([[A, np.zeros((n, p))], [C, np.zeros((p, p))]])
    Bh = np.vstack([B, np.zeros((p, m))])
    return Ah, Bh


def test_rebuilt_matrices_from_eq26():
    model = get_plant("helicopter-3dof")
    op = model.default_operating_point()
    P = model.parameter_values
    a = P["K_f"] * P["L_a"] / P["J_eps"]
    c = P["K_f"] * P["L_h"] / P["J_phi"]
    d = -P["K_p"] * P["L_a"] / P["J_psi"]
    A_expected = np.zeros((6, 6))
    A_expected[0:3, 3:6] = np.eye(3)
    A_expected[5, 1] = d
    B_expected = np.zeros((6, 2))
    B_expected[3] = [a, a]
    B_expected[4] = [c, -c]
    lin = model.linearize(op.x0, op.u0)
    # Jacobians of polynomial/trig expressions at the trim point: exact to round-off.
    np.testing.assert_allclose(lin["A"], A_expected, atol=1e-14)
    np.testing.assert_allclose(lin["B"], B_expected, atol=1e-14)
    np.testing.assert_allclose(lin["C"], [[1, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0]], atol=0)
    np.testing.assert_allclose(lin["G"], np.vstack([np.zeros((3, 3)), np.eye(3)]), atol=0)
    # Trim cancels the gravity offset b of (26): V_f = V_t = T_g / (2 K_f L_a) ~ 3.985 V.
    np.testing.assert_allclose(op.u0[:2], P["T_g"] / (2 * P["K_f"] * P["L_a"]), rtol=1e-14)
    assert op.residual < 1e-14


def test_printed_gains_stabilize_only_with_chosen_outputs_and_sign():
    """The decision 'outputs = eps-psi, travel_sign = eq26' is the one for which the paper's printed gains work.

    h = 0.01 s and |K1| ~ 4e-4 make the delay a tiny perturbation, so the spectrum of
    Ahat + Bhat (K0 + K1) decides (the design helper checks the delay spectrum itself).
    """
    K = hel.PAPER_K0 + hel.PAPER_K1
    abscissa = {}
    for outputs in ("eps-psi", "eps-phi"):
        for sign in ("eq26", "eq21"):
            Ah, Bh = _augmented(get_plant("helicopter-3dof", variant={"outputs": outputs, "travel_sign": sign}))
            abscissa[outputs, sign] = float(np.max(np.linalg.eigvals(Ah + Bh @ K).real))
    # Chosen variant: decay faster than the paper's sigma = 0.30 (-0.37 observed; the printed gains are
    # rounded to 2 decimals, so 0.05 of margin on the real part is what we can claim).
    assert abscissa["eps-psi", "eq26"] < -0.30
    assert abscissa["eps-phi", "eq26"] > -1e-6  # marginal: integral of phi is not stabilized
    assert abscissa["eps-psi", "eq21"] > 0.5  # unstable
    assert abscissa["eps-phi", "eq21"] > 0.5


def test_quanser_variant_reduces_to_paper_at_trim():
    paper = get_plant("helicopter-3dof")
    quanser = get_plant("helicopter-3dof", variant="physical")
    op = paper.default_operating_point()
    np.testing.assert_allclose(quanser.linearize(op.x0, op.u0)["A"], paper.linearize(op.x0, op.u0)["A"],
                               atol=1e-14)  # cos terms have zero slope at 0
    x = np.array([0.3, 0.2, 0.0, 0.0, 0.0, 0.0])
    assert not np.allclose(quanser.eval_f(x, op.u0), paper.eval_f(x, op.u0))


@pytest.mark.parametrize("name", ["eps", "phi", "psi"])
def test_encoder_resolutions_from_paper(name):
    deg = np.degrees(hel.ENCODER_RESOLUTION_RAD[name])
    expected = 0.0439 if name == "psi" else 0.0879  # §4.3.2, printed with 3 significant digits
    np.testing.assert_allclose(deg, expected, atol=5e-5)
