"""The `labsuite experiments` and `labsuite run` commands."""

from __future__ import annotations

import json

from labsuite.cli import main
from labsuite.experiments.registry import shipped_specs


def test_list(capsys):
    assert main(["experiments"]) == 0
    out = capsys.readouterr().out
    assert "guide-3.2.7-lqr-sweep" in out and "paper-4.3-simulation" in out
    assert main(["experiments", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in rows} == set(shipped_specs())
    assert main(["experiments", "--kinds"]) == 0
    assert "twin.lqr_sweep" in capsys.readouterr().out


def test_run_one_and_cache(tmp_path, capsys):
    args = ["run", "guide-3.2.1-state-space", "--out", str(tmp_path / "o"), "--cache-dir", str(tmp_path / "c")]
    assert main(args) == 0
    assert "lagrange_vs_matrix_max_abs_diff_rad_s2" in capsys.readouterr().out
    assert main(args) == 0
    assert "(cached)" in capsys.readouterr().out
    assert (tmp_path / "o" / "guide-3.2.1-state-space" / "figures.json").exists()


def test_run_modified_spec_copy(tmp_path, capsys):
    src = shipped_specs()["guide-3.2.3-operating-point"].read_text(encoding="utf-8")
    p = tmp_path / "mine.toml"
    p.write_text(src.replace("phi0_rad = 0.0", "phi0_rad = 0.1"), encoding="utf-8")
    assert main(["run", "--spec", str(p), "--json", "--out", str(tmp_path / "o"), "--cache-dir",
                 str(tmp_path / "c")]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["numbers"]["x0.phi_rad"] == 0.1


def test_user_errors_exit_2(tmp_path, capsys):
    assert main(["run", "guide-3.2.1-state-spac", "--cache-dir", str(tmp_path)]) == 2
    assert "did you mean 'guide-3.2.1-state-space'" in capsys.readouterr().err
    assert main(["run", "--cache-dir", str(tmp_path)]) == 2
    assert main(["run", "--all", "guide-3.2.1-state-space"]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nkind = "twin.state_space"\n', encoding="utf-8")
    assert main(["run", "--spec", str(bad)]) == 2
    assert "missing key 'seed'" in capsys.readouterr().err
