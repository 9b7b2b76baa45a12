"""Pure metrics on sampled trajectories (no simulation here)."""

from __future__ import annotations

import numpy as np

__all__ = ["cost_J", "settling_time_s", "rms", "trapezoid"]


def trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    """Trapezoidal integral of samples ``y`` over times ``t`` (s)."""
    y = np.asarray(y, dtype=float)
    t = np.asarray(t, dtype=float)
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if t.size > 1 else 0.0


def cost_J(t_s: np.ndarray, x: np.ndarray, u: np.ndarray, x0: np.ndarray, u0: np.ndarray, Q: np.ndarray,
           R: np.ndarray) -> float:
    """Guide eq. (20): ``J = int (dx' Q dx + du' R du) dt`` with ``dx = x - x0``, ``du = u - u0``.

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Sample times in s.
    x : ndarray, shape (N, n)
        True states (model order and units).
    u : ndarray, shape (N, m)
        Applied control inputs (held over each step).
    x0, u0 : ndarray
        Operating point (controls only for ``u0``).
    Q, R : ndarray
        Weights of the design.

    Returns
    -------
    float
        ``J`` in the weights' units times s (trapezoidal rule on the samples).
    """
    dx = np.asarray(x, float) - np.asarray(x0, float)
    du = np.asarray(u, float) - np.asarray(u0, float)
    integrand = np.einsum("ki,ij,kj->k", dx, Q, dx) + np.einsum("ki,ij,kj->k", du, R, du)
    return trapezoid(integrand, t_s)


def settling_time_s(t_s: np.ndarray, y: np.ndarray, y_final: float, *, band: float) -> float:
    """Last time ``|y - y_final|`` exceeds ``band`` (0 if never; NaN if still outside at the end)."""
    err = np.abs(np.asarray(y, float) - y_final) > band
    if not np.any(err):
        return 0.0
    last = int(np.nonzero(err)[0][-1])
    if last == len(err) - 1:
        return float("nan")
    return float(t_s[last + 1])


def rms(a: np.ndarray) -> float:
    """Root mean square of all entries."""
    a = np.asarray(a, float)
    return float(np.sqrt(np.mean(a * a))) if a.size else float("nan")
