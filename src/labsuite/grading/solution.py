"""The reference solution of an assignment for one student (instructor-only: tests, calibration).

``write_reference_submission`` writes the answers labsuite computes for that student's parameters and a
working controller (the guide's LQG with an exactly discretized Kalman observer, or the paper's delayed
PI law). It is never called by ``labsuite assignment make``: handouts never contain answers.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np

from labsuite.control.design import discretize_observer, minimize_mu
from labsuite.grading.reference import Reference, compute_reference
from labsuite.grading.variants import student_parameters

__all__ = ["reference_answers", "write_reference_submission", "reference_delay_design"]


def reference_delay_design(spec, ref) -> dict:
    """The smallest-mu delayed-PI design for a student: ``labsuite.control.design.minimize_mu`` (Proposition 1
    of the paper minimizing the condition number ``kappa`` of ``Q0``, hence ``mu = gamma kappa / sigma`` of (16)).

    Returns
    -------
    dict
        ``K0``, ``K1`` (m x (n+p)), the Theorem-1 certificate ``P = Q0^-1``, ``Q = P Q1 P`` and ``kappa``.
    """
    d = spec.design
    r = minimize_mu(ref["A"], ref["B"], ref["C"], d["h_s"], d["sigma"])
    return {"K0": r.K0, "K1": r.K1, "P": r.stability.P, "Q": r.stability.Q, "kappa": float(r.kappa)}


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
        lm = ref.linear
        obs = discretize_observer(lm.A, lm.B, lm.C, lm.D, ref["L"], float(task.option("sample_time_s")))
        data = {"Ad": obs.Ad.tolist(), "Bu": obs.Bu.tolist(), "By": obs.By.tolist(), "C": ref["C"].tolist(),
                "K": ref["K"].tolist(), "x0": ref["x0"].tolist(), "u0": ref["u0"].tolist(),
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
