"""Importers other than fmpy run labsuite's FMUs: ecospy (FMI 2 + 3 CS), libcosimpy (FMI 2 CS), fmutool -check.

Optional: each test is skipped when its package is missing. CI installs them with
``pip install -e .[importers]`` (ecospy, libcosimpy, fmu-manipulation-toolbox) and
``apt-get install libtbb12`` (needed by ecospy's binaries).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import fmpy
import numpy as np
import pytest

from labsuite.fmu import build_fmu
from labsuite.models import get_plant

#: Voltage steps (V) on top of the operating point (the scenario of tests/unit/fmu/fmu_cases.py).
VOLTAGE_STEPS = {"twin-rotor": {"v_theta": 0.3, "v_phi": 0.5}, "helicopter-3dof": {"V_f": 0.05, "V_t": -0.03}}
STEP_S = 1.0
DT_S = 1e-3


@pytest.fixture(scope="module")
def all_fmus(tmp_path_factory):
    """``{(plant, fmi_version): Path}``, built once for this module."""
    out = tmp_path_factory.mktemp("fmus")
    return {(p, v): build_fmu(get_plant(p), fmi_version=v, out_dir=out)
            for p in ("twin-rotor", "helicopter-3dof") for v in (2, 3)}


def _plant(all_fmus, plant):
    return get_plant(plant), {v: all_fmus[plant, v] for v in (2, 3)}


def _inputs(m) -> dict[str, float]:
    op = m.default_operating_point()
    return {k: float(op.u0[m.input_names.index(k)]) + dv for k, dv in VOLTAGE_STEPS[m.name].items()}


def _fmpy_at(path: Path, m, t_s: float) -> dict[str, float]:
    res = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=t_s, step_size=DT_S, output_interval=DT_S,
                            start_values=_inputs(m))
    return {n: float(np.interp(t_s, res["time"], res[n])) for n in m.output_names}


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("plant", ["twin-rotor", "helicopter-3dof"])
def test_ecospy_matches_fmpy(all_fmus, plant, version, optional_import):
    ecospy = optional_import("ecospy", needs="pip install ecospy and Debian's libtbb12")
    m, fmus = _plant(all_fmus, plant)
    ss = ecospy.EcosSimulationStructure()
    ss.add_model("plant", str(fmus[version]))
    ss.add_parameter_set("step", {f"plant::{k}": v for k, v in _inputs(m).items()})
    with ecospy.EcosSimulation(structure=ss, step_size=DT_S) as sim:
        sim.init(parameter_set="step")
        sim.step(int(round(STEP_S / DT_S)))
        t_s = sim.get_time()
        got = {n: sim.get_real(f"plant::{n}") for n in m.output_names}
        sim.terminate()
    assert t_s == pytest.approx(STEP_S, rel=0, abs=2 * DT_S)  # the importer may stop one step early or late
    ref = _fmpy_at(fmus[version], m, t_s)
    for n in m.output_names:
        # same FMU binary, same fixed communication grid: equal to the interpolation of fmpy's
        # output at ecos's final time (rounding of the accumulated time, < 1e-12 s)
        assert got[n] == pytest.approx(ref[n], rel=1e-9, abs=1e-9), n
    assert max(abs(got[n] - ref0) for n, ref0 in zip(m.output_names, m.default_operating_point().x0[
        [m.state_names.index(o) for o in m.output_names]], strict=True)) > 1e-3  # the step moved the angles


@pytest.mark.parametrize("plant", ["twin-rotor", "helicopter-3dof"])
def test_libcosimpy_matches_fmpy(all_fmus, plant, optional_import):
    optional_import("libcosimpy.CosimExecution", needs="pip install libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    m, fmus = _plant(all_fmus, plant)
    ex = CosimExecution.from_step_size(step_size=int(round(DT_S * 1e9)))  # nanoseconds
    idx = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(fmus[2]), instance_name="plant"))
    obs = CosimObserver.create_last_value()
    ex.add_observer(observer=obs)
    refs = {v.name.decode() if isinstance(v.name, bytes) else v.name: v.reference for v in ex.slave_variables(idx)}
    for k, v in _inputs(m).items():
        assert ex.real_initial_value(idx, refs[k], v)
    assert ex.simulate_until(target_time=int(round(STEP_S * 1e9)))
    assert ex.status().current_time == int(round(STEP_S * 1e9))
    values = obs.last_real_values(idx, [refs[n] for n in m.output_names])
    ref = _fmpy_at(fmus[2], m, STEP_S)
    for n, got in zip(m.output_names, values, strict=True):
        # same binary, same 1 ms grid: round-off only
        assert got == pytest.approx(ref[n], rel=1e-12, abs=1e-12), n


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("plant", ["twin-rotor", "helicopter-3dof"])
def test_fmutool_check_passes(all_fmus, plant, version, optional_import):
    optional_import("fmu_manipulation_toolbox", needs="pip install fmu-manipulation-toolbox")
    exe = shutil.which("fmutool") or str(Path(sys.executable).with_name("fmutool"))
    if not Path(exe).exists():
        pytest.skip("fmutool not on PATH")
    path = all_fmus[plant, version]
    proc = subprocess.run([exe, "-input", str(path), "-check"], capture_output=True, text=True, check=False)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert f"This FMU seems to be compliant with FMI-{version}.0" in out, out
    assert f"No semantic error against the FMI-{version} standard" in out, out
    assert "ERROR" not in out, out
