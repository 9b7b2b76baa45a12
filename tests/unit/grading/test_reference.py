"""Reference answers, checked two ways."""

from __future__ import annotations

import copy

import numpy as np
import scipy.linalg as sla

from labsuite.control.design import analyze_structure
from labsuite.grading.reference import compute_reference, lyap_cost
from labsuite.grading.spec import load_assignment, parse_assignment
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


def test_ranks_full_off_hover(twin_raw, secret):
    raw = copy.deepcopy(twin_raw)
    raw["tasks"] = [t for t in raw["tasks"] if t["kind"] == "ranks"]
    raw["operating_point"] = {"phi0_rad": 0.3}
    spec = parse_assignment(raw, source="off-hover.toml")
    ref = compute_reference(spec, student_parameters(spec, "s001", secret))
    # off hover the tail modes are seen through the pitch coupling: nothing is lost (staircase ranks)
    assert (ref["ctrb_rank"], ref["obsv_rank"]) == (8, 8) and ref["unobservable_modes"].size == 0
    # (the PBH test of analyze_structure calls the nearly repeated current pair -9301.92457/-9301.92456
    # unobservable here, index ~1e-15: the case the ambiguity band and the staircase are for)


def test_ranks_agree_with_pbh_on_the_helicopter(secret):
    """Staircase ranks (kalman_decomposition) against the PBH verdicts per eigenvalue (analyze_structure)."""

    heli = load_assignment("helicopter-delay")
    ref = compute_reference(heli, student_parameters(heli, "s004", secret))
    sr = analyze_structure(ref.linear, input_limits=ref.model.input_limits)
    n = ref["A"].shape[0]
    assert ref["ctrb_rank"] == n - sum(mm.multiplicity for mm in sr.uncontrollable_modes)
    assert ref["obsv_rank"] == n - sum(mm.multiplicity for mm in sr.unobservable_modes)
    assert ref["unobservable_modes"].size == 0 and ref["uncontrollable_modes"].size == 0


def test_twin_rotor_ranks_agree_with_pbh_at_hover(twin_numeric, secret):
    ref = compute_reference(twin_numeric, student_parameters(twin_numeric, "s005", secret))
    sr = analyze_structure(ref.linear, input_limits=ref.model.input_limits)
    pbh = np.sort_complex(np.array([mm.eigenvalue for mm in sr.unobservable_modes for _ in range(mm.multiplicity)]))
    # the PBH test (rtol 1e-9) also calls the stiff, weakly visible main-motor current mode unobservable; the
    # staircase does not: exactly that mode is the ambiguous one (modal index ~1e-11) the grader accepts both ways
    amb = ref["ambiguous_unobservable_modes"]
    assert amb.size == 1
    assert np.min(np.abs(ref["unobservable_modes"] - amb[0])) > 1.0
    both = np.sort(np.concatenate([ref["unobservable_modes"], amb]).real)
    # rtol 1e-6: the same eigenvalues from two computations (staircase compression vs full eig + PBH)
    np.testing.assert_allclose(both, np.sort(pbh.real), rtol=1e-6)


def test_lqr_cost_matrix_equals_riccati_solution(twin_numeric, secret):
    ref = compute_reference(twin_numeric, student_parameters(twin_numeric, "s002", secret))
    Q, R = twin_numeric.design["Q"], twin_numeric.design["R"]
    X = lyap_cost(ref["A"], ref["B"], ref["K"], Q, R)
    # rtol 1e-6: Lyapunov solve of the optimal gain reproduces the Riccati solution P (two routes)
    np.testing.assert_allclose(X, ref["P"], rtol=1e-6, atol=1e-9 * np.max(np.abs(ref["P"])))
    assert lyap_cost(ref["A"], ref["B"], -ref["K"], Q, R) is None
