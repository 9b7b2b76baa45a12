"""Closed-loop grading: the plant FMU against the CasADi model, metrics, known-wrong controllers."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.grading.closed_loop import _FMUPlant, _ModelPlant, _settling_time
from labsuite.grading.grade import grade_submission
from labsuite.grading.solution import write_reference_submission
from labsuite.grading.spec import load_assignment
from labsuite.grading.variants import student_parameters


@pytest.mark.parametrize("name", ["twin-rotor-lqg", "helicopter-delay"])
def test_fmu_plant_matches_cvodes_model(name, secret):
    """Two integrations of the student's plant (FMU Radau IIA vs CVODES on the CasADi model) agree."""
    spec = load_assignment(name)
    m = spec.plant_model(student_parameters(spec, "s004", secret))
    op = m.operating_point(**spec.operating_point)
    x0 = op.x0 + 0.05
    fmu, model = _FMUPlant(m, spec, x0, 0.01), _ModelPlant(m, x0, 0.01)
    rng = np.random.default_rng(7)
    scale = np.array([1.0 if i in m.control_indices else 1e-3 for i in range(len(op.u0))])
    try:
        for k in range(100):
            u = op.u0 + scale * rng.normal(0.0, 0.5, len(op.u0))
            xa, xb = fmu.advance(0.01 * k, u), model.advance(0.01 * k, u)
            # atol 1e-5 (1 + |x|): both solvers are run at ~1e-8 relative accuracy per step; 100 steps of a
            # double integrator (helicopter) accumulate ~1e-6 absolute
            np.testing.assert_allclose(xa, xb, rtol=0, atol=1e-5 * (1 + np.max(np.abs(xb))))
    finally:
        fmu.close()


def test_settling_time():
    t = np.linspace(0.0, 10.0, 1001)
    e = np.exp(-t)
    # band 0.05: exp(-t) <= 0.05 from t = ln 20 = 2.996 s; grid 0.01 s
    assert _settling_time(t, e, 0.05) == pytest.approx(np.log(20.0), abs=0.01)
    assert _settling_time(t, np.ones_like(t), 0.05) == float("inf")
    assert _settling_time(t, 0.01 * e, 0.05) == 0.0


def _with_controller(tmp_path, spec, secret, body):
    sub = write_reference_submission(spec, "s005", secret, tmp_path / "sub")
    src = (sub / "controller.py").read_text().replace("class Controller:", "class Reference:")
    (sub / "controller.py").write_text(src + "\n\n" + body)
    return grade_submission(sub, spec, secret=secret, student_id="s005")


@pytest.mark.sandbox
def test_no_feedback_keeps_only_the_input_limit_points(tmp_path, secret):
    spec = load_assignment("twin-rotor-lqg")
    body = ("class Controller(Reference):\n    def step(self, t_s, y):\n"
            "        return {n: float(v) for n, v in zip(DATA['controls'], self.u0)}\n")
    r = _with_controller(tmp_path, spec, secret, body)
    loop = next(t for t in r.tests if t.task_id == "lqg")
    checks = spec.task("lqg").option("checks")
    # u = u0: phi keeps oscillating (damping ~1e-3), theta stays displaced, the noise makes it drift
    lost = sum(checks[k]["points"] for k in ("stable", "settling_time", "overshoot", "cost"))
    # exact: sums of the checks' stated points
    assert loop.score == pytest.approx(loop.max_score - lost, abs=1e-12), loop.output
    assert r.score == pytest.approx(spec.max_score - lost, abs=1e-12)


@pytest.mark.sandbox
def test_positive_feedback_runs_away_and_scores_zero(tmp_path, secret):
    spec = load_assignment("twin-rotor-lqg")
    body = ("class Controller(Reference):\n    def step(self, t_s, y):\n"
            "        u = super().step(t_s, y)\n"
            "        return {n: float(2 * u0 - u[n]) for n, u0 in zip(DATA['controls'], self.u0)}\n")
    r = _with_controller(tmp_path, spec, secret, body)
    loop = next(t for t in r.tests if t.task_id == "lqg")
    # clipped at the amplifier limits the loop does not blow up, but the yaw runs away: every check fails
    assert loop.score == 0.0 and "outside [-10, 10]" in loop.output and "does not return" in loop.output


@pytest.mark.sandbox
def test_runaway_helicopter_is_stopped_as_diverged(tmp_path, secret):
    """Full thrust on the front motor, full reverse on the back: the angles run away, the episode is cut."""
    spec = load_assignment("helicopter-delay")
    body = ("class Controller(Reference):\n    def step(self, t_s, y):\n"
            "        return {'V_f': 22.0, 'V_t': -22.0}\n")
    r = _with_controller(tmp_path, spec, secret, body)
    loop = next(t for t in r.tests if t.task_id == "delay_loop")
    assert loop.score == 0.0 and "the closed loop diverged at t = " in loop.output, loop.output
    t_stop = float(loop.output.split("diverged at t = ")[1].split(" s")[0])
    # the divergence rule looks at the angles (unit rad) only: > 1e3 x the 0.2 rad offset needs seconds of
    # full thrust, well inside the 20 s episode
    assert 1.0 < t_stop < 20.0
