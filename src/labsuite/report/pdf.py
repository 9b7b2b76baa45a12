"""Self-contained report HTML -> PDF with WeasyPrint (print CSS: A4, page numbers, TOC page references)."""

from __future__ import annotations

import base64
import contextlib
import functools
import gc
import logging
import os
import re
import signal
import struct
import sys
import threading
import time
import zlib
from pathlib import Path

from labsuite.errors import LabsuiteError

__all__ = ["html_to_pdf", "start_html_to_pdf", "placeholder_png", "PdfJob", "weasyprint_available",
           "ReportError"]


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

    _quiet_engine_logs()
    out = Path(path)
    if _can_fork():
        _start_child(weasyprint, html_text, base_url, out).wait()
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


def _quiet_engine_logs() -> None:
    """WeasyPrint and fontTools log font subsetting chatter at INFO/WARNING; keep it out of the user's console."""
    for name in ("weasyprint", "fontTools"):
        logging.getLogger(name).setLevel(logging.ERROR)


def _png_data_hook(weasyprint):
    """``(RasterImage, its _get_png_data)`` of this WeasyPrint, or ``(None, None)`` when it has no such method."""
    cls = getattr(getattr(weasyprint, "images", None), "RasterImage", None)
    return (cls, getattr(cls, "_get_png_data", None)) if cls is not None else (None, None)


def _render(weasyprint, html_text: str, base_url, out: Path, figures: _LaterFigures | None = None) -> None:
    try:
        html_text, images = _inline_images(html_text)
        doc = weasyprint.HTML(string=html_text, base_url=str(base_url) if base_url else None,
                              url_fetcher=_data_only_fetcher(weasyprint, images))
        if figures is None:
            with _png_passthrough(weasyprint):
                doc.write_pdf(out)
            return
        part = out.with_name(f".{out.name}.{os.getpid()}.part")  # renamed once every figure is in place
        try:
            with _png_passthrough(weasyprint, figures):
                doc.write_pdf(part)
            figures.check_all_resolved(images)
            part.replace(out)
        finally:
            part.unlink(missing_ok=True)
    except (ReportError, _StaleLayout):
        raise
    except (Exception, getattr(weasyprint.urls, "FatalURLFetchingError", Exception)) as exc:  # noqa: BLE001
        # any engine failure becomes one clear error (WeasyPrint's fatal fetch error is a BaseException)
        raise ReportError(f"WeasyPrint failed to render the PDF: {exc}") from exc


def png_idat(data: bytes) -> bytes | None:
    """The concatenated IDAT chunks of an 8-bit, non-interlaced RGB or grey PNG, else None.

    That zlib stream of filtered scanlines is exactly what a PDF image with ``/FlateDecode`` and PNG
    predictors (``/Predictor 15``) reads, for the same pixels.
    """
    chunks = []
    for kind, body in _png_chunks(data):
        if kind is None:
            return None  # not a PNG, truncated or malformed: left to the engine (and its error)
        if kind == b"IHDR":
            _, _, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", body)
            if depth != 8 or colour not in (0, 2) or interlace:
                return None
        elif kind == b"IDAT":
            chunks.append(body)
        elif kind in (b"PLTE", b"tRNS"):
            return None
    return b"".join(chunks) or None


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_chunks(data: bytes):
    """The ``(kind, body)`` chunks of a PNG, in order; ``(None, b"")`` last when it is not a PNG, or a chunk is
    truncated or an IHDR is not 13 bytes (the walk stops there)."""
    if not data.startswith(_PNG_SIGNATURE):
        yield None, b""
        return
    pos = len(_PNG_SIGNATURE)
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if len(body) != length or (kind == b"IHDR" and length != 13):
            yield None, b""
            return
        yield kind, body
        pos += 12 + length


@contextlib.contextmanager
def _png_passthrough(weasyprint, figures: _LaterFigures | None = None):
    """Let WeasyPrint copy an opaque 8-bit PNG's compressed pixels instead of decoding and re-encoding them.

    WeasyPrint (``images.RasterImage._get_png_data``) opens every PNG with Pillow, saves it again and keeps the
    IDAT chunks of the copy: ~25 ms per figure, ~0.8 s for the report's 31 figures (CPU profile). For the PNGs
    :func:`png_idat` accepts, the IDAT chunks of the file itself are the same pixels; anything else goes the
    engine's way. The engine's method is put back afterwards; without it (another WeasyPrint) nothing changes.

    With ``figures``, a :func:`placeholder_png` is replaced here by its figure's pixels, once they are drawn
    (this is the last step of the PDF: every page has been laid out and painted by then).
    """
    cls, original = _png_data_hook(weasyprint)
    if original is None:
        if figures is not None:
            raise _StaleLayout("this WeasyPrint has no RasterImage._get_png_data: figures cannot come later")
        yield
        return

    def get_png_data(pillow_image):
        fp = getattr(pillow_image, "fp", None)
        if getattr(pillow_image, "format", None) == "PNG" and fp is not None and hasattr(fp, "getvalue"):
            data = fp.getvalue()
            if figures is not None:
                data = figures.resolve(data)
            idat = png_idat(data)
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


class PdfJob:
    """A PDF being rendered by a forked child (:func:`start_html_to_pdf`); :meth:`wait` for it."""

    def __init__(self, pid: int, read_fd: int, out: Path):
        self.pid, self._fd, self.out = pid, read_fd, out
        self._done = False

    def wait(self) -> bool:
        """Wait for the child; True when the PDF is written.

        Returns
        -------
        bool
            False when the layout it started from is stale (a figure it waits for could not be drawn, or is
            not the size the layout assumed): the caller renders again from the final HTML.

        Raises
        ------
        ReportError
            WeasyPrint failed, or the child was killed (a signal: out of memory?).
        """
        chunks = []
        try:
            while chunk := os.read(self._fd, 65536):
                chunks.append(chunk)
            _, status = os.waitpid(self.pid, 0)
        except BaseException:  # Ctrl-C while waiting: stop the child too
            self.kill()
            raise
        finally:
            self._close()
        message = b"".join(chunks).decode("utf-8", "replace")
        if os.WIFSIGNALED(status):
            raise ReportError(f"the PDF renderer (WeasyPrint, process {self.pid}) was stopped by signal "
                              f"{os.WTERMSIG(status)} (out of memory?)")
        code = os.waitstatus_to_exitcode(status)
        if code == _EXIT_STALE:
            log.debug("PDF layout stale (%s): rendered again", message)
            return False
        if code != 0:
            raise ReportError(message if message.startswith("WeasyPrint") else
                              f"WeasyPrint failed to render the PDF: {message}")
        return True

    def kill(self) -> None:
        """Stop the child (if still running) and reap it."""
        if self._done:
            return
        try:
            os.kill(self.pid, signal.SIGKILL)
            os.waitpid(self.pid, 0)
        except (ProcessLookupError, ChildProcessError):
            pass
        self._close()

    def _close(self) -> None:
        if not self._done:
            self._done = True
            os.close(self._fd)


#: Exit status of a rendering child whose layout is stale (see :meth:`PdfJob.wait`).
_EXIT_STALE = 3


class _StaleLayout(Exception):  # noqa: N818 - an outcome, not a failure: the PDF is rendered again
    """A figure the child waited for was not drawn as the layout assumed."""


def _start_child(weasyprint, html_text: str, base_url, out: Path, figures: _LaterFigures | None = None) -> PdfJob:
    """Render in a forked child: the OS frees WeasyPrint's ~300 MB at once when it exits.

    In the parent those objects are cyclic garbage: collecting them costs ~0.9 s after every rendering, and
    until then every collection of a caller that renders again walks them (a second ``write_report`` in the
    same process was ~20 % slower). The child freezes what it inherits (``gc.freeze``: never walked, no
    copy-on-write of the parent's pages) and runs without the cyclic collector (peak memory measured
    +8 %, 377 MB against 349 MB for the whole report); it reports its outcome through a pipe.
    """
    read_fd, write_fd = os.pipe()
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child (its effect, the PDF and its errors, is tested)
        code, message = 0, b"ok"
        try:
            os.close(read_fd)
            if figures is not None:
                from labsuite.processes import die_with_parent

                die_with_parent(parent)  # it may wait for figures: it must not outlive the report
            gc.freeze()
            gc.disable()
            _render(weasyprint, html_text, base_url, out, figures)
        except _StaleLayout as exc:
            code, message = _EXIT_STALE, str(exc).encode("utf-8", "replace")[:_MAX_MESSAGE]
        except BaseException as exc:  # noqa: BLE001 - everything goes back to the parent
            code, message = 1, str(exc).encode("utf-8", "replace")[:_MAX_MESSAGE]
        try:
            os.write(write_fd, message)
        finally:
            os._exit(code)
    os.close(write_fd)
    return PdfJob(pid, read_fd, out)


def start_html_to_pdf(html_text: str, path: str | Path, *, figures_dir: str | Path) -> PdfJob | None:
    """Start rendering ``html_text`` to a PDF in a forked child, before its figures are drawn.

    The HTML holds a :func:`placeholder_png` (the figure's size in pixels, and its number) for every figure
    still being drawn; the child lays out and paints every page, then waits for ``<figures_dir>/<number>.png``
    (``<number>.err``: the figure failed) and puts its pixels in place of the placeholder's.

    Parameters
    ----------
    html_text : str
        Self-contained print HTML (figures as ``data:`` URIs, placeholders among them).
    path : path
        Output PDF file.
    figures_dir : path
        Where the figure workers put each PNG (written to a temporary name, then renamed: a PNG there is
        complete).

    Returns
    -------
    PdfJob or None
        None when the PDF cannot be rendered in the background here (no WeasyPrint, not Linux, other threads
        running, ``LABSUITE_PDF_IN_PROCESS``, a WeasyPrint without the image hook): render the final HTML then.
    """
    try:
        import weasyprint
    except (ImportError, OSError):
        return None
    if not _can_fork() or _png_data_hook(weasyprint)[1] is None:
        return None
    _quiet_engine_logs()
    return _start_child(weasyprint, html_text, None, Path(path), _LaterFigures(Path(figures_dir), os.getpid()))


#: Private ancillary PNG chunk of a :func:`placeholder_png`: the number of the figure drawn later (uint32).
_LATER_CHUNK = b"lbFg"
#: Period at which a rendering child looks for a figure it waits for, s.
_POLL_S = 0.01


def _chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)


@functools.lru_cache(maxsize=16)
def _black_idat(width_px: int, height_px: int) -> bytes:
    return zlib.compress(b"\0" * ((3 * width_px + 1) * height_px), 1)


def placeholder_png(number: int, width_px: int, height_px: int) -> bytes:
    """A valid black 8-bit RGB PNG of the figure's size that names the figure drawn later (:data:`_LATER_CHUNK`).

    WeasyPrint reads only the size of an image to lay a page out; the pixels are taken when the PDF is written,
    and :func:`start_html_to_pdf`'s child takes them from the drawn figure then.
    """
    if width_px <= 0 or height_px <= 0 or number < 0:
        raise ValueError(f"placeholder {number}: size {width_px} x {height_px} px: expected positive numbers")
    ihdr = struct.pack(">IIBBBBB", width_px, height_px, 8, 2, 0, 0, 0)
    return (_PNG_SIGNATURE + _chunk(b"IHDR", ihdr) + _chunk(_LATER_CHUNK, struct.pack(">I", number))
            + _chunk(b"IDAT", _black_idat(width_px, height_px)) + _chunk(b"IEND", b""))


def _png_header(data: bytes) -> tuple[tuple[int, ...] | None, int | None]:
    """(IHDR fields, number of a placeholder or None) of a PNG; (None, None) when it does not open with an IHDR.
    A placeholder's :data:`_LATER_CHUNK` follows its IHDR."""
    chunks = _png_chunks(data)
    kind, body = next(chunks)
    if kind != b"IHDR":
        return None, None
    kind, later = next(chunks, (None, b""))
    number = struct.unpack(">I", later)[0] if kind == _LATER_CHUNK and len(later) == 4 else None
    return struct.unpack(">IIBBBBB", body), number


class _LaterFigures:
    """The rendering child's side of the figures drawn later: waits for each, checks its size, keeps count."""

    def __init__(self, folder: Path, parent_pid: int):
        self.folder, self.parent_pid = folder, parent_pid
        self.resolved: set[int] = set()

    def resolve(self, data: bytes) -> bytes:
        """The drawn figure for a placeholder (``data`` itself for any other PNG)."""
        ihdr, number = _png_header(data)
        if number is None:
            return data
        png, err = self.folder / f"{number}.png", self.folder / f"{number}.err"
        while not png.exists():
            if err.exists():
                raise _StaleLayout(f"figure {number} could not be drawn")
            if os.getppid() != self.parent_pid:
                os._exit(1)  # the report is gone: nobody will read this PDF
            time.sleep(_POLL_S)
        real = png.read_bytes()
        got, _ = _png_header(real)
        if got != ihdr:
            raise _StaleLayout(f"figure {number} is {got} (width, height, depth, colour, ...), the layout "
                               f"assumed {ihdr}")
        self.resolved.add(number)
        return real

    def check_all_resolved(self, images: dict[str, tuple[str, bytes]]) -> None:
        """Every placeholder of the HTML was replaced (else a black image would stand in the PDF)."""
        wanted = {n for _, body in images.values() if (n := _png_header(body)[1]) is not None}
        if wanted - self.resolved:
            raise _StaleLayout(f"placeholders {sorted(wanted - self.resolved)} were not replaced")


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
