"""Input validation shared by the design routines (every problem is collected before raising)."""

from __future__ import annotations

import numpy as np

from labsuite.errors import InputError

#: Relative tolerance of the symmetry test ``||M - M'|| <= SYM_RTOL * max(1, ||M||)``.
SYM_RTOL = 1e-9
#: Relative tolerance of the semidefiniteness test ``lambda_min >= -PSD_RTOL * max(1, ||M||)``.
PSD_RTOL = 1e-10


def as_matrix(problems: list[str], name: str, value, *, rows: int | None = None,
              cols: int | None = None) -> np.ndarray | None:
    """Convert ``value`` to a finite 2-D float array; append problems and return None when it is not.

    A 1-D input becomes a column when ``cols == 1``, a row when ``rows == 1``, else a diagonal is *not*
    assumed (the caller must pass a matrix). A scalar is a 1x1 matrix.
    """
    try:
        M = np.array(value, dtype=float)
    except (TypeError, ValueError):
        problems.append(f"{name}: cannot be converted to a float matrix (got {type(value).__name__})")
        return None
    if M.ndim == 0:
        M = M.reshape(1, 1)
    elif M.ndim == 1:
        if cols == 1:
            M = M.reshape(-1, 1)
        elif rows == 1:
            M = M.reshape(1, -1)
        elif M.size == 1:
            M = M.reshape(1, 1)
        else:
            problems.append(f"{name}: expected a 2-D matrix, got a 1-D array of length {M.size}")
            return None
    if M.ndim != 2:
        problems.append(f"{name}: expected a 2-D matrix, got an array with {M.ndim} dimensions")
        return None
    bad = False
    if rows is not None and M.shape[0] != rows:
        bad = True
    if cols is not None and M.shape[1] != cols:
        bad = True
    if bad:
        want = f"({rows if rows is not None else '*'}, {cols if cols is not None else '*'})"
        problems.append(f"{name}: shape {M.shape}, expected {want}")
        return None
    if not np.all(np.isfinite(M)):
        problems.append(f"{name}: contains NaN or infinite entries")
        return None
    return M


def check_square(problems: list[str], name: str, M: np.ndarray | None) -> np.ndarray | None:
    """Append a problem when ``M`` is not square."""
    if M is not None and M.shape[0] != M.shape[1]:
        problems.append(f"{name}: shape {M.shape}, expected a square matrix")
        return None
    return M


def check_symmetric_definite(problems: list[str], name: str, M: np.ndarray | None, *, strict: bool
                             ) -> np.ndarray | None:
    """Check symmetry and positive (semi)definiteness; returns the symmetrized matrix.

    Tolerances: :data:`SYM_RTOL` for symmetry, :data:`PSD_RTOL` (relative to the largest entry) for
    ``>= 0``; ``> 0`` requires ``lambda_min > PSD_RTOL * max(1, ||M||)``.
    """
    if M is None:
        return None
    if M.shape[0] != M.shape[1]:
        problems.append(f"{name}: shape {M.shape}, expected a square symmetric matrix")
        return None
    scale = max(1.0, float(np.max(np.abs(M)))) if M.size else 1.0
    asym = float(np.max(np.abs(M - M.T))) if M.size else 0.0
    if asym > SYM_RTOL * scale:
        problems.append(f"{name}: not symmetric (max |{name} - {name}'| = {asym:.3g})")
        return None
    S = 0.5 * (M + M.T)
    lam = float(np.min(np.linalg.eigvalsh(S))) if S.size else 0.0
    if strict and lam <= PSD_RTOL * scale:
        problems.append(f"{name}: must be positive definite ({name} > 0), smallest eigenvalue {lam:.3g}")
    elif not strict and lam < -PSD_RTOL * scale:
        problems.append(f"{name}: must be positive semidefinite ({name} >= 0), smallest eigenvalue {lam:.3g}")
    return S


def raise_if(problems: list[str]) -> None:
    """Raise :class:`InputError` listing every problem, if any."""
    if problems:
        raise InputError(problems)


def pbh_defects(A: np.ndarray, B: np.ndarray, *, rtol: float = 1e-9, only_unstable: bool = False,
                stable_rtol: float = 1e-9) -> list[tuple[complex, float]]:
    """Eigenvalues of ``A`` failing the PBH test ``rank [A - lambda I, B] = n``.

    The test is done on a diagonally balanced pair (scipy's ``matrix_balance`` of ``A``, the same similarity
    applied to ``B``, then each column of ``B`` normalized), with the rank decided by
    ``sigma_min([A - lambda I, B]) <= rtol * ||[A, B]||``.

    Returns
    -------
    list of (eigenvalue, relative sigma_min)
        With ``only_unstable`` only the eigenvalues with ``Re >= -stable_rtol * max(1, |lambda|)`` are tested
        (marginal modes such as an integrator computed as -1e-17 count as not stable).
    """
    from scipy.linalg import matrix_balance

    n = A.shape[0]
    if n == 0:
        return []
    Ab, T = matrix_balance(A, permute=False, separate=True)
    d = T[0]
    Bb = B / d[:, None]
    norms = np.linalg.norm(Bb, axis=0)
    norms[norms == 0] = 1.0
    Bb = Bb / norms
    scale = max(np.linalg.norm(np.hstack([Ab, Bb]), 2), 1e-300)
    out = []
    for lam in np.linalg.eigvals(Ab):
        if only_unstable and lam.real < -stable_rtol * max(1.0, abs(lam)):
            continue
        M = np.hstack([Ab - lam * np.eye(n), Bb.astype(complex)])
        smin = float(np.linalg.svd(M, compute_uv=False)[-1]) / scale
        if smin <= rtol:
            out.append((complex(lam), smin))
    return out


def imaginary_axis_defects(A: np.ndarray, M: np.ndarray, *, rtol: float = 1e-9,
                           axis_rtol: float = 1e-9) -> list[tuple[complex, np.ndarray]]:
    """Eigenvalues of ``A`` on the imaginary axis that the rows of ``M`` do not see (PBH on ``[A - lambda I; M]``).

    Used for the Riccati existence conditions: LQR needs ``(Q^1/2, A)`` and the Kalman filter ``(A, G W^1/2)``
    (dual) without such modes. Returns ``(eigenvalue, |null direction|)`` pairs (the direction names the states).
    """
    n = A.shape[0]
    out = []
    if n == 0:
        return out
    scale = max(np.linalg.norm(np.vstack([A, M]), 2), 1e-300)
    seen: list[complex] = []
    for lam in np.linalg.eigvals(A):
        if abs(lam.real) > axis_rtol * max(1.0, abs(lam)):
            continue
        if any(abs(lam - z) <= 1e-8 * max(1.0, abs(lam)) for z in seen):
            continue
        seen.append(complex(lam))
        Mo = np.vstack([A - lam * np.eye(n), M.astype(complex)])
        _, s, vh = np.linalg.svd(Mo)
        if s[-1] / scale <= rtol:
            out.append((complex(lam), np.abs(vh[-1])))
    return out


def psd_sqrt(M: np.ndarray) -> np.ndarray:
    """Symmetric square root of a positive semidefinite matrix (negative round-off eigenvalues clipped)."""
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T


def describe_modes(defects: list[tuple[complex, np.ndarray]], state_names=None) -> str:
    """``"0+0j (x1), ..."``: eigenvalues with the states carrying >= 30 % of the largest null-direction entry."""
    parts = []
    for z, v in defects:
        names = state_names if state_names is not None else [f"x[{i}]" for i in range(v.size)]
        big = [names[i] for i in np.argsort(-v) if v[i] >= 0.3 * v.max()]
        parts.append(f"{z.real:.4g}{z.imag:+.4g}j (states {', '.join(big)})")
    return ", ".join(parts)
