"""Feedback page: the closed-loop plots are the report layer's figures, the page is self-contained."""

from __future__ import annotations

import numpy as np

from labsuite.grading import results as gr
from labsuite.grading.closed_loop import Trace
from labsuite.grading.feedback import closed_loop_figure, render_feedback
from labsuite.grading.reference import compute_reference
from labsuite.grading.variants import student_parameters
from labsuite.report.figures import PALETTE


def _trace(ref, n=50, dt=0.01):
    m = ref.model
    t = dt * np.arange(n + 1)
    dx = np.outer(np.exp(-t), ref["dx0"])
    u = np.tile(ref["u0"], (n + 1, 1)) + 0.1  # one command per sample (the last one held at t_final)
    return Trace(t, ref["x0"] + dx, u, m.state_names, tuple(m.input_names[i] for i in m.control_indices))


def test_closed_loop_figure_data_and_limits(twin_numeric, secret):
    ref = compute_reference(twin_numeric, student_parameters(twin_numeric, "s001", secret))
    tr = _trace(ref)
    fig = closed_loop_figure("lqg", {"nominal": tr, "noisy": tr}, ref)
    assert fig.ncols == 2 and len(fig.panels) == 4  # deviations over controls, one column per episode
    dev = fig.panels[0]
    assert [ln.label.split(" ")[0] for ln in dev.lines] == ref["x0_offset_names"]
    i = ref.model.state_names.index(ref["x0_offset_names"][0])
    # exact: the plotted deviation is the trace minus the operating point (no resampling below 2000 points)
    np.testing.assert_allclose(dev.lines[0].y, np.exp(-tr.t_s) * ref["dx0"][i], rtol=1e-12, atol=1e-15)
    ctl = fig.panels[2]
    assert all(ln.style == "step" and ln.x.size == tr.t_s.size for ln in ctl.lines)
    limits = {v for lo_hi in ref.model.input_limits.values() for v in lo_hi}
    assert {v for v, _ in ctl.hlines} == limits


def test_feedback_page_uses_report_style_and_is_self_contained(twin_numeric, secret):
    ref = compute_reference(twin_numeric, student_parameters(twin_numeric, "s001", secret))
    tests = (gr.TestResult(name="lqg", score=1.0, max_score=2.0, output="cost J = 1 <b>", visibility="visible"),)
    result = gr.GradeResult(student_id="s001", assignment=twin_numeric.name, tests=tests,
                         execution_time_s=0.5, problems=(), meta={"isolation": "test", "notes": []},
                         traces={"lqg": {"nominal": _trace(ref)}})
    html = render_feedback(result, twin_numeric, ref)
    assert html.count("<svg") == 1 and "<?xml" not in html
    assert PALETTE[0].lower() in html.lower()  # the report's palette, i.e. drawn by report.figures
    assert "&lt;b&gt;" in html  # feedback text is escaped
    assert "src=\"http" not in html and "href=\"http" not in html  # no external resources
