"""Compare the experiment results of two ``labsuite run --all --out DIR`` trees number by number.

Used for refactors that must not change any number (issue 15: the loops built from recipes): every
``numbers``, ``tables`` and ``verdicts`` entry of each ``<experiment>/result.json`` is compared, floats to
``--rtol`` (default 1e-12, round-off) with an absolute floor ``--atol`` (default 1e-15), everything else
exactly; wall-clock measurements are skipped: the keys of ``--ignore`` (default ``elapsed_s`` and
``prop1_time_s``) and the verdicts on the wall-clock criteria of ``--ignore-criteria`` (default ``map_time`` and
``prop1_time``, the time budgets of twin-delay-pi: the verdict and its numbers ``<key>``, ``<key>_value``).
Run: ``python benchmarks/compare_results.py BEFORE_DIR AFTER_DIR``; exit status 1 on a difference.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

IGNORE: tuple[str, ...] = ()


def _diff(a, b, path: str, rtol: float, atol: float, out: list[str]) -> None:
    if path.rsplit(".", 1)[-1] in IGNORE:
        return
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in {'after' if k not in a else 'before'}")
            else:
                _diff(a[k], b[k], f"{path}.{k}", rtol, atol, out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: length {len(a)} -> {len(b)}")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            _diff(x, y, f"{path}[{i}]", rtol, atol, out)
    elif isinstance(a, float) or isinstance(b, float):
        if not (isinstance(a, int | float) and isinstance(b, int | float)):
            out.append(f"{path}: {a!r} -> {b!r}")
        elif not (a == b or (math.isnan(a) and math.isnan(b)) or abs(a - b) <= atol + rtol * max(abs(a), abs(b))):
            out.append(f"{path}: {a!r} -> {b!r}")
    elif a != b:
        out.append(f"{path}: {a!r} -> {b!r}")


def main(argv=None) -> int:
    """Compare and print the differences."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before", type=Path)
    ap.add_argument("after", type=Path)
    ap.add_argument("--rtol", type=float, default=1e-12)
    ap.add_argument("--atol", type=float, default=1e-15)
    ap.add_argument("--ignore", default="elapsed_s,prop1_time_s", help="comma-separated keys (wall-clock times)")
    ap.add_argument("--ignore-criteria", default="map_time,prop1_time",
                    help="comma-separated criteria whose verdicts judge wall-clock times")
    args = ap.parse_args(argv)
    criteria = {c for c in args.ignore_criteria.split(",") if c}
    global IGNORE
    IGNORE = tuple(k for k in args.ignore.split(",") if k)
    names = sorted({p.parent.name for p in args.before.glob("*/result.json")}
                   | {p.parent.name for p in args.after.glob("*/result.json")})
    bad = 0
    for name in names:
        fa, fb = args.before / name / "result.json", args.after / name / "result.json"
        if not (fa.exists() and fb.exists()):
            print(f"{name}: result only in {'before' if fa.exists() else 'after'}")
            bad += 1
            continue
        a, b = json.loads(fa.read_text()), json.loads(fb.read_text())
        for doc in (a, b):  # the wall-clock verdicts: not compared
            timed = {v.get("key") for v in doc.get("verdicts") or [] if v.get("criterion") in criteria}
            doc["verdicts"] = [v for v in doc.get("verdicts") or [] if v.get("key") not in timed]
            for k in timed:
                for key in (k, f"{k}_value"):
                    (doc.get("numbers") or {}).pop(key, None)
        out: list[str] = []
        for key in ("status", "numbers", "tables", "verdicts"):
            _diff(a.get(key), b.get(key), key, args.rtol, args.atol, out)
        print(f"{name}: {'same' if not out else f'{len(out)} differences'}")
        for line in out[:10]:
            print(f"    {line}")
        bad += bool(out)
    print(f"{len(names) - bad}/{len(names)} experiments give the same numbers (rtol {args.rtol:g})")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
