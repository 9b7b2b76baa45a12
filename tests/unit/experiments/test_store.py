"""Results written to JSON + NPZ load back identically."""

from __future__ import annotations

import json

import numpy as np

from labsuite.experiments.results import ExperimentResult, FigureSpec, Finding, Line, Panel, Table
from labsuite.experiments.store import load_result, write_result


def _result() -> ExperimentResult:
    x = np.linspace(0, 1, 5)
    fig = FigureSpec(key="f", caption_key="fig.x", ncols=2, caption_params={"a": 1.5},
                     panels=(Panel(lines=(Line(x, x**2, "y", "--"), Line(x, -x, "z")), xlabel="t [s]",
                                   ylabel="y [rad]", hlines=((0.5, "ref"),)),
                             Panel(kind="heatmap", z=np.arange(6.0).reshape(2, 3), categories=("a", "b", "c"))))
    return ExperimentResult(name="n", title_key="t", section="s", numbers={"a_s": 1.0, "b": float("nan"), "ok": True},
                            tables=(Table("t", "tab.x", ("c1", "c2"), ((1, "x"), (2.5, None)), ("s", "")),),
                            figures=(fig,), findings=(Finding("k", {"pct": 3.0}),), meta={"seed": 3})


def test_roundtrip(tmp_path):
    res = _result()
    write_result(res, tmp_path / "r")
    back = load_result(tmp_path / "r")
    assert back.name == res.name and back.findings == res.findings
    assert back.numbers["b"] is None  # NaN is written as null
    assert back.tables[0].rows == ((1, "x"), (2.5, None))
    f0, f1 = res.figures[0], back.figures[0]
    assert f1.caption_params == {"a": 1.5} and f1.ncols == 2
    for p0, p1 in zip(f0.panels, f1.panels, strict=True):
        assert (p1.xlabel, p1.ylabel, p1.kind, p1.hlines, p1.categories) == (p0.xlabel, p0.ylabel, p0.kind,
                                                                             p0.hlines, p0.categories)
        for l0, l1 in zip(p0.lines, p1.lines, strict=True):
            # exact: float64 arrays stored in NPZ
            np.testing.assert_array_equal(l1.x, l0.x)
            np.testing.assert_array_equal(l1.y, l0.y)
            assert (l1.label, l1.style) == (l0.label, l0.style)
    np.testing.assert_array_equal(f1.panels[1].z, f0.panels[1].z)
    # the result file is plain JSON with sorted keys
    data = json.loads((tmp_path / "r" / "result.json").read_text(encoding="utf-8"))
    assert data["numbers"]["a_s"] == 1.0 and data["status"] == "ok"
    assert not list((tmp_path / "r").glob(".tmp-*"))
