"""Benchmark: grading time of one submission and of a class on this machine's cores.

Grades the reference submission of each shipped assignment once (numeric checks + the full closed-loop
task with its two episodes in the sandbox), then grades a class of ``--class-size`` reference submissions
of the guide's assignment with ``grade_all(workers=--workers)`` and extrapolates linearly to 100
submissions. Targets (issue 8): one submission <= 10 s; 100 submissions on 2 cores <= 10 min. It also
measures the sandbox's own overhead (issue 13): ``--sessions`` controller sessions of a trivial controller
(start, ``init``, 100 steps, teardown) in the bubblewrap sandbox and, in the same process, as a plain process
(the ``--unsafe-no-isolation`` path), and reports the ratio. Run:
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


if __name__ == "__main__":
    sys.exit(main())
