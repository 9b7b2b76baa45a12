"""Benchmark: HTML + PDF report from cached experiment results must take <= 10 s.

Usage::

    python benchmarks/bench_report.py [--cache-dir DIR] [--lang es] [--repeat 2] [--budget-s 10]

The experiments are run (or loaded from the cache) first; that time is not part of the budget. Then the
report is rendered ``--repeat`` times into a temporary directory: the first repeat renders every figure
("cold": matplotlib, in parallel processes), later ones reuse the rendered-figure cache ("warm", as a
second ``labsuite report`` does). Wall and CPU time of each stage are printed. The budget applies to the
warm repeats (``--cold`` applies it to the first repeat too). Exit status 1 when it is exceeded.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path


def _cpu_s() -> float:
    """CPU time of this process and its finished children, s (wall time is noisy on a shared machine)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def main(argv=None) -> int:
    """Run the benchmark; returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache-dir", default=None, help="experiment cache directory")
    ap.add_argument("--lang", default="es", choices=("es", "en"))
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--budget-s", type=float, default=10.0)
    ap.add_argument("--only", nargs="+", default=None)
    ap.add_argument("--cold", action="store_true", help="apply the budget to the cold (first) repeat too")
    args = ap.parse_args(argv)

    from labsuite.report.build import write_report
    from labsuite.report.commands import collect_results

    t0 = time.perf_counter()
    results = collect_results(args.only, cache=True, cache_dir=args.cache_dir)
    print(f"experiments (cached or run): {time.perf_counter() - t0:.2f} s, {len(results)} results, "
          f"{sum(len(r.figures) for r in results.values())} figures")
    worst = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            t0, c0 = time.perf_counter(), _cpu_s()
            files = write_report(results, Path(tmp) / "report", lang=args.lang, pdf=True,
                                 figure_cache=Path(tmp) / "figure-cache")
            wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
            if i > 0 or args.cold or args.repeat == 1:
                worst = max(worst, wall)
            stages = ", ".join(f"{k} {v:.2f} s" for k, v in files.timings_s.items())
            print(f"repeat {i + 1}: HTML + PDF {wall:.2f} s wall, {cpu:.2f} s CPU incl. figure workers ({stages}); "
                  f"{files.pdf.stat().st_size / 1e6:.2f} MB PDF, load average {os.getloadavg()[0]:.1f}")
    ok = worst <= args.budget_s
    print(f"{'PASS' if ok else 'FAIL'}: slowest {worst:.2f} s, budget {args.budget_s:.1f} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
