"""FigureSpec -> matplotlib: what is drawn is what was declared, in the report style."""

from __future__ import annotations

import io
import re

import matplotlib.image as mpimg
import numpy as np
import pytest

from labsuite.errors import InputError
from labsuite.experiments.results import FigureSpec, Line, Panel
from labsuite.report.figures import PALETTE, check_figure_spec, figure_to_matplotlib, layout_problems, render_figure


def test_labels_legend_and_style(results):
    spec = results["lqr-sweep"].figures[0]
    fig = figure_to_matplotlib(spec)
    ax0, ax1 = fig.axes[:2]
    assert (ax0.get_xlabel(), ax0.get_ylabel()) == ("t [s]", "angle [rad]")
    assert ax1.get_ylabel() == "u [V]"
    assert [t.get_text() for t in ax0.get_legend().get_texts()] == ["φ", "θ", "ref"]
    assert not ax0.spines["top"].get_visible() and not ax0.spines["right"].get_visible()
    assert ax0.lines[0].get_color() == PALETTE[0] and ax0.lines[1].get_linestyle() == "--"


def test_svg_carries_the_text_and_no_date(results):
    svg = render_figure(results["lqr-sweep"].figures[0]).decode("utf-8")
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg
    texts = re.findall(r"<!-- (.*?) -->", svg)
    assert {"t [s]", "angle [rad]", "u [V]", "φ", "θ"} <= set(texts)
    assert "<dc:date>" not in svg  # reproducible files


def test_svg_is_deterministic(results):
    spec = results["lqr-sweep"].figures[1]
    assert render_figure(spec) == render_figure(spec)


@pytest.mark.parametrize("which", [("lqr-sweep", 1), ("rig-steps", 0)])
def test_bar_and_heatmap_png_have_ink(results, which):
    spec = results[which[0]].figures[which[1]]
    img = mpimg.imread(io.BytesIO(render_figure(spec, fmt="png")), format="png")
    dark = (img[..., :3].mean(axis=2) < 0.9).mean()
    # A drawn figure has axes, ticks and bars/cells: well over 1 % non-white pixels; a blank one has 0.
    assert dark > 0.01


def test_log_axes():
    x = np.linspace(1.0, 10.0, 20)
    spec = FigureSpec(key="k", caption_key="c", panels=(Panel(lines=(Line(x, x**2, "a"),), xlabel="x [-]",
                                                              ylabel="y [-]", kind="loglog"),))
    ax = figure_to_matplotlib(spec).axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"


def test_long_lines_are_decimated_but_keep_endpoints():
    x = np.linspace(0.0, 1.0, 100_001)
    spec = FigureSpec(key="k", caption_key="c", panels=(Panel(lines=(Line(x, x, "a"),)),))
    ax = figure_to_matplotlib(spec).axes[0]
    xd = ax.lines[0].get_xdata()
    assert len(xd) <= 2100
    assert xd[0] == 0.0 and xd[-1] == 1.0


def test_bad_spec_lists_every_problem():
    spec = FigureSpec(key="bad", caption_key="c", ncols=0, panels=(
        Panel(lines=(Line(np.zeros(3), np.zeros(4), "a"),), kind="pie"),
        Panel(kind="heatmap")))
    problems = check_figure_spec(spec)
    assert len(problems) == 4, problems
    with pytest.raises(InputError) as exc:
        render_figure(spec)
    assert len(exc.value.problems) == 4
    with pytest.raises(InputError):
        render_figure(spec, fmt="jpeg")


def test_png_and_svg_from_one_layout_have_the_figure_size(results):
    from labsuite.report.figures import ROW_HEIGHT_IN, STYLE, TEXT_WIDTH_IN, render_formats

    spec = results["lqr-sweep"].figures[0]  # one row of two panels
    out = render_formats(spec, formats=("svg", "png"))
    img = mpimg.imread(io.BytesIO(out["png"]), format="png")
    dpi = STYLE["savefig.dpi"]
    # Pixel sizes are rounded to whole pixels: +-1 px.
    assert abs(img.shape[1] - TEXT_WIDTH_IN * dpi) <= 1
    assert abs(img.shape[0] - ROW_HEIGHT_IN * dpi) <= 1
    width_pt = float(re.search(r'<svg[^>]* width="([\d.]+)pt"', out["svg"].decode()).group(1))
    assert abs(width_pt - TEXT_WIDTH_IN * 72) < 0.5  # SVG in points (72 per inch), printed with 0.1 pt precision
    # an opaque figure is an RGB PNG: no alpha channel for WeasyPrint to split into a soft mask
    from PIL import Image

    png = Image.open(io.BytesIO(out["png"]))
    assert png.mode == "RGB" and abs(png.info["dpi"][0] - dpi) < 0.05  # PNG stores pixels per metre: rounded


def test_the_figure_cache_key_changes_with_the_renderer(results, monkeypatch):
    from labsuite.report import render

    spec = results["lqr-sweep"].figures[0]
    key = render.figure_digest(spec)
    assert render.figure_digest(spec) == key
    monkeypatch.setattr(render, "_figure_code_digest", lambda path: "another version of figures.py")
    assert render.figure_digest(spec) != key  # a changed renderer redraws, never reuses an old drawing


def _crowded_spec():
    """Four curves that fill the whole plot area (noise around four levels spanning the y range): wherever
    ``loc="best"`` puts the legend, it lands on data unless the axis makes room."""
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 10.0, 2001)
    lines = tuple(Line(t, level + 0.3 * rng.standard_normal(t.size), f"curve {j}")
                  for j, level in enumerate((0.0, 1.0, 2.0, 3.0)))
    return FigureSpec(key="crowded", caption_key="c", panels=(Panel(lines=lines, xlabel="t [s]", ylabel="y [1]"),))


def test_a_legend_over_the_curves_is_a_layout_problem_and_the_drawing_makes_room():
    import labsuite.report.figures as F

    # without the headroom step the legend covers points, and the check says so with the fraction
    fig = F.Figure(figsize=(6, 3), layout="constrained")
    ax = fig.subplots()
    F._draw_panel(ax, _crowded_spec().panels[0])
    fig.draw_without_rendering()
    assert F.legend_data_cover(ax) > F.LEGEND_COVER_MAX
    assert any("of the plotted points" in p for p in F.layout_problems(fig))
    # the real drawing extends the y axis above the data and puts the legend there
    fig = figure_to_matplotlib(_crowded_spec())
    fig.draw_without_rendering()
    (ax,) = fig.axes
    assert F.legend_data_cover(ax) <= F.LEGEND_COVER_MAX  # at most 0.5 % of the 8004 points, by construction
    assert layout_problems(fig) == []
    assert ax.get_ylim()[1] > 3.0 + 3 * 0.3  # room above the top curve's noise band


def test_log_axes_label_decades_without_mathtext():
    """Decades read 10⁻² (Unicode superscripts): no mathtext parse per label and resolution."""
    from labsuite.report.figures import _pow10_label

    assert [_pow10_label(v) for v in (1e-2, 1.0, 1e6, 3e-3, 0.0, float("nan"))] == ["10⁻²", "10⁰", "10⁶", "0.003",
                                                                                    "", ""]
    x = np.linspace(0.0, 1.0, 50)
    spec = FigureSpec(key="k", caption_key="c", panels=(Panel(lines=(Line(x, 10.0 ** (-4 * x), "a"),),
                                                              xlabel="x [-]", ylabel="y [1]", kind="semilogy"),))
    fig = figure_to_matplotlib(spec)
    fig.draw_without_rendering()
    labels = [t.get_text() for t in fig.axes[0].get_yticklabels() if t.get_text()]
    assert labels and all("$" not in t for t in labels) and "10⁻²" in labels


def _bar_spec(categories, *, label="σ φ", heights=None):
    x = np.arange(len(categories), dtype=float)
    y = np.asarray(heights if heights is not None else 1.0 + 0.2 * np.sin(x), dtype=float)
    panel = Panel(lines=(Line(x, y, label),), xlabel="case [-]", ylabel="y [1]", kind="bar",
                  categories=tuple(categories))
    return FigureSpec(key="bars", caption_key="c", panels=(panel, panel), ncols=2)


def test_crowded_bar_categories_stand_upright_and_read_cleanly():
    """Guide 3.3.7's nine cases on a half-width panel ran together ('baseQx0.5Qx2...'): written upright, and the
    PNG as drawn has no overlapping tick labels; three short categories stay horizontal."""
    from labsuite.report.figures import draw_png

    crowded = _bar_spec(["base", "Qx0.5", "Qx2", "Rx0.5", "Rx2", "Wx0.5", "Wx2", "Vx0.5", "Vx2"])
    fig = figure_to_matplotlib(crowded)
    draw_png(fig)
    assert {t.get_rotation() for t in fig.axes[0].get_xticklabels()} == {90.0}
    assert layout_problems(fig) == []
    fig = figure_to_matplotlib(_bar_spec(["a", "b", "c"]))
    assert {t.get_rotation() for t in fig.axes[0].get_xticklabels()} == {0.0}


def test_a_legend_over_bars_is_a_layout_problem_and_the_drawing_makes_room():
    """Bars count as data under a legend: the right panel of guide 3.3.7 had its legend on two bars' tops."""
    import labsuite.report.figures as F

    # every bar reaches the top of the view: wherever the legend goes, it sits on bars
    spec = _bar_spec(list("abcdef"), label="max|Δu|", heights=[4.0, 4.0, 4.0, 4.0, 4.0, 4.0])
    fig = F.Figure(figsize=(3, 2.25), layout="constrained")
    ax = fig.subplots()
    F._draw_panel(ax, spec.panels[0])
    fig.draw_without_rendering()
    assert F.legend_data_cover(ax) > F.LEGEND_COVER_MAX
    assert any("of the plotted points" in p for p in F.layout_problems(fig))
    fig = figure_to_matplotlib(spec)
    F.draw_png(fig)
    assert all(F.legend_data_cover(a) == 0.0 for a in fig.axes)  # room above the bars, the legend there
    assert F.layout_problems(fig) == []


def test_png_size_is_known_before_drawing(results):
    """The PDF is laid out before the figures are drawn: png_size_px must be the PNG's size, to the pixel."""
    from PIL import Image

    from labsuite.report.figures import png_size_px, render_formats

    specs = [s for r in results.values() for s in r.figures][:6] + [_bar_spec(list("abc")), _crowded_spec()]
    for spec in specs:
        png = Image.open(io.BytesIO(render_formats(spec, formats=("png",))["png"]))
        assert png.size == png_size_px(spec), spec.key


def test_a_drawing_with_layout_problems_is_drawn_again(monkeypatch):
    """draw_png checks what it drew and draws again while the check finds problems (at most REDRAWS times)."""
    import labsuite.report.figures as F

    calls = []
    monkeypatch.setattr(F, "layout_problems", lambda fig, **kw: calls.append(1) or ["a problem"])
    draws = []
    fig = figure_to_matplotlib(_crowded_spec())
    original = fig.canvas.draw
    monkeypatch.setattr(fig.canvas, "draw", lambda *a, **k: draws.append(1) or original(*a, **k))
    png = F.draw_png(fig)
    assert png.startswith(b"\x89PNG") and len(draws) == 1 + F.REDRAWS and len(calls) == F.REDRAWS
    calls.clear()
    draws.clear()
    monkeypatch.setattr(F, "layout_problems", lambda fig, **kw: calls.append(1) or [])
    fig = figure_to_matplotlib(_crowded_spec())
    original = fig.canvas.draw
    monkeypatch.setattr(fig.canvas, "draw", lambda *a, **k: draws.append(1) or original(*a, **k))
    F.draw_png(fig)
    assert len(draws) == 1 and len(calls) == 1  # a clean drawing is drawn once
