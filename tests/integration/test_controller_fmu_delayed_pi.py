"""The paper's delayed PI law (15) as a controller FMU (hand-written C, Co-Simulation, FMI 2 and 3).

* Validators: ``fmpy.validate_fmu``, ``labsuite.fmu.validate``, ``fmutool -check`` (as for the plant FMUs).
* Exact law: a Gauss-Seidel co-simulation that honours the FMU's declared direct feedthrough (plant outputs at
  t_k -> controller inputs -> controller outputs -> plant inputs, then both step) reproduces labsuite's loop with
  the Python ``DelayedPI`` block: the plant FMU gets the same voltages, so the trajectories agree to round-off.
  Checked at 1e-12 (rad, V, rad.s) for T_s = 10 ms with dt = 1 ms and dt = 10 ms and for T_s = dt = 1 ms;
  measured <= 2e-17 rad and 3e-15 V (the C and numpy sums differ in the last bit).
* labsuite's master couples FMUs Jacobi-style (each FMU sees the others' outputs at t_k before any advances), so
  at a sampling instant the controller FMU's output is computed from the plant's outputs one master step old,
  for that one step (the committed sample, and the rest of the period, use the right ones). With T_s fixed at
  10 ms this is an error of O(dt) during a fraction dt / T_s of the time: second order in dt. Measured (10 s,
  recipe ``controller = "fmu"`` vs the block): helicopter 1.5e-5 rad at 1 ms, 6.1e-5 at 2 ms; Twin Rotor
  3.6e-5 / 1.5e-4 rad. Checked < 1e-4 (helicopter) and < 2e-4 rad (Twin Rotor) at 1 ms and the ratio 3.2..4.8
  when dt doubles.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from labsuite.control.export import export_controller, read_controller_design
from labsuite.control.recipe import LoopRecipe, build_loop_simulation
from labsuite.errors import InputError
from labsuite.fmu import ensure_fmu
from labsuite.models import get_plant

HELI0 = {"eps": 0.1}
TWIN0 = {"phi": 0.25}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("dpi")
    heli = get_plant("helicopter-3dof")
    built = {("helicopter-3dof", v, 0.01): export_controller(heli, kind="delayed-pi", fmi_version=v, out_dir=out)
             for v in (2, 3)}
    built[("helicopter-3dof", 2, 0.001)] = export_controller(heli, kind="delayed-pi", fmi_version=2, out_dir=out,
                                                             sample_time_s=1e-3, file_name="heli-1ms.fmu")
    built[("twin-rotor", 2, 0.01)] = export_controller(get_plant("twin-rotor"), kind="delayed-pi", fmi_version=2,
                                                       out_dir=out)
    return built


def gauss_seidel(plant_fmu, ctrl_fmu, start, dt_s, n_steps, version):
    """Plant and controller FMUs (fmpy, CS) with the controller's direct feedthrough honoured at every step."""
    from fmpy import extract, instantiate_fmu, read_model_description

    mds = [read_model_description(str(p)) for p in (plant_fmu, ctrl_fmu)]
    dirs = [extract(str(p)) for p in (plant_fmu, ctrl_fmu)]
    fmus = [instantiate_fmu(d, md, fmi_type="CoSimulation") for d, md in zip(dirs, mds, strict=True)]
    vp = {v.name: v.valueReference for v in mds[0].modelVariables}
    vc = {v.name: v.valueReference for v in mds[1].modelVariables}
    cins = [v.name for v in mds[1].modelVariables if v.causality == "input"]
    couts = [v.name for v in mds[1].modelVariables if v.causality == "output"]
    src = [n[2:] if n.startswith("y_") else n for n in cins]
    controls = [c for c in couts if c in vp]
    get = (lambda f, r: f.getReal(r)) if version == 2 else (lambda f, r: f.getFloat64(r))
    put = (lambda f, r, x: f.setReal(r, x)) if version == 2 else (lambda f, r, x: f.setFloat64(r, x))
    try:
        if version == 2:
            for f in fmus:
                f.setupExperiment(startTime=0.0)
        put(fmus[0], [vp[k] for k in start], list(start.values()))
        for f in fmus:
            f.enterInitializationMode() if version == 2 else f.enterInitializationMode(startTime=0.0)
            f.exitInitializationMode()
        ys, us = [], []
        for k in range(n_steps + 1):
            y = get(fmus[0], [vp[s] for s in src])
            put(fmus[1], [vc[s] for s in cins], y)
            u = get(fmus[1], [vc[c] for c in couts])
            ys.append(y)
            us.append(u)
            if k == n_steps:
                break
            put(fmus[0], [vp[c] for c in controls], [u[couts.index(c)] for c in controls])
            for f in fmus:
                f.doStep(currentCommunicationPoint=k * dt_s, communicationStepSize=dt_s)
    finally:
        for f, d in zip(fmus, dirs, strict=True):
            f.terminate()
            f.freeInstance()
            shutil.rmtree(d, ignore_errors=True)
    ys, us = np.array(ys), np.array(us)
    return {**{s: ys[:, i] for i, s in enumerate(src)}, **{c: us[:, i] for i, c in enumerate(couts)}}


@pytest.mark.parametrize("version", [2, 3])
def test_delayed_pi_fmu_passes_the_validators(fmus, version):
    from fmpy import read_model_description, simulate_fmu
    from fmpy.validation import validate_fmu

    from labsuite.fmu import validate

    path = fmus[("helicopter-3dof", version, 0.01)]
    assert validate_fmu(str(path)) == []
    assert validate(path).ok
    md = read_model_description(str(path))
    assert md.coSimulation is not None and md.modelExchange is None  # honest: no ME (docs/controller_fmu.md)
    units = {v.name: v.unit or getattr(v.declaredType, "unit", None) for v in md.modelVariables}
    assert units["V_f"] == "V" and units["y_eps"] == "rad" and units["int_eps"] == "rad.s" and units["delay_s"] == "s"
    causal = {v.name: v.causality for v in md.modelVariables}
    assert [n for n, c in causal.items() if c == "input"] == ["eps", "phi", "psi", "deps", "dphi", "dpsi", "y_eps",
                                                              "y_psi"]
    design = read_controller_design(path)
    from labsuite.models.helicopter import PAPER_K0, PAPER_K1

    assert design["kind"] == "delayed-pi" and design["delay_s"] == 0.01 and design["sample_time_s"] == 0.01
    np.testing.assert_array_equal(design["K0"], PAPER_K0)
    np.testing.assert_array_equal(design["K1"], PAPER_K1)
    res = simulate_fmu(str(path), stop_time=0.05, output_interval=0.01, fmi_type="CoSimulation")
    assert len(res) >= 5 and all(np.all(np.isfinite(res[n])) for n in res.dtype.names)
    exe = shutil.which("fmutool") or str(Path(sys.executable).with_name("fmutool"))
    if Path(exe).exists():  # the FMU Manipulation Toolbox's checker, as for the plant FMUs
        proc = subprocess.run([exe, "-input", str(path), "-check"], capture_output=True, text=True, check=False)
        out = proc.stdout + proc.stderr
        assert proc.returncode == 0 and f"No semantic error against the FMI-{version} standard" in out, out


@pytest.mark.parametrize("plant,version,Ts,dt", [("helicopter-3dof", 2, 0.01, 1e-3), ("helicopter-3dof", 3, 0.01, 1e-3),
                                                 ("helicopter-3dof", 2, 0.01, 0.01),
                                                 ("helicopter-3dof", 2, 0.001, 1e-3), ("twin-rotor", 2, 0.01, 1e-3)])
def test_delayed_pi_fmu_reproduces_the_block_exactly(fmus, plant, version, Ts, dt):
    model = get_plant(plant)
    init = HELI0 if plant == "helicopter-3dof" else TWIN0
    t_final = 10.0
    recipe = LoopRecipe(plant=plant, controller="delayed-pi", initial_state=init, process_noise=False,
                        measurement_noise=False, dt_s=dt, t_final_s=t_final, sample_time_s=Ts)
    py = build_loop_simulation(recipe, model=model).run()
    assert py.ok, py.message
    gs = gauss_seidel(ensure_fmu(model, fmi_version=version), fmus[(plant, version, Ts)], init, dt,
                      int(round(t_final / dt)), version)
    controls = [model.inputs[i].name for i in model.control_indices]
    # round-off only: the same voltages reach the same plant FMU (atol 1e-12 in rad, V and rad.s)
    for s in model.state_names:
        np.testing.assert_allclose(gs[s], py[f"plant.{s}"], rtol=0, atol=1e-12, err_msg=s)
    for c in (*controls, *(f"int_{o}" for o in model.output_names)):
        np.testing.assert_allclose(gs[c], py[f"delayed_pi.{c}"], rtol=0, atol=1e-12, err_msg=c)
    moved = max(float(np.ptp(py[f"plant.{c}"])) for c in controls)
    assert moved > 0.1  # the law really acts (volts)


@pytest.mark.parametrize("plant,tol", [("helicopter-3dof", 1e-4), ("twin-rotor", 2e-4)])
def test_delayed_pi_fmu_in_labsuites_master_is_second_order_in_dt(fmus, plant, tol):
    model = get_plant(plant)
    init = HELI0 if plant == "helicopter-3dof" else TWIN0
    base = dict(plant=plant, initial_state=init, process_noise=False, measurement_noise=False, t_final_s=10.0)
    diffs = []
    for dt in (1e-3, 2e-3):
        py = build_loop_simulation(LoopRecipe(controller="delayed-pi", dt_s=dt, sample_time_s=0.01, **base),
                                   model=model).run()
        fm = build_loop_simulation(LoopRecipe(controller="fmu", controller_fmu=str(fmus[(plant, 2, 0.01)]), dt_s=dt,
                                              **base), model=model).run()
        assert py.ok and fm.ok, (py.message, fm.message)
        diffs.append(max(float(np.max(np.abs(py[f"plant.{o}"] - fm[f"plant.{o}"]))) for o in model.output_names))
    assert diffs[0] < tol, diffs
    assert 3.2 < diffs[1] / diffs[0] < 4.8, diffs  # one stale master step per sample period: O(dt^2)


def test_delayed_pi_fmu_refuses_a_delay_that_is_not_a_multiple_of_the_sample_time(fmus):
    # through labsuite's FMUBlock, which reports the FMU's log (fmpy's simulate_fmu(logger=...) installs its
    # logger in a process-wide proxy that outlives the call: a later FMU logging through it would crash)
    from labsuite.cosim import FMUBlock, Simulation
    from labsuite.errors import SimulationError

    for version in (2, 3):
        blk = FMUBlock(fmus[("helicopter-3dof", version, 0.01)], name="ctrl", start_values={"delay_s": 0.015})
        with pytest.raises(SimulationError, match="delay_s = 0.015 is not an integer multiple of sample_time_s = "
                                                  "0.01"):
            Simulation([blk], [], dt_s=0.01).run(t_final_s=0.05)


def test_delayed_pi_export_options_are_checked(tmp_path):
    model = get_plant("helicopter-3dof")
    with pytest.raises(InputError, match="Q: not options of the delayed-pi"):
        export_controller(model, kind="delayed-pi", Q=[1.0] * 6, out_dir=tmp_path)
    with pytest.raises(InputError, match="measurement_prefix"):
        export_controller(model, kind="delayed-pi", measurement_prefix="", out_dir=tmp_path)
    with pytest.raises(InputError, match="options of the delayed-pi controller, not of 'lqg'"):
        export_controller(model, kind="lqg", delay_s=0.02, out_dir=tmp_path)
    with pytest.raises(InputError, match="not an integer multiple"):
        export_controller(model, kind="delayed-pi", delay_s=0.015, out_dir=tmp_path)


def test_cli_exports_the_delayed_pi(tmp_path, capsys):
    from labsuite.cli import main

    out = tmp_path / "dpi.fmu"
    assert main(["export-controller", "helicopter-3dof", "--controller", "delayed-pi", "--fmi-version", "3",
                 "--out", str(out)]) == 0
    assert read_controller_design(out)["kind"] == "delayed-pi"
    assert main(["export-controller", "helicopter-3dof", "--controller", "delayed-pi", "--q-diag", "eps=5",
                 "--out", str(tmp_path / "x.fmu")]) == 2
    assert "not options of the delayed-pi controller" in capsys.readouterr().err
