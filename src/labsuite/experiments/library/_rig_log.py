"""Measured Twin Rotor logs (guide §3.3 on the laboratory's rig) and the loop metrics computed on them.

A log is a CSV file with a header row naming the columns, units in the names (lines starting with ``#``
are comments)::

    # labsuite rig log: t_s uniform; angles from the encoders; voltages as applied (after saturation)
    t_s,phi_rad,theta_rad,v_phi_V,v_theta_V,phi_ref_rad,theta_ref_rad
    0,0.4,0,4.61,0.35,0.2,0
    ...

``t_s`` time (s, uniform step), ``phi_rad``/``theta_rad`` the measured elevation and azimuth (rad),
``v_phi_V``/``v_theta_V`` the applied main and tail rotor voltages (V), ``phi_ref_rad``/``theta_ref_rad``
the references of a closed-loop run (rad; optional: without them the reference is the operating point).
Other columns are ignored. The same metrics run on the virtual rig's runs, so a measured log and the
virtual rig are judged by the same criteria.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from labsuite.errors import InputError, suggest

__all__ = ["RIG_LOG_COLUMNS", "REF_COLUMNS", "load_rig_log", "write_rig_log", "loop_metrics", "settling_time_smooth_s",
           "ref_steps_of"]

#: Columns of a rig log (``phi_ref_rad``, ``theta_ref_rad`` optional).
RIG_LOG_COLUMNS = ("t_s", "phi_rad", "theta_rad", "v_phi_V", "v_theta_V", "phi_ref_rad", "theta_ref_rad")
REF_COLUMNS = ("phi_ref_rad", "theta_ref_rad")


def load_rig_log(path: str | Path, *, need: Sequence[str] = RIG_LOG_COLUMNS[:5], uniform: bool = True
                 ) -> dict[str, np.ndarray]:
    """Read a rig log; returns the columns present among :data:`RIG_LOG_COLUMNS` (and ``need``).

    Raises
    ------
    InputError
        Missing file or columns (with the nearest name), non-numeric values (row and column named), fewer
        than 10 samples, time not increasing (or not uniform when ``uniform``): every problem listed.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"rig log '{path}' does not exist (expected a CSV with the columns "
                         f"{', '.join(RIG_LOG_COLUMNS)})")
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(row for row in fh if row.strip() and not row.lstrip().startswith("#")))
    cols = list(rows[0].keys()) if rows else []
    problems = [f"{path.name}: missing column '{c}'{suggest(c, cols)} (expected columns {', '.join(need)}; "
                f"optional {', '.join(c for c in RIG_LOG_COLUMNS if c not in need)})" for c in need if c not in cols]
    if problems:
        raise InputError(problems)
    want = [c for c in dict.fromkeys([*need, *RIG_LOG_COLUMNS]) if c in cols]
    data: dict[str, np.ndarray] = {}
    for c in want:
        vals = []
        for i, r in enumerate(rows):
            try:
                vals.append(float(r[c]))
            except (TypeError, ValueError):
                problems.append(f"{path.name}: row {i + 2}, column '{c}': {r[c]!r} is not a number")
                break
        data[c] = np.asarray(vals, float)
    if problems:
        raise InputError(problems)
    t = data["t_s"]
    dt = np.diff(t)
    if t.size < 10 or np.any(dt <= 0):
        raise InputError(f"{path.name}: t_s must be strictly increasing with at least 10 samples")
    if uniform and np.ptp(dt) > 1e-6 * np.mean(dt):
        raise InputError(f"{path.name}: t_s must be uniformly sampled (to 1e-6 of the step); steps range "
                         f"{float(np.min(dt)):.6g}-{float(np.max(dt)):.6g} s")
    return data


def write_rig_log(path: str | Path, columns: dict[str, Sequence[float]], *, comment: str = "",
                  digits: int = 9) -> Path:
    """Write a rig log (the columns of :data:`RIG_LOG_COLUMNS` present in ``columns``, in that order)."""
    path = Path(path)
    names = [c for c in RIG_LOG_COLUMNS if c in columns]
    arrays = [np.asarray(columns[c], float) for c in names]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        for line in comment.splitlines():
            fh.write(f"# {line}\n")
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*arrays, strict=True):
            w.writerow([f"{v:.{digits}g}" for v in row])
    return path


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return x
    c = np.cumsum(np.r_[0.0, x])
    out = np.empty_like(x)
    k = np.arange(x.size)
    lo = np.maximum(0, k - n + 1)
    out[:] = (c[k + 1] - c[lo]) / (k + 1 - lo)
    return out


def settling_time_smooth_s(t_s, e, *, band: float, smooth_s: float, t_start_s: float | None = None,
                           noise_fraction: float = 0.2) -> float:
    """Time after ``t_start_s`` from which the trailing ``smooth_s`` moving average of the error ``e`` stays
    within ``+-max(band, 3 sigma)`` (0 if always; NaN if still outside at the end), ``sigma`` the standard
    deviation of that average over the last ``noise_fraction`` of the window: the transient is over when the
    error has decayed into the band or into the noise-driven wander, whichever is wider (the average removes
    the sensor noise; the wander of the rig's torque noise is reported apart, not counted as a transient)."""
    t_s = np.asarray(t_s, float)
    e = np.asarray(e, float)
    t0 = float(t_s[0]) if t_start_s is None else float(t_start_s)
    k = t_s >= t0 - 1e-12
    t, a = t_s[k], e[k]
    if t.size < 2:
        return float("nan")
    n = max(1, int(round(smooth_s / float(t[1] - t[0]))))
    ma = _moving_average(a, n)
    tail = t >= t[-1] - noise_fraction * (t[-1] - t[0]) - 1e-12
    eff = max(float(band), 3.0 * float(np.std(ma[tail]))) if noise_fraction > 0 else float(band)
    m = np.abs(ma)
    out = m > eff
    if not np.any(out):
        return 0.0
    last = int(np.nonzero(out)[0][-1])
    if last == out.size - 1:
        return float("nan")
    return float(t[last + 1] - t0)


def loop_metrics(t_s, y: dict[str, np.ndarray], ref: dict[str, np.ndarray], u: np.ndarray, *,
                 limits: Sequence[tuple[float, float]], window_fraction: float, band: float, smooth_s: float,
                 t_planned_s: float | None = None, t_start_s: float | None = None) -> dict[str, float]:
    """Regulation metrics of one closed-loop run on the measured angles.

    Returns ``ss_error_<o>_rad`` (signed mean of ``y - r`` over the last ``window_fraction`` of the run),
    ``ss_error_max_rad`` (largest magnitude over the outputs), ``wander_<o>_rad`` (standard deviation over
    that window: noise-driven motion, not an offset), ``settling_time_s`` (largest over the outputs, see
    :func:`settling_time_smooth_s`), ``sat_fraction`` (samples with a voltage at a limit) and
    ``completed_fraction`` (run length over the planned length).
    """
    t_s = np.asarray(t_s, float)
    T = float(t_s[-1] - t_s[0])
    k = t_s >= t_s[-1] - window_fraction * T - 1e-12
    out: dict[str, float] = {}
    settle = []
    for o in y:
        e = np.asarray(y[o], float) - np.asarray(ref[o], float)
        out[f"ss_error_{o}_rad"] = float(np.mean(e[k]))
        out[f"wander_{o}_rad"] = float(np.std(e[k]))
        settle.append(settling_time_smooth_s(t_s, e, band=band, smooth_s=smooth_s, t_start_s=t_start_s))
    out["ss_error_max_rad"] = float(max(abs(out[f"ss_error_{o}_rad"]) for o in y))
    out["settling_time_s"] = float("nan") if any(np.isnan(s) for s in settle) else float(max(settle))
    u = np.asarray(u, float)
    at = np.zeros(u.shape[0], bool)
    for j, (lo, hi) in enumerate(limits):
        tol = 1e-6 * max(1.0, abs(hi - lo))
        at |= (u[:, j] <= lo + tol) | (u[:, j] >= hi - tol)
    out["sat_fraction"] = float(np.mean(at))
    out["completed_fraction"] = 1.0 if t_planned_s is None else float(min(1.0, (T + 1e-9) / t_planned_s))
    return out


def ref_steps_of(t_s, refs: dict[str, np.ndarray]) -> list[tuple[float, dict[str, float]]]:
    """Piecewise-constant references of a log as ``[(t_s, {name: value}), ...]`` (every change)."""
    t_s = np.asarray(t_s, float)
    steps: list[tuple[float, dict[str, float]]] = []
    names = list(refs)
    prev = None
    for k in range(t_s.size):
        cur = tuple(float(refs[n][k]) for n in names)
        if cur != prev:
            steps.append((float(t_s[k]), dict(zip(names, cur, strict=True))))
            prev = cur
    return steps
