"""`labsuite report` end to end on real (fast) experiments: files, exit status, no missing message keys.

The real experiments' keys are checked against the catalogs here (the unit test checks the documented
list); the selection is small so the test stays fast, the whole set is covered by docs/findings_keys.md.
"""

from __future__ import annotations

import json

import pytest

from labsuite.cli import main
from labsuite.experiments.registry import spec_names

FAST = ("guide-3.1-concepts", "guide-3.2.1-state-space", "guide-3.2.3-operating-point", "paper-4.1-model")


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    missing = [n for n in FAST if n not in spec_names()]
    if missing:
        pytest.fail(f"the shipped experiments no longer include {missing}; update FAST")
    tmp = tmp_path_factory.mktemp("pipeline")
    out = tmp / "lab-en"
    status = main(["report", "--lang", "en", "--only", *FAST, "--out", str(out), "--cache-dir", str(tmp / "cache"),
                   "--jobs", "1", "--quiet", "--no-pdf"])
    return status, out, tmp


def test_report_is_written_with_every_key_translated(report_dir):
    status, out, _ = report_dir
    assert status == 0
    data = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert sorted(data["experiments"]) == sorted(FAST)
    assert data["missing_message_keys"] == []
    assert all(e["status"] == "ok" for e in data["experiments"].values())
    assert data["command"].startswith("labsuite report --lang en --only guide-3.1-concepts")
    html = (out / "report.html").read_text(encoding="utf-8")
    assert 'class="missing-key"' not in html
    # the concepts experiment's findings are shown under their concepts
    block = html.split('id="concept-stabilizable"')[1].split('id="concept-detectable"')[0]
    assert "stabilizable" in block and "<li>" in block


def test_second_run_reuses_the_caches_and_is_identical_but_for_the_timestamp(report_dir):
    status, out, tmp = report_dir
    first = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert main(["report", "--lang", "en", "--only", *FAST, "--out", str(out), "--cache-dir", str(tmp / "cache"),
                 "--jobs", "1", "--quiet", "--no-pdf"]) == 0
    second = json.loads((out / "results.json").read_text(encoding="utf-8"))
    for d in (first, second):
        d.pop("generated_utc")
        for e in d["experiments"].values():
            e["meta"].pop("wall_time_s", None)
            e["meta"].pop("cached", None)
    assert {k: v["numbers"] for k, v in first["experiments"].items()} == {
        k: v["numbers"] for k, v in second["experiments"].items()}
    assert list((out.parent / ".figure-cache").glob("*.svg")), "figures cached next to the reports"


def test_unknown_experiment_is_a_user_error(capsys, tmp_path):
    assert main(["report", "--only", "guide-3.2.7-lqr-swep", "nope", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "2 problems" in err and "did you mean 'guide-3.2.7-lqr-sweep'" in err
    assert not (tmp_path / "x").exists()
