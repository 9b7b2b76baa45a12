"""Continuous-time LQR (guide §2.2.1, eq. 20-23)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from labsuite.control.design._checks import (
    as_matrix,
    check_square,
    check_symmetric_definite,
    describe_modes,
    imaginary_axis_defects,
    pbh_defects,
    psd_sqrt,
    raise_if,
)
from labsuite.errors import DesignError

__all__ = ["LQRDesign", "lqr"]

#: Relative residual accepted for the algebraic Riccati equation after the solve.
ARE_RTOL = 1e-6


@dataclass(frozen=True)
class LQRDesign:
    """Result of :func:`lqr` (MATLAB ``[K, S, E] = lqr(A, B, Q, R, N)`` convention, ``u = -K x``).

    Parameters
    ----------
    K : ndarray, shape (m, n)
        State-feedback gain; the control law is ``du = -K dx``.
    P : ndarray, shape (n, n)
        Stabilizing solution of the Riccati equation (23); ``J* = dx0' P dx0``.
    poles : ndarray, shape (n,)
        Closed-loop eigenvalues of ``A - B K`` in rad/s, sorted by real part (rightmost last).
    Q, R, N : ndarray
        The weights used (``N`` the cross term, zero when not given).
    are_residual : float
        ``||A'P + PA - (PB + N) R^-1 (B'P + N') + Q|| / max(1, ||Q||, ||A'P||)`` (Frobenius).
    """

    K: np.ndarray
    P: np.ndarray
    poles: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    N: np.ndarray
    are_residual: float

    def to_dict(self) -> dict:
        """JSON-serializable dictionary (complex poles as ``[re, im]``)."""
        return {"K": self.K.tolist(), "P": self.P.tolist(),
                "poles": [[float(p.real), float(p.imag)] for p in self.poles],
                "are_residual": self.are_residual}


def lqr(A, B, Q, R, *, N=None, state_names=None) -> LQRDesign:
    """Infinite-horizon continuous-time LQR.

    Minimizes ``J = int (x'Qx + u'Ru + 2 x'N u) dt`` subject to ``x' = Ax + Bu`` (guide eq. 20-23);
    ``K = R^-1 (B'P + N')`` with ``P`` the stabilizing solution of the algebraic Riccati equation.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix (units of state derivative per state).
    B : array_like, shape (n, m)
        Input matrix.
    Q : array_like, shape (n, n)
        State weight, symmetric, ``Q >= 0``.
    R : array_like, shape (m, m)
        Input weight, symmetric, ``R > 0``.
    N : array_like, shape (n, m), optional
        Cross weight; ``[[Q, N], [N', R]] >= 0`` is required.
    state_names : sequence of str, optional
        State names used in error messages (e.g. :attr:`LinearModel.state_names`).

    Returns
    -------
    LQRDesign

    Raises
    ------
    InputError
        Wrong shapes, non-finite entries, asymmetric or indefinite weights (every problem listed).
    DesignError
        ``(A, B)`` not stabilizable (the offending eigenvalues are named), the Riccati solver fails,
        or its solution does not stabilize the loop / has a large residual.

    Examples
    --------
    >>> d = lqr([[0, 1], [0, 0]], [[0], [1]], [[1, 0], [0, 0]], [[1]])
    >>> np.round(d.K, 6).tolist()
    [[1.0, 1.414214]]
    """
    problems: list[str] = []
    A = check_square(problems, "A", as_matrix(problems, "A", A))
    n = A.shape[0] if A is not None else None
    B = as_matrix(problems, "B", B, rows=n, cols=1 if (np.ndim(B) == 1 and n != 1) else None)
    m = B.shape[1] if B is not None else None
    Q = check_symmetric_definite(problems, "Q", as_matrix(problems, "Q", Q, rows=n, cols=n), strict=False)
    R = check_symmetric_definite(problems, "R", as_matrix(problems, "R", R, rows=m, cols=m), strict=True)
    Nm = None
    if N is not None:
        Nm = as_matrix(problems, "N", N, rows=n, cols=m)
    raise_if(problems)
    assert A is not None and B is not None and Q is not None and R is not None
    if Nm is None:
        Nm = np.zeros((n, m))
    else:
        joint = np.block([[Q, Nm], [Nm.T, R]])
        lam = float(np.min(np.linalg.eigvalsh(0.5 * (joint + joint.T))))
        if lam < -1e-10 * max(1.0, float(np.max(np.abs(joint)))):
            raise_if([f"N: [[Q, N], [N', R]] must be positive semidefinite, smallest eigenvalue {lam:.3g}"])
    bad = pbh_defects(A, B, only_unstable=True)
    if bad:
        eigs = ", ".join(f"{z.real:.4g}{z.imag:+.4g}j (sigma_min/||[A B]|| = {s:.1e})" for z, s in bad)
        raise DesignError(f"lqr: (A, B) is not stabilizable: the eigenvalue(s) {eigs} of A with real part "
                          ">= 0 are not controllable (PBH test on the balanced pair, rtol 1e-9)")
    # Existence of the stabilizing solution: no mode on the imaginary axis unseen by the (cross-term
    # corrected) state weight Q - N R^-1 N' of the system A - B R^-1 N'.
    Rinv_Nt = np.linalg.solve(R, Nm.T)
    defects = imaginary_axis_defects(A - B @ Rinv_Nt, psd_sqrt(Q - Nm @ Rinv_Nt))
    if defects:
        eigs = describe_modes(defects, state_names)
        raise DesignError(f"lqr: no stabilizing Riccati solution: the mode(s) {eigs} on the imaginary axis are "
                          "not weighted by Q (unobservable from Q^1/2); give them a positive weight")
    try:
        P = sla.solve_continuous_are(A, B, Q, R, s=Nm)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"lqr: the Riccati solver failed ({exc}); check that (Q - N R^-1 N', A - B R^-1 N') "
                          "has no unobservable modes on the imaginary axis") from None
    P = 0.5 * (P + P.T)
    K = np.linalg.solve(R, B.T @ P + Nm.T)
    res = A.T @ P + P @ A - (P @ B + Nm) @ K + Q
    rel = float(np.linalg.norm(res) / max(1.0, np.linalg.norm(Q), np.linalg.norm(A.T @ P)))
    poles = np.linalg.eigvals(A - B @ K)
    poles = poles[np.argsort(poles.real, kind="stable")]
    if not np.all(np.isfinite(P)) or rel > ARE_RTOL:
        raise DesignError(f"lqr: Riccati solution inaccurate (relative residual {rel:.2e} > {ARE_RTOL:g})")
    if poles.size and poles[-1].real >= 0:
        raise DesignError(f"lqr: the Riccati solution does not stabilize the loop (rightmost pole "
                          f"{poles[-1]:.4g}); (Q, A) likely has an unobservable mode on the imaginary axis")
    return LQRDesign(K=K, P=P, poles=poles, Q=Q, R=R, N=Nm, are_residual=rel)
