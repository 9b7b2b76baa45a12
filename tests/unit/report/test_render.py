"""Document model and HTML: numbering, cross-references, self-containment, failures, languages."""

from __future__ import annotations

import re

import pytest

from labsuite.report.render import (
    CONCEPTS,
    build_document,
    chapter_of,
    concept_of,
    format_number,
    paper_rows,
    render_html,
)


@pytest.fixture
def doc(results, catalog_with_test_keys):
    return build_document(results, lang="en", catalog=catalog_with_test_keys("en"), command="labsuite report",
                          generated_utc="2026-01-01T00:00:00Z")


@pytest.fixture
def html_text(doc):
    return render_html(doc)


@pytest.mark.parametrize(("section", "chapter"), [
    ("guide-3.1.5", "concepts"), ("guide 3.1 item 2", "concepts"), ("guide-2.4", "model"),
    ("guide-3.2.7", "simulation"), ("guide-3.2.10", "simulation"), ("guide-3.3.1", "rig"),
    ("paper-4.4", "paper"), ("misc", "other"), ("guide-3.10", "other")])
def test_chapter_of(section, chapter):
    assert chapter_of(section) == chapter


def test_concept_of(results):
    assert concept_of(results["concept-margins"]) == "lqr_margins"  # guide-3.1.5 = the 5th concept
    assert CONCEPTS[4] == "lqr_margins"


def test_figures_and_tables_are_numbered_in_reading_order(doc):
    assert [f.number for f in doc.figures] == list(range(1, len(doc.figures) + 1))
    assert [t.number for t in doc.tables] == list(range(1, len(doc.tables) + 1))
    # lqr-sweep (simulation chapter) comes before rig-steps (rig chapter)
    assert [(f.experiment, f.key) for f in doc.figures] == [("lqr-sweep", "step"), ("lqr-sweep", "cost"),
                                                             ("rig-steps", "map")]
    ids = [f.id for f in doc.figures] + [t.id for t in doc.tables]
    assert len(ids) == len(set(ids))


def test_chapters_follow_the_guide(doc):
    assert [c.key for c in doc.chapters] == ["concepts", "model", "simulation", "rig", "paper", "conclusions",
                                            "appendix"]
    assert [c.number for c in doc.chapters] == ["1", "2", "3", "4", "5", "6", "A"]
    sim = doc.chapters[2]
    assert [e.number for e in sim.experiments] == ["3.1", "3.2"]


def test_html_is_self_contained(html_text):
    assert not re.search(r"""(src|href)\s*=\s*["'](https?:|//|file:)""", html_text)
    assert "<link" not in html_text and "@import" not in html_text
    srcs = re.findall(r'<img [^>]*src="([^"]+)"', html_text)
    assert len(srcs) == 3 and all(s.startswith("data:image/svg+xml;base64,") for s in srcs)
    assert "<script" not in html_text


def test_every_cross_reference_has_a_target(html_text):
    ids = set(re.findall(r'\sid="([^"]+)"', html_text))
    hrefs = set(re.findall(r'href="#([^"]+)"', html_text))
    assert hrefs, "the report has cross-references"
    assert hrefs <= ids, hrefs - ids
    assert len(re.findall(r'\sid="([^"]+)"', html_text)) == len(ids), "duplicate ids"


def test_concepts_are_all_defined_and_shown(html_text, doc):
    cat = doc.catalog
    for c in CONCEPTS:
        assert f'id="concept-{c}"' in html_text
        first_sentence = cat.text(f"concept.{c}.definition").split(".")[0]
        assert first_sentence.replace("'", "&#39;") in html_text
    # the concept experiment (guide-3.1.5) is shown under its concept with its finding formatted
    block = html_text.split('id="concept-lqr_margins"')[1].split('id="concept-ltr"')[0]
    assert "The phase margin is 71.2°." in block


def test_failed_experiment_is_marked_and_the_rest_renders(html_text):
    block = html_text.split('id="exp-kalman"')[1].split("</section>")[0]
    assert 'class="failure"' in block and "solver diverged at t = 3.2 s &lt;block kalman&gt;" in block
    assert "J changes by −34.2 %." in html_text  # the other experiments are complete
    title_page = html_text.split('class="title-page"')[1].split("</section>")[0]
    assert "summary-failure" in title_page and 'href="#exp-kalman"' in title_page


def test_missing_key_is_visible(html_text, doc):
    assert '<span class="missing-key" title="missing message key">test.finding.not_in_catalog' in html_text
    assert doc.catalog.missing == {"test.finding.not_in_catalog"}


def test_table_cells(doc):
    tv = next(t for t in doc.tables if t.key == "sweep")
    assert [str(h) for h in tv.header] == ["design", "J", 'settling time <span class="unit">[s]</span>', "ok"]
    assert [str(c) for c in tv.rows[1]] == ["Q2 R1", "1.5×10<sup>-7</sup>", "—", "✗"]
    assert tv.numeric == [False, True, True, False]


def test_paper_values_side_by_side(doc):
    rows = {r["key"]: r for r in paper_rows(doc.paper, doc.chapters[4].experiments)}
    assert rows["mu"]["paper"] == pytest.approx(0.49, abs=0) and rows["mu"]["ours"] == 0.4871
    assert rows["mu"]["source"] == "paper-lmi: lmi.mu"
    assert rows["T_s"]["ours"] == 30.2
    assert rows["sigma"]["ours"] is None


@pytest.mark.parametrize("lang", ["es", "en"])
def test_both_languages_render_the_frame_completely(results, catalog_with_test_keys, lang):
    cat = catalog_with_test_keys(lang)
    html_text = render_html(build_document(results, lang=lang, catalog=cat, generated_utc="x"))
    assert f'<html lang="{lang}">' in html_text
    assert cat.missing == {"test.finding.not_in_catalog"}  # only the fixture's deliberately absent key
    assert ("Índice" in html_text) == (lang == "es") and ("Contents" in html_text) == (lang == "en")


@pytest.mark.parametrize(("value", "text"), [
    (None, "—"), (True, "✓"), (3, "3"), (0.0, "0"), (1234.5678, "1235"), (-0.5, "−0.5"),
    (2.5e-7, "2.5×10<sup>-7</sup>"), (float("nan"), "—"), (float("inf"), "∞"), ("a<b", "a&lt;b"),
    ({"re": -1.0, "im": -2.0}, "−1 − 2j"), ((1, 2.5), "1, 2.5")])
def test_format_number(value, text):
    assert str(format_number(value)) == text


def test_tables_are_numbered_in_reading_order_across_chapters(html_text):
    numbers = [int(n) for n in re.findall(r'<caption><span class="label">Table (\d+)\.</span>', html_text)]
    assert numbers == list(range(1, len(numbers) + 1)), numbers
    figures = [int(n) for n in re.findall(r'<figcaption><span class="label">Figure (\d+)\.</span>', html_text)]
    assert figures == list(range(1, len(figures) + 1)), figures


def test_paper_rows_prefer_the_exact_key():
    from types import SimpleNamespace

    exps = [SimpleNamespace(name="a", status="ok", numbers={"design.mu": 5.9, "mu": 0.496}),
            SimpleNamespace(name="b", status="failed", numbers={"T_s": 1.0}),
            SimpleNamespace(name="c", status="ok", numbers={"x.T_s": 20.0})]
    rows = {r["key"]: r for r in paper_rows({"results": {"mu": 0.49, "T_s": 31.11, "q1": 4.0}}, exps)}
    assert (rows["mu"]["ours"], rows["mu"]["source"]) == (0.496, "a: mu")
    assert (rows["T_s"]["ours"], rows["T_s"]["source"]) == (20.0, "c: x.T_s")  # failed experiments are skipped
    assert rows["q1"]["ours"] is None and rows["q1"]["source"] == ""


def test_a_general_concepts_experiment_is_distributed_to_the_concepts(catalog_with_test_keys):
    import numpy as np

    from labsuite.experiments.results import ExperimentResult, FigureSpec, Finding, Line, Panel, Table

    fig = FigureSpec(key="rd", caption_key="fig.concepts.return_difference",
                     panels=(Panel(lines=(Line(np.arange(3.0), np.ones(3), "σ"),), xlabel="ω [rad/s]"),))
    res = ExperimentResult(
        name="guide-3.1-concepts", title_key="exp.guide_3_1.title", section="guide 3.1",
        findings=(Finding("concepts.detectable", {"n_unobservable": 2}), Finding("concepts.ltr_limit",
                                                                               {"q": 1e6, "error": "x"}),
                  Finding("other.key", {})),
        tables=(Table(key="m", caption_key="tab.concepts.lqr_margins", columns=("a",), rows=((1.0,),)),),
        figures=(fig,))
    cat = catalog_with_test_keys("en")
    html_text = render_html(build_document({res.name: res}, lang="en", catalog=cat, generated_utc="x"))
    def block(c, nxt):
        return html_text.split(f'id="concept-{c}"')[1].split(f'id="concept-{nxt}"')[0]

    assert "2 unobservable modes" in block("detectable", "kalman_decomposition")
    margins = block("lqr_margins", "ltr")
    assert "Table 1." in margins and "Figure 1." in margins
    assert "q = 1e+06 was refused" in html_text.split('id="concept-ltr"')[1]
    assert "No experiment result illustrates" in block("stabilizable", "detectable")
    assert 'class="missing-key" title="missing message key">other.key' in html_text.split("concept-other-")[1]


def test_a_figure_that_cannot_be_drawn_is_reported_in_place(catalog_with_test_keys, caplog):
    import numpy as np

    from labsuite.experiments.results import ExperimentResult, FigureSpec, Line, Panel

    bad = FigureSpec(key="bad", caption_key="test.fig.cost",
                     panels=(Panel(lines=(Line(np.zeros(3), np.zeros(4), "a"),)),))
    res = ExperimentResult(name="lqr-sweep", title_key="test.title.lqr", section="guide-3.2.7", figures=(bad,))
    doc = build_document({res.name: res}, lang="en", catalog=catalog_with_test_keys("en"), generated_utc="x")
    assert doc.figures == []
    html_text = render_html(doc)
    assert 'class="figure-error">bad: InputError' in html_text and "expected equal 1-D shapes" in html_text
    assert "could not be drawn" in caplog.text


def test_only_key_like_at_strings_are_message_keys(catalog_with_test_keys):
    from labsuite.experiments.results import ExperimentResult, Table

    t = Table(key="e", caption_key="test.tab.sweep", columns=("@test.col.settling", "expr"),
              rows=(("@test.col.settling", "@1=(L_t*F_theta), (@1+2)"),))
    res = ExperimentResult(name="x", title_key="test.title.lqr", section="guide-3.2.4", tables=(t,))
    cat = catalog_with_test_keys("en")
    tv = next(t for t in build_document({"x": res}, lang="en", catalog=cat, generated_utc="x").tables if t.key == "e")
    assert str(tv.header[0]) == "settling time" and str(tv.rows[0][0]) == "settling time"
    assert str(tv.rows[0][1]) == "@1=(L_t*F_theta), (@1+2)"  # CasADi's shared subexpressions stay as they are
    assert not cat.missing


def test_latex_columns_are_typeset_and_their_raw_siblings_hidden(catalog_with_test_keys):
    from labsuite.experiments.results import ExperimentResult, Table

    raw = "((m_tr*sq(L_t))+(m_ts*sq(L_t)))+(m_t*sq(L_t/2))/12"
    t = Table(key="e", caption_key="test.tab.sweep", columns=("name", "expression", "latex", "value", "note"),
              rows=(("I_yy", raw, r"\frac{m_{tr} L_t^2}{12}", 0.06142, "x" * 50),), units=("", "", "", "kg.m2", ""))
    res = ExperimentResult(name="x", title_key="test.title.lqr", section="guide-3.2.4", tables=(t,))
    doc = build_document({"x": res}, lang="en", catalog=catalog_with_test_keys("en"), generated_utc="x")
    tv = next(tb for tb in doc.tables if tb.key == "e")
    # the LaTeX column takes the raw column's place and header; the CasADi text is not shown
    assert [str(h) for h in tv.header] == ["name", "expression", 'value <span class="unit">[kg·m2]</span>', "note"]
    cell = str(tv.rows[0][1])
    assert cell.startswith('<span class="math">') and 'class="m-frac"' in cell and "\\" not in cell
    assert "sq(" not in "".join(str(c) for c in tv.rows[0])
    assert str(tv.rows[0][3]) == f'<span class="expr">{"x" * 50}</span>'  # long prose stays code
    assert tv.numeric == [False, False, True, False] and tv.math == [False, True, False, False]


def test_column_widths_follow_the_content():
    from labsuite.report.render import column_widths

    w = column_widths(["name", "value", "description"], [["J_m_phi", "1.272e-4", "inertia " * 10]] * 3,
                      [False, True, False])
    assert sum(w) == pytest.approx(100.0, abs=0.05)  # percentages, rounded to 0.01 each
    assert w[2] > w[1] > 0 and w[2] > w[0]
    assert column_widths([], []) == []


def test_verbatim_english_labels_are_translated_through_text_entries(catalog_with_test_keys):
    from labsuite.experiments.results import ExperimentResult, Table

    descr = "elevation (pitch) angle, positive lifts the main rotor"
    t = Table(key="e", caption_key="test.tab.sweep", columns=("name", "description", "latex at the point"),
              rows=(("phi", descr, r"\phi"), ("psi", "not in the catalog", "x")))
    res = ExperimentResult(name="x", title_key="test.title.lqr", section="guide-3.2.4", tables=(t,))
    es = catalog_with_test_keys("es")
    tv = next(tb for tb in build_document({"x": res}, lang="es", catalog=es, generated_utc="x").tables
              if tb.key == "e")
    assert [str(h) for h in tv.header][:2] == [es.messages["text.name"], es.messages["text.description"]]
    assert str(tv.rows[0][1]) == es.messages[f"text.{descr}"]  # translated prose is plain text, not code
    assert str(tv.rows[1][1]) == "not in the catalog"  # no entry: the label itself
    en = catalog_with_test_keys("en")
    tv = next(tb for tb in build_document({"x": res}, lang="en", catalog=en, generated_utc="x").tables
              if tb.key == "e")
    assert str(tv.header[1]) == "description" and descr in str(tv.rows[0][1])


@pytest.mark.parametrize(("lang", "section", "text"), [
    ("es", "guide 3.2 item 1", "guía 3.2, ítem 1"), ("es", "paper 4 item 2", "artículo 4, ítem 2"),
    ("es", "guide 3.1", "guía 3.1"), ("en", "guide 3.3 item 8", "guide 3.3, item 8"),
    ("es", "bonus section", "bonus section")])
def test_section_labels_are_translated(lang, section, text):
    from labsuite.report.catalog import load_catalog
    from labsuite.report.render import section_label

    assert section_label(load_catalog(lang), section) == text


def test_figure_labels_are_localized(results):
    from labsuite.report.catalog import load_catalog
    from labsuite.report.render import localize_figure

    es = load_catalog("es")
    spec = next(s for r in results.values() for s in r.figures)
    out = localize_figure(es, spec)
    assert out.panels[0].ylabel == es.messages["text.angle [rad]"]  # the fixture's "angle [rad]"
    assert out.panels[0].xlabel == "t [s]"  # no entry: unchanged
    assert localize_figure(load_catalog("en"), spec) == spec


@pytest.mark.parametrize("lang", ["en", "es"])
def test_criteria_table_and_cut_short_runs_from_the_verdicts(results, catalog_with_test_keys, lang):
    from dataclasses import replace

    from labsuite.experiments.verdicts import Verdict

    crit = {"completes": {"op": ">=", "threshold": 0.999, "unit": "1",
                          "description": "fraction of the planned horizon simulated before any divergence bound "
                                         "stopped the run"},
            "regulates": {"op": "<=", "threshold": 0.01, "unit": "rad", "description": "max |e| (test)"}}
    verdicts = (Verdict("a.completes", "completes", 0.25, ">=", 0.999, "1", False),
                Verdict("b.completes", "completes", 1.0, ">=", 0.999, "1", True),
                Verdict("a.regulates", "regulates", 0.004, "<=", 0.01, "rad", True))
    res = dict(results)
    res["lqr-sweep"] = replace(res["lqr-sweep"], verdicts=verdicts,
                               meta=dict(res["lqr-sweep"].meta) | {"spec": {"criteria": crit}})
    cat = catalog_with_test_keys(lang)
    doc = build_document(res, lang=lang, catalog=cat, generated_utc="x")
    ev = doc.experiments["lqr-sweep"]
    tab = next(t for t in ev.tables if t.caption_key == "criteria.caption")
    assert tab is ev.tables[-1] and len(tab.rows) == 3 and tab in doc.tables  # numbered with the others
    # values keep their units (no-break spaces); keys wrap only between their parts (<wbr>)
    cells = [[str(c).replace("\xa0", " ").replace("<wbr>", "") for c in r] for r in tab.rows]
    assert "a.completes" in cells[0][0] and "0.25" in cells[0][2] and "≥ 0.999" in cells[0][3]
    assert cat.text("criteria.fail") in cells[0][4] and cat.text("criteria.pass") in cells[1][4]
    assert "4 ×10" not in cells[2][2] and "0.004 rad" in cells[2][2] and "≤ 0.01 rad" in cells[2][3]
    # the description is given once per criterion (translated through text.<description> in Spanish)
    desc = cat.messages.get("text." + crit["completes"]["description"], crit["completes"]["description"])
    assert desc in cells[0][1] and desc not in cells[1][1]
    assert [(e.name, k) for e, k, _ in doc.cut_short] == [("lqr-sweep", "a.completes")]
    html_text = render_html(doc)
    assert cat.text("report.cut_short_count", {"n": 1}) in html_text
    assert 'href="#exp-lqr-sweep"' in html_text and "a.completes" in html_text


def test_criteria_rows_group_passing_verdicts_and_keep_failures(catalog_with_test_keys):
    from labsuite.experiments.results import ExperimentResult
    from labsuite.experiments.verdicts import Verdict
    from labsuite.report.render import CRITERIA_GROUP_MIN, criteria_rows

    n = CRITERIA_GROUP_MIN + 1
    vs = tuple(Verdict(f"d{i}.regulates", "regulates", 0.001 * (i + 1), "<=", 0.01, "rad", True) for i in range(n))
    vs += (Verdict("bad.regulates", "regulates", 0.5, "<=", 0.01, "rad", False),)
    res = ExperimentResult(name="x", title_key="t", section="guide 3.2 item 7", verdicts=vs,
                           meta={"spec": {"criteria": {"regulates": {"description": "max |e| (test)"}}}})
    raw = criteria_rows(catalog_with_test_keys("en"), res)
    assert "d0.<wbr>regulates" in str(raw[0][0]) and "bad.<wbr>regulates" in str(raw[1][0])
    rows = [[str(c).replace("\u00a0", " ").replace("<wbr>", "") for c in r]
            for r in raw]  # values keep their unit: no-break spaces; keys may wrap between their parts
    assert len(rows) == 2  # the passing ones in one row, the failure on its own
    assert f"{n} verdicts: d0.regulates … d{n - 1}.regulates" in rows[0][0] and "0.001 … 0.005 rad" in rows[0][2]
    assert f"({n})" in rows[0][4] and "bad.regulates" in rows[1][0] and "not met" in rows[1][4]
    assert "max |e| (test)" in rows[0][1] and "max |e|" not in rows[1][1]


def test_verdict_keys_wrap_between_their_parts_only():
    from markupsafe import Markup

    from labsuite.report.render import _key_breaks

    assert str(_key_breaks(Markup.escape("q0.1_r0.1.completes"))) == "q0.1_<wbr>r0.1.<wbr>completes"
    assert str(_key_breaks(Markup.escape("a<b>.c"))) == "a&lt;b&gt;.<wbr>c"  # escaped first, never raw HTML
