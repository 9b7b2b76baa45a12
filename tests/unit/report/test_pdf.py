"""html_to_pdf: the forked renderer and its in-process fallback give the same PDF; errors and a killed renderer
come back as ReportError; figures are served from memory, never fetched; the collector is left as found."""

from __future__ import annotations

import base64
import gc
import io
import os
import signal
import sys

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


needs_fork = pytest.mark.skipif(not (hasattr(os, "fork") and sys.platform.startswith("linux")),
                                reason="the forked renderer is used on Linux only")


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
    assert pdf_engine._can_fork() == (hasattr(os, "fork") and sys.platform.startswith("linux"))
    monkeypatch.setenv("LABSUITE_PDF_IN_PROCESS", "1")
    assert not pdf_engine._can_fork()


@pytest.mark.parametrize("fork", [pytest.param(True, marks=needs_fork), False])
def test_other_urls_are_refused(tmp_path, weasyprint, monkeypatch, fork):
    monkeypatch.setattr(pdf_engine, "_can_fork", lambda: fork)
    html = '<html><body><img src="http://example.invalid/a.png"></body></html>'
    with pytest.raises(ReportError, match="example.invalid"):
        html_to_pdf(html, tmp_path / "x.pdf")


def _png_of(mode: str, **save) -> bytes:
    from PIL import Image

    rng = np.random.default_rng(3)
    shape = {"RGB": (7, 9, 3), "L": (7, 9), "RGBA": (7, 9, 4)}[mode]
    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 256, shape, dtype=np.uint8), mode=mode).save(buf, format="png", **save)
    return buf.getvalue()


def test_png_idat_only_for_what_a_pdf_reads_directly():
    import zlib

    rgb = _png_of("RGB")
    idat = pdf_engine.png_idat(rgb)
    # the IDAT stream is the filtered scanlines: 7 rows of 1 filter byte + 9 * 3 samples
    assert len(zlib.decompress(idat)) == 7 * (1 + 9 * 3)
    assert pdf_engine.png_idat(_png_of("L")) is not None
    assert pdf_engine.png_idat(_png_of("RGBA")) is None  # alpha: WeasyPrint splits it into a soft mask
    assert pdf_engine.png_idat(b"GIF89a") is None  # not a PNG
    assert pdf_engine.png_idat(rgb[:40]) is None  # truncated
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.zeros((4, 4), np.uint8), mode="L").convert("P").save(buf, format="png")
    assert pdf_engine.png_idat(buf.getvalue()) is None  # palette


def test_figures_reach_the_pdf_pixel_for_pixel(tmp_path, weasyprint, monkeypatch):
    """The passthrough of the compressed pixels keeps them exact (pdfimages extracts what the PDF holds)."""
    import shutil
    import subprocess

    if shutil.which("pdfimages") is None:
        pytest.skip("pdfimages (poppler-utils) is not installed")
    from PIL import Image

    cls = weasyprint.images.RasterImage
    before = cls.__dict__["_get_png_data"]
    png = _png_of("RGB")
    html = f'<html><body><img src="data:image/png;base64,{base64.b64encode(png).decode()}"></body></html>'
    used = []
    real = pdf_engine.png_idat
    monkeypatch.setattr(pdf_engine, "_can_fork", lambda: False)  # in this process, to see the calls
    monkeypatch.setattr(pdf_engine, "png_idat", lambda data: used.append(1) or real(data))
    out = html_to_pdf(html, tmp_path / "x.pdf")
    assert used == [1]  # the figure's own IDAT went into the PDF
    assert cls.__dict__["_get_png_data"].__func__ is before.__func__  # the engine's method is back
    subprocess.run(["pdfimages", "-png", str(out), str(tmp_path / "img")], check=True)
    (extracted,) = sorted(tmp_path.glob("img*.png"))
    np.testing.assert_array_equal(np.asarray(Image.open(extracted)), np.asarray(Image.open(io.BytesIO(png))))
