"""Benchmark of the FMU layer (issue 3).

Targets: build time per plant <= 10 s cold and <= 0.5 s cached; the Twin Rotor's ``fmi2DoStep`` at a
1 ms communication step through the raw C API <= 2 us per step. Measures

* cold build (``build_fmu`` into an empty folder: code generation + cc + zip) and cached
  ``ensure_fmu`` (model build + hash + manifest check) per plant and FMI version;
* ``fmi2DoStep`` at 1 ms called from Python through ctypes (:class:`labsuite.fmu.capi.RawFMU2`), and
  from a compiled C loop (``runtime/harness2.c``, dlopen, no Python), after a voltage step from hover;
* fmpy's call overhead separately: ``FMU2Slave.doStep`` per call minus the raw ctypes call.

Timings in Python are wall time and thread CPU time (``time.thread_time``, insensitive to other jobs
on a shared machine); the best of ``--repeat`` samples is reported. Run:
``python benchmarks/bench_fmu.py [--steps 20000] [--repeat 3] [--skip-builds]``.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path


def _best(fn, repeat: int) -> float:
    return min(fn() for _ in range(repeat))


def _loop_us(body, steps: int, repeat: int) -> tuple[float, float]:
    """Best (wall, CPU) microseconds per call of ``body(k)`` over ``steps`` calls."""
    wall, cpu = [], []
    k0 = 0
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.thread_time()
        for k in range(k0, k0 + steps):
            body(k)
        cpu.append((time.thread_time() - c0) / steps * 1e6)
        wall.append((time.perf_counter() - t0) / steps * 1e6)
        k0 += steps
    return min(wall), min(cpu)


def bench_builds(repeat: int) -> dict[str, float]:
    from labsuite.fmu import build_fmu, ensure_fmu
    from labsuite.models import get_plant

    out = {}
    for plant in ("twin-rotor", "helicopter-3dof"):
        for v in (2, 3):
            with tempfile.TemporaryDirectory() as tmp:
                def cold(plant=plant, v=v, tmp=tmp):
                    t0 = time.perf_counter()
                    build_fmu(get_plant(plant), fmi_version=v, out_dir=tmp)
                    return time.perf_counter() - t0

                def cached(plant=plant, v=v, tmp=tmp):
                    t0 = time.perf_counter()
                    ensure_fmu(plant, fmi_version=v, out_dir=tmp)
                    return time.perf_counter() - t0

                out[f"{plant}-fmi{v}.cold_s"] = _best(cold, 1)
                ensure_fmu(plant, fmi_version=v, out_dir=tmp)
                out[f"{plant}-fmi{v}.cached_s"] = _best(cached, repeat)
    return out


def bench_dostep(fmu: Path, steps: int, repeat: int) -> dict[str, float]:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from labsuite.fmu.capi import RawFMU2
    from labsuite.fmu.codegen import RUNTIME_DIR

    dt = 1e-3
    out = {}
    with RawFMU2(fmu) as raw:
        raw.initialize()
        u0 = raw.get(["v_theta", "v_phi"])[1]
        raw.set({"v_theta": u0[0] + 0.3, "v_phi": u0[1] + 0.5})
        step, c = raw.lib.fmi2DoStep, raw.c
        out["ctypes_fmi2DoStep_us"], out["ctypes_fmi2DoStep_cpu_us"] = _loop_us(
            lambda k: step(c, k * dt, dt, 1), steps, repeat)
        # the bare cost of a ctypes call with four arguments (fmi2GetReal of no variable returns at once)
        get = raw.lib.fmi2GetReal
        out["ctypes_call_overhead_us"], out["ctypes_call_overhead_cpu_us"] = _loop_us(
            lambda k: get(c, None, 0, None), steps, repeat)
    # compiled C loop
    with tempfile.TemporaryDirectory() as tmp:
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(tmp)
            guid = ET.fromstring(zf.read("modelDescription.xml")).get("guid")
        exe = Path(tmp, "harness2")
        subprocess.run(["cc", "-O2", "-o", str(exe), "-I", str(Path(tmp, "sources")),
                        str(RUNTIME_DIR / "harness2.c"), "-ldl"], check=True)
        so = Path(tmp, "binaries", "linux64", "twin_rotor.so")
        ns, cpu_ns = [], []
        for _ in range(repeat):
            proc = subprocess.run([str(exe), str(so), guid, str(steps), repr(dt), "17=0.3", "18=5.22512925"],
                                  capture_output=True, text=True, check=True)
            vals = dict(line.split() for line in proc.stdout.splitlines())
            ns.append(float(vals["ns_per_step"]))
            cpu_ns.append(float(vals["cpu_ns_per_step"]))
        out["c_loop_fmi2DoStep_us"] = min(ns) / 1e3
        out["c_loop_fmi2DoStep_cpu_us"] = min(cpu_ns) / 1e3
    # fmpy
    md = read_model_description(str(fmu))
    unzip = extract(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="bench")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave.setReal([vr["v_theta"], vr["v_phi"]], [0.3, 5.22512925])
    out["fmpy_doStep_us"], out["fmpy_doStep_cpu_us"] = _loop_us(
        lambda k: slave.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt), steps, repeat)
    outs = [vr["phi"], vr["theta"]]
    out["fmpy_getReal_2_outputs_us"], out["fmpy_getReal_2_outputs_cpu_us"] = _loop_us(
        lambda k: slave.getReal(outs), steps, repeat)
    slave.terminate()
    slave.freeInstance()
    shutil.rmtree(unzip, ignore_errors=True)
    out["fmpy_overhead_vs_ctypes_cpu_us"] = out["fmpy_doStep_cpu_us"] - out["ctypes_fmi2DoStep_cpu_us"]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="doSteps per timing sample")
    ap.add_argument("--repeat", type=int, default=3, help="samples (the best is reported)")
    ap.add_argument("--skip-builds", action="store_true", help="only the doStep timings")
    args = ap.parse_args(argv)
    from labsuite.fmu import ensure_fmu

    results: dict[str, float] = {}
    if not args.skip_builds:
        results.update(bench_builds(args.repeat))
    with tempfile.TemporaryDirectory() as tmp:
        fmu = ensure_fmu("twin-rotor", fmi_version=2, out_dir=tmp)
        results.update(bench_dostep(fmu, args.steps, args.repeat))
    width = max(len(k) for k in results)
    for k, v in results.items():
        print(f"{k:{width}s}  {v:10.4f}")
    checks = {"cold build <= 10 s": all(v <= 10 for k, v in results.items() if k.endswith("cold_s")),
              "cached <= 0.5 s": all(v <= 0.5 for k, v in results.items() if k.endswith("cached_s")),
              "raw C-API doStep <= 2 us (CPU time)": results["ctypes_fmi2DoStep_cpu_us"] <= 2.0}
    for k, ok in checks.items():
        print(f"{'PASS' if ok else 'MISS'}  {k}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
