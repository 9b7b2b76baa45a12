"""The reduced (quasi-static-current) Twin Rotor FMUs: committed, valid, and usable with forward Euler.

The committed ``fmus/twin-rotor-reduced-fmi{2,3}.fmu`` are only read here (never rebuilt into ``fmus/``).
Scenario as fmu_cases.py: the default operating point (hover) with v_theta + 0.3 V, v_phi + 0.5 V from
t = 0, 10 s, theta moves 9.4 rad.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmu_cases import STOP_TIME_S, VERSIONS, step_inputs
from scipy.integrate import solve_ivp

from labsuite.fmu import ensure_fmu, fmu_build_info, model_hash, published_fmu, read_manifest, validate
from labsuite.models import get_plant

REPO_FMUS = Path(__file__).resolve().parents[3] / "fmus"
REDUCED = {"motor_dynamics": "quasi-static"}
IDENT = "twin_rotor_reduced"

#: Forward-Euler ME against the FMU's own CS (Radau IIA, 1 ms), max angle error over the run (rad). Euler is
#: first order: measured 2.2e-3 rad at h = 1 ms and 2.35e-2 rad at h = 10 ms (2.6e-4 and 2.8e-3 of the 8.5 rad
#: the yaw angle moves); the bounds leave a factor of about 2.
EULER_ATOL_RAD = {1e-3: 5e-3, 1e-2: 5e-2}


@pytest.fixture(scope="module")
def reduced():
    return get_plant("twin-rotor", variant=REDUCED)


def _path(version: int) -> Path:
    return REPO_FMUS / f"twin-rotor-reduced-fmi{version}.fmu"


@pytest.mark.parametrize("version", VERSIONS)
def test_committed_reduced_fmu_is_up_to_date_and_named(reduced, version):
    path = _path(version)
    assert path.exists(), f"{path.name} missing: run `labsuite build-fmus`"
    expected = model_hash(reduced, fmi_version=version, model_identifier=IDENT)
    info = fmu_build_info(path)
    assert info is not None and info["model_hash"] == expected, f"{path.name} is stale: run `labsuite build-fmus`"
    assert info["model_identifier"] == IDENT and info["variant"]["motor_dynamics"] == "quasi-static"
    assert read_manifest(REPO_FMUS)["fmus"][path.name]["model_hash"] == expected
    assert published_fmu(reduced, fmi_version=version) == ("twin-rotor-reduced", IDENT)
    assert published_fmu(get_plant("twin-rotor", variant={"reaction_torque": "on"}), fmi_version=version) is None


def test_ensure_fmu_finds_the_published_name(tmp_path, reduced):
    shutil.copy(_path(2), tmp_path / _path(2).name)
    mtime = (tmp_path / _path(2).name).stat().st_mtime_ns
    got = ensure_fmu("twin-rotor", variant=REDUCED, fmi_version=2, out_dir=tmp_path)
    assert got.name == "twin-rotor-reduced-fmi2.fmu" and got.stat().st_mtime_ns == mtime  # cache hit, no build
    assert ensure_fmu(reduced, fmi_version=2, out_dir=tmp_path) == got


@pytest.mark.parametrize("version", VERSIONS)
def test_reduced_fmu_validates(reduced, version):
    report = validate(_path(version), model=reduced)
    assert report.ok, report.problems


def _euler_vs_cs(path: Path, model, h_s: float) -> tuple[float, dict]:
    start = step_inputs(get_plant("twin-rotor"))  # same inputs (both variants share inputs and operating point)
    cs = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=STOP_TIME_S, step_size=1e-3,
                           output_interval=1e-2, start_values=start)
    # fmpy's ForwardEuler takes one step per output interval: output_interval = h is the Euler step
    me = fmpy.simulate_fmu(str(path), fmi_type="ModelExchange", solver="Euler", step_size=h_s, output_interval=h_s,
                           stop_time=STOP_TIME_S, start_values=start, output=list(model.state_names))
    k = np.rint(cs["time"] / h_s).astype(int)  # the ME samples at the CS times (t = k h)
    assert np.allclose(me["time"][k], cs["time"], rtol=0, atol=1e-9)
    for name in model.state_names:
        assert np.all(np.isfinite(me[name])), name
    err = max(float(np.max(np.abs(me[o][k] - cs[o]))) for o in model.output_names)
    return err, cs


@pytest.mark.parametrize("version", VERSIONS)
def test_model_exchange_runs_with_forward_euler_at_1_and_10_ms(reduced, version):
    errs = {}
    for h in (1e-3, 1e-2):
        errs[h], cs = _euler_vs_cs(_path(version), reduced, h)
        assert errs[h] <= EULER_ATOL_RAD[h], (h, errs[h])
    assert np.ptp(cs["theta"]) > 5.0  # the comparison is not trivial
    # first order: ten times the step, about ten times the error (5..20 allows for the run's nonlinearity)
    assert 5.0 <= errs[1e-2] / errs[1e-3] <= 20.0


def test_reduced_cosimulation_matches_its_scipy_reference(reduced):
    # The CS integrator on the (non-stiff) reduced model: the same 1e-6 rad bound as the full model's FMUs
    u = np.array(list(step_inputs(get_plant("twin-rotor")).values()))
    sol = solve_ivp(lambda t, x: reduced.eval_f(x, u), (0.0, STOP_TIME_S), reduced.default_operating_point().x0,
                    method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
    assert sol.status == 0
    res = fmpy.simulate_fmu(str(_path(3)), fmi_type="CoSimulation", stop_time=STOP_TIME_S, step_size=1e-2,
                            output_interval=1e-2, start_values=dict(zip(reduced.input_names, u.tolist(), strict=True)))
    xr = sol.sol(res["time"])
    err = max(float(np.max(np.abs(res[o] - xr[reduced.index("states", o)]))) for o in reduced.output_names)
    assert err <= 1e-6


def test_full_fmu_diverges_with_forward_euler_at_1_ms():
    # Why the reduced FMU exists: the electrical poles at -9302 rad/s put h*lambda = -9.3 outside forward
    # Euler's stability disc |1 + h lambda| <= 1 at h = 1 ms; the FMU refuses the non-finite derivative.
    start = step_inputs(get_plant("twin-rotor"))
    with pytest.raises(Exception, match="status 3|not finite|error"):
        fmpy.simulate_fmu(str(REPO_FMUS / "twin-rotor-fmi2.fmu"), fmi_type="ModelExchange", solver="Euler",
                          step_size=1e-3, output_interval=1e-3, stop_time=STOP_TIME_S, start_values=start)


@pytest.mark.parametrize("version", VERSIONS)
def test_fmutool_check_passes_on_the_reduced_fmu(version):
    # the same third-party checker as tests/integration/test_fmu_importers.py (skipped when it is missing)
    import subprocess
    import sys

    pytest.importorskip("fmu_manipulation_toolbox")
    exe = shutil.which("fmutool") or str(Path(sys.executable).with_name("fmutool"))
    if not Path(exe).exists():
        pytest.skip("fmutool not on PATH")
    proc = subprocess.run([exe, "-input", str(_path(version)), "-check"], capture_output=True, text=True, check=False)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert f"This FMU seems to be compliant with FMI-{version}.0" in out, out
    assert "ERROR" not in out, out
