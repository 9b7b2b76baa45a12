"""Benchmark: grading time of one submission and of a class on this machine's cores.

Grades the reference submission of each shipped assignment once (numeric checks + the full closed-loop
task with its two episodes in the sandbox), then grades a class of ``--class-size`` reference submissions
of the guide's assignment with ``grade_all(workers=--workers)`` and extrapolates linearly to 100
submissions. Targets (issue 8): one submission <= 10 s; 100 submissions on 2 cores <= 10 min. It also
measures the sandbox's own overhead (issue 13): ``--sessions`` controller sessions of a trivial controller
(start, ``init``, 100 steps, teardown) in the bubblewrap sandbox and, in the same process, as a plain process
(the ``--unsafe-no-isolation`` path), and reports the ratio; and (issue 15) the cost of building an episode from the
loop recipe and running it on the master against the pre-recipe grader's direct fmpy ``FMU2Slave`` loop, both
with the reference controller in this process (no sandbox), interleaved (``--episodes`` each). Run:
``python benchmarks/bench_grading.py [--class-size 6] [--workers 2] [--sessions 10]``; exits 1 when a target
is missed.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

SECRET = b"benchmark-secret-0123456789"


def main(argv=None) -> int:
    from labsuite.grading.grade import grade_all, grade_submission
    from labsuite.grading.sandbox import isolation_summary
    from labsuite.grading.solution import write_reference_submission
    from labsuite.grading.spec import load_assignment

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--class-size", type=int, default=6)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sessions", type=int, default=10)
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--compare-pool", action="store_true",
                    help="also grade the class with one persistent process pool (the pre-issue-13 scheme)")
    args = ap.parse_args(argv)
    ok = True
    print(f"sandbox: {isolation_summary()}  (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sandboxed, plain = _session_overhead(tmp, args.sessions)
        if sandboxed is not None:
            print(f"controller session (start + init + 100 steps + teardown), median of {args.sessions}: sandbox "
                  f"{sandboxed * 1e3:.0f} ms, plain process {plain * 1e3:.0f} ms, ratio {sandboxed / plain:.2f}, "
                  f"overhead {(sandboxed - plain) * 1e3:.0f} ms per session")
        for name in ("twin-rotor-lqg", "helicopter-delay"):
            recipe_s, direct_s = _episode_overhead(name, args.episodes)
            print(f"{name:18s} nominal episode, in-process controller, median of {args.episodes}: loop recipe + "
                  f"master {recipe_s * 1e3:.0f} ms, direct FMU2Slave loop {direct_s * 1e3:.0f} ms, "
                  f"ratio {recipe_s / direct_s:.2f}")
        for name in ("twin-rotor-lqg", "helicopter-delay"):
            spec = load_assignment(name)
            sub = write_reference_submission(spec, "bench01", SECRET, tmp / name / "bench01")
            t0 = time.perf_counter()
            r = grade_submission(sub, spec, secret=SECRET, student_id="bench01", out_dir=tmp / "out" / name)
            dt = time.perf_counter() - t0
            ok &= dt <= 10.0 and r.score == r.max_score
            print(f"{name:18s} one submission: {dt:6.2f} s (target <= 10 s), score {r.score:g}/{r.max_score:g}")
        spec = load_assignment("twin-rotor-lqg")
        cls = tmp / "class"
        for i in range(args.class_size):
            write_reference_submission(spec, f"s{i:03d}", SECRET, cls / f"s{i:03d}")
        t0 = time.perf_counter()
        rows = grade_all(cls, spec.source, secret=SECRET, out_dir=tmp / "class-out", workers=args.workers)
        dt = time.perf_counter() - t0
        per = dt / len(rows)
        t100 = per * 100
        ok &= t100 <= 600 and all(r["score"] == spec.max_score for r in rows)
        print(f"class of {len(rows)} on {args.workers} workers ({os.cpu_count()} cores): {dt:.1f} s, "
              f"{per:.2f} s per submission -> 100 submissions ~ {t100 / 60:.1f} min (target <= 10 min)")
        if args.compare_pool:  # the baseline: one persistent worker pool for the whole class (no per-process isolation)
            from concurrent.futures import ProcessPoolExecutor

            from labsuite.grading.grade import _grade_one

            jobs = [(str(cls / f"s{i:03d}"), str(spec.source), SECRET, f"s{i:03d}", str(tmp / "pool-out"), None)
                    for i in range(args.class_size)]
            t0 = time.perf_counter()
            with ProcessPoolExecutor(max_workers=args.workers) as pool:
                base = list(pool.map(_grade_one, jobs))
            dt0 = time.perf_counter() - t0
            assert all(r["score"] == spec.max_score for r in base)
            print(f"  baseline, one persistent pool: {dt0:.1f} s; per-submission processes / pool = {dt / dt0:.2f}")
    return 0 if ok else 1


def _session_overhead(tmp: Path, n: int) -> tuple[float | None, float]:
    """Median wall time of one controller session in the sandbox and as a plain process (same controller)."""
    import statistics
    from unittest import mock

    import labsuite.grading.sandbox as sb

    ctrl = tmp / "controller.py"
    ctrl.write_text("import numpy as np\nclass Controller:\n    def __init__(self, info): pass\n"
                    "    def step(self, t_s, y): return {'u': float(np.tanh(y['y']))}\n")

    def one(limits) -> float:
        t0 = time.perf_counter()
        with sb.ControllerSession(ctrl, controls=["u"], limits=limits) as s:
            s.init({})
            for k in range(100):
                s.step(0.01 * k, {"y": 1.0})
        return time.perf_counter() - t0

    iso = sb.isolation_status()
    boxed, plain = [], []
    for _ in range(n):  # interleaved, so that a change of the machine's load hits both alike
        if iso.available:
            boxed.append(one(sb.SandboxLimits()))
        with mock.patch.object(sb, "isolation_status", lambda: sb.Isolation(False, "none", "benchmark")):
            plain.append(one(sb.SandboxLimits(unsafe_no_isolation=True)))
    return (statistics.median(boxed) if boxed else None), statistics.median(plain)


class _InProcessSession:
    """The controller-session protocol in this process (benchmark only: the reference controller, no sandbox)."""

    def __init__(self, source: str):
        self.source = source

    def init(self, info):
        env: dict = {}
        exec(compile(self.source, "controller.py", "exec"), env)  # noqa: S102 - labsuite's own reference controller
        self.ctrl = env["Controller"](info)

    def step(self, t_s, y):
        return self.ctrl.step(t_s, y)


def _direct_loop(spec, task, ref, info, source) -> None:
    """The pre-recipe grader's nominal episode: fmpy's FMU2Slave stepped once per sample, controls clipped."""
    import shutil

    import numpy as np
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from labsuite.fmu import ensure_fmu

    m = ref.model
    dt = float(task.option("sample_time_s"))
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
    session = _InProcessSession(source)
    session.init(info)
    ci = list(m.control_indices)
    controls = [m.input_names[i] for i in ci]
    vr_u, vr_x = [vr[n] for n in m.input_names], [vr[s] for s in m.state_names]
    try:
        for k in range(int(round(float(task.option("t_final_s")) / dt))):
            cmd = session.step(k * dt, {s: float(x[m.state_names.index(s)]) for s in task.option("measured")})
            u = np.zeros(len(m.input_names))
            u[ci] = [np.clip(cmd[c], *m.input_limits[c]) for c in controls]
            fmu.setReal(vr_u, [float(v) for v in u])
            fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
            x = np.array(fmu.getReal(vr_x))
    finally:
        fmu.terminate()
        fmu.freeInstance()
        shutil.rmtree(tmp, ignore_errors=True)


def _episode_overhead(name: str, n: int) -> tuple[float, float]:
    """Median wall time of one nominal episode from the loop recipe and of the direct FMU2Slave loop."""
    import statistics

    from labsuite.grading.closed_loop import run_closed_loop
    from labsuite.grading.grade import controller_info
    from labsuite.grading.reference import compute_reference
    from labsuite.grading.solution import _controller_source
    from labsuite.grading.spec import load_assignment
    from labsuite.grading.variants import student_parameters

    spec = load_assignment(name)
    task = next(t for t in spec.tasks if t.kind == "closed_loop")
    params = student_parameters(spec, "bench01", SECRET)
    ref = compute_reference(spec, params)
    info, source = controller_info(spec, task, params), _controller_source(spec, ref, task)
    recipe, direct = [], []
    for _ in range(n):  # interleaved, so that a change of the machine's load hits both alike
        t0 = time.perf_counter()
        tr = run_closed_loop(_InProcessSession(source), ref, spec, task, noisy=False, student_id="bench01", info=info)
        recipe.append(time.perf_counter() - t0)
        assert tr.failure is None, tr.failure
        t0 = time.perf_counter()
        _direct_loop(spec, task, ref, info, source)
        direct.append(time.perf_counter() - t0)
    return statistics.median(recipe), statistics.median(direct)


if __name__ == "__main__":
    sys.exit(main())
