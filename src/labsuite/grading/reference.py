"""Reference answers for one student's parameters (computed in the grader's process only, never written).

The numbers come from the plant model (CasADi Jacobians via ``PlantModel.linearize``) and the design layer
(``labsuite.control.design.lqr`` / ``kalman``, imported lazily; a scipy fallback with the same equations and
the same residual checks is used while that layer is not installed).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla

from labsuite.errors import GradingError

__all__ = ["Reference", "compute_reference", "subspace_dimension", "ambiguous_modes", "care_gain", "lyap_cost"]

#: Relative tolerance of the balanced Krylov rank decision (structural zeros are ~1e-16, real couplings
#: of the stiff twin-rotor model after balancing are >= 1e-6).
RANK_RTOL = 1e-8


@dataclass(frozen=True)
class Reference:
    """Reference quantities for one student's parameter set.

    Parameters
    ----------
    parameters : mapping
        The student's parameter values (SI).
    values : mapping
        Named results: ``x0``, ``u0`` (controls), ``A``, ``B``, ``C``, ``G``, ``ctrb_rank``, ``obsv_rank``,
        ``uncontrollable_modes``, ``unobservable_modes``, and when the design data are given ``K``, ``P``,
        ``cl_poles``, ``J``, ``L``, ``S`` (error covariance), ``est_poles``, ``A_hat``, ``B_hat``.
    model : PlantModel
        The plant with the student's parameters.
    """

    parameters: Mapping[str, float]
    values: Mapping[str, Any]
    model: Any = field(repr=False)

    def __getitem__(self, key: str):
        return self.values[key]


def subspace_dimension(A: np.ndarray, B: np.ndarray, *, rtol: float = RANK_RTOL) -> tuple[int, np.ndarray]:
    """Dimension of the controllable subspace of ``(A, B)`` and the eigenvalues of the uncontrollable part.

    The pair is first balanced (``scipy.linalg.matrix_balance`` of ``A``, the same diagonal similarity on
    ``B``, columns of ``B`` normalized), then an orthonormal Krylov basis is grown by Gram-Schmidt (twice)
    with new directions kept when their norm exceeds ``rtol``; each block is multiplied by ``A / ||A||``.
    The uncontrollable modes are the eigenvalues of the compression of ``A`` onto the orthogonal complement.

    Returns
    -------
    rank : int
    modes : ndarray of complex
    """
    n = A.shape[0]
    Ab, (d, _) = sla.matrix_balance(A, permute=False, separate=True)
    Bb = B / d[:, None]
    scale = np.linalg.norm(Ab, 2) or 1.0
    basis = np.zeros((n, 0))
    W = Bb / np.maximum(np.linalg.norm(Bb, axis=0), 1e-300)
    for _ in range(n):
        new = []
        for w in W.T:
            for _ in range(2):
                w = w - basis @ (basis.T @ w)
            nw = np.linalg.norm(w)
            if nw > rtol:
                basis = np.hstack([basis, (w / nw)[:, None]])
                new.append(w / nw)
        if not new:
            break
        W = Ab @ np.array(new).T / scale
    rank = basis.shape[1]
    if rank == n:
        return n, np.zeros(0, dtype=complex)
    perp = sla.null_space(basis.T) if rank else np.eye(n)
    return rank, np.sort_complex(np.linalg.eigvals(perp.T @ Ab @ perp))


#: Modal visibility band in which a mode's observability (controllability) is numerically ambiguous: below
#: the lower bound it is invisible up to roundoff, above the upper bound clearly visible.
AMBIGUOUS_BAND = (1e-13, 1e-6)


def ambiguous_modes(A: np.ndarray, C: np.ndarray, *, band: tuple[float, float] = AMBIGUOUS_BAND) -> np.ndarray:
    """Eigenvalues whose visibility ``||C v|| / (||C|| ||v||)`` (balanced coordinates) lies inside ``band``.

    Such a mode is observable in exact arithmetic but so weakly (e.g. the twin rotor's stiff main-motor
    current mode at hover, ~1e-11) that a rank test with a common tolerance, or a PBH test confused by a
    nearly repeated eigenvalue, calls it unobservable; the grader accepts both answers for it. Empty when
    the eigenvector matrix is too ill-conditioned for the modal test (defective ``A``).
    """
    n = A.shape[0]
    _, (d, _) = sla.matrix_balance(A, permute=False, separate=True)
    Ab = A * d[None, :] / d[:, None]
    Cb = C * d[None, :]
    lam, V = np.linalg.eig(Ab)
    if np.linalg.cond(V) > 1e8:
        return np.zeros(0, dtype=complex)
    norm_c = np.linalg.norm(Cb, 2) or 1.0
    vis = np.array([np.linalg.norm(Cb @ V[:, k]) / (norm_c * np.linalg.norm(V[:, k])) for k in range(n)])
    return np.sort_complex(lam[(vis > band[0]) & (vis < band[1])])


def care_gain(A, B, Q, R):
    """LQR ``(K, P, poles)``: design layer's ``lqr`` when available, else scipy with the same checks."""
    try:
        from labsuite.control.design import lqr
    except ImportError:  # pragma: no cover - design layer not installed
        lqr = None
    if lqr is not None:
        d = lqr(A, B, Q, R)
        return d.K, d.P, np.asarray(d.poles)
    P = sla.solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    res = A.T @ P + P @ A - P @ B @ K + Q
    if np.linalg.norm(res) > 1e-6 * max(1.0, np.linalg.norm(Q), np.linalg.norm(A.T @ P)):
        raise GradingError(f"reference LQR: Riccati residual {np.linalg.norm(res):.3g} too large")
    return K, P, np.linalg.eigvals(A - B @ K)


def kalman_gain(A, C, G, W, V):
    """Kalman ``(L, S, poles)``: design layer's ``kalman`` when available, else scipy (dual Riccati)."""
    try:
        from labsuite.control.design import kalman
    except ImportError:  # pragma: no cover
        kalman = None
    if kalman is not None:
        d = kalman(A, C, G, W, V)
        return d.L, d.P, np.asarray(d.poles)
    S = sla.solve_continuous_are(A.T, C.T, G @ W @ G.T, V)
    L = S @ C.T @ np.linalg.inv(V)
    return L, S, np.linalg.eigvals(A - L @ C)


def lyap_cost(A: np.ndarray, B: np.ndarray, K: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray | None:
    """Cost matrix ``X`` of the law ``u = -K x``: ``(A-BK)'X + X(A-BK) + Q + K'RK = 0``; None if unstable.

    ``J(K) = x0' X x0``; ``X = P`` (the Riccati solution) exactly when ``K`` is the LQR gain.
    """
    Acl = A - B @ K
    if np.max(np.linalg.eigvals(Acl).real) >= 0:
        return None
    X = sla.solve_continuous_lyapunov(Acl.T, -(Q + K.T @ R @ K))
    return 0.5 * (X + X.T)


def compute_reference(spec, parameters: Mapping[str, float]) -> Reference:
    """Compute every reference quantity of ``spec`` for one student's ``parameters``.

    Raises
    ------
    GradingError
        If a design fails for the nominal data (an assignment bug, not a student mistake).
    """
    model = spec.plant_model(parameters)
    op = model.operating_point(**spec.operating_point)
    lin = model.linearize(op.x0, op.u0)
    A, B, C, G = lin["A"], lin["B"], lin["C"], lin["G"]
    rc, unc = subspace_dimension(A, B)
    ro, uno = subspace_dimension(A.T, C.T)
    ci = list(model.control_indices)
    v: dict[str, Any] = {"x0": op.x0, "u0": op.u0[ci], "u0_all": op.u0, "A": A, "B": B, "C": C, "G": G,
                         "ctrb_rank": rc, "obsv_rank": ro, "uncontrollable_modes": unc, "unobservable_modes": uno,
                         "ambiguous_unobservable_modes": ambiguous_modes(A, C),
                         "ambiguous_uncontrollable_modes": ambiguous_modes(A.T, B.T),
                         "op_residual": op.residual}
    d = spec.design
    if "Q" in d and "R" in d:
        K, P, poles = care_gain(A, B, d["Q"], d["R"])
        dx0 = np.array([float(d["x0_offset"].get(s, 0.0)) for s in model.state_names])
        v.update(K=K, P=P, cl_poles=poles, dx0=dx0, J=float(dx0 @ P @ dx0))
    else:
        dx0 = np.array([float(d.get("x0_offset", {}).get(s, 0.0)) for s in model.state_names])
        v["dx0"] = dx0
    v["x0_offset_names"] = [s for s, e in zip(model.state_names, v["dx0"], strict=True) if e != 0.0]
    if "W" in d and "V" in d:
        L, S, est = kalman_gain(A, C, G, d["W"], d["V"])
        v.update(L=L, S=S, est_poles=est)
    n, p = A.shape[0], C.shape[0]
    v["A_hat"] = np.block([[A, np.zeros((n, p))], [C, np.zeros((p, p))]])
    v["B_hat"] = np.vstack([B, np.zeros((p, B.shape[1]))])
    return Reference(parameters=dict(parameters), values=v, model=model)
