"""The student workflow: copy a shipped spec, edit it, run it again (alone and inside the report)."""

from __future__ import annotations

import pytest

from labsuite.cli import main
from labsuite.report.commands import collect_results, reproduce_command

NAME = "guide-3.2.3-operating-point"


def test_copy_edit_and_use_a_spec_in_the_report(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["experiments", "--copy", NAME, "--to", "mine.toml"]) == 0
    text = (tmp_path / "mine.toml").read_text(encoding="utf-8")
    assert "phi0_rad = 0.0" in text
    (tmp_path / "mine.toml").write_text(text.replace("phi0_rad = 0.0", "phi0_rad = 0.3"), encoding="utf-8")
    assert main(["experiments", "--copy", NAME, "--to", "mine.toml"]) == 2  # never overwrites
    assert "exists already" in capsys.readouterr().err
    shipped = collect_results([NAME], cache_dir=tmp_path / "cache", workers=1)[NAME]
    edited = collect_results([NAME], cache_dir=tmp_path / "cache", workers=1, spec_files=[tmp_path / "mine.toml"])
    assert shipped.numbers["x0.phi_rad"] == 0.0
    assert edited[NAME].numbers["x0.phi_rad"] == pytest.approx(0.3, abs=1e-15)  # the edited value, exactly
    assert edited[NAME].numbers["x0.w_phi_rad_s"] != shipped.numbers["x0.w_phi_rad_s"]
    cmd = reproduce_command(lang="en", only=None, out=None, no_cache=False, specs=["mine.toml"])
    assert cmd == "labsuite report --lang en --spec mine.toml"


def test_bad_copy_requests_are_clear_errors(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["experiments", "--copy", "guide-3.2.3-operating-pont"]) == 2
    assert "did you mean 'guide-3.2.3-operating-point'" in capsys.readouterr().err
    assert main(["report", "--spec", "nope.toml", "--no-pdf"]) == 2
    assert "does not exist" in capsys.readouterr().err
