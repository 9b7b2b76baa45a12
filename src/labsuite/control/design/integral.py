"""Integral action: the LQR augmented with integrators of the measured outputs (LQI), and the Kalman
filter augmented with constant input-disturbance states (offset-free estimation).

Both remove the steady-state errors that a model mismatch leaves under plain LQG (guide §3.3 on the
real rig: the true thrust constants, friction and the unmodelled reaction torque move the equilibrium
voltages away from the model's ``u0``).

* :func:`augment_integral`: ``[dx; z]' = [[A, 0], [C, 0]] [dx; z] + [[B], [0]] du`` with
  ``z = int (y - r) dt`` (the design model of :func:`lqi`);
* :func:`lqi`: the LQR of that augmented model, ``du = -Kx dx - Ki z``;
* :func:`augment_disturbance`: ``[dx; d]' = [[A, B], [0, 0]] [dx; d] + [[B], [0]] du``, ``d`` a constant
  disturbance in volts on the control inputs (the Kalman filter then estimates the voltage offset);
* :func:`kalman_disturbance`: the steady-state Kalman gain of that model with a random-walk intensity
  ``Wd`` on ``d``.

The matrices come from :func:`labsuite.control.design.linearize` (the symbolic model's Jacobians), never
retyped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labsuite.control.design._checks import as_matrix, check_square, raise_if
from labsuite.control.design.delay_lmi import augment
from labsuite.errors import DesignError

__all__ = ["IntegralLQRDesign", "augment_integral", "lqi", "augment_disturbance", "kalman_disturbance",
           "DisturbanceKalmanDesign", "integral_rank"]


def integral_rank(A, B, C) -> tuple[int, int]:
    """Rank of ``[[A, B], [C, 0]]`` and the rank integral action needs (``n + p``).

    Integrators on all ``p`` outputs are controllable only when the plant has no transmission zero at
    ``s = 0`` and ``m >= p`` (the rank condition); the same matrix decides whether constant input
    disturbances are observable (with ``m = p``).
    """
    A, B, C = (np.asarray(M, float) for M in (A, B, C))
    n, p = A.shape[0], C.shape[0]
    M = np.block([[A, B], [C, np.zeros((p, B.shape[1]))]])
    s = np.linalg.svd(M, compute_uv=False)
    tol = max(M.shape) * np.finfo(float).eps * (s[0] if s.size else 1.0) * 1e3
    return int(np.sum(s > tol)), n + p


def augment_integral(A, B, C) -> tuple[np.ndarray, np.ndarray]:
    """The design model of integral action on the outputs ``y = C x``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
        Output matrix of the integrated outputs (e.g. the measured angles).

    Returns
    -------
    Aa : ndarray, shape (n + p, n + p)
        ``[[A, 0], [C, 0]]`` on ``[dx; z]``, ``z = int (y - r) dt`` in output units times s.
    Ba : ndarray, shape (n + p, m)
        ``[[B], [0]]``.
    """
    return augment(A, B, C)  # the same augmentation as the paper's Proposition 1


@dataclass(frozen=True)
class IntegralLQRDesign:
    """Result of :func:`lqi`: ``du = -Kx dx - Ki z``, ``z = int (y - r) dt``.

    Parameters
    ----------
    Kx : ndarray, shape (m, n)
        Gain on the state deviation (control units per state unit).
    Ki : ndarray, shape (m, p)
        Gain on the output integrals (control units per output unit and second).
    K : ndarray, shape (m, n + p)
        ``[Kx, Ki]``.
    P : ndarray, shape (n + p, n + p)
        Riccati solution of the augmented model.
    poles : ndarray, shape (n + p,)
        Closed-loop eigenvalues of the augmented model in rad/s (rightmost last).
    Qa, R : ndarray
        The augmented state weight ``diag(Q, Qi)`` and the input weight.
    are_residual : float
        Relative residual of the Riccati equation (see :class:`~labsuite.control.design.LQRDesign`).
    """

    Kx: np.ndarray
    Ki: np.ndarray
    K: np.ndarray
    P: np.ndarray
    poles: np.ndarray
    Qa: np.ndarray
    R: np.ndarray
    are_residual: float

    def to_dict(self) -> dict:
        """JSON-serializable dictionary."""
        return {"Kx": self.Kx.tolist(), "Ki": self.Ki.tolist(),
                "poles": [[float(p.real), float(p.imag)] for p in self.poles], "are_residual": self.are_residual}


def lqi(A, B, C, Q, R, Qi, *, state_names=None) -> IntegralLQRDesign:
    """LQR with integral action on the outputs ``C x`` (the augmented model of :func:`augment_integral`).

    Minimizes ``int (dx' Q dx + z' Qi z + du' R du) dt``.

    Parameters
    ----------
    A, B, C : array_like
        Linear model (``C`` selects the integrated outputs).
    Q : array_like, shape (n, n)
        State weight.
    R : array_like, shape (m, m)
        Input weight.
    Qi : array_like, shape (p, p)
        Weight of the integrals (1 / (output unit s)^2); larger removes offsets faster.
    state_names : sequence of str, optional
        Names for error messages.

    Returns
    -------
    IntegralLQRDesign

    Raises
    ------
    InputError
        Wrong shapes or weights (every problem listed).
    DesignError
        ``rank [[A, B], [C, 0]] < n + p`` (a transmission zero at s = 0 or fewer inputs than outputs: the
        integrators cannot be controlled), or the augmented LQR fails (see :func:`lqr`).
    """
    from labsuite.control.design.lqr import lqr

    problems: list[str] = []
    A_ = check_square(problems, "A", as_matrix(problems, "A", A))
    n = A_.shape[0] if A_ is not None else None
    C_ = as_matrix(problems, "C", C, cols=n)
    p = C_.shape[0] if C_ is not None else None
    Q_ = as_matrix(problems, "Q", Q, rows=n, cols=n)
    Qi_ = as_matrix(problems, "Qi", Qi, rows=p, cols=p)
    raise_if(problems)
    rank, need = integral_rank(A_, B, C_)
    if rank < need:
        raise DesignError(f"lqi: rank [[A, B], [C, 0]] = {rank} < n + p = {need}: the output integrators are not "
                          "controllable (a transmission zero at s = 0, or fewer inputs than integrated outputs)")
    Aa, Ba = augment_integral(A_, B, C_)
    Qa = np.block([[Q_, np.zeros((n, p))], [np.zeros((p, n)), Qi_]])
    names = None if state_names is None else (*state_names, *[f"int_{i}" for i in range(p)])
    d = lqr(Aa, Ba, Qa, R, state_names=names)
    return IntegralLQRDesign(Kx=d.K[:, :n], Ki=d.K[:, n:], K=d.K, P=d.P, poles=d.poles, Qa=Qa, R=d.R,
                             are_residual=d.are_residual)


def augment_disturbance(A, B, C) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The model with a constant disturbance ``d`` on the control inputs (``B (du + d)``).

    Returns
    -------
    Aa : ndarray, shape (n + m, n + m)
        ``[[A, B], [0, 0]]`` on ``[dx; d]``.
    Ba : ndarray, shape (n + m, m)
        ``[[B], [0]]``.
    Ca : ndarray, shape (p, n + m)
        ``[C, 0]``.
    """
    problems: list[str] = []
    A = check_square(problems, "A", as_matrix(problems, "A", A))
    n = A.shape[0] if A is not None else None
    B = as_matrix(problems, "B", B, rows=n)
    C = as_matrix(problems, "C", C, cols=n)
    raise_if(problems)
    m, p = B.shape[1], C.shape[0]
    Aa = np.block([[A, B], [np.zeros((m, n)), np.zeros((m, m))]])
    Ba = np.vstack([B, np.zeros((m, m))])
    Ca = np.hstack([C, np.zeros((p, m))])
    return Aa, Ba, Ca


@dataclass(frozen=True)
class DisturbanceKalmanDesign:
    """Result of :func:`kalman_disturbance`.

    Parameters
    ----------
    A, B, C : ndarray
        The augmented model of :func:`augment_disturbance` (for the runtime filter).
    L : ndarray, shape (n + m, p)
        Steady-state Kalman gain on ``[dx; d]``.
    poles : ndarray
        Eigenvalues of ``A - L C`` (rightmost last).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    L: np.ndarray
    poles: np.ndarray


def kalman_disturbance(A, B, C, G, W, V, Wd) -> DisturbanceKalmanDesign:
    """Kalman filter on ``[dx; d]`` with ``d`` a random walk of intensity ``Wd`` (V^2/s) on the inputs.

    Parameters
    ----------
    A, B, C, G : array_like
        Linear model; ``G`` the process-noise input (torque disturbances).
    W : array_like
        Process noise intensity on ``G``.
    V : array_like
        Measurement noise.
    Wd : array_like, shape (m, m)
        Intensity of the disturbance's random walk (how fast the filter lets ``d`` move).

    Raises
    ------
    DesignError
        The constant disturbances are not observable (``rank [[A, B], [C, 0]] < n + m``).
    """
    from labsuite.control.design.kalman import kalman

    rank, _ = integral_rank(A, B, C)
    n, m = np.asarray(A).shape[0], np.asarray(B).shape[1]
    if rank < n + m:
        raise DesignError(f"kalman_disturbance: rank [[A, B], [C, 0]] = {rank} < n + m = {n + m}: constant input "
                          "disturbances are not observable from the outputs")
    Aa, Ba, Ca = augment_disturbance(A, B, C)
    G = np.asarray(G, float)
    Ga = np.block([[G, np.zeros((n, m))], [np.zeros((m, G.shape[1])), np.eye(m)]])
    Wa = np.block([[np.asarray(W, float), np.zeros((G.shape[1], m))], [np.zeros((m, G.shape[1])),
                                                                        np.asarray(Wd, float)]])
    d = kalman(Aa, Ca, Ga, Wa, V)
    return DisturbanceKalmanDesign(A=Aa, B=Ba, C=Ca, L=d.L, poles=d.poles)
