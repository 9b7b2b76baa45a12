"""Kalman decomposition of a linear model by orthogonal staircases (guide §3.1 item 3).

The state space splits into the parts that are controllable and observable (``co``), controllable and
unobservable (``c_no``), uncontrollable and observable (``nc_o``) and neither (``nc_no``). The split is
computed on the *scaled* model (diagonal balancing of ``A``, inputs by their limits: the same scaling as
:func:`~labsuite.control.design.structure.analyze_structure`), because the Twin Rotor's raw matrices span
many decades and a rank decision on them is meaningless.

Algorithm (orthogonal staircases, block Arnoldi form of Van Dooren's staircase):

1. controllable subspace ``Xc = span [B, AB, ...]``: orthonormal blocks, each new block is ``A`` times the
   previous one with the directions already found projected out (twice, for orthogonality to round-off);
   a direction is kept when its singular value exceeds ``rtol * ||[A, B]||_2`` (scaled model);
2. observable directions by the same staircase on ``(A', C')`` (tolerance ``rtol * ||[A; C]||_2``); the
   unobservable subspace ``Xno`` is their orthogonal complement;
3. ``Xc ∩ Xno`` is the unobservable subspace of the restriction of ``(A, C)`` to ``Xc`` (a staircase on
   ``(Vc' A Vc, C Vc)``), ``co`` its orthogonal complement in ``Xc``, ``nc_no`` the orthogonal complement
   of ``Xc ∩ Xno`` in ``Xno`` and ``nc_o`` the orthogonal complement of all of them.

Each basis is orthonormal (scaled coordinates); ``T = [V_co, V_cno, V_nco, V_ncno]`` is orthogonal except
between ``V_co`` and ``V_ncno`` (two subspaces that need not be orthogonal), and ``T^-1 A T`` has the
classical structure::

    [[A_co,  0,     A_13,  0    ],        B~ = [B_co; B_cno; 0; 0]
     [A_21,  A_cno, A_23,  A_24 ],        C~ = [C_co, 0, C_nco, 0]
     [0,     0,     A_nco, 0    ],
     [0,     0,     A_43,  A_ncno]]

so the transfer function is ``C_co (sI - A_co)^-1 B_co`` and the spectrum is the union of the four
diagonal blocks' spectra. ``Xc``, ``Xno`` and ``Xc ∩ Xno`` are unique; the parts ``co``, ``nc_o`` and
``nc_no`` are complements (quotients), represented by the orthogonal choices above.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from labsuite.control.design.linear import LinearModel
from labsuite.errors import InputError

__all__ = ["KalmanDecomposition", "kalman_decomposition", "STAIRCASE_RTOL", "PARTS"]

#: Rank decision of the staircase: a direction counts when its singular value exceeds
#: ``STAIRCASE_RTOL * ||[A, B]||_2`` (resp. ``||[A; C]||_2``) on the scaled model (as ``PBH_RTOL``).
STAIRCASE_RTOL = 1e-9
#: The four parts in the order of ``T``'s columns.
PARTS = ("co", "c_no", "nc_o", "nc_no")


def _orth_complement(V: np.ndarray, n: int) -> np.ndarray:
    """Orthonormal basis of the orthogonal complement of the orthonormal columns ``V`` in R^n."""
    if V.shape[1] == 0:
        return np.eye(n)
    if V.shape[1] >= n:
        return np.zeros((n, 0))
    Q, _ = np.linalg.qr(V, mode="complete")
    return Q[:, V.shape[1]:]


def _reachable_basis(A: np.ndarray, B: np.ndarray, tol: float) -> tuple[np.ndarray, list[int]]:
    """Orthonormal basis of ``span [B, AB, A^2 B, ...]`` by the staircase; also the block sizes."""
    n = A.shape[0]
    V = np.zeros((n, 0))
    blocks: list[int] = []
    Wk = B
    while V.shape[1] < n and Wk.shape[1] > 0:
        for _ in range(2):  # classical Gram-Schmidt, repeated: orthogonal to round-off
            Wk = Wk - V @ (V.T @ Wk)
        U, s, _ = np.linalg.svd(Wk, full_matrices=False)
        r = int(np.sum(s > tol))
        if r == 0:
            break
        r = min(r, n - V.shape[1])
        new = U[:, :r]
        V = np.hstack([V, new])
        blocks.append(r)
        Wk = A @ new
    return V, blocks


@dataclass(frozen=True)
class KalmanDecomposition:
    """Result of :func:`kalman_decomposition`.

    Parameters
    ----------
    dims : dict
        Part (``co``, ``c_no``, ``nc_o``, ``nc_no``) -> dimension.
    T_scaled : ndarray, shape (n, n)
        Transformation of the scaled state, ``x_s = T_scaled z`` with ``x_s = x / d``: columns are the four
        orthonormal bases (see the module docstring for which pairs are orthogonal).
    T : ndarray, shape (n, n)
        The same in the model's state units: ``x = T z`` (``T = diag(d) T_scaled``, not orthogonal).
    A, B, C : ndarray
        ``T_scaled^-1 A_s T_scaled``, ``T_scaled^-1 B_s``, ``C_s T_scaled`` (scaled model in the new coordinates).
    blocks : dict
        ``"A_co"``, ``"A_cno"``, ``"A_nco"``, ``"A_ncno"``, ``"B_co"``, ``"B_cno"``, ``"C_co"``, ``"C_nco"``: the
        diagonal and non-zero blocks.
    bases : dict
        Part -> orthonormal basis (columns, scaled coordinates) of that part.
    eigenvalues : dict
        Part -> eigenvalues of its diagonal block (1/s).
    dominant_states : dict
        Part -> states whose scaled unit vector lies at least half in that part (squared norm of its
        orthogonal projection >= 0.5), heaviest first; the heaviest state when none reaches 0.5.
    T_condition : float
        Condition number of ``T_scaled`` (1 when all four bases are mutually orthogonal).
    structure_residual : float
        Largest norm of the blocks that must vanish, relative to ``||[A, B; C, 0]||`` (round-off size).
    ctrb_blocks, obsv_blocks : tuple of int
        Block sizes of the controllability staircase and of the observability staircase of ``(A, C)``.
    rtol : float
        Rank decision tolerance (see :data:`STAIRCASE_RTOL`).
    state_names : tuple of str
        Row names of ``T``.
    state_scale : dict
        State -> scale ``d_i``.
    label : str
        Operating point of the linear model.
    """

    dims: Mapping[str, int]
    T_scaled: np.ndarray
    T: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    blocks: Mapping[str, np.ndarray]
    bases: Mapping[str, np.ndarray]
    eigenvalues: Mapping[str, np.ndarray]
    dominant_states: Mapping[str, tuple[str, ...]]
    T_condition: float
    structure_residual: float
    ctrb_blocks: tuple[int, ...]
    obsv_blocks: tuple[int, ...]
    rtol: float
    state_names: tuple[str, ...]
    state_scale: Mapping[str, float]
    label: str = ""

    @property
    def n_controllable(self) -> int:
        """Dimension of the controllable subspace."""
        return self.dims["co"] + self.dims["c_no"]

    @property
    def n_observable(self) -> int:
        """Dimension of the observable part (n minus that of the unobservable subspace)."""
        return self.dims["co"] + self.dims["nc_o"]

    def slices(self) -> dict[str, slice]:
        """Part -> slice of the new coordinates ``z``."""
        out, k = {}, 0
        for p in PARTS:
            out[p] = slice(k, k + self.dims[p])
            k += self.dims[p]
        return out

    def to_dict(self) -> dict:
        """JSON-serializable form (complex eigenvalues as ``[re, im]``)."""
        return {"label": self.label, "dims": dict(self.dims), "rtol": self.rtol,
                "structure_residual": self.structure_residual,
                "T_condition": self.T_condition, "state_names": list(self.state_names),
                "state_scale": dict(self.state_scale), "ctrb_blocks": list(self.ctrb_blocks),
                "obsv_blocks": list(self.obsv_blocks), "T": self.T.tolist(), "T_scaled": self.T_scaled.tolist(),
                "dominant_states": {k: list(v) for k, v in self.dominant_states.items()},
                "eigenvalues": {k: [[float(z.real), float(z.imag)] for z in v] for k, v in self.eigenvalues.items()},
                "bases": {k: v.tolist() for k, v in self.bases.items()}}


def _dominant(names, basis: np.ndarray) -> tuple[str, ...]:
    """States whose (scaled) unit vector lies at least half in the span of ``basis``, by weight.

    The weight of state i is ``||basis' e_i||^2`` (diagonal of the orthogonal projector, in [0, 1]); when no
    state reaches 0.5 the heaviest one is named.
    """
    if basis.shape[1] == 0:
        return ()
    w = np.sum(np.abs(basis) ** 2, axis=1)
    order = [int(i) for i in np.argsort(-w, kind="stable")]
    picked = [names[i] for i in order if w[i] >= 0.5]
    return tuple(picked or [names[order[0]]])


def kalman_decomposition(lm: LinearModel, *, state_scale: Mapping[str, float] | np.ndarray | None = None,
                         input_limits: Mapping[str, tuple[float, float]] | None = None,
                         rtol: float = STAIRCASE_RTOL) -> KalmanDecomposition:
    """Kalman decomposition of ``(A, B, C)`` by orthogonal staircases on the scaled model.

    Parameters
    ----------
    lm : LinearModel
        From :func:`labsuite.control.design.linearize` (or any named ``A, B, C``).
    state_scale : mapping or ndarray, optional
        State scales ``d_i`` (scaled state ``x_i / d_i``); default
        :func:`~labsuite.control.design.structure.state_scaling` (diagonal balancing of ``A``).
    input_limits : mapping, optional
        Input -> (lo, hi); each input is scaled by its largest absolute limit (e.g. ``model.input_limits``).
    rtol : float
        Rank tolerance relative to ``||[A, B]||_2`` / ``||[A; C]||_2`` of the scaled model, in (0, 1).

    Returns
    -------
    KalmanDecomposition

    Raises
    ------
    InputError
        Bad scaling or tolerance (every problem listed).
    DesignError
        The rank decisions are inconsistent (the four bases do not span the state space), naming ``rtol``.
    """
    from labsuite.control.design.structure import resolve_state_scale

    n, m = lm.B.shape
    problems = []
    if not (isinstance(rtol, int | float) and 0.0 < float(rtol) < 1.0):
        problems.append(f"rtol: {rtol!r}, expected a number in (0, 1)")
    d = resolve_state_scale(lm, state_scale, problems)
    if problems:
        raise InputError(problems)
    su = np.ones(m)
    for j, nm in enumerate(lm.control_names):
        if input_limits and nm in input_limits:
            su[j] = max(abs(input_limits[nm][0]), abs(input_limits[nm][1])) or 1.0
    As = lm.A / d[:, None] * d[None, :]
    Bs = lm.B / d[:, None] * su[None, :]
    Cs = lm.C * d[None, :]
    tol_c = float(rtol) * float(np.linalg.norm(np.hstack([As, Bs]), 2))
    tol_o = float(rtol) * float(np.linalg.norm(np.vstack([As, Cs]), 2))

    Vc, cblocks = _reachable_basis(As, Bs, tol_c)
    Vo, oblocks = _reachable_basis(As.T, Cs.T, tol_o)
    Vno = _orth_complement(Vo, n)  # unobservable subspace (A-invariant, unique)
    # Xc is A-invariant: its unobservable part is the unobservable subspace of the restriction (A_c, C Vc).
    if Vc.shape[1]:
        Wo, _ = _reachable_basis((Vc.T @ As @ Vc).T, (Cs @ Vc).T, tol_o)
        Vco, Vcno = Vc @ Wo, Vc @ _orth_complement(Wo, Vc.shape[1])
    else:
        Vco = Vcno = np.zeros((n, 0))
    # the rest of Xno, orthogonal to Xc ∩ Xno, and the rest of R^n, orthogonal to everything found
    n_ncno = max(Vno.shape[1] - Vcno.shape[1], 0)
    R = Vno - Vcno @ (Vcno.T @ Vno)
    Vncno = np.linalg.svd(R, full_matrices=False)[0][:, :n_ncno] if n_ncno else np.zeros((n, 0))
    found = np.hstack([Vco, Vcno, Vncno])
    Q = np.linalg.qr(found, mode="complete")[0] if found.shape[1] else np.eye(n)
    Vnco = Q[:, found.shape[1]:]
    bases = {"co": Vco, "c_no": Vcno, "nc_o": Vnco, "nc_no": Vncno}
    Ts = np.hstack([bases[p] for p in PARTS])
    if Ts.shape[1] != n or np.linalg.cond(Ts) > 1e8:
        from labsuite.errors import DesignError

        raise DesignError(f"kalman_decomposition: the subspaces found do not span R^{n} (dimensions "
                          f"{[b.shape[1] for b in bases.values()]}); the rank decisions with rtol = {rtol:g} are "
                          "inconsistent (try another tolerance or scaling)")
    Ti = np.linalg.inv(Ts)
    At, Bt, Ct = Ti @ As @ Ts, Ti @ Bs, Cs @ Ts
    dims = {p: int(bases[p].shape[1]) for p in PARTS}
    k = np.cumsum([0] + [dims[p] for p in PARTS])
    sl = {p: slice(int(k[i]), int(k[i + 1])) for i, p in enumerate(PARTS)}
    co, cno, nco, ncno = (sl[p] for p in PARTS)
    c_all = slice(co.start, cno.stop)
    nc_all = slice(nco.start, ncno.stop)
    no_all = [*range(cno.start, cno.stop), *range(ncno.start, ncno.stop)]
    o_all = [*range(co.start, co.stop), *range(nco.start, nco.stop)]
    must_vanish = [At[nc_all, c_all], Bt[nc_all, :], At[np.ix_(o_all, no_all)], Ct[:, no_all]]
    scale = float(np.linalg.norm(np.block([[As, Bs], [Cs, np.zeros((Cs.shape[0], m))]]), 2)) or 1.0
    resid = max((float(np.linalg.norm(M, 2)) for M in must_vanish if M.size), default=0.0) / scale
    blocks = {"A_co": At[co, co], "A_cno": At[cno, cno], "A_nco": At[nco, nco], "A_ncno": At[ncno, ncno],
              "B_co": Bt[co, :], "B_cno": Bt[cno, :], "C_co": Ct[:, co], "C_nco": Ct[:, nco]}
    eigs = {p: np.sort_complex(np.linalg.eigvals(At[sl[p], sl[p]])) if dims[p] else np.zeros(0, complex)
            for p in PARTS}
    names = tuple(lm.state_names)
    return KalmanDecomposition(
        dims=dims, T_scaled=Ts, T=d[:, None] * Ts, A=At, B=Bt, C=Ct, blocks=blocks, bases=bases,
        eigenvalues=eigs, dominant_states={p: _dominant(names, bases[p]) for p in PARTS},
        T_condition=float(np.linalg.cond(Ts)), structure_residual=resid, ctrb_blocks=tuple(cblocks),
        obsv_blocks=tuple(oblocks), rtol=float(rtol),
        state_names=names, state_scale=dict(zip(names, map(float, d), strict=True)), label=lm.label)
