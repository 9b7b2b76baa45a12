"""write_report: files, results.json, atomicity."""

from __future__ import annotations

import json
import os
import sys

import pytest

import labsuite.report.build as build
from labsuite.errors import InputError
from labsuite.report.build import RESULTS_SCHEMA, write_report


@pytest.fixture
def with_test_keys(monkeypatch, catalog_with_test_keys):
    monkeypatch.setattr(build, "load_catalog", lambda lang: catalog_with_test_keys(lang))


def test_files_and_results_json(tmp_path, results, with_test_keys):
    files = write_report(results, tmp_path / "rep", lang="en", command="labsuite report --lang en", pdf=False,
                         png=True, generated_utc="2026-01-01T00:00:00Z")
    names = sorted(p.relative_to(files.directory).as_posix() for p in files.directory.rglob("*") if p.is_file())
    assert names == [".labsuite-output.json", "figures/lqr-sweep/cost.png", "figures/lqr-sweep/cost.svg",
                     "figures/lqr-sweep/step.png", "figures/lqr-sweep/step.svg", "figures/rig-steps/map.png",
                     "figures/rig-steps/map.svg", "report.html", "results.json"]
    data = json.loads(files.results.read_text(encoding="utf-8"))
    assert data["schema"] == RESULTS_SCHEMA and data["lang"] == "en"
    assert data["command"] == "labsuite report --lang en"
    lqr = data["experiments"]["lqr-sweep"]
    assert lqr["numbers"] == {"J.Q1R1": 12.5, "J.Q2R1": 1.5e-7}  # every number, unchanged
    assert lqr["report"]["figures"] == {"step": 1, "cost": 2} and lqr["report"]["section_number"] == "3.1"
    assert data["experiments"]["kalman"]["status"] == "failed"
    assert data["missing_message_keys"] == ["test.finding.not_in_catalog"]
    assert data["models"]["twin-rotor"]["parameters"]["L_a_phi"] == {"value": 0.00086, "unit": "H"}
    assert data["paper_reference"]["results"]["mu"] == 0.49
    assert [f["file"] for f in data["figures"]] == ["figures/lqr-sweep/step.svg", "figures/lqr-sweep/cost.svg",
                                                    "figures/rig-steps/map.svg"]
    assert files.failed == ("kalman",) and files.missing_keys == ("test.finding.not_in_catalog",)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "no temporary directory left"


@pytest.mark.parametrize("where", ["in the caller", "in the background renderer"])
def test_a_crash_leaves_the_previous_report_untouched(tmp_path, results, with_test_keys, monkeypatch, where,
                                                      optional_import):
    target = tmp_path / "rep"
    write_report(results, target, lang="en", pdf=False)
    before = {p.name: p.read_bytes() for p in target.iterdir() if p.is_file()}

    def boom(*args, **kwargs):
        raise RuntimeError("disk full while writing the PDF")

    if where == "in the caller":
        monkeypatch.setattr("labsuite.report.pdf.start_html_to_pdf", lambda *a, **k: None)
        monkeypatch.setattr("labsuite.report.pdf.html_to_pdf", boom)
    else:  # the forked child that lays the PDF out while the figures are drawn fails (Linux)
        optional_import("weasyprint", needs="pip install weasyprint and the Pango libraries")
        if not (hasattr(os, "fork") and sys.platform.startswith("linux")):
            pytest.skip("the background renderer is forked on Linux only")
        monkeypatch.setattr("labsuite.report.pdf._can_fork", lambda: True)  # other tests' threads may linger
        monkeypatch.setattr("labsuite.report.pdf._render", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        write_report(results, target, lang="es", pdf=True)
    after = {p.name: p.read_bytes() for p in target.iterdir() if p.is_file()}
    assert after == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"], "temporary directory removed"


def test_a_crash_leaves_no_half_written_new_report(tmp_path, results, with_test_keys, monkeypatch):
    monkeypatch.setattr("labsuite.report.pdf.start_html_to_pdf", lambda *a, **k: None)
    monkeypatch.setattr("labsuite.report.pdf.html_to_pdf",
                        lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        write_report(results, tmp_path / "rep", lang="en", pdf=True)
    assert list(tmp_path.iterdir()) == []


def test_figure_cache_is_used(tmp_path, results, with_test_keys, monkeypatch):
    cache = tmp_path / "figcache"
    write_report(results, tmp_path / "a", lang="en", pdf=False, figure_cache=cache)
    assert len(list(cache.glob("*.svg"))) == 3

    def no_render(*args, **kwargs):
        raise AssertionError("figure re-rendered although cached")

    monkeypatch.setattr("labsuite.report.figures.render_formats", no_render)
    files = write_report(results, tmp_path / "b", lang="en", pdf=False, figure_cache=cache)
    assert (files.directory / "figures/rig-steps/map.svg").read_bytes() == (
        tmp_path / "a/figures/rig-steps/map.svg").read_bytes()


def test_a_users_folder_is_never_replaced(tmp_path, results, with_test_keys):
    precious = tmp_path / "precious"
    (precious / "sub").mkdir(parents=True)
    (precious / "thesis.tex").write_text("\\chapter{years of work}")
    (precious / "sub" / "data.csv").write_text("t,x\n0,1\n")
    with pytest.raises(InputError, match=r"precious'.*not empty.*not a previous labsuite output"):
        write_report(results, precious, lang="en", pdf=False)
    assert (precious / "thesis.tex").read_text() == "\\chapter{years of work}"
    assert (precious / "sub" / "data.csv").read_text() == "t,x\n0,1\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["precious"]
    afile = tmp_path / "afile"
    afile.write_text("mine")
    with pytest.raises(InputError, match="is an existing file"):
        write_report(results, afile, lang="en", pdf=False)
    assert afile.read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["afile", "precious"]


def test_replacing_a_report_removes_only_its_own_files(tmp_path, results, with_test_keys):
    target = tmp_path / "rep"
    write_report(results, target, lang="en", pdf=False, png=True)
    (target / "my-notes.md").write_text("notes of mine")
    (target / "figures" / "lqr-sweep" / "annotated.svg").write_text("<svg/>")
    files = write_report(results, target, lang="en", pdf=False, png=False)  # no PNG this time
    assert not list(target.rglob("*.png")), "the previous report's PNG files (listed in its manifest) removed"
    assert (target / "my-notes.md").read_text() == "notes of mine"
    assert (target / "figures" / "lqr-sweep" / "annotated.svg").read_text() == "<svg/>"
    assert files.output.kept == ("figures/lqr-sweep/annotated.svg", "my-notes.md")
    assert len(files.output.removed) == 3


needs_background = pytest.mark.skipif(not (hasattr(os, "fork") and sys.platform.startswith("linux")),
                                      reason="the PDF is laid out while the figures are drawn on Linux only")


@needs_background
def test_the_pdf_laid_out_while_the_figures_are_drawn_is_the_pdf_of_the_final_html(tmp_path, results,
                                                                                    with_test_keys, monkeypatch,
                                                                                    optional_import):
    optional_import("weasyprint", needs="pip install weasyprint and the Pango libraries")
    from labsuite.report import pdf as pdf_engine

    monkeypatch.setattr(pdf_engine, "_can_fork", lambda: True)  # in the whole suite, other tests' threads linger

    started = []
    real_start = pdf_engine.start_html_to_pdf
    monkeypatch.setattr(pdf_engine, "start_html_to_pdf", lambda *a, **k: started.append(real_start(*a, **k))
                        or started[-1])
    early = write_report(results, tmp_path / "early", lang="en", pdf=True, generated_utc="2026-01-01T00:00:00Z")
    assert len(started) == 1 and started[0] is not None, "the background renderer was used"
    monkeypatch.setattr(pdf_engine, "start_html_to_pdf", lambda *a, **k: None)
    late = write_report(results, tmp_path / "late", lang="en", pdf=True, generated_utc="2026-01-01T00:00:00Z")
    assert early.pdf.read_bytes() == late.pdf.read_bytes()  # WeasyPrint is deterministic: the same bytes
    assert early.html.read_text(encoding="utf-8") == late.html.read_text(encoding="utf-8")
    assert early.pdf.read_bytes().count(b"/Subtype /Image") == 3  # the three figures, no placeholder
    assert set(early.timings_s) == {"document", "figures", "html", "files", "pdf"}


@needs_background
def test_a_figure_that_cannot_be_drawn_is_numbered_out_and_the_pdf_rendered_again(tmp_path, results,
                                                                                  with_test_keys, monkeypatch,
                                                                                  optional_import):
    optional_import("weasyprint", needs="pip install weasyprint and the Pango libraries")
    import labsuite.report.figures as F
    from labsuite.report import pdf as pdf_engine

    monkeypatch.setattr(pdf_engine, "_can_fork", lambda: True)

    real = F.figure_to_matplotlib

    def broken(spec):
        if spec.key == "step":
            raise ValueError("no data to draw")
        return real(spec)

    monkeypatch.setattr(F, "figure_to_matplotlib", broken)
    rendered = []
    real_pdf = pdf_engine.html_to_pdf
    monkeypatch.setattr(pdf_engine, "html_to_pdf", lambda html, path, **k: rendered.append(html) or
                        real_pdf(html, path, **k))
    started = []
    real_start = pdf_engine.start_html_to_pdf
    monkeypatch.setattr(pdf_engine, "start_html_to_pdf", lambda *a, **k: started.append(real_start(*a, **k))
                        or started[-1])
    files = write_report(results, tmp_path / "rep", lang="en", pdf=True)
    assert len(started) == 1 and started[0] is not None  # a layout was started with the figure in it,
    assert len(rendered) == 1  # thrown away, and the final HTML rendered
    data = json.loads(files.results.read_text(encoding="utf-8"))
    assert [f["file"] for f in data["figures"]] == ["figures/lqr-sweep/cost.svg", "figures/rig-steps/map.svg"]
    assert [f["number"] for f in data["figures"]] == [1, 2]  # numbered without it
    html_text = files.html.read_text(encoding="utf-8")
    assert "no data to draw" in html_text and "figure-error" in html_text
    assert files.pdf.read_bytes().count(b"/Subtype /Image") == 2
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "no temporary directory left"


def test_figures_are_deferred_only_when_the_pdf_needs_their_pngs(results, catalog_with_test_keys):
    """A placeholder is only ever a PNG the farm draws: without print PNGs nothing is deferred."""
    from labsuite.report.render import build_document

    doc = build_document(results, lang="en", catalog=catalog_with_test_keys("en"), defer_figures=True,
                         print_png=False, annex=False)
    assert doc.farm is None and all(f.pending is None and f.svg for f in doc.figures)
