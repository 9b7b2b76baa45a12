"""`labsuite models` / `labsuite model`: output and clean errors (no traceback)."""

from __future__ import annotations

import json

from labsuite.cli import main


def test_models_lists_both(capsys):
    assert main(["models", "--json"]) == 0
    names = [row["name"] for row in json.loads(capsys.readouterr().out)]
    assert names == ["twin-rotor", "helicopter-3dof"]


def test_model_json_has_decisions_and_operating_point(capsys):
    assert main(["model", "twin-rotor", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {d["key"] for d in data["decisions"]} >= {"friction_assignment", "offset_torque_sign",
                                                     "tail_torque_cos", "local_inertia", "coriolis_signs"}
    assert data["default_operating_point"]["x0"]["w_phi"] > 100.0
    assert next(p for p in data["parameters"] if p["name"] == "L_a_phi")["unit"] == "H"


def test_model_text_and_variant(capsys):
    assert main(["model", "helicopter-3dof", "--variant", "outputs=eps-phi"]) == 0
    out = capsys.readouterr().out
    assert "selected: eps-phi" in out


def test_user_errors_are_messages_not_tracebacks(capsys):
    assert main(["model", "twin-rotr"]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'twin-rotor'" in err and "Traceback" not in err
    assert main(["model", "twin-rotor", "--set", "m_e=-1", "--set", "g=nan"]) == 2
    assert "2 problems" in capsys.readouterr().err
    assert main(["model", "twin-rotor", "--set", "oops"]) == 2
    assert "expected NAME=VALUE" in capsys.readouterr().err


def test_decisions_doc_is_in_sync_with_the_models():
    from pathlib import Path

    from labsuite.models.docs import decisions_markdown

    doc = Path(__file__).resolve().parents[2] / "docs" / "decisions.md"
    assert doc.read_text(encoding="utf-8").strip() == decisions_markdown().strip(), (
        "docs/decisions.md is stale: run `labsuite decisions > docs/decisions.md`")
