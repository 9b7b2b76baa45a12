"""Render a written report to PNG images to look at it as a reader would (issue 12).

PDF pages with ``pdftoppm`` (poppler-utils), the HTML in headless Chromium (one screenshot per anchor: the
page scrolled to that element). Prints the files it wrote and how long each tool took::

    python benchmarks/look_report.py reports/lab-es --pages 1-3,17 --anchor exp-guide-3-2-4-linearization
    python benchmarks/look_report.py reports/lab-es --all-pages --dpi 50   # every page, small

Nothing is checked here (``tests/integration/test_report_reader.py`` does the automatic checks); the images
are for a human, or a reviewer's image viewer.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                  "--hide-scrollbars")


def _chromium() -> str | None:
    return next((p for p in (shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")) if p), None)


def pdf_pages(pdf: Path, out: Path, *, pages: list[tuple[int, int]] | None, dpi: int) -> list[Path]:
    """PNG of the pages ``pages`` (1-based inclusive ranges; None: all) of ``pdf`` into ``out``."""
    if shutil.which("pdftoppm") is None:
        print("pdftoppm not found (apt-get install poppler-utils): PDF pages skipped", file=sys.stderr)
        return []
    ranges = pages or [(1, 10_000)]
    for first, last in ranges:
        subprocess.run(["pdftoppm", "-r", str(dpi), "-png", "-f", str(first), "-l", str(last), str(pdf),
                        str(out / "page")], check=True, capture_output=True)
    return sorted(out.glob("page-*.png"))


def html_shots(html: Path, out: Path, *, anchors: list[str], width: int, height: int) -> list[Path]:
    """A Chromium screenshot of ``html`` scrolled to each anchor (the top of the page for ``""``)."""
    exe = _chromium()
    if exe is None:
        print("chromium not found: HTML screenshots skipped", file=sys.stderr)
        return []
    shots = []
    text = html.read_text(encoding="utf-8")
    for anchor in anchors or [""]:
        target = out / f"html-{anchor or 'top'}.png"
        # headless screenshots capture the top of the page whatever the URL fragment or scrolling: a copy
        # hides everything before the element (its ancestors' earlier siblings)
        probe = ("<script>(function () { var e = document.getElementById(" f"{anchor!r}" ");"
                 " for (; e && e.parentElement; e = e.parentElement) { var s = e.previousElementSibling;"
                 " for (; s; s = s.previousElementSibling) { if (s.tagName !== 'STYLE') s.style.display = 'none'; }"
                 " } })();</script>") if anchor else ""
        page = out / f".look-{anchor or 'top'}.html"
        page.write_text(text.replace("</body>", probe + "</body>", 1), encoding="utf-8")
        try:
            subprocess.run([exe, *CHROMIUM_FLAGS, "--virtual-time-budget=4000", f"--screenshot={target}",
                            f"--window-size={width},{height}", page.resolve().as_uri()],
                           check=True, capture_output=True, timeout=120)
        finally:
            page.unlink()
        shots.append(target)
    return shots


def _ranges(text: str) -> list[tuple[int, int]]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.append((int(a), int(b or a)))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report_dir", type=Path, help="a directory written by `labsuite report`")
    ap.add_argument("--out", type=Path, default=None, help="where to write the PNGs (default: REPORT_DIR/look)")
    ap.add_argument("--pages", default="1-3", help="PDF pages, e.g. 1-3,17,20-22 (default: 1-3)")
    ap.add_argument("--all-pages", action="store_true", help="every PDF page")
    ap.add_argument("--dpi", type=int, default=70, help="PDF rendering resolution (default: 70)")
    ap.add_argument("--anchor", action="append", default=[], help="HTML element id to screenshot; repeatable")
    ap.add_argument("--window-size", default="1100,1400", help="Chromium window WIDTH,HEIGHT in px")
    args = ap.parse_args(argv)
    out = args.out or args.report_dir / "look"
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("*.png"):
        old.unlink()
    w, h = (int(v) for v in args.window_size.split(","))
    t0 = time.perf_counter()
    pdf = args.report_dir / "report.pdf"
    pngs = pdf_pages(pdf, out, pages=None if args.all_pages else _ranges(args.pages), dpi=args.dpi) \
        if pdf.exists() else []
    t1 = time.perf_counter()
    shots = html_shots(args.report_dir / "report.html", out, anchors=args.anchor, width=w, height=h)
    t2 = time.perf_counter()
    for p in [*pngs, *shots]:
        print(p)
    print(f"pdftoppm {t1 - t0:.1f} s ({len(pngs)} pages), chromium {t2 - t1:.1f} s ({len(shots)} screenshots)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
