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


# -- figures drawn while the PDF is laid out (start_html_to_pdf) --------------------------------------------
def test_a_placeholder_is_a_valid_black_png_of_the_size_that_names_its_figure():
    from PIL import Image

    data = pdf_engine.placeholder_png(7, 30, 20)
    img = Image.open(io.BytesIO(data))
    assert img.size == (30, 20) and img.mode == "RGB"
    assert not np.asarray(img).any()  # black: never what a reader should see, and never left in a PDF (below)
    ihdr, number = pdf_engine._png_header(data)
    assert number == 7 and ihdr == (30, 20, 8, 2, 0, 0, 0)
    assert pdf_engine._png_header(_png()) == ((30, 20, 8, 2, 0, 0, 0), None)  # a drawn PNG names nothing
    with pytest.raises(ValueError, match="expected positive"):
        pdf_engine.placeholder_png(0, 0, 20)


def _placeholder_html(n: int = 2, size=(30, 20)) -> str:
    return _final_html([pdf_engine.placeholder_png(k, *size) for k in range(n)])


def _final_html(pngs) -> str:
    imgs = "".join(f'<img src="data:image/png;base64,{base64.b64encode(p).decode()}">' for p in pngs)
    return f'<html><body><h1>Report</h1>{imgs}<p style="break-before: page">second page</p></body></html>'


def _write(path, data: bytes):
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


@needs_fork
def test_a_pdf_laid_out_before_its_figures_equals_the_one_rendered_after(tmp_path, weasyprint, monkeypatch):
    """The background child waits for each figure and writes the same bytes as a rendering of the final HTML."""
    import time

    monkeypatch.setattr(pdf_engine, "_can_fork", lambda: True)
    figs = tmp_path / "figs"
    figs.mkdir()
    a = _png()
    b = _png_of_size(30, 20, 90)
    job = pdf_engine.start_html_to_pdf(_placeholder_html(2), tmp_path / "early.pdf", figures_dir=figs)
    assert job is not None
    time.sleep(0.3)  # the child is laid out and waits: the figures come later, one by one
    _write(figs / "1.png", b)
    _write(figs / "0.png", a)
    assert job.wait() is True
    late = html_to_pdf(_final_html([a, b]), tmp_path / "late.pdf")
    assert (tmp_path / "early.pdf").read_bytes() == late.read_bytes()


def _png_of_size(w: int, h: int, level: int) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.full((h, w, 3), level, dtype=np.uint8)).save(buf, format="png")
    return buf.getvalue()


@needs_fork
@pytest.mark.parametrize("what", ["failed", "other size", "alpha"])
def test_a_stale_layout_is_reported_not_written(tmp_path, weasyprint, monkeypatch, what):
    """A figure that failed, or came out another size or with alpha, makes the child give up (wait() is False):
    the caller renders the final HTML; no PDF with a black placeholder is ever written."""
    monkeypatch.setattr(pdf_engine, "_can_fork", lambda: True)
    figs = tmp_path / "figs"
    figs.mkdir()
    job = pdf_engine.start_html_to_pdf(_placeholder_html(1), tmp_path / "x.pdf", figures_dir=figs)
    if what == "failed":
        _write(figs / "0.err", b"ValueError: no data")
    elif what == "other size":
        _write(figs / "0.png", _png_of_size(31, 20, 90))
    else:
        _write(figs / "0.png", _png_of("RGBA"))
    assert job.wait() is False
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figs"]


@needs_fork
def test_a_placeholder_left_unreplaced_is_stale(tmp_path, weasyprint, monkeypatch):
    """Should the engine never ask for a figure's pixels, the child must not write its black placeholder."""
    monkeypatch.setattr(pdf_engine, "_can_fork", lambda: True)
    monkeypatch.setattr(pdf_engine._LaterFigures, "resolve", lambda self, data: data)  # the hook "forgets"
    figs = tmp_path / "figs"
    figs.mkdir()
    job = pdf_engine.start_html_to_pdf(_placeholder_html(1), tmp_path / "x.pdf", figures_dir=figs)
    assert job.wait() is False
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figs"]  # neither the PDF nor its partial file


def test_no_background_rendering_where_it_cannot_fork(tmp_path, weasyprint, monkeypatch):
    monkeypatch.setattr(pdf_engine, "_can_fork", lambda: False)
    assert pdf_engine.start_html_to_pdf(_placeholder_html(1), tmp_path / "x.pdf", figures_dir=tmp_path) is None


@needs_fork
def test_a_killed_background_renderer_is_reaped(tmp_path, weasyprint, monkeypatch):
    monkeypatch.setattr(pdf_engine, "_can_fork", lambda: True)
    job = pdf_engine.start_html_to_pdf(_placeholder_html(1), tmp_path / "x.pdf", figures_dir=tmp_path)
    job.kill()
    with pytest.raises(ChildProcessError):
        os.waitpid(job.pid, os.WNOHANG)  # reaped: no zombie left
    job.kill()  # twice is harmless
