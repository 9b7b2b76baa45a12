"""The Block protocol of the co-simulation master.

A block is a discrete-time component with **named, unit-carrying** input and output signals.
The master calls it at its sample hits ``t_k = t0_s + k * dt_s`` with ``k`` a multiple of
``sample_time_s / dt_s`` (checked to be an integer); between hits its outputs are held
(zero-order hold). At run time a block receives its inputs as one float vector in the order of
:attr:`Block.inputs` and returns its outputs in the order of :attr:`Block.outputs`; the names fix
that order once, and nobody outside the block addresses a signal by index.

Continuous-time plants (FMUs) implement the separate :class:`ContinuousBlock` protocol: their
outputs at ``t_k`` are read before the discrete blocks run, and they are advanced from ``t_k`` to
``t_{k+1}`` with the inputs held (see :mod:`labsuite.cosim.master` for the order within a step).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from labsuite.errors import InputError, suggest

__all__ = ["Signal", "Block", "ContinuousBlock", "signals", "units_compatible", "kinds_compatible", "SIGNAL_KINDS"]

#: Value types of signals; a source kind may drive the destination kinds listed for it.
SIGNAL_KINDS = {"real": ("real",), "integer": ("integer", "real"), "boolean": ("boolean", "integer", "real")}


@dataclass(frozen=True)
class Signal:
    """A named signal with its unit.

    Parameters
    ----------
    name : str
        Name local to the block (``"phi"``, ``"v_theta"``, ``"phi_hat"``); the wiring addresses it
        as ``"<block>.<name>"``.
    unit : str
        Unit string as in FMI (``"rad"``, ``"rad/s"``, ``"V"``, ``"N.m"``); ``""`` or ``"1"`` is
        dimensionless.
    description : str
        Human-readable description.
    kind : {"real", "integer", "boolean"}
        Value type on the bus (every value is stored as float64; integers and booleans exactly).
        A real output cannot drive an integer or boolean input, an integer output cannot drive a
        boolean input (checked when wiring).
    """

    name: str
    unit: str = ""
    description: str = ""
    kind: str = "real"


def signals(items: Iterable[tuple[str, str] | tuple[str, str, str] | Signal]) -> tuple[Signal, ...]:
    """Build a tuple of :class:`Signal` from ``(name, unit[, description])`` tuples.

    Parameters
    ----------
    items : iterable
        ``Signal`` objects or ``(name, unit)`` / ``(name, unit, description)`` tuples.

    Returns
    -------
    tuple of Signal
    """
    out = []
    for it in items:
        out.append(it if isinstance(it, Signal) else Signal(*it))
    return tuple(out)


def units_compatible(a: str, b: str) -> bool:
    """Whether two unit strings denote the same unit (``""`` and ``"1"`` are both dimensionless).

    Parameters
    ----------
    a, b : str
        Unit strings.
    """
    norm = {"": "1", "-": "1"}
    a2 = norm.get(a.strip(), a.strip()).replace(" ", "")
    b2 = norm.get(b.strip(), b.strip()).replace(" ", "")
    return a2 == b2


def kinds_compatible(src: str, dst: str) -> bool:
    """Whether an output of value type ``src`` may drive an input of type ``dst`` (see :class:`Signal`)."""
    return dst in SIGNAL_KINDS.get(src, ())


class Block:
    """Base class of discrete-time blocks (the protocol; subclass it or duck-type it).

    Subclasses set :attr:`name`, :attr:`inputs`, :attr:`outputs`, :attr:`sample_time_s` and
    :attr:`feedthrough`, and implement :meth:`reset` and :meth:`step`.

    Attributes
    ----------
    name : str
        Unique block name in a simulation (no dots).
    inputs, outputs : tuple of Signal
        Input and output signals in the order of the run-time vectors.
    sample_time_s : float or None
        Sample time in s, an integer multiple of the master step; ``None`` runs at every master step.
    feedthrough : frozenset of str or None
        Names of the inputs whose value at ``t_k`` affects the outputs at the same ``t_k``
        (direct feedthrough). ``None`` means all inputs (the conservative default). Inputs not in
        the set may come from blocks executed later in the step: they then carry the value held
        from the previous step, which is how an estimator sees ``u_{k-1}``.
    """

    name: str = "block"
    inputs: tuple[Signal, ...] = ()
    outputs: tuple[Signal, ...] = ()
    sample_time_s: float | None = None
    feedthrough: frozenset[str] | None = None

    def reset(self, *, rng: np.random.Generator, t0_s: float) -> np.ndarray | None:
        """Reset the internal state before a run.

        Parameters
        ----------
        rng : numpy.random.Generator
            This block's own generator (spawned from the run seed); the only source of randomness.
        t0_s : float
            Start time in s.

        Returns
        -------
        ndarray or None
            Outputs held before the block's first step (seen only by non-feedthrough consumers at
            ``k = 0``); ``None`` means zeros.
        """
        return None

    def step(self, t_s: float, u: np.ndarray) -> np.ndarray:
        """Compute the outputs at a sample hit.

        Parameters
        ----------
        t_s : float
            Time ``t0_s + k * dt_s`` in s.
        u : ndarray, shape (len(inputs),)
            Inputs in the order of :attr:`inputs` (do not keep a reference to it).

        Returns
        -------
        ndarray, shape (len(outputs),)
            Outputs in the order of :attr:`outputs`.
        """
        raise NotImplementedError

    def parameters(self) -> dict[str, Any]:
        """JSON-serializable parameters recorded in the result metadata."""
        return {}

    # Optional fast path (used by the built-in blocks; user blocks need not implement it):
    #
    #     def kernel(self, u: np.ndarray, y: np.ndarray) -> Callable[[float], None] | None
    #
    # called by the master after reset(); ``u`` is kept equal to the block's inputs at every hit
    # (it may be a view of the signal bus, never write to it), ``y`` is the block's slice of the bus.
    # The returned ``kernel(t_s)`` must do exactly what ``y[:] = step(t_s, u)`` does, in place.
    # Returning None falls back to step().

    # -- helpers for subclasses ----------------------------------------------------------
    @property
    def input_names(self) -> tuple[str, ...]:
        """Input names in vector order."""
        return tuple(s.name for s in self.inputs)

    @property
    def output_names(self) -> tuple[str, ...]:
        """Output names in vector order."""
        return tuple(s.name for s in self.outputs)


class ContinuousBlock:
    """Protocol of continuous-time blocks (FMUs) advanced by the master between sample points.

    The master calls, per run: :meth:`open`, :meth:`bind`, :meth:`read_outputs` (outputs at ``t0``),
    then per step :meth:`advance` (after writing the wired inputs into the bound input buffer), and
    finally :meth:`close` (always, also after an error).

    Optional (used by :class:`~labsuite.cosim.FMUBlock`): a true attribute ``_pending_init`` after
    :meth:`open` makes the master call ``finish_initialization()`` at ``t0`` once the discrete
    blocks have computed the inputs (then read the outputs again); an attribute ``termination``
    that becomes a mapping ``{"block", "time_s", "reason", "complete"}`` during :meth:`advance`
    ends the run normally (``status="ok"``).

    Attributes
    ----------
    name, inputs, outputs
        As for :class:`Block`. Inputs that are not wired keep their start values.
    """

    name: str = "plant"
    inputs: tuple[Signal, ...] = ()
    outputs: tuple[Signal, ...] = ()

    def open(self, *, t0_s: float, t_final_s: float, wired_inputs: Sequence[str]) -> None:
        """Instantiate and initialize at ``t0_s``; ``wired_inputs`` is the order of the input buffer."""
        raise NotImplementedError

    def bind(self, u: np.ndarray, y: np.ndarray) -> None:
        """Use ``u`` (wired inputs, kept current by the master) and ``y`` (outputs, a bus view) as buffers."""
        raise NotImplementedError

    def read_outputs(self, t_s: float) -> np.ndarray:
        """Write the current outputs into the bound output buffer."""
        raise NotImplementedError

    def advance(self, t_s: float, dt_s: float) -> None:
        """Advance from ``t_s`` to ``t_s + dt_s`` with the bound inputs held; write the new outputs."""
        raise NotImplementedError

    def close(self) -> None:
        """Terminate and free the instance (idempotent)."""

    def parameters(self) -> dict[str, Any]:
        """JSON-serializable parameters recorded in the result metadata."""
        return {}


def check_names(given: Mapping[str, Any] | Sequence[str], valid: Sequence[str], *, what: str) -> list[str]:
    """Return one problem per unknown name (with the nearest valid name suggested).

    Parameters
    ----------
    given : mapping or sequence of str
        The names to check.
    valid : sequence of str
        The valid names.
    what : str
        What the names are, for the messages (``"lqr state"``).
    """
    return [f"{what} '{n}' is unknown{suggest(n, valid)}; expected one of {', '.join(valid)}"
            for n in given if n not in valid]


def require_no_problems(problems: list[str]) -> None:
    """Raise :class:`~labsuite.errors.InputError` listing every problem, if any."""
    if problems:
        raise InputError(problems)
