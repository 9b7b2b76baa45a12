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


def test_run_out_never_touches_a_users_folder(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("mine")
    assert main(["run", "guide-3.2.1-state-space", "--out", str(mine), "--cache-dir", str(tmp_path / "c")]) == 2
    assert "not a previous labsuite output" in capsys.readouterr().err
    assert sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]
    out = tmp_path / "o"
    (out / "guide-3.2.1-state-space").mkdir(parents=True)  # a folder of the user's with an experiment's name
    (out / "guide-3.2.1-state-space" / "notes.txt").write_text("mine")
    (out / ".labsuite-output.json").write_text(json.dumps({"schema": "labsuite-output/1", "files": {}}))
    assert main(["run", "guide-3.2.1-state-space", "--out", str(out), "--cache-dir", str(tmp_path / "c")]) == 2
    assert "not a previous labsuite output" in capsys.readouterr().err
    assert [p.name for p in (out / "guide-3.2.1-state-space").iterdir()] == ["notes.txt"]


def test_copy_to_refuses_existing_files_and_missing_directories(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "my.toml").write_text("mine")
    assert main(["experiments", "--copy", "guide-3.2.9-lqg", "--to", "my.toml"]) == 2
    assert "--to 'my.toml': the file exists already" in capsys.readouterr().err
    assert (tmp_path / "my.toml").read_text() == "mine"
    assert main(["experiments", "--copy", "guide-3.2.9-lqg", "--to", str(tmp_path / "nonexistent" / "x.toml")]) == 2
    err = capsys.readouterr().err
    assert "the directory" in err and "nonexistent' does not exist" in err
    assert main(["experiments", "--copy", "guide-3.2.9-lqg", "--to", "my.toml/x.toml"]) == 2
    assert "is a regular file, not a directory" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my.toml"]
