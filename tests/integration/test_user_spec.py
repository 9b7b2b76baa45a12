"""The student workflow: copy a shipped spec, edit it, run it again (alone and inside the report)."""

from __future__ import annotations

import json

import pytest

from labsuite.cli import main
from labsuite.report.build import write_report
from labsuite.report.commands import collect_results, reproduce_command

NAME = "guide-3.2.3-operating-point"


def test_copy_edit_and_use_a_spec_in_the_report(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["experiments", "--copy", NAME, "--to", "mine.toml"]) == 0
    assert f"experiment '{NAME}--mine', based on '{NAME}'" in capsys.readouterr().out
    text = (tmp_path / "mine.toml").read_text(encoding="utf-8")
    assert "phi0_rad = 0.0" in text
    (tmp_path / "mine.toml").write_text(text.replace("phi0_rad = 0.0", "phi0_rad = 0.3"), encoding="utf-8")
    assert main(["experiments", "--copy", NAME, "--to", "mine.toml"]) == 2  # never overwrites
    assert "exists already" in capsys.readouterr().err
    shipped = collect_results([NAME], cache_dir=tmp_path / "cache", workers=1)[NAME]
    edited = collect_results([NAME], cache_dir=tmp_path / "cache", workers=1, spec_files=[tmp_path / "mine.toml"])
    assert shipped.numbers["x0.phi_rad"] == 0.0
    # the copy replaces the shipped experiment under its own name, in the same section of the report
    assert list(edited) == [f"{NAME}--mine"]
    mine = edited[f"{NAME}--mine"]
    assert mine.section == shipped.section and mine.meta["user_spec"] == {"file": str(tmp_path / "mine.toml"),
                                                                          "based_on": NAME}
    assert mine.numbers["x0.phi_rad"] == pytest.approx(0.3, abs=1e-15)  # the edited value, exactly
    assert mine.numbers["x0.w_phi_rad_s"] != shipped.numbers["x0.w_phi_rad_s"]
    assert mine.meta["cache_key"] != shipped.meta["cache_key"]
    cmd = reproduce_command(lang="en", only=None, out=None, no_cache=False, specs=["mine.toml"])
    assert cmd == "labsuite report --lang en --spec mine.toml"


def test_bad_copy_requests_are_clear_errors(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["experiments", "--copy", "guide-3.2.3-operating-pont"]) == 2
    assert "did you mean 'guide-3.2.3-operating-point'" in capsys.readouterr().err
    assert main(["report", "--spec", "nope.toml", "--no-pdf"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_a_copied_spec_never_overwrites_the_official_results(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    out, cache = tmp_path / "o", tmp_path / "c"
    assert main(["run", NAME, "--out", str(out), "--cache-dir", str(cache)]) == 0
    official = (out / NAME / "result.json").read_bytes()
    assert main(["experiments", "--copy", NAME, "--to", "my-op.toml"]) == 0
    p = tmp_path / "my-op.toml"
    p.write_text(p.read_text(encoding="utf-8").replace("phi0_rad = 0.0", "phi0_rad = 0.1"), encoding="utf-8")
    capsys.readouterr()
    assert main(["run", "--spec", str(p), "--out", str(out), "--cache-dir", str(cache)]) == 0
    assert f"{NAME}--my-op [" in capsys.readouterr().out
    assert (out / NAME / "result.json").read_bytes() == official, "the official result is untouched"
    assert (out / f"{NAME}--my-op" / "result.json").exists()
    # An older copy that kept the shipped name gets its own name too (from its file name).
    old = tmp_path / "old-copy.toml"
    old.write_text(p.read_text(encoding="utf-8").replace(f'name = "{NAME}--my-op"', f'name = "{NAME}"'),
                   encoding="utf-8")
    assert main(["run", "--spec", str(old), "--out", str(out), "--cache-dir", str(cache)]) == 0
    assert (out / NAME / "result.json").read_bytes() == official
    assert (out / f"{NAME}--old-copy" / "result.json").exists()


def test_the_report_says_which_specs_were_the_students(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["experiments", "--copy", NAME, "--to", "mine.toml"]) == 0
    results = collect_results([NAME], cache_dir=tmp_path / "c", workers=1, spec_files=["mine.toml"])
    for lang, words in (("en", "experiment guide-3.2.3-operating-point--mine, in place of"),
                        ("es", "experimento guide-3.2.3-operating-point--mine, en lugar de")):
        files = write_report(results, tmp_path / f"rep-{lang}", lang=lang, pdf=False)
        html = files.html.read_text(encoding="utf-8")
        assert f"mine.toml: {words} {NAME}" in html
        assert not files.missing_keys
        data = json.loads(files.results.read_text(encoding="utf-8"))
        assert data["student_specs"] == [{"name": f"{NAME}--mine", "file": "mine.toml", "based_on": NAME}]
        if lang == "en":  # placed where the shipped experiment is
            base = write_report(collect_results([NAME], cache_dir=tmp_path / "c", workers=1), tmp_path / "base",
                                lang=lang, pdf=False)
            ref = json.loads(base.results.read_text(encoding="utf-8"))["experiments"][NAME]["report"]
            assert data["experiments"][f"{NAME}--mine"]["report"]["section_number"] == ref["section_number"]
            assert "class=\"student-specs\"" in html and "class=\"student-specs\"" not in base.html.read_text()
