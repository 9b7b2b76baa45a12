"""Experiment results -> document model -> self-contained HTML (jinja2).

:func:`build_document` turns the experiments' results (plus the plant models) into a
:class:`Document`: numbered chapters, sections, figures (rendered to SVG, embedded as ``data:`` URIs so
the HTML needs no other file and no network), tables and translated findings, all cross-referenced.
:func:`render_html` fills the templates of ``templates/`` (one per section) with it. Language is only a
catalog and template concern: the same document is built for ``es`` and ``en``.
"""

from __future__ import annotations

import base64
import datetime as _dt
import functools
import hashlib
import html
import importlib.metadata
import json
import logging
import math
import platform
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import jinja2
from markupsafe import Markup

from labsuite.experiments.results import ExperimentResult, FigureSpec, Table, to_jsonable
from labsuite.report.catalog import Catalog, load_catalog

__all__ = [
    "CONCEPTS", "CONCEPT_ITEMS", "concept_of_key", "CHAPTERS", "FigureView", "TableView", "ExperimentView",
    "Chapter", "Document", "render_figures", "paper_rows", "run_hashes",
    "build_document", "render_html", "format_number", "chapter_of", "software_versions", "template_dir",
    "column_widths", "table_fit",
]

log = logging.getLogger(__name__)

#: The six concepts of the guide's section 3.1, in the guide's order (catalog keys ``concept.<key>.*``).
CONCEPTS = ("stabilizable", "detectable", "kalman_decomposition", "separation_principle", "lqr_margins", "ltr")

#: Which findings / tables / figures of a concepts-chapter experiment illustrate which concept: an item
#: whose key (finding key, table or figure caption key) starts with one of the prefixes is shown under
#: that concept; the rest is shown after the six concepts.
CONCEPT_ITEMS: dict[str, tuple[str, ...]] = {
    "stabilizable": ("concepts.stabilizable", "concepts.not_stabilizable"),
    "detectable": ("concepts.detectable", "concepts.not_detectable"),
    "kalman_decomposition": ("concepts.kalman_decomposition", "concepts.decomposition_vs_pbh",
                             "tab.concepts.kalman_decomposition", "tab.structure.modes"),
    "separation_principle": ("concepts.separation",),
    "lqr_margins": ("concepts.lqr_margins", "tab.concepts.lqr_margins", "fig.concepts.return_difference"),
    "ltr": ("concepts.ltr", "tab.concepts.ltr", "fig.concepts.ltr"),
}


def concept_of_key(key: str) -> str | None:
    """The concept whose :data:`CONCEPT_ITEMS` prefixes match ``key`` (None if none)."""
    for c, prefixes in CONCEPT_ITEMS.items():
        if any(key == p or key.startswith(p + ".") for p in prefixes):
            return c
    return None


#: Chapter keys in report order (catalog keys ``chapter.<key>``); experiments go to the chapter
#: :func:`chapter_of` gives their ``section``.
CHAPTERS = ("concepts", "model", "simulation", "rig", "paper", "paper_on_guide", "other", "conclusions",
            "appendix")

#: Packages whose versions the appendix lists.
VERSIONED_PACKAGES = ("labsuite", "numpy", "scipy", "casadi", "fmpy", "control", "cvxpy", "clarabel", "scs",
                      "matplotlib", "jinja2", "weasyprint")


def template_dir() -> Path:
    """Directory of the shipped jinja2 templates (package data)."""
    return Path(__file__).resolve().parent / "templates"


# -- formatting ---------------------------------------------------------------------------------
def format_number(value: Any, *, digits: int = 4) -> Markup:
    """Format one number for a table cell: ints as they are, floats with ``digits`` significant digits.

    Very large or small magnitudes use ``a×10^b`` (HTML superscript); ``None``/NaN -> an em dash;
    booleans -> ✓ / ✗; strings are escaped unchanged.
    """
    if value is None:
        return Markup("—")
    if isinstance(value, bool):
        return Markup("✓") if value else Markup("✗")
    if isinstance(value, int):
        return Markup(html.escape(f"{value:d}"))
    if isinstance(value, float):
        if not math.isfinite(value):
            return Markup("—") if math.isnan(value) else Markup("∞" if value > 0 else "−∞")
        if value == 0.0:
            return Markup("0")
        mag = abs(value)
        if 1e-3 <= mag < 1e5:
            text = f"{value:.{digits}g}"
            return Markup(text.replace("-", "−"))
        mant, _, exp = f"{value:.{digits - 1}e}".partition("e")
        mant = mant.rstrip("0").rstrip(".")
        return Markup(f"{mant.replace('-', '−')}×10<sup>{int(exp)}</sup>")
    if isinstance(value, Mapping) and set(value) == {"re", "im"}:
        re_, im = value["re"], value["im"]
        sign = "−" if (im or 0) < 0 else "+"
        return Markup(f"{format_number(re_, digits=digits)} {sign} {format_number(abs(im or 0), digits=digits)}j")
    if isinstance(value, Sequence) and not isinstance(value, str):
        return Markup(", ").join(format_number(v, digits=digits) for v in value)
    return Markup(html.escape(str(value)))


def _slug(text: str) -> str:
    return re.sub(r"[^a-zA-Z0-9]+", "-", text).strip("-").lower()


def _section_key(section: str) -> tuple:
    """Natural sort key of a section string (``"guide-3.2.10"`` after ``"guide-3.2.9"``)."""
    return tuple((0, int(p)) if p.isdigit() else (1, p) for p in re.split(r"[^a-zA-Z0-9]+|(?<=\D)(?=\d)", section)
                 if p)


def chapter_of(section: str) -> str:
    """Chapter key of an experiment's ``section``.

    ``guide-3.1[.k]`` -> concepts, ``guide-2*``/``model*`` -> model, ``guide-3.2*`` -> simulation,
    ``guide-3.3*``/``rig*`` -> rig, ``paper-on-guide*`` -> paper_on_guide, ``paper*`` -> paper, anything
    else -> other.
    """
    s = section.strip().lower().replace(" ", "-")
    if re.match(r"guide-?3[.-]1(\D|$)", s):
        return "concepts"
    if re.match(r"guide-?2(\D|$)", s) or s.startswith("model"):
        return "model"
    if re.match(r"guide-?3[.-]2(\D|$)", s):
        return "simulation"
    if re.match(r"guide-?3[.-]3(\D|$)", s) or s.startswith("rig"):
        return "rig"
    if s.startswith("paper-on-guide"):  # the paper's method on the guide's plant (twin-delay-pi)
        return "paper_on_guide"
    if s.startswith("paper"):
        return "paper"
    return "other"


def concept_of(result: ExperimentResult) -> str | None:
    """Concept key an experiment of the concepts chapter illustrates (``meta["concept"]`` or ``guide-3.1.k``)."""
    c = result.meta.get("concept") if isinstance(result.meta, Mapping) else None
    if isinstance(c, str) and c in CONCEPTS:
        return c
    m = re.match(r"guide-?3[.-]1[.-](\d+)", result.section.strip().lower().replace(" ", "-"))
    if m and 1 <= int(m.group(1)) <= len(CONCEPTS):
        return CONCEPTS[int(m.group(1)) - 1]
    return None


# -- views --------------------------------------------------------------------------------------
@dataclass
class FigureView:
    """A numbered, rendered figure."""

    id: str
    number: int
    key: str
    experiment: str
    caption: Markup
    svg: bytes
    file: str
    png: bytes | None = None
    caption_key: str = ""
    #: Number of the figure in the :class:`~labsuite.report.farm.FigureFarm` still drawing it (None: drawn).
    pending: int | None = None
    #: Size of its PNG in pixels, known before it is drawn (:func:`labsuite.report.figures.png_size_px`).
    size_px: tuple[int, int] | None = None

    @property
    def data_uri(self) -> str:
        """The SVG as a ``data:`` URI (self-contained HTML)."""
        if self.pending is not None:
            raise RuntimeError(f"figure {self.id} is still being drawn (Document.finish_figures first)")
        return "data:image/svg+xml;base64," + base64.b64encode(self.svg).decode("ascii")

    @property
    def print_data_uri(self) -> str:
        """The image for the PDF: the PNG when rendered (WeasyPrint draws it much faster), else the SVG; for a
        figure still being drawn, a placeholder PNG of its size that the PDF renderer replaces by the figure
        (:func:`labsuite.report.pdf.placeholder_png`)."""
        if self.pending is not None:
            from labsuite.report.pdf import placeholder_png

            w, h = self.size_px or (1, 1)
            return "data:image/png;base64," + base64.b64encode(placeholder_png(self.pending, w, h)).decode("ascii")
        if self.png is None:
            return self.data_uri
        return "data:image/png;base64," + base64.b64encode(self.png).decode("ascii")


@dataclass
class TableView:
    """A numbered table with formatted cells."""

    id: str
    number: int
    key: str
    caption: Markup
    header: list[Markup]
    rows: list[list[Markup]]
    numeric: list[bool]
    caption_key: str = ""
    widths: list[float] = field(default_factory=list)
    #: Per column: typeset mathematics (wide, wraps at operators).
    math: list[bool] = field(default_factory=list)

    #: Font class of a wide table (:func:`table_fit`: ``""``, ``"compact"`` or ``"dense"``).
    font_class: str = ""

    def __post_init__(self) -> None:
        if not self.widths:
            self.widths, fit = table_fit(self.header, self.rows, self.numeric, self.math)
            self.font_class = self.font_class or fit


@dataclass
class ExperimentView:
    """One experiment as the templates see it."""

    id: str
    number: str
    name: str
    title: Markup
    section: str
    status: str
    error: str | None
    figures: list[FigureView]
    tables: list[TableView]
    findings: list[Markup]
    numbers: Mapping[str, Any]
    meta: Mapping[str, Any]
    concept: str | None = None
    finding_keys: list[str] = field(default_factory=list)
    #: The guide's explicit question this experiment answers (catalog ``question.<section slug>``), or None.
    question: Markup | None = None

    def items_for(self, concept: str | None) -> dict[str, list[Any]]:
        """Findings, figures and tables of this experiment that illustrate ``concept`` (None: unmapped ones)."""
        return {"findings": [f for f, k in zip(self.findings, self.finding_keys, strict=False)
                             if concept_of_key(k) == concept],
                "figures": [f for f in self.figures if concept_of_key(f.caption_key) == concept],
                "tables": [t for t in self.tables if concept_of_key(t.caption_key) == concept]}

    @property
    def failed(self) -> bool:
        """Whether the experiment failed."""
        return self.status != "ok"


@dataclass
class Chapter:
    """A numbered chapter (one template each)."""

    key: str
    id: str
    number: str
    title: Markup
    template: str
    experiments: list[ExperimentView] = field(default_factory=list)
    sections: list[tuple[str, str, Markup]] = field(default_factory=list)  # (id, number, title) for the TOC
    extra_tables: dict[str, Any] = field(default_factory=dict)  # tables the chapter itself builds


@dataclass(frozen=True)
class ReportInfo:
    """The title page's data (``labsuite report --author ... --course ...`` or ``--report-config FILE``).

    Attributes
    ----------
    authors : tuple of str
        Authors, in order (empty: the title page says none was given).
    course, experiment, institution : str or None
        None: the catalog's default (the guide's course, experiment and department).
    date : str or None
        Date printed on the title page (None: the generation date, UTC).
    """

    authors: tuple[str, ...] = ()
    course: str | None = None
    experiment: str | None = None
    institution: str | None = None
    date: str | None = None


@dataclass
class Document:
    """Everything the templates need; also the source of ``results.json``."""

    lang: str
    catalog: Catalog
    title: Markup
    command: str
    generated_utc: str
    chapters: list[Chapter]
    experiments: dict[str, ExperimentView]
    figures: list[FigureView]
    tables: list[TableView]
    models: list[dict[str, Any]]
    versions: dict[str, str]
    results: dict[str, ExperimentResult]
    paper: dict[str, Any]
    #: The student's specs (``report --spec``): name, file, based_on, anchor id of the section.
    student_specs: list[dict[str, Any]] = field(default_factory=list)
    #: Title-page data (course, experiment, institution, authors, date).
    info: ReportInfo | None = None
    #: The conclusions chapter (:mod:`labsuite.report.conclusions`).
    conclusions: Any = None
    #: The annex files (:func:`labsuite.report.annex.annex_files`), copied into the report directory.
    annex: list[Any] = field(default_factory=list)
    #: Equation block -> [(caption, typeset equation)] (:mod:`labsuite.report.equations`).
    equations: dict[str, list[tuple[Markup, Markup]]] = field(default_factory=dict)
    #: The figures still being drawn (``build_document(defer_figures=True)``); see :meth:`finish_figures`.
    farm: Any = None

    def finish_figures(self) -> dict[tuple[str, str], str]:
        """Wait for the figures still being drawn and put them in their views.

        Returns
        -------
        dict
            ``(experiment, figure key) -> error message`` of the figures that could not be drawn (empty: the
            document is complete). When not empty, the document's numbering assumed they would be drawn: build
            it again with ``figure_images=`` (:func:`build_document`), as :func:`labsuite.report.build.write_report`
            does.
        """
        if self.farm is None:
            return {}
        drawn = self.farm.wait()
        failed = {}
        for f in self.figures:
            if f.pending is None:
                continue
            img = drawn[f.pending]
            if isinstance(img, str):
                failed[(f.experiment, f.key)] = img
                continue
            f.svg, f.png, f.pending = img["svg"], img.get("png"), None
        return failed

    @property
    def failed(self) -> list[ExperimentView]:
        """Experiments that failed."""
        return [e for e in self.experiments.values() if e.failed]

    @property
    def cut_short(self) -> list[tuple[ExperimentView, str, float]]:
        """Simulation runs that stopped before the end of their horizon: ``(experiment, verdict key, fraction
        of the horizon simulated)`` for every failed verdict of the criterion :data:`COMPLETES_CRITERION`."""
        out = []
        for name, ev in self.experiments.items():
            res = self.results.get(name)
            for v in getattr(res, "verdicts", ()):
                if v.criterion == COMPLETES_CRITERION and not v.passed:
                    out.append((ev, v.key, v.value))
        return out


# -- helpers --------------------------------------------------------------------------------------
def software_versions() -> dict[str, str]:
    """Python, platform and the versions of :data:`VERSIONED_PACKAGES` (``"not installed"`` when absent)."""
    out = {"python": platform.python_version(), "platform": platform.platform(terse=True)}
    for pkg in VERSIONED_PACKAGES:
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


@functools.lru_cache(maxsize=4)
def _figure_code_digest(path: str) -> str:
    """SHA-256 of the figure renderer's source (``report/figures.py``)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def figure_digest(spec: FigureSpec) -> str:
    """SHA-256 of a figure's full content (data, labels, styles): the key of the rendered-figure cache."""
    import numpy as np

    from labsuite.report import figures
    from labsuite.report.figures import STYLE

    h = hashlib.sha256()
    h.update(_figure_code_digest(figures.__file__).encode())  # a change of the renderer redraws every figure
    h.update(repr(sorted((k, str(v)) for k, v in STYLE.items())).encode())
    h.update(repr((spec.key, spec.ncols)).encode())
    for p in spec.panels:
        h.update(repr((p.xlabel, p.ylabel, p.title, p.kind, p.categories, p.hlines)).encode())
        if p.z is not None:
            h.update(np.ascontiguousarray(p.z, dtype=float).tobytes())
        for ln in p.lines:
            h.update(repr((ln.label, ln.style)).encode())
            h.update(np.ascontiguousarray(ln.x, dtype=float).tobytes())
            h.update(np.ascontiguousarray(ln.y, dtype=float).tobytes())
    return h.hexdigest()


def _cache_paths(spec: FigureSpec, formats: Sequence[str], cache: Path | None) -> dict[str, Path]:
    """Where ``spec``'s drawings live in the rendered-figure cache (``<digest>.<format>``; empty without a cache)."""
    if cache is None:
        return {}
    digest = figure_digest(spec)
    return {fmt: cache / f"{digest}.{fmt}" for fmt in formats}


def _read_cached(paths: Mapping[str, Path]) -> dict[str, bytes] | None:
    """The cached drawings at ``paths`` when every format is there, else None."""
    if paths and all(p.exists() for p in paths.values()):
        return {fmt: p.read_bytes() for fmt, p in paths.items()}
    return None


def _render_cached(spec: FigureSpec, formats: Sequence[str], paths: Mapping[str, Path]) -> dict[str, bytes]:
    """Render one figure in ``formats``, through the rendered-figure cache at ``paths`` (:func:`_cache_paths`)."""
    from labsuite.report.farm import write_atomic
    from labsuite.report.figures import render_formats

    cached = _read_cached(paths)
    if cached is not None:
        return cached
    data = render_formats(spec, formats=tuple(formats))
    for fmt, path in paths.items():
        write_atomic(path, data[fmt])
    return data


def _render_job(args: tuple[FigureSpec, tuple[str, ...], Mapping[str, Path]]) -> dict[str, bytes] | str:
    spec, formats, paths = args
    try:
        return _render_cached(spec, formats, paths)
    except Exception as exc:  # noqa: BLE001 - reported per figure by the caller
        return f"{type(exc).__name__}: {exc}"


def render_figures(specs: Sequence[FigureSpec], *, formats: Sequence[str] = ("svg",),
                   cache_dir: str | Path | None = None, workers: int = 1) -> list[dict[str, bytes] | str]:
    """Render many figures (in ``workers`` processes when more than one is not cached).

    Returns, per spec, ``{fmt: bytes}`` or the error message of a figure that could not be drawn.
    """
    cache = Path(cache_dir) if cache_dir is not None else None
    jobs = [(spec, tuple(formats), _cache_paths(spec, formats, cache)) for spec in specs]
    todo = [j for j in jobs if not (j[2] and all(p.exists() for p in j[2].values()))]
    import multiprocessing as mp

    # Forked workers inherit the loaded modules (fast start); where fork is unavailable, render serially.
    if workers > 1 and len(todo) > 2 and "fork" in mp.get_all_start_methods():
        from labsuite.processes import process_pool

        with process_pool(min(workers, len(todo)), mp_context=mp.get_context("fork")) as pool:
            return list(pool.map(_render_job, jobs, chunksize=1))
    return [_render_job(j) for j in jobs]


def _figure_images(results: Mapping[str, ExperimentResult], cat: Catalog, *, formats: tuple[str, ...],
                   figure_cache: str | Path | None, workers: int, defer: bool,
                   given: Mapping[tuple[str, str], Any]) -> tuple[dict[tuple[str, str], Any], Any]:
    """The figures of ``results``: ``(experiment, key) -> {format: bytes}``, an error message, or (``defer``)
    ``{"pending": number, "size_px": (w, h)}`` for one a :class:`~labsuite.report.farm.FigureFarm` is drawing."""
    from labsuite.report.farm import MAX_FIGURES, FigureFarm, farm_available
    from labsuite.report.figures import png_size_px

    keys = [(r.name, s) for r in results.values() for s in r.figures if (r.name, s.key) not in given]
    specs = [localize_figure(cat, s) for _, s in keys]
    images: dict[tuple[str, str], Any] = dict(given)
    cache = Path(figure_cache) if figure_cache is not None else None
    todo = []
    if defer and "png" in formats and farm_available() and 0 < len(specs) <= MAX_FIGURES:
        for (name, s), spec in zip(keys, specs, strict=True):
            paths = _cache_paths(spec, formats, cache)
            cached = _read_cached(paths)
            if cached is not None:
                images[(name, s.key)] = cached
            else:
                images[(name, s.key)] = {"pending": len(todo), "size_px": png_size_px(spec)}
                todo.append((len(todo), spec, paths))
        return images, (FigureFarm(todo, formats=formats, workers=workers) if todo else None)
    rendered = render_figures(specs, formats=formats, cache_dir=figure_cache, workers=workers)
    images.update({(name, s.key): img for (name, s), img in zip(keys, rendered, strict=True)})
    return images, None


def _caption(cat: Catalog, key: str, params: Mapping[str, Any]) -> Markup:
    return cat.html(key, params)


#: A header or cell ``"@key"`` is a message key only when it looks like one (CasADi prints shared
#: subexpressions as ``"@1=(...)"``; those are shown as they are).
_KEY_REF = re.compile(r"^@[A-Za-z_][A-Za-z0-9_.\-]*$")

#: Plain-English cell words some experiments emit, translated like message keys.
_CELL_WORDS = {"yes": "word.yes", "no": "word.no", "infeasible": "word.infeasible"}


def _phrase(cat: Catalog, text: str) -> str:
    """A verbatim English label of the lower layers (table header or cell, parameter source, equation
    reference) in the report's language: the catalog entry ``"text.<label>"`` when there is one, else the
    label itself. Only the Spanish catalog needs these entries (English falls back to the label)."""
    return cat.messages.get(f"text.{text}", text)


def localize_figure(cat: Catalog, spec: FigureSpec) -> FigureSpec:
    """``spec`` with its axis labels, titles, legend labels and categories passed through :func:`_phrase`
    (the figure cache is keyed by the labels, so each language gets its own rendering)."""
    def tr(text: str) -> str:
        return _phrase(cat, text) if text else text

    panels = tuple(replace(p, xlabel=tr(p.xlabel), ylabel=tr(p.ylabel), title=tr(p.title),
                           categories=tuple(tr(c) for c in p.categories),
                           hlines=tuple((v, tr(lb)) for v, lb in p.hlines),
                           lines=tuple(replace(ln, label=tr(ln.label)) for ln in p.lines)) for p in spec.panels)
    return replace(spec, panels=panels)


_SECTION = re.compile(r"(guide|paper) ([0-9.]+)(?: item ([0-9]+))?")


def section_label(cat: Catalog, section: str) -> str:
    """A spec's ``section`` (``"guide 3.2 item 1"``, ``"paper 4 item 2"``) in the report's language
    (``section.guide``/``section.paper``/``section.item``); other forms via :func:`_phrase`."""
    m = _SECTION.fullmatch(section.strip())
    if m is None:
        return _phrase(cat, section)
    out = cat.text(f"section.{m[1]}", {"number": m[2]}, default=f"{m[1]} {m[2]}")
    if m[3]:
        out += cat.text("section.item", {"item": m[3]}, default=f" item {m[3]}")
    return out


#: Characters of table text (0.85 em DejaVu) across the A4 text width: the budget of :func:`column_widths`.
TABLE_CHARS = 95.0

_SUPERSCRIPTS = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def pretty_unit(unit: str) -> str:
    """A unit as printed: ``kg.m^2`` -> ``kg·m²``, ``1/s^2`` -> ``1/s²`` (the data keep the ASCII form)."""
    out = re.sub(r"\^\(?(-?\d+)\)?", lambda m_: m_.group(1).translate(_SUPERSCRIPTS), unit)
    return re.sub(r"(?<=[A-Za-zΩ°²³⁴])\.(?=[A-Za-zΩ])", "·", out)


def column_widths(header: Sequence[Any], rows: Sequence[Sequence[Any]],
                  numeric: Sequence[bool] = (), math: Sequence[bool] = ()) -> list[float]:
    """Column widths in % of the table, from the length of the text each column holds.

    The tables use ``table-layout: fixed`` (WeasyPrint does not measure every cell, which halves its layout
    time); these widths keep text columns wide and number columns narrow. Weight of a column: the 90th
    percentile of its cells' text lengths (the longest cell for numbers, which never wrap, so a value never
    runs into the next column), at least its header's longest word (headers break between words, never
    inside one) and up to 16 characters of the header, clamped to [5, 36] characters (typeset mathematics,
    which wraps at its operators: [12, 60]), plus 3 for the padding.
    """
    return table_fit(header, rows, numeric, math)[0]


_NOWRAP_RUN = re.compile(r'<span class="(?:nowrap|verdict-pass|verdict-fail)">(.*?)</span>')

#: Font classes of a table too wide for :data:`TABLE_CHARS` at the normal size, with the factor each gives
#: (``table.compact`` is 0.8 em, ``table.dense`` 0.7 em of the page font against 0.85 em of a normal table).
TABLE_FONT_CLASSES = (("", 1.0), ("compact", 0.85 / 0.8), ("dense", 0.85 / 0.7))


def table_fit(header: Sequence[Any], rows: Sequence[Sequence[Any]], numeric: Sequence[bool] = (),
              math: Sequence[bool] = ()) -> tuple[list[float], str]:
    """Column widths (as :func:`column_widths`) and the font class that lets every column fit the page.

    A table whose columns need more than the page width first narrows its prose columns (down to their longest
    word); numbers keep their full width (they are never wrapped, so a narrower column would run them into the
    next one). When even that is too wide, the smallest of :data:`TABLE_FONT_CLASSES` that fits (else the
    smallest) is returned: ``"compact"`` or ``"dense"``.
    """
    def length(v: Any) -> int:
        return len(html.unescape(re.sub(r"<[^>]+>", "", str(v))))

    def longest_word(v: Any) -> int:
        # a run kept on one line by the stylesheet (a number with its unit, an outcome) is one word
        text = _NOWRAP_RUN.sub(lambda m_: m_.group(1).replace(" ", "\u00a0"), str(v))
        words = re.split(r"[ \t\n]+", html.unescape(re.sub(r"<[^>]+>", " ", text)).strip())
        return max((len(w) for w in words), default=0)

    n = len(header)
    if n == 0:
        return [], ""
    weights: list[float] = []
    floors: list[float] = []
    for j in range(n):
        lens = sorted(length(r[j]) for r in rows if j < len(r)) or [0]
        is_num = j < len(numeric) and numeric[j]
        is_math = j < len(math) and math[j]
        p90 = lens[-1] if is_num else lens[min(len(lens) - 1, int(0.9 * len(lens)))]
        head = min(16, length(header[j]))  # short headers stay on one line; long ones wrap between words
        word = longest_word(header[j])
        # headers are bold sans (wider): x 1.35; numbers (right-aligned, never wrapped, with ×10 exponents)
        # get 20 % more room; mathematics (italic serif, fractions) 10 %
        cells = 1.2 * p90 if is_num else (1.1 * p90 if is_math else float(p90))
        lo, hi = (12.0, 60.0) if is_math else (5.0, 36.0)
        # a text cell never breaks inside a word either (identifiers such as w_theta): its longest word
        cell_word = 0 if is_math else min(18, max((longest_word(r[j]) for r in rows if j < len(r)), default=0))
        w = min(hi, max(lo, cells, 1.35 * head, 1.2 * cell_word))
        weights.append(max(w, 1.35 * word) + 3.0)
        # what the column cannot do without: numbers never wrap (all of them), prose down to its longest word
        floors.append(weights[-1] if is_num else max(lo, 1.35 * word, 1.2 * cell_word) + 3.0)
    # Typeset mathematics wraps, the other columns should not: the mathematics gets what the page width
    # (~95 characters of table text) leaves after the other columns, at least 12 characters per column.
    is_math = [j < len(math) and math[j] for j in range(n)]
    if any(is_math):
        # prose wraps too: in a table of mathematics it is held to 22 characters
        weights = [w if m_ or (j < len(numeric) and numeric[j]) else min(w, 22.0)
                   for j, (w, m_) in enumerate(zip(weights, is_math, strict=True))]
        rest = sum(w for w, m_ in zip(weights, is_math, strict=True) if not m_)
        want = sum(w for w, m_ in zip(weights, is_math, strict=True) if m_)
        room = max(TABLE_CHARS + 3.0 * n - rest, 15.0 * sum(is_math))  # + the padding of every column
        if want > room:
            weights = [max(15.0, w * room / want) if m_ else w for w, m_ in zip(weights, is_math, strict=True)]
    font = ""
    budget = TABLE_CHARS + 3.0 * n
    if not any(is_math) and sum(weights) > budget:
        floors = [min(f, w) for f, w in zip(floors, weights, strict=True)]
        font, factor = next(((c, f) for c, f in TABLE_FONT_CLASSES if sum(floors) <= budget * f),
                            TABLE_FONT_CLASSES[-1])
        room = budget * factor
        slack = sum(w - f for w, f in zip(weights, floors, strict=True))
        over = sum(weights) - room
        if over > 0 and slack > 0:  # the prose columns give up what is too much, in proportion to their slack
            cut = min(1.0, over / slack)
            weights = [w - cut * (w - f) for w, f in zip(weights, floors, strict=True)]
    total = sum(weights)
    return [round(100.0 * w / total, 2) for w in weights], font


#: Columns of LaTeX source: typeset as mathematics (:func:`labsuite.report.mathhtml.math_html`), under the header
#: of their raw-text sibling (``"latex"`` replaces ``"expression"``), which is then not displayed (raw CasADi
#: text stays in results.json only). A ``"symbol"`` column is LaTeX when its table has a ``"latex"`` column.
MATH_COLUMNS = {"latex": "expression", "latex at the point": "expression at the point"}

#: Kept for callers of the earlier API: the LaTeX columns are no longer hidden but typeset.
HIDDEN_COLUMNS: tuple[str, ...] = ()

#: String cells longer than this are shown as code (small monospace, broken anywhere).
LONG_CELL_CHARS = 40

#: A cell an experiment left as a placeholder for an expression it did not print.
LONG_EXPRESSION_KEY = "@long_expression"


def _math_cell(tex: str) -> Markup:
    from labsuite.report.mathhtml import MathSyntaxError, math_html

    try:
        return math_html(tex)
    except MathSyntaxError as exc:  # never raw source: the construct is reported and the cell says so
        log.warning("%s", exc)
        return Markup('<span class="figure-error">{}</span>').format(str(exc).split(" in ")[0])


def _table_view(cat: Catalog, t: Table, *, id_: str, number: int,
                refs: Mapping[str, TableView | tuple[str, int]] | None = None) -> TableView:
    cols = [c.strip().lower() for c in t.columns]
    replaced = {raw for tex, raw in MATH_COLUMNS.items() if tex in cols and raw in cols}
    math_cols = {i for i, c in enumerate(cols) if c in MATH_COLUMNS or (c == "symbol" and "latex" in cols)}
    shown = [i for i, c in enumerate(cols) if c not in replaced]
    header = []
    for i in shown:
        col = t.columns[i]
        label = MATH_COLUMNS.get(cols[i], col) if cols[i] in MATH_COLUMNS else col
        text = cat.html(label[1:]) if _KEY_REF.match(label) else Markup(html.escape(_phrase(cat, label)))
        unit = t.units[i] if i < len(t.units) else ""
        if unit:
            text = Markup("{} <span class=\"unit\">[{}]</span>").format(text, pretty_unit(unit))
        header.append(text)
    structured = (refs or {}).get("structured")
    unit_cols = {i for i, c in enumerate(cols) if c == "unit"}
    rows, numeric = [], [True] * len(shown)
    for r in t.rows:
        cells = []
        for j, i in enumerate(shown):
            v = r[i] if i < len(r) else None
            if v == LONG_EXPRESSION_KEY:
                # the experiment printed it through named subexpressions in its structured table
                if structured is not None:
                    sid, snum = structured
                    cells.append(cat.html("table.see_structured", {"number": snum}).replace(
                        "§", Markup('<a class="xref" href="#{}">{}&nbsp;{}</a>').format(sid, cat.text("ref.table"),
                                                                                         snum)))
                else:
                    cells.append(cat.html("table.not_printed"))
            elif i in math_cols and isinstance(v, str):
                cells.append(_math_cell(v))
            elif i in unit_cols and isinstance(v, str):
                cells.append(Markup('<span class="unit-cell">{}</span>').format(pretty_unit(v)))
            elif isinstance(v, str) and _KEY_REF.match(v):
                cells.append(cat.html(v[1:]))
            elif isinstance(v, str) and v in _CELL_WORDS:
                cells.append(cat.html(_CELL_WORDS[v]))
            elif isinstance(v, str) and _phrase(cat, v) != v:
                cells.append(Markup(html.escape(_phrase(cat, v))))  # translated prose, never shown as code
            elif isinstance(v, str) and len(v) > LONG_CELL_CHARS:
                cells.append(Markup('<span class="expr">{}</span>').format(v))
            else:
                cells.append(format_number(v))
            if not (v is None or (isinstance(v, int | float) and not isinstance(v, bool))):
                numeric[j] = False
        rows.append(cells)
    math = [i in math_cols for i in shown]
    return TableView(id=id_, number=number, key=t.key, caption=_caption(cat, t.caption_key, t.caption_params),
                     header=header, rows=rows, numeric=numeric, caption_key=t.caption_key, math=math)


#: Criterion name of the verdicts that say whether a simulation ran over its whole horizon; the title page
#: counts the failed ones as runs cut short (see :attr:`Document.cut_short`).
COMPLETES_CRITERION = "completes"

_OP_SIGNS = {"<": "<", "<=": "≤", ">": ">", ">=": "≥"}


#: Passing verdicts of one criterion (same requirement) are shown as one row when there are at least this many.
CRITERIA_GROUP_MIN = 4


def _nowrap(text: Markup) -> Markup:
    """A number with its unit kept on one line: no-break spaces (no extra element for the PDF engine to lay out)."""
    return Markup(re.sub(r" (?![^<]*>)", "\u00a0", str(text)))


def _verdict_unit(cat: Catalog, unit: str | None, value: Any = None) -> str:
    """A verdict's unit after its value (``" rad"``, ``" estados"``: words through :func:`_phrase`; 1: none).

    A count unit that is a word agrees with its value: ``1 estado``, ``2 estados`` (the singular is the catalog's
    ``text.<unit>.one``; a unit without one is printed as it is).
    """
    if not unit or unit == "1":
        return ""
    if isinstance(value, int | float) and not isinstance(value, bool) and abs(value) == 1:
        one = cat.messages.get(f"text.{unit}.one")
        if one:
            return f" {one}"
    return f" {pretty_unit(_phrase(cat, unit))}"


def verdict_cells(cat: Catalog, v: Any) -> list[Markup]:
    """One verdict as ``[key, criterion, measured value, requirement]`` (the conclusions' list of failures)."""
    return [Markup("<code>{}</code>").format(v.key), Markup("<code>{}</code>").format(v.criterion),
            Markup("{}{}").format(format_number(v.value), _verdict_unit(cat, v.unit, v.value)),
            Markup("{} {}{}").format(_OP_SIGNS.get(v.op, v.op), format_number(v.threshold),
                                     _verdict_unit(cat, v.unit, v.threshold))]


def criteria_rows(cat: Catalog, result: ExperimentResult) -> list[list[Markup]]:
    """Rows of an experiment's criteria table, grouped by criterion: key, criterion and what it measures,
    measured value, requirement (``op threshold unit``) and outcome, all from ``result.verdicts`` and the
    criteria recorded in the result's spec (``meta["spec"]["criteria"]``). Every failed verdict has its own
    row; :data:`CRITERIA_GROUP_MIN` or more passing verdicts of one criterion share a row (their count, first
    and last key, and the range of their values)."""
    described = (result.meta.get("spec") or {}).get("criteria") or {}
    by_criterion: dict[str, list[Any]] = {}
    for v in result.verdicts:
        by_criterion.setdefault(v.criterion, []).append(v)

    def outcome(ok: bool, n: int = 1) -> Markup:
        word = cat.text("criteria.pass") if ok else cat.text("criteria.fail")
        count = f" ({n})" if n > 1 else ""
        return (Markup('<span class="verdict-pass">✓ {}{}</span>').format(word, count) if ok
                else Markup('<span class="verdict-fail">✗ {}</span>').format(word))

    rows = []
    for crit, vs in by_criterion.items():
        desc = (described.get(crit) or {}).get("description", "")
        first_name = Markup("<code>{}</code>").format(crit)
        if desc:  # the description once per criterion (the table stays compact)
            first_name = Markup("{}: {}").format(first_name, _phrase(cat, desc))
        passing = [v for v in vs if v.passed]
        same = len({(v.op, v.threshold, v.unit) for v in passing}) == 1
        group = passing if len(passing) >= CRITERIA_GROUP_MIN and same else []
        items: list[Any] = []
        for v in vs:
            if v in group:
                if v is group[0]:
                    items.append(group)
            else:
                items.append(v)
        for i, item in enumerate(items):
            name = first_name if i == 0 else Markup("<code>{}</code>").format(crit)
            v = item[0] if isinstance(item, list) else item
            unit = _verdict_unit(cat, v.unit)
            need = _nowrap(Markup("{} {}{}").format(_OP_SIGNS.get(v.op, v.op), format_number(v.threshold),
                                                    _verdict_unit(cat, v.unit, v.threshold)))
            if isinstance(item, list):
                vals = [g.value for g in item if g.value == g.value]
                lo, hi = (min(vals), max(vals)) if vals else (float("nan"), float("nan"))
                value = (_nowrap(Markup("{}{}").format(format_number(lo), _verdict_unit(cat, v.unit, lo)))
                         if lo == hi else
                         Markup("{} … {}").format(_nowrap(format_number(lo)),
                                                  _nowrap(Markup("{}{}").format(format_number(hi), unit))))
                key = Markup('<span class="verdict-group">{}</span>').format(_key_breaks(
                    cat.html("criteria.group", {"n": len(item), "first": item[0].key, "last": item[-1].key})))
                rows.append([key, name, value, need, outcome(True, len(item))])
            else:
                value = _nowrap(Markup("{}{}").format(format_number(v.value), _verdict_unit(cat, v.unit, v.value)))
                rows.append([Markup('<code class="verdict-key">{}</code>').format(_key_breaks(Markup.escape(v.key))),
                             name, value, need,
                             outcome(v.passed)])
    return rows


_KEY_BREAK = re.compile(r"(?<=_)|(?<=[.])(?=[A-Za-z])")


def _key_breaks(text: Markup) -> Markup:
    """Escaped text with a line-break opportunity (``<wbr>``) after each ``_`` and each ``.`` before a letter.

    Verdict keys such as ``q0.1_r0.1.completes`` then wrap between their parts in a narrow column, never
    inside ``completes`` or ``0.1``: their cells (``.verdict-group``, ``.verdict-key``) have ``overflow-wrap:
    normal``, since with ``anywhere`` Pango fills a line up to the column's edge, mid-word, before it uses a
    ``<wbr>``.
    """
    return Markup(_KEY_BREAK.sub("<wbr>", str(text)))


def _criteria_table(cat: Catalog, result: ExperimentResult, *, id_: str, number: int) -> TableView:
    header = [cat.html(f"criteria.col.{c}") for c in ("verdict", "criterion", "value", "required", "outcome")]
    rows = criteria_rows(cat, result)
    n_fail = sum(not v.passed for v in result.verdicts)
    return TableView(id=id_, number=number, key="criteria",
                     caption=cat.html("criteria.caption", {"n": len(result.verdicts), "n_failed": n_fail}),
                     header=header,
                     rows=rows, numeric=[False, False, False, True, False], caption_key="criteria.caption")


def _model_views(cat: Catalog, models: Sequence[Any]) -> list[dict[str, Any]]:
    views = []
    for m in models:
        pkey = f"model.{m.name}"
        params = [{"name": q.name, "symbol": q.symbol, "value": format_number(float(m.parameter_values[q.name]),
                                                                                digits=5),
                   "value_si": float(m.parameter_values[q.name]), "unit": q.unit,
                   "description": cat.text(f"{pkey}.param.{q.name}", default=q.description),
                   "source": _phrase(cat, q.source)} for q in m.parameters]
        decisions = []
        for d in m.decisions:
            dk = f"{pkey}.decision.{d.key}"
            decisions.append({
                "key": d.key, "equations": _phrase(cat, d.equations), "selected": m.variant.get(d.key, d.default),
                "default": d.default, "choices": d.choices,
                "title": cat.text(f"{dk}.title", default=d.title),
                "document_says": cat.text(f"{dk}.document_says", default=d.document_says),
                "physics_says": cat.text(f"{dk}.physics_says", default=d.physics_says),
                "justification": cat.text(f"{dk}.justification", default=d.justification)})

        def variables(vs, group, _pkey=pkey):
            return [{"name": v.name, "symbol": v.symbol, "unit": v.unit, "kind": v.kind,
                     "description": cat.text(f"{_pkey}.{group}.{v.name}", default=v.description)} for v in vs]

        try:
            op = m.default_operating_point()
            op_view = {"label": op.label, "residual": format_number(float(op.residual)),
                       "x0": [(n, format_number(float(v))) for n, v in zip(m.state_names, op.x0, strict=True)],
                       "u0": [(n, format_number(float(v))) for n, v in zip(m.input_names, op.u0, strict=True)]}
        except Exception as exc:  # noqa: BLE001 - a model problem must not break the report
            log.warning("model %s: operating point failed: %s", m.name, exc)
            op_view = None
        views.append({"name": m.name, "id": f"model-{_slug(m.name)}",
                      "title": cat.text(f"{pkey}.title", default=m.title),
                      "summary": cat.text(f"{pkey}.summary", default=""),
                      "states": variables(m.states, "state"), "inputs": variables(m.inputs, "input"),
                      "outputs": variables(m.outputs, "output"), "parameters": params, "decisions": decisions,
                      "variant": dict(m.variant), "operating_point": op_view})
    return views


def _default_models() -> list[Any]:
    from labsuite.models.registry import get_plant, list_plants

    return [get_plant(name) for name, _ in list_plants()]


def _paper_reference() -> dict[str, Any]:
    try:
        from labsuite.models import helicopter
    except ImportError:  # pragma: no cover - the models layer is always there
        return {}
    return {"results": dict(helicopter.PAPER_RESULTS), "K0": helicopter.PAPER_K0.tolist(),
            "K1": helicopter.PAPER_K1.tolist()}


def _new_table(cat: Catalog, tables: list[TableView], *, id_: str, caption_key: str, header: Sequence[Any],
               rows: Sequence[Sequence[Any]], numeric: Sequence[bool] | None = None,
               caption_params: Mapping[str, Any] | None = None) -> TableView:
    """A numbered table built by the report itself (cells already Markup or plain values)."""

    def cell(v):
        return v if isinstance(v, Markup) else format_number(v)

    tv = TableView(id=id_, number=len(tables) + 1, key=id_, caption=cat.html(caption_key, caption_params or {}),
                   header=[h if isinstance(h, Markup) else Markup(html.escape(str(h))) for h in header],
                   rows=[[cell(c) for c in r] for r in rows],
                   numeric=list(numeric) if numeric is not None else [False] * len(header))
    tables.append(tv)
    return tv


def _code(text: Any) -> Markup:
    return Markup("<code>{}</code>").format(text)


def _model_tables(cat: Catalog, mv: dict[str, Any], tables: list[TableView]) -> dict[str, TableView]:
    rows = []
    for group, vs in (("state", mv["states"]), ("input", mv["inputs"]), ("output", mv["outputs"])):
        for v in vs:
            g = cat.text(f"model.group.{group}") + (f" ({cat.text('model.kind.' + v['kind'])})" if v["kind"] else "")
            rows.append([Markup(html.escape(g)), _code(v["name"]), Markup(html.escape(v["unit"] or "—")),
                         Markup(html.escape(v["description"]))])
    variables = _new_table(cat, tables, id_=f"tab-{mv['id']}-variables", caption_key="model.variables_caption",
                           caption_params={"plant": mv["name"]},
                           header=[cat.html("model.group"), cat.html("model.name"), cat.html("model.unit"),
                                   cat.html("model.description")], rows=rows)
    drows = []
    for d in mv["decisions"]:
        sel = _code(d["selected"])
        if d["selected"] != d["default"]:
            sel += Markup(' <span class="badge">{}</span>').format(cat.text("model.non_default"))
        sel += Markup('<br><span class="choices">{}: {}</span>').format(cat.text("model.choices"),
                                                                       ", ".join(d["choices"]))
        drows.append([Markup("<strong>{}</strong><br>{}").format(d["title"], _code(d["key"])),
                      Markup(html.escape(d["equations"])), Markup(html.escape(d["document_says"])),
                      Markup(html.escape(d["physics_says"])), sel])
    decisions = _new_table(cat, tables, id_=f"tab-{mv['id']}-decisions", caption_key="model.decisions_caption",
                           caption_params={"plant": mv["name"]},
                           header=[cat.html("model.decision"), cat.html("model.equations"),
                                   cat.html("model.document_says"), cat.html("model.physics_says"),
                                   cat.html("model.selected")], rows=drows)
    return {"variables": variables, "decisions": decisions}


def paper_rows(paper: Mapping[str, Any], experiments: Sequence[Any]) -> list[dict[str, Any]]:
    """The paper's reported values next to the values the paper experiments computed.

    A paper value ``k`` (e.g. ``"mu"``) is matched with the number ``k`` of a successful experiment of the
    paper chapter (first in report order); failing that, with a number ``<prefix>.k``. Unmatched values
    show an em dash. ``experiments`` are results or views (anything with ``name``, ``status``, ``numbers``).
    """
    ok = [e for e in experiments if e.status == "ok"]
    rows = []
    for k, v in (paper.get("results", {}) if paper else {}).items():
        match = next(((e, k) for e in ok if k in e.numbers), None)
        if match is None:
            match = next(((e, nk) for e in ok for nk in e.numbers if nk.endswith("." + k)), None)
        ours, source = (match[0].numbers[match[1]], f"{match[0].name}: {match[1]}") if match else (None, "")
        rows.append({"key": k, "paper": v, "ours": ours, "source": source})
    return rows


def _paper_tables(cat: Catalog, paper: Mapping[str, Any], experiments: Sequence[Any],
                  tables: list[TableView]) -> dict[str, TableView]:
    if not paper:
        return {}
    rows = [[_code(r["key"]), r["paper"], r["ours"], _code(r["source"]) if r["source"] else Markup("—")]
            for r in paper_rows(paper, experiments)]
    ref = _new_table(cat, tables, id_="tab-paper-reference", caption_key="paper.reference.caption",
                     header=[cat.html("paper.quantity"), cat.html("paper.paper_value"),
                             cat.html("paper.labsuite_value"), cat.html("paper.source")],
                     rows=rows, numeric=[False, True, True, False])
    grows = []
    for name in ("K0", "K1"):
        for i, r in enumerate(paper.get(name, ()), start=1):
            grows.append([Markup("<var>K</var><sub>{}</sub>, {} {}").format(name[1], cat.text("paper.row"), i),
                          *[format_number(float(v), digits=3) for v in r]])
    ncols = max((len(r) for r in paper.get("K0", ())), default=0)
    gains = _new_table(cat, tables, id_="tab-paper-gains", caption_key="paper.gains_caption",
                       header=[Markup(""), *[Markup(str(j)) for j in range(1, ncols + 1)]], rows=grows,
                       numeric=[False] + [True] * ncols)
    return {"reference": ref, "gains": gains}


def _appendix_tables(cat: Catalog, model_views: Sequence[dict[str, Any]], experiments: Mapping[str, ExperimentView],
                     versions: Mapping[str, str], tables: list[TableView],
                     annex: Sequence[Any] = ()) -> dict[str, Any]:
    out: dict[str, Any] = {"parameters": []}
    for mv in model_views:
        rows = [[_code(q["name"]), q["value"], Markup(html.escape(q["unit"] or "—")),
                 Markup(html.escape(q["description"])), Markup('<span class="source">{}</span>').format(q["source"])]
                for q in mv["parameters"]]
        out["parameters"].append((mv, _new_table(
            cat, tables, id_=f"tab-app-parameters-{mv['id']}", caption_key="appendix.parameters_caption",
            caption_params={"plant": mv["name"], "title": mv["title"]},
            header=[cat.html("model.name"), cat.html("appendix.value"), cat.html("model.unit"),
                    cat.html("model.description"), cat.html("appendix.source")], rows=rows,
            numeric=[False, True, False, False, False])))
    out["files"] = _annex_table(cat, annex, tables)  # numbered in reading order: after the parameters
    rows = []
    for e in experiments.values():
        status = (Markup('<span class="badge badge-failed">{}</span>').format(cat.text("appendix.failed"))
                  if e.failed else cat.html("appendix.ok"))
        # 16 hex digits identify a run; the full digests are in results.json (and in the title attribute).
        hashes = Markup("<br>").join(
            Markup('{}: <code title="{}">{}</code>').format(_code(k.removeprefix("cache_ingredients.")), v,
                                                            v if len(v) <= 20 else v[:16] + "…")
            for k, v in run_hashes(e))
        rows.append([Markup('<a href="#{}">{}</a>').format(e.id, _code(e.name)), status, e.meta.get("seed"),
                     hashes or Markup("—")])
    out["runs"] = _new_table(cat, tables, id_="tab-app-runs", caption_key="appendix.runs_caption",
                             header=[cat.html("appendix.experiment"), cat.html("appendix.status"),
                                     cat.html("appendix.seed"), cat.html("appendix.hashes")], rows=rows,
                             numeric=[False, False, True, False])
    out["versions"] = _new_table(cat, tables, id_="tab-app-versions", caption_key="appendix.versions_caption",
                                 header=[cat.html("appendix.package"), cat.html("appendix.version")],
                                 rows=[[_code(k), _code(v)] for k, v in versions.items()])
    return out


def _question(cat: Catalog, section: str) -> Markup | None:
    """The guide's explicit question of a section (``question.<slug>``, e.g. ``question.guide-3-2-item-2``)."""
    key = f"question.{_slug(section)}"
    return cat.html(key) if cat.has(key) else None


#: Design weights of the specs (``params``) shown as full matrices: param -> (matrix, names of its rows).
DESIGN_MATRICES = (("Q_diag", "Q", "states"), ("R_diag", "R", "controls"), ("W_diag", "W", "disturbances"),
                   ("V_diag", "V", "outputs"))


def _plant_names(models: Sequence[Any], plant: str) -> dict[str, tuple[str, ...]]:
    for m in models:
        if m.name == plant:
            dist = set(getattr(m, "disturbance_indices", ()) or ())
            inputs = tuple(m.input_names)
            return {"states": tuple(m.state_names), "outputs": tuple(m.output_names),
                    "controls": tuple(n for i, n in enumerate(inputs) if i not in dist),
                    "disturbances": tuple(n for i, n in enumerate(inputs) if i in dist)}
    return {}


def _design_tables(cat: Catalog, r: ExperimentResult, models: Sequence[Any], tables: list[TableView],
                   seen: dict[tuple, TableView], *, eid: str) -> list[TableView]:
    """The full Q, R, W, V of an experiment's spec (diagonal weights ``*_diag``) as tables with named rows and
    columns; a matrix already printed for an earlier experiment is referenced, not repeated."""
    spec = r.meta.get("spec") if isinstance(r.meta, Mapping) else None
    params = (spec or {}).get("params") or {}
    names = _plant_names(models, (spec or {}).get("plant", ""))
    out = []
    for key, mat, group in DESIGN_MATRICES:
        diag = params.get(key)
        labels = names.get(group, ())
        if not isinstance(diag, Sequence) or isinstance(diag, str) or len(diag) != len(labels) or not labels:
            continue
        sig = (mat, tuple(labels), tuple(float(v) for v in diag))
        if sig in seen:
            continue
        rows = [[_code(a), *[float(diag[i]) if i == j else 0 for j in range(len(labels))]]
                for i, a in enumerate(labels)]
        tv = _new_table(cat, tables, id_=f"tab-{eid}-{mat.lower()}-matrix", caption_key="design.matrix_caption",
                        caption_params={"matrix": mat, "param": key, "experiment": r.name},
                        header=[Markup(""), *[_code(b) for b in labels]], rows=rows,
                        numeric=[False] + [True] * len(labels))
        tv.caption_key = "design.matrix_caption"
        seen[sig] = tv
        out.append(tv)
    return out


def _annex_table(cat: Catalog, files: Sequence[Any], tables: list[TableView]) -> TableView:
    rows = []
    for f in files:
        name = Markup('<a href="{}">{}</a>').format(f.file, f.file.rsplit("/", 1)[-1])
        if not f.matches:
            name += Markup(' <span class="badge badge-failed">{}</span>').format(cat.text("appendix.hash_changed"))
        used = Markup(", ").join(_code(u) for u in f.used_by[:6])
        if len(f.used_by) > 6:
            used += Markup(", … (+{})").format(len(f.used_by) - 6)
        rows.append([cat.html(f"appendix.kind.{f.kind}"), name, f.size_bytes,
                     Markup('<code class="hash">{}</code>').format(f.sha256), used])
    return _new_table(cat, tables, id_="tab-app-files", caption_key="appendix.files_caption",
                      header=[cat.html("appendix.kind"), cat.html("appendix.file"), cat.html("appendix.size"),
                              Markup("SHA-256"), cat.html("appendix.used_by")], rows=rows,
                      numeric=[False, False, True, False, False])


# -- the document --------------------------------------------------------------------------------
def build_document(results: Mapping[str, ExperimentResult], *, lang: str = "es", command: str = "labsuite report",
                   models: Sequence[Any] | None = None, catalog: Catalog | None = None,
                   figure_cache: str | Path | None = None, print_png: bool = False, workers: int = 1,
                   generated_utc: str | None = None, info: ReportInfo | None = None,
                   annex: bool = True, controllers: Sequence[Any] = (), defer_figures: bool = False,
                   figure_images: Mapping[tuple[str, str], Mapping[str, bytes] | str] | None = None) -> Document:
    """Build the numbered, translated, cross-referenced document of a report.

    Parameters
    ----------
    results : mapping of str to ExperimentResult
        Experiment name -> result (failed ones included).
    lang : {"es", "en"}
        Report language.
    command : str
        The exact command that reproduces the report (printed in the appendix).
    models : sequence of PlantModel, optional
        Plants described in the model chapter (default: every registered plant, default variant).
    catalog : Catalog, optional
        Message catalog (default: the shipped one of ``lang``).
    figure_cache : path, optional
        Directory of rendered figures keyed by figure content (None: render every figure).
    print_png : bool
        Also render every figure as PNG for the PDF (WeasyPrint draws a PNG ~10x faster than an SVG).
    workers : int
        Processes for rendering the figures that are not cached.
    generated_utc : str, optional
        Timestamp printed on the title page (default: now, ISO 8601, UTC).
    info : ReportInfo, optional
        Title-page data (default: the catalog's course and experiment, no author, today's date).
    annex : bool
        Locate the FMUs, specs and parameter files of the annex (:func:`labsuite.report.annex.annex_files`).
    controllers : sequence, optional
        Controller FMU builds started by :func:`labsuite.report.controllers.start_controller_fmus` (collected after
        the figures are rendered, so the two overlap); their FMUs join the annex.
    defer_figures : bool
        With ``print_png``, return before the figures that are not cached are drawn (Linux:
        :class:`~labsuite.report.farm.FigureFarm`; elsewhere they are drawn first). Their views are ``pending``:
        the print HTML can be rendered (with placeholders of the right size, see
        :func:`labsuite.report.pdf.start_html_to_pdf`), the screen HTML only after :meth:`Document.finish_figures`.
    figure_images : mapping, optional
        ``(experiment, figure key) -> {format: bytes}`` or an error message: figures already drawn (nothing is
        rendered); a figure missing from it is drawn.

    Returns
    -------
    Document
    """
    cat = catalog if catalog is not None else load_catalog(lang)
    formats = ("svg", "png") if print_png else ("svg",)
    images, farm = _figure_images(results, cat, formats=formats, figure_cache=figure_cache, workers=workers,
                                  defer=defer_figures, given=figure_images or {})
    try:
        return _build_document(results, cat, images, farm, lang=lang, command=command, models=models,
                               generated_utc=generated_utc, info=info, annex=annex, controllers=controllers)
    except BaseException:
        if farm is not None:
            farm.close()
        raise


def _build_document(results: Mapping[str, ExperimentResult], cat: Catalog, images: Mapping[tuple[str, str], Any],
                    farm: Any, *, lang: str, command: str, models: Sequence[Any] | None, generated_utc: str | None,
                    info: ReportInfo | None, annex: bool, controllers: Sequence[Any]) -> Document:
    models = list(models) if models is not None else _default_models()
    stamp = generated_utc or _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")

    by_chapter: dict[str, list[ExperimentResult]] = {k: [] for k in CHAPTERS}
    for r in results.values():
        by_chapter[chapter_of(r.section)].append(r)
    for k in by_chapter:
        by_chapter[k].sort(key=lambda r: (_section_key(r.section), r.name))
    if by_chapter["concepts"]:
        order = {c: i for i, c in enumerate(CONCEPTS)}
        by_chapter["concepts"].sort(key=lambda r: (order.get(concept_of(r) or "", 99), _section_key(r.section),
                                                   r.name))

    model_views = _model_views(cat, models)
    versions = software_versions()
    conclusions = None
    annex_list: list[Any] = []
    if annex:
        from labsuite.report.annex import annex_files
        from labsuite.report.controllers import ensure_controller_fmus

        try:
            annex_list = annex_files(results, controllers=ensure_controller_fmus(controllers))
        except Exception as exc:  # noqa: BLE001 - the annex must not break the report
            log.warning("annex: %s", exc)
    chapters: list[Chapter] = []
    figures: list[FigureView] = []
    tables: list[TableView] = []
    experiments: dict[str, ExperimentView] = {}
    templates = {"concepts": "concepts.html.j2", "model": "model.html.j2", "simulation": "experiments.html.j2",
                 "rig": "experiments.html.j2", "paper": "paper.html.j2", "paper_on_guide": "experiments.html.j2",
                 "other": "experiments.html.j2", "conclusions": "conclusions.html.j2", "appendix": "appendix.html.j2"}
    design_seen: dict[tuple, TableView] = {}
    for ckey in CHAPTERS:
        if ckey in ("other", "rig", "paper_on_guide") and not by_chapter[ckey]:
            continue
        number = str(len(chapters) + 1) if ckey != "appendix" else "A"
        ch = Chapter(key=ckey, id=f"ch-{ckey}", number=number, title=cat.html(f"chapter.{ckey}"),
                     template=templates[ckey])
        if ckey == "concepts":
            for i, c in enumerate(CONCEPTS, start=1):
                ch.sections.append((f"concept-{c}", f"{number}.{i}", cat.html(f"concept.{c}.title")))
        if ckey == "model":
            for i, m in enumerate(models, start=1):
                ch.sections.append((f"model-{_slug(m.name)}", f"{number}.{i}",
                                    Markup(html.escape(cat.text(f"model.{m.name}.title", default=m.title)))))
        # Tables the chapter itself shows before its experiments are numbered first (reading order).
        if ckey == "model":
            for mv in model_views:
                mv["tables"] = _model_tables(cat, mv, tables)
        elif ckey == "paper":
            ch.extra_tables = _paper_tables(cat, _paper_reference(), by_chapter[ckey], tables)
        for i, r in enumerate(by_chapter[ckey], start=1):
            eid = f"exp-{_slug(r.name)}"
            offset = len(models) if ckey == "model" else 0
            enumber = f"{number}.{i + offset}" if ckey != "concepts" else ""
            ev = ExperimentView(id=eid, number=enumber, name=r.name, title=cat.html(r.title_key),
                                section=r.section, status=r.status, error=r.error, figures=[], tables=[],
                                findings=[cat.html(f.key, f.params) for f in r.findings],
                                numbers=dict(r.numbers), meta=dict(r.meta), concept=concept_of(r),
                                finding_keys=[f.key for f in r.findings], question=_question(cat, r.section))
            if r.status != "ok" and not r.error:
                ev.error = "(no error message)"
            fig_specs, tab_specs = list(r.figures), list(r.tables)
            if ckey == "concepts" and ev.concept is None:
                rank = {c: i for i, c in enumerate(CONCEPTS)}
                fig_specs.sort(key=lambda f: rank.get(concept_of_key(f.caption_key) or "", 99))
                tab_specs.sort(key=lambda t: rank.get(concept_of_key(t.caption_key) or "", 99))
            for spec in fig_specs:
                fid = f"fig-{_slug(r.name)}-{_slug(spec.key)}"
                img = images[(r.name, spec.key)]
                if isinstance(img, str):
                    log.warning("experiment %s: figure %s could not be drawn: %s", r.name, spec.key, img)
                    ev.findings.append(Markup('<span class="figure-error">{}: {}</span>').format(spec.key, img))
                    ev.finding_keys.append("")
                    continue
                fv = FigureView(id=fid, number=len(figures) + 1, key=spec.key, experiment=r.name,
                                caption=_caption(cat, spec.caption_key, spec.caption_params),
                                svg=img.get("svg", b""), png=img.get("png"),
                                file=f"figures/{_slug(r.name)}/{_slug(spec.key)}.svg",
                                caption_key=spec.caption_key, pending=img.get("pending"),
                                size_px=img.get("size_px"))
                figures.append(fv)
                ev.figures.append(fv)
            refs = {t.key: (f"tab-{_slug(r.name)}-{_slug(t.key)}", len(tables) + 1 + k)
                    for k, t in enumerate(tab_specs)}
            for t in tab_specs:
                tv = _table_view(cat, t, id_=f"tab-{_slug(r.name)}-{_slug(t.key)}", number=len(tables) + 1,
                                 refs=refs)
                tables.append(tv)
                ev.tables.append(tv)
            for tv in _design_tables(cat, r, models, tables, design_seen, eid=_slug(r.name)):
                ev.tables.append(tv)
            if r.verdicts:
                tv = _criteria_table(cat, r, id_=f"tab-{_slug(r.name)}-criteria", number=len(tables) + 1)
                tables.append(tv)
                ev.tables.append(tv)
            ch.experiments.append(ev)
            experiments[r.name] = ev
            if ckey != "concepts":
                ch.sections.append((eid, enumber, ev.title))
        if ckey == "paper":
            ch.sections.insert(0, ("paper-reference", f"{number}.0", cat.html("paper.reference.title")))
        if ckey == "appendix":
            parts = [("app-reproduce", cat.html("appendix.reproduce"))]
            parts += [(f"app-parameters-{mv['id']}", cat.html("appendix.parameters", {"title": mv["title"]}))
                      for mv in model_views]
            parts += [("app-files", cat.html("appendix.files")), ("app-runs", cat.html("appendix.runs")),
                      ("app-versions", cat.html("appendix.versions"))]
            ch.sections = [(sid, f"A.{i}", title) for i, (sid, title) in enumerate(parts, start=1)]
        chapters.append(ch)
        if ckey == "appendix":
            ch.extra_tables = _appendix_tables(cat, model_views, experiments, versions, tables, annex_list)
        if ckey == "conclusions":
            from labsuite.report.conclusions import build_conclusions

            conclusions = build_conclusions(results, experiments, chapter_of_view={
                n: chapter_of(results[n].section) for n in experiments},
                verdict_cells=lambda v: verdict_cells(cat, v))
            ch.sections = [(f"concl-{k}", f"{number}.{i}", cat.html(f"conclusions.{k}.title"))
                           for i, k in enumerate(("summary", "worked", "did_not", "choices", "rig_vs_model"),
                                                 start=1)]

    student = [{"name": r.name, "file": str(r.meta["user_spec"].get("file", "")),
                "based_on": r.meta["user_spec"].get("based_on"),
                "id": experiments[r.name].id if r.name in experiments else ""}
               for r in results.values() if isinstance(r.meta.get("user_spec"), Mapping)]
    from labsuite.report.equations import EQUATIONS
    from labsuite.report.mathhtml import math_html

    equations = {block: [(cat.html(f"eq.{block}.{name}"), math_html(tex, display=True, label=label or None))
                         for name, tex, label in eqs] for block, eqs in EQUATIONS.items()}
    return Document(lang=lang, catalog=cat, title=cat.html("report.title"), command=command,
                    generated_utc=stamp, chapters=chapters, experiments=experiments, figures=figures, tables=tables,
                    models=model_views, versions=versions, results=dict(results), paper=_paper_reference(),
                    student_specs=sorted(student, key=lambda d: d["name"]), info=info or ReportInfo(),
                    conclusions=conclusions, annex=annex_list, equations=equations, farm=farm)


# -- HTML -----------------------------------------------------------------------------------------
def _environment() -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(template_dir())), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["num"] = format_number
    env.filters["tojson_pretty"] = lambda v: json.dumps(to_jsonable(v), indent=1, sort_keys=True,
                                                        ensure_ascii=False)
    return env


_ENV: jinja2.Environment | None = None


def render_html(doc: Document, *, media: str = "screen") -> str:
    """Render the document to one self-contained HTML page (CSS inline, figures as ``data:`` URIs).

    Parameters
    ----------
    doc : Document
        From :func:`build_document`.
    media : {"screen", "print"}
        ``"print"`` embeds the PNG renderings of the figures (for WeasyPrint) where available.

    Returns
    -------
    str
        The HTML text.
    """
    if media not in ("screen", "print"):
        from labsuite.errors import InputError

        raise InputError(f"media {media!r}: expected 'screen' or 'print'")
    global _ENV
    if _ENV is None:
        _ENV = _environment()
    cat = doc.catalog

    def t(key: str, **params: Any) -> Markup:
        return cat.html(key, params)

    def tt(key: str, **params: Any) -> str:
        return cat.text(key, params)

    css = (template_dir() / "report.css").read_text(encoding="utf-8")
    return _ENV.get_template("report.html.j2").render(
        doc=doc, t=t, tt=tt, section=lambda v: section_label(cat, v), css=Markup(css), concepts=CONCEPTS,
        fig_ref=_ref(doc, "figure"), tab_ref=_ref(doc, "table"), media=media)


def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            out.update(_flatten(v, f"{prefix}{k}."))
    else:
        out[prefix[:-1]] = obj
    return out


def run_hashes(e: ExperimentView) -> list[tuple[str, str]]:
    """The content hashes recorded in an experiment's ``meta`` (FMU, spec, cache key), flattened and sorted."""
    out: dict[str, str] = {}
    for k, v in _flatten(e.meta).items():
        if re.search(r"hash|sha|digest|cache_key|code_version", k, re.IGNORECASE) and v not in (None, ""):
            out.setdefault(k.removeprefix("cache_ingredients."), str(v))  # the cache's copies are the same
    return sorted(out.items())


def _ref(doc: Document, what: str) -> Callable[[Any], Markup]:
    """A cross-reference maker: view -> ``<a class="xref" href="#id">Figure 3</a>``."""
    word = doc.catalog.text(f"ref.{what}")

    def ref(view) -> Markup:
        return Markup('<a class="xref" href="#{}">{}&nbsp;{}</a>').format(view.id, word, view.number)

    return ref
