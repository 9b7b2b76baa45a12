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

import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from labsuite.errors import InputError  # noqa: E402
from labsuite.experiments.results import FigureSpec, Panel  # noqa: E402

__all__ = ["STYLE", "PALETTE", "figure_to_matplotlib", "render_figure", "render_formats", "check_figure_spec"]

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
            ax.set_xticks(np.arange(len(panel.categories)), list(panel.categories), rotation=0)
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
        if panel.kind in ("semilogx", "loglog"):
            ax.set_xscale("log")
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
        ncols = min(spec.ncols, len(spec.panels))
        nrows = math.ceil(len(spec.panels) / ncols)
        width = TEXT_WIDTH_IN
        height = ROW_HEIGHT_IN * nrows + (0.25 if ncols == 1 and nrows == 1 else 0.0)
        fig = Figure(figsize=(width, height), layout="constrained")
        axes = fig.subplots(nrows, ncols, squeeze=False)
        for i, panel in enumerate(spec.panels):
            _draw_panel(axes[i // ncols][i % ncols], panel)
        for k in range(len(spec.panels), nrows * ncols):
            axes[k // ncols][k % ncols].set_visible(False)
    return fig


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
    with plt.rc_context(dict(STYLE)):
        if "png" in formats:
            # One Agg draw runs the constrained layout and gives the pixels (no dry run, no second draw).
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            dpi = float(STYLE["savefig.dpi"])
            fig.set_dpi(dpi)
            canvas = FigureCanvasAgg(fig)
            canvas.draw()
            buf = io.BytesIO()
            mpimg.imsave(buf, np.asarray(canvas.buffer_rgba()), format="png", dpi=dpi)
            out["png"] = buf.getvalue()
            fig.set_layout_engine("none")  # keep that layout for the SVG
        if "svg" in formats:
            buf = io.BytesIO()
            fig.savefig(buf, format="svg", metadata={"Date": None})
            out["svg"] = buf.getvalue()
    return out
