"""Numeric checks of a student's answers against the reference for that student's parameters.

Every check returns ``(score, lines)``; every malformed field (missing, wrong type, wrong shape, NaN) gives
a specific line and zero for the task. Tolerances are relative and scaled to the problem's conditioning:

* vectors: ``|s_i - r_i| <= rtol |r_i| + 1e-9 (1 + ||r||_inf)`` per entry;
* ``A``, ``B``, ``C``: compared entry by entry *in the balanced coordinates* of the reference ``A``
  (``labsuite.control.design.state_scaling``, the design layer's diagonal balancing; the stiff twin-rotor
  model spans 1e-3 .. 1e4), with an entry floor
  of ``1e-6`` times the balanced matrix's largest entry;
* gains are compared through invariants, not entries: the closed-loop eigenvalues (multiset match,
  ``|ds| <= eig_rtol max(|s|, 1e-6 rho(A))``) and the relative excess cost of the student's gain
  (``tr X(K) / tr P - 1`` with the Lyapunov cost matrix ``X(K)``; zero exactly at the optimum) or of the
  student's observer (``tr S(L) / tr S* - 1``);
* the delay LMI certificate is re-verified (Theorem 1 with the student's own gains and matrices, the LMI
  matrix built by the design layer's ``delay_lmi``) instead of being matched against a reference solution,
  which is not unique; the bound (16) is ``PracticalStability.mu_bound``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import scipy.linalg as sla

from labsuite.control.design import PracticalStability, state_scaling
from labsuite.control.design.delay_lmi import _lmi_matrix
from labsuite.grading.reference import Reference, lyap_cost

__all__ = ["FieldError", "read_matrix", "read_vector", "read_int", "read_number", "read_modes", "grade_numeric",
           "match_modes"]


class FieldError(Exception):
    """A malformed answer field (the message is the feedback line)."""


def _field(answers: Mapping[str, Any], name: str):
    if name not in answers:
        raise FieldError(f"missing field '{name}'")
    return answers[name]


def _short(value) -> str:
    """A bounded repr of an untrusted value (huge integers and deep nesting never raise)."""
    import reprlib

    r = reprlib.Repr()
    r.maxstring = r.maxother = r.maxlong = 40
    r.maxlevel = 2
    try:
        return r.repr(value)
    except (ValueError, RecursionError, OverflowError):
        return f"<{type(value).__name__}>"


def _detail(spec) -> bool:
    """Whether the feedback may give exact relative errors (``[assignment] feedback = "relative-error"``)."""
    return bool(getattr(spec, "reveal_expected", False)) or getattr(spec, "feedback", "band") == "relative-error"


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FieldError(f"{where}: expected a number, got {type(value).__name__} {_short(value)}")
    try:
        v = float(value)
    except OverflowError:
        raise FieldError(f"{where}: an integer of {value.bit_length()} bits is too large for a number") from None
    if not math.isfinite(v):
        raise FieldError(f"{where}: {v} is not a finite number")
    return v


def read_matrix(answers, name: str, shape: tuple[int, int]) -> np.ndarray:
    """A finite float matrix of ``shape`` from a list of rows (a 1x1 matrix may be a number)."""
    value = _field(answers, name)
    if isinstance(value, int | float) and not isinstance(value, bool) and shape == (1, 1):
        return np.array([[_number(value, name)]])
    if not isinstance(value, list) or not all(isinstance(r, list) for r in value):
        raise FieldError(f"'{name}': expected a list of {shape[0]} rows of {shape[1]} numbers")
    if len(value) != shape[0] or any(len(r) != shape[1] for r in value):
        got = f"{len(value)} rows of lengths {sorted({len(r) for r in value})}"
        raise FieldError(f"'{name}': wrong shape, expected {shape[0]} x {shape[1]}, got {got}")
    return np.array([[_number(v, f"{name}[{i}][{j}]") for j, v in enumerate(r)] for i, r in enumerate(value)])


def read_vector(answers, name: str, size: int) -> np.ndarray:
    """A finite float vector of length ``size``."""
    value = _field(answers, name)
    if not isinstance(value, list):
        raise FieldError(f"'{name}': expected a list of {size} numbers, got {type(value).__name__}")
    if len(value) != size:
        raise FieldError(f"'{name}': wrong length, expected {size} numbers, got {len(value)}")
    return np.array([_number(v, f"{name}[{i}]") for i, v in enumerate(value)])


def read_number(answers, name: str) -> float:
    """A finite number."""
    return _number(_field(answers, name), f"'{name}'")


def read_int(answers, name: str) -> int:
    """An integer (a float with an integral value is accepted)."""
    v = read_number(answers, name)
    if v != int(v):
        raise FieldError(f"'{name}': expected an integer, got {v}")
    return int(v)


def read_modes(answers, name: str) -> np.ndarray:
    """A list of eigenvalues: numbers or ``[re, im]`` pairs (a conjugate pair is two entries)."""
    value = _field(answers, name)
    if not isinstance(value, list):
        raise FieldError(f"'{name}': expected a list of eigenvalues (numbers or [re, im] pairs)")
    out = []
    for i, v in enumerate(value):
        if isinstance(v, list):
            if len(v) != 2:
                raise FieldError(f"{name}[{i}]: a complex eigenvalue is written [re, im], got {len(v)} numbers")
            out.append(complex(_number(v[0], f"{name}[{i}][0]"), _number(v[1], f"{name}[{i}][1]")))
        else:
            out.append(complex(_number(v, f"{name}[{i}]"), 0.0))
    return np.array(out, dtype=complex)


def match_modes(student: np.ndarray, ref: np.ndarray, *, rtol: float, scale: float, reveal: bool = True,
                detail: bool = True) -> tuple[bool, str]:
    """Multiset match of eigenvalues: greedy nearest pairing, ``|ds| <= rtol max(|r|, 1e-6 scale)``.

    With ``reveal = False`` the message names neither the expected eigenvalues nor their number; with
    ``detail = False`` also not the relative error of a wrong eigenvalue (only the tolerance band).
    """
    if len(student) != len(ref):
        return False, (f"{len(student)} eigenvalues given, {len(ref)} expected" if reveal
                       else f"the set of {len(student)} eigenvalues you gave is not the right one")
    left = list(student)
    worst = 0.0
    for r in sorted(ref, key=lambda z: -abs(z)):
        j = int(np.argmin([abs(s - r) for s in left]))
        err = abs(left[j] - r) / max(abs(r), 1e-6 * scale, 1e-300)
        worst = max(worst, err)
        if err > rtol:
            return False, (f"no eigenvalue within rtol {rtol:g} of {_fmt_c(r)} (nearest {_fmt_c(left[j])})" if reveal
                           else f"your eigenvalue {_fmt_c(left[j])} is off by {err:.2e} relative (rtol {rtol:g})"
                           if detail else f"your eigenvalue {_fmt_c(left[j])} is not within rtol {rtol:g} of an "
                           "expected one (check the model, the operating point and the closed-loop matrix)")
        left.pop(j)
    return True, f"eigenvalues match (worst relative difference {worst:.2e} <= {rtol:g})"


def _fmt_c(z: complex) -> str:
    return f"{z.real:.6g}" if abs(z.imag) < 1e-12 * max(1.0, abs(z)) else f"{z.real:.6g}{z.imag:+.6g}j"


def _compare_scaled(S: np.ndarray, R: np.ndarray, rows: Sequence[str], cols: Sequence[str], r_scale, c_scale,
                    rtol: float, what: str, reveal: bool = True, detail: bool = True) -> tuple[bool, str]:
    Sb = S / r_scale[:, None] * c_scale[None, :]
    Rb = R / r_scale[:, None] * c_scale[None, :]
    floor = 1e-6 * max(float(np.max(np.abs(Rb))), 1e-300)
    err = np.abs(Sb - Rb) / (np.abs(Rb) + floor)
    i, j = np.unravel_index(int(np.argmax(err)), err.shape)
    if err[i, j] > rtol:
        exp = f", expected {R[i, j]:.6g}" if reveal else ""
        how = f"relative error {err[i, j]:.2e} > rtol {rtol:g}" if detail or reveal else \
            f"outside the band: relative error > rtol {rtol:g}; check this entry's partial derivative"
        return False, f"{what}[{rows[i]}, {cols[j]}] = {S[i, j]:.6g}{exp} ({how}, in balanced coordinates)"
    return True, f"{what} matches (worst relative error {err[i, j]:.2e} <= {rtol:g}, balanced coordinates)"


def grade_numeric(task, answers: Mapping[str, Any] | None, ref: Reference, spec) -> tuple[float, list[str]]:
    """Grade one numeric task; returns ``(score, feedback lines)``; never raises on bad answers."""
    if answers is None:
        return 0.0, [f"no answers for task '{task.id}' (expected a table [{task.id}] in the answers file)"]
    if not isinstance(answers, dict):
        return 0.0, [f"[{task.id}] must be a table of fields, got {type(answers).__name__}"]
    try:
        return _GRADERS[task.kind](task, answers, ref, spec)
    except FieldError as exc:
        return 0.0, [f"{exc}; 0 points for this task"]
    except (np.linalg.LinAlgError, ValueError, OverflowError, FloatingPointError, ZeroDivisionError) as exc:
        return 0.0, [f"the answers could not be evaluated ({str(exc)[:200]}); 0 points for this task"]
    except (RecursionError, MemoryError, TypeError, KeyError, IndexError, AttributeError) as exc:
        # never a grader crash on a student's file: one specific line, zero for this task
        return 0.0, [f"the answers of this task could not be read ({type(exc).__name__}); check the format in "
                     "the assignment; 0 points for this task"]


def _op(task, ans, ref, spec):
    m = ref.model
    rtol = float(task.option("rtol", 1e-4))
    x0 = read_vector(ans, "x0", len(m.states))
    u0 = read_vector(ans, "u0", len(m.control_indices))
    lines, ok = [], True
    for what, s, r, names in (("x0", x0, ref["x0"], m.state_names),
                              ("u0", u0, ref["u0"], [m.input_names[i] for i in m.control_indices])):
        atol = 1e-9 * (1.0 + float(np.max(np.abs(r))))
        err = np.abs(s - r)
        bad = np.flatnonzero(err > rtol * np.abs(r) + atol)
        if bad.size:
            ok = False
            lines += [f"{what}.{names[i]} = {s[i]:.6g}" + (
                f", expected {r[i]:.6g}" if spec.reveal_expected else
                f", off by {err[i] / max(abs(r[i]), 1e-300):.2e} relative" if _detail(spec) else
                " is outside the band |yours - reference| <= rtol |reference| + atol") + f" (rtol {rtol:g})"
                for i in bad]
            if not _detail(spec):
                lines.append(f"check {what}: f(x0, u0) = 0 with your own parameters and the assignment's "
                             "operating-point conditions")
        else:
            lines.append(f"{what} matches (rtol {rtol:g})")
    u_all = ref["u0_all"].copy()
    u_all[list(m.control_indices)] = u0
    res = float(np.max(np.abs(m.eval_f(x0, u_all))))
    lines.append(f"residual max|f(x0, u0)| of your point with your parameters: {res:.3g}")
    return (task.points if ok else 0.0), lines


def _matrix(task, ans, ref, spec):
    m = ref.model
    q = task.option("quantity")
    rtol = float(task.option("rtol", 1e-3))
    R = ref[q]
    S = read_matrix(ans, q, R.shape)
    d = state_scaling(ref.linear)
    controls = [m.input_names[i] for i in m.control_indices]
    if q == "A":
        ok, line = _compare_scaled(S, R, m.state_names, m.state_names, d, d, rtol, "A", spec.reveal_expected,
                                   _detail(spec))
    elif q == "B":
        c = 1.0 / np.maximum(np.linalg.norm(R / d[:, None], axis=0), 1e-300)
        ok, line = _compare_scaled(S, R, m.state_names, controls, d, c, rtol, "B", spec.reveal_expected,
                                   _detail(spec))
    else:
        ok, line = _compare_scaled(S, R, m.output_names, m.state_names, np.ones(R.shape[0]), d, rtol, "C",
                                   spec.reveal_expected, _detail(spec))
    return (task.points if ok else 0.0), [line]


def _ranks(task, ans, ref, spec):
    rtol = float(task.option("rtol", 1e-3))
    rc, ro = read_int(ans, "ctrb_rank"), read_int(ans, "obsv_rank")
    modes = read_modes(ans, "unobservable_modes")
    part = task.points / 3.0
    score, lines = 0.0, []
    scale = float(np.max(np.abs(np.linalg.eigvals(ref["A"]))))
    amb_o, amb_c = ref["ambiguous_unobservable_modes"], ref["ambiguous_uncontrollable_modes"]
    for what, s, r, amb in (("ctrb_rank", rc, ref["ctrb_rank"], amb_c), ("obsv_rank", ro, ref["obsv_rank"], amb_o)):
        if r - len(amb) <= s <= r:
            score += part
            extra = (f" (accepted: {r - s} of the numerically ambiguous modes {', '.join(map(_fmt_c, amb))} "
                     f"counted as lost; the exact rank is {r})") if s != r else ""
            lines.append(f"{what} = {s}: correct{extra}")
        else:
            lines.append(f"{what} = {s}: " + (f"expected {r}" if spec.reveal_expected else "not correct")
                         + " (use a numerically sound rank: balance the model first; the Krylov matrix of this "
                         "stiff model is badly scaled)")
    ok, line = match_modes(modes, ref["unobservable_modes"], rtol=rtol, scale=scale, reveal=spec.reveal_expected,
                           detail=_detail(spec))
    if not ok and len(amb_o) and len(modes) > len(ref["unobservable_modes"]):
        # the certain modes plus some of the ambiguous ones
        for k in range(1, len(amb_o) + 1):
            for combo in _combinations(amb_o, k):
                ok2, line2 = match_modes(modes, np.concatenate([ref["unobservable_modes"], combo]), rtol=rtol,
                                         scale=scale, reveal=spec.reveal_expected, detail=_detail(spec))
                if ok2:
                    ok, line = True, line2 + " (includes a numerically ambiguous, very weakly observable mode)"
                    break
            if ok:
                break
    lines.append(f"unobservable_modes: {line}")
    if ok:
        score += part
    return score, lines


def _combinations(values, k):
    import itertools

    return (np.array(c) for c in itertools.combinations(list(values), k))


def _lqr(task, ans, ref, spec):
    A, B = ref["A"], ref["B"]
    rtol, eig_rtol = float(task.option("rtol", 1e-3)), float(task.option("eig_rtol", 1e-3))
    K = read_matrix(ans, "K", ref["K"].shape)
    Q, R = spec.design["Q"], spec.design["R"]
    X = lyap_cost(A, B, K, Q, R)
    if X is None:
        hint = " (with -K it is stable: the guide's convention is u = -K x)" if lyap_cost(A, B, -K, Q, R) is not None \
            else ""
        return 0.0, [f"A - B K is not stable{hint}; 0 points"]
    excess = float(np.trace(X) / np.trace(ref["P"]) - 1.0)
    ok_e, line_e = match_modes(np.linalg.eigvals(A - B @ K), ref["cl_poles"], rtol=eig_rtol,
                               scale=float(np.max(np.abs(np.linalg.eigvals(A)))), reveal=spec.reveal_expected,
                               detail=_detail(spec))
    ok_j = excess <= rtol
    value = f" = {excess:.2e}" if _detail(spec) else ""
    lines = [f"closed-loop eigenvalues of A - B K: {line_e}",
             f"excess cost of your K over the optimum: tr X(K) / tr P - 1{value} "
             f"({'<=' if ok_j else '>'} {rtol:g})" + ("" if ok_j or _detail(spec) else
                                                      "; check Q, R, the sign convention du = -K dx and the "
                                                      "Riccati equation")]
    ok_p = True
    if "P" in ans:  # optional: the Riccati solution, checked by its residual and its consistency with K
        P = read_matrix(ans, "P", A.shape)
        res = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + Q
        rel = float(np.linalg.norm(res) / max(1.0, np.linalg.norm(Q), np.linalg.norm(A.T @ P)))
        gap = float(np.linalg.norm(K - np.linalg.solve(R, B.T @ P)) / max(np.linalg.norm(K), 1e-300))
        ok_p = rel <= rtol and gap <= rtol
        lines.append(f"your P: relative Riccati residual {rel:.2e}, ||K - R^-1 B' P|| / ||K|| = {gap:.2e} "
                     f"({'both <=' if ok_p else 'must be <='} {rtol:g})")
    return (task.points if ok_e and ok_j and ok_p else 0.0), lines


def _kalman(task, ans, ref, spec):
    A, C, G = ref["A"], ref["C"], ref["G"]
    rtol, eig_rtol = float(task.option("rtol", 1e-3)), float(task.option("eig_rtol", 1e-3))
    L = read_matrix(ans, "L", ref["L"].shape)
    W, V = spec.design["W"], spec.design["V"]
    Ae = A - L @ C
    if np.max(np.linalg.eigvals(Ae).real) >= 0:
        return 0.0, ["A - L C is not stable: the estimation error diverges; 0 points"]
    S = sla.solve_continuous_lyapunov(Ae, -(G @ W @ G.T + L @ V @ L.T))
    excess = float(np.trace(S) / np.trace(ref["S"]) - 1.0)
    ok_e, line_e = match_modes(np.linalg.eigvals(Ae), ref["est_poles"], rtol=eig_rtol,
                               scale=float(np.max(np.abs(np.linalg.eigvals(A)))), reveal=spec.reveal_expected,
                               detail=_detail(spec))
    ok_j = excess <= rtol
    value = f" = {excess:.2e}" if _detail(spec) else ""
    return (task.points if ok_e and ok_j else 0.0), [
        f"observer eigenvalues of A - L C: {line_e}",
        f"excess error variance of your L: tr S(L) / tr S* - 1{value} ({'<=' if ok_j else '>'} {rtol:g})"
        + ("" if ok_j or _detail(spec) else "; check W, V (intensities), G and the filter Riccati equation")]


def _cost(task, ans, ref, spec):
    rtol = float(task.option("rtol", 1e-3))
    J = read_number(ans, "J")
    Jr = ref["J"]
    ok = abs(J - Jr) <= rtol * abs(Jr)
    exp = (f", expected {Jr:.6g}" if spec.reveal_expected else f", relative error {abs(J - Jr) / abs(Jr):.2e}"
           if _detail(spec) else f", {'within' if ok else 'outside'} the band |J - J_ref| <= rtol |J_ref|"
           + ("" if ok else "; check J = dx0' P dx0 with the task's x0_offset"))
    return (task.points if ok else 0.0), [f"J = {J:.6g}{exp} (rtol {rtol:g}): {'correct' if ok else 'wrong'}"]


def verify_delay_certificate(A_hat, B_hat, K0, K1, P, Q, *, sigma: float, h_s: float, eig_tol: float
                             ) -> tuple[bool, list[str]]:
    """Re-verify Theorem 1 for the closed loop ``z' = (A^ + B^K0) z + B^K1 z(t-h)``.

    Checks ``P > 0``, ``Q > 0`` and ``M(P, Q) + 2 sigma N(P) < 0`` with eigenvalue margins
    ``eig_tol * ||.||`` (the LMIs are strict; numerical solvers return a margin).
    """
    lines, ok = [], True
    mats = {}
    for name, M in (("P", P), ("Q", Q)):
        scale = max(float(np.max(np.abs(M))), 1e-300)
        if float(np.max(np.abs(M - M.T))) > 1e-8 * scale:
            return False, [f"{name} is not symmetric (max |{name} - {name}'| = {np.max(np.abs(M - M.T)):.3g})"]
        Ms = 0.5 * (M + M.T)
        lam = float(np.min(np.linalg.eigvalsh(Ms)))
        if lam <= eig_tol * scale:
            ok = False
            lines.append(f"{name} is not positive definite (smallest eigenvalue {lam:.3g})")
        mats[name] = Ms
    if not ok:
        return False, lines
    P, Q = mats["P"], mats["Q"]
    A0, A1 = A_hat + B_hat @ K0, B_hat @ K1
    # M(P, Q) + 2 sigma N(P) of Theorem 1 (eq. 7, 10, 11), symmetrized, as the design layer builds it for its
    # own numpy re-verification of theorem1 / minimize_mu
    M = _lmi_matrix(P @ A0, P @ A1, P, Q, sigma, h_s)
    lam = float(np.max(np.linalg.eigvalsh(M)))
    margin = eig_tol * float(np.linalg.norm(M, 2))
    if lam >= -margin:
        return False, [f"the LMI M(P, Q) + 2 sigma N(P) < 0 fails with your K0, K1: largest eigenvalue "
                       f"{lam:.3g} (must be < -{margin:.2g})"]
    return True, [f"certificate verified: largest eigenvalue of M(P, Q) + 2 sigma N(P) is {lam:.3g} < 0 "
                  f"(sigma = {sigma:g}, h = {h_s:g} s)"]


def _delay_lmi(task, ans, ref, spec):
    d = spec.design
    Ah, Bh = ref["A_hat"], ref["B_hat"]
    nz, m = Ah.shape[0], Bh.shape[1]
    K0, K1 = read_matrix(ans, "K0", (m, nz)), read_matrix(ans, "K1", (m, nz))
    P, Q = read_matrix(ans, "P", (nz, nz)), read_matrix(ans, "Q", (nz, nz))
    mu = read_number(ans, "mu")
    ok, lines = verify_delay_certificate(Ah, Bh, K0, K1, P, Q, sigma=d["sigma"], h_s=d["h_s"],
                                         eig_tol=float(task.option("eig_tol", 1e-9)))
    if not ok:
        return 0.0, [*lines, "mu cannot be credited without a valid certificate; 0 points"]
    score = 0.75 * task.points
    bound = PracticalStability(P=0.5 * (P + P.T), Q=0.5 * (Q + Q.T), sigma=d["sigma"], h_s=d["h_s"]).mu_bound(
        d["gamma"])
    mu_rtol = float(task.option("mu_rtol", 1e-3))
    mu_max = d.get("mu_max", math.inf)
    limit, why = mu_max, f"mu_max = {mu_max:g}"
    if task.option("mu_margin") is not None:
        from labsuite.grading.solution import reference_delay_design

        kappa = reference_delay_design(spec, ref)["kappa"]
        mu_opt = d["gamma"] * kappa / d["sigma"]
        margin = float(task.option("mu_margin"))
        if (1 + margin) * mu_opt < limit:
            limit, why = (1 + margin) * mu_opt, f"(1 + {margin:g}) x the smallest certifiable mu* = {mu_opt:.4g}"
    if mu < bound * (1 - mu_rtol):
        lines.append(f"mu = {mu:.6g} is below the bound gamma lmax(P) / (sigma lmin(P)) = {bound:.6g} of (16)")
    elif mu > limit:
        lines.append(f"mu = {mu:.6g} is valid (bound {bound:.6g}) but exceeds {why}")
    else:
        score = task.points
        lines.append(f"mu = {mu:.6g} >= bound {bound:.6g} of (16) and <= {why}: correct")
    return score, lines


_GRADERS = {"operating_point": _op, "matrix": _matrix, "ranks": _ranks, "lqr": _lqr, "kalman": _kalman,
            "cost": _cost, "delay_lmi": _delay_lmi}
