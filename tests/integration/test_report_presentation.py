"""The report as a student hands it in (issue 12), on the real shipped experiments.

One report of every shipped experiment (run once into a temporary cache, 2 workers), in Spanish with the PDF
and in English without it. Checks: no raw CasADi text, raw LaTeX or placeholder anywhere in the HTML or the PDF
text (pdftotext); every symbolic entry of guide 3.2.4 typeset as mathematics; the annex lists every FMU and spec
used, with SHA-256 values that match the copied files (and, for the FMUs, the hashes the results recorded); the
conclusions chapter exists in both languages; the title page carries the authors and course given; and every
figure of the report passes the layout check (no overlapping or clipped text, legends inside their axes).
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from labsuite.report.mathhtml import RAW_SOURCE_PATTERNS

PDFTOTEXT = shutil.which("pdftotext")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    from labsuite.report.commands import collect_results

    return collect_results(None, cache_dir=tmp_path_factory.mktemp("cache"), workers=2)


@pytest.fixture(scope="module")
def reports(results, tmp_path_factory):
    from labsuite.report.build import write_report
    from labsuite.report.commands import report_info

    base = tmp_path_factory.mktemp("reports")
    info = report_info(authors=["Ana Pérez", "Luis Soto"], course="IEE2683 sección 2")
    return {lang: write_report(results, base / f"lab-{lang}", lang=lang, command=f"labsuite report --lang {lang}",
                               pdf=(lang == "es" and PDFTOTEXT is not None), figure_cache=base / ".figure-cache",
                               info=info, controller_cache=base / ".controller-fmu-cache")
            for lang in ("es", "en")}


def _raw_hits(text: str) -> list[str]:
    hits = []
    for pat in RAW_SOURCE_PATTERNS:
        m = re.search(pat, text)
        if m:
            hits.append(text[max(0, m.start() - 60):m.end() + 30])
    return hits


@pytest.mark.parametrize("lang", ["es", "en"])
def test_no_raw_source_or_placeholder_in_the_html(reports, lang):
    text = reports[lang].html.read_text(encoding="utf-8")
    assert not _raw_hits(text)
    assert 'class="missing-key"' not in text and not reports[lang].missing_keys


@pytest.mark.skipif(PDFTOTEXT is None, reason="pdftotext (poppler-utils) is not installed")
def test_no_raw_source_or_placeholder_in_the_pdf_text(reports, tmp_path):
    out = tmp_path / "report.txt"
    subprocess.run([PDFTOTEXT, "-layout", str(reports["es"].pdf), str(out)], check=True, timeout=120)
    text = out.read_text(encoding="utf-8", errors="replace")
    assert "Conclusiones" in text and "Autores" in text and "Ana Pérez" in text
    assert not _raw_hits(text)


@pytest.mark.skipif(PDFTOTEXT is None, reason="pdftotext (poppler-utils) is not installed")
def test_the_title_page_and_the_contents_take_one_page_each(reports):
    """A few lines of the title page or of the contents spilling over left two near-empty pages (2 and 4)."""
    def page(n: int) -> str:
        return subprocess.run([PDFTOTEXT, "-f", str(n), "-l", str(n), str(reports["es"].pdf), "-"], check=True,
                              capture_output=True, text=True, timeout=60).stdout

    body = [ln.strip() for ln in page(2).splitlines() if ln.strip()]
    assert "Índice" in body[:3], body[:5]  # page 2 opens with the contents, after the running header
    third = [ln.strip() for ln in page(3).splitlines() if ln.strip()]
    assert any(ln.endswith("Conceptos") and ln.startswith("1") for ln in third[:4]), third[:5]  # chapter 1


def test_every_symbolic_entry_of_3_2_4_is_typeset(results, reports):
    res = results["guide-3.2.4-linearization"]
    html_text = reports["en"].html.read_text(encoding="utf-8")
    for key in ("structured", "intermediates"):
        t = next(tb for tb in res.tables if tb.key == key)
        m = re.search(rf'<table[^>]*id="tab-guide-3-2-4-linearization-{key}".*?</table>', html_text, re.S)
        assert m, key
        body = m.group(0).split("<tbody>")[1]
        rows = re.findall(r"<tr>.*?</tr>", body, re.S)
        assert len(rows) == len(t.rows)
        n_math = {"structured": 2, "intermediates": 2}[key]  # (expression, at the point) / (symbol, expression)
        for row in rows:
            assert row.count('<span class="math">') == n_math, row[:300]


def test_annex_lists_every_fmu_and_spec_with_matching_hashes(results, reports):
    rep = reports["es"]
    data = json.loads(rep.results.read_text(encoding="utf-8"))
    annex = data["annex"]
    html_text = rep.html.read_text(encoding="utf-8")
    recorded = {v for r in results.values()
                for v in ((r.meta.get("cache_ingredients") or {}).get("fmu_sha256") or {}).values()}
    fmus = {a["sha256"] for a in annex if a["kind"] == "fmu"}
    assert recorded and recorded <= fmus  # every FMU an experiment simulated is in the annex
    specs = {a["used_by"][0] for a in annex if a["kind"] == "spec"}
    assert specs == set(results)
    # the controller FMUs of the chosen designs (3.2.9 LQG, 3.3.4 rig LQI, both delayed PIs), each
    # carrying its design
    from labsuite.control.export import read_controller_design

    ctrl = {a["used_by"][0]: a for a in annex if a["kind"] == "controller"}
    assert set(ctrl) == {"guide-3.2.9-lqg", "guide-3.3.4-rig-lqg", "twin-delay-pi", "paper-4.3-simulation"}
    heli = read_controller_design(rep.directory / ctrl["paper-4.3-simulation"]["file"])
    law = results["paper-4.3-simulation"].meta["delayed_pi_law"]
    # the helicopter's delayed PI carries the gains the experiment designed and simulated, bit for bit
    assert heli["K0"] == law["K0"] and heli["K1"] == law["K1"]
    dpi = read_controller_design(rep.directory / ctrl["twin-delay-pi"]["file"])
    (table,) = [t for t in results["twin-delay-pi"].tables if t.key == "K0_min_mu"]
    cols = list(table.columns[1:])
    K0 = np.asarray(dpi["K0"], dtype=float)
    names = list(dpi["state_names"]) + [f"int_{o}" for o in dpi["output_names"]]
    for row in table.rows:  # the experiment's gains, printed to 4 significant digits: rtol 5e-4 (rounding)
        k = K0[list(dpi["control_names"]).index(row[0])]
        np.testing.assert_allclose([k[names.index(c)] for c in cols], row[1:], rtol=5e-4, atol=1e-12)
    lqg = read_controller_design(rep.directory / ctrl["guide-3.2.9-lqg"]["file"])
    q_spec = results["guide-3.2.9-lqg"].meta["spec"]["params"]["Q_diag"]
    assert lqg["kind"] == "lqg" and [row[i] for i, row in enumerate(lqg["Q"])] == q_spec  # copied, not computed
    lqi = read_controller_design(rep.directory / ctrl["guide-3.3.4-rig-lqg"]["file"])
    assert lqi["kind"] == "lqi" and lqi["Qi"]
    for a in annex:
        f = rep.directory / a["file"]
        assert hashlib.sha256(f.read_bytes()).hexdigest() == a["sha256"], a["file"]
        assert a["matches"], a
        assert f'href="{a["file"]}"' in html_text and a["sha256"] in html_text


@pytest.mark.parametrize(("lang", "title"), [("es", "Conclusiones"), ("en", "Conclusions")])
def test_the_conclusions_chapter_is_computed_in_both_languages(results, reports, lang, title):
    html_text = reports[lang].html.read_text(encoding="utf-8")
    m = re.search(r'<section class="chapter chapter-conclusions".*?(?=<section class="chapter )', html_text, re.S)
    assert m and title in m.group(0)
    n_verdicts = sum(len(r.verdicts) for r in results.values())
    n_failed = sum(not v.passed for r in results.values() for v in r.verdicts)
    plain = re.sub(r"<[^>]+>", "", m.group(0))
    assert str(n_verdicts) in plain and str(n_failed) in plain
    for r in results.values():  # every experiment with a failed verdict is listed under "what did not work"
        if any(not v.passed for v in r.verdicts):
            assert f'href="#exp-{re.sub(r"[^a-zA-Z0-9]+", "-", r.name).strip("-").lower()}"' in m.group(0)


def test_title_page_carries_authors_and_course(reports):
    html_text = reports["en"].html.read_text(encoding="utf-8")
    title = html_text.split('<nav class="toc"')[0]
    assert "Ana Pérez, Luis Soto" in title and "IEE2683 sección 2" in title and "Automatic Control Laboratory" \
        not in title


@pytest.mark.parametrize("lang", ["es", "en"])
def test_every_figure_of_the_report_reads_cleanly(results, lang):
    """Each figure is checked as the report draws it (draw_png: the PDF's pixels, whose layout the SVG keeps)."""
    from labsuite.report.catalog import load_catalog
    from labsuite.report.figures import draw_png, figure_to_matplotlib, layout_problems
    from labsuite.report.render import localize_figure

    cat = load_catalog(lang)
    problems = {}
    n = 0
    for r in results.values():
        for spec in r.figures:
            n += 1
            fig = figure_to_matplotlib(localize_figure(cat, spec))
            draw_png(fig)
            p = layout_problems(fig)
            if p:
                problems[f"{r.name}:{spec.key}"] = p
    assert n >= 20 and not problems, problems
