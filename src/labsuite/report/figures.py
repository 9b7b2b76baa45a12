"""Declarative :class:`~labsuite.experiments.results.FigureSpec` -> matplotlib (Agg) -> SVG / PNG.

This module computes nothing: it draws what the experiment declared, in one consistent style
(colour-blind-safe palette, light grid, no top/right spines, serif-free 9 pt text, A4 text width), so
every figure of the report looks the same. Labels are language-neutral and carry their units
(``"t [s]"``); the caption is translated by the report, not drawn here.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.patches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402
import PIL.Image  # noqa: E402  (matplotlib's own dependency)
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from labsuite.errors import InputError  # noqa: E402
from labsuite.experiments.results import FigureSpec, Panel  # noqa: E402

__all__ = ["STYLE", "PALETTE", "figure_to_matplotlib", "render_figure", "render_formats", "check_figure_spec",
           "layout_problems", "draw_png", "draw_svg", "figure_size_in", "png_size_px"]

#: Okabe-Ito colour-blind-safe palette (black last: it is used for references).
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000")

#: The report's matplotlib style (applied through ``rc_context``; global state is never changed).
STYLE: Mapping[str, Any] = {
    "font.family": "DejaVu Sans",
    "font.size": 8.5,
    "axes.titlesize": 9,
    "axes.labelsize": 8.5,
    "legend.fontsize": 7.5,
    "xtick.labelsize": 7.5,
    "ytick.labelsize": 7.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.color": "#d9d9d9",
    "grid.linewidth": 0.6,
    "axes.linewidth": 0.7,
    "axes.edgecolor": "#333333",
    "lines.linewidth": 1.3,
    "lines.markersize": 3.5,
    "legend.frameon": False,
    "axes.prop_cycle": matplotlib.cycler(color=list(PALETTE)),
    "svg.fonttype": "path",
    "svg.hashsalt": "labsuite",
    "figure.dpi": 100,
    "savefig.dpi": 150,
    "image.cmap": "viridis",
    "figure.constrained_layout.w_pad": 0.08,  # inches; room for the last x tick label at the right edge
    "figure.constrained_layout.h_pad": 0.06,
}

#: Text width of the A4 page in inches (210 mm - 2 x 22 mm margins).
TEXT_WIDTH_IN = 6.5
#: Height of one row of panels, inches.
ROW_HEIGHT_IN = 2.25

_LINE_STYLES = {"-": "-", "--": "--", ":": ":", "-.": "-."}
_KINDS = ("line", "bar", "heatmap", "semilogy", "semilogx", "loglog")
# Curves with more points than this are decimated for drawing (keeps SVGs small and fast); a
# min/max-preserving decimation would be needed for noise envelopes, plain striding is enough for
# the smooth responses of the lab.
_MAX_POINTS = 2000


def check_figure_spec(spec: FigureSpec) -> list[str]:
    """Return every problem of ``spec`` (empty when it can be drawn)."""
    problems = []
    if not spec.panels:
        problems.append(f"figure {spec.key!r}: no panels")
    if spec.ncols < 1:
        problems.append(f"figure {spec.key!r}: ncols={spec.ncols}, expected >= 1")
    for i, panel in enumerate(spec.panels):
        where = f"figure {spec.key!r} panel {i}"
        if panel.kind not in _KINDS:
            problems.append(f"{where}: kind {panel.kind!r}, expected one of {', '.join(_KINDS)}")
        if panel.kind == "heatmap":
            if panel.z is None:
                problems.append(f"{where}: heatmap without z")
            continue
        for j, line in enumerate(panel.lines):
            x, y = np.asarray(line.x), np.asarray(line.y)
            if x.shape != y.shape or x.ndim != 1:
                problems.append(f"{where} line {j} ({line.label!r}): x shape {x.shape} and y shape {y.shape}, "
                                "expected equal 1-D shapes")
    return problems


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _pow10_label(value: float, pos: int | None = None) -> str:
    """A log axis' decade ``10⁻²`` in Unicode superscripts (matplotlib's default, ``$10^{-2}$``, runs the mathtext
    parser for every label at every resolution: ~400 parses, ~2 s of a cold report's figures); another major
    tick keeps its plain value."""
    if not (value > 0 and math.isfinite(value)):
        return ""
    e = math.log10(value)
    if abs(e - round(e)) < 1e-9:
        return "10" + str(int(round(e))).translate(_SUPERSCRIPT)
    return f"{value:g}"



def _decimate(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if x.size <= _MAX_POINTS:
        return x, y
    step = math.ceil(x.size / _MAX_POINTS)
    idx = np.r_[np.arange(0, x.size, step), x.size - 1]
    return x[idx], y[idx]


def _draw_heatmap(ax, panel: Panel) -> None:
    """Heatmap over value grids (``lines[0].x``/``.y``) or over categories.

    Categories label the columns (``len == ncols``) or the columns then the rows (``len == ncols + nrows``).
    Small grids (at most 64 cells) have their values written in the cells.
    """
    z = np.ma.masked_invalid(np.asarray(panel.z, dtype=float))
    nrows, ncols = z.shape
    cats = tuple(panel.categories)
    x = np.asarray(panel.lines[0].x, dtype=float) if panel.lines else None
    y = np.asarray(panel.lines[0].y, dtype=float) if panel.lines else None
    if x is not None and y is not None and x.size == ncols and y.size == nrows:
        mesh = ax.pcolormesh(x, y, z, shading="nearest")
        centers_x, centers_y = x, y
    else:
        mesh = ax.pcolormesh(np.arange(ncols + 1) - 0.5, np.arange(nrows + 1) - 0.5, z, shading="flat")
        centers_x, centers_y = np.arange(ncols), np.arange(nrows)
        if len(cats) >= ncols:
            ax.set_xticks(centers_x, list(cats[:ncols]))
        if len(cats) == ncols + nrows:
            ax.set_yticks(centers_y, list(cats[ncols:]))
        else:
            ax.set_yticks(centers_y, [str(i + 1) for i in range(nrows)])
    ax.figure.colorbar(mesh, ax=ax, fraction=0.05, pad=0.02)
    ax.grid(False)
    if z.size <= 64 and z.count():
        lo, hi = float(z.min()), float(z.max())
        mask = np.ma.getmaskarray(z)
        for i in range(nrows):
            for j in range(ncols):
                if mask[i, j]:
                    continue
                v = float(z[i, j])
                light = hi == lo or (v - lo) / (hi - lo) < 0.6  # viridis is dark at the low end
                ax.text(centers_x[j], centers_y[i], f"{v:.3g}".replace("-", "−"), ha="center", va="center",
                        fontsize=6.5, color="white" if light else "black")


def _draw_panel(ax, panel: Panel) -> None:
    if panel.kind == "heatmap":
        _draw_heatmap(ax, panel)
    elif panel.kind == "bar":
        n = max(len(panel.lines), 1)
        width = 0.8 / n
        for j, line in enumerate(panel.lines):
            x = np.asarray(line.x, dtype=float)
            ax.bar(x + (j - (n - 1) / 2) * width, np.asarray(line.y, dtype=float), width=width,
                   label=line.label or None, color=PALETTE[j % len(PALETTE)])
        if panel.categories:
            cats = list(panel.categories)
            if _categories_crowded(ax, cats):  # side by side they would run together: upright
                ax.set_xticks(np.arange(len(cats)), cats, rotation=90)
            else:
                ax.set_xticks(np.arange(len(cats)), cats, rotation=0)
        ax.grid(axis="x", visible=False)
    else:
        for j, line in enumerate(panel.lines):
            x, y = _decimate(np.asarray(line.x, dtype=float), np.asarray(line.y, dtype=float))
            color = PALETTE[j % len(PALETTE)]
            label = line.label or None
            if line.style == "step":
                ax.step(x, y, where="post", color=color, label=label)
            elif line.style in (".", "o", "x", "+"):
                ax.plot(x, y, linestyle="none", marker="o" if line.style == "." else line.style,
                        markersize=3, color=color, label=label)
            else:
                ax.plot(x, y, linestyle=_LINE_STYLES.get(line.style, "-"), color=color, label=label)
        if panel.kind in ("semilogy", "loglog"):
            ax.set_yscale("log")
            ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(_pow10_label))
        if panel.kind in ("semilogx", "loglog"):
            ax.set_xscale("log")
            ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(_pow10_label))
        if panel.lines and all(np.asarray(ln.x).size for ln in panel.lines):
            xs = np.concatenate([np.asarray(ln.x, dtype=float) for ln in panel.lines])
            xs = xs[np.isfinite(xs)]
            if xs.size and xs.min() < xs.max() and panel.kind not in ("semilogx", "loglog"):
                ax.set_xlim(xs.min(), xs.max())
    for value, label in panel.hlines:
        ax.axhline(value, color="#555555", linewidth=0.8, linestyle=(0, (4, 3)), label=label or None)
    ax.set_xlabel(panel.xlabel)
    ax.set_ylabel(panel.ylabel)
    if panel.title:
        ax.set_title(panel.title, loc="left")
    handles, labels = ax.get_legend_handles_labels()
    if labels:
        ax.legend(loc="best", ncols=2 if len(labels) > 4 else 1)


#: Average advance of a DejaVu Sans character in em (measured: 0.60 for the report's category labels), with margin.
_EM_PER_CHAR = 0.62


def _categories_crowded(ax, categories: list[str]) -> bool:
    """Whether bar categories written horizontally would take more than 85 % of their slot (the axes' width,
    estimated from the figure's grid before any layout, shared by the categories)."""
    fig = ax.figure
    ncols = ax.get_subplotspec().get_gridspec().ncols
    axes_in = fig.get_figwidth() / ncols - 0.6  # tick labels and y label
    em = float(STYLE["xtick.labelsize"]) / 72.0
    widest = max((len(c) for c in categories), default=0) * _EM_PER_CHAR * em
    return widest > 0.85 * axes_in / max(len(categories), 1)


def _legend_width_in(panel: Panel) -> float:
    """Estimated width of a panel's legend in inches (DejaVu Sans at the legend size: ~0.6 em per character)."""
    labels = [ln.label for ln in panel.lines if ln.label] + [lb for _, lb in panel.hlines if lb]
    if not labels or panel.kind == "heatmap":
        return 0.0
    em = float(STYLE["legend.fontsize"]) / 72.0
    cols = 2 if len(labels) > 4 else 1
    return cols * (max(len(lb) for lb in labels) * 0.6 * em + 0.45)


def columns_that_fit(spec: FigureSpec) -> int:
    """The number of panel columns to draw: ``spec.ncols``, reduced while some panel's legend would take more
    than 55 % of its panel's width (a legend that cannot fit covers the curves or runs into the next panel)."""
    ncols = max(1, min(spec.ncols, len(spec.panels)))
    while ncols > 1:
        axes_in = TEXT_WIDTH_IN / ncols - 0.55  # tick labels and y label
        if all(_legend_width_in(p) <= 0.55 * axes_in for p in spec.panels):
            break
        ncols -= 1
    return ncols


def figure_size_in(spec: FigureSpec) -> tuple[float, float]:
    """Width and height of ``spec``'s figure in inches: the text width, one :data:`ROW_HEIGHT_IN` per row of
    panels (:func:`columns_that_fit` columns), a little more for a single panel. Known before anything is drawn."""
    ncols = columns_that_fit(spec)
    nrows = math.ceil(len(spec.panels) / ncols)
    return TEXT_WIDTH_IN, ROW_HEIGHT_IN * nrows + (0.25 if ncols == 1 and nrows == 1 else 0.0)


def png_size_px(spec: FigureSpec) -> tuple[int, int]:
    """Width and height in pixels of ``spec``'s PNG (:func:`figure_size_in` at ``STYLE["savefig.dpi"]``, truncated
    as Agg sizes its canvas): the report lays a figure out before its pixels exist."""
    dpi = float(STYLE["savefig.dpi"])
    w_in, h_in = figure_size_in(spec)
    return int(w_in * dpi), int(h_in * dpi)


def figure_to_matplotlib(spec: FigureSpec) -> Figure:
    """Draw ``spec`` on a new matplotlib figure (not registered with pyplot, nothing global is changed).

    Parameters
    ----------
    spec : FigureSpec
        The declarative figure.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    InputError
        The spec cannot be drawn (every problem listed).
    """
    problems = check_figure_spec(spec)
    if problems:
        raise InputError(problems)
    with plt.rc_context(dict(STYLE)):
        ncols = columns_that_fit(spec)
        nrows = math.ceil(len(spec.panels) / ncols)
        # At the PNG's resolution, on an Agg canvas: the layout below is computed as the PNG will be drawn.
        fig = Figure(figsize=figure_size_in(spec), dpi=float(STYLE["savefig.dpi"]), layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(nrows, ncols, squeeze=False)
        for i, panel in enumerate(spec.panels):
            _draw_panel(axes[i // ncols][i % ncols], panel)
        for k in range(len(spec.panels), nrows * ncols):
            axes[k // ncols][k % ncols].set_visible(False)
        _clear_legends(fig)
    return fig


#: Largest fraction of a panel's plotted points that may lie under its legend (see :func:`legend_data_cover`).
LEGEND_COVER_MAX = 0.005


def legend_data_cover(ax) -> float:
    """Fraction of the axes' data that lies under its legend (0 without one): of the plotted line vertices inside
    the view, or of the bars (a bar whose rectangle the legend overlaps by more than a pixel each way counts
    whole), whichever is larger.

    Call after the figure's layout was computed (the legend's position is known only then).
    """
    leg = ax.get_legend()
    if leg is None or not leg.get_visible():
        return 0.0
    renderer = ax.figure._get_renderer()  # noqa: SLF001
    lb = leg.get_window_extent(renderer)
    ab = ax.get_window_extent(renderer)
    bars = [p.get_window_extent(renderer) for p in ax.patches if isinstance(p, matplotlib.patches.Rectangle)]
    bar_cover = 0.0
    if bars:
        hit = sum(1 for b in bars
                  if min(b.x1, lb.x1) - max(b.x0, lb.x0) > 1 and min(b.y1, lb.y1) - max(b.y0, lb.y0) > 1)
        bar_cover = hit / len(bars)
    inside = total = 0
    for line in ax.get_lines():
        if len(line.get_xydata()) <= 2:
            continue  # a reference line (axhline: its two ends sit on the axes' edges)
        xy = line.get_transform().transform(np.asarray(line.get_xydata(), dtype=float))
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        xy = xy[(xy[:, 0] >= ab.x0) & (xy[:, 0] <= ab.x1) & (xy[:, 1] >= ab.y0) & (xy[:, 1] <= ab.y1)]
        total += len(xy)
        inside += int(np.count_nonzero((xy[:, 0] >= lb.x0) & (xy[:, 0] <= lb.x1) & (xy[:, 1] >= lb.y0)
                                       & (xy[:, 1] <= lb.y1)))
    return max(inside / total if total else 0.0, bar_cover)


def _clear_legends(fig: Figure) -> None:
    """Give a legend that ``loc="best"`` had to put over the curves free space: headroom above the data (the
    y axis extended by the legend's height plus a margin, in the axis' scale), then the best place again;
    tried twice, each time only for the panels whose legend still covers more than :data:`LEGEND_COVER_MAX` of
    their points. Only the layout is computed for this (a quarter of a draw); :func:`draw_png` checks the
    drawing."""
    if not any(ax.get_legend() is not None for ax in fig.axes):
        return
    for _ in range(2):
        fig.get_layout_engine().execute(fig)  # the layout places the axes; a legend's best place follows from it
        crowded = [ax for ax in fig.axes if ax.get_visible() and legend_data_cover(ax) > LEGEND_COVER_MAX]
        if not crowded:
            return
        renderer = fig._get_renderer()  # noqa: SLF001
        for ax in crowded:
            leg = ax.get_legend()
            frac = leg.get_window_extent(renderer).height / max(ax.get_window_extent(renderer).height, 1.0)
            lo, hi = ax.get_ylim()
            grow = min(frac + 0.08, 0.9) / max(1.0 - frac - 0.08, 0.1)
            if ax.get_yscale() == "log" and lo > 0 and hi > 0:
                ax.set_ylim(lo, hi * (hi / lo) ** grow)
            else:
                ax.set_ylim(lo, hi + grow * (hi - lo))
            leg.set_loc("best")


def _texts(fig: Figure) -> list[tuple[str, Any, Any]]:
    """Every visible, non-empty text of ``fig``: (description, artist, axes or None)."""
    out = []
    if fig._suptitle is not None and fig._suptitle.get_visible() and fig._suptitle.get_text():  # noqa: SLF001
        out.append(("suptitle", fig._suptitle, None))  # noqa: SLF001
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        items = [("title", ax.title, ax), ("title", ax._left_title, ax), ("title", ax._right_title, ax),  # noqa: SLF001
                 ("xlabel", ax.xaxis.label, ax), ("ylabel", ax.yaxis.label, ax)]
        for kind, axis in (("xtick", ax.xaxis), ("ytick", ax.yaxis)):
            # the ticks matplotlib draws (inside the view interval), not every located tick
            drawn = axis._update_ticks()  # noqa: SLF001
            items += [(kind, lab, ax) for tick in drawn for lab in (tick.label1, tick.label2) if lab.get_visible()]
        leg = ax.get_legend()
        if leg is not None and leg.get_visible():
            items += [("legend", t, ax) for t in leg.get_texts()]
        items += [("text", t, ax) for t in ax.texts]
        out += [(k, t, a) for k, t, a in items if t.get_visible() and t.get_text().strip()]
    return out


def layout_problems(fig: Figure, *, tolerance_px: float = 1.0) -> list[str]:
    """Overlapping or clipped text in a drawn figure (call after a draw: :func:`draw_png`, or
    ``fig.draw_without_rendering()``).

    Checks every visible text (titles, axis labels, tick labels, legend entries, annotations): its bounding box
    lies inside the figure, no two overlap (by more than ``tolerance_px`` on both axes; the annotations written
    inside the cells of a heatmap are only compared with each other), and no text runs under a legend other
    than its own entries, and covers at most :data:`LEGEND_COVER_MAX` of its panel's plotted points.

    Returns
    -------
    list of str
        One description per problem (empty: the figure reads cleanly).
    """
    with plt.rc_context(dict(STYLE)):  # tick labels made while looking must get the report's sizes
        return _layout_problems(fig, tolerance_px)


def _layout_problems(fig: Figure, tolerance_px: float) -> list[str]:
    renderer = fig._get_renderer()  # noqa: SLF001 - the renderer of the figure's last draw (any canvas)
    W, H = fig.bbox.width, fig.bbox.height
    texts = _texts(fig)
    boxes = [(k, t, a, t.get_window_extent(renderer)) for k, t, a in texts]
    problems = []

    def name(k, t):
        return f"{k} {t.get_text()[:30]!r}"

    for k, t, _a, b in boxes:
        if b.x0 < -tolerance_px or b.y0 < -tolerance_px or b.x1 > W + tolerance_px or b.y1 > H + tolerance_px:
            problems.append(f"{name(k, t)} is clipped (outside the figure)")
    for i in range(len(boxes)):
        ki, ti, ai, bi = boxes[i]
        for j in range(i + 1, len(boxes)):
            kj, tj, aj, bj = boxes[j]
            if (ki == "text") != (kj == "text") and ai is aj:
                continue  # cell annotations sit on the plot area, over nothing but the data
            dx = min(bi.x1, bj.x1) - max(bi.x0, bj.x0)
            dy = min(bi.y1, bj.y1) - max(bi.y0, bj.y0)
            if dx > tolerance_px and dy > tolerance_px:
                problems.append(f"{name(ki, ti)} overlaps {name(kj, tj)}")
    for ax in fig.axes:
        leg = ax.get_legend() if ax.get_visible() else None
        if leg is None or not leg.get_visible():
            continue
        lb = leg.get_window_extent(renderer)
        ab = ax.get_window_extent(renderer)
        if lb.x0 < ab.x0 - 2 * tolerance_px or lb.x1 > ab.x1 + 2 * tolerance_px or lb.y0 < ab.y0 - 2 * tolerance_px \
                or lb.y1 > ab.y1 + 2 * tolerance_px:
            problems.append(f"legend {[t.get_text()[:20] for t in leg.get_texts()][:3]} spills out of its axes")
        own = set(map(id, leg.get_texts()))
        for k, t, _a, b in boxes:
            if id(t) in own or k == "text":
                continue
            dx = min(lb.x1, b.x1) - max(lb.x0, b.x0)
            dy = min(lb.y1, b.y1) - max(lb.y0, b.y0)
            if dx > tolerance_px and dy > tolerance_px:
                problems.append(f"legend covers {name(k, t)}")
        cover = legend_data_cover(ax)
        if cover > LEGEND_COVER_MAX:
            problems.append(f"legend {[t.get_text()[:20] for t in leg.get_texts()][:3]} covers {cover:.1%} of the "
                            f"plotted points (at most {LEGEND_COVER_MAX:.1%})")
    return problems


def render_figure(spec: FigureSpec, *, fmt: str = "svg") -> bytes:
    """Render ``spec`` to image bytes.

    Parameters
    ----------
    spec : FigureSpec
        The declarative figure.
    fmt : {"svg", "png"}
        Output format (PNG at 150 dpi).

    Returns
    -------
    bytes
        The encoded image (SVG text as UTF-8, with glyphs as paths so it looks the same everywhere).
    """
    return render_formats(spec, formats=(fmt,))[fmt]


#: Most extra Agg draws of a figure whose drawing :func:`layout_problems` finds fault with.
REDRAWS = 2


def draw_png(fig: Figure) -> bytes:
    """Draw ``fig`` with Agg at ``STYLE["savefig.dpi"]`` and encode it as PNG (RGB when opaque).

    Each Agg draw runs the constrained layout. The drawing is checked with :func:`layout_problems` and drawn
    again (at most :data:`REDRAWS` times) while it has any: the layout then starts from the ticks of the previous
    drawing. The last layout is frozen (``set_layout_engine("none")``), so a later :func:`draw_svg` of the same
    figure shows exactly it.
    """
    with plt.rc_context(dict(STYLE)):
        dpi = float(STYLE["savefig.dpi"])
        fig.set_dpi(dpi)
        canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
        canvas.draw()
        for _ in range(REDRAWS):
            # One constrained-layout pass does not always converge (moved axes get other ticks, longer labels):
            # what the reader would see is checked, and drawn again from the settled ticks while it has problems.
            if not layout_problems(fig):
                break
            canvas.draw()
        buf = io.BytesIO()
        rgba = np.asarray(canvas.buffer_rgba())
        # Opaque figures are written as RGB: an alpha channel would make WeasyPrint split and re-encode
        # every figure twice (colour and soft mask) for the PDF, with nothing to show for it.
        pixels = rgba[..., :3] if bool(np.all(rgba[..., 3] == 255)) else rgba
        PIL.Image.fromarray(np.ascontiguousarray(pixels)).save(buf, format="png", dpi=(dpi, dpi))
        fig.set_layout_engine("none")  # keep that layout for the SVG
    return buf.getvalue()


def draw_svg(fig: Figure) -> bytes:
    """Draw ``fig`` as SVG (glyphs as paths, no date: the same figure gives the same bytes)."""
    with plt.rc_context(dict(STYLE)):
        buf = io.BytesIO()
        fig.savefig(buf, format="svg", metadata={"Date": None})
    return buf.getvalue()


def render_formats(spec: FigureSpec, *, formats=("svg", "png")) -> dict[str, bytes]:
    """Render ``spec`` once in several formats (the constrained layout is computed only once).

    Parameters
    ----------
    spec : FigureSpec
        The declarative figure.
    formats : sequence of {"svg", "png"}
        Output formats.

    Returns
    -------
    dict of str to bytes
    """
    bad = [f for f in formats if f not in ("svg", "png")]
    if bad:
        raise InputError([f"figure format {f!r}: expected 'svg' or 'png'" for f in bad])
    fig = figure_to_matplotlib(spec)
    out: dict[str, bytes] = {}
    if "png" in formats:
        out["png"] = draw_png(fig)
    if "svg" in formats:
        out["svg"] = draw_svg(fig)
    return out
