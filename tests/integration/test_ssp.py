"""SSP export and import, and the single closed-loop FMU, checked with other importers.

* FMPy validates the SSD and the SSV against the SSP 1.0 schemas and runs the archive
  (``fmpy.ssp.simulation.simulate_ssp``: FMI 2 co-simulation, fixed step). It couples Jacobi-style and starts
  every connector at 0 (the plant gets 0 V during the first step), labsuite's master starts from the FMUs'
  initial outputs and advances the FMUs in order: both differences are of first order in dt. Measured
  (twin rotor LQG from phi = 0.3, 5 s): 3.2e-3 rad at 1 ms, 6.4e-3 rad at 2 ms; checked < 5e-3 rad at 1 ms and
  a ratio 1.6..2.4 when dt doubles.
* labsuite's run of the same SSP vs the recipe's Python blocks: the continuous controller FMU vs the sampled
  Kalman block, 9.4e-5 rad measured at 1 ms; checked < 5e-4.
* The single FMU (FMU container of the FMU Manipulation Toolbox) run by ``fmpy.simulate_fmu`` vs the Python
  blocks: 1.5e-4 rad measured; checked < 1e-3 (first order in dt, as above).
* The delayed PI (helicopter, the paper's gains, eps(0) = 0.1 rad, step disturbances and the frequency sweep,
  10 s) as an SSP with its controller FMU and the sources FMU. labsuite's run of the SSP vs the recipe's Python
  blocks: 2.1e-5 rad measured (the Jacobi coupling's one stale step per 10 ms sample, O(dt^2): see
  test_controller_fmu_delayed_pi.py); checked < 1e-4. The disturbances the plant gets are the blocks' to
  round-off (checked 1e-15 in rad/s2: the same formula in C, libm's sin vs numpy's). FMPy vs the blocks:
  1.3e-3 rad over the run, all of it from FMPy's zero start (every connector is 0 during the first step: the
  plant gets 0 V and the controller's first sample, held for 10 ms and in the delay history, sees x = 0), which
  the loop then damps: 9e-6 rad (eps) and 2.0e-5 rad (psi) over t >= 5 s. Checked < 2.5e-3 rad and < 1e-4 rad
  for t >= 5 s.
* The single FMU of that delayed-PI loop (container: sources, plant with its states exposed as outputs,
  controller) in ``fmpy.simulate_fmu`` vs the blocks: 1.4e-4 rad measured; checked < 1e-3.
* References and steps: Twin Rotor LQR with references on phi and theta and a torque step (5 s): the reference
  inputs of the controller FMU get the sources FMU's tables, equal to labsuite's ``ref`` block (exact, checked
  0); labsuite's run of the SSP vs the blocks 6.4e-5 rad at 1 ms, 1.3e-4 at 2 ms (continuous controller FMU vs
  sampled block, first order); FMPy vs the blocks 6.3e-5 rad. Checked < 5e-4 rad (both) and the ratio 1.6..2.4.
"""

from __future__ import annotations

import importlib.util
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from labsuite.control.recipe import LoopRecipe, build_loop_simulation
from labsuite.control.ssp import SSC, SSD, SSV, export_loop_fmu, export_ssp, load_ssp, read_ssp_recipe
from labsuite.errors import InputError

RECIPE = LoopRecipe(plant="twin-rotor", controller="lqg", initial_state={"phi": 0.3}, process_noise=False,
                    measurement_noise=False, t_final_s=5.0, dt_s=1e-3)
CONF = Path(__file__).parents[1] / "unit" / "cosim" / "conformance"


@pytest.fixture(scope="module")
def ssp(tmp_path_factory):
    return export_ssp(RECIPE, tmp_path_factory.mktemp("ssp") / "loop.ssp")


def test_ssp_is_valid_and_carries_the_recipe_unchanged(ssp, tmp_path):
    from fmpy.ssp.ssd import read_ssd, read_ssv

    ssd = read_ssd(str(ssp.path), validate=True)  # SSP 1.0 schema
    assert sorted(c.name for c in ssd.system.elements) == ["controller", "plant"]
    units = {u.name for u in ssd.units}
    assert {"rad", "V"} <= units
    with zipfile.ZipFile(ssp.path) as zf:
        zf.extract("resources/parameters.ssv", tmp_path)
    ps = read_ssv(str(tmp_path / "resources/parameters.ssv"))  # SSV schema
    assert {p.name: float(p.value) for p in ps.parameters} == {"plant.phi": 0.3}
    assert read_ssp_recipe(ssp.path) == RECIPE
    assert ssp.left_out == ()
    assert "plant.phi -> controller.y_phi" in ssp.connections
    noisy = export_ssp(RECIPE.with_run(process_noise=True, references={"phi": [(0.0, 0.1)]}, controller="lqr"),
                       tmp_path / "noisy.ssp")
    # the reference is carried (a sources FMU into the controller FMU's ref_phi), the seeded noise is not
    assert noisy.left_out == ("process noise (W, seeded white noise on the disturbance inputs)",)
    assert "sources.phi_ref -> controller.ref_phi" in noisy.connections


def _fmpy_run(path, dt):
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssv

    with zipfile.ZipFile(path) as zf:
        tmp = Path(path).with_suffix(".ssv.d")
        zf.extract("resources/parameters.ssv", tmp)
    return simulate_ssp(str(path), stop_time=5.0, step_size=dt, parameter_set=read_ssv(str(tmp /
                                                                                        "resources/parameters.ssv")))


def test_fmpy_runs_the_ssp_like_labsuite(ssp):
    diffs = []
    for dt in (1e-3, 2e-3):
        theirs = _fmpy_run(ssp.path, dt)
        ours = load_ssp(ssp.path, dt_s=dt).run()
        assert ours.ok
        # fmpy's row at t holds the values after the step from t: labsuite's at t + dt
        phi = np.interp(theirs["time"] + dt, ours.time_s, ours["plant.phi"])
        diffs.append(float(np.max(np.abs(theirs["plant.phi"] - phi))))
        if dt == 1e-3:
            blocks = build_loop_simulation(RECIPE).run()
            assert float(np.max(np.abs(ours["plant.phi"] - blocks["plant.phi"]))) < 5e-4
            assert abs(ours["plant.phi"][-1] - 0.3) > 0.1  # the controller really acts on the plant
    assert diffs[0] < 5e-3, diffs
    assert 1.6 < diffs[1] / diffs[0] < 2.4, diffs


def test_single_loop_fmu_runs_in_fmpy_like_the_blocks(tmp_path, optional_import):
    optional_import("fmu_manipulation_toolbox", needs="pip install fmu-manipulation-toolbox")
    from fmpy import simulate_fmu

    loop = export_loop_fmu(RECIPE, tmp_path / "loop.fmu")
    assert loop.inputs == ("tau_d_phi", "tau_d_theta") and {"phi", "theta", "v_phi", "v_theta"} <= set(loop.outputs)
    res = simulate_fmu(str(loop.path), stop_time=5.0, step_size=1e-3, output_interval=1e-3)
    blocks = build_loop_simulation(RECIPE).run()
    phi = np.interp(res["time"], blocks.time_s, blocks["plant.phi"])
    assert float(np.max(np.abs(res["phi"] - phi))) < 1e-3


def _conformance(tmp_path, request):
    spec = importlib.util.spec_from_file_location("cf_build", CONF / "build.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    mod.MODELS.setdefault("feedthrough", mod.Model("feedthrough", ()))  # as build_all does
    provider = getattr(request.config, "cache", None)  # the compiled libraries of test_fmu_conformance, reused
    cache = Path(provider.mkdir("labsuite-conformance")) if provider is not None else tmp_path / "cache"
    out = tmp_path / "cf"
    out.mkdir()
    cache.mkdir(exist_ok=True)
    return {k: mod.build_fmu(k[0], k[1], out, cache) for k in (("stair", 3), ("feedthrough", 2))}


SSD_TEXT = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="{ssd}" xmlns:ssc="{ssc}" version="1.0" name="handwritten">
  <ssd:System name="root">
    <ssd:ParameterBindings>
      <ssd:ParameterBinding>
        <ssd:ParameterValues>
          <ssv:ParameterSet xmlns:ssv="{ssv}" version="1.0" name="inline">
            <ssv:Parameters><ssv:Parameter name="stair.period"><ssv:Real value="0.5"/></ssv:Parameter></ssv:Parameters>
          </ssv:ParameterSet>
        </ssd:ParameterValues>
      </ssd:ParameterBinding>
    </ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="stair" source="resources/stair.fmu">
        <ssd:Connectors><ssd:Connector name="counter" kind="output"><ssc:Integer/></ssd:Connector></ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="ft" source="resources/ft.fmu">
        <ssd:Connectors><ssd:Connector name="u_int" kind="input"><ssc:Integer/></ssd:Connector>
          <ssd:Connector name="y_int" kind="output"><ssc:Integer/></ssd:Connector></ssd:Connectors>
      </ssd:Component>
      {extra_element}
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="stair" startConnector="counter" endElement="ft" endConnector="u_int"/>
      {extra_connection}
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="2.0"/>
</ssd:SystemStructureDescription>
"""


def _write_ssp(path, fmus, **extra):
    text = SSD_TEXT.format(ssd=SSD, ssc=SSC, ssv=SSV, extra_element=extra.get("element", ""),
                           extra_connection=extra.get("connection", ""))
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("SystemStructure.ssd", text)
        zf.write(fmus[("stair", 3)], "resources/stair.fmu")
        zf.write(fmus[("feedthrough", 2)], "resources/ft.fmu")
    return path


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="no C compiler")
def test_handwritten_ssp_with_third_party_fmus_and_unsupported_features(tmp_path, capsys, request):
    from labsuite.cli import main
    from labsuite.cosim import load_npz

    fmus = _conformance(tmp_path, request)
    path = _write_ssp(tmp_path / "hand.ssp", fmus)
    assert main(["simulate", str(path), "--dt-s", "0.01", "--out", str(tmp_path / "r.npz")]) == 0
    assert "hand.ssp: ok" in capsys.readouterr().out
    r = load_npz(tmp_path / "r.npz")
    counter = 1 + np.floor(r.time_s / 0.5 + 1e-9)  # the inline SSV set period = 0.5 s (default 1 s)
    np.testing.assert_array_equal(r["stair.counter"], counter)
    np.testing.assert_array_equal(r["ft.y_int"], np.concatenate([counter[:1], counter[:-1]]))
    bad = _write_ssp(tmp_path / "bad.ssp", fmus,
                     element='<ssd:System name="sub"/><ssd:Component name="ext" source="http://x/e.fmu"/>',
                     connection='<ssd:Connection startElement="stair" startConnector="counter" endElement="ft" '
                                'endConnector="u_f64"><ssd:LinearTransformation factor="2.0"/></ssd:Connection>'
                                '<ssd:Connection startConnector="in" endElement="ft" endConnector="u_int"/>')
    with pytest.raises(InputError) as info:
        load_ssp(bad, dt_s=0.01)
    text = "\n".join(info.value.problems)
    for needle in ("nested system 'sub'", "source 'http://x/e.fmu' is not in the archive",
                   "connector transformations are not supported", "connections to system connectors"):
        assert needle in text, needle
    with pytest.raises(InputError, match="no master step"):
        load_ssp(path)


def test_cli_export_system_then_simulate_the_ssp(tmp_path, capsys):
    from labsuite.cli import main
    from labsuite.cosim import load_npz

    rec = RECIPE.with_run(t_final_s=0.2, process_noise=True).save(tmp_path / "r.toml")
    assert main(["export-system", str(rec), "--out", str(tmp_path / "loop.ssp")]) == 0
    out = capsys.readouterr().out
    assert "plant.phi -> controller.y_phi" in out and "left out (not representable in SSP): process noise" in out
    assert main(["export-system", str(rec), "--out", str(tmp_path / "loop.ssp")]) == 0  # ours: replaced
    assert main(["simulate", str(tmp_path / "loop.ssp"), "--out", str(tmp_path / "r.npz")]) == 0
    res = load_npz(tmp_path / "r.npz")
    assert res.time_s[-1] == pytest.approx(0.2, abs=1e-12) and res["plant.phi"][0] == 0.3
    (tmp_path / "other.ssp").write_text("not labsuite's")
    assert main(["export-system", str(rec), "--out", str(tmp_path / "other.ssp")]) == 2
    assert "never overwritten" in capsys.readouterr().err
    assert main(["export-system", str(rec), "--fmu", "--out", str(tmp_path / "x.ssp")]) == 2
    assert "expected a file name ending in .fmu" in capsys.readouterr().err


DPI = LoopRecipe(plant="helicopter-3dof", controller="delayed-pi", initial_state={"eps": 0.1}, process_noise=False,
                 measurement_noise=False, t_final_s=10.0, dt_s=1e-3,
                 disturbances={"eta_eps": [[2.0, 0.05]], "eta_psi": [[1.0, -0.02], [4.0, 0.0]]},
                 sweep={"intervals": [[3.0, 6.0], [8.0, float("inf")]], "amplitude": 0.03})


def _fmpy_run_t(path, dt, t_final_s):
    """FMPy's SSP simulation with the archive's parameter set (if any)."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssv

    with zipfile.ZipFile(path) as zf:
        if "resources/parameters.ssv" not in zf.namelist():
            return simulate_ssp(str(path), stop_time=t_final_s, step_size=dt)
        tmp = Path(path).with_suffix(".ssv.d")
        zf.extract("resources/parameters.ssv", tmp)
    return simulate_ssp(str(path), stop_time=t_final_s, step_size=dt,
                        parameter_set=read_ssv(str(tmp / "resources/parameters.ssv")))


def test_delayed_pi_ssp_with_sources_runs_in_fmpy_like_labsuite(tmp_path):
    from fmpy.ssp.ssd import read_ssd

    from labsuite.models import get_plant

    ssp = export_ssp(DPI, tmp_path / "dpi.ssp")
    ssd = read_ssd(str(ssp.path), validate=True)  # SSP 1.0 schema
    assert sorted(c.name for c in ssd.system.elements) == ["controller", "plant", "sources"]
    assert ssp.left_out == ()
    assert {"plant.phi -> controller.phi", "plant.eps -> controller.y_eps", "controller.V_f -> plant.V_f",
            "sources.eta_eps -> plant.eta_eps", "sources.eta_phi -> plant.eta_phi"} <= set(ssp.connections)
    assert read_ssp_recipe(ssp.path) == DPI
    model = get_plant("helicopter-3dof")
    blocks = build_loop_simulation(DPI, model=model).run()
    ours = load_ssp(ssp.path).run()
    assert blocks.ok and ours.ok, (blocks.message, ours.message)
    for d in ("eta_eps", "eta_phi", "eta_psi"):  # the sources FMU gives the blocks' disturbances (round-off)
        np.testing.assert_allclose(ours[f"plant.{d}"], blocks[f"plant.{d}"], rtol=0, atol=1e-15, err_msg=d)
    assert float(np.max(np.abs(blocks["plant.eta_phi"]))) > 0.029  # the sweep (amplitude 0.03) is in it
    assert max(float(np.max(np.abs(ours[f"plant.{o}"] - blocks[f"plant.{o}"]))) for o in ("eps", "psi")) < 1e-4
    theirs = _fmpy_run_t(ssp.path, 1e-3, 10.0)
    late = theirs["time"] >= 5.0
    for o in ("eps", "psi"):  # fmpy's row at t holds the values after the step from t
        err = np.abs(theirs[f"plant.{o}"] - np.interp(theirs["time"] + 1e-3, blocks.time_s, blocks[f"plant.{o}"]))
        assert err.max() < 2.5e-3 and err[late].max() < 1e-4, (o, err.max(), err[late].max())


def test_references_and_steps_reach_the_controller_fmu_through_the_sources_fmu(tmp_path):
    rec = LoopRecipe(plant="twin-rotor", controller="lqr", process_noise=False, measurement_noise=False,
                     t_final_s=5.0, dt_s=1e-3, references={"phi": [[0.0, 0.0], [1.0, 0.1]], "theta": [[2.0, -0.05]]},
                     disturbances={"tau_d_phi": [[3.0, 2e-3]]})
    ssp = export_ssp(rec, tmp_path / "ref.ssp")
    assert ssp.left_out == ()
    assert {"sources.phi_ref -> controller.ref_phi", "sources.theta_ref -> controller.ref_theta",
            "sources.tau_d_phi -> plant.tau_d_phi"} <= set(ssp.connections)
    diffs = []
    for dt in (1e-3, 2e-3):
        blocks = build_loop_simulation(rec.with_run(dt_s=dt)).run()
        ours = load_ssp(ssp.path, dt_s=dt).run()
        assert ours.ok
        for k in ("phi", "theta"):
            np.testing.assert_array_equal(ours[f"controller.ref_{k}"], blocks[f"ref.{k}_ref"])
        np.testing.assert_array_equal(ours["plant.tau_d_phi"], blocks["plant.tau_d_phi"])
        diffs.append(max(float(np.max(np.abs(ours[f"plant.{o}"] - blocks[f"plant.{o}"]))) for o in ("phi", "theta")))
        if dt == 1e-3:
            theirs = _fmpy_run_t(ssp.path, dt, 5.0)
            phi = np.interp(theirs["time"] + dt, blocks.time_s, blocks["plant.phi"])
            assert float(np.max(np.abs(theirs["plant.phi"] - phi))) < 5e-4
            assert blocks["plant.phi"].max() > 0.03  # the reference step really moves the pitch
    assert diffs[0] < 5e-4, diffs
    assert 1.6 < diffs[1] / diffs[0] < 2.4, diffs


def test_lqi_references_are_listed_as_left_out(tmp_path):
    rec = LoopRecipe(plant="helicopter-3dof", controller="lqi", process_noise=False, measurement_noise=False,
                     t_final_s=0.1, references={"eps": [[0.0, 0.05]]})
    assert export_ssp(rec, tmp_path / "lqi.ssp").left_out == ("references (the lqi controller FMU has no reference "
                                                              "inputs)",)


def test_single_loop_fmu_with_the_delayed_pi_and_the_sources(tmp_path, optional_import):
    optional_import("fmu_manipulation_toolbox", needs="pip install fmu-manipulation-toolbox")
    from fmpy import simulate_fmu

    loop = export_loop_fmu(DPI, tmp_path / "dpi-loop.fmu")
    assert loop.inputs == () and {"eps", "psi", "V_f", "V_t"} <= set(loop.outputs) and loop.left_out == ()
    res = simulate_fmu(str(loop.path), stop_time=10.0, step_size=1e-3, output_interval=1e-3)
    blocks = build_loop_simulation(DPI).run()
    for o in ("eps", "psi"):
        assert float(np.max(np.abs(res[o] - np.interp(res["time"], blocks.time_s, blocks[f"plant.{o}"])))) < 1e-3


@pytest.mark.parametrize("version", [2, 3])
def test_sources_fmu_passes_the_validators(tmp_path, version):
    import subprocess

    from fmpy.validation import validate_fmu

    from labsuite.control.ssp import export_sources
    from labsuite.models import get_plant

    path = export_sources(DPI, get_plant("helicopter-3dof"), tmp_path / "sources.fmu", fmi_version=version)
    assert validate_fmu(str(path)) == []
    exe = shutil.which("fmutool") or str(Path(sys.executable).with_name("fmutool"))
    if Path(exe).exists():  # the FMU Manipulation Toolbox's checker, as for the plant FMUs
        proc = subprocess.run([exe, "-input", str(path), "-check"], capture_output=True, text=True, check=False)
        out = proc.stdout + proc.stderr
        assert proc.returncode == 0 and f"No semantic error against the FMI-{version} standard" in out, out
