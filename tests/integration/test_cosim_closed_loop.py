"""Closed loops on plant FMUs: LQR from phi(0) = 0.3, Kalman convergence, seeds, third-party FMU, delayed PI, CLI."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from labsuite.control.recipe import LoopRecipe, build_loop_simulation
from labsuite.errors import InputError, SimulationError
from labsuite.models import get_plant

HELPER = Path(__file__).resolve().parents[1] / "unit" / "cosim" / "casadi_fmu.py"


def build_loop(model, fmu, **kw):
    """The recipe of these options built by labsuite's one loop builder (plant FMU given)."""
    return build_loop_simulation(LoopRecipe(plant=model.name, plant_fmu=str(fmu), **kw), model=model)


@pytest.fixture(scope="module")
def twin_rotor():
    return get_plant("twin-rotor")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, twin_rotor):
    from labsuite.fmu import ensure_fmu

    out = tmp_path_factory.mktemp("fmus")
    heli = get_plant("helicopter-3dof")
    return {"tr2": ensure_fmu(twin_rotor, fmi_version=2, out_dir=out),
            "tr3": ensure_fmu(twin_rotor, fmi_version=3, out_dir=out),
            "heli2": ensure_fmu(heli, fmi_version=2, out_dir=out)}


@pytest.fixture(scope="module")
def casadi_fmu(tmp_path_factory, twin_rotor):
    spec = importlib.util.spec_from_file_location("casadi_fmu", HELPER)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.build_casadi_me_fmu(twin_rotor, tmp_path_factory.mktemp("casadi"))


@pytest.mark.parametrize("fmu_key", ["tr2", "tr3"])
def test_lqr_about_hover_stabilizes_the_nonlinear_plant_from_phi0(fmus, twin_rotor, fmu_key):
    loop = build_loop(twin_rotor, fmus[fmu_key], controller="lqr", dt_s=1e-3, initial_state={"phi": 0.3},
                      process_noise=False)
    r = loop.run(t_final_s=15.0, seed=0)
    assert r.ok, r.message
    phi, theta = r["plant.phi"], r["plant.theta"]
    assert phi[0] == pytest.approx(0.3, abs=1e-15)
    # closed-loop poles of the linear design: slowest about -0.6 rad/s -> after 15 s |phi| < 1 % of phi(0)
    assert np.max(np.abs(phi[r.time_s > 12.0])) < 3e-3
    assert np.max(np.abs(theta[r.time_s > 12.0])) < 1e-2


def test_aggressive_lqr_saturates_at_the_actuator_limits(fmus, twin_rotor):
    loop = build_loop(twin_rotor, fmus["tr2"], controller="lqr", dt_s=1e-3, initial_state={"phi": 0.3},
                      process_noise=False, R=1e-3 * np.eye(2))
    r = loop.run(t_final_s=2.0)
    lo, hi = twin_rotor.input_limits["v_phi"]
    v = r["plant.v_phi"]
    assert np.all((v >= lo) & (v <= hi))
    assert np.count_nonzero(np.abs(v) == hi) > 10  # clipped exactly at the limit for a while
    K = loop.designs["lqr"].K
    op = twin_rotor.default_operating_point()
    x = np.array([r[f"plant.{s}"][0] for s in twin_rotor.state_names])
    assert abs(op.u0[1] - (K @ (x - op.x0))[1]) > hi  # the unsaturated command would exceed it


def test_open_loop_from_phi0_does_not_settle(fmus, twin_rotor):
    # the control: without feedback the same initial condition keeps swinging (lightly damped pendulum)
    r = build_loop(twin_rotor, fmus["tr2"], controller="open-loop", initial_state={"phi": 0.3},
                   process_noise=False).run(t_final_s=15.0)
    assert np.max(np.abs(r["plant.phi"][r.time_s > 12.0])) > 0.1


def test_kalman_estimate_converges_to_the_true_state(fmus, twin_rotor):
    # LQG with a wrong initial estimate (phi_hat = 0 while phi = 0.3) and the guide's noise
    loop = build_loop(twin_rotor, fmus["tr2"], controller="lqg", dt_s=1e-3, initial_state={"phi": 0.3},
                      xhat0={"phi": 0.0})
    r = loop.run(t_final_s=30.0, seed=5)
    assert r.ok, r.message
    err = np.abs(r["kalman.phi_hat"] - r["plant.phi"])
    assert err[0] == pytest.approx(0.3, abs=1e-12)
    # slowest filter poles about -0.18 rad/s: e^(-0.18 * 25) ~ 1 %; the noise floor is ~1e-3 rad
    assert np.max(err[r.time_s > 25.0]) < 0.02
    for s in ("dphi", "theta", "dtheta"):
        e = np.abs(r[f"kalman.{s}_hat"] - r[f"plant.{s}"])
        assert np.max(e[r.time_s > 25.0]) < 0.05, s
    # and the LQG loop regulates: the guide's W drives a wander of a few 0.01 rad (seed 5: 0.056 rad)
    assert np.max(np.abs(r["plant.phi"][r.time_s > 25.0])) < 0.15


def test_same_seed_same_result_other_seed_other_noise(fmus, twin_rotor):
    loop = build_loop(twin_rotor, fmus["tr2"], controller="lqg", dt_s=1e-3, initial_state={"phi": 0.1})
    a, b, c = (loop.run(t_final_s=1.0, seed=s) for s in (1, 1, 2))
    for key in ("plant.phi", "kalman.phi_hat", "pnoise.tau_d_phi", "meas.phi"):
        np.testing.assert_array_equal(a[key], b[key])  # bit-identical
    assert not np.allclose(a["pnoise.tau_d_phi"], c["pnoise.tau_d_phi"])
    assert not np.allclose(a["meas.phi"], c["meas.phi"])
    assert a.metadata["seed"] == 1 and a.metadata["fmu_sha256"]["plant"]
    assert a.metadata["blocks"]["kalman"]["parameters"]["mode"] == "continuous"


def test_third_party_fmu_in_closed_loop_matches_labsuite_fmu(casadi_fmu, fmus, twin_rotor):
    kw = dict(controller="lqr", dt_s=1e-2, initial_state={"phi": 0.3}, process_noise=False)
    r_me = build_loop(twin_rotor, casadi_fmu, **kw).run(t_final_s=2.0)
    r_cs = build_loop(twin_rotor, fmus["tr2"], **kw).run(t_final_s=2.0)
    assert r_me.metadata["blocks"]["plant"]["parameters"]["generation_tool"] == "CasADi"
    # same equations; the CS FMU's internal solver vs. the master's Radau: 1e-5 rad
    np.testing.assert_allclose(r_me["plant.phi"], r_cs["plant.phi"], rtol=0, atol=1e-5)
    np.testing.assert_allclose(r_me["plant.theta"], r_cs["plant.theta"], rtol=0, atol=1e-5)


def test_delayed_pi_with_sweep_keeps_the_helicopter_practically_stable(fmus):
    heli = get_plant("helicopter-3dof")
    loop = build_loop(heli, fmus["heli2"], controller="delayed-pi", dt_s=1e-3, initial_state={"eps": 0.1},
                      quantize=True, sweep={"intervals": [(5.0, 10.0), (15.0, np.inf)]})
    r = loop.run(t_final_s=20.0, seed=0)
    assert r.ok, r.message
    assert loop.simulation.blocks["delayed_pi"].delay_samples == 1  # h = 0.01 s at T_s = 0.01 s
    # paper: mu = 0.49 practical-stability bound; the response decays to a small neighbourhood
    z = np.sqrt(sum(r[f"plant.{s}"] ** 2 for s in heli.state_names))
    assert np.max(z[r.time_s > 18.0]) < 0.05
    eps_q = r["encoder.eps"]
    q = 2 * np.pi / 4096
    np.testing.assert_allclose(eps_q / q, np.round(eps_q / q), rtol=0, atol=1e-9)  # encoder counts
    # psi: the travel encoder has 8192 counts/rev (paper 4.3.2)
    psi_q, q_psi = r["encoder.psi"], 2 * np.pi / 8192
    np.testing.assert_allclose(psi_q / q_psi, np.round(psi_q / q_psi), rtol=0, atol=1e-9)  # counts up to rounding
    assert np.max(np.abs(r["encoder.psi"] - r["meas.psi"])) <= q_psi / 2 + 1e-15  # rounding to the nearest count
    assert np.max(np.abs(r["sweep.eta_eps"])) == pytest.approx(0.003, rel=1e-3)
    assert np.all(r["sweep.eta_eps"][(r.time_s > 10.001) & (r.time_s < 14.999)] == 0.0)


def test_cli_simulate_writes_a_result(tmp_path, fmus, capsys):
    from labsuite.cli import main
    from labsuite.cosim import load_npz

    out = tmp_path / "lqg.npz"
    rc = main(["simulate", "twin-rotor", "--controller", "lqg", "--t-final-s", "0.5", "--dt-s", "0.001", "--seed", "3",
               "--initial", "phi=0.2", "--fmu", str(fmus["tr2"]), "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "twin-rotor / lqg: ok" in text and "us/step" in text
    r = load_npz(out)
    assert r.metadata["seed"] == 3 and len(r.time_s) == 501
    assert main(["simulate", "twin-rotor", "--controller", "lqr", "--t-final-s", "0.1", "--initial", "ph=1",
                 "--fmu", str(fmus["tr2"])]) == 2
    assert "did you mean 'phi'" in capsys.readouterr().err


def test_lqr_reference_steps_are_wired_and_applied(fmus, twin_rotor):
    loop = build_loop(twin_rotor, fmus["tr2"], controller="lqr", process_noise=False,
                      references={"phi": [(0.0, 0.0), (0.5, 0.2)]})
    assert "ref.phi_ref -> lqr.ref_phi" in [str(c) for c in loop.simulation.connections]
    r = loop.run(t_final_s=1.0)
    k = int(round(0.5 / 1e-3))
    assert r["ref.phi_ref"][k - 1] == 0.0 and r["ref.phi_ref"][k] == 0.2
    K = loop.designs["lqr"].K
    # the step enters u = u0 - K (x - x_ref) at exactly that sample: dv_phi = K[v_phi, phi] * 0.2
    jump = r["plant.v_phi"][k] - r["plant.v_phi"][k - 1]
    drift = r["plant.v_phi"][k - 1] - r["plant.v_phi"][k - 2]
    assert jump - drift == pytest.approx(K[1, 0] * 0.2, rel=1e-2)  # 1 %: the state moves a little in 1 ms
    with pytest.raises(InputError, match="unknown state 'ph'"):
        build_loop(twin_rotor, fmus["tr2"], controller="lqr", references={"ph": [(0.0, 1.0)]})


def test_compiled_engine_matches_the_python_loop(fmus, twin_rotor):
    loop = build_loop(twin_rotor, fmus["tr2"], controller="lqg", dt_s=1e-3, initial_state={"phi": 0.3})
    rc = loop.simulation.run(t_final_s=3.0, seed=9, engine="c")
    rp = loop.simulation.run(t_final_s=3.0, seed=9, engine="python")
    assert (rc.metadata["engine"], rp.metadata["engine"]) == ("c", "python")
    np.testing.assert_array_equal(rc["pnoise.tau_d_phi"], rp["pnoise.tau_d_phi"])  # same noise stream
    for key in rp.names:
        # C dot products vs. numpy's: rounding-level differences, amplified a little by the loop
        scale = max(1.0, float(np.max(np.abs(rp[key]))))
        np.testing.assert_allclose(rc[key], rp[key], rtol=0, atol=1e-10 * scale, err_msg=key)
    ref = build_loop(twin_rotor, fmus["tr2"], controller="lqr", references={"phi": [(0.0, 0.0), (0.5, 0.1)]})
    a, b = (ref.simulation.run(t_final_s=1.0, seed=0, engine=e) for e in ("c", "python"))
    np.testing.assert_allclose(a["plant.v_phi"], b["plant.v_phi"], rtol=0, atol=1e-10)  # rounding only
    with pytest.raises(InputError, match=r"engine='c' is not possible: block 'plant' \(FMUBlock\)"):
        build_loop(twin_rotor, fmus["tr2"], controller="lqr", interface="me").simulation.run(t_final_s=0.01,
                                                                                           engine="c")


@pytest.mark.parametrize("engine", ["c", "python"])
def test_faults_are_reported_the_same_by_both_engines(fmus, twin_rotor, engine):
    loop = build_loop(twin_rotor, fmus["tr3"], controller="lqr", dt_s=1e-3, initial_state={"phi": 0.3},
                      process_noise=False, divergence_bounds={"plant.phi": 0.2})
    r = loop.simulation.run(t_final_s=2.0, engine=engine)
    assert r.status == "unstable" and r.message.startswith("unstable at t = 0 s: plant.phi = 0.3 rad")
    assert r.metadata["engine"] == engine
    bad = build_loop(twin_rotor, fmus["tr3"], controller="lqr", dt_s=1e-3, initial_state={"i_phi": 1e150},
                     process_noise=False)
    with pytest.raises(SimulationError) as info:
        bad.simulation.run(t_final_s=1.0, engine=engine)
    err = info.value
    assert err.block == "plant" and err.time_s is not None and err.partial.status == "failed"
    assert len(err.partial.time_s) >= 1 and ("fmi3" in str(err) or "non-finite" in str(err))


def test_compiled_engine_with_multirate_blocks(fmus, twin_rotor):
    # controller, estimator and noise at 5 ms on a 1 ms master step: the periods of the compiled ops
    loop = build_loop(twin_rotor, fmus["tr3"], controller="lqg", dt_s=1e-3, sample_time_s=5e-3,
                      initial_state={"phi": 0.2})
    rc = loop.simulation.run(t_final_s=2.0, seed=4, engine="c")
    rp = loop.simulation.run(t_final_s=2.0, seed=4, engine="python")
    assert rc.metadata["engine"] == "c" and rc.ok
    u = rc["plant.v_phi"]
    assert np.all(u[1:5] == u[0]) and np.all(u[6:10] == u[5])  # held between the 5 ms hits
    for key in ("plant.phi", "kalman.phi_hat", "plant.v_phi", "meas.phi", "pnoise.tau_d_theta"):
        scale = max(1.0, float(np.max(np.abs(rp[key]))))
        np.testing.assert_allclose(rc[key], rp[key], rtol=0, atol=1e-10 * scale, err_msg=key)  # rounding only


def test_compiled_engine_runs_the_delayed_pi_loop_like_python(fmus):
    heli = get_plant("helicopter-3dof")
    loop = build_loop(heli, fmus["heli2"], controller="delayed-pi", dt_s=1e-3, initial_state={"eps": 0.1},
                      quantize=True, sweep={"intervals": [(1.0, 2.0), (3.0, np.inf)]})
    rc = loop.simulation.run(t_final_s=4.0, seed=2, engine="c")
    rp = loop.simulation.run(t_final_s=4.0, seed=2, engine="python")
    assert rc.metadata["engine"] == "c"
    for key in rp.names:  # ring buffer, integrals, encoder rounding, sweep and sums: rounding-level agreement
        scale = max(1.0, float(np.max(np.abs(rp[key]))))
        np.testing.assert_allclose(rc[key], rp[key], rtol=0, atol=1e-10 * scale, err_msg=key)


@pytest.mark.parametrize("plant", ["twin-rotor", "helicopter-3dof"])
@pytest.mark.parametrize("controller", ["open-loop", "lqr", "lqg", "delayed-pi"])
def test_cli_simulate_every_controller_and_plant(tmp_path, fmus, capsys, plant, controller):
    from labsuite.cli import main
    from labsuite.cosim import load_npz

    fmu = fmus["tr2" if plant == "twin-rotor" else "heli2"]
    out = tmp_path / "r.csv"
    argv = ["simulate", plant, "--controller", controller, "--t-final-s", "0.05", "--seed", "1", "--fmu", str(fmu),
            "--out", str(out)]
    rc = main(argv)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err + captured.out
    # twin-rotor delayed-pi: the gains of the delay LMI on the reduced model (control.design.twin_delay)
    assert rc == 0, captured.err
    assert f"{plant} / {controller}: ok" in captured.out
    lines = out.read_text().splitlines()
    assert lines[0].startswith("# {") and '"seed": 1' in lines[0]
    header = lines[1].split(",")
    model = get_plant(plant)
    for o in model.output_names:
        assert f"plant.{o} [rad]" in header
    assert len(lines) == 2 + 51  # metadata, header, t = 0 .. 0.05 s at 1 ms
    npz = tmp_path / "r.npz"
    assert main([*argv[:-1], str(npz)]) == 0
    r = load_npz(npz)
    assert r.metadata["fmu_sha256"]["plant"] == _sha256(fmu)  # the FMU that really ran
    assert r.metadata["seed"] == 1 and r.metadata["steps_done"] == 50


def _sha256(path) -> str:
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def test_cli_simulate_user_errors_are_listed_without_traceback(tmp_path, fmus, capsys):
    from labsuite.cli import main

    fmu = str(fmus["tr2"])
    cases = [
        (["--out", str(tmp_path / "r.txt")], "expected a .csv or .npz file"),
        (["--dt-s", "-1"], "argument --dt-s: expected a finite number > 0, got '-1'"),
        (["--dt-s", "0"], "argument --dt-s: expected a finite number > 0, got '0'"),
        (["--t-final-s", "nan"], "argument --t-final-s: expected a finite number > 0, got 'nan'"),
        (["--t-final-s", "1e7"], "is 1e+10 steps, more than --max-steps 2000000"),
        (["--t-final-s", "0.0505"], "must be a positive integer"),
        (["--sample-time-s", "0.0015"], "is not an integer multiple of the master step"),
        (["--sweep-window-s", "a:b"], "expected START:END"),
        (["--initial", "phi=abc"], "expected NAME=VALUE"),
        (["--initial", "phi=nan"], "--initial phi=nan: expected a finite number"),
        (["--initial", "ph=0.1"], "did you mean 'phi'"),
        (["--seed", "-3"], "argument --seed: expected an integer >= 0, got '-3'"),
        (["--t-final", "1"], "--t-final is now --t-final-s"),
        (["--fmu", str(tmp_path / "missing.fmu")], "does not exist"),
        (["--fmu", str(fmus["heli2"])], "lacks the model's variables"),
    ]
    for extra, message in cases:
        argv = ["simulate", "twin-rotor", "--controller", "lqg", "--t-final-s", "0.05", "--fmu", fmu, *extra]
        assert main(argv) == 2, extra
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, (extra, err)


def test_cli_simulate_keeps_the_partial_result_of_a_failed_run(tmp_path, fmus, capsys):
    from labsuite.cli import main
    from labsuite.cosim import load_npz

    out = tmp_path / "failed.npz"
    # an absurd armature current makes the FMU's integrator fail in the first step
    rc = main(["simulate", "twin-rotor", "--controller", "lqr", "--t-final-s", "0.05", "--initial", "i_phi=1e150",
               "--fmu", str(fmus["tr2"]), "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 1 and "Traceback" not in captured.err
    assert "fmi2DoStep returned status 3 at t = 0 s" in captured.err
    r = load_npz(out)
    assert r.status == "failed" and len(r.time_s) == 1 and r["plant.i_phi"][0] == 1e150  # the start, exactly


def test_cli_simulate_prints_its_status_once(fmus, capsys):
    from labsuite.cli import main

    # a huge initial elevation rate: the LQR loop leaves the divergence bound within a few steps
    rc = main(["simulate", "twin-rotor", "--controller", "lqr", "--t-final-s", "0.05", "--initial", "dphi=100",
               "--no-noise", "--fmu", str(fmus["tr2"])])
    out = capsys.readouterr().out
    status_line = out.splitlines()[0]
    assert rc == 1 and status_line.startswith("twin-rotor / lqr: unstable (at t = ")
    assert status_line.count("unstable") == 1, status_line
