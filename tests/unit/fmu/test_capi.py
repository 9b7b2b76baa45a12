"""The FMI C API: bad input returns an error status and logs why; directional derivatives; FMU state."""

from __future__ import annotations

import ctypes
import shutil

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Model, FMU3Slave

from labsuite.fmu.capi import RawFMU2

ERROR = 3  # fmi2Error == fmi3Error


@pytest.fixture
def raw(fmus):
    with RawFMU2(fmus["twin-rotor", 2]) as f:
        yield f


def _last_error(raw) -> str:
    errors = [m for s, _, m in raw.messages if s == ERROR]
    assert errors, "no error was logged"
    return errors[-1]


def test_unknown_value_reference(raw):
    assert raw.initialize() == 0
    assert raw.get_vr([999])[0] == ERROR
    assert "unknown value reference 999" in _last_error(raw)
    assert raw.set_vr([999], [1.0]) == ERROR
    assert "unknown value reference 999" in _last_error(raw)


def test_nan_input_rejected_and_not_applied(raw):
    raw.initialize()
    before = raw.get(["v_phi"])[1]
    assert raw.set({"v_phi": float("nan")}) == ERROR
    assert "'v_phi'" in _last_error(raw) and "not a finite number" in _last_error(raw)
    assert raw.get(["v_phi"])[1] == before
    assert raw.set({"tau_d_phi": float("inf")}) == ERROR


def test_fixed_parameter_refused_after_initialization_tunable_accepted(raw):
    assert raw.set({"m_tr": 0.3}) == 0  # before initialization every parameter can be set
    raw.initialize()
    assert raw.set({"m_tr": 0.25}) == ERROR
    assert "'m_tr'" in _last_error(raw) and "fixed" in _last_error(raw)
    assert raw.get(["m_tr"])[1] == [0.3]
    assert raw.set({"K_phi": 7e-5}) == 0  # tunable: motor/aerodynamic constants
    assert raw.get(["K_phi"])[1] == [7e-5]
    assert raw.set({"L_e": -1.0}) == ERROR  # fixed anyway; a positive parameter <= 0 is refused before init too


def test_non_positive_parameter_refused(fmus):
    with RawFMU2(fmus["twin-rotor", 2]) as f:
        assert f.set({"K_phi": 0.0}) == ERROR
        assert "must be > 0" in _last_error(f)


def test_calls_out_of_order(raw):
    L, c = raw.lib, raw.c
    assert L.fmi2DoStep(c, 0.0, 1e-3, 1) == ERROR
    assert "fmi2DoStep: not allowed in Instantiated" in _last_error(raw)
    assert L.fmi2ExitInitializationMode(c) == ERROR
    assert raw.get(["phi"])[0] == ERROR  # no values before initialization
    raw.initialize()
    assert L.fmi2EnterInitializationMode(c) == ERROR
    assert L.fmi2DoStep(c, 0.5, 1e-3, 1) == ERROR  # not the FMU's time
    assert "differs from the FMU time" in _last_error(raw)
    assert L.fmi2DoStep(c, 0.0, -1e-3, 1) == ERROR
    assert L.fmi2DoStep(c, 0.0, float("nan"), 1) == ERROR
    assert raw.set({"phi": 0.1}) == ERROR  # a state after initialization
    assert L.fmi2DoStep(c, 0.0, 1e-3, 1) == 0  # still usable after the refused calls
    assert L.fmi2Terminate(c) == 0
    assert L.fmi2DoStep(c, 1e-3, 1e-3, 1) == ERROR
    assert L.fmi2Reset(c) == 0
    assert raw.initialize() == 0


def test_model_exchange_call_on_cosimulation_instance(raw):
    raw.initialize()
    raw.lib.fmi2GetDerivatives.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_size_t]
    buf = (ctypes.c_double * 8)()
    assert raw.lib.fmi2GetDerivatives(raw.c, buf, 8) == ERROR
    assert "only for ModelExchange" in _last_error(raw)


def test_wrong_guid_and_null_instance(fmus):
    with RawFMU2(fmus["twin-rotor", 2]) as f:
        L = f.lib
        bad = L.fmi2Instantiate(b"x", 1, b"{not-the-guid}", None, ctypes.byref(f._callbacks), 0, 0)
        assert not bad
        assert "wrong GUID" in _last_error(f)
        assert L.fmi2DoStep(None, 0.0, 1e-3, 1) == ERROR  # no crash on a null instance


def test_directional_derivatives_fmi2(raw, models):
    m = models["twin-rotor"]
    raw.initialize()
    op = m.default_operating_point()
    lin = m.linearize(op.x0, op.u0)
    A, B_all = (np.asarray(M) for M in m.jac_f(op.x0, op.u0, m.p_nominal))
    ders = [raw.vr[f"der({n})"] for n in m.state_names]
    knowns = [raw.vr[n] for n in (*m.state_names, *m.input_names)]
    J = np.zeros((len(ders), len(knowns)))
    for j in range(len(knowns)):
        seed = (ctypes.c_double * 1)(1.0)
        out = (ctypes.c_double * len(ders))()
        s = raw.lib.fmi2GetDirectionalDerivative(raw.c, (ctypes.c_uint * len(ders))(*ders), len(ders),
                                                  (ctypes.c_uint * 1)(knowns[j]), 1, seed, out)
        assert s == 0
        J[:, j] = out[:]
    # compiled AD Jacobian vs CasADi's: round-off only
    np.testing.assert_allclose(J, np.hstack([A, B_all]), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(J[:, [len(m.state_names) + i for i in m.control_indices]], lin["B"], rtol=1e-12,
                               atol=1e-12)
    # output rows: d(phi)/d(phi) = 1
    phi = raw.vr["phi"]
    out = (ctypes.c_double * 1)()
    assert raw.lib.fmi2GetDirectionalDerivative(raw.c, (ctypes.c_uint * 1)(phi), 1, (ctypes.c_uint * 1)(phi), 1,
                                                (ctypes.c_double * 1)(2.0), out) == 0
    assert out[0] == 2.0
    # a parameter is not a known
    assert raw.lib.fmi2GetDirectionalDerivative(raw.c, (ctypes.c_uint * 1)(ders[0]), 1,
                                                (ctypes.c_uint * 1)(raw.vr["K_phi"]), 1,
                                                (ctypes.c_double * 1)(1.0), out) == ERROR
    assert "not a known" in _last_error(raw)


def _fmi3(fmus, plant, cls):
    path = str(fmus[plant, 3])
    md = read_model_description(path)
    unzip = extract(path)
    log: list[tuple[int, str]] = []
    fmu = cls(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName="t")
    fmu.instantiate(logMessage=lambda env, status, cat, msg: log.append((status, msg.decode())))
    return fmu, md, unzip, log


def test_fmi3_bad_inputs_and_adjoint(fmus, models):
    m = models["helicopter-3dof"]
    fmu, md, unzip, log = _fmi3(fmus, "helicopter-3dof", FMU3Model)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    try:
        with pytest.raises(FMICallException):
            fmu.getFloat64([vr["eps"]])  # before initialization
        assert "not allowed in Instantiated" in log[-1][1]
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        with pytest.raises(FMICallException):
            fmu.setFloat64([vr["V_f"]], [float("nan")])
        assert "not a finite number" in log[-1][1]
        with pytest.raises(FMICallException):
            fmu.setFloat64([12345], [1.0])
        assert "unknown value reference 12345" in log[-1][1]
        with pytest.raises(FMICallException):
            fmu.setFloat64([vr["J_eps"]], [1.0])
        assert "fixed" in log[-1][1]
        fmu.setFloat64([vr["K_f"]], [0.12])  # tunable, in Event Mode
        op = m.default_operating_point()
        p = m.p_vector({"K_f": 0.12})
        A, B_all = (np.asarray(M) for M in m.jac_f(op.x0, op.u0, p))
        ders = [vr[f"der({n})"] for n in m.state_names]
        knowns = [vr[n] for n in (*m.state_names, *m.input_names)]
        J = np.hstack([A, B_all])
        seed = np.arange(1.0, len(knowns) + 1.0)
        got = fmu.getDirectionalDerivative(ders, knowns, seed.tolist())
        np.testing.assert_allclose(got, J @ seed, rtol=1e-12, atol=1e-12)  # round-off only
        wseed = np.arange(1.0, len(ders) + 1.0)
        adj = fmu.getAdjointDerivative(ders, knowns, wseed.tolist(), nSensitivity=len(knowns))
        np.testing.assert_allclose(adj, J.T @ wseed, rtol=1e-12, atol=1e-12)  # same Jacobian, transposed: round-off
        fmu.terminate()
    finally:
        fmu.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)


@pytest.mark.parametrize("plant", ["twin-rotor", "helicopter-3dof"])
def test_fmi3_state_get_set_serialize(fmus, models, plant):
    m = models[plant]
    fmu, md, unzip, log = _fmi3(fmus, plant, FMU3Slave)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = [vr[n] for n in m.output_names]
    ctrl = [vr[m.input_names[i]] for i in m.control_indices]
    op = m.default_operating_point()
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        fmu.setFloat64(ctrl, (op.u0[list(m.control_indices)] + 0.2).tolist())
        t, dt = 0.0, 1e-3
        for k in range(200):
            fmu.doStep(k * dt, dt)
        t = 200 * dt
        state = fmu.getFMUState()
        blob = fmu.serializeFMUState(state)
        for k in range(300):
            fmu.doStep(t + k * dt, dt)
        first = np.array(fmu.getFloat64(outs))
        fmu.setFMUState(fmu.deserializeFMUState(blob))
        assert fmu.getFloat64([0]) == [pytest.approx(t, rel=0, abs=1e-15)]  # the stored time, one rounding of k*dt
        for k in range(300):
            fmu.doStep(t + k * dt, dt)
        again = np.array(fmu.getFloat64(outs))
        # the replay restarts the Newton warm start: equal to the Newton tolerance (1e-10 relative)
        np.testing.assert_allclose(again, first, rtol=1e-9, atol=1e-12)
        assert np.max(np.abs(first)) > 1e-4
        with pytest.raises(FMICallException):
            fmu.deserializeFMUState(b"x" * len(blob))
        assert "bad header" in log[-1][1]
        fmu.freeFMUState(state)
        fmu.terminate()
    finally:
        fmu.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)


def test_fmi3_event_mode_request_refused(fmus):
    path = str(fmus["twin-rotor", 3])
    md = read_model_description(path)
    unzip = extract(path)
    log: list[str] = []
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
    try:
        with pytest.raises(Exception, match="Failed to instantiate"):
            fmu.instantiate(eventModeUsed=True, logMessage=lambda env, s, c, msg: log.append(msg.decode()))
        assert "hasEventMode = false" in log[-1]
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def test_debug_logging_categories(raw):
    L, c = raw.lib, raw.c
    L.fmi2SetDebugLogging.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t, ctypes.POINTER(ctypes.c_char_p)]
    cats = (ctypes.c_char_p * 1)(b"logNonsense")
    assert L.fmi2SetDebugLogging(c, 1, 1, cats) == ERROR
    assert "unknown log category 'logNonsense'" in _last_error(raw)
    raw.set({"v_phi": 1.0})
    assert not [m for s, cat, m in raw.messages if cat == "logCalls"]  # debug logging is off by default
    cats = (ctypes.c_char_p * 1)(b"logCalls")
    assert L.fmi2SetDebugLogging(c, 1, 1, cats) == 0
    raw.set({"v_phi": 2.0})
    assert any(cat == "logCalls" and "v_phi" in m and "%" not in m for s, cat, m in raw.messages)


def test_instances_are_independent_and_reset_restarts(fmus):
    # two instances of one loaded binary keep separate states; Reset gives the same run again
    from fmpy.fmi2 import FMU2Slave

    path = str(fmus["twin-rotor", 2])
    md = read_model_description(path)
    unzip = extract(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slaves = [FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName=f"s{i}") for i in range(2)]

    def run(s, v_phi):
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setReal([vr["v_phi"]], [v_phi])
        s.exitInitializationMode()
        for k in range(500):
            s.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
        return s.getReal([vr["phi"]])[0]

    try:
        for s in slaves:
            s.instantiate()
        # interleave: both instances alive in the same library
        a = run(slaves[0], 5.2)
        b = run(slaves[1], 4.3)
        assert a > 0.0 > b  # more voltage lifts, less lets the beam fall (hover is 4.725 V)
        slaves[0].reset()
        assert run(slaves[0], 5.2) == pytest.approx(a, rel=1e-9, abs=1e-12)  # Newton tolerance, see above
    finally:
        for s in slaves:
            s.terminate()
            s.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
