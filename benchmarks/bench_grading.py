"""Benchmark: grading time of one submission and of a class on this machine's cores.

Grades the reference submission of each shipped assignment once (numeric checks + the full closed-loop
task with its two episodes in the sandbox), then grades a class of ``--class-size`` reference submissions
of the guide's assignment with ``grade_all(workers=--workers)`` and extrapolates linearly to 100
submissions. Targets (issue 8): one submission <= 10 s; 100 submissions on 2 cores <= 10 min. Run:
``python benchmarks/bench_grading.py [--class-size 6] [--workers 2]``; exits 1 when a target is missed.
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
    args = ap.parse_args(argv)
    ok = True
    print(f"sandbox: {isolation_summary()}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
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
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
