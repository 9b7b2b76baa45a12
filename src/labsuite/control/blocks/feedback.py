"""State-feedback and delayed-PI controller blocks.

* :class:`StateFeedback`: ``u = u0 - K (x - x_ref)`` about an operating point (guide §3.2, item 6:
  "bajar x desde su punto de operación y levantar la variable manipulada"), from the true state
  (wired from the plant's state outputs) or an estimate (wired from a Kalman filter), with
  actuator saturation. ``x_ref = x0`` except for the states given a reference input.
* :class:`DelayedPI`: the paper's law (15), ``u(t) = u0 + K0 z(t) + K1 z(t - h)`` with
  ``z = [x - x0, int (y - r) dt]``, integral states and an exact delay buffer.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from labsuite.cosim import Block, Signal
from labsuite.errors import InputError

__all__ = ["StateFeedback", "DelayedPI", "saturation_arrays"]


def _clip_ufunc():
    """numpy's ``clip`` ufunc (about half the call overhead of ``np.clip``), or an equivalent."""
    try:
        from numpy._core import umath
    except ImportError:  # pragma: no cover - numpy < 2
        from numpy.core import umath
    clip = getattr(umath, "clip", None)
    if isinstance(clip, np.ufunc):
        return clip

    def fallback(y, lo, hi, out):  # pragma: no cover
        np.minimum(y, hi, out=out)
        return np.maximum(out, lo, out=out)

    return fallback


def saturation_arrays(names: Sequence[str], limits: Mapping[str, tuple[float, float]] | None,
                      problems: list[str], *, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bound arrays for ``names`` (``-inf``/``+inf`` where no limit is given)."""
    lo = np.full(len(names), -np.inf)
    hi = np.full(len(names), np.inf)
    for key, pair in (limits or {}).items():
        if key not in names:
            from labsuite.errors import suggest

            problems.append(f"{what}: limit for unknown signal '{key}'{suggest(key, names)}")
            continue
        try:
            a, b = (float(v) for v in pair)
        except (TypeError, ValueError):
            problems.append(f"{what}: limit for '{key}' = {pair!r}, expected (low, high)")
            continue
        if not a < b:
            problems.append(f"{what}: limit for '{key}' = ({a}, {b}), expected low < high")
            continue
        i = list(names).index(key)
        lo[i], hi[i] = a, b
    return lo, hi


def _matrix(problems, name, value, shape) -> np.ndarray:
    try:
        M = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        problems.append(f"{name}: not a numeric array")
        return np.zeros(shape)
    if M.shape != shape:
        problems.append(f"{name}: shape {M.shape}, expected {shape}")
        return np.zeros(shape)
    if not np.all(np.isfinite(M)):
        problems.append(f"{name}: has non-finite entries")
    return M


class StateFeedback(Block):
    """LQR state feedback ``u = sat(u0 - K (x - x_ref))``.

    Parameters
    ----------
    K : array_like, shape (m, n)
        Gain (e.g. :attr:`labsuite.control.design.LQRDesign.K`), in control units per state unit.
    state_names, state_units : sequence of str
        The ``n`` states, in the gain's column order; they are the block's first inputs.
    control_names, control_units : sequence of str
        The ``m`` controls, in the gain's row order; they are the block's outputs.
    x0, u0 : array_like
        Operating point (absolute values, state and control units).
    name : str
        Block name.
    sample_time_s : float, optional
        Sample time (``None``: every master step).
    limits : mapping of str to (float, float), optional
        Actuator saturation per control (e.g. ``model.input_limits``).
    reference_states : sequence of str
        States that get a reference input ``ref_<state>`` (absolute value, state unit) replacing
        ``x0`` in ``x - x_ref``.
    """

    def __init__(self, K, *, state_names: Sequence[str], state_units: Sequence[str],
                 control_names: Sequence[str], control_units: Sequence[str], x0, u0, name: str = "lqr",
                 sample_time_s: float | None = None, limits: Mapping[str, tuple[float, float]] | None = None,
                 reference_states: Sequence[str] = ()):
        problems: list[str] = []
        n, m = len(state_names), len(control_names)
        if len(state_units) != n or len(control_units) != m:
            problems.append("StateFeedback: names and units must have the same lengths")
        self.K = _matrix(problems, "K", K, (m, n))
        self.x0 = _matrix(problems, "x0", x0, (n,))
        self.u0 = _matrix(problems, "u0", u0, (m,))
        self.lo, self.hi = saturation_arrays(list(control_names), limits, problems, what=f"block '{name}'")
        for r in reference_states:
            if r not in state_names:
                from labsuite.errors import suggest

                problems.append(f"block '{name}': reference for unknown state '{r}'{suggest(r, state_names)}")
        if problems:
            raise InputError(problems)
        self.name = name
        self.sample_time_s = sample_time_s
        self.state_names = tuple(state_names)
        self.reference_states = tuple(reference_states)
        self._ref_idx = np.array([self.state_names.index(r) for r in reference_states], dtype=np.intp)
        self.inputs = tuple(Signal(s, u, "state (true or estimated)") for s, u in zip(state_names, state_units,
                                                                                        strict=True))
        self.inputs += tuple(Signal(f"ref_{r}", state_units[self.state_names.index(r)], f"reference for {r}")
                             for r in reference_states)
        self.outputs = tuple(Signal(c, u, "control (after saturation)") for c, u in zip(control_names,
                                                                                      control_units, strict=True))
        self.limits = {c: (float(self.lo[i]), float(self.hi[i])) for i, c in enumerate(control_names)
                       if np.isfinite(self.lo[i])}
        self._n = n
        self._c = self.u0 + self.K @ self.x0  # u = c - K x  (+ K (xr - x0) for references)

    @classmethod
    def from_model(cls, model, K, op, *, name: str = "lqr", sample_time_s: float | None = None,
                   saturate: bool = True, reference_states: Sequence[str] = ()) -> StateFeedback:
        """Build from a :class:`~labsuite.models.base.PlantModel`, a gain and an operating point.

        Parameters
        ----------
        model : PlantModel
            Names, units and ``input_limits``.
        K : array_like, shape (n_controls, n_states)
            Gain.
        op : OperatingPoint
            ``x0`` and ``u0`` (all inputs; only the controls are used).
        name, sample_time_s, reference_states
            As for the constructor.
        saturate : bool
            Apply ``model.input_limits``.
        """
        ci = list(model.control_indices)
        return cls(K, state_names=model.state_names, state_units=[v.unit for v in model.states],
                   control_names=[model.inputs[i].name for i in ci],
                   control_units=[model.inputs[i].unit for i in ci], x0=op.x0,
                   u0=np.asarray(op.u0, float)[ci], name=name, sample_time_s=sample_time_s,
                   limits=model.input_limits if saturate else None, reference_states=reference_states)

    def reset(self, *, rng: np.random.Generator, t0_s: float) -> np.ndarray:
        """No internal state; the initial output is ``u0`` (saturated)."""
        return np.clip(self.u0, self.lo, self.hi)

    def step(self, t_s: float, u: np.ndarray) -> np.ndarray:
        """``sat(u0 - K (x - x_ref))``."""
        x = u[:self._n]
        if self._ref_idx.size:
            x = x.copy()
            x[self._ref_idx] -= u[self._n:] - self.x0[self._ref_idx]
        out = self._c - self.K @ x
        return np.minimum(np.maximum(out, self.lo), self.hi)

    def c_ops(self, u: np.ndarray, y: np.ndarray, n_hits: int, *, hit_times_s=None):
        """Compiled-engine description: ``y = c - K x (+ K_r (r - x0_r)); clip``.

        With references, ``u0 - K (x - x_ref) = (c - K_r x0_r) - K x + K_r r`` (``K_r`` the gain columns
        of the referenced states).
        """
        m, n = self.K.shape
        self._cK = np.ascontiguousarray(self.K)
        lo, hi = np.ascontiguousarray(self.lo), np.ascontiguousarray(self.hi)
        if not self._ref_idx.size:
            c = np.ascontiguousarray(self._c)
            self._c_keep = (c, lo, hi)
            return [{"kind": "gemv", "n": m, "m": n, "a": self._cK, "b": u[:n], "c": y},
                    {"kind": "rsub", "n": m, "a": c, "c": y},
                    {"kind": "clip", "n": m, "a": lo, "b": hi, "c": y}]
        Kr = np.ascontiguousarray(self.K[:, self._ref_idx])
        c = np.ascontiguousarray(self._c - Kr @ self.x0[self._ref_idx])
        t = np.zeros(m)
        self._c_keep = (Kr, c, t, lo, hi)
        return [{"kind": "gemv", "n": m, "m": n, "a": self._cK, "b": u[:n], "c": y},
                {"kind": "rsub", "n": m, "a": c, "c": y},
                {"kind": "gemv", "n": m, "m": self._ref_idx.size, "a": Kr, "b": u[n:], "c": t},
                {"kind": "add", "n": m, "a": y, "b": t, "c": y},
                {"kind": "clip", "n": m, "a": lo, "b": hi, "c": y}]

    def kernel(self, u: np.ndarray, y: np.ndarray):
        """In-place fast path of :meth:`step` (no references): ``y = clip(c - K x)``."""
        if self._ref_idx.size:
            return None
        K, c, lo, hi, x = np.ascontiguousarray(self.K), self._c, self.lo, self.hi, u[:self._n]
        dot, sub = np.dot, np.subtract
        clip = _clip_ufunc()
        if not (np.any(np.isfinite(lo)) or np.any(np.isfinite(hi))):
            def run(t_s: float) -> None:
                dot(K, x, out=y)
                sub(c, y, out=y)
        else:
            def run(t_s: float) -> None:
                dot(K, x, out=y)
                sub(c, y, out=y)
                clip(y, lo, hi, out=y)

        return run

    def parameters(self) -> dict[str, Any]:
        """Gain, operating point, limits and references."""
        return {"K": self.K.tolist(), "x0": self.x0.tolist(), "u0": self.u0.tolist(), "limits": self.limits,
                "states": list(self.state_names), "reference_states": list(self.reference_states)}


class DelayedPI(Block):
    """The paper's delayed PI law (15): ``u(t) = u0 + K0 z(t) + K1 z(t - h)``.

    ``z(t) = [x(t) - x0, int_0^t (y - r) dt]`` with ``r`` the output reference (default ``y0``, the
    outputs at the operating point). ``y`` is held between samples, so the integral is advanced
    exactly by ``(y_k - r) T_s`` per sample; ``z(t - h)`` comes from a ring buffer of ``h / T_s + 1``
    samples (``h`` must be a multiple of the sample time). Before ``t0 + h`` the delayed term uses the
    initial function ``z(theta) = z(t0)`` for ``theta in [t0 - h, t0]`` (``history="initial"``) or
    zero (``history="zero"``). Note the sign: the paper's gains already carry the minus sign
    (``u = +K z``), unlike LQR's ``u = -K x``.

    Parameters
    ----------
    K0, K1 : array_like, shape (m, n + p)
        Gains ``[K_p, K_i]`` and ``[K_ph, K_ih]``.
    delay_s : float
        ``h`` in s, an integer multiple of ``sample_time_s``.
    sample_time_s : float
        Sample time of the law in s.
    state_names, state_units, output_names, output_units, control_names, control_units : sequence of str
        Names and units; the inputs are the states followed by ``y_<output>``.
    x0, u0 : array_like
        Operating point.
    y_ref : array_like, optional
        Output reference ``r`` (default: ``x0`` at the outputs' states).
    limits : mapping, optional
        Actuator saturation.
    history : {"initial", "zero"}
        Initial function of the delayed term.
    name : str
        Block name.
    """

    def __init__(self, K0, K1, *, delay_s: float, sample_time_s: float, state_names: Sequence[str],
                 state_units: Sequence[str], output_names: Sequence[str], output_units: Sequence[str],
                 control_names: Sequence[str], control_units: Sequence[str], x0, u0, y_ref=None,
                 limits: Mapping[str, tuple[float, float]] | None = None, history: str = "initial",
                 name: str = "delayed_pi"):
        problems: list[str] = []
        n, p, m = len(state_names), len(output_names), len(control_names)
        self.K0 = _matrix(problems, "K0", K0, (m, n + p))
        self.K1 = _matrix(problems, "K1", K1, (m, n + p))
        self.x0 = _matrix(problems, "x0", x0, (n,))
        self.u0 = _matrix(problems, "u0", u0, (m,))
        if y_ref is None:
            y_ref = [self.x0[list(state_names).index(o)] if o in state_names else 0.0 for o in output_names]
        self.y_ref = _matrix(problems, "y_ref", y_ref, (p,))
        if not (isinstance(sample_time_s, int | float) and sample_time_s > 0):
            problems.append(f"sample_time_s = {sample_time_s!r}: expected > 0 s")
            sample_time_s = 1.0
        d = float(delay_s) / float(sample_time_s)
        if not (d >= 0 and abs(d - round(d)) <= 1e-9 * max(1.0, d)):
            problems.append(f"delay_s = {delay_s!r} is not an integer multiple of sample_time_s = {sample_time_s!r} "
                            f"(ratio {d:.6g}); the delay buffer must be exact")
        if history not in ("initial", "zero"):
            problems.append(f"history = {history!r}: expected 'initial' or 'zero'")
        self.lo, self.hi = saturation_arrays(list(control_names), limits, problems, what=f"block '{name}'")
        if problems:
            raise InputError(problems)
        self.name, self.sample_time_s, self.delay_s, self.history = name, float(sample_time_s), float(delay_s), history
        self.delay_samples = int(round(d))
        self._n, self._p = n, p
        self.inputs = tuple(Signal(s, u) for s, u in zip(state_names, state_units, strict=True))
        self.inputs += tuple(Signal(f"y_{o}", u, f"measured {o}") for o, u in zip(output_names, output_units,
                                                                                  strict=True))
        self.outputs = tuple(Signal(c, u, "control (after saturation)") for c, u in zip(control_names,
                                                                                      control_units, strict=True))
        self.outputs += tuple(Signal(f"int_{o}", f"{u}.s", f"integral of {o} - reference")
                              for o, u in zip(output_names, output_units, strict=True))

    @classmethod
    def from_model(cls, model, K0, K1, op, *, delay_s: float, sample_time_s: float, name: str = "delayed_pi",
                   saturate: bool = True, history: str = "initial") -> DelayedPI:
        """Build from a PlantModel (names, units, limits), the gains and an operating point."""
        ci = list(model.control_indices)
        return cls(K0, K1, delay_s=delay_s, sample_time_s=sample_time_s, state_names=model.state_names,
                   state_units=[v.unit for v in model.states], output_names=model.output_names,
                   output_units=[v.unit for v in model.outputs],
                   control_names=[model.inputs[i].name for i in ci],
                   control_units=[model.inputs[i].unit for i in ci], x0=op.x0, u0=np.asarray(op.u0, float)[ci],
                   limits=model.input_limits if saturate else None, history=history, name=name)

    def reset(self, *, rng: np.random.Generator, t0_s: float) -> np.ndarray:
        """Clear the integral and the delay buffer."""
        self._int = np.zeros(self._p)
        self._buf = np.zeros((self.delay_samples + 1, self._n + self._p))
        self._k = 0
        return np.concatenate([np.clip(self.u0, self.lo, self.hi), self._int])

    def step(self, t_s: float, u: np.ndarray) -> np.ndarray:
        """Control at this sample from ``z(t)`` and the buffered ``z(t - h)``; then advance the integral."""
        n, d = self._n, self.delay_samples
        z = np.empty(n + self._p)
        z[:n] = u[:n] - self.x0
        z[n:] = self._int
        k = self._k
        if k == 0 and self.history == "initial":
            self._buf[:] = z
        self._buf[k % (d + 1)] = z
        zh = self._buf[(k - d) % (d + 1)] if (k >= d or self.history == "initial") else np.zeros_like(z)
        out = self.u0 + self.K0 @ z + self.K1 @ zh
        np.minimum(np.maximum(out, self.lo, out=out), self.hi, out=out)
        res = np.concatenate([out, self._int])
        self._int = self._int + (u[n:] - self.y_ref) * self.sample_time_s
        self._k = k + 1
        return res

    def c_ops(self, u: np.ndarray, y: np.ndarray, n_hits: int, *, hit_times_s=None):
        """Compiled-engine description of :meth:`step` (ring buffer, two gains, integral update)."""
        n, p, d = self._n, self._p, self.delay_samples
        mc = self.K0.shape[0]
        nz = n + p
        z, zh, t2 = np.zeros(nz), np.zeros(nz), np.zeros(mc)
        buf = np.zeros((d + 1) * nz)
        integ = self._int  # state after reset (zeros)
        K0, K1 = np.ascontiguousarray(self.K0), np.ascontiguousarray(self.K1)
        self._c_keep = (z, zh, t2, buf, integ, K0, K1)
        hist = 1 if self.history == "initial" else 0
        x0, u0, lo, hi, yr = (np.ascontiguousarray(v) for v in (self.x0, self.u0, self.lo, self.hi, self.y_ref))
        self._c_keep += (x0, u0, lo, hi, yr)
        ops = [{"kind": "sub", "n": n, "a": u[:n], "b": x0, "c": z[:n]},
               {"kind": "copy", "n": p, "a": integ, "c": z[n:]}]
        if hist:
            ops.append({"kind": "fillrows", "when": "first", "n": nz, "m": d + 1, "a": z, "c": buf})
        ops += [{"kind": "rowput", "n": nz, "m": d + 1, "a": z, "c": buf},
                {"kind": "rowget_delay", "n": nz, "m": d + 1, "n_out": d, "n_in": hist, "a": buf, "c": zh},
                {"kind": "gemv", "n": mc, "m": nz, "a": K0, "b": z, "c": y[:mc]},
                {"kind": "gemv", "n": mc, "m": nz, "a": K1, "b": zh, "c": t2},
                {"kind": "add", "n": mc, "a": y[:mc], "b": t2, "c": y[:mc]},
                {"kind": "add", "n": mc, "a": y[:mc], "b": u0, "c": y[:mc]},
                {"kind": "clip", "n": mc, "a": lo, "b": hi, "c": y[:mc]},
                {"kind": "copy", "n": p, "a": integ, "c": y[mc:]},
                {"kind": "axpy", "n": p, "a": u[n:], "b": yr, "c": integ, "s": self.sample_time_s}]
        return ops

    def parameters(self) -> dict[str, Any]:
        """Gains, delay, operating point and reference."""
        return {"K0": self.K0.tolist(), "K1": self.K1.tolist(), "delay_s": self.delay_s,
                "delay_samples": self.delay_samples, "x0": self.x0.tolist(), "u0": self.u0.tolist(),
                "y_ref": self.y_ref.tolist(), "history": self.history}
