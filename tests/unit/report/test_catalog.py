"""Message catalogs: es/en parity, missing keys visible, formatting."""

from __future__ import annotations

import logging
import re

import pytest

from labsuite.errors import InputError
from labsuite.report.catalog import LANGUAGES, Catalog, MessageFormatter, format_fields, load_catalog

# Texts of the model layer (parameter, variable and decision descriptions) are English in labsuite.models,
# and verbatim labels of the lower layers ("text.<label>") fall back to the English label;
# only the Spanish catalog overrides them, so they are exempt from the key-parity check.
MODEL_TEXT = re.compile(r"^(model\.[^.]+\.(param|state|input|output|decision)\.|text\.)")


def test_languages_have_the_same_keys_and_parameters():
    es, en = load_catalog("es"), load_catalog("en")
    es_keys = {k for k in es.messages if not MODEL_TEXT.match(k)}
    en_keys = {k for k in en.messages if not MODEL_TEXT.match(k)}
    assert es_keys == en_keys, es_keys ^ en_keys
    mismatched = {k: (format_fields(es.messages[k]), format_fields(en.messages[k])) for k in es_keys
                  if format_fields(es.messages[k]) != format_fields(en.messages[k])}
    assert not mismatched


def test_spanish_translates_every_model_text():
    from labsuite.models.registry import get_plant, list_plants

    es = load_catalog("es")
    missing = []
    for name, _ in list_plants():
        m = get_plant(name)
        keys = [f"model.{name}.param.{q.name}" for q in m.parameters]
        keys += [f"model.{name}.{g}.{v.name}" for g, vs in (("state", m.states), ("input", m.inputs),
                                                            ("output", m.outputs)) for v in vs]
        keys += [f"model.{name}.decision.{d.key}.{part}" for d in m.decisions
                 for part in ("title", "document_says", "physics_says", "justification")]
        keys += [f"model.{name}.title", f"model.{name}.summary"]
        missing += [k for k in keys if k not in es.messages]
    assert not missing


@pytest.mark.parametrize("lang", LANGUAGES)
def test_every_message_is_nonempty_and_formattable(lang):
    cat = load_catalog(lang)
    for key, text in cat.messages.items():
        assert text.strip(), key
        # Formatting with dummy values of the right names must work (catches stray single braces).
        dummy = dict.fromkeys(format_fields(text), 1.5)
        MessageFormatter().vformat(text, (), dummy)


def test_missing_key_renders_as_key_and_logs(caplog):
    cat = Catalog(lang="en", messages={"a.b": "A {x:.1f}"})
    with caplog.at_level(logging.WARNING, logger="labsuite.report.catalog"):
        out = cat.html("no.such.key", {"x": 1})
    assert "no.such.key" in out and 'class="missing-key"' in out
    assert "no.such.key" in caplog.text
    assert cat.missing == {"no.such.key"}
    assert str(cat.html("a.b", {"x": 2.25})) == "A 2.2"  # 2.25 -> "2.2" (round half to even in format)


def test_parameters_that_do_not_fit_are_visible(caplog):
    cat = Catalog(lang="en", messages={"a.b": "A {x:.1f}"})
    with caplog.at_level(logging.WARNING, logger="labsuite.report.catalog"):
        out = cat.html("a.b", {"y": 1})
    assert 'class="missing-key"' in out and "a.b" in out
    assert "does not fit" in caplog.text


def test_html_escapes_messages_and_parameters():
    cat = Catalog(lang="en", messages={"k": "<b>{v}</b>"})
    assert str(cat.html("k", {"v": "<script>"})) == "&lt;b&gt;&lt;script&gt;&lt;/b&gt;"


def test_default_text_is_not_a_missing_key():
    cat = Catalog(lang="es", messages={})
    assert cat.text("model.x.param.J", default="inertia") == "inertia"
    assert not cat.missing


def test_unknown_language_is_an_input_error():
    with pytest.raises(InputError, match="did you mean 'es'"):
        load_catalog("ess")


def test_formatter_handles_the_values_experiments_emit():
    cat = Catalog(lang="es", messages={"word.yes": "sí", "word.no": "no",
                                       "k": "{a:.3g}|{b}|{l:.2f}|{d:.1f}|{z:.3gj}|{n:.2f}|{w:gj}"})
    out = cat.text("k", {"a": -1.23456, "b": True, "l": [1, 2.5], "d": {"x": 1.25, "y": 2},
                         "z": [-9301.9, 0.0], "n": None, "w": {"re": -1.0, "im": -2.0}})
    assert out == "−1.23|sí|1.00, 2.50|x = 1.2, y = 2.0|−9.3e+03 + 0j|—|−1 − 2j"


def test_choice_spec_selects_wording_by_boolean():
    cat = Catalog(lang="en", messages={"k": "Run {sweep:?with|without} the sweep{ok:?| (failed)}; {p:.1f}"})
    assert cat.text("k", {"sweep": True, "ok": True, "p": 1.25}) == "Run with the sweep; 1.2"
    assert cat.text("k", {"sweep": False, "ok": False, "p": 1.25}) == "Run without the sweep (failed); 1.2"
    # None (NaN in JSON) selects neither text; numpy-like truthiness is accepted.
    assert cat.text("k", {"sweep": None, "ok": 1, "p": 1.25}) == "Run — the sweep; 1.2"
    assert format_fields(cat.messages["k"]) == {"sweep", "ok", "p"}


def test_label_spec_translates_through_the_catalog():
    cat = Catalog(lang="es", messages={"g.paper": "del artículo", "k": "Ganancias {g:@g}."})
    assert cat.text("k", {"g": "paper"}) == "Ganancias del artículo."
    assert cat.text("k", {"g": "other"}) == "Ganancias other."  # no key: the label itself
    assert cat.text("k", {"g": None}) == "Ganancias —."


def test_choice_spec_has_an_optional_text_for_none_and_nested_fields():
    cat = Catalog(lang="en", messages={"k": "settling time {t:?{t:.3g} s|{t:.3g} s|not reached}"})
    assert cat.text("k", {"t": 1.2345}) == "settling time 1.23 s"
    assert cat.text("k", {"t": 0.0}) == "settling time 0 s"
    assert cat.text("k", {"t": None}) == "settling time not reached"


@pytest.mark.parametrize(("n", "text"), [(0, "0 modos no controlables"), (1, "1 modo no controlable"),
                                         (2, "2 modos no controlables"), (1.0, "1 modo no controlable"),
                                         (None, "— modos no controlables")])
def test_plural_spec_agrees_with_the_count(n, text):
    from labsuite.report.catalog import MessageFormatter

    assert MessageFormatter().format("{n:#modo no controlable|modos no controlables}", n=n) == text


def test_no_catalog_message_leaves_the_plural_to_the_reader():
    """"modo(s)", "experimento(s)": every count in a message agrees with its noun ({n:#one|many})."""
    import re

    from labsuite.report.catalog import load_catalog

    for lang in ("es", "en"):
        bad = [k for k, v in load_catalog(lang).messages.items() if re.search(r"\}\s+\w+\((e?s)\)", v)]
        assert not bad, (lang, bad)
