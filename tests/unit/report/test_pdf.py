"""html_to_pdf: the forked renderer and its in-process fallback give the same PDF; errors and a killed renderer
come back as ReportError; figures are served from memory, never fetched; the collector is left as found."""

from __future__ import annotations

import base64
import gc
import io
import os
import signal

import numpy as np
import pytest

from labsuite.report import pdf as pdf_engine
from labsuite.report.pdf import ReportError, html_to_pdf


def _png() -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.full((20, 30, 3), 200, dtype=np.uint8)).save(buf, format="png")
    return buf.getvalue()


def _html() -> str:
    uri = "data:image/png;base64," + base64.b64encode(_png()).decode()
    return (f'<html><body><h1>Report</h1><p>text</p><img src="{uri}" alt="fig">'
            '<p style="break-before: page">second page</p></body></html>')


def test_inline_images_moves_data_uris_out_of_the_html():
    text, images = pdf_engine._inline_images(_html())
    assert "base64" not in text and 'src="labsuite-image:0"' in text
    assert images == {"labsuite-image:0": ("image/png", _png())}


@pytest.fixture
def weasyprint(optional_import):
    return optional_import("weasyprint", needs="pip install weasyprint and the Pango libraries")


needs_fork = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork (not on Windows)")


@needs_fork
def test_forked_and_in_process_renderings_agree(tmp_path, weasyprint, monkeypatch):
    monkeypatch.setattr(pdf_engine, "_can_fork", lambda: True)
    a = html_to_pdf(_html(), tmp_path / "fork.pdf")
    monkeypatch.setattr(pdf_engine, "_can_fork", lambda: False)
    thresholds = gc.get_threshold()
    b = html_to_pdf(_html(), tmp_path / "inproc.pdf")
    assert gc.get_threshold() == thresholds  # the larger threshold is only for the rendering
    # same engine, same input: the same bytes (WeasyPrint writes no time stamp unless the HTML has one)
    ra = a.read_bytes()
    assert ra.startswith(b"%PDF") and ra == b.read_bytes()
    # the figure is in the PDF (one image XObject), although nothing was fetched
    assert ra.count(b"/Subtype /Image") == 1


@pytest.mark.parametrize("fork", [pytest.param(True, marks=needs_fork), False])
def test_an_engine_error_is_a_report_error(tmp_path, weasyprint, monkeypatch, fork):
    monkeypatch.setattr(pdf_engine, "_can_fork", lambda: fork)

    class Broken:
        def __init__(self, *args, **kwargs):
            raise ValueError("no fonts configured")

    monkeypatch.setattr(weasyprint, "HTML", Broken)
    with pytest.raises(ReportError, match="WeasyPrint failed to render the PDF: no fonts configured"):
        html_to_pdf(_html(), tmp_path / "x.pdf")
    assert not (tmp_path / "x.pdf").exists()


@needs_fork
def test_a_killed_renderer_is_a_report_error(tmp_path, weasyprint, monkeypatch):
    monkeypatch.setattr(pdf_engine, "_can_fork", lambda: True)

    class Killed:
        def __init__(self, *args, **kwargs):
            os.kill(os.getpid(), signal.SIGKILL)  # runs in the forked child

    monkeypatch.setattr(weasyprint, "HTML", Killed)
    with pytest.raises(ReportError, match="stopped by signal 9"):
        html_to_pdf(_html(), tmp_path / "x.pdf")


def test_fork_only_without_other_threads(monkeypatch):
    import threading

    monkeypatch.delenv("LABSUITE_PDF_IN_PROCESS", raising=False)
    monkeypatch.setattr(threading, "active_count", lambda: 2)
    assert not pdf_engine._can_fork()
    monkeypatch.setattr(threading, "active_count", lambda: 1)
    assert pdf_engine._can_fork() == hasattr(os, "fork")
    monkeypatch.setenv("LABSUITE_PDF_IN_PROCESS", "1")
    assert not pdf_engine._can_fork()


def test_other_urls_are_refused(tmp_path, weasyprint):
    html = '<html><body><img src="http://example.invalid/a.png"></body></html>'
    with pytest.raises(ReportError):
        html_to_pdf(html, tmp_path / "x.pdf")
