"""Steady-state continuous Kalman filter (guide §2.1, eq. 13-15) and its exact discrete equivalent."""

from __future__ import annotations

import warnings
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
from labsuite.errors import DesignError, InputError

__all__ = ["KalmanDesign", "kalman", "DiscreteObserver", "discretize_observer"]

#: Relative residual accepted for the filter Riccati equation after the solve.
ARE_RTOL = 1e-6


@dataclass(frozen=True)
class KalmanDesign:
    """Result of :func:`kalman` (MATLAB ``[kest, L, P] = kalman(ss(A, [B G], C, [D H]), W, V, N)``).

    Parameters
    ----------
    L : ndarray, shape (n, p)
        Observer gain of ``xhat' = A xhat + B u + L (y - C xhat - D u)`` (guide eq. 10, 13).
    P : ndarray, shape (n, n)
        Steady-state estimation-error covariance, stabilizing solution of (15).
    poles : ndarray, shape (n,)
        Eigenvalues of ``A - L C`` in rad/s, sorted by real part (rightmost last).
    W, V, N : ndarray
        Process-noise intensity (on the disturbance inputs), measurement-noise intensity, cross term.
    are_residual : float
        Relative Frobenius residual of (15).
    """

    L: np.ndarray
    P: np.ndarray
    poles: np.ndarray
    W: np.ndarray
    V: np.ndarray
    N: np.ndarray
    are_residual: float

    def to_dict(self) -> dict:
        """JSON-serializable dictionary (complex poles as ``[re, im]``)."""
        return {"L": self.L.tolist(), "P": self.P.tolist(),
                "poles": [[float(p.real), float(p.imag)] for p in self.poles],
                "are_residual": self.are_residual}


def kalman(A, C, G, W, V, *, H=None, N=None, state_names=None) -> KalmanDesign:
    """Steady-state continuous-time Kalman filter.

    Plant ``x' = A x + B u + G w``, ``y = C x + D u + H w + v`` with white noises of intensities
    ``E[w w'] = W``, ``E[v v'] = V``, ``E[w v'] = N``. With ``Qb = G W G'``, ``Rb = V + H N + N' H' + H W H'``
    and ``Nb = G (W H' + N)`` the gain is ``L = (P C' + Nb) Rb^-1`` (guide eq. 13) with ``P`` the stabilizing
    solution of ``A P + P A' - (P C' + Nb) Rb^-1 (C P + Nb') + Qb = 0`` (eq. 15), exactly MATLAB's
    ``kalman`` convention. ``B`` and ``D`` do not enter the gain.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix.
    C : array_like, shape (p, n)
        Output matrix of the measured outputs.
    G : array_like, shape (n, q)
        Disturbance (process-noise) input matrix, ``df/dw``.
    W : array_like, shape (q, q)
        Process-noise intensity, symmetric ``W >= 0`` (units of w squared times s).
    V : array_like, shape (p, p)
        Measurement-noise intensity, symmetric ``V > 0``.
    H : array_like, shape (p, q), optional
        Feedthrough of the process noise to the outputs (default zero).
    N : array_like, shape (q, p), optional
        Cross covariance of ``w`` and ``v`` (default zero).
    state_names : sequence of str, optional
        State names used in error messages.

    Returns
    -------
    KalmanDesign

    Raises
    ------
    InputError
        Wrong shapes, asymmetric or indefinite intensities (every problem listed).
    DesignError
        ``(A, C)`` not detectable (the offending eigenvalues are named), or the Riccati solver fails.

    Examples
    --------
    >>> d = kalman([[-1.0]], [[1.0]], [[1.0]], [[3.0]], [[1.0]])
    >>> round(float(d.P[0, 0]), 6)   # -2P - P^2 + 3 = 0
    1.0
    """
    problems: list[str] = []
    A = check_square(problems, "A", as_matrix(problems, "A", A))
    n = A.shape[0] if A is not None else None
    C = as_matrix(problems, "C", C, cols=n)
    p = C.shape[0] if C is not None else None
    G = as_matrix(problems, "G", G, rows=n)
    q = G.shape[1] if G is not None else None
    W = check_symmetric_definite(problems, "W", as_matrix(problems, "W", W, rows=q, cols=q), strict=False)
    V = check_symmetric_definite(problems, "V", as_matrix(problems, "V", V, rows=p, cols=p), strict=True)
    Hm = as_matrix(problems, "H", H, rows=p, cols=q) if H is not None else None
    Nm = as_matrix(problems, "N", N, rows=q, cols=p) if N is not None else None
    raise_if(problems)
    assert A is not None and C is not None and G is not None and W is not None and V is not None
    Hm = np.zeros((p, q)) if Hm is None else Hm
    Nm = np.zeros((q, p)) if Nm is None else Nm
    joint = np.block([[W, Nm], [Nm.T, V]])
    lam = float(np.min(np.linalg.eigvalsh(0.5 * (joint + joint.T))))
    if lam < -1e-10 * max(1.0, float(np.max(np.abs(joint)))):
        raise_if([f"N: [[W, N], [N', V]] must be positive semidefinite, smallest eigenvalue {lam:.3g}"])
    Qb = G @ W @ G.T
    Rb = V + Hm @ Nm + Nm.T @ Hm.T + Hm @ W @ Hm.T
    Rb = 0.5 * (Rb + Rb.T)
    Nb = G @ (W @ Hm.T + Nm)
    bad = pbh_defects(A.T, C.T, only_unstable=True)
    if bad:
        eigs = ", ".join(f"{z.real:.4g}{z.imag:+.4g}j (sigma_min = {s:.1e})" for z, s in bad)
        raise DesignError(f"kalman: (A, C) is not detectable: the eigenvalue(s) {eigs} of A with real part "
                          ">= 0 are not observable from the measured outputs (PBH test, rtol 1e-9)")
    Rinv_NbT = np.linalg.solve(Rb, Nb.T)
    defects = imaginary_axis_defects((A - Nb @ np.linalg.solve(Rb, C)).T, psd_sqrt(Qb - Nb @ Rinv_NbT).T)
    if defects:
        eigs = describe_modes(defects, state_names)
        raise DesignError(f"kalman: no stabilizing filter: the mode(s) {eigs} on the imaginary axis are not "
                          "excited by the process noise G W G' (check G and W)")
    try:
        P = sla.solve_continuous_are(A.T, C.T, Qb, Rb, s=Nb)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"kalman: the Riccati solver failed ({exc}); a mode on the imaginary axis is "
                          "probably not excited by the process noise G W G' (check G and W)") from None
    P = 0.5 * (P + P.T)
    L = np.linalg.solve(Rb, C @ P + Nb.T).T
    res = A @ P + P @ A.T - L @ Rb @ L.T + Qb
    rel = float(np.linalg.norm(res) / max(np.linalg.norm(Qb), np.linalg.norm(A @ P), 1e-300))
    poles = np.linalg.eigvals(A - L @ C)
    poles = poles[np.argsort(poles.real, kind="stable")]
    if not np.all(np.isfinite(P)) or rel > ARE_RTOL:
        raise DesignError(f"kalman: Riccati solution inaccurate (relative residual {rel:.2e} > {ARE_RTOL:g})")
    if poles.size and poles[-1].real >= 0:
        raise DesignError(f"kalman: the filter is not stable (rightmost pole {poles[-1]:.4g}): a mode on the "
                          "imaginary axis is not excited by the process noise G W G'")
    return KalmanDesign(L=L, P=P, poles=poles, W=W, V=V, N=Nm, are_residual=rel)


@dataclass(frozen=True)
class DiscreteObserver:
    """Exact zero-order-hold discretization of ``xhat' = A xhat + B u + L (y - C xhat - D u)``.

    ``xhat[k+1] = Ad xhat[k] + Bu u[k] + By y[k]`` with ``u`` and ``y`` held constant over ``[t_k, t_k + dt_s)``.

    Parameters
    ----------
    Ad : ndarray, shape (n, n)
        ``expm((A - L C) dt_s)``.
    Bd : ndarray, shape (n, m + p)
        ``[Bu, By]`` for the stacked input ``[u; y]``.
    Bu : ndarray, shape (n, m)
        Input block of ``Bd``.
    By : ndarray, shape (n, p)
        Measurement block of ``Bd``.
    C : ndarray, shape (p, n)
        Output matrix (for ``yhat = C xhat + D u``).
    D : ndarray, shape (p, m)
        Feedthrough.
    dt_s : float
        Sample time in s.
    poles : ndarray
        Eigenvalues of ``Ad`` (inside the unit circle when the continuous observer is stable).
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Bu: np.ndarray
    By: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt_s: float
    poles: np.ndarray

    def step(self, xhat, u, y) -> np.ndarray:
        """One update ``xhat[k+1] = Ad xhat[k] + Bu u[k] + By y[k]`` (deviation variables)."""
        return (self.Ad @ np.asarray(xhat, float) + self.Bu @ np.asarray(u, float)
                + self.By @ np.asarray(y, float))


def discretize_observer(A, B, C, D, L, dt_s: float) -> DiscreteObserver:
    """ZOH discretization of the continuous observer with inputs ``[u; y]``.

    The observer ``xhat' = F xhat + E [u; y]``, ``F = A - L C``, ``E = [B - L D, L]`` is discretized with
    the matrix exponential of the augmented matrix ``expm([[F, E], [0, 0]] dt_s) = [[Ad, Bd], [0, I]]``
    (Van Loan), which is exact for inputs held over the sample and well defined for stiff ``F``.

    Parameters
    ----------
    A, B, C, D : array_like
        Plant matrices, shapes (n, n), (n, m), (p, n), (p, m).
    L : array_like, shape (n, p)
        Observer gain (e.g. :attr:`KalmanDesign.L`).
    dt_s : float
        Sample time in s, > 0.

    Returns
    -------
    DiscreteObserver

    Raises
    ------
    InputError
        Wrong shapes, non-finite entries or ``dt_s <= 0`` (every problem listed), or a ``dt_s`` so long that
        the matrix exponential overflows.
    """
    problems: list[str] = []
    A = check_square(problems, "A", as_matrix(problems, "A", A))
    n = A.shape[0] if A is not None else None
    B = as_matrix(problems, "B", B, rows=n)
    m = B.shape[1] if B is not None else None
    C = as_matrix(problems, "C", C, cols=n)
    p = C.shape[0] if C is not None else None
    D = as_matrix(problems, "D", D, rows=p, cols=m)
    L = as_matrix(problems, "L", L, rows=n, cols=p)
    try:
        dt = float(dt_s)
    except (TypeError, ValueError):
        dt = float("nan")
    if not np.isfinite(dt) or dt <= 0:
        problems.append(f"dt_s: {dt_s!r}, expected a finite sample time > 0 s")
    raise_if(problems)
    assert A is not None and B is not None and C is not None and D is not None and L is not None
    F = A - L @ C
    E = np.hstack([B - L @ D, L])
    k = E.shape[1]
    M = np.zeros((n + k, n + k))
    M[:n, :n] = F
    M[:n, n:] = E
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        Phi = sla.expm(M * dt)
    if not np.all(np.isfinite(Phi)):
        fastest = float(np.max(np.abs(np.linalg.eigvals(F)))) if n else 0.0
        raise InputError(f"dt_s: {dt_s!r} s overflows the discrete observer (expm of F dt is not finite; the fastest "
                         f"observer pole is {fastest:.3g} rad/s): expected a sample time well below the observer's "
                         "time constants")
    Ad, Bd = Phi[:n, :n], Phi[:n, n:]
    return DiscreteObserver(Ad=Ad, Bd=Bd, Bu=Bd[:, :m], By=Bd[:, m:], C=C, D=D, dt_s=dt,
                            poles=np.linalg.eigvals(Ad))
