"""The design CLI: text and --json outputs, user errors."""

from __future__ import annotations

import json

import numpy as np

from labsuite.cli import main


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_analyze_json_twin_rotor_relative_equilibrium(capsys):
    out = _json(capsys, ["analyze", "twin-rotor", "--at", "dtheta0_rad_s=0.5", "--json"])
    assert out["operating_point"]["residual"] < 1e-9
    assert out["operating_point"]["excluded_rows"] == ["theta"]
    assert out["structure"]["stabilizable"] and out["structure"]["detectable"]
    assert out["linearization"]["matrices"]["A"]["rows"][0] == "phi"


def test_analyze_text_with_symbolic(capsys):
    assert main(["analyze", "helicopter-3dof", "--symbolic"]) == 0
    text = capsys.readouterr().out
    assert "B[deps, V_f] = ((K_f*L_a)/J_eps)" in text and "findings:" in text


def test_lqr_and_kalman_json(capsys):
    out = _json(capsys, ["lqr", "twin-rotor", "--at", "dtheta0_rad_s=0.5", "--q-diag", "phi=10", "--json"])
    assert out["Q_diag"]["phi"] == 10 and out["Q_diag"]["theta"] == 1
    assert all(p[0] < 0 for p in out["lqr"]["poles"])
    out = _json(capsys, ["kalman", "twin-rotor", "--dt-s", "0.001", "--json"])
    assert out["V_diag"] == {"phi": 8.6e-4, "theta": 3.0e-4}
    assert out["discrete"]["max_abs_pole"] < 1


def test_lmi_json_helicopter(capsys):
    out = _json(capsys, ["lmi", "helicopter-3dof", "--phi-norm", "5", "--json"])
    # gamma computed from the applied sweep: sqrt(3) * 0.003 (rtol 1e-6, grid of 1 ms).
    np.testing.assert_allclose(out["gamma"], np.sqrt(3) * 0.003, rtol=1e-6)
    assert out["verification"]["paper"]["lmi_status"] == "certified"
    assert out["T_s"] > 0


def test_cli_user_errors_exit_2(capsys):
    assert main(["lqr", "twin-rotor", "--q-diag", "phii=1"]) == 2
    assert "did you mean 'phi'" in capsys.readouterr().err
    assert main(["analyze", "twin-rotor", "--at", "phi0=0.1"]) == 2
    # outside the rig's elevation range (an inverted beam): refused with the range, not solved
    assert main(["analyze", "twin-rotor", "--at", "phi0_rad=1.5707963267948966", "--at", "dtheta0_rad_s=1"]) == 2
    assert "outside the rig's range [-1, 1] rad" in capsys.readouterr().err


def test_cli_refuses_non_finite_degenerate_and_ambiguous_input(capsys):
    cases = [
        (["lqr", "twin-rotor", "--at", "phi0_rad=nan"], "--at phi0_rad=nan: expected a finite number"),
        (["lqr", "twin-rotor", "--at", "phi0_rad=3"], "phi0_rad = 3: outside the rig's range [-1, 1] rad"),
        (["lqr", "twin-rotor", "--q-diag", "200,1,100"], "expected NAME=WEIGHT pairs by name, e.g. --q-diag phi=1"),
        (["lqr", "twin-rotor", "--q-diag", "phi=1", "--q-diag", "phi=2"], "'phi': given twice"),
        (["lqr", "twin-rotor", "--r-diag", "v_phi=0"], "--r-diag v_phi=0: expected a weight > 0"),
        (["lqr", "twin-rotor", "--q-diag", "phi=-1"], "--q-diag phi=-1: expected a weight >= 0"),
        (["kalman", "twin-rotor", "--dt-s", "0"], "argument --dt-s: expected a finite number > 0, got '0'"),
        (["kalman", "twin-rotor", "--v-diag", "phi=inf"], "--v-diag phi=inf: expected a finite number"),
        (["kalman", "twin-rotor", "--dt-s", "1e300"], "dt_s: 1e+300 s overflows the discrete observer"),
        (["lmi", "helicopter-3dof", "--delay-s", "-0.01"], "argument --delay-s: expected a finite number > 0"),
        (["lmi", "helicopter-3dof", "--h", "0.01"], "--h is now --delay-s"),
        (["lqr", "twin-rotor", "--q", "phi=1"], "--q is now --q-diag"),
        (["analyze", "helicopter-3dof", "--at", "eps0_rad=2"], "eps0_rad = 2: outside the rig's range"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, (argv, err)


def test_analyze_sweep_json(capsys):
    out = _json(capsys, ["analyze", "twin-rotor", "--sweep-positions-rad", "0,0.3", "--sweep-rates-rad-s", "0,0.5",
                         "--json"])
    sw = out["sweep"]
    assert sw["position_name"] == "phi0_rad" and len(sw["ranking"]) == 4
    assert sw["ranking"][-1]["score"] == 0.0  # hover: tail modes exactly unobservable
    assert main(["analyze", "twin-rotor", "--sweep-positions-rad", "0,0.3"]) == 2


def test_lmi_map_text(capsys):
    assert main(["lmi", "helicopter-3dof", "--map", "--map-sigmas-per-s", "0.3", "--map-delays-s", "0.01"]) == 0
    assert "minimal certified mu" in capsys.readouterr().out


def test_analyze_kalman_decomposition_and_structured(capsys):
    out = _json(capsys, ["analyze", "twin-rotor", "--structured", "--json"])
    kd = out["kalman_decomposition"]
    # hover: the idle tail motor is controllable but unobservable (zero thrust slope)
    assert kd["dims"] == {"co": 6, "c_no": 2, "nc_o": 0, "nc_no": 0}
    assert sorted(kd["dominant_states"]["c_no"]) == ["i_theta", "w_theta"]
    st = out["structured"]
    assert st["max_rel_error"] < 1e-12  # the structured form equals the numeric Jacobian
    assert {q["name"] for q in st["intermediates"]} >= {"I_yy", "det_J", "kF_phi", "dT_g_dphi"}
    assert main(["analyze", "twin-rotor", "--structured"]) == 0
    text = capsys.readouterr().out
    assert "det_J = ((I_yy*I_zz)-sq(I_yz))" in text and "c_no   dim 2" in text
    assert main(["analyze", "helicopter-3dof", "--structured"]) == 2  # twin-rotor only: a user error
