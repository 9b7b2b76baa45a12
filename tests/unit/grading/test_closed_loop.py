"""Closed-loop grading: the episodes' loop recipe, the sandboxed-controller block, metrics, known-wrong controllers.

The wiring tests drive :func:`run_closed_loop` with an in-process stand-in for the sandbox session (the same
``init``/``step`` protocol, no sandbox: fast); the sandbox tests at the end grade real submissions.
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile

import casadi as ca
import numpy as np
import pytest

from labsuite.control.recipe import recipe_from_dict
from labsuite.grading.closed_loop import _settling_time, episode_recipe, run_closed_loop
from labsuite.grading.grade import controller_info, grade_submission
from labsuite.grading.reference import compute_reference
from labsuite.grading.sandbox import ControllerFailure
from labsuite.grading.solution import _controller_source, write_reference_submission
from labsuite.grading.spec import load_assignment
from labsuite.grading.variants import student_parameters


class InProcessSession:
    """The ``ControllerSession`` protocol in this process (tests only): runs a controller's source directly."""

    def __init__(self, source: str, *, fail_at_s: float | None = None, kind: str = "timeout"):
        self.source, self.fail_at_s, self.kind = source, fail_at_s, kind
        self.inits, self.times = 0, []

    def init(self, info):
        env: dict = {}
        exec(compile(self.source, "controller.py", "exec"), env)  # noqa: S102 - the test's own controller
        self.ctrl = env["Controller"](info)
        self.inits += 1

    def step(self, t_s, y):
        if self.fail_at_s is not None and t_s >= self.fail_at_s - 1e-12:
            raise ControllerFailure(f"no reply within 2 s at t = {t_s:g} s", kind=self.kind)
        self.times.append(t_s)
        return self.ctrl.step(t_s, dict(y))


def _setup(name, secret, *, t_final_s=None, plant=None, sid="s004"):
    spec = load_assignment(name)
    task = next(t for t in spec.tasks if t.kind == "closed_loop")
    opts = dict(task.options)
    if t_final_s is not None:
        opts["t_final_s"] = t_final_s
    if plant is not None:
        opts["plant"] = plant
    task = dataclasses.replace(task, options=opts)
    params = student_parameters(spec, sid, secret)
    ref = compute_reference(spec, params)
    return spec, task, ref, controller_info(spec, task, params), _controller_source(spec, ref, task)


def _cvodes(model, x0, t_s, u_all, dt_s):
    """The student's CasADi model integrated by CVODES over each sample with the recorded inputs held."""
    p = ca.DM(model.p_nominal)
    F = ca.integrator("plant", "cvodes", {"x": model.x, "p": model.u, "ode": model.f(model.x, model.u, p)},
                      0.0, dt_s, {"abstol": 1e-9, "reltol": 1e-8})
    xs = [np.asarray(x0, float)]
    for k in range(len(t_s) - 1):
        xs.append(np.asarray(F(x0=xs[-1], p=u_all[k])["xf"], float).ravel())
    return np.array(xs)


@pytest.mark.parametrize("name", ["twin-rotor-lqg", "helicopter-delay"])
def test_episode_plant_matches_cvodes_model(name, secret):
    """The recipe's plant FMU is the student's plant: the CasADi model with the student's parameters, integrated
    by CVODES with the inputs the FMU received, agrees."""
    spec, task, ref, info, src = _setup(name, secret, t_final_s=1.0)
    m = ref.model
    tr = run_closed_loop(InProcessSession(src), ref, spec, task, noisy=True, student_id="s004", info=info)
    assert tr.failure is None and tr.result.status == "ok"
    res = tr.result
    assert res.metadata["blocks"]["plant"]["type"] == "FMUBlock"
    u_all = np.column_stack([res[f"plant.{n}"] if f"plant.{n}" in res.signals else np.zeros(len(res.time_s))
                             for n in m.input_names])
    assert np.any(u_all[:, list(m.disturbance_indices)] != 0)  # the noisy episode drives the disturbance inputs
    xb = _cvodes(m, ref["x0"] + ref["dx0"], res.time_s, u_all, float(task.option("sample_time_s")))
    # atol 1e-5 (1 + |x|): the FMU's Radau IIA and CVODES both run at ~1e-8 relative accuracy per step; 100
    # steps of a double integrator (helicopter) accumulate ~1e-6 absolute
    np.testing.assert_allclose(tr.x, xb, rtol=0, atol=1e-5 * (1 + np.max(np.abs(xb))))


@pytest.mark.parametrize("name", ["twin-rotor-lqg", "helicopter-delay"])
def test_plant_model_option_is_the_same_loop_with_cvodes(name, secret):
    """``plant = "model"``: the recipe's loop (same wiring, noise and seed) with the CasADi plant under CVODES."""
    spec, task, ref, info, src = _setup(name, secret, t_final_s=1.0)
    _, task_m, _, _, _ = _setup(name, secret, t_final_s=1.0, plant="model")
    a = run_closed_loop(InProcessSession(src), ref, spec, task, noisy=True, student_id="s004", info=info)
    b = run_closed_loop(InProcessSession(src), ref, spec, task_m, noisy=True, student_id="s004", info=info)
    assert b.failure is None and b.result.metadata["blocks"]["plant"]["type"] == "CasadiPlant"
    assert set(a.result.signals) == set(b.result.signals)
    np.testing.assert_array_equal(a.result.time_s, b.result.time_s)
    noise = [k for k in a.result.signals if k.startswith("pnoise.")]
    assert noise
    for key in noise:  # the same noise realization (same recipe seed and block order)
        np.testing.assert_array_equal(a.result[key], b.result[key])
    # atol 1e-5 (1 + |x|): two integrators at ~1e-8 per step in a stable closed loop (measured 4e-6 over 15 s)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-5 * (1 + np.max(np.abs(a.x))))


def _direct_fmu2slave_loop(spec, task, ref, info, src):
    """The grader's closed loop before issue 15 (fmpy's FMU2Slave stepped once per sample, controls clipped)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from labsuite.fmu import ensure_fmu

    m = ref.model
    dt = float(task.option("sample_time_s"))
    n = int(round(float(task.option("t_final_s")) / dt))
    path = ensure_fmu(spec.plant, fmi_version=2, variant=spec.variant)
    md = read_model_description(str(path))
    tmp = tempfile.mkdtemp()
    extract(str(path), tmp)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=tmp, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="plant")
    x = ref["x0"] + ref["dx0"]
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.setReal([vr[p] for p in m.parameter_names], [float(v) for v in m.p_nominal])
    fmu.setReal([vr[s] for s in m.state_names], [float(v) for v in x])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    session = InProcessSession(src)
    session.init(info)
    ci = list(m.control_indices)
    controls = [m.input_names[i] for i in ci]
    xs, us = [x], []
    try:
        for k in range(n):
            cmd = session.step(k * dt, {s: float(x[m.state_names.index(s)]) for s in task.option("measured")})
            us.append([cmd[c] for c in controls])
            u = np.zeros(len(m.input_names))
            u[ci] = [np.clip(cmd[c], *m.input_limits[c]) for c in controls]
            fmu.setReal([vr[i] for i in m.input_names], [float(v) for v in u])
            assert fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt) in (0, None)
            x = np.array(fmu.getReal([vr[s] for s in m.state_names]))
            xs.append(x)
    finally:
        fmu.terminate()
        fmu.freeInstance()
        shutil.rmtree(tmp, ignore_errors=True)
    return np.array(xs), np.array(us)


@pytest.mark.parametrize("name", ["twin-rotor-lqg", "helicopter-delay"])
def test_nominal_episode_equals_the_direct_fmu2slave_loop(name, secret):
    """The master steps the same FMU with the same sampling and hold as the pre-recipe grader did."""
    spec, task, ref, info, src = _setup(name, secret, t_final_s=2.0)
    tr = run_closed_loop(InProcessSession(src), ref, spec, task, noisy=False, student_id="s004", info=info)
    x, u = _direct_fmu2slave_loop(spec, task, ref, info, src)
    # rtol 1e-12: the same C code with the same inputs in the same order; only round-off could differ (measured
    # here: bit-identical)
    np.testing.assert_allclose(tr.x, x, rtol=1e-12, atol=0)
    np.testing.assert_allclose(tr.u[:-1], u, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(tr.u[-1], tr.u[-2])  # at t_final the command is the held last one


def test_controller_failure_ends_the_episode_with_the_partial_trace(secret):
    spec, task, ref, info, src = _setup("twin-rotor-lqg", secret, t_final_s=1.0)
    session = InProcessSession(src, fail_at_s=0.05, kind="timeout")
    tr = run_closed_loop(session, ref, spec, task, noisy=False, student_id="s004", info=info)
    assert tr.failure == "no reply within 2 s at t = 0.05 s" and tr.failure_kind == "timeout"
    # the samples before the failing one are kept (t = 0, ..., 0.04 s)
    np.testing.assert_allclose(tr.t_s, 0.01 * np.arange(5), rtol=0, atol=1e-15)
    assert tr.result.status == "failed" and tr.x.shape == (5, len(ref.model.states))
    np.testing.assert_array_equal(tr.x[0], ref["x0"] + ref["dx0"])


def test_block_holds_at_final_time_and_clips_the_applied_controls(secret):
    spec, task, ref, info, src = _setup("twin-rotor-lqg", secret, t_final_s=0.5)
    big = src + "\n\nclass Controller(Controller):\n    def step(self, t_s, y):\n" \
                "        return {c: 100.0 * (-1) ** int(round(t_s / 0.01)) for c in DATA['controls']}\n"
    session = InProcessSession(big)
    tr = run_closed_loop(session, ref, spec, task, noisy=False, student_id="s004", info=info)
    res = tr.result
    # one controller call per sample before t_final (50), none at t_final (the command would act over nothing)
    np.testing.assert_allclose(session.times, 0.01 * np.arange(50), rtol=0, atol=1e-12)
    assert session.inits == 1
    lo, hi = ref.model.input_limits["v_phi"]
    assert np.all(res["controller.v_phi_cmd"][:-1] ** 2 == 1e4)  # the commands, recorded as given
    np.testing.assert_array_equal(res["plant.v_phi"], np.clip(res["controller.v_phi_cmd"], lo, hi))
    assert tr.failure is None  # an out-of-range command costs the input-limit points, it does not stop the loop


def test_episode_recipe_noise_seed_and_round_trip(secret):
    spec, task, ref, info, src = _setup("helicopter-delay", secret)
    nominal = episode_recipe(spec, task, ref, noisy=False, student_id="s004")
    noisy = episode_recipe(spec, task, ref, noisy=True, student_id="s004")
    assert not nominal.process_noise and not nominal.measurement_noise
    assert noisy.process_noise and noisy.measurement_noise and noisy.controller == "block"
    dt = float(task.option("sample_time_s"))
    psd = task.option("measurement_psd")
    m = ref.model
    # measurement_psd on the outputs becomes the recipe's per-sample variance PSD / dt (exact in floating point
    # up to one division)
    np.testing.assert_allclose(noisy.V, [psd[o] / dt for o in m.output_names], rtol=1e-15)
    np.testing.assert_allclose(noisy.W, [task.option("process_psd")[d] for d in
                                         (m.input_names[i] for i in m.disturbance_indices)], rtol=0)
    assert noisy.initial_state == dict(zip(m.state_names, (ref["x0"] + ref["dx0"]).tolist(), strict=True))
    assert noisy.seed == episode_recipe(spec, task, ref, noisy=True, student_id="s004").seed
    assert noisy.seed != episode_recipe(spec, task, ref, noisy=True, student_id="s005").seed
    assert recipe_from_dict(noisy.to_dict()) == noisy
    short = dataclasses.replace(task, options={**task.options, "t_final_s": 0.2})
    tr = run_closed_loop(InProcessSession(src), ref, spec, short, noisy=True, student_id="s004", info=info)
    assert tr.result.recipe["controller"] == "block" and tr.result.recipe["V"] == list(noisy.V)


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
