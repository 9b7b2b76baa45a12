"""FMU-to-FMU closed loop: the Twin Rotor plant FMU and labsuite's exported LQG controller FMU.

The controller FMU integrates the *continuous* observer inside ``doStep`` (Radau IIA), with its own
continuous output ``u(t) = sat(u0 - K xhat(t))`` as the observer input, while the plant holds the
sampled ``u(t_k)`` over the master step. labsuite's Python ``KalmanFilter`` block uses the exact ZOH
discretization of the same observer with the *held* ``u`` and ``y``. The two loops therefore differ
by a first-order sample-and-hold effect, O(dt): measured 2.3e-4 rad on phi at dt = 1 ms (4.5e-4 at
2 ms, 1.1e-4 at 0.5 ms) over a 0.3 rad transient, so the comparison allows 1e-3 rad and checks the
factor 2 per halving of dt.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from labsuite.control.blocks import build_loop, default_weights
from labsuite.control.export import controller_design, export_controller
from labsuite.cosim import FMUBlock, Simulation
from labsuite.fmu import ensure_fmu
from labsuite.models import get_plant

SECRET = "integration-secret-0123456789"
PHI0_RAD = 0.3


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
    # tolerance: the O(dt) sample-and-hold difference of the module docstring (2.3e-4 rad measured at 1 ms)
    for name in ("plant.phi", "plant.theta"):
        assert _max_diff(res, ref, name) < 1e-3, name
    assert _max_diff(res, ref, "plant.v_phi") < 2e-3  # V; 3.5e-4 V measured on a 4.9 V peak
    assert _max_diff(res, ref, "plant.v_theta") < 1e-6  # V; both ~0 (this offset excites only v_phi)
    # the estimates agree as well (the FMU's states are deviations, the block's absolute values)
    x0_phi = plant.default_operating_point().x0[plant.index("states", "phi")]
    np.testing.assert_allclose(np.asarray(res["ctrl.xhat_phi"]) + x0_phi, ref["kalman.phi_hat"], rtol=0, atol=1e-3)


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
