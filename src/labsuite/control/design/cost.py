"""Performance index J (guide eq. 20) and the gain/phase margins of an LQR loop (guide §3.1 item 5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from labsuite.control.design._checks import as_matrix, check_symmetric_definite, raise_if

__all__ = ["CostIndex", "cost_J", "theoretical_cost", "LoopMargins", "ChannelMargins", "lqr_margins"]


@dataclass(frozen=True)
class CostIndex:
    """``J = int_0^tf (dx' Q dx + du' R du) dt`` on a sampled trajectory (trapezoid rule).

    Parameters
    ----------
    J : float
        Total index (units of the weights times s).
    J_x, J_u : float
        State and input parts.
    t_final_s : float
        Length of the trajectory in s.
    """

    J: float
    J_x: float
    J_u: float
    t_final_s: float


def cost_J(dx, du, Q, R, *, dt_s: float | None = None, t_s=None) -> CostIndex:
    """Evaluate the guide's performance index on a sampled trajectory.

    Parameters
    ----------
    dx : array_like, shape (N, n)
        State deviations ``x - x0`` at the samples (rows = time).
    du : array_like, shape (N, m)
        Input deviations ``u - u0``.
    Q : array_like, shape (n, n)
        State weight, symmetric ``>= 0``.
    R : array_like, shape (m, m)
        Input weight, symmetric ``>= 0`` (``> 0`` is not needed to evaluate J).
    dt_s : float, optional
        Uniform sample time in s (give exactly one of ``dt_s`` and ``t_s``).
    t_s : array_like, shape (N,), optional
        Sample times in s, strictly increasing.

    Returns
    -------
    CostIndex

    Raises
    ------
    InputError
        Shapes, weights, or time base wrong (every problem listed).
    """
    problems: list[str] = []
    X = as_matrix(problems, "dx", dx)
    U = as_matrix(problems, "du", du, rows=X.shape[0] if X is not None else None)
    n = X.shape[1] if X is not None else None
    m = U.shape[1] if U is not None else None
    Qm = check_symmetric_definite(problems, "Q", as_matrix(problems, "Q", Q, rows=n, cols=n), strict=False)
    Rm = check_symmetric_definite(problems, "R", as_matrix(problems, "R", R, rows=m, cols=m), strict=False)
    N = X.shape[0] if X is not None else 0
    t = None
    if (dt_s is None) == (t_s is None):
        problems.append("give exactly one of dt_s (uniform sample time, s) and t_s (sample times, s)")
    elif dt_s is not None:
        if not (np.isfinite(dt_s) and dt_s > 0):
            problems.append(f"dt_s: {dt_s!r}, expected a sample time > 0 s")
        else:
            t = np.arange(N) * float(dt_s)
    else:
        t = np.asarray(t_s, float).ravel()
        if t.shape != (N,):
            problems.append(f"t_s: length {t.size}, expected {N} (one time per row of dx)")
        elif N > 1 and not np.all(np.diff(t) > 0):
            problems.append("t_s: sample times must be strictly increasing")
    if N < 2:
        problems.append(f"dx: {N} samples, at least 2 are needed for the trapezoid rule")
    raise_if(problems)
    fx = np.einsum("ki,ij,kj->k", X, Qm, X)
    fu = np.einsum("ki,ij,kj->k", U, Rm, U)
    Jx = float(np.trapezoid(fx, t))
    Ju = float(np.trapezoid(fu, t))
    return CostIndex(J=Jx + Ju, J_x=Jx, J_u=Ju, t_final_s=float(t[-1] - t[0]))


def theoretical_cost(P, dx0) -> float:
    """The optimal infinite-horizon cost ``dx0' P dx0`` of an LQR design (``P`` from :func:`lqr`)."""
    problems: list[str] = []
    Pm = as_matrix(problems, "P", P)
    x = as_matrix(problems, "dx0", dx0, cols=1, rows=Pm.shape[0] if Pm is not None else None)
    raise_if(problems)
    return float((x.T @ Pm @ x)[0, 0])


@dataclass(frozen=True)
class ChannelMargins:
    """Classical margins of the loop broken at one plant input, the other loops closed.

    Parameters
    ----------
    input : str
        Input name.
    gain_margin_upper : float
        Factor by which the loop gain can be increased before instability (inf if never).
    gain_margin_lower : float
        Factor to which it can be decreased (0 if any reduction is tolerated).
    phase_margin_deg : float
        Smallest phase margin over the gain crossovers (inf if ``|L| != 1`` everywhere).
    crossover_rad_s : float
        Gain crossover frequency of that phase margin (NaN if none).
    """

    input: str
    gain_margin_upper: float
    gain_margin_lower: float
    phase_margin_deg: float
    crossover_rad_s: float

    def to_dict(self) -> dict:
        """JSON-serializable (inf -> None)."""
        def f(v):
            return float(v) if np.isfinite(v) else None
        return {"input": self.input, "gain_margin_upper": f(self.gain_margin_upper),
                "gain_margin_lower": f(self.gain_margin_lower), "phase_margin_deg": f(self.phase_margin_deg),
                "crossover_rad_s": f(self.crossover_rad_s)}


@dataclass(frozen=True)
class LoopMargins:
    """Margins of the LQR loop ``L(s) = K (sI - A)^-1 B`` broken at the plant input.

    Parameters
    ----------
    channels : tuple of ChannelMargins
        One per input (loop-at-a-time).
    min_return_difference : float
        ``alpha = min_w sigma_min(I + L(jw))``; for LQR with ``R = r I`` Kalman's inequality gives
        ``alpha >= 1``.
    disk_gain_margin : tuple of float
        Simultaneous gain range ``[1/(1+alpha), 1/(1-alpha)]`` (upper inf for alpha >= 1).
    disk_phase_margin_deg : float
        Simultaneous phase margin ``2 asin(alpha / 2)`` (60 deg for alpha = 1).
    omega_rad_s : ndarray
        Frequency grid used.
    sigma_min : ndarray
        ``sigma_min(I + L(jw))`` on the grid (for a figure).
    """

    channels: tuple[ChannelMargins, ...]
    min_return_difference: float
    disk_gain_margin: tuple[float, float]
    disk_phase_margin_deg: float
    omega_rad_s: np.ndarray
    sigma_min: np.ndarray

    def to_dict(self) -> dict:
        """JSON-serializable (grid omitted)."""
        up = self.disk_gain_margin[1]
        return {"channels": [c.to_dict() for c in self.channels],
                "min_return_difference": self.min_return_difference,
                "disk_gain_margin": [self.disk_gain_margin[0], up if np.isfinite(up) else None],
                "disk_phase_margin_deg": self.disk_phase_margin_deg}


def _freq_resp(A, b, k, w):
    n = A.shape[0]
    return complex(k @ np.linalg.solve(1j * w * np.eye(n) - A, b))


def lqr_margins(A, B, K, *, input_names=None, omega_rad_s=None) -> LoopMargins:
    """Gain and phase margins of the actual loop ``u = -K x`` broken at the plant input.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix.
    B : array_like, shape (n, m)
        Input matrix.
    K : array_like, shape (m, n)
        State-feedback gain (``u = -K x``).
    input_names : sequence of str, optional
        Names of the inputs (default ``u0, u1, ...``).
    omega_rad_s : array_like, optional
        Frequency grid (default ``logspace(-4, 5, 1500)`` rad/s); crossings are refined by Brent's method.

    Returns
    -------
    LoopMargins
    """
    problems: list[str] = []
    A = as_matrix(problems, "A", A)
    n = A.shape[0] if A is not None else None
    B = as_matrix(problems, "B", B, rows=n)
    m = B.shape[1] if B is not None else None
    K = as_matrix(problems, "K", K, rows=m, cols=n)
    raise_if(problems)
    names = tuple(input_names) if input_names is not None else tuple(f"u{i}" for i in range(m))
    w = np.logspace(-4, 5, 1500) if omega_rad_s is None else np.asarray(omega_rad_s, float)
    I = np.eye(n)
    smin = np.empty(w.size)
    for i, wi in enumerate(w):
        Lw = K @ np.linalg.solve(1j * wi * I - A, B)
        smin[i] = np.linalg.svd(np.eye(m) + Lw, compute_uv=False)[-1]
    alpha = float(np.min(smin))
    # alpha within 1e-9 of 1 is 1 (the LQR bound, reached at high frequency up to round-off).
    disk_gm = (1.0 / (1.0 + alpha), 1.0 / (1.0 - alpha) if alpha < 1 - 1e-9 else float("inf"))
    disk_pm = float(np.degrees(2 * np.arcsin(min(alpha, 2.0) / 2)))
    chans = []
    for i in range(m):
        others = [j for j in range(m) if j != i]
        Ai = A - B[:, others] @ K[others, :]
        b, k = B[:, i], K[i, :]
        Lw = np.array([_freq_resp(Ai, b, k, wi) for wi in w])
        gm_up, gm_lo = float("inf"), 0.0
        im = Lw.imag
        for q in np.flatnonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0):
            wc = brentq(lambda x, Ai=Ai, b=b, k=k: _freq_resp(Ai, b, k, x).imag, w[q], w[q + 1], xtol=1e-12)
            re = _freq_resp(Ai, b, k, wc).real
            if re < 0:
                g = -1.0 / re
                if g > 1:
                    gm_up = min(gm_up, g)
                else:
                    gm_lo = max(gm_lo, g)
        mag = np.abs(Lw) - 1.0
        pm, wpm = float("inf"), float("nan")
        for q in np.flatnonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0):
            wc = brentq(lambda x, Ai=Ai, b=b, k=k: abs(_freq_resp(Ai, b, k, x)) - 1.0, w[q], w[q + 1], xtol=1e-12)
            ph = np.degrees(np.angle(_freq_resp(Ai, b, k, wc)))
            margin = (ph + 180.0 + 180.0) % 360.0 - 180.0
            if abs(margin) < abs(pm):
                pm, wpm = float(margin), float(wc)
        chans.append(ChannelMargins(input=names[i], gain_margin_upper=gm_up, gain_margin_lower=gm_lo,
                                    phase_margin_deg=pm, crossover_rad_s=wpm))
    return LoopMargins(channels=tuple(chans), min_return_difference=alpha, disk_gain_margin=disk_gm,
                       disk_phase_margin_deg=disk_pm, omega_rad_s=w, sigma_min=smin)
