"""Optional compiled step loop (``Simulation.run(engine="c")``).

When every discrete block describes its step as primitive operations on the signal bus
(``c_ops``; the built-in LQR, Kalman, noise blocks do) and every FMU is a co-simulation
:class:`~labsuite.cosim.FMUBlock`, the whole step loop (blocks, recording, FMI calls through their
function pointers) runs in C (``engine.c``, compiled once with the system C compiler into a cache
directory), returning to Python every :data:`~labsuite.cosim.master.DIVERGENCE_CHECK_STEPS` steps for
the non-finite and divergence checks. Semantics are those of the Python loop; results agree to
rounding (C's dot products vs. numpy's).

Primitive operations (``dict(kind=..., n=..., m=..., a=..., b=..., c=..., when=...)`` with float64
contiguous arrays; ``j = k // period`` is the hit index): ``copy`` c = a, ``add`` c = a + b, ``sub``
c = a - b, ``gemv`` c = a @ b (a: n x m), ``rsub`` c = a - c, ``clip`` c = min(max(c, a), b),
``round`` c = a * rint(b / a), ``axpy`` c += s (a - b), ``rowcopy`` c = a[j], ``rowadd``
c = b + a[j], ``gather`` c = bus[vr_in], ring buffers of m rows: ``rowput`` c[j mod m] = a,
``rowget_delay`` c = a[(j - n_out) mod m] (zeros while j < n_out unless n_in), ``fillrows`` every row
of c = a; ``when`` is ``"always"``, ``"first"`` (k = 0) or ``"later"`` (k > 0).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from ctypes import c_int, c_long, c_void_p
from pathlib import Path

import numpy as np

__all__ = ["available", "OPS"]

OPS = {"copy": 0, "add": 1, "gemv": 2, "rsub": 3, "clip": 4, "rowcopy": 5, "rowadd": 6, "gather": 7, "sub": 8,
       "round": 9, "axpy": 12, "rowput": 13, "rowget_delay": 14, "fillrows": 15}
WHEN = {"always": 0, "first": 1, "later": 2}
_SOURCE = Path(__file__).with_name("engine.c")
_lib = None
_error: str | None = None


class Op(ctypes.Structure):
    """Mirror of ``op_t`` in engine.c."""

    _fields_ = [("kind", c_long), ("period", c_long), ("when", c_long), ("n", c_long), ("m", c_long),
                ("a", c_void_p), ("b", c_void_p), ("c", c_void_p), ("inst", c_void_p), ("f_set", c_void_p),
                ("f_do", c_void_p), ("f_get", c_void_p), ("vr_in", c_void_p), ("vr_out", c_void_p),
                ("n_in", c_long), ("n_out", c_long), ("s", ctypes.c_double)]


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    d = Path(base) / "labsuite"
    try:
        d.mkdir(parents=True, exist_ok=True)
        return d
    except OSError:  # pragma: no cover - read-only home
        return Path(tempfile.gettempdir())


def library():
    """The compiled engine (compiled on first use), or None when no C compiler works."""
    global _lib, _error
    if _lib is not None or _error is not None:
        return _lib
    src = _SOURCE.read_bytes()
    tag = hashlib.sha256(src).hexdigest()[:16]
    so = _cache_dir() / f"labsuite_cosim_engine_{tag}.so"
    try:
        if not so.exists():
            tmp = so.with_suffix(f".{os.getpid()}.tmp")
            cc = os.environ.get("CC", "gcc")
            subprocess.run([cc, "-O2", "-shared", "-fPIC", str(_SOURCE), "-o", str(tmp), "-lm"], check=True,
                           capture_output=True, timeout=120)
            os.replace(tmp, so)
        lib = ctypes.CDLL(str(so))
        fn = lib.labsuite_run
        fn.restype = c_int
        fn.argtypes = [c_void_p, c_long, c_void_p, c_long, c_void_p, c_long, c_void_p, c_long, c_long, c_long,
                       ctypes.c_double, ctypes.c_double, c_void_p, c_void_p]
        _lib = lib
    except (OSError, subprocess.SubprocessError) as exc:
        _error = f"compiled engine unavailable: {exc}"
    return _lib


def available() -> bool:
    """Whether the compiled engine can be used on this machine."""
    return library() is not None


def build_ops(items: list[dict], keep: list) -> ctypes.Array:
    """Translate op dicts into an ``Op`` array (arrays referenced by ``keep`` stay alive)."""
    arr = (Op * max(1, len(items)))()
    for i, it in enumerate(items):
        o = arr[i]
        kind = it["kind"]
        o.kind = OPS[kind] if isinstance(kind, str) else int(kind)
        o.period = int(it.get("period", 1))
        o.when = WHEN[it.get("when", "always")]
        o.n, o.m = int(it.get("n", 0)), int(it.get("m", 0))
        for key in ("a", "b", "c"):
            v = it.get(key)
            if v is not None:
                if not (v.dtype == np.float64 and v.flags.c_contiguous):
                    raise ValueError(f"op {kind}: array '{key}' must be contiguous float64")
                keep.append(v)
                setattr(o, key, v.ctypes.data)
        for key in ("inst", "f_set", "f_do", "f_get"):
            if it.get(key) is not None:
                setattr(o, key, int(it[key]))
        for key in ("vr_in", "vr_out"):
            v = it.get(key)
            if v is not None:
                v = np.ascontiguousarray(v, dtype=np.uint32)
                keep.append(v)
                setattr(o, key, v.ctypes.data)
        o.n_in, o.n_out = int(it.get("n_in", 0)), int(it.get("n_out", 0))
        o.s = float(it.get("s", 0.0))
    return arr


def run_chunk(dops, nd, cops, nc, bus, rec, k0, k1, n, t0, dt) -> tuple[int, int, int]:
    """Run steps ``k0 <= k < k1``; returns ``(rc, k_fail, status)`` (rc = 1-based failing FMU op)."""
    k_fail = c_long(0)
    status = c_int(0)
    rc = library().labsuite_run(ctypes.addressof(dops), nd, ctypes.addressof(cops), nc, bus.ctypes.data,
                                bus.shape[0], rec.ctypes.data, k0, k1, n, t0, dt, ctypes.addressof(k_fail),
                                ctypes.addressof(status))
    return rc, k_fail.value, status.value
