"""Self-contained report HTML -> PDF with WeasyPrint (print CSS: A4, page numbers, TOC page references)."""

from __future__ import annotations

import base64
import contextlib
import gc
import logging
import os
import re
import signal
import struct
import sys
import threading
from pathlib import Path

from labsuite.errors import LabsuiteError

__all__ = ["html_to_pdf", "weasyprint_available", "ReportError"]


log = logging.getLogger(__name__)

#: Young-generation threshold of the garbage collector while WeasyPrint renders (Python's default is 700).
GC_THRESHOLD = 50_000
#: Longest error message the rendering child sends back, bytes.
_MAX_MESSAGE = 4000


class ReportError(LabsuiteError, RuntimeError):
    """The report could not be produced (PDF engine missing or failing)."""


def weasyprint_available() -> bool:
    """Whether WeasyPrint (and its system libraries: Pango, HarfBuzz) can be imported."""
    try:
        import weasyprint  # noqa: F401
    except (ImportError, OSError):
        return False
    return True


def html_to_pdf(html_text: str, path: str | Path, *, base_url: str | Path | None = None) -> Path:
    """Render ``html_text`` to a PDF file.

    Parameters
    ----------
    html_text : str
        Self-contained HTML (figures as ``data:`` URIs; nothing is fetched from the network).
    path : path
        Output PDF file.
    base_url : path, optional
        Base for relative URLs (the report has none; kept for custom templates).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ReportError
        WeasyPrint is not installed or fails.
    """
    try:
        import weasyprint
    except (ImportError, OSError) as exc:
        raise ReportError(f"WeasyPrint is needed for report.pdf ({exc}); install it with "
                          "`pip install weasyprint` (Debian: the Pango libraries) or pass --no-pdf") from exc

    # WeasyPrint and fontTools log font subsetting chatter at INFO/WARNING; keep it out of the user's console.
    for name in ("weasyprint", "fontTools"):
        logging.getLogger(name).setLevel(logging.ERROR)
    out = Path(path)
    if _can_fork():
        _render_in_child(weasyprint, html_text, base_url, out)
        return out
    log.debug("PDF rendered in this process (threads running: %d)", threading.active_count())
    # In-process fallback (no fork, or other threads running): WeasyPrint allocates millions of small objects
    # (boxes, styles) that live until the PDF is written; the collector's default young-generation threshold
    # (700) makes it rescan them thousands of times, ~15 % of the rendering. A larger threshold while it runs.
    thresholds = gc.get_threshold()
    gc.set_threshold(GC_THRESHOLD, *thresholds[1:])
    try:
        _render(weasyprint, html_text, base_url, out)
    finally:
        gc.set_threshold(*thresholds)
    return out


def _render(weasyprint, html_text: str, base_url, out: Path) -> None:
    try:
        html_text, images = _inline_images(html_text)
        doc = weasyprint.HTML(string=html_text, base_url=str(base_url) if base_url else None,
                              url_fetcher=_data_only_fetcher(weasyprint, images))
        with _png_passthrough(weasyprint):
            doc.write_pdf(out)
    except ReportError:
        raise
    except (Exception, getattr(weasyprint.urls, "FatalURLFetchingError", Exception)) as exc:  # noqa: BLE001
        # any engine failure becomes one clear error (WeasyPrint's fatal fetch error is a BaseException)
        raise ReportError(f"WeasyPrint failed to render the PDF: {exc}") from exc


def png_idat(data: bytes) -> bytes | None:
    """The concatenated IDAT chunks of an 8-bit, non-interlaced RGB or grey PNG, else None.

    That zlib stream of filtered scanlines is exactly what a PDF image with ``/FlateDecode`` and PNG
    predictors (``/Predictor 15``) reads, for the same pixels.
    """
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        return None
    pos, chunks = 8, []
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if len(body) != length or (kind == b"IHDR" and length != 13):
            return None  # truncated or malformed: left to the engine (and its error)
        if kind == b"IHDR":
            _, _, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", body)
            if depth != 8 or colour not in (0, 2) or interlace:
                return None
        elif kind == b"IDAT":
            chunks.append(body)
        elif kind in (b"PLTE", b"tRNS"):
            return None
        pos += 12 + length
    return b"".join(chunks) or None


@contextlib.contextmanager
def _png_passthrough(weasyprint):
    """Let WeasyPrint copy an opaque 8-bit PNG's compressed pixels instead of decoding and re-encoding them.

    WeasyPrint (``images.RasterImage._get_png_data``) opens every PNG with Pillow, saves it again and keeps the
    IDAT chunks of the copy: ~25 ms per figure, ~0.8 s for the report's 31 figures (CPU profile). For the PNGs
    :func:`png_idat` accepts, the IDAT chunks of the file itself are the same pixels; anything else goes the
    engine's way. The engine's method is put back afterwards; without it (another WeasyPrint) nothing changes.
    """
    cls = getattr(getattr(weasyprint, "images", None), "RasterImage", None)
    original = getattr(cls, "_get_png_data", None) if cls is not None else None
    if original is None:
        yield
        return

    def get_png_data(pillow_image):
        fp = getattr(pillow_image, "fp", None)
        if getattr(pillow_image, "format", None) == "PNG" and fp is not None and hasattr(fp, "getvalue"):
            idat = png_idat(fp.getvalue())
            if idat is not None:
                return idat
        return original(pillow_image)

    cls._get_png_data = staticmethod(get_png_data)
    try:
        yield
    finally:
        cls._get_png_data = staticmethod(original)


def _can_fork() -> bool:
    """Linux (macOS frameworks are not fork-safe, Windows has no fork), no other thread running (forking a
    threaded process can deadlock the child), and ``LABSUITE_PDF_IN_PROCESS`` unset."""
    return (sys.platform.startswith("linux") and hasattr(os, "fork") and threading.active_count() == 1
            and not os.environ.get("LABSUITE_PDF_IN_PROCESS"))


def _render_in_child(weasyprint, html_text: str, base_url, out: Path) -> None:
    """Render in a forked child: the OS frees WeasyPrint's ~300 MB at once when it exits.

    In the parent those objects are cyclic garbage: collecting them costs ~0.9 s after every rendering, and
    until then every collection of a caller that renders again walks them (a second ``write_report`` in the
    same process was ~20 % slower). The child freezes what it inherits (``gc.freeze``: never walked, no
    copy-on-write of the parent's pages) and runs without the cyclic collector (peak memory measured
    +8 %, 377 MB against 349 MB for the whole report); it reports its outcome through a pipe.
    """
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child (its effect, the PDF and its errors, is tested)
        code, message = 0, b"ok"
        try:
            os.close(read_fd)
            gc.freeze()
            gc.disable()
            _render(weasyprint, html_text, base_url, out)
        except BaseException as exc:  # noqa: BLE001 - everything goes back to the parent
            code, message = 1, str(exc).encode("utf-8", "replace")[:_MAX_MESSAGE]
        try:
            os.write(write_fd, message)
        finally:
            os._exit(code)
    os.close(write_fd)
    chunks = []
    try:
        while chunk := os.read(read_fd, 65536):
            chunks.append(chunk)
        _, status = os.waitpid(pid, 0)
    except BaseException:  # Ctrl-C while waiting: stop the child too
        try:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        except (ProcessLookupError, ChildProcessError):
            pass
        raise
    finally:
        os.close(read_fd)
    message = b"".join(chunks).decode("utf-8", "replace")
    if os.WIFSIGNALED(status):
        raise ReportError(f"the PDF renderer (WeasyPrint, process {pid}) was stopped by signal "
                          f"{os.WTERMSIG(status)} (out of memory?)")
    if os.waitstatus_to_exitcode(status) != 0:
        raise ReportError(message if message.startswith("WeasyPrint") else
                          f"WeasyPrint failed to render the PDF: {message}")


#: ``data:`` URIs of images in the HTML, served to WeasyPrint from memory under this scheme (see _inline_images).
_IMAGE_SCHEME = "labsuite-image"
_DATA_IMAGE = re.compile(r'(?<=src=")data:(image/(?:png|jpeg|svg\+xml));base64,([A-Za-z0-9+/=\s]+)(?=")')


def _inline_images(html_text: str) -> tuple[str, dict[str, tuple[str, bytes]]]:
    """Move the figures' ``data:`` URIs out of the HTML (``labsuite-image:N``), decoded once.

    WeasyPrint's pure-Python HTML parser reads every character of the ~3 MB of base64 figures of the report
    (~0.25 s) before the fetcher decodes them again; served from memory, the PDF is the same.
    """
    images: dict[str, tuple[str, bytes]] = {}

    def take(m: re.Match) -> str:
        key = f"{_IMAGE_SCHEME}:{len(images)}"
        images[key] = (m.group(1), base64.b64decode(m.group(2)))
        return key

    return _DATA_IMAGE.sub(take, html_text), images


def _data_only_fetcher(weasyprint, images: dict[str, tuple[str, bytes]] | None = None):
    """A URL fetcher that serves ``data:`` URIs and ``images`` only (a report is self-contained; no network)."""
    urls = weasyprint.urls
    images = images or {}
    if hasattr(urls, "URLFetcher"):  # WeasyPrint >= 66

        class _Fetcher(urls.URLFetcher):
            def fetch(self, url, headers=None):
                if url in images:
                    mime, body = images[url]
                    return urls.URLFetcherResponse(url, body, {"Content-Type": mime})
                return super().fetch(url, headers)

        return _Fetcher(allowed_protocols={"data"}, fail_on_errors=True)

    def fetch(url: str, *args, **kwargs):  # pragma: no cover - older WeasyPrint
        if url in images:
            mime, body = images[url]
            return {"string": body, "mime_type": mime, "redirected_url": url}
        if not url.startswith("data:"):
            raise ReportError(f"the report tried to fetch {url!r}; a report must be self-contained")
        return urls.default_url_fetcher(url, *args, **kwargs)

    return fetch
