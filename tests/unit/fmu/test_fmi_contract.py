"""FMI contract details checked for both versions: state machine refusals, FMU state round trip,
tunable parameters taking effect between co-simulation steps, DefaultExperiment, and where
``ensure_fmu`` writes (never into the repository's ``fmus/`` during the tests)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmu_cases import CASES, step_inputs

from labsuite.fmu import default_fmu_dir, ensure_fmu
from labsuite.fmu.capi import RawFMU2

REPO = Path(__file__).resolve().parents[3]
ERROR = 3  # fmi2Error == fmi3Error


class _Slave:
    """An fmpy slave of either version with the FMU's log collected, behind one small interface."""

    def __init__(self, path: Path, version: int):
        self.md = read_model_description(str(path))
        self.unzip = extract(str(path))
        self.version = version
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log: list[str] = []
        cls = FMU2Slave if version == 2 else FMU3Slave
        self.fmu = cls(guid=self.md.guid, unzipDirectory=self.unzip,
                       modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="c")
        if version == 2:
            self.fmu.instantiate(callbacks=None)
            # fmpy's FMI 2 logger goes through its own callbacks; record via the status of each call instead
        else:
            self.fmu.instantiate(logMessage=lambda env, status, cat, msg: self.log.append(msg.decode()))

    def init(self, start: dict[str, float] | None = None) -> None:
        if self.version == 2:
            self.fmu.setupExperiment(startTime=0.0)
        for k, v in (start or {}).items():
            self.set(k, v)
        if self.version == 2:
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()

    def set(self, name: str, value: float) -> None:
        (self.fmu.setReal if self.version == 2 else self.fmu.setFloat64)([self.vr[name]], [value])

    def get(self, names) -> np.ndarray:
        return np.array((self.fmu.getReal if self.version == 2 else self.fmu.getFloat64)(
            [self.vr[n] for n in names]))

    def step(self, t_s: float, dt_s: float) -> None:
        self.fmu.doStep(t_s, dt_s) if self.version == 3 else self.fmu.doStep(
            currentCommunicationPoint=t_s, communicationStepSize=dt_s)

    def close(self) -> None:
        try:
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.unzip, ignore_errors=True)


def test_fmi3_state_machine_refusals_are_logged_and_harmless(fmus):
    s = _Slave(fmus["twin-rotor", 3], 3)
    f = s.fmu
    try:
        with pytest.raises(FMICallException):
            f.doStep(0.0, 1e-3)  # before initialization
        assert "fmi3DoStep: not allowed in Instantiated" in s.log[-1]
        with pytest.raises(FMICallException):
            f.exitInitializationMode()  # not in Initialization Mode
        assert "fmi3ExitInitializationMode: not allowed in Instantiated" in s.log[-1]
        s.init()
        with pytest.raises(FMICallException):
            f.enterInitializationMode(startTime=0.0)  # twice
        assert "fmi3EnterInitializationMode: not allowed" in s.log[-1]
        with pytest.raises(FMICallException):
            f.doStep(0.5, 1e-3)  # not the FMU's time
        assert "differs from the FMU time" in s.log[-1]
        with pytest.raises(FMICallException):
            f.doStep(0.0, -1e-3)  # negative step
        with pytest.raises(FMICallException):
            s.set("phi", 0.1)  # a state after initialization
        f.doStep(0.0, 1e-3)  # still usable after every refused call
        assert s.get(["time"])[0] == pytest.approx(1e-3, rel=0, abs=1e-15)  # t = 0 + dt, one rounding
        f.terminate()
        with pytest.raises(FMICallException):
            f.doStep(1e-3, 1e-3)  # after Terminate
        assert "fmi3DoStep: not allowed in Terminated" in s.log[-1]
        f.reset()
        s.init()  # Reset returns to Instantiated: a new run is possible
        f.doStep(0.0, 1e-3)
        f.terminate()
    finally:
        s.close()


@pytest.mark.parametrize("plant", ["twin-rotor", "helicopter-3dof"])
def test_fmi2_state_get_set_serialize_round_trip(fmus, models, plant):
    m = models[plant]
    s = _Slave(fmus[plant, 2], 2)
    f = s.fmu
    op = m.default_operating_point()
    ctrl = [m.input_names[i] for i in m.control_indices]
    dt = 1e-3
    try:
        s.init({c: float(op.u0[i]) + 0.2 for c, i in zip(ctrl, m.control_indices, strict=True)})
        for k in range(200):
            s.step(k * dt, dt)
        t = 200 * dt
        state = f.getFMUstate()
        blob = f.serializeFMUstate(state)
        for k in range(300):
            s.step(t + k * dt, dt)
        first = s.get(m.state_names)
        # in-memory snapshot back, replay
        f.setFMUstate(state)
        assert s.get(["time"])[0] == pytest.approx(t, rel=0, abs=1e-15)
        for k in range(300):
            s.step(t + k * dt, dt)
        again = s.get(m.state_names)
        # serialized snapshot back (into a fresh state object), replay
        f.setFMUstate(f.deSerializeFMUstate(blob))
        for k in range(300):
            s.step(t + k * dt, dt)
        third = s.get(m.state_names)
        # a restored snapshot restarts the Newton warm start: equal to the Newton tolerance (1e-10 relative)
        np.testing.assert_allclose(again, first, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(third, first, rtol=1e-9, atol=1e-12)
        assert np.max(np.abs(first - op.x0)) > 1e-4  # the replayed interval really moves the states
        f.freeFMUstate(state)
        f.terminate()
    finally:
        s.close()


def test_fmi2_damaged_serialized_state_is_refused(fmus):
    s = _Slave(fmus["twin-rotor", 2], 2)
    try:
        s.init()
        blob = s.fmu.serializeFMUstate(s.fmu.getFMUstate())
        with pytest.raises(FMICallException):
            s.fmu.deSerializeFMUstate(b"x" * len(blob))
        with pytest.raises(FMICallException):
            s.fmu.deSerializeFMUstate(blob[:-8])  # truncated
        s.step(0.0, 1e-3)  # the instance is unharmed
    finally:
        s.close()


@pytest.mark.parametrize("version", [2, 3])
def test_tunable_parameter_takes_effect_between_cs_steps(fmus, version):
    # K_phi set after initialization (between steps) gives the same run as K_phi set before it, and a
    # different one from the nominal value: the change is applied, and applied from that step on
    path = fmus["twin-rotor", version]
    runs = {}
    for case in ("nominal", "before", "after"):
        s = _Slave(path, version)
        try:
            s.init({"K_phi": 6.5e-5} if case == "before" else None)
            if case == "after":
                s.set("K_phi", 6.5e-5)
            for k in range(500):
                s.step(k * 1e-3, 1e-3)
            runs[case] = s.get(["phi", "dphi", "w_phi"])
            s.fmu.terminate()
        finally:
            s.close()
    # same arithmetic in the same order: identical up to round-off
    np.testing.assert_allclose(runs["after"], runs["before"], rtol=1e-12, atol=1e-15)
    assert np.max(np.abs(runs["after"] - runs["nominal"])) > 1e-4  # the parameter changes the thrust


def test_fixed_parameter_refused_in_cs_fmi3_and_value_kept(fmus):
    s = _Slave(fmus["twin-rotor", 3], 3)
    try:
        s.init({"m_tr": 0.3})  # fixed parameters can be set before initialization
        with pytest.raises(FMICallException):
            s.set("m_tr", 0.25)
        assert "'m_tr'" in s.log[-1] and "fixed" in s.log[-1]
        assert s.get(["m_tr"])[0] == 0.3  # the refused set changed nothing (exact)
    finally:
        s.close()


@pytest.mark.parametrize(("plant", "version"), CASES)
def test_default_experiment_and_variabilities(fmus, models, plant, version):
    md = read_model_description(str(fmus[plant, version]))
    de = md.defaultExperiment
    # the documented DefaultExperiment (docs/fmu.md): 0..10 s, 1 ms, tolerance 1e-6 (exact decimal strings)
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize), float(de.tolerance)) == (0.0, 10.0, 1e-3,
                                                                                                   1e-6)
    by_name = {v.name: v for v in md.modelVariables}
    m = models[plant]
    geometry_units = {"kg", "m", "kg.m2", "m/s2"}
    for q in m.parameters:
        v = by_name[q.name]
        expected = "fixed" if q.unit in geometry_units else "tunable"
        assert (v.causality, v.variability) == ("parameter", expected), q.name
    op = m.default_operating_point()
    for name, x in zip(m.state_names, op.x0, strict=True):
        assert float(by_name[name].start) == float(x)  # start values are the operating point, exactly
    for name, u in zip(m.input_names, op.u0, strict=True):
        assert by_name[name].causality == "input" and float(by_name[name].start) == float(u)


def test_twin_rotor_start_values_are_hover(fmus, models):
    # an importer that just runs the FMU sees the rig hold its position (hover at phi = 0)
    s = _Slave(fmus["twin-rotor", 2], 2)
    try:
        s.init()
        for k in range(2000):
            s.step(k * 1e-3, 1e-3)
        phi, dphi = s.get(["phi", "dphi"])
    finally:
        s.close()
    # hover is an equilibrium of the model: after 2 s only the trim's round-off has moved it
    assert abs(phi) < 1e-9 and abs(dphi) < 1e-9


def test_ensure_fmu_honours_labsuite_fmu_dir(monkeypatch, tmp_path):
    # the test session writes FMUs only into the scratch folder set by tests/conftest.py
    env = os.environ.get("LABSUITE_FMU_DIR")
    assert env and not Path(env).resolve().is_relative_to(REPO)
    monkeypatch.setenv("LABSUITE_FMU_DIR", str(tmp_path / "here"))
    assert default_fmu_dir() == tmp_path / "here"
    assert default_fmu_dir(default_model=False) == tmp_path / "here"
    p = ensure_fmu("helicopter-3dof", fmi_version=2)
    assert p.parent == tmp_path / "here" and p.name == "helicopter-3dof-fmi2.fmu"
    q = ensure_fmu("helicopter-3dof", fmi_version=2, parameters={"K_f": 0.12})  # a non-default model too
    assert q.parent == tmp_path / "here"
    from labsuite.cli import main

    # `labsuite build-fmus` without --out: the same folder (cached here, so nothing is rebuilt)
    mtime = p.stat().st_mtime_ns
    assert main(["build-fmus", "--plant", "helicopter-3dof", "--fmi-version", "2"]) == 0
    assert p.stat().st_mtime_ns == mtime and sorted(f.name for f in (tmp_path / "here").glob("*.fmu")) == sorted(
        [p.name, q.name])
    monkeypatch.delenv("LABSUITE_FMU_DIR")
    # without the variable: the committed fmus/ of the checkout for default models (path only, nothing written)
    assert default_fmu_dir() == REPO / "fmus"
    assert default_fmu_dir(default_model=False) == Path.home() / ".cache" / "labsuite" / "fmus"


def test_raw_capi_state_functions_refuse_null_state(fmus):
    import ctypes

    with RawFMU2(fmus["twin-rotor", 2]) as raw:
        raw.initialize()
        raw.lib.fmi2SetFMUstate.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        assert raw.lib.fmi2SetFMUstate(raw.c, None) == ERROR  # no crash on a NULL snapshot
        assert any(s == ERROR for s, _, _ in raw.messages)


@pytest.mark.parametrize(("plant", "version"), CASES)
def test_model_structure_in_the_xml_is_the_table_of_true_dependencies(fmus, models, plant, version):
    # tests/unit/fmu/test_codegen.py checks the table against numeric Jacobians; here the written XML is the table
    from labsuite.fmu import variable_table

    md = read_model_description(str(fmus[plant, version]))
    table = variable_table(models[plant])

    def as_vrs(unknowns):
        return {u.variable.valueReference: {d.valueReference for d in (u.dependencies or [])} for u in unknowns}

    assert as_vrs(md.derivatives) == {k: set(v) for k, v in table.derivative_deps.items()}
    assert as_vrs(md.outputs) == {k: set(v) for k, v in table.output_deps.items()}
    assert as_vrs(md.initialUnknowns) == {k: set(v) for k, v in table.initial_deps.items()}


def test_fmi3_rebuilt_from_its_sources_gives_the_same_trajectory(fmus, models, tmp_path):
    import zipfile

    import fmpy

    from labsuite.fmu.build import compile_sources

    m = models["helicopter-3dof"]
    original, rebuilt = tmp_path / "original", tmp_path / "rebuilt"
    for d in (original, rebuilt):
        with zipfile.ZipFile(fmus["helicopter-3dof", 3]) as zf:
            zf.extractall(d)
    so = rebuilt / "binaries" / "x86_64-linux" / "helicopter_3dof.so"
    so.unlink()
    compile_sources(rebuilt / "sources", so, fmi_version=3)  # the sources and buildDescription travel in the FMU
    start = step_inputs(m)  # the voltage-step scenario of fmu_cases.py
    runs = [fmpy.simulate_fmu(str(d), fmi_type="CoSimulation", stop_time=2.0, step_size=1e-3, output_interval=1e-3,
                              start_values=start) for d in (original, rebuilt)]
    for name in m.output_names:
        # same compiler and flags on the same sources: identical IEEE arithmetic, equal to round-off
        np.testing.assert_allclose(runs[1][name], runs[0][name], rtol=1e-12, atol=1e-15)
        assert np.ptp(runs[0][name]) > 1e-3  # the voltage step moves the angles (the comparison is not trivial)


def test_null_arrays_are_refused_not_dereferenced(fmus):
    with RawFMU2(fmus["twin-rotor", 2]) as raw:
        raw.initialize()
        L = raw.lib
        assert L.fmi2GetReal(raw.c, None, 1, None) == ERROR
        assert "null value-reference or value array" in raw.messages[-1][2]
        assert L.fmi2SetReal(raw.c, None, 1, None) == ERROR
        assert L.fmi2GetReal(raw.c, None, 0, None) == 0  # nothing asked: nothing read, OK
        assert raw.lib.fmi2DoStep(raw.c, 0.0, 1e-3, 1) == 0  # still usable


@pytest.mark.parametrize(("plant", "version"), CASES)
def test_every_variable_by_value_reference(fmus, models, plant, version):
    # every input, parameter and (before initialization) state can be set by value reference and reads back
    # bit for bit; every variable can be read, and the values are finite
    m = models[plant]
    s = _Slave(fmus[plant, version], version)
    try:
        settable = [v for v in s.md.modelVariables if v.causality in ("input", "parameter")
                    or (v.name in m.state_names)]
        new = {v.name: float(v.start) * 1.01 + (0.01 if float(v.start) == 0.0 else 0.0) for v in settable}
        if version == 2:
            s.fmu.setupExperiment(startTime=0.0)
        for k, val in new.items():
            s.set(k, val)
        if version == 2:
            s.fmu.enterInitializationMode()
        else:
            s.fmu.enterInitializationMode(startTime=0.0)
        s.fmu.exitInitializationMode()
        got = s.get(list(new))
        np.testing.assert_array_equal(got, list(new.values()))  # stored and returned, no arithmetic
        every = s.get([v.name for v in s.md.modelVariables])
        assert every.shape == (len(s.md.modelVariables),) and np.all(np.isfinite(every))
        assert s.get(["time"])[0] == 0.0
    finally:
        s.close()
