"""Pure metrics on sampled trajectories (no simulation here)."""

from __future__ import annotations

import numpy as np

__all__ = ["cost_J", "settling_time_s", "rms", "trapezoid", "oscillation", "tail_max_abs"]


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


def tail_max_abs(t_s: np.ndarray, y: np.ndarray, *, fraction: float = 0.2) -> float:
    """``max |y|`` over the last ``fraction`` of the time span of ``t_s`` (NaN for an empty signal)."""
    t = np.asarray(t_s, float)
    y = np.asarray(y, float)
    if t.size == 0:
        return float("nan")
    k = t >= t[-1] - fraction * (t[-1] - t[0])
    return float(np.max(np.abs(y[k])))


def oscillation(t_s: np.ndarray, y: np.ndarray, *, t_from_s: float = 0.0, max_periods: int = 3) -> dict[str, float]:
    """Centre, amplitude, period and damping of an oscillation, from its last full periods.

    The local maxima of ``y`` after ``t_from_s`` delimit the periods; the last ``max_periods`` full periods
    (maximum to maximum) form the window. ``centre`` is the time average of ``y`` over the window (not the last
    sample), ``amplitude`` half its peak-to-peak, ``period_s`` the mean period, and ``zeta`` the damping ratio
    from the logarithmic decrement of successive peak heights above the centre,
    ``zeta = d / sqrt(4 pi^2 + d^2)``, ``d = mean ln(A_k / A_k+1)`` (negative when the swing grows).

    Returns
    -------
    dict
        ``centre``, ``amplitude``, ``period_s``, ``zeta`` (NaN when fewer than two maxima), ``n_periods``
        (full periods used) and ``window_start_s``, ``window_end_s``.
    """
    t = np.asarray(t_s, float)
    y = np.asarray(y, float)
    nan = float("nan")
    out = {"centre": nan, "amplitude": nan, "period_s": nan, "zeta": nan, "n_periods": 0,
           "window_start_s": nan, "window_end_s": nan}
    k = np.nonzero(t >= t_from_s)[0]
    if k.size < 3:
        return out
    yy, tt = y[k], t[k]
    d = np.diff(yy)
    peaks = np.nonzero((d[:-1] > 0) & (d[1:] <= 0))[0] + 1
    if peaks.size < 2:
        return out
    use = peaks[-(min(max_periods, peaks.size - 1) + 1):]
    i0, i1 = int(use[0]), int(use[-1])
    centre = trapezoid(yy[i0:i1 + 1], tt[i0:i1 + 1]) / (tt[i1] - tt[i0])
    heights = yy[use] - centre
    decs = [np.log(a / b) for a, b in zip(heights[:-1], heights[1:], strict=True) if a > 0 and b > 0]
    dec = float(np.mean(decs)) if decs else nan
    out.update(centre=float(centre), amplitude=float(0.5 * (np.max(yy[i0:i1 + 1]) - np.min(yy[i0:i1 + 1]))),
               period_s=float((tt[i1] - tt[i0]) / (use.size - 1)),
               zeta=float(dec / np.sqrt(4 * np.pi ** 2 + dec ** 2)) if np.isfinite(dec) else nan,
               n_periods=int(use.size - 1), window_start_s=float(tt[i0]), window_end_s=float(tt[i1]))
    return out
