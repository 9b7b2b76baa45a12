"""FMU trajectories against the symbolic model's scipy reference (Radau, rtol 1e-10, atol 1e-12).

Scenario: start at the default operating point, open-loop voltage steps at t = 0 (fmu_cases.py),
10 s. Co-simulation uses the FMU's internal Radau IIA integrator; model exchange uses fmpy's CVode.
"""

from __future__ import annotations

import fmpy
import numpy as np
import pytest
from fmu_cases import PLANTS, STOP_TIME_S, VERSIONS, step_inputs

#: The issue's bound on the angle error of co-simulation at 1 ms and 10 ms communication steps (rad).
CS_ANGLE_ATOL_RAD = 1e-6
#: Regression guard on the same error: measured 2.1e-10 (twin rotor) and 4.5e-10 rad (helicopter) with
#: h <= 1 ms; 1e-8 catches a degraded integrator or Newton test long before the issue's bound does.
CS_ANGLE_REGRESSION_RAD = 1e-8


def _angle_error(result, model, ref) -> float:
    xr = ref.sol(result["time"])
    return max(float(np.max(np.abs(result[name] - xr[model.index("states", name)]))) for name in model.output_names)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("dt_s", [1e-3, 2.5e-3, 1e-2, 2e-2])
def test_cosimulation_matches_reference(fmus, models, references, plant, version, dt_s):
    m = models[plant]
    res = fmpy.simulate_fmu(str(fmus[plant, version]), fmi_type="CoSimulation", stop_time=STOP_TIME_S,
                            step_size=dt_s, output_interval=dt_s, start_values=step_inputs(m))
    assert res["time"][-1] == pytest.approx(STOP_TIME_S, rel=0, abs=1e-9)  # fmpy accumulates t: rounding only
    err = _angle_error(res, m, references[plant])
    # Radau IIA order 3 at h <= 1 ms (2.5 ms: 3 internal steps of 0.83 ms); the bound is the issue's
    assert err <= CS_ANGLE_ATOL_RAD
    assert err <= CS_ANGLE_REGRESSION_RAD
    moved = max(float(np.ptp(res[n])) for n in m.output_names)
    assert moved > 1e-2  # the step really moves the angles (the comparison is not trivial)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("plant", PLANTS)
def test_cosimulation_smallest_step(fmus, models, references, plant, version):
    # 0.1 ms communication steps (1 s, the first part of the same run); measured 1.3e-12 rad (twin rotor)
    # and 3.0e-13 rad (helicopter): the bound, and the regression guard of the longer runs
    m = models[plant]
    res = fmpy.simulate_fmu(str(fmus[plant, version]), fmi_type="CoSimulation", stop_time=1.0,
                            step_size=1e-4, output_interval=1e-4, start_values=step_inputs(m))
    assert res["time"][-1] == pytest.approx(1.0, rel=0, abs=1e-9)  # fmpy accumulates t: rounding only
    err = _angle_error(res, m, references[plant])
    assert err <= CS_ANGLE_ATOL_RAD
    assert err <= CS_ANGLE_REGRESSION_RAD
    assert max(float(np.ptp(res[n])) for n in m.output_names) > 1e-3  # the angles move in that second


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("plant", PLANTS)
def test_model_exchange_cvode_matches_reference(fmus, models, references, plant, version):
    m = models[plant]
    res = fmpy.simulate_fmu(str(fmus[plant, version]), fmi_type="ModelExchange", stop_time=STOP_TIME_S,
                            output_interval=0.01, start_values=step_inputs(m), relative_tolerance=1e-8)
    # CVode's global error at rtol 1e-8 over 10 s (measured 1.3e-6 rad on the twin rotor's yaw angle,
    # which reaches 9.4 rad); 2e-5 rad leaves a margin for other CVode builds
    assert _angle_error(res, m, references[plant]) <= 2e-5


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("plant", PLANTS)
def test_derivatives_at_random_points(fmus, models, plant, version, rng):
    # der(x) of the FMU (ModelExchange, random states, inputs and parameters) = model.eval_f
    from fmpy import extract, instantiate_fmu, read_model_description

    m = models[plant]
    path = str(fmus[plant, version])
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(path)
    fmu = instantiate_fmu(unzip, md, fmi_type="ModelExchange")
    get = fmu.getReal if version == 2 else fmu.getFloat64
    put = fmu.setReal if version == 2 else fmu.setFloat64
    op = m.default_operating_point()
    try:
        p = m.p_nominal * rng.uniform(0.8, 1.2, size=m.p_nominal.size)
        if version == 2:
            fmu.setupExperiment(startTime=0.0)
            put([vr[n] for n in m.parameter_names], p.tolist())
            fmu.enterInitializationMode()
        else:
            put([vr[n] for n in m.parameter_names], p.tolist())
            fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        for _ in range(20):
            x = op.x0 + rng.normal(scale=0.5, size=op.x0.size)
            u = op.u0 + rng.normal(scale=0.5, size=op.u0.size)
            fmu.setContinuousStates((fmpy.fmi2.fmi2Real * len(x))(*x), len(x)) if version == 2 else \
                fmu.setContinuousStates((fmpy.fmi3.fmi3Float64 * len(x))(*x), len(x))
            put([vr[n] for n in m.input_names], u.tolist())
            got = np.array(get([vr[f"der({n})"] for n in m.state_names]))
            ref = m.eval_f(x, u, p)
            # same expression graph compiled by cc vs CasADi's virtual machine: round-off only
            np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-10)
        fmu.terminate()
    finally:
        fmu.freeInstance()
        import shutil

        shutil.rmtree(unzip, ignore_errors=True)
