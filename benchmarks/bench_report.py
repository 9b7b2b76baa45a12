"""Benchmark: HTML + PDF report from cached experiment results, against a baseline on the same inputs.

Usage::

    python benchmarks/bench_report.py [--cache-dir DIR] [--lang es] [--repeat 2] [--budget-s 10]
                                      [--baseline SRC_DIR] [--max-ratio 1.0]

The experiments are run (or loaded from the cache) first; that time is not part of the budget. Then the
report is rendered ``--repeat`` times into a temporary directory: the first repeat renders every figure
("cold": matplotlib, in parallel processes), later ones reuse the rendered-figure cache ("warm", as a
second ``labsuite report`` does). Wall and CPU time of each stage are printed.

``--baseline SRC_DIR`` (the ``src`` folder of another checkout, e.g. a ``git worktree`` of an older commit)
renders the same results (pickled once, so both read identical inputs) with that code in a child process
(``PYTHONPATH=SRC_DIR``), alternating repeats with the current code so both see the same machine load, and
prints the ratio new / old of the warm rendering (median of the warm repeats, CPU time as well as wall time:
the wall time of one process is noisy on a shared machine) and of the cold one (the first repeat). The verdict
is then ``ratio <= --max-ratio`` (warm; with ``--cold`` the cold ratio too);
without a baseline it is the warm wall time against ``--budget-s`` (``--cold`` applies it to the first
repeat too). Exit status 1 when the verdict fails.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: The child process of ``--baseline``: renders the pickled results with the code on its PYTHONPATH.
_CHILD = r"""
import json, os, pickle, sys, time
from pathlib import Path
from labsuite.report.build import write_report
results = pickle.loads(Path(sys.argv[1]).read_bytes())
out, cache, lang = Path(sys.argv[2]), sys.argv[3], sys.argv[4]
t = os.times(); c0 = t.user + t.system + t.children_user + t.children_system
t0 = time.perf_counter()
files = write_report(results, out, lang=lang, pdf=True, figure_cache=cache)
wall = time.perf_counter() - t0
t = os.times(); cpu = t.user + t.system + t.children_user + t.children_system - c0
code = __import__("labsuite").__file__
print(json.dumps({"wall_s": wall, "cpu_s": cpu, "stages": dict(files.timings_s), "code": code}))
"""


def _cpu_s() -> float:
    """CPU time of this process and its finished children, s (wall time is noisy on a shared machine)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _baseline_run(src: Path, pickled: Path, out: Path, cache: Path, lang: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src))
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(pickled), str(out), str(cache), lang], env=env,
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise SystemExit(f"baseline render failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    """Run the benchmark; returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache-dir", default=None, help="experiment cache directory")
    ap.add_argument("--lang", default="es", choices=("es", "en"))
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--budget-s", type=float, default=10.0)
    ap.add_argument("--only", nargs="+", default=None)
    ap.add_argument("--cold", action="store_true",
                    help="apply the budget (or, with --baseline, the largest ratio) to the cold (first) repeat too")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="src folder of the baseline code (renders the same results in a child process)")
    ap.add_argument("--max-ratio", type=float, default=1.0, help="largest accepted warm time new / baseline")
    args = ap.parse_args(argv)

    from labsuite.report.build import write_report
    from labsuite.report.commands import collect_results

    t0 = time.perf_counter()
    results = collect_results(args.only, cache=True, cache_dir=args.cache_dir)
    print(f"experiments (cached or run): {time.perf_counter() - t0:.2f} s, {len(results)} results, "
          f"{sum(len(r.figures) for r in results.values())} figures")
    worst = 0.0
    new_warm: list[tuple[float, float]] = []
    old_warm: list[tuple[float, float]] = []
    with tempfile.TemporaryDirectory() as tmp_:
        tmp = Path(tmp_)
        pickled = tmp / "results.pkl"
        if args.baseline is not None:
            pickled.write_bytes(pickle.dumps(results))
        for i in range(args.repeat):
            if args.baseline is not None:
                b = _baseline_run(args.baseline, pickled, tmp / f"old-{i}", tmp / "figure-cache-old", args.lang)
                stages = ", ".join(f"{k} {v:.2f} s" for k, v in b["stages"].items())
                print(f"repeat {i + 1} baseline ({b['code']}): {b['wall_s']:.2f} s wall, {b['cpu_s']:.2f} s CPU "
                      f"({stages}), load average {os.getloadavg()[0]:.1f}")
                if i > 0 or args.repeat == 1:
                    old_warm.append((b["wall_s"], b["cpu_s"]))
                if i == 0:
                    old_cold = (b["wall_s"], b["cpu_s"])
            t0, c0 = time.perf_counter(), _cpu_s()
            files = write_report(results, tmp / f"new-{i}", lang=args.lang, pdf=True,
                                 figure_cache=tmp / "figure-cache")
            wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
            if i > 0 or args.cold or args.repeat == 1:
                worst = max(worst, wall)
            if i > 0 or args.repeat == 1:
                new_warm.append((wall, cpu))
            if i == 0:
                new_cold = (wall, cpu)
            stages = ", ".join(f"{k} {v:.2f} s" for k, v in files.timings_s.items())
            print(f"repeat {i + 1}: HTML + PDF {wall:.2f} s wall, {cpu:.2f} s CPU incl. figure workers ({stages}); "
                  f"{files.pdf.stat().st_size / 1e6:.2f} MB PDF, load average {os.getloadavg()[0]:.1f}")
    if args.baseline is not None:
        nw, nc = (statistics.median(v) for v in zip(*new_warm, strict=True))
        ow, oc = (statistics.median(v) for v in zip(*old_warm, strict=True))
        ratio_wall, ratio_cpu = nw / ow, nc / oc
        ok = ratio_wall <= args.max_ratio
        print(f"warm rendering, median of {len(new_warm)}: new {nw:.2f} s wall / {nc:.2f} s CPU, "
              f"baseline {ow:.2f} s wall / {oc:.2f} s CPU; ratio new/old {ratio_wall:.2f} wall, {ratio_cpu:.2f} CPU")
        cold_wall, cold_cpu = new_cold[0] / old_cold[0], new_cold[1] / old_cold[1]
        print(f"cold rendering (first repeat): new {new_cold[0]:.2f} s wall / {new_cold[1]:.2f} s CPU, baseline "
              f"{old_cold[0]:.2f} s wall / {old_cold[1]:.2f} s CPU; ratio new/old {cold_wall:.2f} wall, "
              f"{cold_cpu:.2f} CPU")
        if args.cold:
            ok = ok and cold_wall <= args.max_ratio
        print(f"{'PASS' if ok else 'FAIL'}: ratio {ratio_wall:.2f} warm{f', {cold_wall:.2f} cold' if args.cold else ''}"
              f", at most {args.max_ratio:.2f}")
        return 0 if ok else 1
    ok = worst <= args.budget_s
    print(f"{'PASS' if ok else 'FAIL'}: slowest {worst:.2f} s, budget {args.budget_s:.1f} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
