"""The reference solution of an assignment for one student (instructor-only: tests, calibration).

``write_reference_submission`` writes the answers labsuite computes for that student's parameters and a
working controller (the guide's LQG with an exactly discretized Kalman observer, or the paper's delayed
PI law). It is never called by ``labsuite assignment make``: handouts never contain answers.
"""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path

import numpy as np

from labsuite.errors import DesignError
from labsuite.grading.reference import Reference, compute_reference
from labsuite.grading.variants import student_parameters

__all__ = ["reference_answers", "write_reference_submission", "solve_delay_lmi", "reference_delay_design"]


def solve_delay_lmi(A_hat: np.ndarray, B_hat: np.ndarray, *, sigma: float, h_s: float, eps: float = 1e-4) -> dict:
    """Proposition 1 of the paper with the smallest certified mu, on the augmented plant ``(A^, B^)``.

    Minimizes the condition-number bound ``kappa`` (``I <= Q0 <= kappa I``), hence ``mu = gamma kappa / sigma``
    of (16), with strictness margins ``eps``; the Theorem-1 certificate is ``P = Q0^-1``, ``Q = P Q1 P``. For
    the paper's data (sigma = 0.3, h = 0.01 s, gamma = 0.003) this gives kappa = 49.6, i.e. mu = 0.496,
    against the paper's reported mu = 0.49, and gains close to the printed K0. (The design layer's
    ``minimize_mu`` solves the same SDP from ``(A, B, C)``; :func:`reference_delay_design` uses it.)

    Returns
    -------
    dict
        ``K0``, ``K1``, ``P``, ``Q`` (arrays) and ``kappa``.
    """
    import cvxpy as cp

    nz, m = B_hat.shape
    Q0 = cp.Variable((nz, nz), symmetric=True)
    Q1 = cp.Variable((nz, nz), symmetric=True)
    Y0, Y1 = cp.Variable((m, nz)), cp.Variable((m, nz))
    kappa = cp.Variable()
    top = A_hat @ Q0 + B_hat @ Y0 + (A_hat @ Q0 + B_hat @ Y0).T + Q1 + 2 * sigma * Q0
    M = cp.bmat([[top, B_hat @ Y1], [(B_hat @ Y1).T, -math.exp(-2 * sigma * h_s) * Q1]])
    I = np.eye(nz)
    cons = [Q0 >> I, Q0 << kappa * I, Q1 >> eps * I, 0.5 * (M + M.T) << -eps * np.eye(2 * nz)]
    prob = cp.Problem(cp.Minimize(kappa), cons)
    prob.solve(solver=cp.CLARABEL)
    if prob.status not in (cp.OPTIMAL,):
        raise DesignError(f"delay LMI (Proposition 1): solver status '{prob.status}'")
    return _certificate_from(Q0.value, Q1.value, Y0.value, Y1.value, float(kappa.value))


def _certificate_from(Q0, Q1, Y0, Y1, kappa: float) -> dict:
    Q0 = 0.5 * (Q0 + Q0.T)
    P = np.linalg.inv(Q0)
    P = 0.5 * (P + P.T)
    Qc = P @ Q1 @ P
    return {"K0": Y0 @ P, "K1": Y1 @ P, "P": P, "Q": 0.5 * (Qc + Qc.T), "kappa": kappa}


def reference_delay_design(spec, ref) -> dict:
    """The smallest-mu design for a student: ``labsuite.control.design.minimize_mu`` when available (the
    design layer), else :func:`solve_delay_lmi`. Returns ``K0``, ``K1``, ``P``, ``Q``, ``kappa``."""
    d = spec.design
    try:
        from labsuite.control.design.delay_lmi import minimize_mu
    except ImportError:  # pragma: no cover - design layer not installed
        return solve_delay_lmi(ref["A_hat"], ref["B_hat"], sigma=d["sigma"], h_s=d["h_s"])
    r = minimize_mu(ref["A"], ref["B"], ref["C"], d["h_s"], d["sigma"])
    return _certificate_from(r.Q0, r.Q1, r.Y0, r.Y1, float(r.kappa))


def _modes(z: np.ndarray) -> list:
    return [float(v.real) if abs(v.imag) < 1e-12 else [float(v.real), float(v.imag)] for v in z]


def reference_answers(spec, ref: Reference) -> dict:
    """The answers table a perfect student submits (JSON-able)."""
    out: dict = {}
    for t in spec.tasks:
        if t.kind == "operating_point":
            out[t.id] = {"x0": ref["x0"].tolist(), "u0": ref["u0"].tolist()}
        elif t.kind == "matrix":
            q = t.option("quantity")
            out[t.id] = {q: ref[q].tolist()}
        elif t.kind == "ranks":
            out[t.id] = {"ctrb_rank": int(ref["ctrb_rank"]), "obsv_rank": int(ref["obsv_rank"]),
                         "unobservable_modes": _modes(ref["unobservable_modes"])}
        elif t.kind == "lqr":
            out[t.id] = {"K": ref["K"].tolist()}
        elif t.kind == "kalman":
            out[t.id] = {"L": ref["L"].tolist()}
        elif t.kind == "cost":
            out[t.id] = {"J": float(ref["J"])}
        elif t.kind == "delay_lmi":
            d = _delay(spec, ref)
            lam = np.linalg.eigvalsh(d["P"])
            mu = spec.design["gamma"] * lam[-1] / (spec.design["sigma"] * lam[0]) * 1.01
            out[t.id] = {k: d[k].tolist() for k in ("K0", "K1", "P", "Q")} | {"mu": float(mu)}
    return out


_DELAY_CACHE: dict = {}


def _delay(spec, ref):
    key = (spec.name, tuple(sorted(ref.parameters.items())))
    if key not in _DELAY_CACHE:
        _DELAY_CACHE[key] = reference_delay_design(spec, ref)
    return _DELAY_CACHE[key]


def _controller_source(spec, ref, task) -> str:
    m = ref.model
    if any(t.kind == "delay_lmi" for t in spec.tasks):
        d = _delay(spec, ref)
        data = {"K0": d["K0"].tolist(), "K1": d["K1"].tolist(), "h_s": spec.design["h_s"],
                "x0": ref["x0"].tolist(), "u0": ref["u0"].tolist(), "states": list(m.state_names),
                "outputs": list(m.output_names), "controls": [m.input_names[i] for i in m.control_indices]}
        template = "delay_controller.py.tmpl"
    else:
        data = {"A": ref["A"].tolist(), "B": ref["B"].tolist(), "C": ref["C"].tolist(), "K": ref["K"].tolist(),
                "L": ref["L"].tolist(), "x0": ref["x0"].tolist(), "u0": ref["u0"].tolist(),
                "states": list(m.state_names), "outputs": list(m.output_names),
                "controls": [m.input_names[i] for i in m.control_indices]}
        template = "lqg_controller.py.tmpl"
    text = (resources.files("labsuite.grading") / "data" / template).read_text(encoding="utf-8")
    return text.replace("__DATA__", json.dumps(data))


def write_reference_submission(spec, student_id: str, secret: bytes, out_dir: str | Path, *,
                               answers_format: str = "toml") -> Path:
    """Write the reference submission (answers + controller.py) of one student into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ref = compute_reference(spec, student_parameters(spec, student_id, secret))
    answers = {"student_id": student_id} | reference_answers(spec, ref)
    if answers_format == "json":
        (out / "answers.json").write_text(json.dumps(answers, indent=1), encoding="utf-8")
    else:
        (out / "answers.toml").write_text(to_toml(answers), encoding="utf-8")
    loops = [t for t in spec.tasks if t.kind == "closed_loop"]
    if loops:
        (out / "controller.py").write_text(_controller_source(spec, ref, loops[0]), encoding="utf-8")
    return out


def to_toml(answers: dict) -> str:
    """Minimal TOML writer for an answers table (top-level scalars, then one table per task)."""
    def val(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(float(v)) if isinstance(v, float) else str(v)
        return "[" + ", ".join(val(x) for x in v) + "]"

    lines = [f"{k} = {val(v)}" for k, v in answers.items() if not isinstance(v, dict)]
    for k, v in answers.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {val(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"
