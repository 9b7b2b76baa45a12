"""Minimal ctypes access to an FMI 2 CoSimulation binary (no fmpy wrapper layer).

Used by the benchmark (``benchmarks/bench_fmu.py``) to time ``fmi2DoStep`` itself and by the
tests to call the API with deliberately bad arguments and collect the logged messages.
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path

from labsuite.errors import SimulationError

__all__ = ["RawFMU2"]

_LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
_ALLOC = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t)
_FREE = ctypes.CFUNCTYPE(None, ctypes.c_void_p)
_STEP_FINISHED = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int)


class _Callbacks(ctypes.Structure):
    _fields_ = [("logger", _LOGGER), ("allocateMemory", _ALLOC), ("freeMemory", _FREE),
                ("stepFinished", _STEP_FINISHED), ("componentEnvironment", ctypes.c_void_p)]


class RawFMU2:
    """An FMI 2 FMU's shared library loaded with ctypes, one instance.

    Parameters
    ----------
    fmu : str or Path
        The ``.fmu`` file.
    fmi_type : {"CoSimulation", "ModelExchange"}
        Interface to instantiate.

    Notes
    -----
    The FMU is extracted to a temporary folder removed by :meth:`close`. Messages logged by the FMU
    are collected in :attr:`messages` as ``(status, category, text)``. Use as a context manager.
    """

    def __init__(self, fmu: str | Path, *, fmi_type: str = "CoSimulation"):
        from fmpy import read_model_description

        self.md = read_model_description(str(fmu))
        ident = self.md.coSimulation.modelIdentifier
        self._dir = Path(tempfile.mkdtemp(prefix="labsuite-raw-"))
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(self._dir)
        self.lib = ctypes.CDLL(str(self._dir / "binaries" / "linux64" / f"{ident}.so"))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[tuple[int, str, str]] = []
        libc = ctypes.CDLL(None)
        libc.calloc.restype = ctypes.c_void_p
        libc.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
        libc.free.argtypes = [ctypes.c_void_p]
        self._logger = _LOGGER(self._log)
        self._alloc = _ALLOC(lambda n, s: libc.calloc(n, s))
        self._free = _FREE(lambda p: libc.free(p))
        self._step_finished = _STEP_FINISHED(0)
        self._callbacks = _Callbacks(self._logger, self._alloc, self._free, self._step_finished, None)
        L = self.lib
        c_p, c_d, c_i, c_s = ctypes.c_void_p, ctypes.c_double, ctypes.c_int, ctypes.c_size_t
        L.fmi2Instantiate.restype = c_p
        L.fmi2Instantiate.argtypes = [ctypes.c_char_p, c_i, ctypes.c_char_p, ctypes.c_char_p,
                                      ctypes.POINTER(_Callbacks), c_i, c_i]
        L.fmi2SetupExperiment.argtypes = [c_p, c_i, c_d, c_d, c_i, c_d]
        for name in ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset"):
            getattr(L, name).argtypes = [c_p]
        L.fmi2FreeInstance.argtypes = [c_p]
        L.fmi2FreeInstance.restype = None
        L.fmi2DoStep.argtypes = [c_p, c_d, c_d, c_i]
        vr_arr = ctypes.POINTER(ctypes.c_uint)
        L.fmi2GetReal.argtypes = [c_p, vr_arr, c_s, ctypes.POINTER(c_d)]
        L.fmi2SetReal.argtypes = [c_p, vr_arr, c_s, ctypes.POINTER(c_d)]
        L.fmi2GetDirectionalDerivative.argtypes = [c_p, vr_arr, c_s, vr_arr, c_s, ctypes.POINTER(c_d),
                                                   ctypes.POINTER(c_d)]
        kind = 1 if fmi_type == "CoSimulation" else 0
        self.c = L.fmi2Instantiate(b"raw", kind, self.md.guid.encode(), None, ctypes.byref(self._callbacks), 0, 0)
        if not self.c:
            raise SimulationError(f"fmi2Instantiate failed: {self.messages}")

    def _log(self, env, name, status, category, message) -> None:
        self.messages.append((int(status), (category or b"").decode(), (message or b"").decode()))

    def initialize(self, start_time_s: float = 0.0) -> int:
        """SetupExperiment + Enter/ExitInitializationMode; returns the worst status."""
        s = [self.lib.fmi2SetupExperiment(self.c, 0, 0.0, start_time_s, 0, 0.0),
             self.lib.fmi2EnterInitializationMode(self.c), self.lib.fmi2ExitInitializationMode(self.c)]
        return max(s)

    def get(self, names: Sequence[str]) -> tuple[int, list[float]]:
        """``fmi2GetReal`` by names; returns (status, values)."""
        return self.get_vr([self.vr[n] for n in names])

    def get_vr(self, vrs: Sequence[int]) -> tuple[int, list[float]]:
        """``fmi2GetReal`` by value references."""
        n = len(vrs)
        out = (ctypes.c_double * max(n, 1))()
        s = self.lib.fmi2GetReal(self.c, (ctypes.c_uint * max(n, 1))(*vrs), n, out)
        return s, list(out[:n])

    def set_vr(self, vrs: Sequence[int], values: Sequence[float]) -> int:
        """``fmi2SetReal`` by value references; returns the status."""
        n = len(vrs)
        return self.lib.fmi2SetReal(self.c, (ctypes.c_uint * max(n, 1))(*vrs), n,
                                    (ctypes.c_double * max(n, 1))(*values))

    def set(self, values: dict[str, float]) -> int:
        """``fmi2SetReal`` by names."""
        return self.set_vr([self.vr[k] for k in values], list(values.values()))

    def close(self) -> None:
        """Free the instance and remove the extracted files."""
        if self.c:
            self.lib.fmi2FreeInstance(self.c)
            self.c = None
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> RawFMU2:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
