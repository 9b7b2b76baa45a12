"""FigureFarm: forked workers draw every PNG, then every SVG, into a hand-off folder; failures and dead workers
come back as errors (with an .err file a waiting PDF child sees)."""

from __future__ import annotations

import os
import signal
import sys

import numpy as np
import pytest

from labsuite.experiments.results import FigureSpec, Line, Panel
from labsuite.report.farm import FigureFarm
from labsuite.report.figures import render_formats

pytestmark = pytest.mark.skipif(not (hasattr(os, "fork") and sys.platform.startswith("linux")),
                                reason="the figure farm forks (Linux)")


def _spec(key: str, n: int = 50) -> FigureSpec:
    x = np.linspace(0.0, 1.0, n)
    return FigureSpec(key=key, caption_key="c", panels=(Panel(lines=(Line(x, x**2, "a"),), xlabel="x [1]",
                                                              ylabel="y [1]"),))


def test_the_farm_draws_what_render_formats_draws_and_fills_the_cache(tmp_path):
    specs = [_spec("a"), _spec("b", 80), _spec("c", 120)]
    farm = FigureFarm([(n, s, {fmt: tmp_path / "cache" / f"digest{n}.{fmt}" for fmt in ("svg", "png")})
                       for n, s in enumerate(specs)], formats=("svg", "png"), workers=2)
    try:
        out = farm.wait()
        for n, spec in enumerate(specs):
            # deterministic drawings: the farm's bytes are render_formats' bytes
            assert out[n] == render_formats(spec, formats=("svg", "png"))
            assert (tmp_path / "cache" / f"digest{n}.png").read_bytes() == out[n]["png"]
            assert (farm.folder / f"{n}.svg").read_bytes() == out[n]["svg"]
        assert not list(farm.folder.glob(".*.tmp")), "every hand-off file renamed into place"
    finally:
        farm.close()
    assert not farm.folder.exists()


def test_a_figure_that_fails_is_an_error_and_the_others_are_drawn(tmp_path, monkeypatch):
    import labsuite.report.figures as F

    real = F.figure_to_matplotlib

    def broken(spec):
        if spec.key == "bad":
            raise ValueError("no data to draw")
        return real(spec)

    monkeypatch.setattr(F, "figure_to_matplotlib", broken)  # the workers are forked: they see the patch
    farm = FigureFarm([(0, _spec("good"), {}), (1, _spec("bad"), {})], formats=("png", "svg"), workers=2)
    try:
        out = farm.wait()
        assert set(out[0]) == {"png", "svg"}
        assert out[1] == "ValueError: no data to draw"
        assert (farm.folder / "1.err").read_text() == out[1]
    finally:
        farm.close()


def test_a_killed_worker_leaves_errors_not_a_hang(tmp_path, monkeypatch):
    import labsuite.report.figures as F

    monkeypatch.setattr(F, "figure_to_matplotlib", lambda spec: os.kill(os.getpid(), signal.SIGKILL))
    farm = FigureFarm([(0, _spec("a"), {}), (1, _spec("b"), {})], formats=("png", "svg"), workers=1)
    try:
        out = farm.wait()
        assert all(isinstance(v, str) and "ended before drawing it" in v and "-9" in v for v in out.values())
        assert (farm.folder / "0.err").exists() and (farm.folder / "1.err").exists()  # a PDF child stops waiting
    finally:
        farm.close()


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="at least one figure"):
        FigureFarm([], formats=("png",))
    with pytest.raises(ValueError, match="expected 'svg' and/or 'png'"):
        FigureFarm([(0, _spec("a"), {})], formats=("jpeg",))


def test_the_workers_yield_the_cores_to_the_pdf_and_the_controller_builds(monkeypatch):
    import labsuite.report.figures as F
    from labsuite.report.farm import NICE

    def report_niceness(spec):
        raise ValueError(f"niceness {os.nice(0)}")

    monkeypatch.setattr(F, "figure_to_matplotlib", report_niceness)
    farm = FigureFarm([(0, _spec("a"), {})], formats=("png",), workers=1)
    try:
        assert farm.wait()[0] == f"ValueError: niceness {os.nice(0) + NICE}"
    finally:
        farm.close()
