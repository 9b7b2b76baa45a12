"""Benchmark of the experiment pipeline: every shipped experiment from scratch, then again from the cache.

Budgets (issue 6): all experiments from scratch <= 60 s on this 2-core machine, <= 5 s when nothing
changed (every result from the cache). The FMUs are built beforehand (``labsuite.fmu.ensure_fmu``; their
build is the FMU layer's cost, benchmarked in ``bench_fmu.py``), the cache directory is a fresh temporary
one. Run::

    python benchmarks/bench_experiments.py [--jobs 2] [--keep DIR]

Prints the wall time of each experiment and of both passes; exit status 1 when a budget is exceeded or an
experiment failed.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

BUDGET_SCRATCH_S = 60.0
BUDGET_CACHED_S = 5.0


def main(argv=None) -> int:
    """Run the benchmark; returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--keep", default=None, help="cache/output directory to keep (default: a temporary one)")
    args = ap.parse_args(argv)

    from labsuite.experiments.library._sim import RIG_VARIANT
    from labsuite.experiments.registry import get_spec, spec_names
    from labsuite.experiments.runner import run_many
    from labsuite.fmu import ensure_fmu
    from labsuite.models import get_plant

    t0 = time.perf_counter()
    for plant, variant in (("twin-rotor", None), ("twin-rotor", RIG_VARIANT), ("helicopter-3dof", None)):
        ensure_fmu(get_plant(plant, variant=variant), fmi_version=2)
    print(f"FMUs ready in {time.perf_counter() - t0:.1f} s (not counted)")

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench-exp-"))
    cache, out = work / "cache", work / "out"
    specs = [get_spec(n) for n in spec_names()]
    status = 0
    times = {}
    for label in ("scratch", "cached"):
        t = time.perf_counter()
        reps = run_many(specs, cache_dir=cache, out_dir=out, workers=args.jobs)
        times[label] = time.perf_counter() - t
        n_cached = sum(r.cached for r in reps)
        failed = [r.result.name for r in reps if r.result.status != "ok"]
        print(f"\n{label}: {times[label]:.2f} s wall, {len(reps)} experiments, {n_cached} from the cache, "
              f"{len(failed)} failed {failed or ''}")
        for r in sorted(reps, key=lambda r: -r.wall_time_s):
            print(f"  {r.result.name:40s} {r.wall_time_s:7.2f} s {'cached' if r.cached else ''}")
        if failed:
            status = 1
    for label, budget in (("scratch", BUDGET_SCRATCH_S), ("cached", BUDGET_CACHED_S)):
        ok = times[label] <= budget
        print(f"{label:8s} {times[label]:7.2f} s  budget {budget:5.1f} s  {'OK' if ok else 'EXCEEDED'}")
        status |= 0 if ok else 1
    print(f"results in {out}")
    return status


if __name__ == "__main__":
    sys.exit(main())
