"""Built FMUs: fmpy validation, contents, cache, committed FMUs up to date, rebuild from sources, C importer."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmu_cases import CASES

from labsuite.errors import InputError
from labsuite.fmu import build_fmu, ensure_fmu, fmu_build_info, model_hash, read_manifest, validate
from labsuite.fmu.build import compile_sources
from labsuite.fmu.codegen import RUNTIME_DIR
from labsuite.models import get_plant

REPO_FMUS = Path(__file__).resolve().parents[3] / "fmus"


@pytest.mark.parametrize(("plant", "version"), CASES)
def test_validation_reports_no_problem(fmus, models, plant, version):
    report = validate(fmus[plant, version], model=models[plant])
    assert report.ok, report.problems


@pytest.mark.parametrize(("plant", "version"), CASES)
def test_contents(fmus, plant, version):
    with zipfile.ZipFile(fmus[plant, version]) as zf:
        names = set(zf.namelist())
        md = ET.fromstring(zf.read("modelDescription.xml"))
    ident = plant.replace("-", "_")
    binary = f"binaries/{'linux64' if version == 2 else 'x86_64-linux'}/{ident}.so"
    assert binary in names
    for f in ("sources/engine.c", "sources/model_eqs.c", "sources/model_data.c", "sources/config.h",
              f"sources/fmi{version}Functions.c"):
        assert f in names
    assert md.find("ModelExchange") is not None and md.find("CoSimulation") is not None
    assert md.find("UnitDefinitions") is not None and md.find("DefaultExperiment") is not None
    if version == 2:
        listed = [f.get("name") for f in md.find("CoSimulation/SourceFiles")]
        assert listed == ["fmi2Functions.c", "engine.c", "model_data.c", "model_eqs.c"]
    else:
        assert "sources/buildDescription.xml" in names
        assert md.get("instantiationToken")


@pytest.mark.parametrize(("plant", "version"), CASES)
def test_committed_fmu_is_up_to_date(plant, version):
    # the FMUs in fmus/ are rebuilt by `labsuite build-fmus` whenever the model or the generator change
    path = REPO_FMUS / f"{plant}-fmi{version}.fmu"
    assert path.exists(), f"{path.name} missing: run `labsuite build-fmus`"
    expected = model_hash(get_plant(plant), fmi_version=version)
    info = fmu_build_info(path)
    assert info is not None and info["model_hash"] == expected, f"{path.name} is stale: run `labsuite build-fmus`"
    manifest = read_manifest(REPO_FMUS)
    assert manifest["fmus"][path.name]["model_hash"] == expected


def test_hash_changes_with_parameters_and_variant():
    base = model_hash(get_plant("twin-rotor"), fmi_version=2)
    assert model_hash(get_plant("twin-rotor"), fmi_version=3) != base
    assert model_hash(get_plant("twin-rotor", parameters={"L_a_phi": 1e-3}), fmi_version=2) != base
    assert model_hash(get_plant("twin-rotor", variant="guide"), fmi_version=2) != base
    assert model_hash(get_plant("twin-rotor"), fmi_version=2) == base


def test_ensure_fmu_builds_once_then_is_cached(tmp_path):
    path = ensure_fmu("helicopter-3dof", fmi_version=3, out_dir=tmp_path)
    assert path.name == "helicopter-3dof-fmi3.fmu"
    mtime = path.stat().st_mtime_ns
    t0 = time.perf_counter()
    again = ensure_fmu("helicopter-3dof", fmi_version=3, out_dir=tmp_path)
    cached_s = time.perf_counter() - t0
    assert again == path and path.stat().st_mtime_ns == mtime
    assert cached_s <= 0.5  # the issue's target for a cached build
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["fmus"]["helicopter-3dof-fmi3.fmu"]["model_hash"] == model_hash(
        get_plant("helicopter-3dof"), fmi_version=3)
    other = ensure_fmu("helicopter-3dof", fmi_version=3, out_dir=tmp_path, parameters={"K_f": 0.12})
    assert re.fullmatch(r"helicopter-3dof-[0-9a-f]{12}-fmi3\.fmu", other.name)
    with pytest.raises(InputError, match="expected 2 or 3"):
        ensure_fmu("helicopter-3dof", fmi_version=4, out_dir=tmp_path)


def _harness(tmp_path: Path, sources: Path) -> Path:
    exe = tmp_path / "harness2"
    subprocess.run(["cc", "-O2", "-o", str(exe), "-I", str(sources), str(RUNTIME_DIR / "harness2.c"), "-ldl"],
                   check=True, capture_output=True)
    return exe


def _run(exe: Path, so: Path, guid: str, steps: int, dt_s: float, *sets: str) -> dict[str, float]:
    proc = subprocess.run([str(exe), str(so), guid, str(steps), repr(dt_s), *sets], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 0, proc.stderr
    return {k: float(v) for k, v in (line.split() for line in proc.stdout.splitlines())}


def test_plain_c_importer_and_rebuild_from_sources(fmus, tmp_path):
    # the .so loads with dlopen in a C program (no Python), and a build from the FMU's own sources with
    # a plain cc command line gives the same trajectory
    path = fmus["twin-rotor", 2]
    with zipfile.ZipFile(path) as zf:
        zf.extractall(tmp_path / "fmu")
        guid = ET.fromstring(zf.read("modelDescription.xml")).get("guid")
        md = ET.fromstring(zf.read("modelDescription.xml"))
    src = tmp_path / "fmu" / "sources"
    exe = _harness(tmp_path, src)
    so = tmp_path / "fmu" / "binaries" / "linux64" / "twin_rotor.so"
    # value references 17, 18: v_theta, v_phi (a voltage step from hover)
    sets = ("17=0.3", "18=5.22512925")
    original = _run(exe, so, guid, 2000, 1e-3, *sets)
    files = [str(src / f.get("name")) for f in md.find("CoSimulation/SourceFiles")]
    rebuilt = tmp_path / "rebuilt.so"
    subprocess.run(["cc", "-O2", "-fPIC", "-shared", "-o", str(rebuilt), *files, "-lm"], check=True,
                   capture_output=True)
    again = _run(exe, rebuilt, guid, 2000, 1e-3, *sets)
    assert original["t_s"] == pytest.approx(2.0, rel=0, abs=1e-12)  # 2000 steps of 1 ms: rounding of t only
    for k in ("vr1", "vr3", "vr5", "vr7"):
        # same compiler, same IEEE arithmetic: equal to round-off
        assert again[k] == pytest.approx(original[k], rel=1e-12, abs=1e-14)
    assert abs(original["vr1"]) > 1e-3  # the step moved the beam (the comparison is not trivial)


def test_fmi3_rebuild_with_compile_sources(fmus, tmp_path):
    path = fmus["helicopter-3dof", 3]
    with zipfile.ZipFile(path) as zf:
        zf.extractall(tmp_path)
    bd = ET.parse(tmp_path / "sources" / "buildDescription.xml").getroot()
    listed = [s.get("name") for s in bd.iter("SourceFile")]
    assert all((tmp_path / "sources" / f).exists() for f in listed)
    out = tmp_path / "again.so"
    compile_sources(tmp_path / "sources", out, fmi_version=3)
    assert out.stat().st_size > 0
    assert shutil.which("nm") is None or "fmi3DoStep" in subprocess.run(
        ["nm", "-D", str(out)], capture_output=True, text=True, check=True).stdout


def test_shared_library_needs_only_libc_and_libm(fmus, tmp_path):
    if shutil.which("ldd") is None:
        pytest.skip("ldd not available")
    with zipfile.ZipFile(fmus["twin-rotor", 3]) as zf:
        zf.extract("binaries/x86_64-linux/twin_rotor.so", tmp_path)
    out = subprocess.run(["ldd", str(tmp_path / "binaries/x86_64-linux/twin_rotor.so")], capture_output=True,
                         text=True, check=True).stdout
    assert "libm.so" in out and "not found" not in out
    libs = {line.split()[0] for line in out.splitlines() if line.strip()}
    allowed = ("linux-vdso.so", "libm.so", "libc.so", "/lib64/ld-linux", "ld-linux")
    assert all(lib.startswith(allowed) for lib in libs), libs  # nothing but libc, libm and the loader


def test_ensure_fmu_with_a_model_names_non_default_variants(tmp_path):
    default = ensure_fmu(get_plant("helicopter-3dof"), fmi_version=2, out_dir=tmp_path)
    assert default.name == "helicopter-3dof-fmi2.fmu"
    other = ensure_fmu(get_plant("helicopter-3dof", variant={"travel_sign": "eq21"}), fmi_version=2, out_dir=tmp_path)
    assert other != default and other.name.endswith("-fmi2.fmu")
    names = set(read_manifest(tmp_path)["fmus"])
    assert names == {default.name, other.name}
    with pytest.raises(InputError, match="only be given with a plant name"):
        ensure_fmu(get_plant("helicopter-3dof"), fmi_version=2, out_dir=tmp_path, variant="paper")


def test_cli_build_fmus(tmp_path, capsys):
    from labsuite.cli import main

    assert main(["build-fmus", "--plant", "helicopter-3dof", "--fmi-version", "3", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "helicopter-3dof-fmi3.fmu").exists()
    assert not (tmp_path / "helicopter-3dof-fmi2.fmu").exists()
    first = capsys.readouterr().out
    assert "helicopter-3dof-fmi3.fmu" in first
    assert main(["build-fmus", "--plant", "nope", "--out", str(tmp_path)]) == 2  # unknown plant: user error
    assert "unknown plant 'nope'" in capsys.readouterr().err


def test_bad_identifier_and_plant_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="expected a C identifier"):
        build_fmu(get_plant("helicopter-3dof"), fmi_version=2, out_dir=tmp_path, model_identifier="3-dof")
    with pytest.raises(InputError, match="expected a plant name or a PlantModel"):
        ensure_fmu(42, fmi_version=2, out_dir=tmp_path)
    with pytest.raises(InputError, match="unknown plant"):
        ensure_fmu("twin-rotr", fmi_version=2, out_dir=tmp_path)
