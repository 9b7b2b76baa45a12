"""Per-student feedback HTML: scores, feedback lines and plots of the student's closed loop (inline SVG)."""

from __future__ import annotations

import io
from importlib import resources
from pathlib import Path

import numpy as np

__all__ = ["render_feedback", "write_feedback"]


def _figure_svg(task_id: str, traces: dict, ref) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = ref.model
    names = ref["x0_offset_names"] or list(m.output_names)
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    try:
        for label, tr in traces.items():
            for s in names:
                i = tr.state_names.index(s)
                unit = m.states[i].unit
                axes[0].plot(tr.t_s, tr.x[:, i] - ref["x0"][i], label=f"{s} - {s}0 [{unit}] ({label})")
            for j, c in enumerate(tr.control_names):
                if tr.u.size:
                    axes[1].step(tr.t_s[:len(tr.u)], tr.u[:, j], where="post", label=f"{c} [V] ({label})")
        for c, (lo, hi) in m.input_limits.items():
            if c in traces[next(iter(traces))].control_names:
                axes[1].axhline(lo, color="k", lw=0.6, ls="--")
                axes[1].axhline(hi, color="k", lw=0.6, ls="--")
        axes[0].set_ylabel("deviation")
        axes[1].set_ylabel("control")
        axes[1].set_xlabel("t [s]")
        for ax in axes:
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, ncol=2)
        axes[0].set_title(f"task {task_id}: your closed loop")
        buf = io.StringIO()
        fig.savefig(buf, format="svg")
    finally:
        plt.close(fig)
    svg = buf.getvalue()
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
            figures.append({"svg": _figure_svg(task_id, usable, ref),
                            "caption": f"{task_id}: deviations from the operating point and controls "
                                       "(nominal = no noise; noisy = process and measurement noise)"})
    m = ref.model
    units = {q.name: q.unit for q in m.parameters}
    params = [(k, float(v), units[k]) for k, v in ref.parameters.items() if k in spec.spread]
    return env.from_string(text).render(r=result, spec=spec, figures=figures, parameters=params, np=np)


def write_feedback(result, spec, ref, path: str | Path) -> Path:
    """Write ``feedback.html``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render_feedback(result, spec, ref), encoding="utf-8")
    return path
