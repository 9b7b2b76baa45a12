"""FMU wrapper for the master: FMI 2.0 / 3.0 co-simulation, or model exchange through an integrator.

:class:`FMUBlock` wraps any FMU (labsuite's or another tool's). It parses the model description
once into name -> value reference maps with units, runs the instance lifecycle with fmpy
(instantiate, start values, initialization, terminate, free), and in the hot loop calls the FMI
C functions directly through ctypes prototypes on preallocated value-reference and value arrays
(no per-call Python wrapper, no per-step allocation), writing the outputs straight into the
master's signal bus.

* **Co-simulation** (``interface="cs"``, the default when the FMU has it): one ``fmi2DoStep`` /
  ``fmi3DoStep`` of the master step ``dt_s`` per step; the FMU's own solver does the integration.
* **Model exchange** (``interface="me"``, the only choice for ME-only FMUs such as CasADi's
  ``DaeBuilder.export_fmu``): the master integrates the FMU's state derivatives from ``t_k`` to
  ``t_{k+1}`` with inputs held, using ``scipy.integrate.solve_ivp`` with an implicit, stiff-capable
  method (Radau IIA by default: the Twin Rotor's armature poles are near -9300 rad/s, far beyond
  the stability limit of explicit methods at a 1 ms step). The solver is restarted at each
  communication point, which is exact for inputs that jump there (sample-and-hold). FMUs with
  event indicators are rejected (the master has no event location).
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from ctypes import c_bool, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path
from typing import Any

import numpy as np

from labsuite.cosim.block import ContinuousBlock, Signal, check_names
from labsuite.errors import InputError, SimulationError, suggest

__all__ = ["FMUBlock", "fmu_sha256"]

_REAL_TYPES = ("Real", "Float64")


def fmu_sha256(path: str | Path) -> str:
    """SHA-256 hex digest of an FMU file."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _proto(func, *argtypes):
    """An independent ctypes prototype (restype int) at the address of ``func``."""
    return ctypes.CFUNCTYPE(c_int, *argtypes)(ctypes.cast(func, c_void_p).value)


class FMUBlock(ContinuousBlock):
    """A plant FMU as a continuous block of the master.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file (FMI 2.0 or 3.0).
    name : str
        Block name used in the wiring (``"plant.phi"``).
    start_values : mapping of str to float, optional
        Values set before initialization: parameters, initial states (``initial="exact"``) and
        input start values, by FMU variable name, in the FMU's units.
    outputs : sequence of str, optional
        FMU variables exposed as block outputs. Default: the FMU's outputs followed by its
        continuous states (the true states, recorded in the result) that are not outputs.
    interface : {"auto", "cs", "me"}
        ``"auto"`` uses co-simulation when the FMU provides it, else model exchange.
    integrator : {"Radau", "BDF", "LSODA"}
        ``solve_ivp`` method for model exchange.
    rtol, atol : float
        Integrator tolerances for model exchange (relative, and absolute in state units).

    Raises
    ------
    InputError
        Unknown file, interface or variable names (every problem listed, with suggestions).
    """

    def __init__(self, path: str | Path, *, name: str = "plant", start_values: Mapping[str, float] | None = None,
                 outputs: Sequence[str] | None = None, interface: str = "auto", integrator: str = "Radau",
                 rtol: float = 1e-6, atol: float = 1e-9):
        import fmpy
        from fmpy.model_description import ValidationError

        self.path = Path(path)
        problems: list[str] = []
        if not self.path.is_file():
            raise InputError(f"FMU '{self.path}' does not exist")
        if interface not in ("auto", "cs", "me"):
            problems.append(f"interface '{interface}' is unknown; expected auto, cs or me")
        if integrator not in ("Radau", "BDF", "LSODA"):
            problems.append(f"integrator '{integrator}' is unknown{suggest(integrator, ['Radau', 'BDF', 'LSODA'])}; "
                            "expected Radau, BDF or LSODA (stiff-capable)")
        if not (rtol > 0 and atol > 0):
            problems.append(f"rtol = {rtol}, atol = {atol}: expected positive tolerances")
        self.validation_problems: tuple[str, ...] = ()
        try:
            md = fmpy.read_model_description(str(self.path))
        except ValidationError as exc:  # e.g. CasADi's FMUs lack <UnitDefinitions>
            self.validation_problems = tuple(str(p) for p in exc.problems)
            md = fmpy.read_model_description(str(self.path), validate=False)
        except Exception as exc:  # not a zip / no modelDescription.xml
            raise InputError(f"FMU '{self.path}': cannot read the model description: {exc}") from None
        self.md = md
        self.name = name
        self.fmi_version = md.fmiVersion
        if not (self.fmi_version.startswith("2.") or self.fmi_version.startswith("3.")):
            problems.append(f"FMU '{self.path.name}': FMI {self.fmi_version} is not supported (expected 2.0 or 3.0)")
        if interface == "auto":
            interface = "cs" if md.coSimulation is not None else "me"
        if interface == "cs" and md.coSimulation is None:
            problems.append(f"FMU '{self.path.name}' has no co-simulation interface; use interface='me'")
        if interface == "me" and md.modelExchange is None:
            problems.append(f"FMU '{self.path.name}' has no model-exchange interface; use interface='cs'")
        if interface == "me" and md.numberOfEventIndicators:
            problems.append(f"FMU '{self.path.name}' has {md.numberOfEventIndicators} event indicators: the "
                            "master's model-exchange integrator has no event location; use co-simulation")
        self.interface = interface
        self.integrator, self.rtol, self.atol = integrator, float(rtol), float(atol)
        self._vars = {v.name: v for v in md.modelVariables}
        self.state_names = tuple(d.variable.derivative.name for d in md.derivatives)
        fmu_outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type in _REAL_TYPES]
        if outputs is None:
            outputs = fmu_outputs + [s for s in self.state_names if s not in fmu_outputs]
        else:
            problems += check_names(outputs, list(self._vars), what=f"FMU '{self.path.name}' variable")
        self._in_names = [v.name for v in md.modelVariables if v.causality == "input" and v.type in _REAL_TYPES]
        self.start_values = {k: float(v) for k, v in (start_values or {}).items()}
        problems += check_names(self.start_values, list(self._vars), what=f"FMU '{self.path.name}' start value")
        for key in self.start_values:
            v = self._vars.get(key)
            if v is not None and (v.causality not in ("parameter", "input") and v.initial not in ("exact", "approx")
                                  or v.variability == "constant"):
                problems.append(f"FMU '{self.path.name}': '{key}' (causality {v.causality}, initial {v.initial}) "
                                "cannot be given a start value")
        if problems:
            raise InputError(problems)
        self.inputs = tuple(Signal(n, _unit(self._vars[n]), self._vars[n].description or "") for n in self._in_names)
        self.outputs = tuple(Signal(n, _unit(self._vars[n]), self._vars[n].description or "") for n in outputs)
        self.sha256 = fmu_sha256(self.path)
        self._fmu = None
        self._tmpdir: str | None = None
        self.wired_inputs: tuple[str, ...] = ()

    # -- metadata ------------------------------------------------------------------------
    def parameters(self) -> dict[str, Any]:
        """FMU identity and options for the result metadata."""
        return {"fmu": self.path.name, "sha256": self.sha256, "fmi_version": self.fmi_version,
                "interface": self.interface, "model_name": self.md.modelName,
                "generation_tool": self.md.generationTool, "start_values": dict(self.start_values),
                "integrator": self.integrator if self.interface == "me" else None,
                "rtol": self.rtol if self.interface == "me" else None,
                "atol": self.atol if self.interface == "me" else None,
                "validation_problems": list(self.validation_problems)}

    # -- lifecycle -----------------------------------------------------------------------
    def open(self, *, t0_s: float, t_final_s: float, wired_inputs: Sequence[str]) -> None:
        """Extract, instantiate and initialize the FMU at ``t0_s``.

        Parameters
        ----------
        t0_s, t_final_s : float
            Start and stop time in s.
        wired_inputs : sequence of str
            The inputs the master drives (in the order of the buffer passed to :meth:`bind`);
            the others keep their start values.
        """
        import fmpy

        self.close()
        self.wired_inputs = tuple(wired_inputs)
        self._initialized = False
        self._tmpdir = tempfile.mkdtemp(prefix="labsuite-fmu-")
        fmpy.extract(str(self.path), self._tmpdir)
        v3 = self.fmi_version.startswith("3.")
        kind = self.md.coSimulation if self.interface == "cs" else self.md.modelExchange
        kw = dict(guid=self.md.guid, unzipDirectory=self._tmpdir, modelIdentifier=kind.modelIdentifier,
                  instanceName=self.name)
        try:
            if v3:
                cls = fmpy.fmi3.FMU3Slave if self.interface == "cs" else fmpy.fmi3.FMU3Model
                self._fmu = fmu = cls(**kw)
                self._messages: list[str] = []
                fmu.instantiate(logMessage=self._log3)
            else:
                cls = fmpy.fmi2.FMU2Slave if self.interface == "cs" else fmpy.fmi2.FMU2Model
                self._fmu = fmu = cls(**kw)
                self._messages = []
                fmu.instantiate(callbacks=self._callbacks2())
                fmu.setupExperiment(startTime=t0_s)
            self._set_named(self.start_values)
            if v3:
                fmu.enterInitializationMode(startTime=t0_s)
            else:
                fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            self._initialized = True
            if self.interface == "me":
                self._finish_me_init(v3)
        except SimulationError:
            raise
        except Exception as exc:
            self.close()
            raise SimulationError(f"FMU '{self.name}' ({self.path.name}) failed to initialize at t = {t0_s:g} s: "
                                  f"{exc}", time_s=t0_s, block=self.name) from exc
        self._setup_fast_calls(v3)

    def _callbacks2(self):
        """FMI 2 callbacks whose logger keeps the FMU's messages (for the error text) instead of printing."""
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
            fmi2StepFinishedTYPE,
        )

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self._log2)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        cb.stepFinished = fmi2StepFinishedTYPE()
        cb.componentEnvironment = None
        self._cb2 = cb  # keep alive
        return cb

    def _log2(self, env, instance, status, category, message):  # pragma: no cover - depends on the FMU
        self._messages.append(f"[{status}] {message.decode(errors='replace') if message else ''}")

    def _log3(self, env, status, category, message):  # pragma: no cover - depends on the FMU
        self._messages.append(f"[{status}] {message.decode(errors='replace') if message else ''}")

    def _set_named(self, values: Mapping[str, float]) -> None:
        if not values:
            return
        vrs = [self._vars[k].valueReference for k in values]
        vals = [float(v) for v in values.values()]
        if self.fmi_version.startswith("3."):
            self._fmu.setFloat64(vrs, vals)
        else:
            self._fmu.setReal(vrs, vals)

    def _finish_me_init(self, v3: bool) -> None:
        fmu = self._fmu
        while True:
            if v3:
                need_update, terminate, *_ = fmu.updateDiscreteStates()
            else:
                need_update, terminate, *_ = fmu.newDiscreteStates()
            if terminate:
                raise SimulationError(f"FMU '{self.name}' requested termination during initialization",
                                      block=self.name)
            if not need_update:
                break
        fmu.enterContinuousTimeMode()
        self.nx = len(self.state_names)

    def _setup_fast_calls(self, v3: bool) -> None:
        dll = self._fmu.dll
        self._comp = self._fmu.component.value if hasattr(self._fmu.component, "value") else self._fmu.component
        vr_type = np.uint32
        self._vr_in = np.array([self._vars[n].valueReference for n in self.wired_inputs], dtype=vr_type)
        self._vr_out = np.array([self._vars[s.name].valueReference for s in self.outputs], dtype=vr_type)
        self._vr_in_p = self._vr_in.ctypes.data
        self._vr_out_p = self._vr_out.ctypes.data
        self._n_in, self._n_out = len(self._vr_in), len(self._vr_out)
        self._y_own = np.zeros(self._n_out)
        self._u_own = np.zeros(self._n_in)
        self.bind(self._u_own, self._y_own)
        if v3:
            self._get = _proto(dll.fmi3GetFloat64, c_void_p, c_void_p, c_size_t, c_void_p, c_size_t)
            self._set = _proto(dll.fmi3SetFloat64, c_void_p, c_void_p, c_size_t, c_void_p, c_size_t)
        else:
            self._get = _proto(dll.fmi2GetReal, c_void_p, c_void_p, c_size_t, c_void_p)
            self._set = _proto(dll.fmi2SetReal, c_void_p, c_void_p, c_size_t, c_void_p)
        if self.interface == "cs":
            if v3:
                self._do3 = _proto(dll.fmi3DoStep, c_void_p, c_double, c_double, c_bool,
                                   c_void_p, c_void_p, c_void_p, c_void_p)
                self._flags = (c_bool * 3)()
                self._last_t = c_double()
                base = ctypes.addressof(self._flags)
                self._flag_p = (base, base + 1, base + 2, ctypes.addressof(self._last_t))
            else:
                self._do2 = _proto(dll.fmi2DoStep, c_void_p, c_double, c_double, c_int)
            self.advance = self._advance_cs3 if v3 else self._advance_cs2
        else:
            self._x = np.zeros(self.nx)
            self._dx = np.zeros(self.nx)
            if v3:
                self._set_time = _proto(dll.fmi3SetTime, c_void_p, c_double)
                self._set_x = _proto(dll.fmi3SetContinuousStates, c_void_p, c_void_p, c_size_t)
                self._get_x = _proto(dll.fmi3GetContinuousStates, c_void_p, c_void_p, c_size_t)
                self._get_dx = _proto(dll.fmi3GetContinuousStateDerivatives, c_void_p, c_void_p, c_size_t)
                self._completed = _proto(dll.fmi3CompletedIntegratorStep, c_void_p, c_bool, c_void_p, c_void_p)
            else:
                self._set_time = _proto(dll.fmi2SetTime, c_void_p, c_double)
                self._set_x = _proto(dll.fmi2SetContinuousStates, c_void_p, c_void_p, c_size_t)
                self._get_x = _proto(dll.fmi2GetContinuousStates, c_void_p, c_void_p, c_size_t)
                self._get_dx = _proto(dll.fmi2GetDerivatives, c_void_p, c_void_p, c_size_t)
                self._completed = _proto(dll.fmi2CompletedIntegratorStep, c_void_p, c_int, c_void_p, c_void_p)
            self._ev = (c_int * 2)() if not v3 else (c_bool * 2)()
            evb = ctypes.addressof(self._ev)
            self._ev_p = (evb, evb + ctypes.sizeof(self._ev) // 2)
            self._check(self._get_x(self._comp, self._x.ctypes.data, self.nx), "GetContinuousStates", None)
            self.advance = self._advance_me

    def bind(self, u: np.ndarray, y: np.ndarray) -> None:
        """Use ``u`` (wired inputs, filled by the master) and ``y`` (a view of the signal bus) as buffers.

        Parameters
        ----------
        u : ndarray of float64, shape (len(wired_inputs),)
            Contiguous input buffer.
        y : ndarray of float64, shape (len(outputs),)
            Contiguous output buffer (typically a slice of the master's bus).
        """
        if not (u.flags.c_contiguous and y.flags.c_contiguous and u.dtype == np.float64 and y.dtype == np.float64):
            raise InputError("FMUBlock.bind: buffers must be contiguous float64 arrays")
        self._u, self._y = u, y
        self._u_p, self._y_p = u.ctypes.data, y.ctypes.data

    @property
    def c_compatible(self) -> bool:
        """Whether the compiled engine can drive this FMU (co-simulation)."""
        return self.interface == "cs"

    def c_ops(self) -> list[dict] | None:
        """Compiled-engine description (co-simulation only): set inputs, do step, get outputs."""
        if self.interface != "cs" or self._fmu is None:
            return None
        v3 = self.fmi_version.startswith("3.")
        dll = self._fmu.dll

        def addr(name):
            return ctypes.cast(getattr(dll, name), c_void_p).value

        names = ("fmi3SetFloat64", "fmi3DoStep", "fmi3GetFloat64") if v3 else ("fmi2SetReal", "fmi2DoStep",
                                                                               "fmi2GetReal")
        return [{"kind": 11 if v3 else 10, "inst": self._comp, "f_set": addr(names[0]), "f_do": addr(names[1]),
                 "f_get": addr(names[2]), "vr_in": self._vr_in, "vr_out": self._vr_out, "n_in": self._n_in,
                 "n_out": self._n_out, "a": self._u, "c": self._y, "names": names}]

    def read_outputs(self, t_s: float) -> np.ndarray:
        """Read the outputs at the current time into the bound output buffer and return it."""
        if self.fmi_version.startswith("3."):
            st = self._get(self._comp, self._vr_out_p, self._n_out, self._y_p, self._n_out)
        else:
            st = self._get(self._comp, self._vr_out_p, self._n_out, self._y_p)
        self._check(st, "GetReal", t_s)
        return self._y

    def _check(self, status: int, fn: str, t_s: float | None) -> None:
        if status > 1:
            where = f" at t = {t_s:.6g} s" if t_s is not None else ""
            extra = ""
            if getattr(self, "_messages", None):
                extra = "; FMU log: " + " | ".join(self._messages[-3:])
            raise SimulationError(f"FMU '{self.name}': {fn} returned status {status}{where}{extra}",
                                  time_s=t_s, block=self.name, signal=None)

    def advance(self, t_s: float, dt_s: float) -> None:
        """Advance from ``t_s`` to ``t_s + dt_s`` with the bound inputs held; write the outputs.

        (Replaced per instance by the interface's fast path when the FMU is opened.)

        Raises
        ------
        SimulationError
            On an FMU status worse than warning, or an integrator failure (model exchange).
        """
        raise SimulationError(f"FMU '{self.name}' is not open", block=self.name)

    def _advance_cs2(self, t_s: float, dt_s: float) -> None:
        comp = self._comp
        if self._n_in:
            st = self._set(comp, self._vr_in_p, self._n_in, self._u_p)
            if st > 1:
                self._check(st, "fmi2SetReal", t_s)
        st = self._do2(comp, t_s, dt_s, 1)
        if st > 1:
            self._check(st, "fmi2DoStep", t_s)
        st = self._get(comp, self._vr_out_p, self._n_out, self._y_p)
        if st > 1:
            self._check(st, "fmi2GetReal", t_s + dt_s)

    def _advance_cs3(self, t_s: float, dt_s: float) -> None:
        comp = self._comp
        if self._n_in:
            st = self._set(comp, self._vr_in_p, self._n_in, self._u_p, self._n_in)
            if st > 1:
                self._check(st, "fmi3SetFloat64", t_s)
        f = self._flag_p
        st = self._do3(comp, t_s, dt_s, False, f[0], f[1], f[2], f[3])
        if st > 1 or self._flags[1]:
            self._check(max(st, 3), "fmi3DoStep" + (" (terminateSimulation)" if self._flags[1] else ""), t_s)
        st = self._get(comp, self._vr_out_p, self._n_out, self._y_p, self._n_out)
        if st > 1:
            self._check(st, "fmi3GetFloat64", t_s + dt_s)

    def _advance_me(self, t_s: float, dt_s: float) -> None:
        from scipy.integrate import solve_ivp

        comp, v3, nx = self._comp, self.fmi_version[0] == "3", self.nx
        if self._n_in:
            st = (self._set(comp, self._vr_in_p, self._n_in, self._u_p, self._n_in) if v3
                  else self._set(comp, self._vr_in_p, self._n_in, self._u_p))
            self._check(st, "SetReal (inputs)", t_s)
        xbuf = np.empty(nx)
        dx = self._dx
        xp, dxp = xbuf.ctypes.data, dx.ctypes.data

        def rhs(tau, x):  # local time tau in [0, dt_s]: exact span, no rounding of t_s + dt_s - t_s
            t = t_s + tau
            xbuf[:] = x
            s1 = self._set_time(comp, t)
            s2 = self._set_x(comp, xp, nx)
            s3 = self._get_dx(comp, dxp, nx)
            if s1 > 1 or s2 > 1 or s3 > 1:
                self._check(max(s1, s2, s3), "GetDerivatives", t)
            if not math.isfinite(dx.sum()):
                j = int(np.nonzero(~np.isfinite(dx))[0][0])
                bad = self.state_names[j]
                raise SimulationError(f"FMU '{self.name}': non-finite derivative der({bad}) = {dx[j]} at t = {t:.6g} s "
                                      f"(state {bad} = {x[j]:.6g})", time_s=t, block=self.name, signal=bad)
            return dx.copy()

        try:
            with np.errstate(over="raise", invalid="raise", divide="raise", under="ignore"):
                sol = solve_ivp(rhs, (0.0, dt_s), self._x, method=self.integrator, rtol=self.rtol, atol=self.atol,
                                first_step=dt_s)
        except FloatingPointError as exc:
            raise SimulationError(f"FMU '{self.name}': the {self.integrator} integrator failed on "
                                  f"[{t_s:.6g}, {t_s + dt_s:.6g}] s: {exc}", time_s=t_s, block=self.name) from exc
        if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
            raise SimulationError(f"FMU '{self.name}': the {self.integrator} integrator failed on "
                                  f"[{t_s:.6g}, {t_s + dt_s:.6g}] s: {sol.message}", time_s=t_s, block=self.name)
        self._x[:] = sol.y[:, -1]
        t1 = t_s + dt_s
        self._check(self._set_time(comp, t1), "SetTime", t1)
        self._check(self._set_x(comp, self._x.ctypes.data, nx), "SetContinuousStates", t1)
        st = self._completed(comp, 1 if not v3 else True, self._ev_p[0], self._ev_p[1])
        self._check(st, "CompletedIntegratorStep", t1)
        if self._ev[1]:
            self._check(3, "CompletedIntegratorStep (terminateSimulation)", t1)
        self.read_outputs(t1)

    def close(self) -> None:
        """Terminate and free the instance and remove the extracted files (idempotent)."""
        fmu, self._fmu = self._fmu, None
        self.__dict__.pop("advance", None)
        if fmu is not None:
            try:
                if getattr(fmu, "component", None):
                    if getattr(self, "_initialized", False):
                        try:
                            fmu.terminate()
                        except Exception:  # noqa: BLE001 - terminate may fail after an FMU error
                            pass
                    fmu.freeInstance()
            finally:
                try:
                    fmu.freeLibrary()
                except Exception:  # noqa: BLE001
                    pass
        if self._tmpdir is not None:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            self._tmpdir = None

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass


def _unit(v) -> str:
    if v.unit:
        return str(v.unit)
    dt = getattr(v, "declaredType", None)
    if dt is not None and getattr(dt, "unit", None):
        return str(dt.unit)
    return ""


_ = (c_uint,)  # value references are passed as uint32 arrays
