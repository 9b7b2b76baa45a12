"""Benchmark of the FMU layer (issue 3).

Targets: build time per plant <= 10 s cold and <= 0.5 s cached; the Twin Rotor's ``fmi2DoStep`` at a
1 ms communication step through the raw C API <= 2 us per step. Measures

* cold build (``build_fmu`` into an empty folder: code generation + cc + zip) and cached
  ``ensure_fmu`` (model build + hash + manifest check) per plant and FMI version;
* ``fmi2DoStep`` at 1 ms called from Python through ctypes (:class:`labsuite.fmu.capi.RawFMU2`), and
  from a compiled C loop (``runtime/harness2.c``, dlopen, no Python), after a voltage step from hover;
* fmpy's call overhead separately: ``FMU2Slave.doStep`` per call minus the raw ctypes call.

Run: ``python benchmarks/bench_fmu.py [--steps 20000] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path


def _best(fn, repeat: int) -> float:
    return min(fn() for _ in range(repeat))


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
        k0 = 0
        samples = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            for k in range(k0, k0 + steps):
                step(c, k * dt, dt, 1)
            samples.append((time.perf_counter() - t0) / steps)
            k0 += steps
        out["ctypes_fmi2DoStep_us"] = min(samples) * 1e6
        # the bare cost of a ctypes call with four arguments (fmi2GetReal of no variable returns at once)
        get = raw.lib.fmi2GetReal
        t0 = time.perf_counter()
        for _k in range(steps):
            get(c, None, 0, None)
        out["ctypes_call_overhead_us"] = (time.perf_counter() - t0) / steps * 1e6
    # compiled C loop
    with tempfile.TemporaryDirectory() as tmp:
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(tmp)
            guid = ET.fromstring(zf.read("modelDescription.xml")).get("guid")
        exe = Path(tmp, "harness2")
        subprocess.run(["cc", "-O2", "-o", str(exe), "-I", str(Path(tmp, "sources")),
                        str(RUNTIME_DIR / "harness2.c"), "-ldl"], check=True)
        so = Path(tmp, "binaries", "linux64", "twin_rotor.so")
        ns = []
        for _ in range(repeat):
            proc = subprocess.run([str(exe), str(so), guid, str(steps), repr(dt), "17=0.3", "18=5.22512925"],
                                  capture_output=True, text=True, check=True)
            ns.append(float(proc.stdout.split("ns_per_step")[1]))
        out["c_loop_fmi2DoStep_us"] = min(ns) / 1e3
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
    samples = []
    k0 = 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        for k in range(k0, k0 + steps):
            slave.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
        samples.append((time.perf_counter() - t0) / steps)
        k0 += steps
    get_samples = []
    outs = [vr["phi"], vr["theta"]]
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _k in range(steps):
            slave.getReal(outs)
        get_samples.append((time.perf_counter() - t0) / steps)
    slave.terminate()
    slave.freeInstance()
    import shutil

    shutil.rmtree(unzip, ignore_errors=True)
    out["fmpy_doStep_us"] = min(samples) * 1e6
    out["fmpy_overhead_vs_ctypes_us"] = out["fmpy_doStep_us"] - out["ctypes_fmi2DoStep_us"]
    out["fmpy_getReal_2_outputs_us"] = min(get_samples) * 1e6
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
              "raw C-API doStep <= 2 us": results["ctypes_fmi2DoStep_us"] <= 2.0}
    for k, ok in checks.items():
        print(f"{'PASS' if ok else 'MISS'}  {k}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
