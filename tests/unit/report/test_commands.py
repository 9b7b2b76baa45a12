"""`labsuite report` argument handling (the pipeline itself is in tests/integration)."""

from __future__ import annotations

from pathlib import Path

import pytest

from labsuite.cli import build_parser
from labsuite.report.commands import default_out_dir, reproduce_command


def test_parser_options():
    args = build_parser().parse_args(["report", "--lang", "en", "--only", "a", "b", "--no-cache", "--out", "d"])
    assert (args.lang, args.only, args.no_cache, args.out) == ("en", ["a", "b"], True, "d")
    args = build_parser().parse_args(["report"])
    assert (args.lang, args.only, args.no_cache, args.no_pdf) == ("es", None, False, False)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["report", "--lang", "fr"])


def test_default_out_dir():
    assert default_out_dir("es", None) == Path("reports") / "lab-es"
    assert default_out_dir("en", ["guide-3.2.7-lqr-sweep", "x y"]) == Path("reports") / "guide-3.2.7-lqr-sweep+x_y-en"


def test_reproduce_command_round_trips_through_the_parser():
    cmd = reproduce_command(lang="en", only=["guide-3.2.7-lqr-sweep"], out="my dir", no_cache=True)
    assert cmd == "labsuite report --lang en --only guide-3.2.7-lqr-sweep --out 'my dir' --no-cache"
    import shlex

    args = build_parser().parse_args(shlex.split(cmd)[1:])
    assert (args.lang, args.only, args.out, args.no_cache) == ("en", ["guide-3.2.7-lqr-sweep"], "my dir", True)


def test_report_out_is_checked_before_anything_runs(tmp_path, monkeypatch, capsys):
    from labsuite.cli import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "thesis.tex").write_text("mine")
    (tmp_path / "afile").write_text("mine too")

    def no_run(*args, **kwargs):
        raise AssertionError("experiments ran although --out is refused")

    monkeypatch.setattr("labsuite.report.commands.collect_results", no_run)
    assert main(["report", "--out", ".", "--no-pdf"]) == 2
    assert "--out '.': the directory is not empty" in capsys.readouterr().err
    assert main(["report", "--out", "afile", "--no-pdf"]) == 2
    assert "--out 'afile': is an existing file" in capsys.readouterr().err
    assert main(["report", "--out", "afile/rep", "--no-pdf"]) == 2
    assert "is a regular file, not a directory" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "thesis.tex"]
    assert (tmp_path / "afile").read_text() == "mine too"


def test_failed_experiments_print_their_reason_on_the_terminal(tmp_path, monkeypatch, capsys):
    """`report --spec` with a bad design: the reason is on the terminal, not only in the report (issue 16)."""
    from types import SimpleNamespace

    import labsuite.report.build as build
    import labsuite.report.commands as commands
    from labsuite.cli import main
    from labsuite.experiments.results import ExperimentResult

    error = "DesignError: lqr: no stabilizing Riccati solution: give them a positive weight"
    bad = ExperimentResult(name="guide-3.2.9-lqg", title_key="k", section="s", status="failed", error=error)

    def fake_collect(names, *, progress=None, **kw):
        progress(1, 1, SimpleNamespace(result=bad, cached=False, wall_time_s=0.1))
        return {bad.name: bad}

    def fake_write(results, out, **kw):
        return SimpleNamespace(directory=Path(out), html=Path(out) / "report.html", pdf=None,
                               results=Path(out) / "results.json", figures=(), missing_keys=(),
                               failed=tuple(n for n, r in results.items() if r.status != "ok"), output=None)

    monkeypatch.setattr(commands, "collect_results", fake_collect)
    monkeypatch.setattr(build, "write_report", fake_write)
    assert main(["report", "--no-pdf", "--out", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err
    assert f"[1/1] guide-3.2.9-lqg: FAILED 0.1 s\n      error: {error}" in err
    assert f"1 experiment(s) failed (marked in the report, with the reason):\n  guide-3.2.9-lqg: {error}" in err
