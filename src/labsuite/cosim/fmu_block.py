"""FMU wrapper for the master: FMI 2.0 / 3.0 co-simulation, or model exchange through an integrator.

:class:`FMUBlock` wraps any FMU (labsuite's or another tool's). It parses the model description
once into typed records (:mod:`labsuite.cosim.fmu_vars`: value references per type, arrays with
their dimensions), refuses up front what the master does not support (naming the feature and the
variable), runs the instance lifecycle with fmpy (instantiate, start values through each type's
setter, initialization with the wired inputs applied in initialization mode, terminate, free), and
in the hot loop calls the FMI C functions directly through ctypes prototypes on preallocated
value-reference and value arrays, writing the outputs straight into the master's signal bus.

* **Real-only fast path**: when every input and output is a scalar Real / Float64 (the Twin
  Rotor's plant), one ``fmi2SetReal`` / ``DoStep`` / ``GetReal`` per step (and the compiled engine).
* **Typed path**: otherwise one get/set per API type (``fmi2GetInteger``, ``fmi3GetUInt8`` ...)
  with the FMI 3 ``nValues`` = number of values (array elements), integers and booleans converted
  exactly to and from the float64 bus (a non-integral value for an integer input is an error).
* **Co-simulation** (``interface="cs"``, the default when the FMU has it): one ``fmi2DoStep`` /
  ``fmi3DoStep`` of the master step per step; the FMU's own solver does the integration and its
  events. A requested end (FMI 2 ``fmi2Discard`` + ``fmi2Terminated``, FMI 3
  ``terminateSimulation``) sets :attr:`FMUBlock.termination`; the master ends the run ``ok``.
* **Model exchange** (``interface="me"``): the master integrates the FMU's state derivatives from
  ``t_k`` to ``t_{k+1}`` with inputs held, using ``scipy.integrate.solve_ivp`` with an implicit,
  stiff-capable method (Radau IIA by default: the Twin Rotor's armature poles are near -9300 rad/s,
  far beyond the stability limit of explicit methods at a 1 ms step), restarted at each
  communication point. Time events (``nextEventTime``) end an integration segment; state events
  (a sign change of an event indicator) are located by bisection on the integrator's dense output
  to :data:`EVENT_TIME_TOL_S`; step events (``enterEventMode`` of ``CompletedIntegratorStep``);
  each event runs the event iteration until no new discrete states are needed, and the states are
  re-read when the FMU re-initialized them. Discrete inputs are set in event mode at the
  communication points where they change.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from ctypes import c_bool, c_double, c_int, c_size_t, c_void_p
from pathlib import Path
from typing import Any

import numpy as np

from labsuite.cosim.block import ContinuousBlock, Signal, check_names
from labsuite.cosim.fmu_vars import TypeGroup, read_variables
from labsuite.errors import InputError, SimulationError, suggest

__all__ = ["FMUBlock", "FMUTermination", "fmu_sha256", "EVENT_TIME_TOL_S", "MAX_EVENTS_PER_STEP",
           "MAX_EVENT_ITERATIONS"]

_REAL_TYPES = ("Real", "Float64")
#: State events are located on the integrator's dense output to this time tolerance (s, times max(1, |t|)).
EVENT_TIME_TOL_S = 1e-12
#: More events than this in one master step stops the run (chattering or Zeno behaviour).
MAX_EVENTS_PER_STEP = 1000
#: Event iterations (newDiscreteStatesNeeded) allowed at one event instant.
MAX_EVENT_ITERATIONS = 100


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


class FMUTermination(dict):
    """A normal end requested by the FMU: ``{"block", "time_s", "reason", "complete"}``."""


class FMUBlock(ContinuousBlock):
    """An FMU as a continuous block of the master.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file (FMI 2.0 or 3.0).
    name : str
        Block name used in the wiring (``"plant.phi"``).
    start_values : mapping of str to value, optional
        Values set before initialization, by FMU variable name, through the setter of the
        variable's type (``fmi2SetInteger`` for an Integer ...): parameters, initial states
        (``initial="exact"``), input start values. Integers must be integral, booleans bool or
        0/1, strings str, arrays sequences of their size. In the FMU's units.
    outputs : sequence of str, optional
        FMU variables exposed as block outputs (arrays expand to ``name[i]``). Default: the FMU's
        outputs of every numeric or boolean type followed by its continuous states (the true
        states, recorded in the result) that are not outputs. String and Binary outputs are not on
        the bus (listed in the metadata under ``not_on_bus``).
    interface : {"auto", "cs", "me"}
        ``"auto"`` uses co-simulation when the FMU provides it, else model exchange.
    integrator : {"Radau", "BDF", "LSODA"}
        ``solve_ivp`` method for model exchange.
    rtol, atol : float
        Integrator tolerances for model exchange (relative, and absolute in state units).

    Raises
    ------
    InputError
        Unknown file, interface or variable names, bad start values, and every feature of the
        model description the master does not support (named with the variable), listed at once.
    """

    def __init__(self, path: str | Path, *, name: str = "plant", start_values: Mapping[str, Any] | None = None,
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
        fname = self.path.name
        v3 = self.fmi_version.startswith("3.")
        if not (self.fmi_version.startswith("2.") or v3):
            raise InputError(f"FMU '{fname}': FMI {self.fmi_version} is not supported (expected 2.0 or 3.0)")
        if md.coSimulation is None and md.modelExchange is None:
            kinds = "Scheduled Execution" if getattr(md, "scheduledExecution", None) is not None else "no interface"
            raise InputError(f"FMU '{fname}' offers only {kinds}: labsuite's master needs Co-Simulation or Model "
                             "Exchange (FMI 3 Scheduled Execution is not supported)")
        if interface == "auto":
            interface = "cs" if md.coSimulation is not None else "me"
        if interface == "cs" and md.coSimulation is None:
            problems.append(f"FMU '{fname}' has no co-simulation interface; use interface='me'")
        if interface == "me" and md.modelExchange is None:
            problems.append(f"FMU '{fname}' has no model-exchange interface; use interface='cs'")
        self.interface = interface
        self.integrator, self.rtol, self.atol = integrator, float(rtol), float(atol)
        self._vars = {v.name: v for v in md.modelVariables}
        self.vars, vproblems = read_variables(md, fname)
        problems += vproblems
        clocks = [v.name for v in self.vars.values() if v.type == "Clock"]
        if clocks:
            problems.append(f"FMU '{fname}': clock variable(s) {', '.join(repr(c) for c in clocks)}: FMI 3 clocks "
                            "(synchronous partitions, event mode in co-simulation) are not supported")
        self.state_names = tuple(d.variable.derivative.name for d in md.derivatives)
        self.n_event_indicators = int(md.numberOfEventIndicators or 0)
        numeric = [v for v in self.vars.values() if v.kind is not None]
        fmu_outputs = [v.name for v in numeric if v.causality == "output"]
        self.not_on_bus = [v.name for v in self.vars.values() if v.kind is None and v.causality in ("output", "input")]
        if outputs is None:
            outputs = fmu_outputs + [s for s in self.state_names if s not in fmu_outputs]
        else:
            outputs = list(outputs)
            problems += check_names(outputs, list(self._vars), what=f"FMU '{fname}' variable")
            for o in outputs:
                v = self.vars.get(o)
                if v is not None and v.kind is None:
                    problems.append(f"FMU '{fname}': output '{o}' is a {v.type} variable: only numeric and "
                                    "boolean variables go on the bus")
        self._out_vars = [self.vars[o] for o in outputs if o in self.vars]
        self._in_vars = [v for v in numeric if v.causality == "input"]
        self.start_values: dict[str, Any] = {}
        for key, val in (start_values or {}).items():
            v = self.vars.get(key)
            if v is None:
                problems += check_names([key], list(self._vars), what=f"FMU '{fname}' start value")
                continue
            if (v.causality not in ("parameter", "input") and v.initial not in ("exact", "approx")
                    or v.variability == "constant"):
                problems.append(f"FMU '{fname}': '{key}' (causality {v.causality}, initial {v.initial}) "
                                "cannot be given a start value")
                continue
            if v.causality == "structuralParameter":
                problems.append(f"FMU '{fname}': '{key}' is a structural parameter (it sizes arrays): changing it "
                                "needs configuration mode, which the master does not use; its start value is used")
                continue
            ok, conv = _convert_start(v, val)
            if not ok:
                problems.append(f"FMU '{fname}': start value {key} = {val!r}: {conv}")
            else:
                self.start_values[key] = conv
        if problems:
            raise InputError(problems)
        self.inputs = tuple(Signal(e, v.unit, v.description, v.kind) for v in self._in_vars for e in v.element_names())
        self.outputs = tuple(Signal(e, v.unit, v.description, v.kind) for v in self._out_vars
                             for e in v.element_names())
        self._elem_var = {e: v for v in self._in_vars for e in v.element_names()}
        # Real-only fast path: every input and output a scalar Real/Float64 (and not discrete in ME)
        self.real_only = (all(v.type in _REAL_TYPES and not v.shape for v in self._in_vars + self._out_vars)
                          and not (interface == "me" and any(v.discrete for v in self._in_vars)))
        self.sha256 = fmu_sha256(self.path)
        self._fmu = None
        self._tmpdir: str | None = None
        self.wired_inputs: tuple[str, ...] = ()
        self.termination: FMUTermination | None = None
        self._pending_init = False

    # -- metadata ------------------------------------------------------------------------
    def parameters(self) -> dict[str, Any]:
        """FMU identity and options for the result metadata."""
        return {"fmu": self.path.name, "sha256": self.sha256, "fmi_version": self.fmi_version,
                "interface": self.interface, "model_name": self.md.modelName,
                "generation_tool": self.md.generationTool,
                "start_values": {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                                 for k, v in self.start_values.items()},
                "integrator": self.integrator if self.interface == "me" else None,
                "rtol": self.rtol if self.interface == "me" else None,
                "atol": self.atol if self.interface == "me" else None,
                "event_time_tolerance_s": EVENT_TIME_TOL_S if self.interface == "me" else None,
                "event_indicators": self.n_event_indicators,
                "real_only_fast_path": self.real_only, "not_on_bus": list(self.not_on_bus),
                "termination": dict(self.termination) if self.termination else None,
                "validation_problems": list(self.validation_problems)}

    # -- lifecycle -----------------------------------------------------------------------
    def open(self, *, t0_s: float, t_final_s: float, wired_inputs: Sequence[str]) -> None:
        """Extract, instantiate and enter initialization at ``t0_s``.

        With wired inputs the instance stays in initialization mode until
        :meth:`finish_initialization` (the master calls it at ``t0`` once the blocks have computed
        the inputs, so that they are applied in initialization mode); without, it is initialized here.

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
        self.termination = None
        self._initialized = False
        self._t0 = t0_s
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
            self._initialized = True
        except SimulationError:
            raise
        except Exception as exc:
            self.close()
            raise SimulationError(f"FMU '{self.name}' ({self.path.name}) failed to initialize at t = {t0_s:g} s: "
                                  f"{exc}{self._log_tail()}", time_s=t0_s, block=self.name) from exc
        self._setup_fast_calls(v3)
        self._pending_init = True
        if not self.wired_inputs:
            self.finish_initialization()

    def finish_initialization(self) -> None:
        """Apply the bound inputs in initialization mode, exit it (ME: event iteration), read the outputs."""
        if not self._pending_init:
            return
        v3 = self.fmi_version.startswith("3.")
        t0 = self._t0
        try:
            if self._n_in:
                self._set_inputs(t0, init=True)
            self._fmu.exitInitializationMode()
            if self.interface == "me":
                self._event_iteration(t0, initial=True)
                self._fmu.enterContinuousTimeMode()
                self._check(self._get_x(self._comp, self._x.ctypes.data, self.nx), "GetContinuousStates", t0)
                self._store_z(t0)
        except SimulationError:
            raise
        except Exception as exc:
            raise SimulationError(f"FMU '{self.name}' ({self.path.name}) failed to initialize at t = {t0:g} s: "
                                  f"{exc}{self._log_tail()}", time_s=t0, block=self.name) from exc
        self._pending_init = False
        if self.interface == "cs":
            self.advance = self._advance_cs3 if v3 else self._advance_cs2
            if not self.real_only:
                self.advance = self._advance_cs_typed
        else:
            self.advance = self._advance_me
        if self._y is not None:
            self.read_outputs(t0)

    def _log_tail(self) -> str:
        msgs = getattr(self, "_messages", None)
        return ("; FMU log: " + " | ".join(msgs[-3:])) if msgs else ""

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

    def _set_named(self, values: Mapping[str, Any]) -> None:
        """Start values through the setter of each variable's type (FMI 2 value references are per type)."""
        if not values:
            return
        v3 = self.fmi_version.startswith("3.")
        groups: dict[str, tuple[list[int], list]] = {}
        for key, val in values.items():
            v = self.vars[key]
            vrs, vals = groups.setdefault(v.api, ([], []))
            vrs.append(v.vr)
            vals += list(np.ravel(val)) if v.shape else [val]
        for api, (vrs, vals) in groups.items():
            if api in ("String",):
                vals = [str(x) for x in vals]
            if v3:
                fn = getattr(self._fmu, "set" + api)
            else:
                fn = getattr(self._fmu, "set" + api)
            fn(vrs, vals)

    def _setup_fast_calls(self, v3: bool) -> None:
        dll = self._fmu.dll
        self._comp = self._fmu.component.value if hasattr(self._fmu.component, "value") else self._fmu.component
        vr_type = np.uint32
        wired_vars: list = []
        for e in self.wired_inputs:
            v = self._elem_var[e]
            if v not in wired_vars:
                wired_vars.append(v)
        self._n_in, self._n_out = len(self.wired_inputs), len(self.outputs)
        self._y_own = np.zeros(self._n_out)
        self._u_own = np.zeros(self._n_in)
        self._y = None
        if self.real_only:
            self._vr_in = np.array([self.vars[n].vr for n in self.wired_inputs], dtype=vr_type)
            self._vr_out = np.array([v.vr for v in self._out_vars], dtype=vr_type)
            self._vr_in_p = self._vr_in.ctypes.data
            self._vr_out_p = self._vr_out.ctypes.data
        else:
            # inputs: the wired variables' values (every element, unwired elements at their start value)
            elems = [e for v in wired_vars for e in v.element_names()]
            self._u_full = np.zeros(len(elems))
            pos = 0
            for v in wired_vars:
                start = self.start_values.get(v.name, _parse_start(self._vars[v.name]))
                if start is not None:
                    self._u_full[pos:pos + v.size] = np.ravel(np.asarray(start, dtype=float))
                pos += v.size
            self._wired_pos = np.array([elems.index(e) for e in self.wired_inputs], dtype=np.intp)
            self._in_groups = {"cont": [], "disc": []}
            for part, sel in (("cont", lambda v: not v.discrete), ("disc", lambda v: v.discrete)):
                by_api: dict[str, tuple[list, list]] = {}
                pos = 0
                for v in wired_vars:
                    if sel(v) or self.interface == "cs" and part == "cont":
                        vs, slots = by_api.setdefault(v.api, ([], []))
                        vs.append(v)
                        slots += list(range(pos, pos + v.size))
                    pos += v.size
                self._in_groups[part] = [TypeGroup(dll, v3, api, vs, slots) for api, (vs, slots) in by_api.items()]
                if self.interface == "cs":
                    break
            self._u_applied = None
            self._disc_slots = np.array(sorted(int(i) for g in self._in_groups["disc"] for i in g.slots), dtype=np.intp)
            by_api = {}
            pos = 0
            for v in self._out_vars:
                vs, slots = by_api.setdefault(v.api, ([], []))
                vs.append(v)
                slots += list(range(pos, pos + v.size))
                pos += v.size
            self._out_groups = [TypeGroup(dll, v3, api, vs, slots) for api, (vs, slots) in by_api.items()]
        if v3:
            self._get = _proto(dll.fmi3GetFloat64, c_void_p, c_void_p, c_size_t, c_void_p, c_size_t)
            self._set = _proto(dll.fmi3SetFloat64, c_void_p, c_void_p, c_size_t, c_void_p, c_size_t)
        else:
            self._get = _proto(dll.fmi2GetReal, c_void_p, c_void_p, c_size_t, c_void_p)
            self._set = _proto(dll.fmi2SetReal, c_void_p, c_void_p, c_size_t, c_void_p)
        self.bind(self._u_own, self._y_own)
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
        else:
            self.nx = len(self.state_names)
            self._x = np.zeros(self.nx)
            self._dx = np.zeros(self.nx)
            nz = self.n_event_indicators
            self._z = np.zeros(nz)
            self._z_ref = np.zeros(nz)
            self._next_event: float | None = None
            if v3:
                self._set_time = _proto(dll.fmi3SetTime, c_void_p, c_double)
                self._set_x = _proto(dll.fmi3SetContinuousStates, c_void_p, c_void_p, c_size_t)
                self._get_x = _proto(dll.fmi3GetContinuousStates, c_void_p, c_void_p, c_size_t)
                self._get_dx = _proto(dll.fmi3GetContinuousStateDerivatives, c_void_p, c_void_p, c_size_t)
                self._get_z = _proto(dll.fmi3GetEventIndicators, c_void_p, c_void_p, c_size_t)
                self._completed = _proto(dll.fmi3CompletedIntegratorStep, c_void_p, c_bool, c_void_p, c_void_p)
            else:
                self._set_time = _proto(dll.fmi2SetTime, c_void_p, c_double)
                self._set_x = _proto(dll.fmi2SetContinuousStates, c_void_p, c_void_p, c_size_t)
                self._get_x = _proto(dll.fmi2GetContinuousStates, c_void_p, c_void_p, c_size_t)
                self._get_dx = _proto(dll.fmi2GetDerivatives, c_void_p, c_void_p, c_size_t)
                self._get_z = _proto(dll.fmi2GetEventIndicators, c_void_p, c_void_p, c_size_t)
                self._completed = _proto(dll.fmi2CompletedIntegratorStep, c_void_p, c_int, c_void_p, c_void_p)
            self._ev = (c_int * 2)() if not v3 else (c_bool * 2)()
            evb = ctypes.addressof(self._ev)
            self._ev_p = (evb, evb + ctypes.sizeof(self._ev) // 2)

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
        """Whether the compiled engine can drive this FMU (co-simulation, Real-only inputs and outputs)."""
        return self.interface == "cs" and self.real_only

    def c_ops(self) -> list[dict] | None:
        """Compiled-engine description (co-simulation only): set inputs, do step, get outputs."""
        if not self.c_compatible or self._fmu is None:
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
        if self.real_only:
            if self.fmi_version.startswith("3."):
                st = self._get(self._comp, self._vr_out_p, self._n_out, self._y_p, self._n_out)
            else:
                st = self._get(self._comp, self._vr_out_p, self._n_out, self._y_p)
            self._check(st, "GetReal", t_s)
            return self._y
        for g in self._out_groups:
            self._check(g.get(self._comp), g.get_name, t_s)
            bad = g.to_float(self._y)
            if bad:
                raise SimulationError(f"FMU '{self.name}': output {bad} at t = {t_s:.6g} s", time_s=t_s,
                                      block=self.name, signal=bad.split(" ")[0])
        return self._y

    def _set_inputs(self, t_s: float, *, init: bool = False, part: str = "all") -> None:
        """Write the bound inputs (``part``: ``"all"``, ``"cont"`` or ``"disc"`` for model exchange)."""
        comp = self._comp
        if self.real_only:
            if self.fmi_version.startswith("3."):
                st = self._set(comp, self._vr_in_p, self._n_in, self._u_p, self._n_in)
            else:
                st = self._set(comp, self._vr_in_p, self._n_in, self._u_p)
            self._check(st, "SetReal (inputs)", t_s)
            return
        self._u_full[self._wired_pos] = self._u
        groups = (self._in_groups["cont"] + self._in_groups["disc"] if part == "all" else self._in_groups[part])
        for g in groups:
            bad = g.from_float(self._u_full)
            if bad:
                raise SimulationError(f"FMU '{self.name}': input {bad} at t = {t_s:.6g} s", time_s=t_s,
                                      block=self.name, signal=bad.split(" ")[0])
            self._check(g.set(comp), g.set_name + (" (inputs, initialization mode)" if init else " (inputs)"), t_s)

    def _check(self, status: int, fn: str, t_s: float | None) -> None:
        if status > 1:
            where = f" at t = {t_s:.6g} s" if t_s is not None else ""
            raise SimulationError(f"FMU '{self.name}': {fn} returned status {status}{where}{self._log_tail()}",
                                  time_s=t_s, block=self.name, signal=None)

    def advance(self, t_s: float, dt_s: float) -> None:
        """Advance from ``t_s`` to ``t_s + dt_s`` with the bound inputs held; write the outputs.

        (Replaced per instance by the interface's fast path when the FMU is initialized.) When the
        FMU requests the end of the simulation, :attr:`termination` is set (time reached, reason)
        and the master ends the run there with status ``ok``.

        Raises
        ------
        SimulationError
            On an FMU status worse than warning, or an integrator failure (model exchange).
        """
        if self._fmu is not None and self._pending_init:
            self.finish_initialization()
            return self.advance(t_s, dt_s)
        raise SimulationError(f"FMU '{self.name}' is not open", block=self.name)

    # -- termination ---------------------------------------------------------------------
    def _terminate(self, t_reached: float, t_end: float) -> None:
        reason = self._messages[-1] if getattr(self, "_messages", None) else "the FMU requested termination"
        complete = abs(t_reached - t_end) <= 1e-9 * max(1.0, abs(t_end))
        self.termination = FMUTermination(block=self.name, time_s=float(t_reached), reason=reason, complete=complete)
        if complete:
            self.read_outputs(t_end)

    def _cs2_discard(self, st: int, t_s: float, dt_s: float) -> bool:
        """fmi2DoStep returned Discard: a requested termination (True) or an error (raises)."""
        if st == 2:
            try:
                terminated = bool(self._fmu.getBooleanStatus(3))  # fmi2Terminated
                t_reached = float(self._fmu.getRealStatus(2)) if terminated else t_s  # fmi2LastSuccessfulTime
            except Exception:  # noqa: BLE001 - the FMU does not support the status query: an error
                terminated = False
            if terminated:
                self._terminate(t_reached, t_s + dt_s)
                return True
        self._check(st, "fmi2DoStep" + (" (discard: the FMU rejected the step)" if st == 2 else ""), t_s)
        return False

    def c_terminated(self, op_status: int, which: int, s_value: float, t_s: float, dt_s: float) -> bool:
        """After the compiled engine stopped on this FMU: whether it was a requested termination.

        Parameters
        ----------
        op_status, which : int
            FMI status and the call (1 set, 2 do step, 3 get, 4 FMI 3 terminateSimulation).
        s_value : float
            FMI 3 ``lastSuccessfulTime`` reported by the engine.
        t_s, dt_s : float
            The step.
        """
        if which == 4:
            self._terminate(s_value, t_s + dt_s)
            return True
        if which == 2 and op_status == 2 and not self.fmi_version.startswith("3."):
            return self._cs2_discard(op_status, t_s, dt_s)
        return False

    # -- co-simulation -------------------------------------------------------------------
    def _advance_cs2(self, t_s: float, dt_s: float) -> None:
        comp = self._comp
        if self._n_in:
            st = self._set(comp, self._vr_in_p, self._n_in, self._u_p)
            if st > 1:
                self._check(st, "fmi2SetReal", t_s)
        st = self._do2(comp, t_s, dt_s, 1)
        if st > 1 and self._cs2_discard(st, t_s, dt_s):
            return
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
        if st > 1:
            self._check(st, "fmi3DoStep", t_s)
        if self._flags[1]:
            self._terminate(self._last_t.value, t_s + dt_s)
            return
        st = self._get(comp, self._vr_out_p, self._n_out, self._y_p, self._n_out)
        if st > 1:
            self._check(st, "fmi3GetFloat64", t_s + dt_s)

    def _advance_cs_typed(self, t_s: float, dt_s: float) -> None:
        if self._n_in:
            self._set_inputs(t_s)
        comp = self._comp
        if self.fmi_version.startswith("3."):
            f = self._flag_p
            st = self._do3(comp, t_s, dt_s, False, f[0], f[1], f[2], f[3])
            if st > 1:
                self._check(st, "fmi3DoStep", t_s)
            if self._flags[1]:
                self._terminate(self._last_t.value, t_s + dt_s)
                return
        else:
            st = self._do2(comp, t_s, dt_s, 1)
            if st > 1 and self._cs2_discard(st, t_s, dt_s):
                return
        self.read_outputs(t_s + dt_s)

    # -- model exchange ------------------------------------------------------------------
    def _event_iteration(self, t_s: float, *, initial: bool = False) -> bool:
        """Event iteration until no new discrete states are needed; returns whether x was re-initialized."""
        fmu, v3 = self._fmu, self.fmi_version.startswith("3.")
        changed = False
        for _ in range(MAX_EVENT_ITERATIONS):
            need, term, _nominals, values, next_def, next_t = (fmu.updateDiscreteStates() if v3
                                                                else fmu.newDiscreteStates())
            changed = changed or bool(values)
            if term:
                if initial:
                    raise SimulationError(f"FMU '{self.name}' requested termination during initialization"
                                          f"{self._log_tail()}", time_s=t_s, block=self.name)
                self._next_event = None
                self._terminate_pending = True
                return changed
            if not need:
                break
        else:
            raise SimulationError(f"FMU '{self.name}': the event iteration at t = {t_s:.6g} s did not converge in "
                                  f"{MAX_EVENT_ITERATIONS} iterations", time_s=t_s, block=self.name)
        self._next_event = float(next_t) if next_def else None
        return changed

    def _store_z(self, t_s: float) -> None:
        """The indicators' signs after an event: the reference of the next crossing (zeros keep the old sign)."""
        if self.n_event_indicators:
            self._check(self._get_z(self._comp, self._z.ctypes.data, self.n_event_indicators),
                        "GetEventIndicators", t_s)
            nonzero = self._z != 0
            self._z_ref[nonzero] = self._z[nonzero]

    def _handle_event(self, t_s: float, *, discrete_inputs: bool = False) -> None:
        """Event mode at ``t_s`` (time, state, step or input event): iteration and re-initialization."""
        try:
            self._fmu.enterEventMode()
            if discrete_inputs:
                self._set_inputs(t_s, part="disc")
            self._terminate_pending = False
            changed = self._event_iteration(t_s)
            if self._terminate_pending:
                return
            self._fmu.enterContinuousTimeMode()
        except SimulationError:
            raise
        except Exception as exc:
            raise SimulationError(f"FMU '{self.name}': event handling at t = {t_s:.6g} s failed: {exc}"
                                  f"{self._log_tail()}", time_s=t_s, block=self.name) from exc
        if changed and self.nx:
            self._check(self._get_x(self._comp, self._x.ctypes.data, self.nx), "GetContinuousStates", t_s)
        self._store_z(t_s)

    def _advance_me(self, t_s: float, dt_s: float) -> None:
        comp = self._comp
        t_end = t_s + dt_s
        tol = EVENT_TIME_TOL_S * max(1.0, abs(t_end))
        self._terminate_pending = False
        if self._n_in:
            if self.real_only:
                self._set_inputs(t_s)
            else:
                if self._in_groups["cont"]:
                    self._set_inputs(t_s, part="cont")
                if self._in_groups["disc"]:  # discrete inputs change only in event mode: an event when they do
                    self._u_full[self._wired_pos] = self._u
                    now = self._u_full[self._disc_slots]
                    if self._u_applied is None or not np.array_equal(self._u_applied, now):
                        self._u_applied = now.copy()
                        self._check(self._set_time(comp, t_s), "SetTime", t_s)
                        self._handle_event(t_s, discrete_inputs=True)
                        if self._terminate_pending:
                            self._terminate(t_s, t_end)
                            return
        t = t_s
        n_events = 0
        while True:
            seg_end, time_event = t_end, False
            te = self._next_event
            if te is not None and te <= t_end + tol:
                time_event = True
                if te < t_end - tol:
                    seg_end = max(te, t)
            if seg_end > t:
                t_reached, state_event = self._integrate(t, seg_end, dt_s)
                if state_event:
                    time_event = False
            else:
                t_reached, state_event = t, False
                self._check(self._set_time(comp, t), "SetTime", t)
            st = self._completed(comp, True, self._ev_p[0], self._ev_p[1])
            self._check(st, "CompletedIntegratorStep", t_reached)
            if self._ev[1]:
                self._terminate(t_reached, t_end)
                return
            if time_event or state_event or self._ev[0]:
                n_events += 1
                if n_events > MAX_EVENTS_PER_STEP:
                    raise SimulationError(f"FMU '{self.name}': more than {MAX_EVENTS_PER_STEP} events in the step "
                                          f"[{t_s:.6g}, {t_end:.6g}] s (chattering or Zeno behaviour)",
                                          time_s=t_reached, block=self.name)
                self._handle_event(t_reached)
                if self._terminate_pending:
                    self._terminate(t_reached, t_end)
                    return
            t = t_reached
            if t >= t_end - tol:
                break
        self.read_outputs(t_end)

    def _eval_z(self, t: float, x: np.ndarray) -> np.ndarray:
        comp = self._comp
        s1 = self._set_time(comp, t)
        xb = np.ascontiguousarray(x, dtype=np.float64)
        s2 = self._set_x(comp, xb.ctypes.data, self.nx) if self.nx else 0
        s3 = self._get_z(comp, self._z.ctypes.data, self.n_event_indicators)
        if max(s1, s2, s3) > 1:
            self._check(max(s1, s2, s3), "GetEventIndicators", t)
        return self._z

    def _crossed(self, z: np.ndarray) -> bool:
        ref = self._z_ref
        return bool(np.any((ref != 0) & ((z > 0) != (ref > 0)) | (ref != 0) & (z == 0)))

    def _integrate(self, ta: float, tb: float, dt_s: float) -> tuple[float, bool]:
        """Integrate the states over ``[ta, tb]``; stop at the first event-indicator sign change.

        Returns ``(t_reached, state_event)``; the FMU's time and states are set to ``t_reached``.
        The sign change is located by bisection on the integrator's dense output to
        :data:`EVENT_TIME_TOL_S` (relative to ``max(1, |t|)``), the returned time being just after
        it (the indicator has changed sign there, as the FMU's event update expects).
        """
        from scipy.integrate import solve_ivp

        comp, nx, nz = self._comp, self.nx, self.n_event_indicators
        span = tb - ta
        sol = None
        if nx:
            xbuf = np.empty(nx)
            dx = self._dx
            xp, dxp = xbuf.ctypes.data, dx.ctypes.data

            def rhs(tau, x):  # local time tau in [0, span]: exact span, no rounding of ta + span - ta
                t = ta + tau
                xbuf[:] = x
                s1 = self._set_time(comp, t)
                s2 = self._set_x(comp, xp, nx)
                s3 = self._get_dx(comp, dxp, nx)
                if s1 > 1 or s2 > 1 or s3 > 1:
                    self._check(max(s1, s2, s3), "GetDerivatives", t)
                if not math.isfinite(dx.sum()):
                    j = int(np.nonzero(~np.isfinite(dx))[0][0])
                    bad = self.state_names[j]
                    raise SimulationError(f"FMU '{self.name}': non-finite derivative der({bad}) = {dx[j]} at "
                                          f"t = {t:.6g} s (state {bad} = {x[j]:.6g})", time_s=t, block=self.name,
                                          signal=bad)
                return dx.copy()

            try:
                with np.errstate(over="raise", invalid="raise", divide="raise", under="ignore"):
                    sol = solve_ivp(rhs, (0.0, span), self._x, method=self.integrator, rtol=self.rtol,
                                    atol=self.atol, first_step=min(dt_s, span), dense_output=nz > 0)
            except FloatingPointError as exc:
                raise SimulationError(f"FMU '{self.name}': the {self.integrator} integrator failed on "
                                      f"[{ta:.6g}, {tb:.6g}] s: {exc}", time_s=ta, block=self.name) from exc
            if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
                raise SimulationError(f"FMU '{self.name}': the {self.integrator} integrator failed on "
                                      f"[{ta:.6g}, {tb:.6g}] s: {sol.message}", time_s=ta, block=self.name)
            x_end = sol.y[:, -1]
        else:
            x_end = self._x

        def state_at(tau):
            return sol.sol(tau) if sol is not None else self._x

        a0 = 0.0
        if nz and np.any(self._z_ref == 0):  # an indicator that has never left 0: its sign just after the
            a0 = min(span, max(span * 1e-6, EVENT_TIME_TOL_S))  # start is the reference
            z0 = self._eval_z(ta + a0, state_at(a0))
            fill = (self._z_ref == 0) & (z0 != 0)
            self._z_ref[fill] = z0[fill]
        if nz and self._crossed(self._eval_z(tb, x_end)):
            a, b = a0, span
            tol = EVENT_TIME_TOL_S * max(1.0, abs(tb))
            while b - a > tol:
                mid = 0.5 * (a + b)
                if mid <= a or mid >= b:
                    break
                if self._crossed(self._eval_z(ta + mid, state_at(mid))):
                    b = mid
                else:
                    a = mid
            t_e = ta + b if b < span else tb
            x_e = state_at(b) if b < span else x_end
            self._x[:] = x_e
            self._check(self._set_time(comp, t_e), "SetTime", t_e)
            if nx:
                self._check(self._set_x(comp, self._x.ctypes.data, nx), "SetContinuousStates", t_e)
            return t_e, True
        if nz:  # the signs at the end of the segment are the reference of the next one (zeros keep the old sign)
            nonzero = self._z != 0
            self._z_ref[nonzero] = self._z[nonzero]
        self._x[:] = x_end
        self._check(self._set_time(comp, tb), "SetTime", tb)
        if nx:
            self._check(self._set_x(comp, self._x.ctypes.data, nx), "SetContinuousStates", tb)
        return tb, False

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



def _parse_start(mv):
    """The start value of a model variable as numbers (arrays as a list), or None."""
    s = getattr(mv, "start", None)
    if s is None or s == "":
        return None
    if isinstance(s, (int, float)):
        return s
    parts = str(s).replace(",", " ").split()
    try:
        vals = [1.0 if p == "true" else 0.0 if p == "false" else float(p) for p in parts]
    except ValueError:
        return None
    return vals if len(vals) != 1 else vals[0]


def _convert_start(v, val) -> tuple[bool, Any]:
    """Check a user start value against the variable's type; returns (ok, converted or reason)."""
    if v.kind is None:
        if v.type == "String":
            return (True, str(val)) if isinstance(val, str) else (False, f"'{v.name}' is a String: expected text")
        return False, f"'{v.name}' is a {v.type} variable: start values of this type are not supported"
    arr = np.asarray(val, dtype=object)
    if arr.size != v.size or (v.shape and arr.ndim == 0) or (not v.shape and arr.ndim != 0):
        return False, f"'{v.name}' has shape {v.shape or 'scalar'}: expected {v.size} value(s)"
    flat = list(arr.ravel()) if v.shape else [val]
    out = []
    for x in flat:
        if v.kind == "boolean":
            if isinstance(x, bool | np.bool_) or x in (0, 1):
                out.append(bool(x))
                continue
            return False, f"'{v.name}' is {v.type}: expected true/false (or 0/1)"
        if isinstance(x, bool | np.bool_) and v.kind == "real":
            return False, f"'{v.name}' is {v.type}: expected a number"
        try:
            f = float(x)
        except (TypeError, ValueError):
            return False, f"'{v.name}' is {v.type}: expected a number"
        if v.kind == "integer":
            if not (math.isfinite(f) and f == round(f)):
                return False, f"'{v.name}' is {v.type}: expected an integer"
            out.append(int(round(f)))
        else:
            out.append(f)
    if v.shape:
        return True, np.array(out).reshape(v.shape)
    return True, out[0]
