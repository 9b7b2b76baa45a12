"""labsuite's blocks by type name, for TOML system descriptions (:func:`labsuite.cosim.system.load_system`).

Each entry builds one block from the keys of its ``[[block]]`` table (besides ``name`` and ``type``);
signals are ``[name, unit]`` pairs, times in s, values in the signals' units:

=====================  ==========================================================================
``reference``          ``signals = { u = { unit = "V", steps = [[0.0, 1.0], [0.5, 2.0]] } }``
``white-noise``        ``signals = [["w", "N.m"]]``, ``covariance = [1e-6]``, ``sample_time_s``, ``kind``
                       (``"psd"`` default or ``"variance"``)
``measurement-noise``  as ``white-noise`` (inputs and outputs ``signals``; ``kind`` default ``"variance"``)
``quantizer``          ``resolutions = { phi = ["rad", 0.0015] }``
``saturation``         ``limits = { u = ["V", -24.0, 24.0] }``
``sum``                ``signals = [["u", "V"]]``, ``n_terms = 2`` (inputs ``u_1``, ``u_2``)
``state-feedback``     ``K`` (rows: controls), ``states = [["x", "m"]]``, ``controls = [["u", "V"]]``,
                       ``x0``, ``u0``, optional ``sample_time_s``, ``limits = { u = [-24.0, 24.0] }``,
                       ``reference_states``
``sweep``              ``signals = [["tau", "N.m"]]``, optional ``amplitude``, ``intervals``,
                       ``T_rec_s``, ``omega_min_rad_s``, ``omega_max_rad_s``, ``q1``, ``q2``
=====================  ==========================================================================
"""

from __future__ import annotations

import inspect
from collections.abc import Callable

from labsuite.control.blocks.feedback import StateFeedback
from labsuite.control.blocks.sources import (
    FrequencySweep,
    MeasurementNoise,
    Quantizer,
    Reference,
    Saturation,
    Sum,
    WhiteNoise,
)
from labsuite.errors import InputError, suggest

__all__ = ["BLOCK_TYPES"]


def _pairs(value, key: str) -> list[tuple[str, str]]:
    if not isinstance(value, list) or not all(isinstance(p, list) and len(p) == 2 for p in value):
        raise InputError(f"'{key}' = {value!r}: expected a list of [name, unit] pairs")
    return [(str(a), str(b)) for a, b in value]


def _reference(*, name: str, signals: dict):
    if not isinstance(signals, dict):
        raise InputError(f"'signals' = {signals!r}: expected a table name = {{ unit = ..., steps = [[t, v], ...] }}")
    spec = {}
    for k, v in signals.items():
        if not isinstance(v, dict) or "steps" not in v:
            raise InputError(f"signals.{k}: expected {{ unit = \"...\", steps = [[t_s, value], ...] }}")
        spec[k] = (str(v.get("unit", "")), [tuple(map(float, p)) for p in v["steps"]])
    return Reference(spec, name=name)


def _noise(cls, default_kind):
    def make(*, name: str, signals, covariance, sample_time_s: float, kind: str = default_kind):
        return cls(_pairs(signals, "signals"), covariance, sample_time_s=sample_time_s, kind=kind, name=name)

    return make


def _quantizer(*, name: str, resolutions: dict):
    return Quantizer({k: (str(v[0]), float(v[1])) for k, v in resolutions.items()}, name=name)


def _saturation(*, name: str, limits: dict):
    return Saturation({k: (str(v[0]), float(v[1]), float(v[2])) for k, v in limits.items()}, name=name)


def _sum(*, name: str, signals, n_terms: int = 2):
    return Sum(_pairs(signals, "signals"), n_terms=n_terms, name=name)


def _state_feedback(*, name: str, K, states, controls, x0, u0, sample_time_s: float | None = None,
                    limits: dict | None = None, reference_states=()):
    s, c = _pairs(states, "states"), _pairs(controls, "controls")
    return StateFeedback(K, state_names=[a for a, _ in s], state_units=[b for _, b in s],
                         control_names=[a for a, _ in c], control_units=[b for _, b in c], x0=x0, u0=u0, name=name,
                         sample_time_s=sample_time_s,
                         limits={k: (float(v[0]), float(v[1])) for k, v in (limits or {}).items()} or None,
                         reference_states=tuple(reference_states))


def _sweep(*, name: str, signals, **kw):
    if "intervals" in kw:
        kw["intervals"] = [(float(a), float(b)) for a, b in kw["intervals"]]
    return FrequencySweep(_pairs(signals, "signals"), name=name, **kw)


def _checked(factory: Callable, type_name: str, extra: tuple[str, ...] = ()) -> Callable:
    """Wrap a factory: unknown or missing keys become an InputError naming the key."""
    sig = inspect.signature(factory)
    params = [p for p in sig.parameters.values() if p.name != "name" and p.kind == p.KEYWORD_ONLY]
    valid = [p.name for p in params] + list(extra)
    required = [p.name for p in params if p.default is inspect.Parameter.empty]

    def make(*, name: str, **table):
        problems = [f"block type '{type_name}': unknown key '{k}'{suggest(k, valid)}; expected {', '.join(valid)}"
                    for k in table if k not in valid]
        problems += [f"block type '{type_name}': missing key '{k}'" for k in required if k not in table]
        if problems:
            raise InputError(problems)
        try:
            return factory(name=name, **table)
        except InputError:
            raise
        except (TypeError, ValueError, IndexError, KeyError) as exc:
            raise InputError(f"block type '{type_name}': {type(exc).__name__}: {exc}") from None

    return make


#: Block factories by TOML type name.
BLOCK_TYPES: dict[str, Callable] = {
    "reference": _checked(_reference, "reference"),
    "white-noise": _checked(_noise(WhiteNoise, "psd"), "white-noise"),
    "measurement-noise": _checked(_noise(MeasurementNoise, "variance"), "measurement-noise"),
    "quantizer": _checked(_quantizer, "quantizer"),
    "saturation": _checked(_saturation, "saturation"),
    "sum": _checked(_sum, "sum"),
    "state-feedback": _checked(_state_feedback, "state-feedback"),
    "sweep": _checked(_sweep, "sweep", ("amplitude", "intervals", "T_rec_s", "omega_min_rad_s", "omega_max_rad_s",
                                        "q1", "q2")),
}
