"""Per-student feedback HTML: scores, feedback lines and plots of the student's closed loop (inline SVG).

The plots are declared as :class:`~labsuite.experiments.results.FigureSpec` (one column per episode, the
deviations from the operating point above and the commanded controls with their limits below) and drawn by
the report layer's :func:`labsuite.report.figures.render_figure`, so the feedback looks like the report's
figures (same style, palette and SVG settings). The SVG is inlined: the page needs no other file.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from labsuite.experiments.results import FigureSpec, Line, Panel

__all__ = ["closed_loop_figure", "render_feedback", "write_feedback"]


def closed_loop_figure(task_id: str, traces: dict, ref) -> FigureSpec:
    """The declarative figure of one closed-loop task.

    Parameters
    ----------
    task_id : str
        Task id (the figure's key is ``closed-loop-<task_id>``).
    traces : dict
        Episode label (``"nominal"``, ``"noisy"``) -> :class:`~labsuite.grading.closed_loop.Trace` with at
        least two samples.
    ref : Reference
        The student's reference (model, operating point, offset states).

    Returns
    -------
    FigureSpec
        Two panels per episode (columns): the deviations ``x - x0`` of the offset states (or the outputs) in
        their units, and the commanded controls in their units with the input limits as reference lines.
    """
    m = ref.model
    names = ref["x0_offset_names"] or list(m.output_names)
    units = {v.name: v.unit for v in (*m.states, *m.inputs)}
    top, bottom = [], []
    for label, tr in traces.items():
        t_s = np.asarray(tr.t_s, float)
        lines = tuple(Line(x=t_s, y=tr.x[:, tr.state_names.index(s)] - ref["x0"][m.state_names.index(s)],
                           label=f"{s} − {s}0 [{units[s]}]") for s in names)
        top.append(Panel(lines=lines, xlabel="t [s]", ylabel="deviation", title=f"{task_id}: {label}"))
        controls = []
        if tr.u.size:
            # one command per sample (held until the next one; at the final time the held last one)
            controls = [Line(x=t_s, y=tr.u[:, j], label=f"{c} [{units[c]}]",
                             style="step") for j, c in enumerate(tr.control_names)]
        limits = sorted({v for c in tr.control_names for v in m.input_limits.get(c, ())})
        bottom.append(Panel(lines=tuple(controls), xlabel="t [s]", ylabel="control",
                            hlines=tuple((float(v), "limit" if k == 0 else "") for k, v in enumerate(limits))))
    return FigureSpec(key=f"closed-loop-{task_id}", caption_key="grading.closed_loop", panels=(*top, *bottom),
                      ncols=len(traces))


def _svg(spec: FigureSpec) -> str:
    from labsuite.report.figures import render_figure

    svg = render_figure(spec, fmt="svg").decode("utf-8")
    return svg[svg.index("<svg"):]


def render_feedback(result, spec, ref) -> str:
    """The feedback page as a self-contained HTML string."""
    import jinja2

    text = (resources.files("labsuite.grading") / "data" / "feedback.html.j2").read_text(encoding="utf-8")
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)
    figures = []
    for task_id, traces in result.traces.items():
        usable = {k: t for k, t in traces.items() if len(t.t_s) > 1}
        if usable:
            figures.append({"svg": _svg(closed_loop_figure(task_id, usable, ref)),
                            "caption": f"{task_id}: deviations from the operating point and controls "
                                       "(nominal = no noise; noisy = process and measurement noise)"})
    m = ref.model
    units = {q.name: q.unit for q in m.parameters}
    params = [(k, float(v), units[k]) for k, v in ref.parameters.items() if k in spec.spread]
    return env.from_string(text).render(r=result, spec=spec, figures=figures, parameters=params, np=np)


def write_feedback(result, spec, ref, path: str | Path) -> Path:
    """Write ``feedback.html`` (atomically)."""
    from labsuite.grading.results import write_atomic

    return write_atomic(path, render_feedback(result, spec, ref))
