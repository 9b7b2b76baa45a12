"""The paper's section 4 on the 3-DOF helicopter (items 1-3).

1. the rebuilt linear model (27)-(28) and the augmented system (13)-(19),
2. the LMI (14) of Proposition 1 at sigma = 0.30, h = 0.01: feasibility, K0, K1, mu, T next to the
   paper's values; the mu-minimizing design; the (sigma, h) feasibility map,
3. nonlinear simulation of the delayed PI law without and with the frequency-sweep disturbance,
   ||x(t)|| against the bound (18), with the designed and with the paper's printed gains.
"""

from __future__ import annotations

import numpy as np

from labsuite.experiments.context import Context
from labsuite.experiments.library._common import matrix_rows
from labsuite.experiments.registry import kind


def augmented(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Â = [[A, 0], [C, 0]]``, ``B̂ = [[B], [0]]`` of Proposition 1 (integral of the outputs appended)."""
    n, m = B.shape
    p = C.shape[0]
    Ah = np.block([[A, np.zeros((n, p))], [C, np.zeros((p, p))]])
    Bh = np.vstack([B, np.zeros((p, m))])
    return Ah, Bh


def _ctrb_rank(A: np.ndarray, B: np.ndarray) -> tuple[int, float]:
    n = A.shape[0]
    blocks = [B]
    for _ in range(n - 1):
        blocks.append(A @ blocks[-1])
    M = np.hstack(blocks)
    s = np.linalg.svd(M, compute_uv=False)
    tol = max(M.shape) * np.finfo(float).eps * s[0]
    return int(np.sum(s > tol)), float(s[-1] / s[0]) if s[0] else 0.0


@kind("heli.model", plant="helicopter-3dof", defaults={"eps0_rad": 0.0})
def model(ctx: Context) -> None:
    """Paper §4 item 1: the rebuilt linear model (27)-(28) and the augmented system (13)-(19)."""
    from labsuite.control.design import linearize
    from labsuite.models.helicopter import coefficients

    plant = ctx.plant()
    lm = linearize(plant, {"eps0_rad": float(ctx.params["eps0_rad"])})
    a, b, c, d = coefficients(plant.parameter_values, plant.variant)
    for k, v in (("a_rad_s2_V", a), ("b_rad_s2", b), ("c_rad_s2_V", c), ("d_rad_s2", d)):
        ctx.number(f"coef.{k}", float(v))
    ctx.number("trim.V_f_V", float(lm.u0[0]))
    ctx.number("trim.V_t_V", float(lm.u0[1]))
    # Second derivation: the Jacobian of (26) written out by hand at x = 0.
    n = lm.A.shape[0]
    A_hand = np.zeros((n, n))
    A_hand[0, 3] = A_hand[1, 4] = A_hand[2, 5] = 1.0
    A_hand[5, 1] = d
    B_hand = np.zeros((n, 2))
    B_hand[3] = [a, a]
    B_hand[4] = [c, -c]
    diff = max(float(np.max(np.abs(A_hand - lm.A))), float(np.max(np.abs(B_hand - lm.B))))
    ctx.number("jacobian_vs_eq26_max_abs_diff", diff)
    Ah, Bh = augmented(lm.A, lm.B, lm.C)
    zn = (*lm.state_names, *[f"int_{y}" for y in lm.output_names])
    ctx.table("A", "tab.heli.A", ("", *lm.state_names), matrix_rows(lm.A, lm.state_names, lm.state_names))
    ctx.table("B", "tab.heli.B", ("", *lm.control_names), matrix_rows(lm.B, lm.state_names, lm.control_names))
    ctx.table("C", "tab.heli.C", ("", *lm.state_names), matrix_rows(lm.C, lm.output_names, lm.state_names))
    ctx.table("A_hat", "tab.heli.A_hat", ("", *zn), matrix_rows(Ah, zn, zn))
    ctx.table("B_hat", "tab.heli.B_hat", ("", *lm.control_names), matrix_rows(Bh, zn, lm.control_names))
    r, ratio = _ctrb_rank(lm.A, lm.B)
    rh, ratio_h = _ctrb_rank(Ah, Bh)
    ctx.number("rank_ctrb_A_B", r)
    ctx.number("rank_ctrb_Ahat_Bhat", rh)
    ctx.number("n_states", n)
    ctx.number("n_augmented", Ah.shape[0])
    ctx.number("ctrb_sv_ratio_Ahat_Bhat", ratio_h)
    ctx.number("ctrb_sv_ratio_A_B", ratio)
    eig = np.linalg.eigvals(Ah)
    ctx.number("Ahat_max_real_1_s", float(np.max(eig.real)))
    ctx.finding("heli.augmented_controllable" if rh == Ah.shape[0] else "heli.augmented_not_controllable",
                rank=rh, n=Ah.shape[0], outputs=",".join(lm.output_names))
    ctx.finding("heli.open_loop_integrators", n_zero_eigs=int(np.sum(np.abs(eig) < 1e-9)), n=Ah.shape[0])
    ctx.meta["outputs"] = list(lm.output_names)
    ctx.meta["variant"] = dict(plant.variant)
