"""Operating points: solve ``f(x0, u0) = 0`` numerically (guide §3.2 item 4), equilibria and relative equilibria.

Independent of the plants' closed-form ``operating_point`` (used by the tests as the second way): the
unknowns are the states not prescribed plus the control inputs, solved by a Gauss-Newton/trust-region
least-squares iteration on the CasADi Jacobian from the model's default operating point.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.optimize import least_squares

from labsuite.errors import DesignError, InputError, suggest
from labsuite.models.base import OperatingPoint

__all__ = ["TrimResult", "trim", "trim_point", "TRIM_KEYWORDS"]

#: Plant -> operating-point keyword -> (state name, kind); kind "position" or "rate".
TRIM_KEYWORDS: dict[str, dict[str, str]] = {
    "twin-rotor": {"phi0_rad": "phi", "theta0_rad": "theta", "dtheta0_rad_s": "dtheta", "dphi0_rad_s": "dphi"},
    "helicopter-3dof": {"eps0_rad": "eps", "phi0_rad": "phi", "psi0_rad": "psi", "dpsi0_rad_s": "dpsi",
                        "deps0_rad_s": "deps", "dphi0_rad_s": "dphi"},
}

#: Cyclic coordinate of each plant (its rate may be non-zero at a relative equilibrium).
CYCLIC: dict[str, tuple[str, str]] = {"twin-rotor": ("theta", "dtheta"), "helicopter-3dof": ("psi", "dpsi")}


@dataclass(frozen=True)
class TrimResult:
    """A solved (relative) equilibrium.

    Parameters
    ----------
    op : OperatingPoint
        The point (``x0``, ``u0`` in model order, ``residual`` = infinity norm of the equations solved).
    fixed : dict
        Prescribed state values.
    free_names : tuple of str
        Unknowns solved for (states and control inputs).
    excluded_rows : tuple of str
        State-derivative rows not required to vanish (the cyclic coordinate of a relative equilibrium).
    residual : float
        Infinity norm of the solved equations, in state-derivative units.
    jacobian_rank : int
        Numerical rank of the equations' Jacobian w.r.t. the unknowns at the solution (rtol 1e-10 on the
        column-scaled matrix); smaller than the number of unknowns means a non-isolated family.
    limit_violations : tuple of str
        Inputs outside the plant's ``input_limits`` (the point exists but the actuator cannot hold it).
    nfev : int
        Residual evaluations used.
    """

    op: OperatingPoint
    fixed: Mapping[str, float]
    free_names: tuple[str, ...]
    excluded_rows: tuple[str, ...]
    residual: float
    jacobian_rank: int
    limit_violations: tuple[str, ...]
    nfev: int

    def to_dict(self, model) -> dict:
        """JSON-serializable form (needs the model for names)."""
        return {"label": self.op.label, "residual": self.residual,
                "x0": dict(zip(model.state_names, map(float, self.op.x0), strict=True)),
                "u0": dict(zip(model.input_names, map(float, self.op.u0), strict=True)),
                "free": list(self.free_names), "excluded_rows": list(self.excluded_rows),
                "jacobian_rank": self.jacobian_rank, "limit_violations": list(self.limit_violations)}


def trim(model, *, fixed: Mapping[str, float], excluded_rows: Sequence[str] = (),
         x_guess=None, u_guess=None, tol: float = 1e-9, label: str = "",
         max_limit_factor: float = 100.0) -> TrimResult:
    """Solve ``f(x0, u0) = 0`` for the states not in ``fixed`` and the control inputs.

    Parameters
    ----------
    model : PlantModel
        The plant.
    fixed : mapping
        State name -> prescribed value (SI units).
    excluded_rows : sequence of str
        State names whose derivative row is not required to vanish (e.g. ``("theta",)`` for a steady yaw
        rate: ``theta' = dtheta0``).
    x_guess, u_guess : array_like, optional
        Start of the iteration (default: the model's default operating point).
    tol : float
        Accepted infinity norm of the residual (state-derivative units).
    label : str
        Label of the resulting point.
    max_limit_factor : float
        A solution needing an input beyond ``max_limit_factor`` times its limit is reported as no (physical)
        equilibrium, e.g. a tail rotor without lever arm at ``phi0 = pi/2`` balanced by ``1e8 V``.

    Returns
    -------
    TrimResult

    Raises
    ------
    InputError
        Unknown state names.
    DesignError
        No solution: the residual stays above ``tol``; the message names the rows that cannot be
        balanced and whether they depend on the unknowns at all.
    """
    names = model.state_names
    problems = [f"fixed: unknown state '{k}'{suggest(k, names)}" for k in fixed if k not in names]
    problems += [f"excluded_rows: unknown state '{k}'{suggest(k, names)}" for k in excluded_rows if k not in names]
    if problems:
        raise InputError(problems)
    op0 = model.default_operating_point()
    x = np.array(op0.x0 if x_guess is None else x_guess, float)
    u = np.array(op0.u0 if u_guess is None else u_guess, float)
    for k, v in fixed.items():
        x[names.index(k)] = float(v)
    u[list(model.disturbance_indices)] = 0.0
    free_x = [i for i, n in enumerate(names) if n not in fixed]
    free_u = list(model.control_indices)
    rows = [i for i, n in enumerate(names) if n not in excluded_rows]
    free_names = tuple(names[i] for i in free_x) + tuple(model.input_names[i] for i in free_u)
    p = model.p_nominal
    A_fun = model.jac_f

    def unpack(z):
        xx, uu = x.copy(), u.copy()
        xx[free_x] = z[:len(free_x)]
        uu[free_u] = z[len(free_x):]
        return xx, uu

    def res(z):
        xx, uu = unpack(z)
        return model.eval_f(xx, uu, p)[rows]

    def jac(z):
        xx, uu = unpack(z)
        A, B = (np.asarray(m, float) for m in A_fun(xx, uu, p))
        return np.hstack([A[np.ix_(rows, free_x)], B[np.ix_(rows, free_u)]])

    z0 = np.concatenate([x[free_x], u[free_u]])
    sol = least_squares(res, z0, jac=jac, method="trf", x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15,
                        max_nfev=500)
    xs, us = unpack(sol.x)
    r = res(sol.x)
    resid = float(np.max(np.abs(r))) if r.size else 0.0
    J = jac(sol.x)
    cn = np.linalg.norm(J, axis=0)
    cn[cn == 0] = 1.0
    sv = np.linalg.svd(J / cn, compute_uv=False)
    rank = int(np.sum(sv > 1e-10 * (sv[0] if sv.size else 1.0)))
    if not np.isfinite(resid) or resid > tol:
        bad = [names[rows[i]] for i in np.flatnonzero(np.abs(r) > tol)]
        dead = [names[rows[i]] for i in np.flatnonzero(np.abs(r) > tol) if np.allclose(J[i], 0.0, atol=1e-14)]
        why = (f"; the row(s) {', '.join(dead)}' do not depend on the free variables at the best point "
               "(no actuator or state can balance them)" if dead else
               f"; the Jacobian w.r.t. the {len(free_names)} unknowns has rank {rank}")
        raise DesignError(f"{model.name}: no equilibrium with {dict(fixed)}: the residual of "
                          f"{', '.join(r_ + chr(39) for r_ in bad)} stays at {resid:.3g} (> tol {tol:g}) after "
                          f"{sol.nfev} evaluations{why}")
    viol, absurd = [], []
    for i in free_u:
        nm = model.input_names[i]
        lo, hi = model.input_limits.get(nm, (-np.inf, np.inf))
        if not lo <= us[i] <= hi:
            viol.append(f"{nm} = {us[i]:.4g} {model.inputs[i].unit} outside [{lo:g}, {hi:g}]")
            if abs(us[i]) > max_limit_factor * max(abs(lo), abs(hi)):
                absurd.append(viol[-1])
    if absurd:
        raise DesignError(f"{model.name}: no physical equilibrium with {dict(fixed)}: it needs "
                          f"{'; '.join(absurd)} (more than {max_limit_factor:g} times the limit); the balance "
                          f"is nearly singular (Jacobian rank {rank} of {len(free_names)} unknowns)")
    if not label:
        label = ", ".join(f"{k} = {v:g}" for k, v in fixed.items())
    return TrimResult(op=OperatingPoint(xs, us, label, resid), fixed=dict(fixed), free_names=free_names,
                      excluded_rows=tuple(excluded_rows), residual=resid, jacobian_rank=rank,
                      limit_violations=tuple(viol), nfev=int(sol.nfev))


def trim_point(model, **kwargs: float) -> TrimResult:
    """Trim with the plant's operating-point keywords (same names as ``model.operating_point``).

    Twin Rotor: ``phi0_rad``, ``theta0_rad``, ``dtheta0_rad_s`` (steady yaw rate: relative equilibrium);
    helicopter: ``eps0_rad``, ``phi0_rad``, ``psi0_rad``, ``dpsi0_rad_s`` (steady travel rate). Positions not
    given are 0 for the angles and rates, except that free motor states are solved for.

    Parameters
    ----------
    model : PlantModel
        The plant.
    **kwargs : float
        Operating-point keywords (rad, rad/s) from :data:`TRIM_KEYWORDS`.

    Returns
    -------
    TrimResult

    Raises
    ------
    InputError
        Unknown keyword (nearest suggested), a value that is not finite or lies outside the plant's
        ``operating_ranges`` (e.g. an inverted Twin Rotor beam at ``phi0_rad = 3``).
    DesignError
        No equilibrium (see :func:`trim`).
    """
    table = TRIM_KEYWORDS.get(model.name)
    if table is None:
        raise InputError(f"trim_point: no operating-point keywords known for plant '{model.name}'")
    bad = [f"trim_point: unknown keyword '{k}'{suggest(k, table)}; expected one of {', '.join(table)}"
           for k in kwargs if k not in table]
    bad += model.operating_point_problems(kwargs)  # finite, inside the rig's physical range
    if bad:
        raise InputError(bad)
    mech = [n for n in model.state_names if n in set(table.values())
            or n in {"phi", "dphi", "theta", "dtheta", "eps", "psi", "deps", "dpsi"}]
    fixed = {n: 0.0 for n in mech}
    for k, v in kwargs.items():
        fixed[table[k]] = float(v)
    cyc, rate = CYCLIC[model.name]
    excluded = (cyc,) if fixed.get(rate, 0.0) != 0.0 else ()
    for kin, der in (("phi", "dphi"), ("eps", "deps")):
        if fixed.get(der, 0.0) != 0.0 and kin in fixed:
            raise InputError(f"trim_point: a non-zero rate {der} = {fixed[der]} cannot be an equilibrium "
                             f"({kin} is not a cyclic coordinate)")
    parts = [f"{k} = {v:g}" for k, v in kwargs.items()] or ["default"]
    label = ", ".join(parts) + (" (relative equilibrium)" if excluded else "")
    return trim(model, fixed=fixed, excluded_rows=excluded, label=label)


def _casadi_ok() -> bool:  # pragma: no cover - import guard for type checkers
    return ca is not None
