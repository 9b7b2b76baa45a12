"""FMUBlock: third-party ME FMU through the master's stiff integrator, labsuite's FMI 2/3 CS and ME, faults."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from labsuite.cosim import Block, FMUBlock, Simulation, signals
from labsuite.errors import InputError, SimulationError


class Hold(Block):
    """Constant controls (the operating point's voltages, optionally stepped)."""

    def __init__(self, values, *, step_at_s=None, step_by=None):
        self.name = "u"
        self.outputs = signals([(k, "V") for k in values])
        self.v = np.array(list(values.values()), float)
        self.step_at_s, self.step_by = step_at_s, step_by

    def step(self, t_s, u):
        if self.step_at_s is not None and t_s >= self.step_at_s:
            return self.v + self.step_by
        return self.v


def _open_loop(path, model, *, interface="auto", t_final_s=0.5, dt_s=0.01, phi0=0.1, start=None):
    op = model.default_operating_point()
    ctl = Hold({"v_theta": op.u0[0], "v_phi": op.u0[1]}, step_at_s=0.2, step_by=np.array([0.5, -0.5]))
    plant = FMUBlock(path, start_values={"phi": phi0, **(start or {})}, interface=interface)
    sim = Simulation([plant, ctl], ["u.v_theta -> plant.v_theta", "u.v_phi -> plant.v_phi"], dt_s=dt_s)
    return sim.run(t_final_s=t_final_s, seed=0), op


def _reference(model, op, t_eval, phi0=0.1):
    """The same experiment integrated directly on the CasADi model (Radau, tight tolerances)."""
    x0 = op.x0.copy()
    x0[0] = phi0
    ys, x = [x0], x0
    for k in range(len(t_eval) - 1):
        u = op.u0.copy()
        if t_eval[k] >= 0.2 - 1e-12:
            u[:2] += [0.5, -0.5]
        sol = solve_ivp(lambda t, x, u=u: model.eval_f(x, u), (0.0, t_eval[k + 1] - t_eval[k]), x, method="Radau",
                        rtol=1e-10, atol=1e-12)
        assert sol.status == 0
        x = sol.y[:, -1]
        ys.append(x)
    return np.array(ys)


def test_third_party_casadi_me_fmu_matches_direct_integration(casadi_fmu, twin_rotor):
    plant = FMUBlock(casadi_fmu)
    assert plant.interface == "me" and plant.fmi_version == "3.0" and plant.md.generationTool == "CasADi"
    assert plant.validation_problems  # CasADi writes no <UnitDefinitions>: read without validation, recorded
    assert [s.name for s in plant.outputs] == ["phi", "theta", "dphi", "dtheta", "w_phi", "w_theta", "i_phi",
                                               "i_theta"]
    r, op = _open_loop(casadi_fmu, twin_rotor)
    ref = _reference(twin_rotor, op, r.time_s)
    # Radau (rtol 1e-6 in the master) against rtol 1e-10: angles to 1e-6 rad, the stiff currents to 1e-6 A
    for i, s in enumerate(twin_rotor.state_names):
        np.testing.assert_allclose(r[f"plant.{s}"], ref[:, i], rtol=1e-5, atol=1e-6, err_msg=s)
    assert r.metadata["fmu_sha256"]["plant"] == plant.sha256 and len(plant.sha256) == 64
    np.testing.assert_allclose(r["plant.v_phi"][-1], op.u0[1] - 0.5, rtol=1e-12)  # applied input recorded


@pytest.mark.parametrize(("version", "interface"), [(2, "cs"), (3, "cs"), (2, "me"), (3, "me")])
def test_labsuite_fmus_agree_with_the_third_party_fmu(labsuite_fmus, casadi_fmu, twin_rotor, version, interface):
    r, _ = _open_loop(labsuite_fmus[version], twin_rotor, interface=interface)
    ref, _ = _open_loop(casadi_fmu, twin_rotor)
    assert r.metadata["blocks"]["plant"]["parameters"]["interface"] == interface
    # CS: the FMU's own fixed-step solver vs. adaptive Radau; 1e-5 rad covers both error budgets
    for s in ("phi", "theta", "w_phi", "i_phi"):
        scale = max(1.0, float(np.max(np.abs(ref[f"plant.{s}"]))))
        np.testing.assert_allclose(r[f"plant.{s}"], ref[f"plant.{s}"], rtol=0, atol=1e-5 * scale, err_msg=s)


def test_fmu_errors_stop_the_run_naming_the_fmu(casadi_fmu, twin_rotor):
    # a zero armature inductance makes the current derivative infinite: the integrator fails
    with pytest.raises(SimulationError) as info:
        _open_loop(casadi_fmu, twin_rotor, start={"L_a_phi": 0.0})
    assert info.value.block == "plant" and info.value.partial is not None
    assert "FMU 'plant'" in str(info.value) or "non-finite" in str(info.value)


def test_bad_fmu_arguments_are_listed(casadi_fmu, tmp_path):
    with pytest.raises(InputError) as info:
        FMUBlock(casadi_fmu, interface="cs", integrator="Euler", start_values={"phii": 1.0})
    text = str(info.value)
    assert "no co-simulation interface" in text
    assert "integrator 'Euler' is unknown" in text
    assert "'phii' is unknown (did you mean 'phi'?)" in text
    with pytest.raises(InputError, match="does not exist"):
        FMUBlock(tmp_path / "missing.fmu")
    (tmp_path / "junk.fmu").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="cannot read the model description"):
        FMUBlock(tmp_path / "junk.fmu")


def test_fmu_divergence_is_unstable_at_t(labsuite_fmus, twin_rotor):
    op = twin_rotor.default_operating_point()
    ctl = Hold({"v_theta": 0.0, "v_phi": op.u0[1] + 3.0})  # too much thrust: the beam swings up
    plant = FMUBlock(labsuite_fmus[2])
    sim = Simulation([plant, ctl], ["u.v_theta -> plant.v_theta", "u.v_phi -> plant.v_phi"], dt_s=1e-3,
                     divergence_bounds={"plant.phi": 1.0})
    r = sim.run(t_final_s=10.0)
    assert r.status == "unstable" and r.message.startswith("unstable at t = ")
    assert "plant.phi" in r.message and abs(r["plant.phi"][-1]) > 1.0 and np.all(np.abs(r["plant.phi"][:-1]) <= 1.0)


@pytest.mark.parametrize("version", [2, 3])
def test_cs_fmu_error_status_stops_the_run_with_time_and_partial_result(labsuite_fmus, version):
    class Kick(Block):
        name = "u"
        outputs = signals([("v_theta", "V"), ("v_phi", "V")])

        def step(self, t_s, u):  # an absurd voltage from t = 0.05 s makes the FMU's solver fail
            return np.array([0.0, 1e200 if t_s > 0.05 else 4.7])

    plant = FMUBlock(labsuite_fmus[version], start_values={"J_m_phi": 1e-3})
    sim = Simulation([plant, Kick()], ["u.v_theta -> plant.v_theta", "u.v_phi -> plant.v_phi"], dt_s=1e-3)
    with pytest.raises(SimulationError) as info:
        sim.run(t_final_s=0.1)
    err = info.value
    assert err.block == "plant" and f"fmi{version}DoStep returned status 3" in str(err)
    assert err.time_s == pytest.approx(0.051, abs=1e-9) and "t = 0.051 s" in str(err)
    assert "FMU log:" in str(err)  # the FMU's own message is kept, not printed
    assert err.partial.status == "failed" and len(err.partial.time_s) == 52  # rows 0..51 complete


def test_fmu_rejecting_a_start_value_fails_at_initialization(labsuite_fmus):
    plant = FMUBlock(labsuite_fmus[2], start_values={"L_a_phi": 0.0})
    sim = Simulation([plant], [], dt_s=1e-3)
    with pytest.raises(SimulationError, match="failed to initialize at t = 0 s") as info:
        sim.run(t_final_s=0.01)
    assert info.value.block == "plant" and len(info.value.partial.time_s) == 0


def test_nan_fed_into_an_fmu_is_blamed_on_its_source(labsuite_fmus):
    class Bad(Block):
        name = "u"
        outputs = signals([("v_theta", "V"), ("v_phi", "V")])

        def step(self, t_s, u):
            return np.array([0.0, np.nan if t_s >= 0.02 - 1e-12 else 4.7])

    plant = FMUBlock(labsuite_fmus[2])
    sim = Simulation([plant, Bad()], ["u.v_theta -> plant.v_theta", "u.v_phi -> plant.v_phi"], dt_s=1e-3)
    with pytest.raises(SimulationError) as info:
        sim.run(t_final_s=1.0)
    err = info.value
    # the FMU rejects the NaN input (its own error), but the root cause recorded before it is reported
    assert (err.block, err.signal) == ("u", "v_phi")
    assert err.time_s == pytest.approx(0.02, abs=1e-12) and "non-finite value at t = 0.02 s" in str(err)
    assert len(err.partial.time_s) == 21 and np.isnan(err.partial["u.v_phi"][-1])


@pytest.mark.parametrize("version", [2, 3])
def test_real_only_plant_keeps_the_fast_path_and_the_compiled_engine(labsuite_fmus, twin_rotor, version):
    # the Twin Rotor's plant FMU has only scalar Real inputs and outputs: no typed get/set per step
    plant = FMUBlock(labsuite_fmus[version])
    assert plant.real_only and plant.c_compatible
    assert all(s.kind == "real" for s in plant.inputs + plant.outputs)
    r, _ = _open_loop(labsuite_fmus[version], twin_rotor, t_final_s=0.1)
    assert r.metadata["engine"] == "python"  # the Hold block is a user block; the FMU itself allows "c"
    assert r.metadata["blocks"]["plant"]["parameters"]["real_only_fast_path"] is True
