"""Optional system dependencies make tests skip with the reason, never fail (tests/conftest.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("error", ["OSError('libtbb.so.12: cannot open shared object file')",
                                   "ImportError('No module named _native')"])
def test_a_missing_native_library_skips_with_the_reason(tmp_path, monkeypatch, optional_import, error):
    (tmp_path / "fake_native_dep.py").write_text(f"raise {error}\n", encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(pytest.skip.Exception, match=r"fake_native_dep unavailable .*needs Debian's libtbb12"):
        optional_import("fake_native_dep", needs="Debian's libtbb12")


def test_an_available_module_is_returned(optional_import):
    assert optional_import("json").dumps([1]) == "[1]"


def test_no_test_uses_importorskip():
    # pytest.importorskip catches ImportError only: an OSError of a missing shared library would fail the test.
    offenders = [str(p.relative_to(TESTS)) for p in TESTS.rglob("*.py")
                 if p.name != "conftest.py" and p != Path(__file__).resolve()
                 and "importorskip(" in p.read_text(encoding="utf-8")]
    assert offenders == [], f"use the optional_import fixture of tests/conftest.py in {offenders}"
