"""A third-party FMU for the tests: FMI 3.0 model exchange exported by CasADi's own DaeBuilder.

labsuite did not build this FMU (no labsuite runtime, CasADi's generated wrapper), so it exercises
the master's model-exchange path (the FMU's derivatives through the master's stiff integrator).
The equations are the same PlantModel's, so results can be compared with labsuite's own FMUs and
with ``scipy.integrate.solve_ivp`` on ``model.f``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import casadi as ca
import fmpy


def build_casadi_me_fmu(model, out_dir: Path, *, name: str = "casadi_plant") -> Path:
    """Export ``model`` with ``casadi.DaeBuilder.export_fmu`` (FMI 3.0 ME) and compile it with gcc.

    States carry ``initial="exact"`` and start at the model's default operating point; outputs are
    the model's outputs, inputs its inputs, parameters its parameters (tunable).
    """
    out_dir = Path(out_dir)
    work = out_dir / f"{name}_src"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    op = model.default_operating_point()
    dae = ca.DaeBuilder(name)
    x = [dae.add(v.name, "output" if v.name in model.output_names else "local", "continuous",
                 {"unit": v.unit, "start": float(op.x0[i]), "initial": "exact", "description": v.description})
         for i, v in enumerate(model.states)]
    u = [dae.add(v.name, "input", {"unit": v.unit, "start": float(op.u0[i]), "description": v.description})
         for i, v in enumerate(model.inputs)]
    p = [dae.add(q.name, "parameter", "tunable", {"unit": q.unit, "start": float(model.p_nominal[i])})
         for i, q in enumerate(model.parameters)]
    rhs = model.f(ca.vertcat(*x), ca.vertcat(*u), ca.vertcat(*p))
    for i, xi in enumerate(x):
        dae.eq(dae.der(xi), rhs[i])
    cwd = os.getcwd()
    os.chdir(work)
    try:
        files = dae.export_fmu({"no_warning": True, "with_serialization": False})
    finally:
        os.chdir(cwd)
    include = Path(fmpy.__file__).parent / "c-code"
    lib = work / f"{name}{fmpy.sharedLibraryExtension}"
    sources = [str(work / f) for f in files if f.endswith(".c")]
    # CasADi's own compile step does not link libm; compile directly with -lm.
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", f"-I{include}", *sources, "-o", str(lib), "-lm"],
                   check=True, capture_output=True)
    fmu_path = out_dir / f"{name}.fmu"
    with zipfile.ZipFile(fmu_path, "w") as zf:
        for local, arc in files.items():
            zf.write(work / local, arc.removeprefix("./"))
        zf.write(lib, f"binaries/{fmpy.platform_tuple}/{name}{fmpy.sharedLibraryExtension}")
    return fmu_path
