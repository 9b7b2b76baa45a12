"""Small helpers shared by the experiment kinds (tables of matrices, operating points, percentages)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from labsuite.errors import InputError

__all__ = ["matrix_rows", "pct_change", "twin_op_kwargs", "diag_matrix"]


def matrix_rows(M: np.ndarray, row_names: Sequence[str], col_names: Sequence[str], *, digits: int = 6
                ) -> list[tuple[Any, ...]]:
    """Rows ``(row_name, v_1, ..., v_n)`` of a named matrix (values rounded to ``digits`` significant)."""
    out = []
    for i, r in enumerate(row_names):
        out.append((r, *[float(f"{float(M[i, j]):.{digits}g}") for j in range(len(col_names))]))
    return out


def pct_change(new: float, ref: float) -> float:
    """``100 (new - ref) / |ref|`` in percent (NaN when ``ref`` is 0)."""
    return float(100.0 * (new - ref) / abs(ref)) if ref else float("nan")


def twin_op_kwargs(params: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """Operating-point keywords of the twin rotor from ``params`` (``phi0_rad``, ``theta0_rad``, ...)."""
    return {"phi0_rad": float(params[prefix + "phi0_rad"]), "theta0_rad": float(params[prefix + "theta0_rad"]),
            "dtheta0_rad_s": float(params[prefix + "dtheta0_rad_s"])}


def diag_matrix(name: str, values: Sequence[float], n: int) -> np.ndarray:
    """``diag(values)`` after checking the length and finiteness (InputError otherwise)."""
    v = np.asarray(values, dtype=float)
    problems = []
    if v.shape != (n,):
        problems.append(f"params.{name}: {len(v)} diagonal entries, expected {n}")
    elif not np.all(np.isfinite(v)) or np.any(v < 0):
        problems.append(f"params.{name}: entries must be finite and >= 0, got {v.tolist()}")
    if problems:
        raise InputError(problems)
    return np.diag(v)


def record_noise_convention(ctx, ctrl_dt_s: float) -> None:
    """Numbers ``noise.W_convention`` ("psd"), ``noise.V_convention`` ("variance"), ``noise.sample_time_s``.

    The simulations draw the process noise ``W`` as an intensity (per-sample variance ``W / Ts``) and the
    measurement noise ``V`` as a per-sample variance, as ``labsuite.control.blocks`` does.
    """
    from labsuite.control.recipe import V_KIND, W_KIND

    ctx.number("noise.W_convention", W_KIND)
    ctx.number("noise.V_convention", V_KIND)
    ctx.number("noise.sample_time_s", float(ctrl_dt_s))
