"""Every key the experiments emit (docs/findings_keys.md) is in both catalogs, with fitting parameters."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

from labsuite.experiments.registry import SPEC_DIR
from labsuite.report.catalog import LANGUAGES, format_fields, load_catalog

DOC = Path(__file__).resolve().parents[3] / "docs" / "findings_keys.md"
# "- `key` {a, b} — meaning" (the format docs/findings_keys.md documents and its own test enforces)
LINE = re.compile(r"^- `([^`]+)` \{([^}]*)\}", re.MULTILINE)


def documented_keys() -> dict[str, set[str]]:
    text = DOC.read_text(encoding="utf-8")
    return {k: {p.strip() for p in params.split(",") if p.strip()} for k, params in LINE.findall(text)}


def test_the_key_list_is_there_and_parsed():
    keys = documented_keys()
    assert len(keys) > 50, "docs/findings_keys.md lists the experiments' keys"
    assert "lqr.J_change_R" in keys and keys["lqr.J_change_R"] >= {"pct", "r_from", "r_to"}


@pytest.mark.parametrize("lang", LANGUAGES)
def test_catalog_has_every_documented_key_with_fitting_parameters(lang):
    cat = load_catalog(lang)
    keys = documented_keys()
    missing = sorted(k for k in keys if k not in cat.messages)
    assert not missing, f"{lang}: {len(missing)} keys missing: {missing}"
    unknown = {k: sorted(format_fields(cat.messages[k]) - params) for k, params in keys.items()
               if format_fields(cat.messages[k]) - params}
    assert not unknown, f"{lang}: messages use parameters the experiments do not emit: {unknown}"


@pytest.mark.parametrize("lang", LANGUAGES)
def test_catalog_has_every_shipped_spec_title(lang):
    cat = load_catalog(lang)
    titles = {tomllib.loads(p.read_text(encoding="utf-8"))["title_key"] for p in SPEC_DIR.glob("*.toml")}
    assert titles, "the experiments ship specs"
    assert not sorted(titles - set(cat.messages))
