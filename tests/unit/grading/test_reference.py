"""Reference answers, checked two ways."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from labsuite.grading.reference import compute_reference, lyap_cost, subspace_dimension
from labsuite.grading.variants import student_parameters


def _pbh_eigvec_unobservable(A, C, rtol):
    """Independent check: modes whose right eigenvector is (relatively) invisible in C v (diagonalizable A)."""
    lam, V = np.linalg.eig(A)
    d = sla.matrix_balance(A, permute=False, separate=True)[1][0]
    out = []
    for k in range(len(lam)):
        v = V[:, k] / d  # balanced coordinates
        v = v / np.linalg.norm(v)
        if np.linalg.norm((C * d[None, :]) @ v) <= rtol * np.linalg.norm(C * d[None, :], 2):
            out.append(lam[k])
    return np.sort_complex(np.array(out))


def test_twin_rotor_hover_tail_unobservable(twin_numeric, secret):
    ref = compute_reference(twin_numeric, student_parameters(twin_numeric, "s001", secret))
    assert ref["ctrb_rank"] == 8 and ref["obsv_rank"] == 6
    # threshold 1e-13: the tail modes are invisible exactly (|C v| = 0, the thrust slope vanishes at
    # w_theta = 0), the stiff main-motor current mode is weakly but really visible (~1e-11)
    other = _pbh_eigvec_unobservable(ref["A"], ref["C"], 1e-13)
    # rtol 1e-6: two computations of the same eigenvalues (compression vs full eig), well separated modes
    np.testing.assert_allclose(np.sort(ref["unobservable_modes"].real), np.sort(other.real), rtol=1e-6)


def test_subspace_dimension_full_rank_off_hover(twin_numeric):
    m = twin_numeric.plant_model()
    op = m.operating_point(phi0_rad=0.3)
    lin = m.linearize(op.x0, op.u0)
    assert subspace_dimension(lin["A"].T, lin["C"].T)[0] == 8
    # a structurally deficient pair: the second input column is zero and the state 2 is decoupled
    A = np.diag([-1.0, -2.0, -3.0])
    B = np.array([[1.0], [1.0], [0.0]])
    r, modes = subspace_dimension(A, B)
    assert r == 2
    np.testing.assert_allclose(modes.real, [-3.0], rtol=1e-12)  # exact decoupled mode


def test_lqr_cost_matrix_equals_riccati_solution(twin_numeric, secret):
    ref = compute_reference(twin_numeric, student_parameters(twin_numeric, "s002", secret))
    Q, R = twin_numeric.design["Q"], twin_numeric.design["R"]
    X = lyap_cost(ref["A"], ref["B"], ref["K"], Q, R)
    # rtol 1e-6: Lyapunov solve of the optimal gain reproduces the Riccati solution P (two routes)
    np.testing.assert_allclose(X, ref["P"], rtol=1e-6, atol=1e-9 * np.max(np.abs(ref["P"])))
    assert lyap_cost(ref["A"], ref["B"], -ref["K"], Q, R) is None
