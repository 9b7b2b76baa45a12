"""Practical stability LMIs of time-delay systems (helicopter paper, sections 2-3) and the delay spectrum.

* :func:`theorem1`: analysis of ``x' = A0 x(t) + A1 x(t-h) + eta`` (eq. 6): find ``P, Q > 0`` with
  ``M(P, Q) + 2 sigma N(P) < 0`` (eq. 7, 10, 11).
* :func:`proposition1`: design of the delayed PI law ``u = K0 z(t) + K1 z(t-h)`` (eq. 15, note the plus sign)
  for the plant augmented with the integral of ``y`` (``Ahat, Bhat`` as printed): find ``Q0, Q1 > 0``,
  ``Y0, Y1`` with the LMI (14); ``K0 = Y0 Q0^-1``, ``K1 = Y1 Q0^-1``.
* :func:`minimize_mu`: the same LMI minimizing the certified ``mu`` (16), which is ``gamma / sigma`` times the
  condition number of ``Q0``: ``I <= Q0 <= kappa I`` with ``kappa`` minimized (convex, since the LMI is
  homogeneous the lower bound can be fixed to ``I``).
* :func:`lmi_map`: feasibility and minimal ``mu`` over a ``(sigma, h)`` grid (one compiled cvxpy problem,
  re-solved with new parameter values).
* :func:`verify_gains`: a given gain pair checked by the analysis LMI (20) and by the rightmost
  characteristic roots of ``det(sI - A0 - A1 exp(-sh)) = 0`` (Chebyshev pseudospectral discretization of the
  infinitesimal generator, refined by Newton's method).
* :func:`sweep_disturbance` / :func:`disturbance_gamma`: the frequency sweep of §4.1 and the bound gamma of
  the disturbance actually applied.

Strict inequalities are explicit margins ``eps I``; every solver status outside ``{optimal}`` raises
:class:`~labsuite.errors.DesignError` naming it (``optimal_inaccurate`` is accepted only when the certificate,
re-computed in numpy after the solve, holds).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from labsuite.control.design._checks import as_matrix, check_square, raise_if
from labsuite.errors import DesignError, InputError

__all__ = [
    "Certificate", "PracticalStability", "Theorem1Result", "Proposition1Result", "LMIMap", "DelaySpectrum",
    "GainVerification", "theorem1", "proposition1", "minimize_mu", "lmi_map", "augment", "delay_spectrum",
    "verify_gains", "verify_map", "sweep_disturbance", "disturbance_gamma", "simulate_delay_system",
]

#: Default strictness margin of the LMIs (the matrices are normalized so that P >= I or Q0 >= I).
EPS = 1e-6
ACCEPTED = ("optimal",)


# ---------------------------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Certificate:
    """Minimum eigenvalues re-computed in numpy after the solve.

    Parameters
    ----------
    lmi_max_eig : float
        Largest eigenvalue of ``M + 2 sigma N`` (must be < 0).
    P_min_eig, Q_min_eig : float
        Smallest eigenvalues of the Lyapunov-Krasovskii matrices (must be > 0).
    valid : bool
        All three strict inequalities hold.
    solver : str
        Solver used.
    status : str
        cvxpy status.
    solve_time_s : float
        Wall time of the solve (including cvxpy compilation).
    """

    lmi_max_eig: float
    P_min_eig: float
    Q_min_eig: float
    valid: bool
    solver: str
    status: str
    solve_time_s: float

    def to_dict(self) -> dict:
        """JSON-serializable."""
        return dict(vars(self))


@dataclass(frozen=True)
class PracticalStability:
    """The practical-stability quantities of Theorem 1 (eq. 8, 9, 12) for given ``P, Q, sigma, h``.

    Parameters
    ----------
    P, Q : ndarray
        Lyapunov-Krasovskii matrices (for Proposition 1: ``P = Q0^-1``, ``Q = Q0^-1 Q1 Q0^-1``).
    sigma : float
        Decay rate in 1/s.
    h_s : float
        Delay in s.
    """

    P: np.ndarray
    Q: np.ndarray
    sigma: float
    h_s: float

    @property
    def lam_max_P(self) -> float:
        """Largest eigenvalue of P."""
        return float(np.max(np.linalg.eigvalsh(self.P)))

    @property
    def lam_min_P(self) -> float:
        """Smallest eigenvalue of P."""
        return float(np.min(np.linalg.eigvalsh(self.P)))

    @property
    def lam_max_Q(self) -> float:
        """Largest eigenvalue of Q."""
        return float(np.max(np.linalg.eigvalsh(self.Q)))

    def mu_bound(self, gamma: float) -> float:
        """Infimum of the certified ultimate bound: ``mu > gamma lam_max(P) / (sigma lam_min(P))`` (8)/(16)."""
        return float(gamma * self.lam_max_P / (self.sigma * self.lam_min_P))

    def c1(self, gamma: float) -> float:
        """Initial-function norm below which ``T = 0`` (9)/(17)."""
        return float(gamma * self.lam_max_P / (self.sigma * self._alpha()))

    def _alpha(self) -> float:
        return float(np.sqrt(self.lam_min_P * (self.lam_max_P + self.h_s * self.lam_max_Q)))

    def settling_time_s(self, gamma: float, phi_norm: float, mu: float) -> float:
        """Time ``T`` after which ``||x(t)|| <= mu`` (9)/(17), for ``mu`` above :meth:`mu_bound`.

        Raises
        ------
        InputError
            If ``mu <= mu_bound(gamma)`` (the bound (12) never reaches it).
        """
        mb = self.mu_bound(gamma)
        if not mu > mb:
            raise InputError(f"mu = {mu:g} must exceed the certified bound {mb:.6g} (eq. 16)")
        if phi_norm <= self.c1(gamma):
            return 0.0
        lm, lM = self.lam_min_P, self.lam_max_P
        num = self.sigma * self._alpha() * phi_norm - gamma * lM
        den = self.sigma * mu * lm - gamma * lM
        return float(np.log(num / den) / self.sigma)

    def bound(self, t_s, gamma: float, phi_norm: float) -> np.ndarray:
        """The bound (12)/(18) on ``||x(t)||`` for ``t >= 0``."""
        t = np.asarray(t_s, float)
        a = np.sqrt(self.lam_max_P + self.h_s * self.lam_max_Q) / np.sqrt(self.lam_min_P)
        e = np.exp(-self.sigma * t)
        return a * e * phi_norm + self.mu_bound(gamma) * (1 - e)


@dataclass(frozen=True)
class Theorem1Result:
    """Result of :func:`theorem1`: ``P, Q`` with the certificate and the practical-stability quantities."""

    P: np.ndarray
    Q: np.ndarray
    certificate: Certificate
    stability: PracticalStability

    def to_dict(self, gamma: float | None = None) -> dict:
        """JSON-serializable."""
        out = {"P": self.P.tolist(), "Q": self.Q.tolist(), "certificate": self.certificate.to_dict(),
               "cond_P": float(np.linalg.cond(self.P))}
        if gamma is not None:
            out["mu_bound"] = self.stability.mu_bound(gamma)
        return out


@dataclass(frozen=True)
class Proposition1Result:
    """Result of :func:`proposition1` / :func:`minimize_mu`.

    Parameters
    ----------
    K0, K1 : ndarray, shape (m, n + p)
        Gains of ``u = K0 z(t) + K1 z(t - h)``, ``z = [x; int y]``.
    Q0, Q1 : ndarray
        LMI variables (``Q0 = P^-1``, ``Q1 = P^-1 Q P^-1``).
    Y0, Y1 : ndarray
        ``Y0 = K0 Q0``, ``Y1 = K1 Q0``.
    Ahat, Bhat : ndarray
        The augmented plant.
    sigma, h_s : float
        Design values.
    certificate : Certificate
        Of the design LMI (14).
    stability : PracticalStability
        With ``P = Q0^-1``, ``Q = Q0^-1 Q1 Q0^-1``.
    kappa : float
        Condition number of Q0 (``mu = gamma kappa / sigma``).
    """

    K0: np.ndarray
    K1: np.ndarray
    Q0: np.ndarray
    Q1: np.ndarray
    Y0: np.ndarray
    Y1: np.ndarray
    Ahat: np.ndarray
    Bhat: np.ndarray
    sigma: float
    h_s: float
    certificate: Certificate
    stability: PracticalStability
    kappa: float

    def to_dict(self, gamma: float | None = None, phi_norm: float | None = None) -> dict:
        """JSON-serializable (with ``mu``, and ``T`` for ``mu = 1.01 mu_bound`` when ``phi_norm`` is given)."""
        out = {"K0": self.K0.tolist(), "K1": self.K1.tolist(), "sigma": self.sigma, "h_s": self.h_s,
               "kappa_Q0": self.kappa, "certificate": self.certificate.to_dict(),
               "delay_free_poles": [[float(z.real), float(z.imag)] for z in
                                    np.linalg.eigvals(self.Ahat + self.Bhat @ (self.K0 + self.K1))]}
        if gamma is not None:
            mb = self.stability.mu_bound(gamma)
            out["gamma"] = gamma
            out["mu_bound"] = mb
            if phi_norm is not None:
                out["phi_norm"] = phi_norm
                out["T_s_at_1.01mu"] = self.stability.settling_time_s(gamma, phi_norm, 1.01 * mb)
        return out


# ---------------------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------------------
def _check_sigma_h(problems: list[str], sigma, h_s) -> None:
    if not (np.isfinite(sigma) and sigma > 0):
        problems.append(f"sigma: {sigma!r}, expected a decay rate > 0 (1/s)")
    if not (np.isfinite(h_s) and h_s >= 0):
        problems.append(f"h_s: {h_s!r}, expected a delay >= 0 s")


#: Options passed to the cvxpy solvers (see :func:`_solve`).
_SOLVER_OPTIONS = {"CLARABEL": {"max_threads": 1}}


def _solve(prob, solver: str | None):
    import cvxpy as cp

    order = [solver] if solver else ["CLARABEL", "SCS"]
    last = None
    failed: list[str] = []
    for s in order:
        if s not in cp.installed_solvers():
            last = f"solver {s} not installed"
            failed.append(f"{s} not installed")
            continue
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                # cvxpy warns on inaccurate solutions; the status is checked explicitly by the caller and the
                # certificate re-verified in numpy, so the warning carries no extra information.
                warnings.simplefilter("ignore", UserWarning)
                # Clarabel single-threaded: its default thread pool (max_threads = 0: all cores) does not
                # survive fork(), so an experiment worker forked after an LMI solve in the parent would hang
                # in its first solve; these SDPs are small (<= 24 x 24), a pool brings nothing.
                prob.solve(solver=s, **_SOLVER_OPTIONS.get(s, {}))
        except cp.SolverError as exc:
            last = f"{s}: {exc}"
            failed.append(f"{s} failed: {str(exc).splitlines()[0]}")
            continue
        name = s if not failed else f"{s} (fallback; {'; '.join(failed)})"
        return name, prob.status, time.perf_counter() - t0
    raise DesignError(f"no SDP solver could solve the LMI ({last}); install clarabel or scs")


def _lmi_matrix(A0P, A1P, P, Q, sigma, h):
    """[[A0P + A0P' + Q + 2 sigma P, A1P], [A1P', -exp(-2 sigma h) Q]] in numpy."""
    top = np.hstack([A0P + A0P.T + Q + 2 * sigma * P, A1P])
    bot = np.hstack([A1P.T, -np.exp(-2 * sigma * h) * Q])
    M = np.vstack([top, bot])
    return 0.5 * (M + M.T)


def _certificate(M, P, Q, solver, status, t) -> Certificate:
    lmax = float(np.max(np.linalg.eigvalsh(M)))
    pmin = float(np.min(np.linalg.eigvalsh(0.5 * (P + P.T))))
    qmin = float(np.min(np.linalg.eigvalsh(0.5 * (Q + Q.T))))
    return Certificate(lmi_max_eig=lmax, P_min_eig=pmin, Q_min_eig=qmin, valid=lmax < 0 and pmin > 0 and qmin > 0,
                       solver=solver, status=status, solve_time_s=float(t))


def _accept(cert: Certificate, what: str) -> None:
    if cert.status not in ACCEPTED and not (cert.status == "optimal_inaccurate" and cert.valid):
        raise DesignError(f"{what}: solver {cert.solver} returned status '{cert.status}' (accepted: optimal; "
                          "optimal_inaccurate only with a re-verified certificate)")
    if not cert.valid:
        raise DesignError(f"{what}: solver status '{cert.status}' but the certificate fails in numpy "
                          f"(max eig of the LMI {cert.lmi_max_eig:.3e}, min eig P {cert.P_min_eig:.3e}, "
                          f"Q {cert.Q_min_eig:.3e})")


# ---------------------------------------------------------------------------------------------------------
# Theorem 1 (analysis)
# ---------------------------------------------------------------------------------------------------------
def theorem1(A0, A1, h_s: float, sigma: float, *, eps: float = EPS, solver: str | None = None) -> Theorem1Result:
    """Theorem 1: practical stability of ``x' = A0 x(t) + A1 x(t - h) + eta`` with decay ``sigma``.

    Solves ``M(P, Q) + 2 sigma N(P) <= -eps I``, ``P >= I`` (normalization: the LMI is homogeneous),
    ``Q >= eps I`` minimizing ``trace(P) + trace(Q)`` (a bounded, well-centred certificate).

    Parameters
    ----------
    A0, A1 : array_like, shape (n, n)
        Undelayed and delayed state matrices.
    h_s : float
        Delay in s, >= 0.
    sigma : float
        Decay rate in 1/s, > 0.
    eps : float
        Strictness margin.
    solver : str, optional
        cvxpy solver name (default CLARABEL, falling back to SCS).

    Returns
    -------
    Theorem1Result

    Raises
    ------
    InputError
        Shapes or values wrong.
    DesignError
        Infeasible (status named) or certificate not confirmed.
    """
    import cvxpy as cp

    problems: list[str] = []
    A0 = as_matrix(problems, "A0", A0)
    n = A0.shape[0] if A0 is not None else None
    if A0 is not None and A0.shape[0] != A0.shape[1]:
        problems.append(f"A0: shape {A0.shape}, expected square")
    A1 = as_matrix(problems, "A1", A1, rows=n, cols=n)
    _check_sigma_h(problems, sigma, h_s)
    raise_if(problems)
    P = cp.Variable((n, n), symmetric=True)
    Q = cp.Variable((n, n), symmetric=True)
    decay = float(np.exp(-2 * sigma * h_s))
    M = cp.bmat([[P @ A0 + A0.T @ P + Q + 2 * sigma * P, P @ A1], [A1.T @ P, -decay * Q]])
    I2 = np.eye(2 * n)
    cons = [0.5 * (M + M.T) << -eps * I2, P >> np.eye(n), Q >> eps * np.eye(n)]
    prob = cp.Problem(cp.Minimize(cp.trace(P) + cp.trace(Q)), cons)
    name, status, t = _solve(prob, solver)
    if P.value is None:
        raise DesignError(f"theorem1: solver {name} returned status '{status}' (sigma = {sigma:g}, h = {h_s:g} s): "
                          "no P, Q certify practical stability")
    Pv, Qv = 0.5 * (P.value + P.value.T), 0.5 * (Q.value + Q.value.T)
    cert = _certificate(_lmi_matrix(Pv @ A0, Pv @ A1, Pv, Qv, sigma, h_s), Pv, Qv, name, status, t)
    _accept(cert, "theorem1")
    return Theorem1Result(P=Pv, Q=Qv, certificate=cert,
                          stability=PracticalStability(P=Pv, Q=Qv, sigma=float(sigma), h_s=float(h_s)))


# ---------------------------------------------------------------------------------------------------------
# Proposition 1 (design)
# ---------------------------------------------------------------------------------------------------------
def augment(A, B, C) -> tuple[np.ndarray, np.ndarray]:
    """``Ahat = [[A, 0], [C, 0]]``, ``Bhat = [[B], [0]]`` of Proposition 1 (state ``z = [x; int y]``)."""
    problems: list[str] = []
    A = check_square(problems, "A", as_matrix(problems, "A", A))
    n = A.shape[0] if A is not None else None
    B = as_matrix(problems, "B", B, rows=n)
    C = as_matrix(problems, "C", C, cols=n)
    raise_if(problems)
    p, m = C.shape[0], B.shape[1]
    Ahat = np.block([[A, np.zeros((n, p))], [C, np.zeros((p, p))]])
    Bhat = np.vstack([B, np.zeros((p, m))])
    return Ahat, Bhat


class _DesignProblem:
    """The LMI (14) compiled once with cvxpy parameters ``2 sigma`` and ``exp(-2 sigma h)``."""

    def __init__(self, Ahat, Bhat, *, eps: float, minimize_kappa: bool, kappa_max: float,
                 polish_slack: float = 1e-3):
        import cvxpy as cp

        N, m = Bhat.shape
        self.N, self.m = N, m
        self.Q0 = cp.Variable((N, N), symmetric=True)
        self.Q1 = cp.Variable((N, N), symmetric=True)
        self.Y0 = cp.Variable((m, N))
        self.Y1 = cp.Variable((m, N))
        self.two_sigma = cp.Parameter(nonneg=True)
        self.decay = cp.Parameter(nonneg=True)
        self.kappa = cp.Variable() if minimize_kappa else None
        Q0, Q1, Y0, Y1 = self.Q0, self.Q1, self.Y0, self.Y1
        top_left = Ahat @ Q0 + Bhat @ Y0 + Q0 @ Ahat.T + Y0.T @ Bhat.T + Q1 + self.two_sigma * Q0
        M = cp.bmat([[top_left, Bhat @ Y1], [Y1.T @ Bhat.T, -self.decay * Q1]])
        I = np.eye(N)
        cons = [0.5 * (M + M.T) << -eps * np.eye(2 * N), Q0 >> I, Q1 >> eps * I]
        self.polish = None
        self.polish_slack = polish_slack
        if minimize_kappa:
            # The optimum lies on the boundary of the LMI (max eigenvalue = -eps up to the solver tolerance,
            # which for kappa ~ 1e4 exceeds eps); a second, pure-feasibility solve with kappa capped at
            # (1 + polish_slack) kappa* returns an interior point whose certificate holds in numpy.
            self.kappa_cap = cp.Parameter(nonneg=True)
            self.polish = cp.Problem(cp.Minimize(0), [*cons, Q0 << self.kappa_cap * I])
            cons += [Q0 << self.kappa * I]
            obj = cp.Minimize(self.kappa)
        else:
            # Pure feasibility (as the paper's YALMIP call), normalized by Q0 >= I and kept bounded by
            # Q0 <= kappa_max I; the interior-point solver returns a central point of the feasible set.
            # (Minimizing trace(Q0) instead drives Q0 -> I and the gains to ~1e5.)
            cons += [Q0 << kappa_max * I]
            obj = cp.Minimize(0)
        self.prob = cp.Problem(obj, cons)
        self.Ahat, self.Bhat = Ahat, Bhat

    def solve(self, sigma: float, h: float, solver: str | None):
        self.two_sigma.value = 2.0 * sigma
        self.decay.value = float(np.exp(-2 * sigma * h))
        name, status, t = _solve(self.prob, solver)
        if self.polish is None or self.kappa.value is None or status not in ("optimal", "optimal_inaccurate"):
            return name, status, t
        saved = [v.value for v in (self.Q0, self.Q1, self.Y0, self.Y1)]
        self.kappa_cap.value = float(self.kappa.value) * (1.0 + self.polish_slack)
        name2, status2, t2 = _solve(self.polish, solver)
        if self.Q0.value is None or status2 not in ("optimal", "optimal_inaccurate"):
            for v, val in zip((self.Q0, self.Q1, self.Y0, self.Y1), saved, strict=True):
                v.value = val
            return name, status, t + t2
        return name2, status2, t + t2

    def result(self, sigma, h, name, status, t, what) -> Proposition1Result:
        if self.Q0.value is None:
            raise DesignError(f"{what}: solver {name} returned status '{status}' (sigma = {sigma:g}, "
                              f"h = {h:g} s): the LMI (14) has no solution")
        Q0 = 0.5 * (self.Q0.value + self.Q0.value.T)
        Q1 = 0.5 * (self.Q1.value + self.Q1.value.T)
        Y0, Y1 = self.Y0.value, self.Y1.value
        A, B = self.Ahat, self.Bhat
        tl = A @ Q0 + B @ Y0
        M = _lmi_matrix(tl, B @ Y1, Q0, Q1, sigma, h)
        cert = _certificate(M, Q0, Q1, name, status, t)
        _accept(cert, what)
        Q0inv = np.linalg.inv(Q0)
        K0, K1 = Y0 @ Q0inv, Y1 @ Q0inv
        P = 0.5 * (Q0inv + Q0inv.T)
        Q = Q0inv @ Q1 @ Q0inv
        ev = np.linalg.eigvalsh(Q0)
        return Proposition1Result(K0=K0, K1=K1, Q0=Q0, Q1=Q1, Y0=Y0, Y1=Y1, Ahat=A, Bhat=B, sigma=float(sigma),
                                  h_s=float(h), certificate=cert,
                                  stability=PracticalStability(P=P, Q=0.5 * (Q + Q.T), sigma=float(sigma),
                                                               h_s=float(h)),
                                  kappa=float(ev[-1] / ev[0]))


def _design_inputs(A, B, C, h_s, sigma):
    problems: list[str] = []
    A = as_matrix(problems, "A", A)
    n = A.shape[0] if A is not None else None
    if A is not None and A.shape[0] != A.shape[1]:
        problems.append(f"A: shape {A.shape}, expected square")
    B = as_matrix(problems, "B", B, rows=n)
    C = as_matrix(problems, "C", C, cols=n)
    _check_sigma_h(problems, sigma, h_s)
    raise_if(problems)
    return augment(A, B, C)


def proposition1(A, B, C, h_s: float, sigma: float, *, eps: float = EPS, kappa_max: float = 1e6,
                 solver: str | None = None) -> Proposition1Result:
    """Proposition 1: delayed PI gains ``u = K0 z(t) + K1 z(t - h)`` from the LMI (14).

    Parameters
    ----------
    A : array_like, shape (n, n)
        Plant state matrix (linearized, eq. 27/29).
    B : array_like, shape (n, m)
        Input matrix.
    C : array_like, shape (p, n)
        Output matrix (outputs whose integral is fed back).
    h_s : float
        Delay in s.
    sigma : float
        Decay rate in 1/s.
    eps : float
        Strictness margin (the LMI is normalized by ``Q0 >= I``).
    kappa_max : float
        Upper bound ``Q0 <= kappa_max I`` that keeps the feasibility problem bounded.
    solver : str, optional
        cvxpy solver (CLARABEL, falling back to SCS).

    Returns
    -------
    Proposition1Result

    Raises
    ------
    DesignError
        Infeasible or solver failure (status named), or the numpy certificate fails.
    """
    Ahat, Bhat = _design_inputs(A, B, C, h_s, sigma)
    dp = _DesignProblem(Ahat, Bhat, eps=eps, minimize_kappa=False, kappa_max=kappa_max)
    return dp.result(sigma, h_s, *dp.solve(sigma, h_s, solver), "proposition1")


def minimize_mu(A, B, C, h_s: float, sigma: float, *, eps: float = EPS, solver: str | None = None,
                polish_slack: float = 1e-3) -> Proposition1Result:
    """Proposition 1 with the smallest certified ``mu``: minimize ``kappa`` s.t. ``I <= Q0 <= kappa I``.

    ``mu = gamma lam_max(Q0^-1) / (sigma lam_min(Q0^-1)) = gamma cond(Q0) / sigma`` (eq. 16), and the LMI is
    homogeneous, so fixing the lower bound to ``I`` makes the problem a single convex SDP. The optimum is then
    polished by a feasibility solve with ``kappa <= (1 + polish_slack) kappa*`` so that the certificate is an
    interior point (the reported ``kappa`` is that of the returned ``Q0``, at most ``polish_slack`` above the
    optimum).

    Parameters and errors as :func:`proposition1`; ``polish_slack`` is the relative slack of the polish.
    """
    Ahat, Bhat = _design_inputs(A, B, C, h_s, sigma)
    dp = _DesignProblem(Ahat, Bhat, eps=eps, minimize_kappa=True, kappa_max=np.inf, polish_slack=polish_slack)
    return dp.result(sigma, h_s, *dp.solve(sigma, h_s, solver), "minimize_mu")


@dataclass(frozen=True)
class LMIMap:
    """Feasibility and minimal certified ``mu`` over a ``(sigma, h)`` grid (data for a heat map).

    Parameters
    ----------
    sigmas : ndarray
        Decay rates in 1/s (rows).
    hs_s : ndarray
        Delays in s (columns).
    feasible : ndarray of bool
        Certified feasible points.
    kappa : ndarray
        Minimal condition number of Q0 (NaN where infeasible).
    mu : ndarray
        ``gamma kappa / sigma`` (NaN where infeasible).
    status : ndarray of str
        Solver status per point.
    gamma : float
        Disturbance bound used for ``mu``.
    elapsed_s : float
        Total wall time.
    """

    sigmas: np.ndarray
    hs_s: np.ndarray
    feasible: np.ndarray
    kappa: np.ndarray
    mu: np.ndarray
    status: np.ndarray
    gamma: float
    elapsed_s: float

    def to_dict(self) -> dict:
        """JSON-serializable (NaN -> None)."""
        def clean(a):
            return [[(float(v) if np.isfinite(v) else None) for v in row] for row in a]
        return {"sigmas": self.sigmas.tolist(), "hs_s": self.hs_s.tolist(), "feasible": self.feasible.tolist(),
                "kappa": clean(self.kappa), "mu": clean(self.mu), "status": self.status.tolist(),
                "gamma": self.gamma, "elapsed_s": self.elapsed_s}


def lmi_map(A, B, C, *, sigmas: Sequence[float], hs_s: Sequence[float], gamma: float, eps: float = EPS,
            solver: str | None = None, polish_slack: float = 1e-3) -> LMIMap:
    """Minimal-mu design over a grid of ``(sigma, h)``; infeasible points are recorded, not raised.

    Parameters
    ----------
    A, B, C : array_like
        Plant (as :func:`proposition1`).
    sigmas : sequence of float
        Decay rates in 1/s, > 0.
    hs_s : sequence of float
        Delays in s, >= 0.
    gamma : float
        Disturbance bound (e.g. from :func:`disturbance_gamma`).
    eps : float
        Strictness margin.
    solver : str, optional
        cvxpy solver.
    polish_slack : float
        As :func:`minimize_mu`.

    Returns
    -------
    LMIMap
    """
    S = np.asarray(sigmas, float).ravel()
    H = np.asarray(hs_s, float).ravel()
    problems: list[str] = []
    if S.size == 0 or np.any(~(S > 0)):
        problems.append("sigmas: expected a non-empty list of decay rates > 0")
    if H.size == 0 or np.any(~(H >= 0)):
        problems.append("hs_s: expected a non-empty list of delays >= 0 s")
    raise_if(problems)
    Ahat, Bhat = _design_inputs(A, B, C, float(H[0]), float(S[0]))
    dp = _DesignProblem(Ahat, Bhat, eps=eps, minimize_kappa=True, kappa_max=np.inf, polish_slack=polish_slack)
    feas = np.zeros((S.size, H.size), bool)
    kap = np.full((S.size, H.size), np.nan)
    stat = np.empty((S.size, H.size), dtype=object)
    t0 = time.perf_counter()
    for i, s in enumerate(S):
        for j, h in enumerate(H):
            name, status, t = dp.solve(float(s), float(h), solver)
            try:
                res = dp.result(float(s), float(h), name, status, t, "lmi_map")
            except DesignError:
                stat[i, j] = status
                continue
            stat[i, j] = status
            feas[i, j] = True
            kap[i, j] = res.kappa
    mu = gamma * kap / S[:, None]
    return LMIMap(sigmas=S, hs_s=H, feasible=feas, kappa=kap, mu=mu, status=stat.astype(str), gamma=float(gamma),
                  elapsed_s=time.perf_counter() - t0)


def verify_map(A0, A1, *, sigmas: Sequence[float], hs_s: Sequence[float], eps: float = EPS,
               solver: str | None = None) -> LMIMap:
    """Theorem 1 (analysis LMI) for a fixed closed loop over a ``(sigma, h)`` grid.

    Unlike :func:`lmi_map` (where the undelayed gain is free, so feasibility hardly depends on ``h``), the
    loop ``A0 = Ahat + Bhat K0``, ``A1 = Bhat K1`` is fixed here, so the map shows up to which decay rate a
    given gain pair is certified for each delay. ``kappa`` is the condition number of the certificate ``P``
    (``mu = gamma kappa / sigma``, with ``gamma`` = 1 in the returned ``mu``).

    Parameters
    ----------
    A0, A1 : array_like, shape (n, n)
        Closed-loop matrices (e.g. :attr:`GainVerification.A0`, ``A1``).
    sigmas, hs_s : sequence of float
        Grid.
    eps : float
        Strictness margin.
    solver : str, optional
        cvxpy solver.

    Returns
    -------
    LMIMap
    """
    import cvxpy as cp

    S = np.asarray(sigmas, float).ravel()
    H = np.asarray(hs_s, float).ravel()
    A0 = np.asarray(A0, float)
    A1 = np.asarray(A1, float)
    n = A0.shape[0]
    P = cp.Variable((n, n), symmetric=True)
    Q = cp.Variable((n, n), symmetric=True)
    two_sigma = cp.Parameter(nonneg=True)
    decay = cp.Parameter(nonneg=True)
    M = cp.bmat([[P @ A0 + A0.T @ P + Q + two_sigma * P, P @ A1], [A1.T @ P, -decay * Q]])
    prob = cp.Problem(cp.Minimize(cp.trace(P) + cp.trace(Q)),
                      [0.5 * (M + M.T) << -eps * np.eye(2 * n), P >> np.eye(n), Q >> eps * np.eye(n)])
    feas = np.zeros((S.size, H.size), bool)
    kap = np.full((S.size, H.size), np.nan)
    stat = np.empty((S.size, H.size), dtype=object)
    t0 = time.perf_counter()
    for i, sg in enumerate(S):
        for j, h in enumerate(H):
            two_sigma.value = 2 * float(sg)
            decay.value = float(np.exp(-2 * sg * h))
            name, status, t = _solve(prob, solver)
            stat[i, j] = status
            if P.value is None:
                continue
            Pv, Qv = 0.5 * (P.value + P.value.T), 0.5 * (Q.value + Q.value.T)
            cert = _certificate(_lmi_matrix(Pv @ A0, Pv @ A1, Pv, Qv, float(sg), float(h)), Pv, Qv, name, status, t)
            try:
                _accept(cert, "verify_map")
            except DesignError:
                continue
            feas[i, j] = True
            kap[i, j] = float(np.linalg.cond(Pv))
    return LMIMap(sigmas=S, hs_s=H, feasible=feas, kappa=kap, mu=kap / S[:, None], status=stat.astype(str),
                  gamma=1.0, elapsed_s=time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------------------------
# Spectrum of the delay system
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DelaySpectrum:
    """Rightmost characteristic roots of ``det(sI - A0 - A1 exp(-s h)) = 0``.

    Parameters
    ----------
    roots : ndarray
        Newton-refined roots, sorted by real part, rightmost first (rad/s).
    residuals : ndarray
        ``sigma_min(sI - A0 - A1 exp(-sh)) / max(1, ||A0|| + ||A1||)`` at each root.
    n_nodes : int
        Chebyshev nodes per state used for the discretization.
    """

    roots: np.ndarray
    residuals: np.ndarray
    n_nodes: int

    @property
    def abscissa(self) -> float:
        """Real part of the rightmost root (the decay rate bound: stable iff < 0)."""
        return float(self.roots[0].real)


def _cheb(N: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev differentiation matrix and nodes on [-1, 1] (Trefethen, Spectral Methods in MATLAB)."""
    x = np.cos(np.pi * np.arange(N + 1) / N)
    c = np.hstack([2.0, np.ones(N - 1), 2.0]) * (-1.0) ** np.arange(N + 1)
    X = np.tile(x, (N + 1, 1)).T
    dX = X - X.T
    D = np.outer(c, 1.0 / c) / (dX + np.eye(N + 1))
    D -= np.diag(D.sum(axis=1))
    return D, x


def delay_spectrum(A0, A1, h_s: float, *, n_nodes: int = 20, n_roots: int = 6) -> DelaySpectrum:
    """Rightmost roots of the delay system by pseudospectral discretization plus Newton refinement.

    The infinitesimal generator on ``C([-h, 0])`` is collocated at ``n_nodes + 1`` Chebyshev points
    (Breda, Maset, Vermiglio 2005); its rightmost eigenvalues converge spectrally to the characteristic
    roots and are polished by Newton's method on ``det`` (``s <- s - 1 / tr(Delta^-1 Delta')``).

    Parameters
    ----------
    A0, A1 : array_like, shape (n, n)
        Matrices of ``x' = A0 x(t) + A1 x(t - h)``.
    h_s : float
        Delay in s, >= 0 (``h = 0``: the eigenvalues of ``A0 + A1``).
    n_nodes : int
        Chebyshev degree.
    n_roots : int
        Number of rightmost roots returned.

    Returns
    -------
    DelaySpectrum
    """
    problems: list[str] = []
    A0 = as_matrix(problems, "A0", A0)
    n = A0.shape[0] if A0 is not None else None
    A1 = as_matrix(problems, "A1", A1, rows=n, cols=n)
    if not (np.isfinite(h_s) and h_s >= 0):
        problems.append(f"h_s: {h_s!r}, expected a delay >= 0 s")
    raise_if(problems)
    I = np.eye(n)
    scale = max(1.0, np.linalg.norm(A0, 2) + np.linalg.norm(A1, 2))

    def char(s):
        return s * I - A0 - A1 * np.exp(-s * h_s)

    if h_s == 0:
        cand = np.linalg.eigvals(A0 + A1)
    else:
        D, x = _cheb(n_nodes)
        Dh = (2.0 / h_s) * D  # theta = h (x - 1) / 2: node 0 is theta = 0, node N is theta = -h
        big = np.kron(Dh, I)
        big[:n, :] = 0.0
        big[:n, :n] = A0
        big[:n, n_nodes * n:] = A1
        cand = np.linalg.eigvals(big)
    cand = cand[np.argsort(-cand.real)][: 3 * n_roots + 2]
    roots, res = [], []
    for s in cand:
        for _ in range(50):
            if h_s == 0:
                break
            Dm = char(s)
            dD = I + h_s * A1 * np.exp(-s * h_s)
            try:
                step = 1.0 / np.trace(np.linalg.solve(Dm, dD))
            except np.linalg.LinAlgError:
                break
            s = s - step
            if abs(step) < 1e-13 * max(1.0, abs(s)):
                break
        r = float(np.linalg.svd(char(s), compute_uv=False)[-1] / scale)
        if not any(abs(s - q) < 1e-8 * max(1.0, abs(s)) for q in roots):
            roots.append(complex(s))
            res.append(r)
    order = np.argsort([-z.real for z in roots])[:n_roots]
    return DelaySpectrum(roots=np.array(roots)[order], residuals=np.array(res)[order], n_nodes=n_nodes)


@dataclass(frozen=True)
class GainVerification:
    """A gain pair checked two ways.

    Parameters
    ----------
    lmi : Theorem1Result or None
        Analysis LMI (20) on the closed loop (None when infeasible).
    lmi_status : str
        ``"certified"`` or the error message.
    spectrum : DelaySpectrum
        Rightmost roots of the closed-loop delay system.
    delay_free_abscissa : float
        Rightmost eigenvalue real part of ``Ahat + Bhat (K0 + K1)`` (h = 0).
    A0, A1 : ndarray
        Closed-loop ``Ahat + Bhat K0`` and ``Bhat K1``.
    """

    lmi: Theorem1Result | None
    lmi_status: str
    spectrum: DelaySpectrum
    delay_free_abscissa: float
    A0: np.ndarray
    A1: np.ndarray

    def to_dict(self, gamma: float | None = None) -> dict:
        """JSON-serializable."""
        return {"lmi_status": self.lmi_status, "lmi": self.lmi.to_dict(gamma) if self.lmi else None,
                "spectral_abscissa": self.spectrum.abscissa,
                "rightmost_roots": [[float(z.real), float(z.imag)] for z in self.spectrum.roots],
                "delay_free_abscissa": self.delay_free_abscissa}


def verify_gains(A, B, C, K0, K1, h_s: float, sigma: float, *, eps: float = EPS, solver: str | None = None
                 ) -> GainVerification:
    """Check ``u = K0 z(t) + K1 z(t - h)`` by the analysis LMI (20) and by the delay-system spectrum.

    Parameters
    ----------
    A, B, C : array_like
        Plant (as :func:`proposition1`).
    K0, K1 : array_like, shape (m, n + p)
        Gains (e.g. ``labsuite.models.helicopter.PAPER_K0``, ``PAPER_K1``).
    h_s, sigma : float
        Delay (s) and decay rate (1/s) of the LMI.
    eps : float
        Strictness margin.
    solver : str, optional
        cvxpy solver.

    Returns
    -------
    GainVerification
    """
    Ahat, Bhat = _design_inputs(A, B, C, h_s, sigma)
    N, m = Bhat.shape
    problems: list[str] = []
    K0 = as_matrix(problems, "K0", K0, rows=m, cols=N)
    K1 = as_matrix(problems, "K1", K1, rows=m, cols=N)
    raise_if(problems)
    A0 = Ahat + Bhat @ K0
    A1 = Bhat @ K1
    try:
        lmi = theorem1(A0, A1, h_s, sigma, eps=eps, solver=solver)
        status = "certified"
    except DesignError as exc:
        lmi, status = None, str(exc)
    spec = delay_spectrum(A0, A1, h_s)
    dfa = float(np.max(np.linalg.eigvals(A0 + A1).real))
    return GainVerification(lmi=lmi, lmi_status=status, spectrum=spec, delay_free_abscissa=dfa, A0=A0, A1=A1)


# ---------------------------------------------------------------------------------------------------------
# Disturbance of §4.1 and a DDE simulation
# ---------------------------------------------------------------------------------------------------------
def sweep_disturbance(t_s, *, G: float = 0.003, T_rec_s: float = 500.0, omega_min_rad_s: float = 0.3,
                      omega_max_rad_s: float = 12.0, q1: float = 4.0, q2: float = 0.0187) -> np.ndarray:
    """Automatic frequency sweep ``eta_j(t) = G sin(vartheta(t))`` of §4.1.

    ``omega(t) = omega_min + q2 (exp(q1 t / T_rec) - 1) (omega_max - omega_min)`` and ``vartheta(t)`` is its
    integral from 0 to ``t`` (the text's upper limit ``T_rec`` is read as ``t``, otherwise the phase is
    constant), in closed form ``omega_min t + (omega_max - omega_min) q2 (T_rec/q1 (exp(q1 t/T_rec) - 1) - t)``.

    Parameters
    ----------
    t_s : array_like
        Times in s.
    G : float
        Amplitude (rad/s^2 for the helicopter's accelerations).
    T_rec_s, omega_min_rad_s, omega_max_rad_s, q1, q2 : float
        Sweep parameters (paper values by default).

    Returns
    -------
    ndarray
        ``eta_j(t)``.
    """
    t = np.asarray(t_s, float)
    dw = omega_max_rad_s - omega_min_rad_s
    phase = omega_min_rad_s * t + dw * q2 * (T_rec_s / q1 * np.expm1(q1 * t / T_rec_s) - t)
    return G * np.sin(phase)


def disturbance_gamma(eta_hat) -> float:
    """``gamma = sup_t ||eta_hat(t)||`` (Euclidean norm per sample) of a sampled disturbance, shape (N, n)."""
    E = np.atleast_2d(np.asarray(eta_hat, float))
    if E.size == 0 or not np.all(np.isfinite(E)):
        raise InputError("eta_hat: expected a non-empty finite array of shape (N, n)")
    return float(np.max(np.linalg.norm(E, axis=1)))


def simulate_delay_system(A0, A1, h_s: float, phi, *, t_final_s: float, steps_per_delay: int = 20,
                          eta=None) -> tuple[np.ndarray, np.ndarray]:
    """Integrate ``x' = A0 x(t) + A1 x(t - h) + eta(t)`` with constant initial function ``phi`` on ``[-h, 0]``.

    Fixed step ``dt = h / steps_per_delay`` (so delayed values fall on grid points), classical RK4 with the
    delayed term at half steps taken as the mean of the neighbouring grid values (second order).

    Parameters
    ----------
    A0, A1 : array_like, shape (n, n)
        Matrices.
    h_s : float
        Delay in s, > 0.
    phi : array_like, shape (n,)
        Constant initial function.
    t_final_s : float
        End time in s.
    steps_per_delay : int
        Steps per delay interval.
    eta : callable, optional
        ``eta(t) -> (n,)`` disturbance.

    Returns
    -------
    t_s : ndarray, shape (K,)
    x : ndarray, shape (K, n)
    """
    A0 = np.asarray(A0, float)
    A1 = np.asarray(A1, float)
    phi = np.asarray(phi, float).ravel()
    if not h_s > 0:
        raise InputError(f"h_s: {h_s!r}, simulate_delay_system needs a delay > 0 s")
    dt = h_s / steps_per_delay
    K = int(np.ceil(t_final_s / dt)) + 1
    d = steps_per_delay
    X = np.empty((K + d, phi.size))
    X[: d + 1] = phi
    e = (lambda t: 0.0) if eta is None else eta
    for k in range(d, K + d - 1):
        t = (k - d) * dt
        xd0, xd1 = X[k - d], X[k - d + 1]
        xdm = 0.5 * (xd0 + xd1)
        x = X[k]
        k1 = A0 @ x + A1 @ xd0 + e(t)
        k2 = A0 @ (x + 0.5 * dt * k1) + A1 @ xdm + e(t + dt / 2)
        k3 = A0 @ (x + 0.5 * dt * k2) + A1 @ xdm + e(t + dt / 2)
        k4 = A0 @ (x + dt * k3) + A1 @ xd1 + e(t + dt)
        X[k + 1] = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.arange(K) * dt, X[d:]


