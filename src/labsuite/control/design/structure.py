"""Controllability and observability analysis that stays meaningful for stiff, badly scaled models.

The guide's Kalman rank tests on ``[B AB ... A^(n-1)B]`` and ``[C; CA; ...]`` are computed with their
tolerance stated, *and* the tests that remain valid when the entries span many orders of magnitude (the
Twin Rotor's electrical poles near -9300 rad/s make ``A^7`` about 1e28 times larger than ``A^0``):

* the PBH test ``rank [A - lambda I, B] = n`` per distinct eigenvalue, on a diagonally balanced model with
  inputs normalized by their limits (a similarity: the answer is exact in exact arithmetic, and the
  scaling keeps the smallest singular value interpretable);
* modal controllability/observability indices ``|w_i' B| / (||w_i|| ||B||)`` and ``||C v_i|| / (||C|| ||v_i||)``
  (cosines of the angle between a mode and the input/output spaces), with the states that participate in
  each mode named;
* shifted (discounted) Gramians of ``A - alpha I`` (marginal modes such as the yaw integrator have no
  infinite-horizon Gramian), their condition numbers, and the Hankel singular values of the scaled,
  balanced model;
* stabilizability and detectability (PBH restricted to modes with real part >= 0).

:func:`analyze_structure` returns a :class:`StructureReport` whose ``notes`` say where the tests disagree
and why. :func:`sweep_structure` iterates operating points in position and velocity (guide §3.2 item 5)
and ranks them by the indicators.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from labsuite.control.design.linear import LinearModel, linearize
from labsuite.errors import DesignError, InputError

__all__ = ["ModeInfo", "RankTest", "Note", "StructureReport", "analyze_structure", "state_scaling",
           "SweepResult", "sweep_structure"]

#: PBH decision threshold: sigma_min([A - lambda I, B]) <= PBH_RTOL * ||[A, B]|| on the scaled model.
PBH_RTOL = 1e-9
#: A modal index below this is reported as (numerically) uncontrollable / unobservable.
MODAL_TOL = 1e-9
#: Two eigenvalues closer than this (relative to max(1, |lambda|)) are treated as one (PBH per distinct value);
#: :data:`CLUSTER_RTOL_DEFECTIVE` when the eigenvector matrix is singular (Jordan blocks split by ~sqrt(eps)).
CLUSTER_RTOL = 1e-10
CLUSTER_RTOL_DEFECTIVE = 1e-6


@dataclass(frozen=True)
class ModeInfo:
    """One eigenvalue of ``A`` with its controllability/observability indicators.

    Parameters
    ----------
    eigenvalue : complex
        In rad/s.
    multiplicity : int
        Algebraic multiplicity of the cluster.
    states : tuple of str
        States participating most (participation factors, together >= 80 %).
    pbh_ctrb, pbh_obsv : float
        ``sigma_min([A - lambda I, B]) / ||[A, B]||`` and ``sigma_min([A - lambda I; C]) / ||[A; C]||`` on the
        scaled model (0 means exactly rank deficient).
    modal_ctrb, modal_obsv : float
        Modal indices in [0, 1] (NaN for a defective eigenvalue, where eigenvectors are not defined).
    controllable, observable : bool
        PBH verdicts with :data:`PBH_RTOL` (and the modal index above :data:`MODAL_TOL` when defined).
    ctrb_by_input : dict
        Control input name -> modal index from that input alone.
    structural_ctrb, structural_obsv : bool
        Whether the mode's dominant state is reached by some input / reaches some output through the
        sparsity graph of ``(A, B, C)`` at this point (False = exactly decoupled, not a numerical effect).
    """

    eigenvalue: complex
    multiplicity: int
    states: tuple[str, ...]
    pbh_ctrb: float
    pbh_obsv: float
    modal_ctrb: float
    modal_obsv: float
    controllable: bool
    observable: bool
    ctrb_by_input: Mapping[str, float] = field(default_factory=dict)
    structural_ctrb: bool = True
    structural_obsv: bool = True

    @property
    def stable(self) -> bool:
        """Whether ``Re lambda < -1e-9 max(1, |lambda|)`` (a numerically marginal mode is not stable)."""
        return self.eigenvalue.real < -1e-9 * max(1.0, abs(self.eigenvalue))

    def to_dict(self) -> dict:
        """JSON-serializable form."""
        return {"eigenvalue": [self.eigenvalue.real, self.eigenvalue.imag], "multiplicity": self.multiplicity,
                "states": list(self.states), "pbh_ctrb": self.pbh_ctrb, "pbh_obsv": self.pbh_obsv,
                "modal_ctrb": None if np.isnan(self.modal_ctrb) else self.modal_ctrb,
                "modal_obsv": None if np.isnan(self.modal_obsv) else self.modal_obsv,
                "controllable": self.controllable, "observable": self.observable,
                "structural_ctrb": self.structural_ctrb, "structural_obsv": self.structural_obsv,
                "ctrb_by_input": {k: (None if np.isnan(v) else v) for k, v in self.ctrb_by_input.items()}}


@dataclass(frozen=True)
class RankTest:
    """A Kalman rank test (guide §2.1/§2.2).

    Parameters
    ----------
    rank : int
        Numerical rank with ``tol``.
    n : int
        Number of states (full rank).
    tol : float
        ``max(shape) * eps * sigma_max`` (MATLAB ``rank`` default).
    singular_values : ndarray
        All singular values.
    condition : float
        ``sigma_max / sigma_min`` (inf when sigma_min = 0).
    """

    rank: int
    n: int
    tol: float
    singular_values: np.ndarray
    condition: float

    @property
    def full(self) -> bool:
        """Whether the rank is ``n``."""
        return self.rank == self.n

    def to_dict(self) -> dict:
        """JSON-serializable form."""
        return {"rank": self.rank, "n": self.n, "tol": self.tol, "condition": _finite(self.condition),
                "singular_values": self.singular_values.tolist()}


@dataclass(frozen=True)
class Note:
    """A computed finding: language-neutral ``key`` + ``params`` for the report, and an English ``text``."""

    key: str
    params: Mapping[str, object]
    text: str


@dataclass(frozen=True)
class StructureReport:
    """Result of :func:`analyze_structure`.

    Parameters
    ----------
    label : str
        Operating point.
    modes : tuple of ModeInfo
        One per distinct eigenvalue, sorted by real part.
    kalman_ctrb, kalman_obsv : RankTest
        Raw Kalman rank tests on the unscaled ``(A, B, C)``.
    scaled_ctrb, scaled_obsv : RankTest
        The same on the scaled model.
    controllable, observable, stabilizable, detectable : bool
        PBH verdicts.
    uncontrollable_modes, unobservable_modes : tuple of ModeInfo
        Modes failing the PBH test.
    gramian_ctrb_cond, gramian_obsv_cond : float
        Condition numbers of the shifted Gramians of the scaled model.
    hankel_singular_values : ndarray
        Of the shifted scaled model, descending.
    alpha_rad_s : float
        Shift used for the Gramians (``A - alpha I`` stable).
    input_effect : dict
        Control input -> largest Hankel singular value of its single-input channel, relative to the
        strongest input (0 = no linear effect on the outputs at this point).
    state_scale : dict
        State name -> scale ``d_i`` (the scaled state is ``x_i / d_i``).
    notes : tuple of Note
        Findings, including where the tests disagree and why.
    """

    label: str
    modes: tuple[ModeInfo, ...]
    kalman_ctrb: RankTest
    kalman_obsv: RankTest
    scaled_ctrb: RankTest
    scaled_obsv: RankTest
    controllable: bool
    observable: bool
    stabilizable: bool
    detectable: bool
    uncontrollable_modes: tuple[ModeInfo, ...]
    unobservable_modes: tuple[ModeInfo, ...]
    gramian_ctrb_cond: float
    gramian_obsv_cond: float
    hankel_singular_values: np.ndarray
    alpha_rad_s: float
    input_effect: Mapping[str, float]
    state_scale: Mapping[str, float]
    notes: tuple[Note, ...]

    @property
    def min_modal_ctrb(self) -> float:
        """Smallest modal controllability index over the non-defective modes (NaN if none)."""
        vals = [m.modal_ctrb for m in self.modes if not np.isnan(m.modal_ctrb)]
        return float(min(vals)) if vals else float("nan")

    @property
    def min_modal_obsv(self) -> float:
        """Smallest modal observability index over the non-defective modes (NaN if none)."""
        vals = [m.modal_obsv for m in self.modes if not np.isnan(m.modal_obsv)]
        return float(min(vals)) if vals else float("nan")

    def to_dict(self) -> dict:
        """JSON-serializable form."""
        return {
            "label": self.label, "controllable": self.controllable, "observable": self.observable,
            "stabilizable": self.stabilizable, "detectable": self.detectable,
            "kalman_ctrb": self.kalman_ctrb.to_dict(), "kalman_obsv": self.kalman_obsv.to_dict(),
            "scaled_ctrb": self.scaled_ctrb.to_dict(), "scaled_obsv": self.scaled_obsv.to_dict(),
            "modes": [m.to_dict() for m in self.modes],
            "uncontrollable_modes": [m.to_dict() for m in self.uncontrollable_modes],
            "unobservable_modes": [m.to_dict() for m in self.unobservable_modes],
            "gramian_ctrb_cond": _finite(self.gramian_ctrb_cond),
            "gramian_obsv_cond": _finite(self.gramian_obsv_cond),
            "hankel_singular_values": self.hankel_singular_values.tolist(), "alpha_rad_s": self.alpha_rad_s,
            "input_effect": dict(self.input_effect), "state_scale": dict(self.state_scale),
            "min_modal_ctrb": _finite(self.min_modal_ctrb), "min_modal_obsv": _finite(self.min_modal_obsv),
            "notes": [{"key": n.key, "params": dict(n.params), "text": n.text} for n in self.notes],
        }


def _finite(v: float):
    return float(v) if np.isfinite(v) else None


def _rank_test(M: np.ndarray, n: int) -> RankTest:
    s = np.linalg.svd(M, compute_uv=False)
    tol = max(M.shape) * np.finfo(float).eps * (s[0] if s.size else 0.0)
    rank = int(np.sum(s > tol))
    cond = float(s[0] / s[-1]) if s.size and s[-1] > 0 else float("inf")
    return RankTest(rank=rank, n=n, tol=float(tol), singular_values=s, condition=cond)


def _ctrb(A, B):
    n = A.shape[0]
    blocks = [B]
    for _ in range(n - 1):
        blocks.append(A @ blocks[-1])
    return np.hstack(blocks)


def resolve_state_scale(lm: LinearModel, state_scale, problems: list[str]) -> np.ndarray:
    """The state scaling ``d`` from a user option: a mapping name -> scale (missing states 1), an array of
    length n, or None (:func:`state_scaling`). Problems are appended to ``problems``."""
    n = lm.A.shape[0]
    if isinstance(state_scale, Mapping):
        problems += [f"state_scale: unknown state '{k}'" for k in state_scale if k not in lm.state_names]
        d = np.array([float(state_scale.get(k, 1.0)) for k in lm.state_names])
    elif state_scale is None:
        d = state_scaling(lm)
    else:
        d = np.asarray(state_scale, float).ravel()
        if d.shape != (n,):
            problems.append(f"state_scale: shape {d.shape}, expected ({n},)")
            d = np.ones(n)
    if np.any(~np.isfinite(d)) or np.any(d <= 0):
        problems.append("state_scale: every scale must be finite and > 0")
    return d


def state_scaling(lm: LinearModel) -> np.ndarray:
    """Diagonal state scaling ``d`` from scipy's ``matrix_balance`` of ``A`` (powers of 2, no permutation).

    The scaled state is ``x / d``; the scaled matrices are ``D^-1 A D``, ``D^-1 B``, ``C D``.

    Parameters
    ----------
    lm : LinearModel
        The linear model whose ``A`` is balanced.

    Returns
    -------
    ndarray, shape (n,)
    """
    _, (d, _) = sla.matrix_balance(lm.A, permute=False, separate=True)
    return np.asarray(d, float)


def _structural_sets(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[set[int], set[int]]:
    """States reachable from the inputs and states reaching the outputs in the sparsity graph."""
    n = A.shape[0]
    nz = A != 0.0

    def closure(start: set[int], forward: bool) -> set[int]:
        seen, stack = set(start), list(start)
        while stack:
            j = stack.pop()
            nxt = np.flatnonzero(nz[:, j]) if forward else np.flatnonzero(nz[j, :])
            for k in nxt:
                if k not in seen:
                    seen.add(int(k))
                    stack.append(int(k))
        return seen

    reach = closure({int(i) for i in np.flatnonzero(np.any(B != 0.0, axis=1))}, True)
    seen_by = closure({int(j) for j in np.flatnonzero(np.any(C != 0.0, axis=0))}, False)
    return reach & set(range(n)), seen_by


def _clusters(eigs: np.ndarray, rtol: float) -> list[tuple[complex, int]]:
    out: list[list] = []
    for z in eigs:
        for c in out:
            if abs(z - c[0]) <= rtol * max(1.0, abs(z)):
                c[1] += 1
                break
        else:
            out.append([complex(z), 1])
    return [(c[0], c[1]) for c in out]


def _participating(names: Sequence[str], weights: np.ndarray) -> tuple[str, ...]:
    w = np.abs(weights)
    if not np.any(w > 0):
        return ()
    w = w / w.sum()
    order = np.argsort(-w)
    picked, acc = [], 0.0
    for i in order:
        picked.append(names[i])
        acc += w[i]
        if acc >= 0.8:
            break
    return tuple(picked)


def analyze_structure(lm: LinearModel, *, state_scale: Mapping[str, float] | np.ndarray | None = None,
                      input_scale: Mapping[str, float] | None = None, output_scale: Mapping[str, float] | None = None,
                      alpha_rad_s: float = 0.05, input_limits: Mapping[str, tuple[float, float]] | None = None
                      ) -> StructureReport:
    """Controllability/observability report of a linear model (see the module docstring).

    Parameters
    ----------
    lm : LinearModel
        From :func:`labsuite.control.design.linearize`.
    state_scale : mapping or ndarray, optional
        State scales ``d_i`` (scaled state ``x_i / d_i``); default :func:`state_scaling` (balancing of ``A``).
        Pass a fixed scaling to compare several operating points on the same footing.
    input_scale : mapping, optional
        Control input -> scale (default: the largest absolute limit from ``input_limits``, else 1).
    output_scale : mapping, optional
        Output -> scale (default 1 in the output's unit).
    alpha_rad_s : float
        Gramian shift beyond the rightmost eigenvalue: the Gramians are those of ``A - alpha I`` with
        ``alpha = max(0, max Re lambda) + alpha_rad_s`` (a discount ``exp(-2 alpha t)``), > 0.
    input_limits : mapping, optional
        Input name -> (lo, hi), e.g. ``model.input_limits``.

    Returns
    -------
    StructureReport

    Raises
    ------
    InputError
        Bad scaling entries or a non-positive ``alpha_rad_s``.
    """
    n, m = lm.B.shape
    problems = []
    d = resolve_state_scale(lm, state_scale, problems)
    if not alpha_rad_s > 0:
        problems.append(f"alpha_rad_s: {alpha_rad_s!r}, expected > 0 rad/s")
    if problems:
        raise InputError(problems)
    su = np.ones(m)
    for j, nm in enumerate(lm.control_names):
        if input_scale and nm in input_scale:
            su[j] = float(input_scale[nm])
        elif input_limits and nm in input_limits:
            su[j] = max(abs(input_limits[nm][0]), abs(input_limits[nm][1]))
    sy = np.array([float((output_scale or {}).get(k, 1.0)) for k in lm.output_names])
    A = lm.A / d[:, None] * d[None, :]
    B = lm.B / d[:, None] * su[None, :]
    C = lm.C * d[None, :] / sy[:, None]
    names = lm.state_names

    kalman_c = _rank_test(_ctrb(lm.A, lm.B), n)
    kalman_o = _rank_test(_ctrb(lm.A.T, lm.C.T).T, n)
    scaled_c = _rank_test(_ctrb(A, B), n)
    scaled_o = _rank_test(_ctrb(A.T, C.T).T, n)

    eigs, Vr = np.linalg.eig(A)
    evec_cond = np.linalg.cond(Vr)
    Wl = np.linalg.inv(Vr).conj().T if np.isfinite(evec_cond) and evec_cond < 1e10 else None
    crtol = CLUSTER_RTOL if Wl is not None else CLUSTER_RTOL_DEFECTIVE
    reach, seen_by = _structural_sets(A, B, C)
    normAB = np.linalg.norm(np.hstack([A, B]), 2)
    normAC = np.linalg.norm(np.vstack([A, C]), 2)
    normB = np.linalg.norm(B, 2) or 1.0
    normC = np.linalg.norm(C, 2) or 1.0
    modes = []
    for lam, mult in sorted(_clusters(eigs, crtol), key=lambda c: (c[0].real, c[0].imag)):
        I = np.eye(n)
        Mc = np.hstack([A - lam * I, B.astype(complex)])
        Mo = np.vstack([A - lam * I, C.astype(complex)])
        Uc, sc, _ = np.linalg.svd(Mc)
        _, so, Vho = np.linalg.svd(Mo)
        pc = float(sc[-1] / normAB) if normAB else 0.0
        po = float(so[-1] / normAC) if normAC else 0.0
        idx = [i for i, z in enumerate(eigs) if abs(z - lam) <= crtol * max(1.0, abs(z))]
        defective = Wl is None or len(idx) != mult
        if not defective:
            # Orthonormal bases of the (right and left) eigenspace of the cluster; for a simple eigenvalue
            # these are the normalized eigenvectors and the indices are the usual cosines.
            Vq = np.linalg.qr(Vr[:, idx])[0]
            Wq = np.linalg.qr(Wl[:, idx])[0]
            mc = float(np.linalg.svd(Wq.conj().T @ B, compute_uv=False)[-1] / normB) if mult <= m else 0.0
            mo = float(np.linalg.svd(C @ Vq, compute_uv=False)[-1] / normC) if mult <= C.shape[0] else 0.0
            by_input = {nm: float(np.linalg.norm(Wq.conj().T @ B[:, j]) / (np.linalg.norm(B[:, j]) or 1.0))
                        for j, nm in enumerate(lm.control_names)}
            part = np.sum(np.abs(Vr[:, idx] * Wl[:, idx].conj()), axis=1)
        else:
            mc = mo = float("nan")
            by_input = {nm: float("nan") for nm in lm.control_names}
            part = np.abs(Uc[:n, -1]) + np.abs(Vho[-1].conj()[:n])
        ctrl = pc > PBH_RTOL and (np.isnan(mc) or mc > MODAL_TOL)
        obs = po > PBH_RTOL and (np.isnan(mo) or mo > MODAL_TOL)
        if not ctrl:
            part = np.abs(Uc[:n, -1])  # left null direction: the states the inputs cannot reach
        elif not obs:
            part = np.abs(Vho[-1].conj()[:n])  # right null direction: the states the outputs do not see
        top = int(np.argmax(part)) if np.any(part > 0) else 0
        modes.append(ModeInfo(eigenvalue=complex(lam), multiplicity=mult, states=_participating(names, part),
                              pbh_ctrb=pc, pbh_obsv=po, modal_ctrb=mc, modal_obsv=mo, controllable=bool(ctrl),
                              observable=bool(obs), ctrb_by_input=by_input, structural_ctrb=top in reach,
                              structural_obsv=top in seen_by))
    unc = tuple(mm for mm in modes if not mm.controllable)
    uno = tuple(mm for mm in modes if not mm.observable)
    stabilizable = all(mm.stable for mm in unc)
    detectable = all(mm.stable for mm in uno)

    alpha = max(0.0, float(np.max(eigs.real))) + alpha_rad_s
    As = A - alpha * np.eye(n)
    Wc = sla.solve_continuous_lyapunov(As, -B @ B.T)
    Wo = sla.solve_continuous_lyapunov(As.T, -C.T @ C)
    Wc, Wo = 0.5 * (Wc + Wc.T), 0.5 * (Wo + Wo.T)
    hsv = np.sort(np.sqrt(np.clip(np.linalg.eigvals(Wc @ Wo).real, 0.0, None)))[::-1]
    gc = float(np.linalg.cond(Wc))
    go = float(np.linalg.cond(Wo))
    eff = {}
    for j, nm in enumerate(lm.control_names):
        Wcj = sla.solve_continuous_lyapunov(As, -np.outer(B[:, j], B[:, j]))
        eff[nm] = float(np.sqrt(max(np.max(np.linalg.eigvals(Wcj @ Wo).real), 0.0)))
    top = max(eff.values()) if eff else 0.0
    eff = {k: (v / top if top > 0 else 0.0) for k, v in eff.items()}

    notes = _notes(lm, modes, unc, uno, kalman_c, kalman_o, scaled_c, scaled_o, stabilizable, detectable, eff,
                   hsv)
    return StructureReport(
        label=lm.label, modes=tuple(modes), kalman_ctrb=kalman_c, kalman_obsv=kalman_o, scaled_ctrb=scaled_c,
        scaled_obsv=scaled_o, controllable=not unc, observable=not uno, stabilizable=stabilizable,
        detectable=detectable, uncontrollable_modes=unc, unobservable_modes=uno, gramian_ctrb_cond=gc,
        gramian_obsv_cond=go, hankel_singular_values=hsv, alpha_rad_s=float(alpha), input_effect=eff,
        state_scale=dict(zip(names, map(float, d), strict=True)), notes=tuple(notes))


def _fmt(z: complex) -> str:
    return f"{z.real:.4g}" if abs(z.imag) < 1e-12 else f"{z.real:.4g}{z.imag:+.4g}j"


def _notes(lm, modes, unc, uno, kc, ko, sc, so, stabilizable, detectable, eff, hsv) -> list[Note]:
    notes: list[Note] = []
    n = lm.n_states
    for kind, bad, raw, scaled, word in (("ctrb", unc, kc, sc, "controllable"), ("obsv", uno, ko, so, "observable")):
        pbh_full = not bad
        if raw.full != pbh_full:
            why = (f"the Kalman matrix has condition number {raw.condition:.2e} (its columns span "
                   f"{np.log10(raw.singular_values[0] / max(raw.singular_values[-1], 1e-300)):.0f} decades), "
                   "so its numerical rank is meaningless; the PBH test per eigenvalue on the balanced model is "
                   "the valid one" if not raw.full else
                   "the Kalman matrix has full numerical rank, but the PBH test finds a mode the "
                   f"{'inputs' if kind == 'ctrb' else 'outputs'} do not reach (a near cancellation below "
                   "the rank tolerance of the large matrix)")
            notes.append(Note(f"structure.{kind}_disagree",
                              {"kalman_rank": raw.rank, "n": n, "kalman_cond": _finite(raw.condition),
                               "pbh_full": pbh_full, "scaled_rank": scaled.rank},
                              f"Kalman rank test: rank {raw.rank} of {n} (tol {raw.tol:.2e}); PBH: "
                              f"{'fully ' + word if pbh_full else 'not ' + word}; scaled Kalman rank "
                              f"{scaled.rank}. They disagree because {why}."))
        for mm in bad:
            structural = mm.structural_ctrb if kind == "ctrb" else mm.structural_obsv
            index = mm.pbh_ctrb if kind == "ctrb" else mm.pbh_obsv
            how = ("exactly: no path in the coupling graph at this point" if not structural else
                   f"numerically: a coupling path exists but the scaled PBH index is {index:.1e} (below "
                   f"{PBH_RTOL:g}), i.e. its effect is lost in round-off")
            notes.append(Note(f"structure.un{kind}_mode",
                              {"eigenvalue": [mm.eigenvalue.real, mm.eigenvalue.imag], "states": list(mm.states),
                               "stable": mm.stable, "structural": not structural, "pbh": index},
                              f"mode lambda = {_fmt(mm.eigenvalue)} rad/s ({', '.join(mm.states)}) is not {word}, "
                              f"{how} ({'stable, so harmless' if mm.stable else 'NOT stable'})."))
    notes.append(Note("structure.verdict", {"stabilizable": stabilizable, "detectable": detectable},
                      f"{'stabilizable' if stabilizable else 'NOT stabilizable'} and "
                      f"{'detectable' if detectable else 'NOT detectable'}."))
    for nm, v in eff.items():
        if v < 1e-6:
            notes.append(Note("structure.input_ineffective", {"input": nm, "relative_hankel": v},
                              f"input {nm} has no linear effect on the outputs at this point (relative Hankel "
                              f"norm {v:.1e}): it is not linearly effective here."))
    weak = [mm for mm in modes if mm.controllable and not np.isnan(mm.modal_ctrb) and mm.modal_ctrb < 1e-4]
    for mm in weak:
        notes.append(Note("structure.weak_ctrb_mode",
                          {"eigenvalue": [mm.eigenvalue.real, mm.eigenvalue.imag], "states": list(mm.states),
                           "modal_ctrb": mm.modal_ctrb},
                          f"mode {_fmt(mm.eigenvalue)} rad/s ({', '.join(mm.states)}) is only weakly controllable "
                          f"(modal index {mm.modal_ctrb:.1e})."))
    weak = [mm for mm in modes if mm.observable and not np.isnan(mm.modal_obsv) and mm.modal_obsv < 1e-4]
    for mm in weak:
        notes.append(Note("structure.weak_obsv_mode",
                          {"eigenvalue": [mm.eigenvalue.real, mm.eigenvalue.imag], "states": list(mm.states),
                           "modal_obsv": mm.modal_obsv},
                          f"mode {_fmt(mm.eigenvalue)} rad/s ({', '.join(mm.states)}) is only weakly observable "
                          f"(modal index {mm.modal_obsv:.1e})."))
    if hsv.size and hsv[0] > 0:
        notes.append(Note("structure.hankel_spread", {"ratio": float(hsv[-1] / hsv[0])},
                          f"Hankel singular values span {hsv[0]:.3g} to {hsv[-1]:.3g} (ratio {hsv[-1] / hsv[0]:.1e})."))
    return notes


@dataclass(frozen=True)
class SweepResult:
    """Indicators over a grid of operating points (data for heat-map figures).

    Parameters
    ----------
    position_name, rate_name : str
        Swept variables (operating-point keywords, e.g. ``phi0_rad`` and ``dtheta0_rad_s``).
    positions, rates : ndarray
        Grid values.
    indicators : dict
        Name -> array of shape ``(len(positions), len(rates))`` (NaN where no equilibrium exists):
        ``min_modal_ctrb``, ``min_modal_obsv``, ``gramian_ctrb_cond``, ``gramian_obsv_cond``, ``hsv_ratio``,
        ``kalman_ctrb_rank``, ``kalman_obsv_rank``, ``n_uncontrollable``, ``n_unobservable`` and
        ``effect_<input>`` per control input.
    ranking : tuple of dict
        Points sorted best first by ``score = min(band_modal_ctrb, band_modal_obsv)``, the smallest modal
        indices over the modes slower than ``bandwidth_rad_s`` (ties by the smallest Gramian condition); each
        entry has the point and its indicators.
    failures : tuple of str
        Points without an equilibrium and why.
    state_scale : dict
        The fixed scaling used at every point.
    """

    position_name: str
    rate_name: str
    positions: np.ndarray
    rates: np.ndarray
    indicators: Mapping[str, np.ndarray]
    ranking: tuple[Mapping[str, float], ...]
    failures: tuple[str, ...]
    state_scale: Mapping[str, float]

    def to_dict(self) -> dict:
        """JSON-serializable form (NaN -> None)."""
        def clean(a):
            return [[_finite(v) for v in row] for row in np.asarray(a, float)]
        return {"position_name": self.position_name, "rate_name": self.rate_name,
                "positions": self.positions.tolist(), "rates": self.rates.tolist(),
                "indicators": {k: clean(v) for k, v in self.indicators.items()},
                "ranking": [dict(r) for r in self.ranking], "failures": list(self.failures),
                "state_scale": dict(self.state_scale)}


_SWEEP_DEFAULTS = {"twin-rotor": ("phi0_rad", "dtheta0_rad_s"), "helicopter-3dof": ("eps0_rad", "dpsi0_rad_s")}


def sweep_structure(model, *, positions: Sequence[float], rates: Sequence[float],
                    position_name: str | None = None, rate_name: str | None = None,
                    fixed: Mapping[str, float] | None = None, alpha_rad_s: float = 0.05,
                    bandwidth_rad_s: float = 100.0) -> SweepResult:
    """Iterate operating points in position and velocity and rank them by the indicators (guide §3.2 item 5).

    Every point is solved with :func:`labsuite.control.design.trim.trim_point` and linearized; the state
    scaling is fixed (the balancing of the model's default point) so the indicators are comparable.

    Parameters
    ----------
    model : PlantModel
        The plant.
    positions, rates : sequence of float
        Grid of the position keyword (rad) and of the cyclic rate keyword (rad/s).
    position_name, rate_name : str, optional
        Operating-point keywords; defaults ``phi0_rad``/``dtheta0_rad_s`` (Twin Rotor),
        ``eps0_rad``/``dpsi0_rad_s`` (helicopter).
    fixed : mapping, optional
        Further operating-point keywords held constant.
    alpha_rad_s : float
        Gramian shift (see :func:`analyze_structure`).
    bandwidth_rad_s : float
        Modes with ``|lambda|`` above this are left out of the ranking score (the Twin Rotor's electrical
        modes near 9300 rad/s have observability indices ~1e-11 at every point: they decay in 0.1 ms and
        say nothing about the choice of operating point).

    Returns
    -------
    SweepResult
    """
    from labsuite.control.design.trim import trim_point

    dp, dr = _SWEEP_DEFAULTS.get(model.name, (None, None))
    position_name = position_name or dp
    rate_name = rate_name or dr
    if position_name is None or rate_name is None:
        raise InputError(f"sweep_structure: give position_name and rate_name for plant '{model.name}'")
    P = np.asarray(positions, float).ravel()
    R = np.asarray(rates, float).ravel()
    if P.size == 0 or R.size == 0:
        raise InputError("sweep_structure: positions and rates must be non-empty")
    base = linearize(model)
    d = state_scaling(base)
    keys = ["min_modal_ctrb", "min_modal_obsv", "band_modal_ctrb", "band_modal_obsv",
            "gramian_ctrb_cond", "gramian_obsv_cond", "hsv_ratio",
            "kalman_ctrb_rank", "kalman_obsv_rank", "n_uncontrollable", "n_unobservable"]
    keys += [f"effect_{nm}" for nm in base.control_names]
    ind = {k: np.full((P.size, R.size), np.nan) for k in keys}
    rows, failures = [], []
    for i, pv in enumerate(P):
        for j, rv in enumerate(R):
            kw = dict(fixed or {}) | {position_name: float(pv), rate_name: float(rv)}
            try:
                tr = trim_point(model, **kw)
            except DesignError as exc:
                failures.append(f"{kw}: {exc}")
                continue
            rep = analyze_structure(linearize(model, tr.op), state_scale=d, alpha_rad_s=alpha_rad_s,
                                    input_limits=model.input_limits)
            hsv = rep.hankel_singular_values
            band = [m for m in rep.modes if abs(m.eigenvalue) <= bandwidth_rad_s]
            bc = [m.modal_ctrb if np.isfinite(m.modal_ctrb) else m.pbh_ctrb for m in band]
            bo = [m.modal_obsv if np.isfinite(m.modal_obsv) else m.pbh_obsv for m in band]
            vals = {"min_modal_ctrb": rep.min_modal_ctrb, "min_modal_obsv": rep.min_modal_obsv,
                    "band_modal_ctrb": float(min(bc)) if bc else float("nan"),
                    "band_modal_obsv": float(min(bo)) if bo else float("nan"),
                    "gramian_ctrb_cond": rep.gramian_ctrb_cond, "gramian_obsv_cond": rep.gramian_obsv_cond,
                    "hsv_ratio": float(hsv[-1] / hsv[0]) if hsv.size and hsv[0] > 0 else 0.0,
                    "kalman_ctrb_rank": rep.kalman_ctrb.rank, "kalman_obsv_rank": rep.kalman_obsv.rank,
                    "n_uncontrollable": len(rep.uncontrollable_modes),
                    "n_unobservable": len(rep.unobservable_modes)}
            vals |= {f"effect_{k}": v for k, v in rep.input_effect.items()}
            for k, v in vals.items():
                ind[k][i, j] = v
            finite = [v for v in (vals["band_modal_ctrb"], vals["band_modal_obsv"]) if np.isfinite(v)]
            score = float(min(finite)) if finite else None
            rows.append({position_name: float(pv), rate_name: float(rv), "score": score} | {
                k: (float(v) if np.isfinite(v) else None) for k, v in vals.items()})
    rows.sort(key=lambda r: (-(r["score"] if r["score"] is not None else -1.0),
                             r["gramian_ctrb_cond"] or np.inf))
    return SweepResult(position_name=position_name, rate_name=rate_name, positions=P, rates=R, indicators=ind,
                       ranking=tuple(rows), failures=tuple(failures),
                       state_scale=dict(zip(base.state_names, map(float, d), strict=True)))
