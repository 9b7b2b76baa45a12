"""Linearization of a :class:`~labsuite.models.base.PlantModel` at an operating point (guide §3.2 item 5).

The matrices are the CasADi Jacobians of the model's ``f`` and ``h`` (never retyped). The same Jacobians
are also available as symbolic expressions in the parameters (:func:`symbolic_linearization`), as the guide
asks ("do not replace the constants by their values").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from labsuite.errors import InputError, suggest

__all__ = ["LinearModel", "linearize", "SymbolicLinearization", "symbolic_linearization"]

_MATRICES = ("A", "B", "G", "C", "D", "H")


@dataclass(frozen=True)
class LinearModel:
    """Named linear model ``dx' = A dx + B du + G w``, ``dy = C dx + D du + H w`` about ``(x0, u0)``.

    Parameters
    ----------
    A, B, G, C, D, H : ndarray
        Jacobians; ``B``/``D`` for the control inputs, ``G``/``H`` for the disturbance inputs.
    state_names, control_names, disturbance_names, output_names : tuple of str
        Row/column names in vector order.
    state_units, control_units, disturbance_units, output_units : tuple of str
        SI units of the corresponding variables.
    x0 : ndarray, shape (n,)
        Operating state.
    u0 : ndarray, shape (m_all,)
        All inputs at the operating point (controls then disturbances, model order).
    input_names : tuple of str
        Names of ``u0`` entries.
    label : str
        Description of the operating point.
    residual : float
        Infinity norm of ``f(x0, u0)`` (relative equilibria exclude the cyclic rate).
    plant : str
        Registry name of the plant.
    """

    A: np.ndarray
    B: np.ndarray
    G: np.ndarray
    C: np.ndarray
    D: np.ndarray
    H: np.ndarray
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    disturbance_names: tuple[str, ...]
    output_names: tuple[str, ...]
    state_units: tuple[str, ...]
    control_units: tuple[str, ...]
    disturbance_units: tuple[str, ...]
    output_units: tuple[str, ...]
    x0: np.ndarray
    u0: np.ndarray
    input_names: tuple[str, ...]
    label: str = ""
    residual: float = 0.0
    plant: str = ""
    meta: Mapping[str, object] = field(default_factory=dict)

    @property
    def n_states(self) -> int:
        """Number of states ``n``."""
        return self.A.shape[0]

    def names(self, matrix: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """Row and column names of ``matrix`` (``"A"``, ``"B"``, ...)."""
        rows = self.output_names if matrix in ("C", "D", "H") else self.state_names
        cols = {"A": self.state_names, "C": self.state_names, "B": self.control_names,
                "D": self.control_names, "G": self.disturbance_names, "H": self.disturbance_names}[matrix]
        return rows, cols

    def entry(self, matrix: str, row: str, col: str) -> float:
        """One entry by names, e.g. ``lm.entry("A", "dphi", "phi")``.

        Raises
        ------
        InputError
            Unknown matrix, row or column name (nearest name suggested).
        """
        if matrix not in _MATRICES:
            raise InputError(f"unknown matrix '{matrix}'{suggest(matrix, _MATRICES)}; expected one of "
                             f"{', '.join(_MATRICES)}")
        rows, cols = self.names(matrix)
        problems = []
        if row not in rows:
            problems.append(f"{matrix}: unknown row '{row}'{suggest(row, rows)}; expected one of {', '.join(rows)}")
        if col not in cols:
            problems.append(f"{matrix}: unknown column '{col}'{suggest(col, cols)}; expected one of "
                            f"{', '.join(cols)}")
        if problems:
            raise InputError(problems)
        return float(getattr(self, matrix)[rows.index(row), cols.index(col)])

    def state_index(self, name: str) -> int:
        """Index of state ``name`` (InputError with suggestion when unknown)."""
        if name not in self.state_names:
            raise InputError(f"unknown state '{name}'{suggest(name, self.state_names)}; expected one of "
                             f"{', '.join(self.state_names)}")
        return self.state_names.index(name)

    def to_dict(self) -> dict:
        """JSON-serializable dictionary with every matrix and its row/column names."""
        out: dict = {"plant": self.plant, "label": self.label, "residual": self.residual,
                     "x0": dict(zip(self.state_names, map(float, self.x0), strict=True)),
                     "u0": dict(zip(self.input_names, map(float, self.u0), strict=True)),
                     "matrices": {}}
        for k in _MATRICES:
            rows, cols = self.names(k)
            out["matrices"][k] = {"rows": list(rows), "cols": list(cols), "values": getattr(self, k).tolist()}
        return out


def _resolve_op(model, op, p):
    from labsuite.models.base import OperatingPoint

    if op is None:
        return model.default_operating_point()
    if isinstance(op, OperatingPoint):
        return op
    if isinstance(getattr(op, "op", None), OperatingPoint):  # a TrimResult
        return op.op
    if isinstance(op, Mapping):
        try:
            return model.operating_point(p, **op)
        except TypeError as exc:
            raise InputError(f"{model.name}: bad operating-point keywords {sorted(op)}: {exc}") from None
    raise InputError(f"op: expected an OperatingPoint, a mapping of operating-point keywords or None, "
                     f"got {type(op).__name__}")


def linearize(model, op=None, *, parameters: Mapping[str, float] | None = None) -> LinearModel:
    """Linearize ``model`` at an operating point from its CasADi Jacobians.

    Parameters
    ----------
    model : PlantModel
        The plant (``labsuite.models.get_plant(...)``).
    op : OperatingPoint, TrimResult or mapping, optional
        The point; a mapping is passed as keywords to ``model.operating_point`` (the plant's closed form, e.g.
        ``{"phi0_rad": 0.2, "dtheta0_rad_s": 0.5}``); a :class:`~labsuite.control.design.trim.TrimResult` (the
        numerical trim) is used as is; default ``model.default_operating_point()``.
    parameters : mapping, optional
        Parameter overrides in SI units for this linearization.

    Returns
    -------
    LinearModel

    Examples
    --------
    >>> from labsuite.models import get_plant
    >>> lm = linearize(get_plant("helicopter-3dof"))
    >>> round(lm.entry("B", "deps", "V_f"), 4)
    0.0807
    """
    p = model.p_vector(parameters) if parameters else model.p_nominal
    op = _resolve_op(model, op, p)
    x0 = np.asarray(op.x0, float).ravel()
    u0 = np.asarray(op.u0, float).ravel()
    problems = []
    if x0.shape != (len(model.states),):
        problems.append(f"op.x0: shape {x0.shape}, expected ({len(model.states)},) for states "
                        f"{', '.join(model.state_names)}")
    if u0.shape != (len(model.inputs),):
        problems.append(f"op.u0: shape {u0.shape}, expected ({len(model.inputs)},) for inputs "
                        f"{', '.join(model.input_names)}")
    if problems:
        raise InputError(problems)
    mats = model.linearize(x0, u0, p)
    ci, di = model.control_indices, model.disturbance_indices
    return LinearModel(
        A=mats["A"], B=mats["B"], G=mats["G"], C=mats["C"], D=mats["D"], H=mats["H"],
        state_names=model.state_names,
        control_names=tuple(model.inputs[i].name for i in ci),
        disturbance_names=tuple(model.inputs[i].name for i in di),
        output_names=model.output_names,
        state_units=tuple(v.unit for v in model.states),
        control_units=tuple(model.inputs[i].unit for i in ci),
        disturbance_units=tuple(model.inputs[i].unit for i in di),
        output_units=tuple(v.unit for v in model.outputs),
        x0=x0, u0=u0, input_names=model.input_names, label=op.label, residual=float(op.residual),
        plant=model.name,
    )


@dataclass(frozen=True)
class SymbolicLinearization:
    """Jacobian entries as expressions of the named states, inputs and parameters.

    Parameters
    ----------
    entries : dict
        ``{matrix: {(row, col): text}}`` for every structurally non-zero entry, in CasADi's infix syntax with
        the variables' own names (``K_phi``, ``w_phi``, ...). Evaluate at ``(x0, u0)`` to get
        :class:`LinearModel` values.
    latex : dict
        The same entries as LaTeX (symbols of the model's variable definitions).
    functions : dict
        ``{matrix: casadi.Function(x, u, p) -> matrix}`` of the expressions (for :meth:`evaluate`).
    """

    entries: Mapping[str, Mapping[tuple[str, str], str]]
    latex: Mapping[str, Mapping[tuple[str, str], str]]
    functions: Mapping[str, ca.Function] = field(default_factory=dict, repr=False)

    def evaluate(self, matrix: str, x0, u0, p) -> np.ndarray:
        """Evaluate one matrix's expressions at numeric states ``x0``, inputs ``u0`` and parameters ``p``."""
        return np.asarray(self.functions[matrix](x0, u0, p), dtype=float)

    def to_dict(self) -> dict:
        """JSON-serializable form ``{matrix: [{"row", "col", "expr", "latex"}]}``."""
        return {k: [{"row": r, "col": c, "expr": e, "latex": self.latex[k][(r, c)]}
                    for (r, c), e in v.items()] for k, v in self.entries.items()}


def _named_symbols(model):
    xs = [ca.SX.sym(n) for n in model.state_names]
    us = [ca.SX.sym(n) for n in model.input_names]
    ps = [ca.SX.sym(n) for n in model.parameter_names]
    return xs, us, ps


def symbolic_linearization(model, op=None, *, matrices: Sequence[str] = _MATRICES) -> SymbolicLinearization:
    """Symbolic Jacobians ``A = df/dx`` etc. as expressions in the parameters.

    Without ``op`` the entries are functions of the operating point ``(x0, u0)`` and of the parameters
    (the guide's "symbolic linearization"). With ``op`` the state and input values are substituted and
    constant-folded while the parameters stay symbolic (``cos(0) = 1`` etc.), which gives the short
    expressions a report prints; substituting the nominal parameters then gives :func:`linearize`'s numbers.

    Parameters
    ----------
    model : PlantModel
        The plant.
    op : OperatingPoint or mapping, optional
        Operating point (as for :func:`linearize`) whose states and inputs are substituted.
    matrices : sequence of str
        Which of ``A, B, G, C, D, H`` to produce.

    Returns
    -------
    SymbolicLinearization
    """
    from labsuite.control.design._latex import casadi_to_latex

    bad = [m for m in matrices if m not in _MATRICES]
    if bad:
        raise InputError([f"unknown matrix '{m}'{suggest(m, _MATRICES)}" for m in bad])
    xs, us, ps = _named_symbols(model)
    X, U, P = ca.vertcat(*xs), ca.vertcat(*us), ca.vertcat(*ps)
    f = ca.substitute(model.xdot_expr, ca.vertcat(model.x, model.u, model.p), ca.vertcat(X, U, P))
    h = ca.substitute(model.y_expr, ca.vertcat(model.x, model.u, model.p), ca.vertcat(X, U, P))
    if op is not None:
        point = _resolve_op(model, op, model.p_nominal)
        x0 = ca.DM(np.asarray(point.x0, float))
        u0 = ca.DM(np.asarray(point.u0, float))
    ci, di = list(model.control_indices), list(model.disturbance_indices)
    Uc = ca.vertcat(*[us[i] for i in ci])
    Ud = ca.vertcat(*[us[i] for i in di])
    jac = {"A": (f, X), "B": (f, Uc), "G": (f, Ud), "C": (h, X), "D": (h, Uc), "H": (h, Ud)}
    symbols = {v.name: (v.symbol or v.name) for v in (*model.states, *model.inputs)}
    symbols.update({q.name: (q.symbol or q.name) for q in model.parameters})
    row_names = {"A": model.state_names, "B": model.state_names, "G": model.state_names,
                 "C": model.output_names, "D": model.output_names, "H": model.output_names}
    col_names = {"A": model.state_names, "C": model.state_names,
                 "B": tuple(model.input_names[i] for i in ci), "D": tuple(model.input_names[i] for i in ci),
                 "G": tuple(model.input_names[i] for i in di), "H": tuple(model.input_names[i] for i in di)}
    entries: dict = {}
    latex: dict = {}
    functions: dict = {}
    for k in matrices:
        expr, wrt = jac[k]
        J = ca.jacobian(expr, wrt)
        if op is not None:
            # Re-evaluate the Jacobian with numeric (x0, u0): CasADi folds the constants.
            J = ca.Function("J", [X, U, P], [J])(x0, u0, P)
        functions[k] = ca.Function(f"jac_{k}", [X, U, P], [J])
        e_k, l_k = {}, {}
        for i, r in enumerate(row_names[k]):
            for j, c in enumerate(col_names[k]):
                el = J[i, j]
                if el.is_zero():
                    continue
                e_k[(r, c)] = str(el)
                l_k[(r, c)] = casadi_to_latex(el, symbols)
        entries[k], latex[k] = e_k, l_k
    return SymbolicLinearization(entries=entries, latex=latex, functions=functions)
