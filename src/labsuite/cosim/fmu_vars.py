"""Variables of an FMU by type: value references per type, bus signals, setters and getters.

FMI numbers value references per type in FMI 2 (a Real and an Integer may share one), and FMI 3
has twelve numeric/boolean types plus arrays. This module turns a parsed model description into
typed records (:class:`FMUVar`), checks up front what the master supports, and provides the typed
get/set groups used by :class:`~labsuite.cosim.FMUBlock` when an FMU is not Real-only.

On the master's bus every value is a float64: integers (up to 2**53 in magnitude, checked) and
booleans (0/1) are exact. An array variable of FMI 3 becomes one signal per element, named
``y[1]``, ``y[2]``, ... (``A[1,2]`` for several dimensions; 1-based, row-major as FMI 3 serializes
arrays).
"""

from __future__ import annotations

import ctypes
import itertools
from collections.abc import Sequence
from ctypes import c_bool, c_char_p, c_double, c_float, c_int, c_size_t, c_void_p
from dataclasses import dataclass

import numpy as np

__all__ = ["FMUVar", "TypeGroup", "read_variables", "FMI2_API", "FMI3_API"]

#: FMI 2 variable type -> (API suffix, ctypes element type, numpy dtype, signal kind)
FMI2_API = {
    "Real": ("Real", c_double, np.float64, "real"),
    "Integer": ("Integer", c_int, np.int32, "integer"),
    "Enumeration": ("Integer", c_int, np.int32, "integer"),
    "Boolean": ("Boolean", c_int, np.int32, "boolean"),
    "String": ("String", c_char_p, None, None),
}
#: FMI 3 variable type -> (API suffix, ctypes element type, numpy dtype, signal kind)
FMI3_API = {
    "Float64": ("Float64", c_double, np.float64, "real"),
    "Float32": ("Float32", c_float, np.float32, "real"),
    "Int8": ("Int8", ctypes.c_int8, np.int8, "integer"),
    "UInt8": ("UInt8", ctypes.c_uint8, np.uint8, "integer"),
    "Int16": ("Int16", ctypes.c_int16, np.int16, "integer"),
    "UInt16": ("UInt16", ctypes.c_uint16, np.uint16, "integer"),
    "Int32": ("Int32", ctypes.c_int32, np.int32, "integer"),
    "UInt32": ("UInt32", ctypes.c_uint32, np.uint32, "integer"),
    "Int64": ("Int64", ctypes.c_int64, np.int64, "integer"),
    "UInt64": ("UInt64", ctypes.c_uint64, np.uint64, "integer"),
    "Enumeration": ("Int64", ctypes.c_int64, np.int64, "integer"),
    "Boolean": ("Boolean", c_bool, np.bool_, "boolean"),
    "String": ("String", c_char_p, None, None),
    "Binary": ("Binary", None, None, None),
    "Clock": ("Clock", None, None, None),
}
_EXACT = 2.0 ** 53


@dataclass(frozen=True)
class FMUVar:
    """One model variable with what the master needs to address it.

    Attributes
    ----------
    name, vr, type : str, int, str
        Name, value reference and FMI type (``"Real"``, ``"Int32"``, ``"Enumeration"`` ...).
    api : str
        Suffix of the get/set functions (``"Real"``, ``"Integer"``, ``"Float64"``, ``"Int64"`` ...).
    kind : str or None
        Signal kind on the bus (``"real"``, ``"integer"``, ``"boolean"``), ``None`` for String,
        Binary and Clock (not on the bus).
    shape : tuple of int
        ``()`` for scalars, the array dimensions otherwise.
    causality, variability, initial, unit, description : str
        From the model description.
    """

    name: str
    vr: int
    type: str
    api: str
    kind: str | None
    shape: tuple[int, ...]
    causality: str
    variability: str
    initial: str | None
    unit: str
    description: str

    @property
    def size(self) -> int:
        """Number of values (1 for a scalar)."""
        return int(np.prod(self.shape)) if self.shape else 1

    @property
    def discrete(self) -> bool:
        """Whether the variable changes only at events (set in event mode in model exchange)."""
        return self.kind != "real" or self.variability in ("discrete", "fixed", "tunable", "constant")

    def element_names(self) -> list[str]:
        """Bus signal names: the name for a scalar, ``name[i,j]`` (1-based, row-major) for an array."""
        if not self.shape:
            return [self.name]
        return [f"{self.name}[{','.join(str(i + 1) for i in idx)}]"
                for idx in itertools.product(*(range(n) for n in self.shape))]


def _unit(v) -> str:
    if v.unit:
        return str(v.unit)
    dt = getattr(v, "declaredType", None)
    if dt is not None and getattr(dt, "unit", None):
        return str(dt.unit)
    return ""


def read_variables(md, fmu_name: str) -> tuple[dict[str, FMUVar], list[str]]:
    """Typed records of every variable of ``md`` and the problems found (unsupported types, sizes).

    Parameters
    ----------
    md : fmpy.model_description.ModelDescription
        The parsed model description.
    fmu_name : str
        File name for the messages.

    Returns
    -------
    variables : dict of str to FMUVar
    problems : list of str
        Array dimensions that cannot be resolved.
    """
    v3 = md.fmiVersion.startswith("3.")
    table = FMI3_API if v3 else FMI2_API
    out: dict[str, FMUVar] = {}
    problems: list[str] = []
    by_vr = {v.valueReference: v for v in md.modelVariables} if v3 else {}
    for v in md.modelVariables:
        api, _ct, _dt, kind = table.get(v.type, (v.type, None, None, None))
        shape: list[int] = []
        for d in getattr(v, "dimensions", None) or []:
            if d.start is not None:
                shape.append(int(d.start))
                continue
            sp = d.variable if d.variable is not None else by_vr.get(d.valueReference)
            try:
                shape.append(int(sp.start))
            except (AttributeError, TypeError, ValueError):
                problems.append(f"FMU '{fmu_name}': array '{v.name}' has a dimension (value reference "
                                f"{d.valueReference}) without a start value: its size cannot be determined")
                shape.append(0)
        out[v.name] = FMUVar(v.name, int(v.valueReference), v.type, api, kind, tuple(shape), v.causality or "local",
                             v.variability or "continuous", v.initial, _unit(v), v.description or "")
    return out, problems


def _proto(func, *argtypes):
    return ctypes.CFUNCTYPE(c_int, *argtypes)(ctypes.cast(func, c_void_p).value)


class TypeGroup:
    """Variables of one API type read or written together, with their slots in a float64 vector.

    Parameters
    ----------
    dll : ctypes.CDLL
        The FMU's library.
    v3 : bool
        FMI 3 (``nValues`` argument) or FMI 2.
    api : str
        Suffix of the functions (``"Integer"``, ``"Int64"`` ...).
    variables : sequence of FMUVar
        The variables (in order).
    slots : sequence of int
        For each value (array elements expanded), its index in the float64 vector.
    """

    def __init__(self, dll, v3: bool, api: str, variables: Sequence[FMUVar], slots: Sequence[int]):
        table = FMI3_API if v3 else FMI2_API
        key = next(k for k, row in table.items() if row[0] == api)
        _, self.ctype, self.dtype, _ = table[key]
        self.api, self.v3 = api, v3
        self.names = [e for v in variables for e in v.element_names()]
        self.vr = np.array([v.vr for v in variables], dtype=np.uint32)
        self.n_vr = len(self.vr)
        self.n_values = sum(v.size for v in variables)
        self.slots = np.asarray(slots, dtype=np.intp)
        self.buf = np.zeros(self.n_values, dtype=self.dtype)
        self.is_int = np.issubdtype(self.dtype, np.integer)
        self.is_bool = self.dtype == np.bool_ or (api == "Boolean")
        if self.is_int:
            info = np.iinfo(self.dtype)
            self.lo, self.hi = float(info.min), float(info.max)
            self.wide = info.bits == 64
        prefix = "fmi3" if v3 else "fmi2"
        args = (c_void_p, c_void_p, c_size_t, c_void_p) + ((c_size_t,) if v3 else ())
        self.get_name, self.set_name = f"{prefix}Get{api}", f"{prefix}Set{api}"
        self._get = _proto(getattr(dll, self.get_name), *args)
        self._set = _proto(getattr(dll, self.set_name), *args)
        self._vr_p, self._buf_p = self.vr.ctypes.data, self.buf.ctypes.data

    def get(self, comp) -> int:
        """Read the values into :attr:`buf`; returns the FMI status."""
        if self.v3:
            return self._get(comp, self._vr_p, self.n_vr, self._buf_p, self.n_values)
        return self._get(comp, self._vr_p, self.n_vr, self._buf_p)

    def set(self, comp) -> int:
        """Write :attr:`buf`; returns the FMI status."""
        if self.v3:
            return self._set(comp, self._vr_p, self.n_vr, self._buf_p, self.n_values)
        return self._set(comp, self._vr_p, self.n_vr, self._buf_p)

    def to_float(self, y: np.ndarray) -> str | None:
        """Copy :attr:`buf` into ``y[slots]``; returns the name of a value not exact in float64, if any."""
        if self.is_int and self.wide:
            bad = np.nonzero(np.abs(self.buf.astype(np.float64)) > _EXACT)[0]
            if bad.size:
                return f"{self.names[bad[0]]} = {self.buf[bad[0]]} (beyond 2**53, not exact on the float64 bus)"
        y[self.slots] = self.buf
        return None

    def from_float(self, u: np.ndarray) -> str | None:
        """Fill :attr:`buf` from ``u[slots]``; returns a description of a value that does not fit, if any."""
        vals = u[self.slots]
        if self.is_bool:
            bad = np.nonzero((vals != 0) & (vals != 1))[0]
            if bad.size:
                return f"{self.names[bad[0]]} = {float(vals[bad[0]])!r} (a boolean input takes 0 or 1)"
            self.buf[:] = vals != 0
            return None
        if self.is_int:
            bad = np.nonzero(~np.isfinite(vals) | (vals != np.round(vals)) | (vals < self.lo) | (vals > self.hi))[0]
            if bad.size:
                return (f"{self.names[bad[0]]} = {float(vals[bad[0]])!r} (not an integer in [{self.lo:.0f}, "
                        f"{self.hi:.0f}])")
        self.buf[:] = vals
        return None


_ = (c_float, c_bool)
