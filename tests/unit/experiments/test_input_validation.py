"""Bad spec values and unreadable files: a clear InputError naming the field (issue 16), and J of a diverged run."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from labsuite.errors import DesignError, InputError
from labsuite.experiments.library._sim import Traj
from labsuite.experiments.library.twin_control import J_of, require_stable
from labsuite.experiments.spec import load_spec, parse_spec

BASE = {"name": "t", "kind": "twin.lqg", "section": "s", "title_key": "k", "seed": 1, "plant": "twin-rotor"}


@pytest.mark.parametrize(("params", "message"), [
    ({"phi0_rad": 3.0}, "params.phi0_rad = 3.0: outside the rig's range [-1, 1] rad of phi0_rad"),
    ({"phi0_rad": 20}, "params.phi0_rad = 20.0: outside the rig's range"),
    ({"phi0_rad": math.nan}, "params.phi0_rad = nan: expected a finite number"),
    ({"phi0_rad": 10**400}, "expected a finite number"),
    ({"Q_diag": [1.0, math.inf]}, "params.Q_diag: entries [inf] are not finite"),
    ({"t_final_s": 0.0}, "params.t_final_s = 0.0: expected a duration > 0 s"),
    ({"dt_s": -0.002}, "params.dt_s = -0.002: expected a duration > 0 s"),
    ({"t_final_s": 1e7}, "params.t_final_s / params.dt_s = 1e+07 / 0.002 = 5e+09 steps, more than 2000000"),
])
def test_spec_values_outside_the_physics_are_refused(params, message):
    with pytest.raises(InputError) as exc:
        parse_spec(BASE | {"params": params}, source="x.toml")
    assert message in str(exc.value)


def test_spec_step_bound_follows_the_environment(monkeypatch):
    monkeypatch.setenv("LABSUITE_MAX_STEPS", "100")
    with pytest.raises(InputError, match="more than 100"):
        parse_spec(BASE | {"params": {"t_final_s": 1.0}})
    monkeypatch.setenv("LABSUITE_MAX_STEPS", "lots")
    with pytest.raises(InputError, match="LABSUITE_MAX_STEPS = 'lots': expected a positive integer"):
        parse_spec(BASE)


def test_spec_variant_is_validated_at_load():
    with pytest.raises(InputError, match="variant: twin-rotor variant: unknown preset 3"):
        parse_spec(BASE | {"variant": {"preset": 3}})
    with pytest.raises(InputError, match="did you mean 'physical'"):
        parse_spec(BASE | {"variant": "physcal"})


def test_helicopter_elevation_range():
    base = BASE | {"kind": "heli.model", "plant": "helicopter-3dof"}
    assert parse_spec(base | {"params": {"eps0_rad": 0.3}}).params["eps0_rad"] == 0.3
    with pytest.raises(InputError, match=r"eps0_rad = 2.0: outside the rig's range \[-0.5, 0.5\] rad"):
        parse_spec(base | {"params": {"eps0_rad": 2.0}})


def test_unreadable_files_are_input_errors(tmp_path, monkeypatch):
    from labsuite.models import get_plant

    (tmp_path / "adir").mkdir()
    (tmp_path / "latin1.toml").write_bytes(b"name = \"caf\xe9\"\n")
    cases = [(tmp_path / "adir", "is a directory; expected a TOML file"),
             (tmp_path / "latin1.toml", r"is not UTF-8 text \(byte 11\)"),
             (tmp_path / "missing.toml", "does not exist")]
    for path, message in cases:
        with pytest.raises(InputError, match=message):
            load_spec(path)
        with pytest.raises(InputError, match=message):
            get_plant("twin-rotor", parameter_file=path)
    # an unreadable file (root reads any mode, so the OS error is simulated)
    target = tmp_path / "secret.toml"
    target.write_text("x = 1\n")

    def refuse(self, *a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "read_text", refuse)
    with pytest.raises(InputError, match="spec file '.*secret.toml' cannot be read: Permission denied"):
        load_spec(target)


def test_parameter_file_with_a_non_table_parameters_key(tmp_path):
    from labsuite.models import get_plant

    f = tmp_path / "p.toml"
    f.write_text("parameters = 3\n")
    with pytest.raises(InputError, match="'parameters' = 3: expected a table"):
        get_plant("twin-rotor", parameter_file=f)
    f.write_text("[parameters]\nm_e = 100000000000000000000000000000000000000000000000000000000000000000000000000000"
                 "0000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000"
                 "0000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000"
                 "0000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000\n")
    with pytest.raises(InputError, match="parameter 'm_e' = .* is not finite"):
        get_plant("twin-rotor", parameter_file=f)


def _traj(status: str, n: int) -> Traj:
    t = np.arange(n) * 1e-3
    return Traj(t_s=t, x=np.ones((n, 2)), u=np.zeros((n, 1)), y=None, xhat=None, state_names=("a", "b"),
                control_names=("u",), output_names=("a",), status=status)


class _LM:
    x0 = np.zeros(2)
    u0 = np.zeros(1)
    input_names = ("u",)
    control_names = ("u",)


def test_J_of_a_diverged_run_is_nan_not_zero():
    Q, R = np.eye(2), np.eye(1)
    # a run that diverged in its first step has a zero-length integral: it must not read as J = 0
    assert math.isnan(J_of(_traj("unstable", 1), _LM(), Q, R))
    assert math.isnan(J_of(_traj("unstable", 50), _LM(), Q, R))
    # an ok run: int_0^T (1 + 1) dt = 2 T with T = 0.049 s (trapezoid of a constant is exact; rtol 1e-12)
    assert J_of(_traj("ok", 50), _LM(), Q, R) == pytest.approx(2 * 0.049, rel=1e-12)
    with pytest.raises(DesignError, match=r"the nominal closed loop diverged: lqr \(unstable at t = 0 s\)"):
        require_stable({"lqr": _traj("unstable", 1), "lqg": _traj("ok", 5)}, ["lqr", "lqg"], what="LQG")
    require_stable({"lqg": _traj("ok", 5)}, ["lqg"], what="LQG")
