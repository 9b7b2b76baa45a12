"""Every exported controller kind (LQR, LQG, integral-action LQG) as an FMU: validators, closed loop vs the blocks.

The FMU loop (plant FMU + controller FMU in labsuite's master) and the Python-block loop of the same recipe
differ by sample-and-hold effects of first order in dt (see test_controller_fmu.py's docstring: the FMU
controller is continuous, the blocks are sampled; the master advances the two FMUs one after the other).
Checked here: the difference at dt = 1 ms is small (measured: LQR twin rotor 3.4e-4 rad, LQI helicopter
3.2e-5 rad, LQG helicopter 2.5e-5 rad over 10 s) and doubles when dt doubles (ratio 1.6..2.4: first order).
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
from labsuite.models import get_plant

CASES = {  # kind: (plant, initial state, tolerance at 1 ms in rad)
    "lqr": ("twin-rotor", {"phi": 0.3}, 1e-3),
    "lqi": ("helicopter-3dof", {"eps": 0.1}, 2e-4),
    "lqg": ("helicopter-3dof", {"eps": 0.1}, 2e-4),
}


@pytest.fixture(scope="module")
def controllers(tmp_path_factory):
    out = tmp_path_factory.mktemp("ctrl")
    return {(k, v): export_controller(get_plant(CASES[k][0]), fmi_version=v, out_dir=out, kind=k)
            for k in ("lqr", "lqi") for v in (2, 3)} | {
        ("lqg", 2): export_controller(get_plant("helicopter-3dof"), fmi_version=2, out_dir=out, kind="lqg")}


@pytest.mark.parametrize("kind,version", [("lqr", 2), ("lqr", 3), ("lqi", 2), ("lqi", 3)])
def test_controller_fmu_passes_the_validators(controllers, kind, version):
    from fmpy import simulate_fmu
    from fmpy.validation import validate_fmu

    path = controllers[(kind, version)]
    assert validate_fmu(str(path)) == []
    design = read_controller_design(path)
    assert design["kind"] == kind and (np.asarray(design["Ki"]).size > 0) == (kind == "lqi")
    for fmi_type in ("CoSimulation", "ModelExchange"):  # both interfaces run in fmpy
        res = simulate_fmu(str(path), stop_time=0.05, output_interval=0.01, fmi_type=fmi_type)
        assert len(res) >= 5 and all(np.all(np.isfinite(res[n])) for n in res.dtype.names)
    exe = shutil.which("fmutool") or str(Path(sys.executable).with_name("fmutool"))
    if Path(exe).exists():  # the FMU Manipulation Toolbox's checker, as for the plant FMUs
        proc = subprocess.run([exe, "-input", str(path), "-check"], capture_output=True, text=True, check=False)
        out = proc.stdout + proc.stderr
        assert proc.returncode == 0 and f"No semantic error against the FMI-{version} standard" in out, out


@pytest.mark.parametrize("kind", ["lqr", "lqi", "lqg"])
def test_controller_fmu_closes_the_loop_like_the_blocks(controllers, kind):
    plant, initial, tol = CASES[kind]
    model = get_plant(plant)
    base = dict(plant=plant, initial_state=initial, process_noise=False, measurement_noise=False, t_final_s=10.0)
    diffs = []
    for dt in (1e-3, 2e-3):
        py = build_loop_simulation(LoopRecipe(controller=kind, dt_s=dt, **base), model=model).run()
        fm = build_loop_simulation(LoopRecipe(controller="fmu", controller_fmu=str(controllers[(kind, 2)]), dt_s=dt,
                                              **base), model=model).run()
        assert py.ok and fm.ok, (py.message, fm.message)
        diffs.append(max(float(np.max(np.abs(py[f"plant.{o}"] - fm[f"plant.{o}"]))) for o in model.output_names))
        # the loop really regulates: the initial offset is gone to < 10 % after 10 s
        key = f"plant.{next(iter(initial))}"
        x0 = model.default_operating_point().x0[model.state_names.index(next(iter(initial)))]
        assert abs(fm[key][-1] - x0) < 0.1 * abs(next(iter(initial.values())) - x0)
    assert diffs[0] < tol, diffs
    assert 1.6 < diffs[1] / diffs[0] < 2.4, diffs  # first order in dt


def test_lqr_controller_has_no_estimate():
    from labsuite.errors import InputError

    with pytest.raises(InputError, match="lqr controller has no estimate"):
        export_controller(get_plant("twin-rotor"), out_dir=".", kind="lqr", xhat0={"phi": 0.1})
