"""The result of a co-simulation: time plus named, unit-carrying signals and metadata."""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labsuite.errors import InputError, suggest

__all__ = ["SimResult", "load_npz"]


@dataclass(frozen=True)
class SimResult:
    """Time series of a run, addressed by signal name (``"plant.phi"``, ``"kalman.phi_hat"``).

    Parameters
    ----------
    time_s : ndarray, shape (n,)
        Sample times ``t0_s + k * dt_s`` in s.
    signals : mapping of str to ndarray
        Each signal's samples at ``time_s`` (block outputs, FMU states, the inputs applied to the
        FMUs, held over ``[t_k, t_{k+1})``).
    units : mapping of str to str
        Unit of each signal.
    metadata : mapping
        Seed, FMU hashes, step size and count, wiring, block parameters, versions.
    status : {"ok", "unstable", "failed"}
        ``"unstable"`` when a signal left its divergence bound (the run stopped there), ``"failed"``
        for the partial result attached to a :class:`~labsuite.errors.SimulationError`.
    message : str
        Human-readable status (``"unstable at t = 1.234 s: ..."``).
    """

    time_s: np.ndarray
    signals: Mapping[str, np.ndarray]
    units: Mapping[str, str]
    metadata: Mapping[str, Any] = field(default_factory=dict)
    status: str = "ok"
    message: str = ""

    @property
    def names(self) -> tuple[str, ...]:
        """Signal names in recording order."""
        return tuple(self.signals)

    def __getitem__(self, name: str) -> np.ndarray:
        """The samples of signal ``name``; an unknown name raises InputError with a suggestion."""
        try:
            return self.signals[name]
        except KeyError:
            raise InputError(f"result has no signal '{name}'{suggest(name, self.signals)}; "
                             f"available: {', '.join(self.signals)}") from None

    def unit(self, name: str) -> str:
        """Unit of signal ``name``."""
        self[name]
        return self.units[name]

    @property
    def recipe(self) -> dict[str, Any] | None:
        """The loop recipe the result came from (``metadata["recipe"]``, a plain dict), or None.

        :func:`labsuite.control.recipe.rerun` runs it again (same seed: the identical result).
        """
        value = self.metadata.get("recipe")
        return dict(value) if isinstance(value, Mapping) else None

    @property
    def ok(self) -> bool:
        """Whether the run completed without instability or failure."""
        return self.status == "ok"

    def to_csv(self, path: str | Path) -> Path:
        """Write ``time_s`` and every signal as CSV; the header holds ``name [unit]``.

        Metadata goes to a ``# {json}`` first line so the file stays self-describing.
        """
        path = Path(path)
        cols = list(self.signals)
        with open(path, "w", newline="", encoding="utf-8") as fh:
            fh.write("# " + json.dumps(self._meta_json(), sort_keys=True) + "\n")
            w = csv.writer(fh)
            w.writerow(["time [s]"] + [f"{c} [{self.units[c]}]" for c in cols])
            data = np.column_stack([self.time_s] + [self.signals[c] for c in cols])
            for row in data:
                w.writerow([repr(float(v)) for v in row])
        return path

    def to_npz(self, path: str | Path) -> Path:
        """Write an ``.npz`` with ``time_s``, one array per signal, units and metadata (JSON)."""
        path = Path(path)
        arrays = {f"signal/{k}": np.asarray(v) for k, v in self.signals.items()}
        np.savez(path, time_s=self.time_s, names=np.array(list(self.signals)),
                 units=np.array([self.units[k] for k in self.signals]),
                 meta_json=np.array(json.dumps(self._meta_json(), sort_keys=True)), **arrays)
        return path if path.suffix == ".npz" else path.with_suffix(path.suffix + ".npz")

    def _meta_json(self) -> dict[str, Any]:
        return {"status": self.status, "message": self.message, "metadata": _jsonable(self.metadata)}

    def truncated(self, n: int, *, status: str, message: str) -> SimResult:
        """The first ``n`` samples with a new status (used for partial results)."""
        return SimResult(self.time_s[:n].copy(), {k: v[:n].copy() for k, v in self.signals.items()},
                         dict(self.units), dict(self.metadata), status, message)


def load_npz(path: str | Path) -> SimResult:
    """Read a result written by :meth:`SimResult.to_npz`."""
    with np.load(path, allow_pickle=False) as z:
        names = [str(n) for n in z["names"]]
        units = dict(zip(names, (str(u) for u in z["units"]), strict=True))
        meta = json.loads(str(z["meta_json"]))
        signals = {n: z[f"signal/{n}"].copy() for n in names}
        return SimResult(z["time_s"].copy(), signals, units, meta["metadata"], meta["status"], meta["message"])


def _jsonable(obj):
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float | int | str | bool) or obj is None:
        return obj
    return str(obj)
