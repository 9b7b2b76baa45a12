"""State feedback with integral action on the measured outputs and anti-windup (the LQI of
:func:`labsuite.control.design.lqi`).

``u = sat(v)``, ``v = u0 - Kx (x - x_ref) - Ki z``, ``z = int (y - r) dt``, with ``x`` the true or estimated
state (an LQG with integrators when it comes from a Kalman filter), ``y`` the *measured* outputs and
``r`` their reference (``x_ref`` equals ``x0`` except at the referenced outputs' states, which take
``x0 + b (r - y0)``, ``b`` the set-point weight). The integral advances exactly for ``y`` held over the
sample, after the output is computed (no direct feedthrough of ``y``): ``z += Ts (y - r)``.

Anti-windup by back-calculation: when the actuator saturates, ``z += Ts Kaw (v - u)`` with
``Kaw = Ki^+ / T_t`` pulls the integrators back so that the unsaturated command ``v`` approaches the
limit with the time constant ``T_t`` (``aw_time_s``; ``None`` switches anti-windup off).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from labsuite.control.blocks.feedback import _matrix, saturation_arrays
from labsuite.cosim import Block, Signal
from labsuite.errors import InputError

__all__ = ["IntegralStateFeedback"]


class IntegralStateFeedback(Block):
    """LQR/LQG with integrators on the measured outputs and back-calculation anti-windup.

    Parameters
    ----------
    Kx : array_like, shape (m, n)
        State gain.
    Ki : array_like, shape (m, p)
        Integral gain (control units per output unit and second).
    state_names, state_units : sequence of str
        The ``n`` states (inputs, in ``Kx``'s column order).
    output_names, output_units : sequence of str
        The ``p`` integrated outputs; inputs ``y_<output>`` (measured) and, with ``references``,
        ``ref_<output>``. An output with the name of a state also replaces that state's ``x0`` in
        ``x - x_ref``.
    control_names, control_units : sequence of str
        The ``m`` controls (outputs of the block, followed by ``int_<output>``).
    x0, u0 : array_like
        Operating point.
    y0 : array_like, optional
        Outputs at the operating point (default ``x0`` at the outputs' states): the reference without
        a ``ref_`` input.
    sample_time_s : float
        Sample time in s (> 0).
    limits : mapping, optional
        Actuator saturation.
    aw_time_s : float or None
        Anti-windup tracking time constant ``T_t`` in s (default ``1.0``); ``None``: no anti-windup.
    references : bool
        Add the ``ref_<output>`` inputs.
    ref_weight : float
        Set-point weight ``b`` of the proportional path, ``x_ref = x0 + b (r - y0)`` at the outputs' states
        (1: the full reference, as :class:`~labsuite.control.blocks.StateFeedback`; 0: the reference enters
        through the integrators only, a step then does not kick the actuators into saturation). The
        integrators always use ``y - r``, so the steady state is ``y = r`` for any ``b``.
    name : str
        Block name.
    """

    def __init__(self, Kx, Ki, *, state_names: Sequence[str], state_units: Sequence[str],
                 output_names: Sequence[str], output_units: Sequence[str], control_names: Sequence[str],
                 control_units: Sequence[str], x0, u0, y0=None, sample_time_s: float,
                 limits: Mapping[str, tuple[float, float]] | None = None, aw_time_s: float | None = 1.0,
                 references: bool = False, ref_weight: float = 1.0, name: str = "lqi"):
        problems: list[str] = []
        n, p, m = len(state_names), len(output_names), len(control_names)
        if len(state_units) != n or len(output_units) != p or len(control_units) != m:
            problems.append(f"block '{name}': names and units must have the same lengths")
        self.Kx = _matrix(problems, f"block '{name}': Kx", Kx, (m, n))
        self.Ki = _matrix(problems, f"block '{name}': Ki", Ki, (m, p))
        self.x0 = _matrix(problems, f"block '{name}': x0", x0, (n,))
        self.u0 = _matrix(problems, f"block '{name}': u0", u0, (m,))
        sidx = [list(state_names).index(o) if o in state_names else -1 for o in output_names]
        if y0 is None:
            missing = [o for o, i in zip(output_names, sidx, strict=True) if i < 0]
            if missing:
                problems.append(f"block '{name}': y0 is needed for the outputs {missing} that are not states")
            y0 = [self.x0[i] if i >= 0 else 0.0 for i in sidx]
        self.y0 = _matrix(problems, f"block '{name}': y0", y0, (p,))
        if not (isinstance(sample_time_s, int | float) and not isinstance(sample_time_s, bool)
                and sample_time_s > 0):
            problems.append(f"block '{name}': sample_time_s = {sample_time_s!r}: expected a number > 0 s")
            sample_time_s = 1.0
        if isinstance(ref_weight, bool) or not isinstance(ref_weight, int | float) or not 0.0 <= ref_weight <= 1.0:
            problems.append(f"block '{name}': ref_weight = {ref_weight!r}: expected a number in [0, 1]")
            ref_weight = 1.0
        if aw_time_s is not None and not (isinstance(aw_time_s, int | float) and aw_time_s > 0):
            problems.append(f"block '{name}': aw_time_s = {aw_time_s!r}: expected a time > 0 s or None")
            aw_time_s = None
        self.lo, self.hi = saturation_arrays(list(control_names), limits, problems, what=f"block '{name}'")
        if problems:
            raise InputError(problems)
        self.name = name
        self.sample_time_s = float(sample_time_s)
        self.aw_time_s = None if aw_time_s is None else float(aw_time_s)
        self.references = bool(references)
        self.state_names, self.output_names_ = tuple(state_names), tuple(output_names)
        self._n, self._p, self._m = n, p, m
        # v = c - Kx x + Kr r - Ki z, c = u0 + Kx x0 - Kr y0 (Kr: Kx's columns of the referenced states)
        Kr = np.zeros((m, p))
        for j, i in enumerate(sidx):
            if i >= 0:
                Kr[:, j] = float(ref_weight) * self.Kx[:, i]
        self.Kr = Kr
        self.ref_weight = float(ref_weight)
        self._c = self.u0 + self.Kx @ self.x0 - (Kr @ self.y0 if self.references else 0.0)
        self.Kaw = (np.linalg.pinv(self.Ki) / self.aw_time_s) if self.aw_time_s is not None else np.zeros((p, m))
        self.inputs = tuple(Signal(s, u, "state (true or estimated)") for s, u in zip(state_names, state_units,
                                                                                        strict=True))
        self.inputs += tuple(Signal(f"y_{o}", u, f"measured {o}") for o, u in zip(output_names, output_units,
                                                                                  strict=True))
        if self.references:
            self.inputs += tuple(Signal(f"ref_{o}", u, f"reference for {o}") for o, u in
                                 zip(output_names, output_units, strict=True))
        self.outputs = tuple(Signal(c, u, "control (after saturation)") for c, u in zip(control_names,
                                                                                      control_units, strict=True))
        self.outputs += tuple(Signal(f"int_{o}", f"{u}.s", f"integral of {o} - reference")
                              for o, u in zip(output_names, output_units, strict=True))
        # the measured outputs only enter the integral, after the output: no direct feedthrough
        self.feedthrough = frozenset([*state_names, *(f"ref_{o}" for o in output_names if self.references)])
        self.limits = {c: (float(self.lo[i]), float(self.hi[i])) for i, c in enumerate(control_names)
                       if np.isfinite(self.lo[i])}

    @classmethod
    def from_model(cls, model, Kx, Ki, op, *, sample_time_s: float, name: str = "lqi", saturate: bool = True,
                   aw_time_s: float | None = 1.0, references: bool = False,
                   ref_weight: float = 1.0) -> IntegralStateFeedback:
        """Build from a PlantModel (names, units, limits; integrators on all its outputs)."""
        ci = list(model.control_indices)
        return cls(Kx, Ki, state_names=model.state_names, state_units=[v.unit for v in model.states],
                   output_names=model.output_names, output_units=[v.unit for v in model.outputs],
                   control_names=[model.inputs[i].name for i in ci],
                   control_units=[model.inputs[i].unit for i in ci], x0=op.x0,
                   u0=np.asarray(op.u0, float)[ci], sample_time_s=sample_time_s,
                   limits=model.input_limits if saturate else None, aw_time_s=aw_time_s, references=references,
                   ref_weight=ref_weight, name=name)

    def reset(self, *, rng: np.random.Generator, t0_s: float) -> np.ndarray:
        """Clear the integrators; the initial output is ``u0`` (saturated)."""
        self._z = np.zeros(self._p)
        return np.concatenate([np.clip(self.u0, self.lo, self.hi), self._z])

    def step(self, t_s: float, u: np.ndarray) -> np.ndarray:
        """Control from the state and the integrators, then advance the integrators (with anti-windup)."""
        n, p = self._n, self._p
        x = u[:n]
        y = u[n:n + p]
        r = u[n + p:n + 2 * p] if self.references else self.y0
        v = self._c - self.Kx @ x - self.Ki @ self._z
        if self.references:
            v = v + self.Kr @ r
        out = np.minimum(np.maximum(v, self.lo), self.hi)
        res = np.concatenate([out, self._z])
        self._z = self._z + self.sample_time_s * ((y - r) + self.Kaw @ (v - out))
        return res

    def c_ops(self, u: np.ndarray, y: np.ndarray, n_hits: int, *, hit_times_s=None):
        """Compiled-engine description of :meth:`step` (same operations, in the same order)."""
        n, p, m = self._n, self._p, self._m
        z = self._z
        t = np.zeros(m)
        v = np.zeros(m)
        d = np.zeros(m)
        w = np.zeros(p)
        zeros = np.zeros(p)
        Kx, Ki, Kr, Kaw = (np.ascontiguousarray(M) for M in (self.Kx, self.Ki, self.Kr, self.Kaw))
        c, lo, hi, y0 = (np.ascontiguousarray(a) for a in (self._c, self.lo, self.hi, self.y0))
        self._c_keep = (z, t, v, d, w, zeros, Kx, Ki, Kr, Kaw, c, lo, hi, y0)
        r = u[n + p:n + 2 * p] if self.references else y0
        ops = [{"kind": "gemv", "n": m, "m": n, "a": Kx, "b": u[:n], "c": v},
               {"kind": "rsub", "n": m, "a": c, "c": v},
               {"kind": "gemv", "n": m, "m": p, "a": Ki, "b": z, "c": t},
               {"kind": "sub", "n": m, "a": v, "b": t, "c": v}]
        if self.references:
            ops += [{"kind": "gemv", "n": m, "m": p, "a": Kr, "b": r, "c": t},
                    {"kind": "add", "n": m, "a": v, "b": t, "c": v}]
        ops += [{"kind": "copy", "n": m, "a": v, "c": y[:m]},
                {"kind": "clip", "n": m, "a": lo, "b": hi, "c": y[:m]},
                {"kind": "copy", "n": p, "a": z, "c": y[m:]},
                {"kind": "sub", "n": m, "a": v, "b": y[:m], "c": d},
                {"kind": "gemv", "n": p, "m": m, "a": Kaw, "b": d, "c": w},
                {"kind": "axpy", "n": p, "a": u[n:n + p], "b": r, "c": z, "s": self.sample_time_s},
                {"kind": "axpy", "n": p, "a": w, "b": zeros, "c": z, "s": self.sample_time_s}]
        return ops

    def parameters(self) -> dict[str, Any]:
        """Gains, operating point, limits, anti-windup."""
        return {"Kx": self.Kx.tolist(), "Ki": self.Ki.tolist(), "x0": self.x0.tolist(), "u0": self.u0.tolist(),
                "y0": self.y0.tolist(), "limits": self.limits, "aw_time_s": self.aw_time_s,
                "outputs": list(self.output_names_), "references": self.references, "ref_weight": self.ref_weight}
