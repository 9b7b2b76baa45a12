"""FMU-to-FMU closed loop: the Twin Rotor plant FMU and labsuite's exported LQG controller FMU.

Why the FMU loop and labsuite's Python-block loop differ, and by how much (phi, 0.3 rad transient):

* The controller FMU integrates the *continuous* observer inside ``doStep`` (Radau IIA), with its own
  continuous output ``u(t) = sat(u0 - K xhat(t))`` as the observer input, while the plant holds the
  sampled ``u(t_k)`` over the step. labsuite's ``KalmanFilter`` block uses the exact ZOH
  discretization of the same observer with the *held* ``u`` and ``y``. Measured with a plain Jacobi
  loop (both FMUs read at ``t_k``, then both stepped, written here with fmpy): 1.9e-4 rad at dt = 1 ms,
  3.8e-4 rad at 2 ms.
* ``labsuite.cosim.Simulation`` advances two directly wired FMUs one after the other (the second sees
  the first one's outputs at ``t_{k+1}``), another O(dt) effect: 4.0e-4 rad from the Jacobi loop at
  1 ms. Together, Simulation vs the Python blocks: 2.3e-4 rad at 1 ms, 4.5e-4 at 2 ms, 1.1e-4 at 0.5 ms.

Both are first order in dt, so the comparisons allow 1e-3 rad at 1 ms and check the factor 2 per
halving of dt. An independent master (libcosim, Jacobi) reproduces the fmpy Jacobi loop to round-off.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from labsuite.control.blocks import default_weights
from labsuite.control.export import controller_design, export_controller
from labsuite.control.recipe import LoopRecipe, build_loop_simulation
from labsuite.cosim import FMUBlock, Simulation
from labsuite.fmu import ensure_fmu
from labsuite.models import get_plant

SECRET = "integration-secret-0123456789"
PHI0_RAD = 0.3


def build_loop(model, fmu, **kw):
    """The recipe of these options built by labsuite's one loop builder (plant FMU given)."""
    return build_loop_simulation(LoopRecipe(plant=model.name, plant_fmu=str(fmu), **kw), model=model)


@pytest.fixture(scope="module")
def plant():
    return get_plant("twin-rotor")


@pytest.fixture(scope="module")
def fmus(plant, tmp_path_factory):
    out = tmp_path_factory.mktemp("loop")
    return {v: (ensure_fmu(plant, fmi_version=v), export_controller(plant, fmi_version=v, out_dir=out))
            for v in (2, 3)}


def _fmu_loop(plant, plant_fmu, ctrl_fmu, dt_s: float, t_final_s: float):
    blocks = [FMUBlock(plant_fmu, name="plant", start_values={"phi": PHI0_RAD}, interface="cs"),
              FMUBlock(ctrl_fmu, name="ctrl", interface="cs")]
    controls = [plant.input_names[i] for i in plant.control_indices]
    wires = [f"plant.{o} -> ctrl.y_{o}" for o in plant.output_names] + [f"ctrl.{c} -> plant.{c}" for c in controls]
    return Simulation(blocks, wires, dt_s=dt_s).run(t_final_s=t_final_s, seed=0)


def _jacobi_loop(plant, plant_fmu, ctrl_fmu, dt_s: float, t_final_s: float) -> np.ndarray:
    """A plain Jacobi master with fmpy (FMI 2 CS): read both at t_k, set, step both; returns phi(t_k)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    slaves, dirs = [], []
    try:
        for path, name, start in ((plant_fmu, "plant", {"phi": PHI0_RAD}), (ctrl_fmu, "ctrl", {})):
            md = read_model_description(str(path))
            dirs.append(extract(str(path)))
            s = FMU2Slave(guid=md.guid, unzipDirectory=dirs[-1], modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName=name)
            s.instantiate()
            vr = {v.name: v.valueReference for v in md.modelVariables}
            s.setReal([vr[k] for k in start], list(start.values()))
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.exitInitializationMode()
            slaves.append((s, vr))
        (p, rp), (c, rc) = slaves
        controls = [plant.input_names[i] for i in plant.control_indices]
        y_vr = [rp[o] for o in plant.output_names]
        n = int(round(t_final_s / dt_s))
        phi = np.empty(n + 1)
        for k in range(n + 1):
            y, u = p.getReal(y_vr), c.getReal([rc[n_] for n_ in controls])
            phi[k] = y[plant.output_names.index("phi")]
            if k == n:
                break
            c.setReal([rc[f"y_{o}"] for o in plant.output_names], y)
            p.setReal([rp[n_] for n_ in controls], u)
            c.doStep(currentCommunicationPoint=k * dt_s, communicationStepSize=dt_s)
            p.doStep(currentCommunicationPoint=k * dt_s, communicationStepSize=dt_s)
        for s, _ in slaves:
            s.terminate()
        return phi
    finally:
        import shutil

        for s, _ in slaves:
            s.freeInstance()
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)


def _python_loop(plant, plant_fmu, dt_s: float, t_final_s: float):
    loop = build_loop(plant, plant_fmu, controller="lqg", dt_s=dt_s, initial_state={"phi": PHI0_RAD},
                      process_noise=False, measurement_noise=False, interface="cs")
    return loop, loop.run(t_final_s=t_final_s, seed=0)


def _max_diff(a, b, name):
    return float(np.max(np.abs(np.asarray(a[name]) - np.asarray(b[name]))))


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_fmu_to_fmu_loop_stabilizes_and_matches_the_python_blocks(plant, fmus, fmi_version):
    plant_fmu, ctrl_fmu = fmus[fmi_version]
    res = _fmu_loop(plant, plant_fmu, ctrl_fmu, 1e-3, 20.0)
    assert res.status == "ok"
    t = np.asarray(res.time_s)
    late, mid = t >= 18.0, (t >= 10.0) & (t < 12.0)
    # stabilized from 0.3 rad: over the last 2 s |phi| < 20 mrad and |theta| < 10 mrad (measured 13 and 3.3 mrad;
    # the default Q makes the yaw the slow mode) and the phi envelope still decays (79 mrad over 10..12 s)
    assert np.max(np.abs(res["plant.phi"][late])) < 2e-2 and np.max(np.abs(res["plant.theta"][late])) < 1e-2
    assert np.max(np.abs(res["plant.phi"][late])) < 0.25 * np.max(np.abs(res["plant.phi"][mid]))
    assert np.max(np.abs(res["plant.phi"])) > 0.29  # the transient really started at 0.3 rad
    loop, ref = _python_loop(plant, plant_fmu, 1e-3, 20.0)
    # the same design on both sides: rtol 1e-12, the identical computation (round-off only)
    np.testing.assert_allclose(controller_design(plant).K, loop.designs["lqr"].K, rtol=1e-12)
    np.testing.assert_allclose(controller_design(plant).L, loop.designs["kalman"].L, rtol=1e-12)
    # tolerance: the O(dt) sample-and-hold differences of the module docstring (2.3e-4 rad measured at 1 ms)
    for name in ("plant.phi", "plant.theta"):
        assert _max_diff(res, ref, name) < 1e-3, name
    if fmi_version == 2:  # and a plain Jacobi master: the same coupling, so round-off only
        jac = _jacobi_loop(plant, plant_fmu, ctrl_fmu, 1e-3, 20.0)
        # both step the same FMUs with the same held inputs; 1e-9 rad allows for summation-order round-off
        assert float(np.max(np.abs(jac - np.asarray(res["plant.phi"])))) < 1e-9
        assert float(np.max(np.abs(jac - np.asarray(ref["plant.phi"])))) < 1e-3  # 1.9e-4 measured
    assert _max_diff(res, ref, "plant.v_phi") < 2e-3  # V; 3.5e-4 V measured on a 4.9 V peak
    assert _max_diff(res, ref, "plant.v_theta") < 1e-6  # V; both ~0 (this offset excites only v_phi)
    # the estimates agree as well (the FMU's states are deviations, the block's absolute values)
    x0_phi = plant.default_operating_point().x0[plant.index("states", "phi")]
    np.testing.assert_allclose(np.asarray(res["ctrl.xhat_phi"]) + x0_phi, ref["kalman.phi_hat"], rtol=0, atol=1e-3)


def test_helicopter_controller_fmu_loop(tmp_path):
    """The export is generic: the 3-DOF helicopter's LQG FMU closes the loop too (eps(0) = 0.1 rad)."""
    heli = get_plant("helicopter-3dof")
    plant_fmu = ensure_fmu(heli, fmi_version=2)
    ctrl_fmu = export_controller(heli, fmi_version=2, out_dir=tmp_path)
    start = {"eps": float(heli.default_operating_point().x0[heli.index("states", "eps")]) + 0.1}
    controls = [heli.input_names[i] for i in heli.control_indices]
    wires = [f"plant.{o} -> ctrl.y_{o}" for o in heli.output_names] + [f"ctrl.{c} -> plant.{c}" for c in controls]
    blocks = [FMUBlock(plant_fmu, name="plant", start_values=start, interface="cs"),
              FMUBlock(ctrl_fmu, name="ctrl", interface="cs")]
    res = Simulation(blocks, wires, dt_s=1e-3).run(t_final_s=20.0, seed=0)
    ref = build_loop(heli, plant_fmu, controller="lqg", dt_s=1e-3, initial_state=start, process_noise=False,
                     measurement_noise=False, interface="cs").run(t_final_s=20.0, seed=0)
    late = np.asarray(res.time_s) >= 18.0
    x0_eps = heli.default_operating_point().x0[heli.index("states", "eps")]
    assert np.max(np.abs(res["plant.eps"][late] - x0_eps)) < 5e-3  # settled (1.9e-4 rad measured at 20 s)
    # the O(dt) sample-and-hold differences of the module docstring: 4.3e-5 rad measured at 1 ms
    assert _max_diff(res, ref, "plant.eps") < 5e-4


def test_controller_model_exchange_matches_co_simulation(plant, fmus):
    """The controller FMU's ME interface, integrated by the master (scipy Radau), gives the CS loop's result."""
    plant_fmu, ctrl_fmu = fmus[2]
    controls = [plant.input_names[i] for i in plant.control_indices]
    wires = [f"plant.{o} -> ctrl.y_{o}" for o in plant.output_names] + [f"ctrl.{c} -> plant.{c}" for c in controls]
    runs = {}
    for itf in ("cs", "me"):
        blocks = [FMUBlock(plant_fmu, name="plant", start_values={"phi": PHI0_RAD}, interface="cs"),
                  FMUBlock(ctrl_fmu, name="ctrl", interface=itf)]
        runs[itf] = Simulation(blocks, wires, dt_s=1e-3).run(t_final_s=2.0, seed=0)
    # 1e-7 rad / 1e-6 V: the master's solve_ivp tolerances (rtol 1e-6, atol 1e-9) vs the FMU's Radau IIA at
    # Newton tolerance 1e-10; measured 1.1e-10 rad and 4.0e-10 V
    assert _max_diff(runs["cs"], runs["me"], "plant.phi") < 1e-7
    assert _max_diff(runs["cs"], runs["me"], "ctrl.v_phi") < 1e-6


def test_loop_difference_is_first_order_in_the_step(plant, fmus):
    """Halving dt halves the FMU-vs-blocks difference: it is the sample-and-hold effect, not a modelling error."""
    plant_fmu, ctrl_fmu = fmus[2]
    diffs = []
    for dt in (2e-3, 1e-3):
        res = _fmu_loop(plant, plant_fmu, ctrl_fmu, dt, 8.0)
        _, ref = _python_loop(plant, plant_fmu, dt, 8.0)
        diffs.append(_max_diff(res, ref, "plant.phi"))
    # first order: ratio 2 (measured 1.997); the band 1.8..2.2 excludes both O(1) and O(dt^2) behaviour
    assert 1.8 < diffs[0] / diffs[1] < 2.2, diffs


def test_libcosim_closes_the_same_loop(plant, fmus, optional_import):
    """An independent master (libcosim, DNV's OSP): plant + controller FMUs connected by value reference."""
    optional_import("libcosimpy.CosimExecution", needs="pip install libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    plant_fmu, ctrl_fmu = fmus[2]
    dt_s, t_final_s = 1e-3, 3.0
    ex = CosimExecution.from_step_size(step_size=int(round(dt_s * 1e9)))  # nanoseconds
    ip = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(plant_fmu), instance_name="plant"))
    ic = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(ctrl_fmu), instance_name="ctrl"))

    def refs(i):
        return {v.name.decode() if isinstance(v.name, bytes) else v.name: v.reference for v in ex.slave_variables(i)}

    rp, rc = refs(ip), refs(ic)
    for o in plant.output_names:
        assert ex.connect_real_variables(ip, rp[o], ic, rc[f"y_{o}"]) == 0  # libcosim C status: 0 = success
    for i in plant.control_indices:
        c = plant.input_names[i]
        assert ex.connect_real_variables(ic, rc[c], ip, rp[c]) == 0
    assert ex.real_initial_value(ip, rp["phi"], PHI0_RAD)
    obs = CosimObserver.create_last_value()
    ex.add_observer(observer=obs)
    assert ex.simulate_until(target_time=int(round(t_final_s * 1e9)))
    (phi,) = obs.last_real_values(ip, [rp["phi"]])
    jac = _jacobi_loop(plant, plant_fmu, ctrl_fmu, dt_s, t_final_s)
    # the same binaries on the same 1 ms grid with the same (Jacobi) exchange: round-off only
    assert phi == pytest.approx(jac[-1], rel=1e-10, abs=1e-12)
    assert abs(jac[-1] - PHI0_RAD) > 0.1  # the loop really moved the rotor


@pytest.mark.parametrize("version", [2, 3])
def test_fmutool_check_passes_for_the_controller(fmus, version, optional_import):
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    optional_import("fmu_manipulation_toolbox", needs="pip install fmu-manipulation-toolbox")
    exe = shutil.which("fmutool") or str(Path(sys.executable).with_name("fmutool"))
    if not Path(exe).exists():
        pytest.skip("fmutool not on PATH")
    proc = subprocess.run([exe, "-input", str(fmus[version][1]), "-check"], capture_output=True, text=True,
                          check=False)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert f"No semantic error against the FMI-{version} standard" in out and "ERROR" not in out, out


def _submission(tmp_path, *, xhat0: bool):
    from labsuite.grading.solution import write_reference_submission
    from labsuite.grading.spec import load_assignment
    from labsuite.grading.variants import student_parameters

    spec = load_assignment("twin-rotor-lqg")
    sub = write_reference_submission(spec, "alice", SECRET.encode(), tmp_path / "alice")
    (sub / "controller.py").unlink()
    model = spec.plant_model(student_parameters(spec, "alice", SECRET.encode()))
    d = spec.design
    # the grader's protocol: inputs named like the measurements ("phi", "theta"), outputs like the controls
    export_controller(model, fmi_version=2, out_dir=sub, file_name="controller.fmu", Q=d["Q"], R=d["R"], W=d["W"],
                      V=d["V"], op=model.operating_point(**spec.operating_point), measurement_prefix="",
                      xhat0=dict(d["x0_offset"]) if xhat0 else None)
    return sub


@pytest.mark.sandbox
def test_exported_controller_fmu_gets_full_closed_loop_marks(tmp_path, monkeypatch, capsys):
    from labsuite.cli import main

    monkeypatch.setenv("LABSUITE_GRADING_SECRET", SECRET)
    sub = _submission(tmp_path, xhat0=True)
    out = tmp_path / "out"
    assert main(["grade", str(sub), "--assignment", "twin-rotor-lqg", "--out", str(out), "--allow-native-fmu"]) == 0
    assert "total: 20 / 20" in capsys.readouterr().out
    tests = {t["name"].split(":")[0]: t for t in json.loads((out / "results.json").read_text())["tests"]}
    # sums of the assignment's integer/half points: exact in binary
    assert tests["lqg"]["score"] == tests["lqg"]["max_score"] == 5.0, tests["lqg"]["output"]


@pytest.mark.sandbox
def test_zero_initial_estimate_loses_settling_and_cost_points(tmp_path):
    """Without the known offset the estimate starts at the operating point: slower (14.8 s vs 7.4 s), J/J* 2.1."""
    from labsuite.grading.grade import grade_submission
    from labsuite.grading.sandbox import SandboxLimits

    sub = _submission(tmp_path, xhat0=False)
    r = grade_submission(sub, "twin-rotor-lqg", secret=SECRET.encode(), student_id="alice", feedback=False,
                         limits=SandboxLimits(allow_native_same_uid=True))
    lqg = next(t for t in r.tests if t.name.startswith("lqg"))
    assert lqg.score == 3.0 and "settling time of phi" in lqg.output and "J / J* = 2.1" in lqg.output


def test_default_weights_are_the_blocks(plant):
    # the exported default controller is the one `labsuite simulate --controller lqg` runs
    w = default_weights(plant)
    d = controller_design(plant)
    for k in ("Q", "R", "W", "V"):
        np.testing.assert_array_equal(getattr(d, k), w[k])  # exact: the same arrays' values


def test_fmu_to_fmu_coupling_does_not_depend_on_the_block_order(plant, fmus):
    """Jacobi coupling: every FMU's inputs are sampled at t_k before any FMU advances."""
    plant_fmu, ctrl_fmu = fmus[2]
    controls = [plant.input_names[i] for i in plant.control_indices]
    wires = [f"plant.{o} -> ctrl.y_{o}" for o in plant.output_names] + [f"ctrl.{c} -> plant.{c}" for c in controls]
    runs = []
    for order in (("plant", "ctrl"), ("ctrl", "plant")):
        make = {"plant": lambda: FMUBlock(plant_fmu, name="plant", start_values={"phi": PHI0_RAD}, interface="cs"),
                "ctrl": lambda: FMUBlock(ctrl_fmu, name="ctrl", interface="cs")}
        runs.append(Simulation([make[n]() for n in order], wires, dt_s=1e-3).run(t_final_s=3.0, seed=0))
    for name in ("plant.phi", "plant.theta", "ctrl.v_phi"):
        # identical arithmetic in either order: exact equality up to round-off (1e-12)
        assert _max_diff(runs[0], runs[1], name) < 1e-12, name
