"""Kalman filter block (guide §2.1 and §3.2 item 7) run at a sample time with an exact discretization.

Two modes, both in deviation variables about the operating point (``dx = x - x0``, ``du = u - u0``,
``dy = y - y0``):

* ``mode="continuous"`` (default, the guide's "filtro de Kalman de tiempo continuo"): the
  continuous observer ``dxhat' = A dxhat + B du + L (dy - C dxhat - D du)`` with the steady-state
  gain ``L`` of :func:`labsuite.control.design.kalman`, discretized exactly for ``u`` and ``y``
  held over each sample (:func:`labsuite.control.design.discretize_observer`):
  ``dxhat[k+1] = Ad dxhat[k] + Bu du[k] + By dy[k]``. The output at ``t_k`` is the observer state at
  ``t_k``, which depends on measurements up to ``t_{k-1}`` only: no direct feedthrough.
* ``mode="discrete"``: the time-varying discrete Kalman filter of the same continuous noise model,
  with ``Phi = expm(A Ts)``, the ZOH input matrix, the process covariance
  ``Qd = int_0^Ts expm(A s) G W G' expm(A' s) ds`` (Van Loan) and the measurement covariance
  ``Rd = V / Ts`` (continuous intensity averaged over a sample). It starts from the initial
  covariance ``P0`` and outputs the filtered estimate ``xhat[k|k]`` (direct feedthrough of ``y``).

In both modes the control input is used with the value applied over the previous sample (the
inputs ``u_*`` have no direct feedthrough), so an LQG loop has no algebraic loop.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.linalg as sla

from labsuite.control.blocks.feedback import _matrix
from labsuite.cosim import Block, Signal
from labsuite.errors import InputError

__all__ = ["KalmanFilter"]


class KalmanFilter(Block):
    """Runtime Kalman filter.

    Parameters
    ----------
    A, B, C, D : array_like
        Linear plant about the operating point, shapes (n, n), (n, m), (p, n), (p, m).
    L : array_like, shape (n, p), optional
        Continuous observer gain (``mode="continuous"``).
    G, W, V : array_like, optional
        Disturbance matrix (n, d), process and measurement noise intensities (``mode="discrete"``).
    x0, u0, y0 : array_like
        Operating point (absolute, in the signals' units).
    state_names, state_units, control_names, control_units, output_names, output_units : sequence of str
        Signal names; inputs are ``u_<control>`` and ``y_<output>``, outputs ``<state>_hat``.
    sample_time_s : float
        Sample time in s (> 0).
    xhat0 : array_like, optional
        Initial estimate (absolute); default ``x0``.
    P0 : array_like, optional
        Initial error covariance (``mode="discrete"``); default ``Qd``.
    mode : {"continuous", "discrete"}
        See the module docstring.
    name : str
        Block name.
    """

    def __init__(self, A, B, C, D, *, x0, u0, y0, state_names: Sequence[str], state_units: Sequence[str],
                 control_names: Sequence[str], control_units: Sequence[str], output_names: Sequence[str],
                 output_units: Sequence[str], sample_time_s: float, L=None, G=None, W=None, V=None,
                 xhat0=None, P0=None, mode: str = "continuous", name: str = "kalman"):
        from labsuite.control.design import discretize_observer

        problems: list[str] = []
        n, m, p = len(state_names), len(control_names), len(output_names)

        def mat(label, value, shape):
            return _matrix(problems, f"block '{name}': {label}", value, shape)

        A, B, C, D = mat("A", A, (n, n)), mat("B", B, (n, m)), mat("C", C, (p, n)), mat("D", D, (p, m))
        self.x0, self.u0, self.y0 = mat("x0", x0, (n,)), mat("u0", u0, (m,)), mat("y0", y0, (p,))
        self.xhat0 = self.x0.copy() if xhat0 is None else mat("xhat0", xhat0, (n,))
        if mode not in ("continuous", "discrete"):
            problems.append(f"block '{name}': mode = {mode!r}, expected 'continuous' or 'discrete'")
        if not (isinstance(sample_time_s, int | float) and np.isfinite(sample_time_s) and sample_time_s > 0):
            problems.append(f"block '{name}': sample_time_s = {sample_time_s!r}, expected > 0 s")
        if mode == "continuous":
            if L is None:
                problems.append(f"block '{name}': mode 'continuous' needs the observer gain L")
            else:
                L = mat("L", L, (n, p))
            if P0 is not None:
                problems.append(f"block '{name}': P0 is only used by mode='discrete' (the continuous "
                                "filter runs with its steady-state gain)")
        elif mode == "discrete":
            if G is None or W is None or V is None:
                problems.append(f"block '{name}': mode 'discrete' needs G, W and V")
            else:
                G = np.asarray(G, float)
                d = G.shape[1] if G.ndim == 2 else 0
                G, W, V = mat("G", G, (n, d)), mat("W", W, (d, d)), mat("V", V, (p, p))
                if P0 is not None:
                    P0 = mat("P0", P0, (n, n))
        if problems:
            raise InputError(problems)
        self.name, self.mode, self.sample_time_s = name, mode, float(sample_time_s)
        Ts = self.sample_time_s
        self._n, self._m, self._p = n, m, p
        self.A, self.B, self.C, self.D = A, B, C, D
        if mode == "continuous":
            obs = discretize_observer(A, B, C, D, L, Ts)
            self.L = np.asarray(L, float)
            self.observer = obs
            # one matrix for [dxhat; du; dy]
            self._M = np.hstack([obs.Ad, obs.Bu, obs.By])
            self._off = -(obs.Bu @ self.u0 + obs.By @ self.y0)
        else:
            Phi = sla.expm(A * Ts)
            aug = np.zeros((n + m, n + m))
            aug[:n, :n], aug[:n, n:] = A, B
            Gam = sla.expm(aug * Ts)[:n, n:]
            vl = np.zeros((2 * n, 2 * n))
            vl[:n, :n], vl[:n, n:], vl[n:, n:] = -A, G @ W @ G.T, A.T
            E = sla.expm(vl * Ts)
            Qd = E[n:, n:].T @ E[:n, n:]
            self.Phi, self.Gam, self.Qd, self.Rd = Phi, Gam, 0.5 * (Qd + Qd.T), np.asarray(V, float) / Ts
            self.G, self.W, self.V = G, np.asarray(W, float), np.asarray(V, float)
            self.P0 = self.Qd.copy() if P0 is None else np.asarray(P0, float)
        self.state_names = tuple(state_names)
        self.inputs = tuple(Signal(f"u_{c}", un, f"applied {c}") for c, un in zip(control_names, control_units,
                                                                                  strict=True))
        self.inputs += tuple(Signal(f"y_{o}", un, f"measured {o}") for o, un in zip(output_names, output_units,
                                                                                    strict=True))
        self.outputs = tuple(Signal(f"{s}_hat", un, f"estimate of {s}") for s, un in zip(state_names, state_units,
                                                                                         strict=True))
        y_names = frozenset(s.name for s in self.inputs[m:])
        self.feedthrough = frozenset() if mode == "continuous" else y_names

    @classmethod
    def from_model(cls, model, linear: dict | Any, op, *, sample_time_s: float, L=None, W=None, V=None,
                   xhat0=None, P0=None, mode: str = "continuous", name: str = "kalman") -> KalmanFilter:
        """Build from a PlantModel, its linearization (``model.linearize`` dict or a LinearModel) and ``op``."""
        get = (lambda k: linear[k]) if isinstance(linear, dict) else (lambda k: getattr(linear, k))
        ci = list(model.control_indices)
        y0 = model.eval_h(op.x0, op.u0)
        return cls(get("A"), get("B"), get("C"), get("D"), x0=op.x0, u0=np.asarray(op.u0, float)[ci], y0=y0,
                   state_names=model.state_names, state_units=[v.unit for v in model.states],
                   control_names=[model.inputs[i].name for i in ci],
                   control_units=[model.inputs[i].unit for i in ci], output_names=model.output_names,
                   output_units=[v.unit for v in model.outputs], sample_time_s=sample_time_s, L=L,
                   G=get("G"), W=W, V=V, xhat0=xhat0, P0=P0, mode=mode, name=name)

    def reset(self, *, rng: np.random.Generator, t0_s: float) -> np.ndarray:
        """Start from ``xhat0`` (and ``P0``)."""
        self._dx = self.xhat0 - self.x0
        self._z = np.empty(self._n + self._m + self._p)
        self._first = True
        if self.mode == "discrete":
            self.P = self.P0.copy()
        return self.xhat0.copy()

    def step(self, t_s: float, u: np.ndarray) -> np.ndarray:
        """One sample (see the module docstring for the two modes)."""
        n, m = self._n, self._m
        if self.mode == "continuous":
            if self._first:
                self._first = False
            else:  # advance over the previous sample: u held there is the current u input, y is y[k-1]
                z = self._z
                z[:n] = self._dx
                z[n:n + m] = u[:m]
                z[n + m:] = self._yprev
                self._dx = self._M @ z + self._off
            self._yprev = u[m:].copy()
            return self._dx + self.x0
        du, dy = u[:m] - self.u0, u[m:] - self.y0
        if self._first:
            self._first = False
        else:  # predict with the control held over the previous sample
            self._dx = self.Phi @ self._dx + self.Gam @ du
            self.P = self.Phi @ self.P @ self.Phi.T + self.Qd
        S = self.C @ self.P @ self.C.T + self.Rd
        K = np.linalg.solve(S, self.C @ self.P).T
        innov = dy - self.C @ self._dx - self.D @ du
        self._dx = self._dx + K @ innov
        ImKC = np.eye(n) - K @ self.C
        self.P = ImKC @ self.P @ ImKC.T + K @ self.Rd @ K.T  # Joseph form
        return self._dx + self.x0

    def _fast_buffers(self):
        n, m, p = self._n, self._m, self._p
        obs = self.observer
        c = (np.eye(n) - obs.Ad) @ self.x0 - obs.Bu @ self.u0 - obs.By @ self.y0
        Mc = np.ascontiguousarray(np.hstack([obs.Ad, obs.Bu, obs.By, c[:, None]]))
        z = np.zeros(n + m + p + 1)
        z[:n] = self.xhat0
        z[-1] = 1.0
        return Mc, z, z[:n], z[n:n + m], z[n + m:n + m + p]

    @property
    def c_compatible(self) -> bool:
        """Whether :meth:`c_ops` applies (continuous mode)."""
        return self.mode == "continuous"

    def c_ops(self, u: np.ndarray, y: np.ndarray, n_hits: int, *, hit_times_s=None):
        """Compiled-engine description of :meth:`kernel` (continuous mode only)."""
        if self.mode != "continuous":
            return None
        Mc, z, zx, zu, zy = self._fast_buffers()
        self._c_keep = (Mc, z)
        n, m, p = self._n, self._m, self._p
        return [{"kind": "copy", "when": "first", "n": n, "a": zx, "c": y},
                {"kind": "copy", "when": "later", "n": m, "a": u[:m], "c": zu},
                {"kind": "gemv", "when": "later", "n": n, "m": z.size, "a": Mc, "b": z, "c": y},
                {"kind": "copy", "when": "later", "n": n, "a": y, "c": zx},
                {"kind": "copy", "n": p, "a": u[m:], "c": zy}]

    def kernel(self, u: np.ndarray, y: np.ndarray):
        """In-place fast path of the continuous mode, in absolute coordinates.

        ``z = [xhat, u[k-1], y[k-1], 1]``, ``xhat[k] = [Ad, Bu, By, c] z`` with
        ``c = (I - Ad) x0 - Bu u0 - By y0`` (the deviation form of :meth:`step`, rearranged).
        """
        if self.mode != "continuous":
            return None
        Mc, z, zx, zu, zy = self._fast_buffers()
        m = self._m
        uu, uy = u[:m], u[m:]
        dot = np.dot
        first = [True]

        def run(t_s: float) -> None:
            if first[0]:
                first[0] = False
                y[:] = zx
            else:
                zu[:] = uu
                dot(Mc, z, out=y)
                zx[:] = y
            zy[:] = uy

        return run

    def parameters(self) -> dict[str, Any]:
        """Mode, sample time, gains/covariances and the initial estimate."""
        out: dict[str, Any] = {"mode": self.mode, "sample_time_s": self.sample_time_s,
                               "xhat0": self.xhat0.tolist(), "x0": self.x0.tolist()}
        if self.mode == "continuous":
            out["L"] = self.L.tolist()
            out["observer_poles_abs_max"] = float(np.max(np.abs(self.observer.poles)))
        else:
            out.update({"W": self.W.tolist(), "V": self.V.tolist(), "P0": self.P0.tolist()})
        return out
