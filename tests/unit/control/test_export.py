"""labsuite.control.export: the LQG controller as a PlantModel and as FMI 2/3 FMUs."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from labsuite.control.design import kalman, linearize, lqr
from labsuite.control.export import (
    controller_design,
    controller_model,
    export_controller,
    read_controller_design,
)
from labsuite.errors import InputError
from labsuite.models import get_plant


@pytest.fixture(scope="module")
def plant():
    return get_plant("twin-rotor")


@pytest.fixture(scope="module")
def ctrl_fmus(plant, tmp_path_factory):
    out = tmp_path_factory.mktemp("ctrl")
    return {v: export_controller(plant, fmi_version=v, out_dir=out) for v in (2, 3)}


def test_names_units_and_parameters(plant):
    c = controller_model(plant)
    assert c.state_names == tuple(f"xhat_{s}" for s in plant.state_names)
    assert [v.unit for v in c.states] == [v.unit for v in plant.states]
    assert c.input_names == ("y_phi", "y_theta") and [v.unit for v in c.inputs] == ["rad", "rad"]
    assert c.output_names == ("v_theta", "v_phi") and [v.unit for v in c.outputs] == ["V", "V"]
    assert set(c.parameter_names) == {"u0_v_theta", "u0_v_phi", "y0_phi", "y0_theta", "v_theta_min",
                                      "v_theta_max", "v_phi_min", "v_phi_max"}
    op = plant.default_operating_point()
    # rtol 0: the parameters are the operating point's floats, copied
    assert c.parameter_values["u0_v_phi"] == op.u0[plant.index("inputs", "v_phi")]
    assert (c.parameter_values["v_phi_min"], c.parameter_values["v_phi_max"]) == plant.input_limits["v_phi"]
    start = c.default_operating_point()
    assert np.all(start.x0 == 0.0) and start.residual == 0.0  # zero deviation is an exact equilibrium
    assert controller_model(plant, measurement_prefix="").input_names == ("phi", "theta")


def test_equations_match_the_design_formulas(plant, rng):
    """f and h equal the LQG formulas written independently with numpy, at random points."""
    c = controller_model(plant)
    op = plant.default_operating_point()
    lin = linearize(plant, op)
    d = controller_design(plant)
    # an independent design with the same weights: K and L are those of control.design
    from labsuite.control.blocks import default_weights

    w = default_weights(plant)
    K = lqr(lin.A, lin.B, w["Q"], w["R"]).K
    L = kalman(lin.A, lin.C, lin.G, w["W"], w["V"], H=lin.H).L
    np.testing.assert_allclose(d.K, K, rtol=1e-12, atol=0)  # same computation: round-off only
    np.testing.assert_allclose(d.L, L, rtol=1e-12, atol=0)
    ci = list(plant.control_indices)
    u0 = op.u0[ci]
    lo = np.array([plant.input_limits[plant.input_names[i]][0] for i in ci])
    hi = np.array([plant.input_limits[plant.input_names[i]][1] for i in ci])
    for _ in range(20):
        xh = rng.normal(0.0, 1.0, 8) * np.array([0.3, 1, 0.3, 1, 20, 20, 0.2, 0.2])
        y = rng.normal(0.0, 0.3, 2)
        u = np.clip(u0 - K @ xh, lo, hi)
        du = u - u0
        xdot = lin.A @ xh + lin.B @ du + L @ (y - lin.C @ xh - lin.D @ du)
        # rtol 1e-10: CasADi evaluates the same sums of products in another order (gains up to ~1e3)
        np.testing.assert_allclose(c.eval_h(xh, y), u, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(c.eval_f(xh, y), xdot, rtol=1e-10, atol=1e-10 * np.max(np.abs(xdot)))


def test_saturation_is_a_hard_clip_at_the_tunable_limits(plant):
    c = controller_model(plant)
    d = controller_design(plant)
    big = 50.0 * np.linalg.pinv(d.K) @ np.array([0.0, 1.0])  # drives v_phi far beyond +10 V
    u = c.eval_h(-big, np.zeros(2))
    assert u[1] == 10.0  # exact: fmin returns the limit itself
    p = c.p_vector({"v_phi_max": 7.5})
    assert c.eval_h(-big, np.zeros(2), p)[1] == 7.5


def test_bad_options_are_all_listed(plant):
    with pytest.raises(InputError) as exc:
        controller_model(plant, kind="lqq", Q=np.eye(3), R=[[1.0, 2.0], [0.0, 1.0]])
    text = str(exc.value)
    assert "kind 'lqq'" in text and "lqg" in text and "Q: shape (3, 3)" in text and "R: not symmetric" in text
    with pytest.raises(InputError) as exc:
        controller_model(plant, xhat0={"phy": 0.1, "theta": float("nan")}, measurement_prefix="1-")
    text = str(exc.value)
    assert "unknown state 'phy'" in text and "'theta' = nan" in text and "measurement_prefix" in text


def test_fmus_validate_and_carry_the_design(plant, ctrl_fmus):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    from labsuite.fmu import validate

    c = controller_model(plant)
    for v, path in ctrl_fmus.items():
        assert validate_fmu(str(path)) == [], v
        assert validate(path, model=c).ok, validate(path, model=c).problems
        md = read_model_description(str(path))
        by = {x.name: x for x in md.modelVariables}
        assert by["v_phi"].causality == "output" and by["v_phi"].initial == "calculated"
        assert by["y_phi"].causality == "input" and by["xhat_phi"].causality == "local"
        assert by["v_phi_max"].variability == "tunable"
        outs = {u.variable.name: {d.name for d in (u.dependencies or [])} for u in md.outputs}
        # no direct feedthrough: the controls depend on the estimate only (Jacobian sparsity)
        assert outs["v_phi"] and all(n.startswith("xhat_") for n in outs["v_phi"])
        design = read_controller_design(path)
        np.testing.assert_allclose(design["K"], controller_design(plant).K, rtol=1e-15)  # JSON repr round trip


def test_fmu_outputs_and_derivatives_match_the_model(plant, ctrl_fmus, rng, tmp_path):
    """Through fmpy (ModelExchange): outputs h and der(xhat) at a random state equal model.eval_h / eval_f."""
    from fmpy import extract, instantiate_fmu, read_model_description

    c = controller_model(plant)
    xh = rng.normal(0.0, 0.05, 8)
    y = np.array([0.1, -0.05])
    for v, path in ctrl_fmus.items():
        md = read_model_description(str(path))
        vr = {x.name: x.valueReference for x in md.modelVariables}
        unzip = extract(str(path), unzipdir=tmp_path / f"fmi{v}")
        fmu = instantiate_fmu(unzip, md, fmi_type="ModelExchange")
        get, set_ = (fmu.getReal, fmu.setReal) if v == 2 else (fmu.getFloat64, fmu.setFloat64)
        try:
            set_([vr[n] for n in c.state_names], list(xh))
            set_([vr[n] for n in c.input_names], list(y))
            if v == 2:
                fmu.setupExperiment(startTime=0.0)
                fmu.enterInitializationMode()
            else:
                fmu.enterInitializationMode(startTime=0.0)
            fmu.exitInitializationMode()
            u = np.array(get([vr[n] for n in c.output_names]))
            xdot = np.array(get([vr[f"der({n})"] for n in c.state_names]))
            fmu.terminate()
        finally:
            fmu.freeInstance()
            shutil.rmtree(unzip, ignore_errors=True)
        # rtol 1e-12: the same CasADi expressions compiled to C, round-off only
        np.testing.assert_allclose(u, c.eval_h(xh, y), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(xdot, c.eval_f(xh, y), rtol=1e-12, atol=1e-12 * np.max(np.abs(xdot)))


def test_cli_writes_the_fmu(tmp_path, capsys):
    from fmpy.validation import validate_fmu

    from labsuite.cli import main

    out = tmp_path / "ctrl.fmu"
    assert main(["export-controller", "twin-rotor", "--controller", "lqg", "--fmi-version", "3", "--out", str(out),
                 "--q-diag", "phi=20,dphi=1,theta=20,dtheta=1", "--q-diag", "w_phi=0,w_theta=0,i_phi=0,i_theta=0",
                 "--input-prefix", "", "--xhat0", "phi=0.2"]) == 0
    assert str(out) in capsys.readouterr().out
    assert validate_fmu(str(out)) == []
    design = read_controller_design(out)
    assert design["Q"][0][0] == 20.0 and design["measurement_prefix"] == "" and design["xhat0"] == {"phi": 0.2}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ctrl.fmu"]  # no manifest or scratch left behind
    assert main(["export-controller", "twin-rotor", "--controller", "pid", "--out", str(tmp_path / "x.fmu")]) == 2
    assert "pid" in capsys.readouterr().err
    # the positional diagonal of earlier versions is refused with the by-name form
    assert main(["export-controller", "twin-rotor", "--q-diag", "20,1,20,1,0,0,0,0",
                 "--out", str(tmp_path / "y.fmu")]) == 2
    assert "expected NAME=WEIGHT pairs by name, e.g. --q-diag phi=1,dphi=2" in capsys.readouterr().err
    assert not (tmp_path / "y.fmu").exists()


def test_computed_outputs_refuse_set_and_have_derivatives(plant, ctrl_fmus, tmp_path):
    """The runtime's computed-output paths: set refused, directional derivatives from dh/dx and dh/du."""
    from fmpy import extract, instantiate_fmu, read_model_description
    from fmpy.fmi1 import FMICallException

    d = controller_design(plant)
    path = ctrl_fmus[2]
    md = read_model_description(str(path))
    vr = {x.name: x.valueReference for x in md.modelVariables}
    unzip = extract(str(path), unzipdir=tmp_path / "fmi2")
    fmu = instantiate_fmu(unzip, md, fmi_type="ModelExchange")
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        with pytest.raises(FMICallException):  # a calculated output cannot be set
            fmu.setReal([vr["v_phi"]], [1.0])
        outs = [vr[c] for c in d.control_names]
        u_start = list(fmu.getReal(outs))  # the refused set changed nothing
        np.testing.assert_array_equal(u_start, d.u0)  # exact: u0 - K 0, clipped inside the limits
        # at xhat = 0 no limit is active: d u / d xhat = -K; rtol 1e-12, the compiled CasADi Jacobian
        for j, s in enumerate(plant.state_names):
            col = fmu.getDirectionalDerivative(vUnknown_ref=outs, vKnown_ref=[vr[f"xhat_{s}"]], dvKnown=[1.0])
            np.testing.assert_allclose(col, -d.K[:, j], rtol=1e-12, atol=1e-15, err_msg=s)
        # the outputs do not depend on the measurements (no direct feedthrough)
        col = fmu.getDirectionalDerivative(vUnknown_ref=outs, vKnown_ref=[vr["y_phi"]], dvKnown=[1.0])
        assert list(col) == [0.0, 0.0]
        fmu.terminate()
    finally:
        fmu.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
