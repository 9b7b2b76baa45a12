"""The report checked as a reader would: report.html in headless Chromium, report.pdf as page images.

Both tests render the hand-made fixture results of ``tests/unit/report/conftest.py`` (test data only).
They need Debian's ``chromium`` and ``poppler-utils`` (``pdftoppm``, ``pdfinfo``); without them they are
skipped with that reason (CI installs both).
"""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

_CONFTEST = Path(__file__).resolve().parents[1] / "unit" / "report" / "conftest.py"
_spec = importlib.util.spec_from_file_location("_report_fixtures", _CONFTEST)
_fixtures = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_fixtures)

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
PDFTOPPM = shutil.which("pdftoppm")
PDFINFO = shutil.which("pdfinfo")
PDFTOTEXT = shutil.which("pdftotext")

# Injected at the top of <head> of a copy of report.html: records every error event (scripts and failed
# resources, capture phase) and console.error call, then after "load" writes a JSON marker into the DOM
# with the images that are not displayed (not decoded, or laid out smaller than 50 x 50 px).
PROBE = """<script>
window.__errs = [];
window.addEventListener('error', function (e) {
  window.__errs.push('error: ' + (e.message || (e.target && (e.target.src || e.target.href)) || 'resource'));
}, true);
(function () { var o = console.error; console.error = function () {
  window.__errs.push('console: ' + Array.prototype.join.call(arguments, ' ')); o.apply(console, arguments); }; })();
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var bad = imgs.filter(function (i) { var r = i.getBoundingClientRect();
    return !(i.complete && i.naturalWidth > 0 && r.width > 50 && r.height > 50); })
    .map(function (i) { return i.getAttribute('data-figure') || i.getAttribute('alt'); });
  var m = document.createElement('pre'); m.id = 'labsuite-probe';
  m.textContent = JSON.stringify({images: imgs.length, bad: bad, errors: window.__errs});
  document.body.appendChild(m);
});
</script>"""


@pytest.fixture(scope="module")
def report(tmp_path_factory, monkeypatch_module):
    import labsuite.report.build as build
    from labsuite.report.catalog import load_catalog

    def catalog(lang):
        cat = load_catalog(lang)
        cat.messages = {**cat.messages, **_fixtures.TEST_MESSAGES}
        return cat

    monkeypatch_module.setattr(build, "load_catalog", catalog)
    out = tmp_path_factory.mktemp("report") / "lab-es"
    return build.write_report(_fixtures.make_results(), out, lang="es", pdf=PDFTOPPM is not None,
                              command="labsuite report --lang es")


@pytest.fixture(scope="module")
def monkeypatch_module():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()


def _probe(html_file: Path, tmp: Path) -> dict:
    page = tmp / (html_file.stem + "-probe.html")
    page.write_text(html_file.read_text(encoding="utf-8").replace("<head>", "<head>" + PROBE, 1), encoding="utf-8")
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-component-update", "--no-first-run", f"--user-data-dir={tmp / 'chromium-profile'}",
           "--enable-logging=stderr", "--v=0", "--virtual-time-budget=10000", "--dump-dom", page.as_uri()]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    m = re.search(r'<pre id="labsuite-probe">([^<]*)</pre>', proc.stdout)
    assert m, "the probe did not run (page did not finish loading): " + proc.stderr[-2000:]
    data = json.loads(m.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    data["console"] = [ln for ln in proc.stderr.splitlines() if "CONSOLE" in ln or "Uncaught" in ln]
    return data


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium not installed (Debian package: chromium)")
def test_html_loads_without_errors_and_every_figure_is_displayed(report, tmp_path):
    data = _probe(report.html, tmp_path)
    n_figures = len(json.loads(report.results.read_text(encoding="utf-8"))["figures"])
    assert data["images"] == n_figures == 3
    assert data["bad"] == [] and data["errors"] == [] and data["console"] == []

    # The check can fail: a copy with one corrupted figure and a script error is caught.
    broken = tmp_path / "broken.html"
    text = report.html.read_text(encoding="utf-8")
    text = re.sub(r'src="data:image/svg\+xml;base64,[^"]*"', 'src="data:image/svg+xml;base64,AAAA"', text, count=1)
    broken.write_text(text.replace("</body>", "<script>undefinedFunction();</script></body>"), encoding="utf-8")
    bad = _probe(broken, tmp_path)
    assert bad["bad"] == ["1"] and any("undefinedFunction" in e for e in bad["errors"])


@pytest.mark.skipif(PDFTOPPM is None or PDFINFO is None or PDFTOTEXT is None,
                    reason="pdftoppm/pdfinfo/pdftotext not installed (Debian package: poppler-utils)")
def test_pdf_pages_are_all_non_blank(report, tmp_path):
    import matplotlib.image as mpimg

    info = subprocess.run([PDFINFO, str(report.pdf)], capture_output=True, text=True, check=True).stdout
    pages = int(re.search(r"^Pages:\s+(\d+)", info, re.MULTILINE).group(1))
    # title + contents + six chapters, each starting on a new page: at least 8 pages; the fixture is small,
    # so more than 40 would mean a layout runaway (e.g. a table split one row per page).
    assert 8 <= pages <= 40, pages
    subprocess.run([PDFTOPPM, "-r", "30", "-png", str(report.pdf), str(tmp_path / "page")], check=True,
                   timeout=120)
    images = sorted(tmp_path.glob("page-*.png"))
    assert len(images) == pages
    for img_path in images:
        img = mpimg.imread(img_path)
        ink = (img[..., :3].mean(axis=2) < 0.85).mean()
        # Every page has at least a heading or a page number: > 0.1 % dark pixels at 30 dpi; blank = 0.
        assert ink > 1e-3, f"{img_path.name} is blank ({ink:.2e} dark pixels)"
    text = subprocess.run([PDFTOTEXT, str(report.pdf), "-"], capture_output=True, text=True, check=True).stdout
    assert "Índice" in text and "Figura 1." in text and "2 / " in text  # toc, captions, page numbers
