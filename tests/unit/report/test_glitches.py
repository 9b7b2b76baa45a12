"""Presentation glitches of issue 12: English words in the Spanish report, numbers and headers broken in wide tables."""

from __future__ import annotations

import html
import re

import pytest

from labsuite.experiments.results import ExperimentResult, Finding, Table
from labsuite.experiments.verdicts import Verdict
from labsuite.report.catalog import load_catalog
from labsuite.report.render import TABLE_CHARS, build_document, render_html, table_fit

#: English words that leaked into the Spanish report (verdict units, criterion names in 3.3.4's sentence on the
#: failing Q scales); each must reach the reader in Spanish.
LEAKED = ("states", "modes", "regulates", "unsaturated", "completes")


def _visible_text(page: str) -> str:
    body = re.sub(r"<style.*?</style>|<code[^>]*>.*?</code>|<span class=\"verdict-group\">.*?</span>", " ", page,
                  flags=re.S)  # identifiers (verdict keys, criterion names) are code, not prose
    return html.unescape(re.sub(r"<[^>]+>", " ", body)).replace("\xa0", " ")  # no-break spaces read as spaces


def _rig_results() -> dict[str, ExperimentResult]:
    verdicts = (Verdict("design_op.ctrb.kalman_rank_full", "kalman_rank_full", 6.0, "<=", 0.0, "states", False),
                Verdict("design_op.ctrb.pbh_full", "pbh_full", 0.0, "<=", 0.0, "modes", True),
                Verdict("q3.fast", "fast", 19.2, "<=", 10.0, "s", False))
    tuned = Finding("rig.lqg_tuned", {
        "verdicts": ["q3.fast"], "q_scale": 0.3, "passes_all": True, "settling_time_s": 5.5, "ss_phi_rad": 1e-3,
        "ss_theta_rad": -1e-2, "sat_fraction": 0.0, "failing": ["Q × 3 (fast)", "Q × 10 (regulates, completes)"],
        "failing_criteria": {"Q × 3": ["fast"], "Q × 10": ["regulates", "unsaturated", "completes"]},
        "n_failing": 2, "vw_ratio_factor": 0.01, "peak_du_V": 3.2})
    wide = Table(key="tuning", caption_key="tab.rig.lqg_tuning",
                 columns=("Q scale", "J (own Q,R)", "ss error φ", "ss error θ", "σ φ", "σ θ", "t_s",
                          "saturated fraction", "regulates", "fast"),
                 rows=tuple((q, 32.77 * q, 0.001327, -0.01635, 0.009846, 0.01779, 19.17, 0.0, True, False)
                            for q in (0.3, 1.0, 3.0, 10.0)),
                 units=("1", "", "rad", "rad", "rad", "rad", "s", "1", "", ""), caption_params={"virtual": True})
    return {"guide-3.3.4-rig-lqg": ExperimentResult(
        name="guide-3.3.4-rig-lqg", title_key="exp.guide_3_3_4.title", section="guide 3.3 item 4",
        tables=(wide,), findings=(tuned,), verdicts=verdicts, meta={"seed": 334})}


@pytest.fixture(scope="module")
def spanish_page() -> str:
    doc = build_document(_rig_results(), lang="es", models=[], annex=False)
    assert not doc.catalog.missing, sorted(doc.catalog.missing)
    return render_html(doc, media="print")


def test_the_spanish_report_has_no_leaked_english_words(spanish_page):
    text = _visible_text(spanish_page)
    leaked = {w: re.findall(rf".{{0,40}}\b{w}\b.{{0,20}}", text) for w in LEAKED}
    assert not {w: m for w, m in leaked.items() if m}, leaked
    # ... and their translations are there: units after the values, criterion names in the sentence
    assert "6 estados" in text and "0 modos" in text
    assert "Q × 10 (regula, sin saturación, termina)" in text and "Q × 3 (rápido)" in text


def test_every_message_the_rig_sentence_needs_is_in_both_catalogs():
    for lang in ("es", "en"):
        cat = load_catalog(lang)
        for c in ("regulates", "fast", "unsaturated", "completes"):
            assert f"criterion.{c}" in cat.messages, (lang, c)
    assert "{failing_criteria:@criterion}" in load_catalog("en").messages["rig.lqg_tuned"]


def test_numbers_in_tables_never_wrap(spanish_page):
    # every cell of a numeric column carries the class that the stylesheet keeps on one line
    cells = re.findall(r"<td([^>]*)>(−?[0-9][0-9.]*(?:×10<sup>−?\d+</sup>)?)</td>", spanish_page)
    assert cells and all('class="numeric"' in attrs for attrs, _ in cells), [c for c in cells if "numeric" not in c[0]]
    css = re.search(r"<style>(.*?)</style>", spanish_page, re.S).group(1)
    assert re.search(r"table\.data-table td\.numeric\s*\{[^}]*white-space:\s*nowrap", css)


def test_a_wide_table_gets_a_smaller_font_and_its_numbers_their_full_width(spanish_page):
    m = re.search(r'<table class="data-table ([a-z]+)[^"]*" id="tab-guide-3-3-4-rig-lqg-tuning"', spanish_page)
    assert m and m.group(1) in ("compact", "dense"), "the ten-column tuning table is set smaller"
    header = ["escala de Q", "J (Q,R propios)", "error ee φ [rad]", "error ee θ [rad]", "σ φ [rad]", "σ θ [rad]",
              "t_s [s]", "fracción saturada [1]", "regula", "rápido"]
    rows = [["0.3", "32.77", "0.001327", "−0.01635", "0.009846", "0.01779", "19.17", "0", "✓", "✗"]] * 4
    numeric = [True] * 8 + [False, False]
    widths, font = table_fit(header, rows, numeric)
    assert font in ("compact", "dense")
    factor = {"compact": 0.85 / 0.8, "dense": 0.85 / 0.7}[font]
    # room of each column in characters of table text (TABLE_CHARS plus the padding of every column, at the
    # smaller font): every number fits on one line in its column
    room = [w / 100.0 * (TABLE_CHARS + 3.0 * len(header)) * factor for w in widths]
    for j in range(8):
        need = max(len(r[j]) for r in rows)
        assert room[j] >= need + 1.0, (header[j], room[j], need)


def test_a_table_that_fits_keeps_the_normal_size():
    widths, font = table_fit(["name", "value"], [["J", "1.5"]] * 3, [False, True])
    assert font == "" and sum(widths) == pytest.approx(100.0, abs=0.05)  # rounded to 0.01 % per column


@pytest.mark.parametrize(("lang", "one", "many", "caption"),
                         [("es", "1 estado", "2 estados", "1 veredicto, 1 no cumplido"),
                          ("en", "1 state", "2 states", "1 verdict, 1 not met")])
def test_counts_agree_with_their_words(lang, one, many, caption):
    from labsuite.report.render import criteria_rows, verdict_cells

    cat = load_catalog(lang)
    v1 = Verdict("obsv.matches_pbh", "matches_pbh", 1.0, "<=", 0.0, "states", False)
    v2 = Verdict("obsv.matches_pbh", "matches_pbh", 2.0, "<=", 0.0, "states", False)
    assert one in str(verdict_cells(cat, v1)[2]) and many in str(verdict_cells(cat, v2)[2]).replace("\xa0", " ")
    res = ExperimentResult(name="x", title_key="t", section="guide 3.1", verdicts=(v1,))
    assert one in str(criteria_rows(cat, res)[0][2]).replace("\xa0", " ")
    assert caption in cat.text("criteria.caption", {"n": 1, "n_failed": 1})


@pytest.mark.parametrize("lang", ["es", "en"])
def test_the_kalman_rank_sentence_blames_scaling_only_when_balancing_cures_it(lang):
    """Guide 3.1/3.2.5: an ill-conditioned Kalman matrix whose balanced twin is still rank 2 of 8 was said to
    "measure the scaling", beside the number that refutes it."""
    from labsuite.report.catalog import load_catalog

    cat = load_catalog(lang)
    base = {"test": "ctrb", "label": "phi0 = 0.2 rad", "n": 8, "kalman_rank": 2, "kalman_tol": 2.5e16,
            "kalman_cond": 8.5e30, "cond_infinite": False, "kalman_rank_full": False, "ill_conditioned": True,
            "n_modes": 8, "n_fail": 0, "pbh_full": True, "property_ok": True, "n_unstable": 0}
    cured = str(cat.html("structure.rank_tests", {**base, "scaled_rank": 8, "scaled_rank_full": True}))
    still = str(cat.html("structure.rank_tests", {**base, "scaled_rank": 2, "scaled_rank_full": False}))
    scaling = {"es": "es el escalamiento", "en": "it is the scaling"}[lang]
    not_cured = {"es": "tampoco el balanceo lo corrige", "en": "balancing does not cure it either"}[lang]
    assert scaling in cured and not_cured not in cured
    assert not_cured in still and scaling not in still and "rango 2" * (lang == "es") in still
