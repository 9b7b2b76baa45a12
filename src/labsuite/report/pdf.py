"""Self-contained report HTML -> PDF with WeasyPrint (print CSS: A4, page numbers, TOC page references)."""

from __future__ import annotations

import logging
from pathlib import Path

from labsuite.errors import LabsuiteError

__all__ = ["html_to_pdf", "weasyprint_available", "ReportError"]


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

    fetcher = _data_only_fetcher(weasyprint)
    # WeasyPrint and fontTools log font subsetting chatter at INFO/WARNING; keep it out of the user's console.
    for name in ("weasyprint", "fontTools"):
        logging.getLogger(name).setLevel(logging.ERROR)
    out = Path(path)
    try:
        doc = weasyprint.HTML(string=html_text, base_url=str(base_url) if base_url else None,
                              url_fetcher=fetcher)
        doc.write_pdf(out)
    except ReportError:
        raise
    except Exception as exc:  # noqa: BLE001 - any engine failure becomes one clear error
        raise ReportError(f"WeasyPrint failed to render the PDF: {exc}") from exc
    return out


def _data_only_fetcher(weasyprint):
    """A URL fetcher that serves ``data:`` URIs only (a report must be self-contained; no network)."""
    urls = weasyprint.urls
    if hasattr(urls, "URLFetcher"):  # WeasyPrint >= 66
        return urls.URLFetcher(allowed_protocols={"data"}, fail_on_errors=True)

    def fetch(url: str, *args, **kwargs):  # pragma: no cover - older WeasyPrint
        if not url.startswith("data:"):
            raise ReportError(f"the report tried to fetch {url!r}; a report must be self-contained")
        return urls.default_url_fetcher(url, *args, **kwargs)

    return fetch
