"""Hand-made ExperimentResult fixtures for the report tests (test data only, never shipped as results)."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.experiments.results import ExperimentResult, FigureSpec, Finding, Line, Panel, Table


def make_results() -> dict[str, ExperimentResult]:
    """A small but complete set: a concept, two simulation experiments, a failure, a rig and a paper one."""
    t = np.linspace(0.0, 10.0, 501)
    step = FigureSpec(
        key="step", caption_key="test.fig.step", caption_params={"phi0_rad": 0.2},
        panels=(Panel(lines=(Line(t, 0.2 * np.exp(-t) * np.cos(3 * t), "φ"),
                             Line(t, 0.1 * np.exp(-0.5 * t), "θ", "--")),
                      xlabel="t [s]", ylabel="angle [rad]", hlines=((0.0, "ref"),)),
                Panel(lines=(Line(t, 2.0 + 0.5 * np.sin(t), "v_φ", "step"),), xlabel="t [s]", ylabel="u [V]")),
        ncols=2)
    bars = FigureSpec(key="cost", caption_key="test.fig.cost",
                      panels=(Panel(lines=(Line(np.arange(3.0), np.array([1.0, 0.7, 0.4]), "J"),),
                                    xlabel="design", ylabel="J [-]", kind="bar", categories=("Q1", "Q2", "Q3")),))
    heat = FigureSpec(key="map", caption_key="test.fig.map",
                      panels=(Panel(lines=(Line(np.linspace(0, 1, 5), np.linspace(0, 2, 4)),),
                                    xlabel="σ [-]", ylabel="h [s]", kind="heatmap",
                                    z=np.arange(20.0).reshape(4, 5)),))
    table = Table(key="sweep", caption_key="test.tab.sweep", columns=("design", "J", "@test.col.settling", "ok"),
                  rows=(("Q1 R1", 12.5, 3.25, True), ("Q2 R1", 1.5e-7, None, False)), units=("", "", "s", ""))
    return {
        "concept-margins": ExperimentResult(
            name="concept-margins", title_key="test.title.margins", section="guide-3.1.5",
            numbers={"gm_low": 0.5, "pm_deg": 60.0},
            findings=(Finding("test.finding.margins", {"pm_deg": 71.234}),), meta={"seed": 1}),
        "lqr-sweep": ExperimentResult(
            name="lqr-sweep", title_key="test.title.lqr", section="guide-3.2.7",
            numbers={"J.Q1R1": 12.5, "J.Q2R1": 1.5e-7}, tables=(table,), figures=(step, bars),
            findings=(Finding("test.finding.J", {"pct": -34.21}),),
            meta={"seed": 7, "spec_digest": "ab" * 32, "fmu": {"sha256": "cd" * 32}}),
        "kalman": ExperimentResult(
            name="kalman", title_key="test.title.kalman", section="guide-3.2.8", status="failed",
            error="SimulationError: solver diverged at t = 3.2 s <block kalman>", meta={"seed": 8}),
        "rig-steps": ExperimentResult(
            name="rig-steps", title_key="test.title.rig", section="guide-3.3.1", figures=(heat,),
            findings=(Finding("test.finding.not_in_catalog", {"x": 1}),), meta={"seed": 9}),
        "paper-lmi": ExperimentResult(
            name="paper-lmi", title_key="test.title.paper", section="paper-4.4",
            numbers={"lmi.mu": 0.4871, "T_s": 30.2}, meta={"seed": 10}),
    }


TEST_MESSAGES = {
    "test.fig.step": "Step response from φ(0) = {phi0_rad:.2f} rad.",
    "test.fig.cost": "Cost J of three designs.",
    "test.fig.map": "Feasibility map.",
    "test.tab.sweep": "LQR sweep.",
    "test.col.settling": "settling time",
    "test.title.margins": "LQR margins of the design",
    "test.finding.margins": "The phase margin is {pm_deg:.1f}°.",
    "test.title.lqr": "LQR for several Q and R",
    "test.finding.J": "J changes by {pct:+.1f} %.",
    "test.title.kalman": "Kalman filter",
    "test.title.rig": "Step tests on the rig",
    "test.title.paper": "LMI of Proposition 1",
}


@pytest.fixture
def results() -> dict[str, ExperimentResult]:
    return make_results()


@pytest.fixture
def catalog_with_test_keys():
    """The shipped English catalog plus the fixtures' keys (except ``test.finding.not_in_catalog``)."""
    from labsuite.report.catalog import load_catalog

    def make(lang: str = "en"):
        cat = load_catalog(lang)
        cat.messages = {**cat.messages, **TEST_MESSAGES}
        return cat

    return make


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt

    plt.close("all")
