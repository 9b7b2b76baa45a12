"""`labsuite simulate --out` and `export-controller --out`: never overwrite a file labsuite did not write."""

from __future__ import annotations

from labsuite.cli import main


def test_simulate_out_replaces_only_its_own_results(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "data.csv").write_text("my measurements\n")
    (tmp_path / "afile").write_text("mine")
    assert main(["simulate", "twin-rotor", "--controller", "open-loop", "--t-final-s", "0.01",
                 "--out", "data.csv"]) == 2
    err = capsys.readouterr().err
    assert "--out 'data.csv': the file exists already and was not written by labsuite" in err
    assert main(["simulate", "twin-rotor", "--t-final-s", "0.01", "--out", "afile/run.csv"]) == 2
    assert "'" + str(tmp_path / "afile") + "' is a regular file" in capsys.readouterr().err
    assert (tmp_path / "data.csv").read_text() == "my measurements\n"
    for suffix in ("csv", "npz"):
        args = ["simulate", "twin-rotor", "--controller", "open-loop", "--t-final-s", "0.01", "--no-noise",
                "--out", f"run.{suffix}"]
        assert main(args) == 0
        first = (tmp_path / f"run.{suffix}").stat().st_mtime_ns
        assert main(args) == 0, "a result labsuite wrote may be written again"
        assert (tmp_path / f"run.{suffix}").stat().st_mtime_ns >= first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "data.csv", "run.csv", "run.npz"]


def test_export_controller_out_refuses_a_users_file(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.fmu").write_bytes(b"not labsuite's")
    assert main(["export-controller", "twin-rotor", "--out", "c.fmu"]) == 2
    assert "--out 'c.fmu': the file exists already and was not written by labsuite" in capsys.readouterr().err
    assert (tmp_path / "c.fmu").read_bytes() == b"not labsuite's"
