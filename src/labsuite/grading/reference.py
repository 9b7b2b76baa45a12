"""Reference answers for one student's parameters (computed in the grader's process only, never written).

Every number comes from the layers that own it, so the grader has no design math of its own: the operating
point from the plant model (``PlantModel.operating_point``), the linear model from
``labsuite.control.design.linearize`` (CasADi Jacobians), the ranks and the unobservable/uncontrollable modes
from ``kalman_decomposition`` (orthogonal staircases on the balanced model), the numerically ambiguous modes
from the modal indices of ``analyze_structure``, ``K``/``P`` from ``lqr``, ``J`` from ``theoretical_cost``,
``L``/``S`` from ``kalman`` and the augmented plant of the delay task from ``augment``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla

from labsuite.control.design import (
    analyze_structure,
    augment,
    kalman,
    kalman_decomposition,
    linearize,
    lqr,
    theoretical_cost,
)

__all__ = ["Reference", "compute_reference", "AMBIGUOUS_BAND", "lyap_cost"]

#: Modal visibility band in which a mode's observability (controllability) is numerically ambiguous: below
#: the lower bound it is invisible up to roundoff, above the upper bound clearly visible. The index is the
#: design layer's modal index (``ModeInfo.modal_obsv`` = ``||C v|| / (||C|| ||v||)`` on the balanced model;
#: ``modal_ctrb`` likewise); such a mode (e.g. the twin rotor's stiff main-motor current mode at hover,
#: ~1e-11) is observable in exact arithmetic, but a rank test with a common tolerance may call it
#: unobservable, so the grader accepts both answers for it.
AMBIGUOUS_BAND = (1e-13, 1e-6)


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
    linear : LinearModel
        The design layer's linear model at the operating point.
    """

    parameters: Mapping[str, float]
    values: Mapping[str, Any]
    model: Any = field(repr=False)
    linear: Any = field(default=None, repr=False)

    def __getitem__(self, key: str):
        return self.values[key]


def lyap_cost(A: np.ndarray, B: np.ndarray, K: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray | None:
    """Cost matrix ``X`` of an arbitrary law ``u = -K x``: ``(A-BK)'X + X(A-BK) + Q + K'RK = 0``; None if unstable.

    ``J(K) = x0' X x0``; ``X = P`` (the Riccati solution of ``lqr``) exactly when ``K`` is the LQR gain. (This
    grades a *student's* gain; the design layer only designs the optimal one.)
    """
    Acl = A - B @ K
    if np.max(np.linalg.eigvals(Acl).real) >= 0:
        return None
    X = sla.solve_continuous_lyapunov(Acl.T, -(Q + K.T @ R @ K))
    return 0.5 * (X + X.T)


def _sorted(z) -> np.ndarray:
    return np.sort_complex(np.asarray(z, dtype=complex).ravel())


def compute_reference(spec, parameters: Mapping[str, float]) -> Reference:
    """Compute every reference quantity of ``spec`` for one student's ``parameters``.

    Raises
    ------
    DesignError
        If a design fails for the student's data (an assignment bug, not a student mistake).
    """
    model = spec.plant_model(parameters)
    op = model.operating_point(**spec.operating_point)
    lm = linearize(model, op)
    A, B, C, G = lm.A, lm.B, lm.C, lm.G
    kd = kalman_decomposition(lm, input_limits=model.input_limits)
    ev = kd.eigenvalues
    structure = analyze_structure(lm, input_limits=model.input_limits)
    lo, hi = AMBIGUOUS_BAND
    amb_o = [mm.eigenvalue for mm in structure.modes for _ in range(mm.multiplicity) if lo < mm.modal_obsv < hi]
    amb_c = [mm.eigenvalue for mm in structure.modes for _ in range(mm.multiplicity) if lo < mm.modal_ctrb < hi]
    ci = list(model.control_indices)
    v: dict[str, Any] = {"x0": op.x0, "u0": op.u0[ci], "u0_all": op.u0, "A": A, "B": B, "C": C, "G": G,
                         "ctrb_rank": kd.n_controllable, "obsv_rank": kd.n_observable,
                         "uncontrollable_modes": _sorted(np.concatenate([ev["nc_o"], ev["nc_no"]])),
                         "unobservable_modes": _sorted(np.concatenate([ev["c_no"], ev["nc_no"]])),
                         "ambiguous_unobservable_modes": _sorted(amb_o),
                         "ambiguous_uncontrollable_modes": _sorted(amb_c),
                         "op_residual": op.residual}
    d = spec.design
    dx0 = np.array([float(d.get("x0_offset", {}).get(s, 0.0)) for s in model.state_names])
    v["dx0"] = dx0
    if "Q" in d and "R" in d:
        design = lqr(A, B, d["Q"], d["R"], state_names=lm.state_names)
        v.update(K=design.K, P=design.P, cl_poles=np.asarray(design.poles), J=theoretical_cost(design.P, dx0))
    v["x0_offset_names"] = [s for s, e in zip(model.state_names, dx0, strict=True) if e != 0.0]
    if "W" in d and "V" in d:
        est = kalman(A, C, G, d["W"], d["V"], state_names=lm.state_names)
        v.update(L=est.L, S=est.P, est_poles=np.asarray(est.poles))
    v["A_hat"], v["B_hat"] = augment(A, B, C)
    return Reference(parameters=dict(parameters), values=v, model=model, linear=lm)
