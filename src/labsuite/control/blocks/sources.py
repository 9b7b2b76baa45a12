"""Signal blocks: references, seeded noise, encoder quantization, saturation, the frequency sweep, sums.

Noise conventions (documented in docs/cosim.md):

* :class:`WhiteNoise` with ``kind="psd"`` (process noise): ``W`` is the intensity (power spectral
  density) of continuous white noise, as in the guide's Kalman design (``w ~ N(0, W)`` in eq. 4 with
  the continuous filter of eq. 13-15). A sample held over ``Ts`` has the same integrated effect
  (``cov(int_0^Ts w dt) = W Ts``) when its variance is ``W / Ts``: that is what is drawn.
* ``kind="variance"`` (the default for :class:`MeasurementNoise`): the covariance is the per-sample
  variance of the measurement, as the guide describes ``V`` ("from the sensor's precision").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from labsuite.cosim import Block, Signal
from labsuite.errors import InputError, suggest

__all__ = ["Reference", "WhiteNoise", "MeasurementNoise", "Quantizer", "Saturation", "FrequencySweep", "Sum",
           "sweep_phase", "sweep_frequency", "PAPER_SWEEP"]

_CHUNK = 1024


def _cov(problems, label, value, d) -> np.ndarray:
    C = np.atleast_2d(np.asarray(value, dtype=float))
    if C.shape == (1, d) and d > 1:  # a diagonal given as a vector
        C = np.diag(C.ravel())
    if C.shape != (d, d):
        problems.append(f"{label}: shape {C.shape}, expected ({d}, {d}) or a vector of {d} variances")
        return np.zeros((d, d))
    if not np.all(np.isfinite(C)) or not np.allclose(C, C.T, rtol=1e-10, atol=0):
        problems.append(f"{label}: must be finite and symmetric")
        return np.zeros((d, d))
    ev = np.linalg.eigvalsh(C)
    if ev.min() < -1e-12 * max(1.0, ev.max()):
        problems.append(f"{label}: must be positive semidefinite (smallest eigenvalue {ev.min():.3g})")
    return C


def _chol(C: np.ndarray) -> np.ndarray:
    w, U = np.linalg.eigh(C)  # PSD square root (works for singular covariances)
    return U * np.sqrt(np.clip(w, 0.0, None))


class Reference(Block):
    """Piecewise-constant references (steps and sequences).

    Parameters
    ----------
    signals : mapping of str to (str, sequence of (float, float))
        ``name -> (unit, [(t_s, value), ...])``: the value from each time on (sorted by time); before
        the first time the first value holds.
    name : str
        Block name.
    """

    def __init__(self, signals: Mapping[str, tuple[str, Sequence[tuple[float, float]]]], *, name: str = "ref"):
        problems = []
        self._tables = []
        outs = []
        for key, spec in signals.items():
            try:
                unit, table = spec
                pts = sorted((float(t), float(v)) for t, v in table)
            except (TypeError, ValueError):
                problems.append(f"block '{name}': reference '{key}' = {spec!r}, expected (unit, [(t_s, value), ...])")
                continue
            if not pts or any(np.isnan(t) for t, _ in pts) or not all(np.isfinite(v) for _, v in pts):
                problems.append(f"block '{name}': reference '{key}' needs finite (t_s, value) pairs")
                continue
            outs.append(Signal(key, unit, "reference"))
            self._tables.append((np.array([p[0] for p in pts]), np.array([p[1] for p in pts])))
        if problems:
            raise InputError(problems)
        self.name, self.outputs = name, tuple(outs)

    @classmethod
    def steps(cls, name: str, signal: str, unit: str, *, initial: float, times_s: Sequence[float],
              values: Sequence[float]) -> Reference:
        """A step sequence: ``initial`` then ``values[i]`` from ``times_s[i]`` on."""
        if len(times_s) != len(values):
            raise InputError(f"Reference.steps: {len(times_s)} times but {len(values)} values")
        return cls({signal: (unit, [(-np.inf, initial), *zip(times_s, values, strict=True)])}, name=name)

    def step(self, t_s: float, u: np.ndarray) -> np.ndarray:
        """The values at ``t_s``."""
        out = np.empty(len(self._tables))
        for i, (ts, vs) in enumerate(self._tables):
            j = int(np.searchsorted(ts, t_s + 1e-12, side="right")) - 1
            out[i] = vs[max(j, 0)]
        return out

    def c_ops(self, u: np.ndarray, y: np.ndarray, n_hits: int, *, hit_times_s=None):
        """Compiled-engine description: the values at the hit times, precomputed (vectorized :meth:`step`)."""
        if hit_times_s is None:
            return None
        t = np.asarray(hit_times_s, float)
        cols = []
        for ts, vs in self._tables:
            j = np.searchsorted(ts, t + 1e-12, side="right") - 1
            cols.append(vs[np.maximum(j, 0)])
        rows = np.ascontiguousarray(np.column_stack(cols) if cols else np.zeros((len(t), 0)))
        return [{"kind": "rowcopy", "n": y.size, "a": rows, "c": y}]

    def parameters(self) -> dict[str, Any]:
        """The reference tables."""
        return {"signals": {s.name: {"unit": s.unit, "times_s": ts.tolist(), "values": vs.tolist()}
                            for s, (ts, vs) in zip(self.outputs, self._tables, strict=True)}}


class WhiteNoise(Block):
    """Seeded Gaussian noise held over each sample.

    Parameters
    ----------
    signals : sequence of (str, str)
        Output ``(name, unit)`` pairs (e.g. the FMU's disturbance inputs ``tau_d_phi``, ``tau_d_theta``).
    covariance : array_like
        ``(d, d)`` matrix or a vector of ``d`` diagonal entries.
    sample_time_s : float
        Sample (hold) time in s.
    kind : {"psd", "variance"}
        ``"psd"``: continuous intensity, per-sample covariance ``covariance / sample_time_s``;
        ``"variance"``: per-sample covariance as given.
    name : str
        Block name.
    """

    def __init__(self, signals: Sequence[tuple[str, str]], covariance, *, sample_time_s: float, kind: str = "psd",
                 name: str = "noise"):
        problems: list[str] = []
        d = len(signals)
        if kind not in ("psd", "variance"):
            problems.append(f"block '{name}': kind = {kind!r}, expected 'psd' or 'variance'")
        if not (isinstance(sample_time_s, int | float) and sample_time_s > 0):
            problems.append(f"block '{name}': sample_time_s = {sample_time_s!r}, expected > 0 s")
            sample_time_s = 1.0
        C = _cov(problems, f"block '{name}' covariance", covariance, d)
        if problems:
            raise InputError(problems)
        self.name, self.kind, self.sample_time_s = name, kind, float(sample_time_s)
        self.covariance = C
        self.sample_covariance = C / self.sample_time_s if kind == "psd" else C
        self._S = _chol(self.sample_covariance)
        self.outputs = tuple(Signal(n, u, f"noise ({kind})") for n, u in signals)

    def reset(self, *, rng: np.random.Generator, t0_s: float) -> np.ndarray:
        """Take this block's generator; draws happen in fixed-size chunks (deterministic for a seed)."""
        self._rng = rng
        self._i = _CHUNK
        return np.zeros(len(self.outputs))

    def _draw(self) -> np.ndarray:
        if self._i >= _CHUNK:
            self._buf = self._rng.standard_normal((_CHUNK, self._S.shape[1])) @ self._S.T
            self._i = 0
        row = self._buf[self._i]
        self._i += 1
        return row

    def step(self, t_s: float, u: np.ndarray) -> np.ndarray:
        """One new sample."""
        return self._draw()

    def _rows(self):
        """Iterator over the pre-drawn samples, chunk after chunk (the same stream as :meth:`_draw`)."""
        while True:
            if self._i >= _CHUNK:
                self._buf = self._rng.standard_normal((_CHUNK, self._S.shape[1])) @ self._S.T
                self._i = 0
            i0, self._i = self._i, _CHUNK
            yield from self._buf[i0:]

    def _all_rows(self, n_hits: int) -> np.ndarray:
        """The first ``n_hits`` samples of this run's stream (the same chunks as :meth:`_draw`)."""
        chunks = [self._rng.standard_normal((_CHUNK, self._S.shape[1])) @ self._S.T
                  for _ in range(max(1, -(-n_hits // _CHUNK)))]
        return np.ascontiguousarray(np.vstack(chunks)[:n_hits])

    def c_ops(self, u: np.ndarray, y: np.ndarray, n_hits: int, *, hit_times_s=None):
        """Compiled-engine description: ``y = rows[k // period]``."""
        return [{"kind": "rowcopy", "n": y.size, "a": self._all_rows(n_hits), "c": y}]

    def kernel(self, u: np.ndarray, y: np.ndarray):
        """In-place fast path: copy the next pre-drawn sample (same stream as :meth:`step`)."""
        nxt = self._rows().__next__

        def run(t_s: float) -> None:
            y[:] = nxt()

        return run

    def parameters(self) -> dict[str, Any]:
        """Covariance, kind, per-sample covariance."""
        return {"kind": self.kind, "covariance": self.covariance.tolist(),
                "sample_covariance": self.sample_covariance.tolist()}


class MeasurementNoise(WhiteNoise):
    """Adds seeded Gaussian noise to signals: output ``<name> = input <name> + v``.

    Parameters
    ----------
    signals : sequence of (str, str)
        ``(name, unit)`` of the measured signals (inputs and outputs have the same names).
    covariance : array_like
        ``V``: matrix or vector of variances.
    sample_time_s : float
        Sample time in s.
    kind : {"variance", "psd"}
        Default ``"variance"`` (see the module docstring).
    name : str
        Block name.
    """

    def __init__(self, signals: Sequence[tuple[str, str]], covariance, *, sample_time_s: float,
                 kind: str = "variance", name: str = "meas_noise"):
        super().__init__(signals, covariance, sample_time_s=sample_time_s, kind=kind, name=name)
        self.inputs = tuple(Signal(n, u, "clean signal") for n, u in signals)
        self.outputs = tuple(Signal(n, u, "signal + measurement noise") for n, u in signals)

    def reset(self, *, rng: np.random.Generator, t0_s: float) -> None:
        """Take the generator (the initial output is never used: this block has direct feedthrough)."""
        super().reset(rng=rng, t0_s=t0_s)
        return None

    def step(self, t_s: float, u: np.ndarray) -> np.ndarray:
        """``u + v``."""
        return u + self._draw()

    def c_ops(self, u: np.ndarray, y: np.ndarray, n_hits: int, *, hit_times_s=None):
        """Compiled-engine description: ``y = u + rows[k // period]``."""
        return [{"kind": "rowadd", "n": y.size, "a": self._all_rows(n_hits), "b": u, "c": y}]

    def kernel(self, u: np.ndarray, y: np.ndarray):
        """In-place fast path: ``y = u + v``."""
        nxt, add = self._rows().__next__, np.add

        def run(t_s: float) -> None:
            add(u, nxt(), out=y)

        return run


class Quantizer(Block):
    """Encoder quantization ``y = q * round(x / q)`` per signal.

    Parameters
    ----------
    resolutions : mapping of str to (str, float)
        ``name -> (unit, resolution)``, e.g. ``{"eps": ("rad", 2*pi/4096)}`` (paper §4.3.2).
    name : str
        Block name.
    """

    def __init__(self, resolutions: Mapping[str, tuple[str, float]], *, name: str = "encoder"):
        problems = [f"block '{name}': resolution of '{k}' = {v[1]!r}, expected > 0"
                    for k, v in resolutions.items() if not float(v[1]) > 0]
        if problems:
            raise InputError(problems)
        self.name = name
        self.q = np.array([float(v[1]) for v in resolutions.values()])
        self.inputs = tuple(Signal(k, v[0], "continuous angle") for k, v in resolutions.items())
        self.outputs = tuple(Signal(k, v[0], "quantized angle") for k, v in resolutions.items())

    def step(self, t_s: float, u: np.ndarray) -> np.ndarray:
        """Round to the nearest count."""
        return self.q * np.round(u / self.q)

    def c_ops(self, u: np.ndarray, y: np.ndarray, n_hits: int, *, hit_times_s=None):
        """Compiled-engine description: ``y = q rint(u / q)`` (half to even, as numpy)."""
        return [{"kind": "round", "n": y.size, "a": np.ascontiguousarray(self.q), "b": u, "c": y}]

    def parameters(self) -> dict[str, Any]:
        """Resolutions."""
        return {"resolutions": dict(zip((s.name for s in self.inputs), self.q.tolist(), strict=True))}


class Saturation(Block):
    """Clip each signal to ``[low, high]``.

    Parameters
    ----------
    limits : mapping of str to (str, float, float)
        ``name -> (unit, low, high)``.
    name : str
        Block name.
    """

    def __init__(self, limits: Mapping[str, tuple[str, float, float]], *, name: str = "saturation"):
        problems = [f"block '{name}': limits of '{k}' = ({v[1]}, {v[2]}), expected low < high"
                    for k, v in limits.items() if not float(v[1]) < float(v[2])]
        if problems:
            raise InputError(problems)
        self.name = name
        self.lo = np.array([float(v[1]) for v in limits.values()])
        self.hi = np.array([float(v[2]) for v in limits.values()])
        self.inputs = tuple(Signal(k, v[0]) for k, v in limits.items())
        self.outputs = tuple(Signal(k, v[0], "saturated") for k, v in limits.items())

    def step(self, t_s: float, u: np.ndarray) -> np.ndarray:
        """Clip."""
        return np.minimum(np.maximum(u, self.lo), self.hi)

    def c_ops(self, u: np.ndarray, y: np.ndarray, n_hits: int, *, hit_times_s=None):
        """Compiled-engine description: copy, clip."""
        return [{"kind": "copy", "n": y.size, "a": u, "c": y},
                {"kind": "clip", "n": y.size, "a": self.lo, "b": self.hi, "c": y}]

    def parameters(self) -> dict[str, Any]:
        """Limits."""
        return {s.name: [float(a), float(b)] for s, a, b in zip(self.inputs, self.lo, self.hi, strict=True)}


#: The paper's sweep parameters (§4.1, §4.4).
PAPER_SWEEP = {"amplitude": 0.003, "T_rec_s": 500.0, "omega_min_rad_s": 0.3, "omega_max_rad_s": 12.0,
               "q1": 4.0, "q2": 0.0187}


def sweep_frequency(t_s, *, T_rec_s: float, omega_min_rad_s: float, omega_max_rad_s: float, q1: float, q2: float):
    """``omega(t) = w_min + Q_w (w_max - w_min)``, ``Q_w = q2 (exp(q1 t / T_rec) - 1)`` in rad/s."""
    Qw = q2 * np.expm1(q1 * np.asarray(t_s, float) / T_rec_s)
    return omega_min_rad_s + Qw * (omega_max_rad_s - omega_min_rad_s)


def sweep_phase(t_s, *, T_rec_s: float, omega_min_rad_s: float, omega_max_rad_s: float, q1: float, q2: float):
    """``theta(t) = int_0^t omega dt`` in closed form (rad).

    ``theta = w_min t + (w_max - w_min) q2 (T_rec / q1 (exp(q1 t / T_rec) - 1) - t)``.
    """
    t = np.asarray(t_s, float)
    return omega_min_rad_s * t + (omega_max_rad_s - omega_min_rad_s) * q2 * (
        T_rec_s / q1 * np.expm1(q1 * t / T_rec_s) - t)


class FrequencySweep(Block):
    """The paper's automatic frequency-sweep disturbance (§4.1): ``eta_j = G_j sin(theta(t))``.

    ``theta`` is the closed-form integral of the progression frequency (:func:`sweep_phase`), with
    ``t`` measured from the start of the run; the sweep is applied only inside the given intervals
    (the paper's ``t1 <= t <= t2, t3 <= t <= t4, t >= t5``) and is zero elsewhere.

    Parameters
    ----------
    signals : sequence of (str, str)
        Output ``(name, unit)`` pairs (e.g. the helicopter's ``eta_eps``, ``eta_phi``, ``eta_psi`` in rad/s2).
    amplitude : float or sequence of float
        ``G_j`` per output (paper: 0.003 for all, ``eta_1 = eta_2 = eta_3``).
    intervals : sequence of (float, float)
        ``[(t_start_s, t_end_s), ...]`` relative to the run start; ``t_end_s = inf`` is allowed.
    T_rec_s, omega_min_rad_s, omega_max_rad_s, q1, q2 : float
        Sweep parameters (defaults: the paper's, :data:`PAPER_SWEEP`).
    name : str
        Block name.
    """

    def __init__(self, signals: Sequence[tuple[str, str]], *, amplitude=PAPER_SWEEP["amplitude"],
                 intervals: Sequence[tuple[float, float]] = ((0.0, np.inf),), T_rec_s: float = PAPER_SWEEP["T_rec_s"],
                 omega_min_rad_s: float = PAPER_SWEEP["omega_min_rad_s"],
                 omega_max_rad_s: float = PAPER_SWEEP["omega_max_rad_s"], q1: float = PAPER_SWEEP["q1"],
                 q2: float = PAPER_SWEEP["q2"], name: str = "sweep"):
        problems = []
        G = np.broadcast_to(np.asarray(amplitude, float), (len(signals),)).copy()
        for a, b in intervals:
            if not (float(a) < float(b)):
                problems.append(f"block '{name}': interval ({a}, {b}) must have start < end")
        if not (T_rec_s > 0 and q1 > 0 and omega_max_rad_s > omega_min_rad_s >= 0):
            problems.append(f"block '{name}': need T_rec_s > 0, q1 > 0 and 0 <= omega_min < omega_max")
        if problems:
            raise InputError(problems)
        self.name, self.G = name, G
        self.intervals = tuple((float(a), float(b)) for a, b in intervals)
        self.sweep = {"T_rec_s": float(T_rec_s), "omega_min_rad_s": float(omega_min_rad_s),
                      "omega_max_rad_s": float(omega_max_rad_s), "q1": float(q1), "q2": float(q2)}
        self.outputs = tuple(Signal(n, u, "frequency-sweep disturbance") for n, u in signals)

    def reset(self, *, rng: np.random.Generator, t0_s: float) -> np.ndarray:
        """Remember the start time."""
        self._t0 = t0_s
        return np.zeros(len(self.outputs))

    def step(self, t_s: float, u: np.ndarray) -> np.ndarray:
        """``G sin(theta(t - t0))`` inside the intervals, else 0."""
        t = t_s - self._t0
        if not any(a <= t <= b for a, b in self.intervals):
            return np.zeros(len(self.G))
        return self.G * np.sin(float(sweep_phase(t, **self.sweep)))

    def c_ops(self, u: np.ndarray, y: np.ndarray, n_hits: int, *, hit_times_s=None):
        """Compiled-engine description: the sweep at the hit times, precomputed (vectorized :meth:`step`)."""
        if hit_times_s is None:
            return None
        t = np.asarray(hit_times_s, float) - self._t0
        on = np.zeros(t.shape, bool)
        for a, b in self.intervals:
            on |= (a <= t) & (t <= b)
        wave = np.where(on, np.sin(sweep_phase(t, **self.sweep)), 0.0)
        rows = np.ascontiguousarray(wave[:, None] * self.G[None, :])
        return [{"kind": "rowcopy", "n": y.size, "a": rows, "c": y}]

    def parameters(self) -> dict[str, Any]:
        """Amplitudes, intervals, sweep parameters."""
        return {"amplitude": self.G.tolist(), "intervals": [list(i) for i in self.intervals], **self.sweep}


class Sum(Block):
    """Element-wise sum of several copies of the same signals: ``out.x = x_1 + x_2 + ...``.

    Parameters
    ----------
    signals : sequence of (str, str)
        ``(name, unit)`` of the summed signals; inputs are ``<name>_1 ... <name>_<n_terms>``.
    n_terms : int
        Number of terms.
    name : str
        Block name.
    """

    def __init__(self, signals: Sequence[tuple[str, str]], *, n_terms: int = 2, name: str = "sum"):
        if int(n_terms) < 1:
            raise InputError(f"block '{name}': n_terms = {n_terms!r}, expected >= 1")
        self.name, self.n_terms = name, int(n_terms)
        self.inputs = tuple(Signal(f"{n}_{j + 1}", u) for j in range(self.n_terms) for n, u in signals)
        self.outputs = tuple(Signal(n, u, "sum") for n, u in signals)
        self._d = len(signals)

    def step(self, t_s: float, u: np.ndarray) -> np.ndarray:
        """Sum of the terms."""
        return u.reshape(self.n_terms, self._d).sum(axis=0)

    def c_ops(self, u: np.ndarray, y: np.ndarray, n_hits: int, *, hit_times_s=None):
        """Compiled-engine description: copy the first term, add the others."""
        d = self._d
        return [{"kind": "copy", "n": d, "a": u[:d], "c": y}] + [
            {"kind": "add", "n": d, "a": y, "b": u[j * d:(j + 1) * d], "c": y} for j in range(1, self.n_terms)]


_ = suggest
