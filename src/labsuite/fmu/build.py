"""Build FMUs from a PlantModel: generate C, compile with the system C compiler, zip; cached builds.

Layout of an FMU (both versions): ``modelDescription.xml``, ``binaries/<platform>/<id>.so``
(FMI 2: ``linux64``, FMI 3: ``x86_64-linux``), ``sources/`` (every C file and header; FMI 3
also ``sources/buildDescription.xml``) and ``resources/labsuite-build.json`` (hash, versions).
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import re
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from labsuite.errors import BuildError, InputError
from labsuite.fmu.codegen import (
    GENERATOR_VERSION,
    INTERNAL_STEP_MAX_S,
    c_source_files,
    generate_model_sources,
    runtime_sources,
    variable_table,
)
from labsuite.fmu.description import build_description, model_description
from labsuite.models.base import PlantModel

__all__ = [
    "BUILD_INFO_PATH",
    "CFLAGS",
    "BuildInfo",
    "build_fmu",
    "compile_c",
    "compile_sources",
    "default_fmu_dir",
    "ensure_fmu",
    "fmu_build_info",
    "model_hash",
    "platform_dir",
    "published_fmu",
    "published_models",
    "read_manifest",
]

BUILD_INFO_PATH = "resources/labsuite-build.json"
CFLAGS = ("-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wl,--no-undefined")
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_MANIFEST = "manifest.json"


@dataclass(frozen=True)
class BuildInfo:
    """What an FMU was built from (stored in the FMU and in ``manifest.json``).

    Parameters
    ----------
    plant : str
        Plant name.
    fmi_version : int
        2 or 3.
    model_hash : str
        SHA-256 of the model (expressions, names, units, parameters, start values, variant) and the
        generator (version, runtime sources).
    model_identifier : str
        C identifier.
    variant : dict
        The decision choices.
    generator_version, labsuite_version, casadi_version : str
        Versions.
    """

    plant: str
    fmi_version: int
    model_hash: str
    model_identifier: str
    variant: dict
    generator_version: str
    labsuite_version: str
    casadi_version: str

    def to_json(self) -> dict:
        """JSON-able dict."""
        return dict(vars(self))


def platform_dir(fmi_version: int) -> str:
    """``binaries/`` sub-folder of this platform for FMI ``fmi_version``."""
    machine = platform.machine().lower()
    if platform.system() != "Linux" or machine not in ("x86_64", "amd64"):
        raise BuildError(f"building FMUs is implemented for x86_64 Linux, not {platform.system()} {machine}")
    return "linux64" if fmi_version == 2 else "x86_64-linux"


def _check_version(fmi_version) -> int:
    if fmi_version not in (2, 3) or isinstance(fmi_version, bool):
        raise InputError(f"fmi_version = {fmi_version!r}: expected 2 or 3")
    return int(fmi_version)


def default_identifier(model: PlantModel) -> str:
    """``twin-rotor`` -> ``twin_rotor``."""
    return model.name.replace("-", "_")


def model_hash(model: PlantModel, *, fmi_version: int, model_identifier: str | None = None) -> str:
    """SHA-256 hex digest identifying everything an FMU of ``model`` is built from.

    Parameters
    ----------
    model : PlantModel
        The plant.
    fmi_version : {2, 3}
        FMI version.
    model_identifier : str, optional
        C identifier (defaults to the plant name with ``_``).

    Returns
    -------
    str
    """
    fmi_version = _check_version(fmi_version)
    op = model.default_operating_point()
    payload = {
        "generator": GENERATOR_VERSION,
        "h_max_s": INTERNAL_STEP_MAX_S,
        "fmi": fmi_version,
        "name": model.name,
        "identifier": model_identifier or default_identifier(model),
        "variant": model.variant,
        "states": [(v.name, v.unit, v.description) for v in model.states],
        "inputs": [(v.name, v.unit, v.description, v.kind) for v in model.inputs],
        "outputs": [(v.name, v.unit) for v in model.outputs],
        "parameters": [(q.name, q.unit, repr(model.parameter_values[q.name]), q.positive, q.source,
                        q.description) for q in model.parameters],
        "x0": [repr(float(v)) for v in op.x0],
        "u0": [repr(float(v)) for v in op.u0],
        "xdot": str(model.xdot_expr),
        "y": str(model.y_expr),
        "runtime": {k: hashlib.sha256(v.encode()).hexdigest() for k, v in sorted(runtime_sources(fmi_version).items())},
        "codegen": hashlib.sha256(Path(__file__).with_name("codegen.py").read_bytes()
                                  + Path(__file__).with_name("description.py").read_bytes()).hexdigest(),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def compile_sources(source_dir: Path, output: Path, *, fmi_version: int, compiler: str | None = None) -> None:
    """Compile the C files of an FMU's ``sources/`` folder into a shared library.

    Parameters
    ----------
    source_dir : Path
        Folder with the sources.
    output : Path
        The ``.so`` to write.
    fmi_version : {2, 3}
        Selects the FMI adapter file.
    compiler : str, optional
        C compiler (default: ``$CC`` or ``cc``).

    Raises
    ------
    BuildError
        If no compiler is found or compilation fails (the compiler's messages are included).
    """
    compile_c([source_dir / f for f in c_source_files(fmi_version)], output, include=source_dir, compiler=compiler)


def compile_c(sources: Sequence[Path], output: Path, *, include: Path, extra_flags: Sequence[str] = (),
              warnings_are_errors: bool = False, compiler: str | None = None) -> None:
    """Compile C ``sources`` into the shared library ``output`` with :data:`CFLAGS` (the one compiler call of
    every FMU labsuite builds: the plants' and the hand-written sampled ones).

    Parameters
    ----------
    sources : sequence of Path
        The C files.
    output : Path
        The ``.so`` to write.
    include : Path
        Include folder (``-I``).
    extra_flags : sequence of str
        More flags after :data:`CFLAGS` (e.g. ``-std=c99 -Wall``).
    warnings_are_errors : bool
        Any compiler message fails the build.
    compiler : str, optional
        C compiler (default: ``$CC`` or ``cc``).

    Raises
    ------
    BuildError
        If no compiler is found, compilation fails or (``warnings_are_errors``) warns; the messages are included.
    """
    cc = compiler or os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise BuildError(f"C compiler '{cc}' not found; install one (e.g. apt-get install gcc) or set CC")
    cmd = [cc, *CFLAGS, *extra_flags, "-I", str(include), "-o", str(output), *[str(f) for f in sources], "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise BuildError(f"compiling {output.name} failed ({' '.join(cmd)}):\n{proc.stderr[-4000:]}")
    if warnings_are_errors and proc.stderr.strip():
        raise BuildError(f"compiling {output.name} gave warnings ({' '.join(cmd)}):\n{proc.stderr[-4000:]}")


def _write_zip(path: Path, files: Mapping[str, bytes]) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")  # unique per process: concurrent builds are safe
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
            zf.writestr(info, files[name])
    os.replace(tmp, path)


def build_fmu(model: PlantModel, *, fmi_version: int, out_dir: str | Path, model_identifier: str | None = None,
              file_name: str | None = None) -> Path:
    """Generate, compile and package an FMU (ModelExchange + CoSimulation) of ``model``.

    Parameters
    ----------
    model : PlantModel
        The plant; start values are its default operating point.
    fmi_version : {2, 3}
        FMI version.
    out_dir : str or Path
        Output folder (created).
    model_identifier : str, optional
        C identifier of the FMU (default: plant name with ``_``).
    file_name : str, optional
        FMU file name (default ``<plant>-fmi<v>.fmu``).

    Returns
    -------
    Path
        The written ``.fmu``.

    Raises
    ------
    InputError
        Bad ``fmi_version`` or ``model_identifier``.
    BuildError
        Code generation or compilation failed.
    """
    from labsuite import __version__

    fmi_version = _check_version(fmi_version)
    ident = model_identifier or default_identifier(model)
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", ident):
        raise InputError(f"model_identifier = {ident!r}: expected a C identifier (letters, digits, '_', "
                         f"not starting with a digit)")
    digest = model_hash(model, fmi_version=fmi_version, model_identifier=ident)
    token = "{" + str(uuid.UUID(digest[:32])) + "}"
    table = variable_table(model)
    sources = {**runtime_sources(fmi_version),
               **generate_model_sources(model, model_identifier=ident, instantiation_token=token, table=table)}
    c_files = c_source_files(fmi_version)
    tool = f"labsuite {__version__} (FMU generator {GENERATOR_VERSION}, CasADi {ca.__version__})"
    md = model_description(fmi_version=fmi_version, model_name=model.name, description=model.title,
                           model_identifier=ident, token=token, generation_tool=tool, table=table,
                           source_files=c_files)
    info = BuildInfo(model.name, fmi_version, digest, ident, dict(model.variant), GENERATOR_VERSION, __version__,
                     ca.__version__)
    files: dict[str, bytes] = {"modelDescription.xml": md.encode(),
                               BUILD_INFO_PATH: (json.dumps(info.to_json(), indent=2, sort_keys=True) + "\n").encode()}
    for name, text in sources.items():
        files[f"sources/{name}"] = text.encode()
    if fmi_version == 3:
        files["sources/buildDescription.xml"] = build_description(model_identifier=ident,
                                                                  source_files=c_files).encode()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="labsuite-fmu-") as tmp:
        src = Path(tmp, "sources")
        src.mkdir()
        for name, text in sources.items():
            (src / name).write_text(text)
        so = Path(tmp, f"{ident}.so")
        compile_sources(src, so, fmi_version=fmi_version)
        files[f"binaries/{platform_dir(fmi_version)}/{ident}.so"] = so.read_bytes()
    path = out_dir / (file_name or f"{model.name}-fmi{fmi_version}.fmu")
    _write_zip(path, files)
    _update_manifest(out_dir, path.name, info)
    return path


def fmu_build_info(path: str | Path) -> dict | None:
    """The ``resources/labsuite-build.json`` of an FMU, or None if absent or unreadable."""
    try:
        with zipfile.ZipFile(path) as zf:
            return json.loads(zf.read(BUILD_INFO_PATH))
    except (OSError, KeyError, zipfile.BadZipFile, ValueError):
        return None


def read_manifest(out_dir: str | Path) -> dict:
    """``manifest.json`` of an FMU folder (empty dict if absent)."""
    path = Path(out_dir) / _MANIFEST
    if not path.exists():
        return {}
    return json.loads(path.read_text())


def _update_manifest(out_dir: Path, fmu_name: str, info: BuildInfo) -> None:
    try:
        data = read_manifest(out_dir)
    except ValueError:  # a damaged manifest is rebuilt from the FMUs present
        data = {}
    data.setdefault("fmus", {})[fmu_name] = info.to_json()
    data["fmus"] = {k: v for k, v in sorted(data["fmus"].items()) if (out_dir / k).exists() or k == fmu_name}
    tmp = out_dir / f".{_MANIFEST}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, out_dir / _MANIFEST)


def default_fmu_dir(*, default_model: bool = True) -> Path:
    """Where :func:`ensure_fmu` keeps FMUs by default.

    ``$LABSUITE_FMU_DIR`` if set. Otherwise the default models' FMUs live in the repository's
    ``fmus/`` folder when running from a source checkout (the committed FMUs), and everything else
    (other variants or parameters, or an installed package) in ``~/.cache/labsuite/fmus``.

    Parameters
    ----------
    default_model : bool
        Whether the FMU is of a plant's default model (variant and parameters).
    """
    env = os.environ.get("LABSUITE_FMU_DIR")
    if env:
        return Path(env)
    repo = Path(__file__).resolve().parents[3]
    if default_model and (repo / "pyproject.toml").exists() and (repo / "fmus").is_dir():
        return repo / "fmus"
    return Path.home() / ".cache" / "labsuite" / "fmus"


def ensure_fmu(plant: str | PlantModel, *, fmi_version: int = 2, variant=None, out_dir: str | Path | None = None,
               parameters: Mapping[str, float] | None = None) -> Path:
    """Return an up-to-date FMU of ``plant``, building it only when the cached one is stale.

    Parameters
    ----------
    plant : str or PlantModel
        Plant name (``"twin-rotor"``, ``"helicopter-3dof"``) or a built model.
    fmi_version : {2, 3}
        FMI version.
    variant : str or mapping, optional
        Plant variant (only with a plant name).
    out_dir : str or Path, optional
        Cache folder (default :func:`default_fmu_dir`).
    parameters : mapping, optional
        Parameter overrides (only with a plant name).

    Returns
    -------
    Path
        ``<plant>-fmi<v>.fmu`` for the default model, ``<plant>-<hash12>-fmi<v>.fmu`` otherwise.

    Raises
    ------
    InputError
        Bad ``fmi_version``, unknown plant, variant or parameter, or variant/parameters given
        together with a model.
    BuildError
        The build failed (e.g. no C compiler).
    """
    from labsuite.models import get_plant

    fmi_version = _check_version(fmi_version)
    if not isinstance(plant, str | PlantModel):
        raise InputError(f"ensure_fmu: plant = {plant!r}: expected a plant name or a PlantModel")
    if isinstance(plant, PlantModel):
        if variant is not None or parameters:
            raise InputError("ensure_fmu: variant/parameters can only be given with a plant name")
        model = plant
    else:
        model = get_plant(plant, variant=variant, parameters=parameters)
    if model is not plant and variant is None and not parameters:
        published: tuple[str, str] | None = (model.name, default_identifier(model))
    else:
        published = published_fmu(model, fmi_version=fmi_version)
    ident = published[1] if published else default_identifier(model)
    digest = model_hash(model, fmi_version=fmi_version, model_identifier=ident)
    name = (f"{published[0]}-fmi{fmi_version}.fmu" if published
            else f"{model.name}-{digest[:12]}-fmi{fmi_version}.fmu")
    out = Path(out_dir) if out_dir is not None else default_fmu_dir(default_model=published is not None)
    path = out / name
    info = fmu_build_info(path) if path.exists() else None
    if info is not None and info.get("model_hash") == digest:
        return path
    return build_fmu(model, fmi_version=fmi_version, out_dir=out, file_name=name, model_identifier=ident)


def published_models(name: str) -> list[tuple[str, str, PlantModel]]:
    """The models of plant ``name`` whose FMUs are committed in ``fmus/``: ``(file stem, identifier, model)``.

    The default model (``twin-rotor``, identifier ``twin_rotor``) and every entry of the plant module's
    ``FMU_VARIANTS`` (suffix -> decision choices), e.g. ``twin-rotor-reduced`` / ``twin_rotor_reduced``
    for the quasi-static-current Twin Rotor.
    """
    from labsuite.models import get_plant, plant_module

    mod = plant_module(name)
    default = get_plant(name)
    out = [(name, default_identifier(default), default)]
    for suffix, choices in getattr(mod, "FMU_VARIANTS", {}).items():
        model = get_plant(name, variant=choices)
        out.append((f"{name}-{suffix}", f"{default_identifier(model)}_{suffix.replace('-', '_')}", model))
    return out


def published_fmu(model: PlantModel, *, fmi_version: int) -> tuple[str, str] | None:
    """``(file stem, identifier)`` when ``model`` is one of its plant's published models, else None.

    Parameters
    ----------
    model : PlantModel
        The plant.
    fmi_version : {2, 3}
        FMI version.
    """
    from labsuite.models import PLANTS, get_plant

    mod = PLANTS.get(model.name)
    if mod is None:
        return None
    base = default_identifier(model)
    candidates = [(model.name, base, None)] + [(f"{model.name}-{k}", f"{base}_{k.replace('-', '_')}", v)
                                               for k, v in getattr(mod, "FMU_VARIANTS", {}).items()]
    for stem, ident, choices in candidates:
        try:
            if mod.resolve_variant(choices) != dict(model.variant):  # cheap filter before the hash
                continue
        except InputError:
            continue
        ref = get_plant(model.name, variant=choices)
        if (model_hash(ref, fmi_version=fmi_version, model_identifier=ident)
                == model_hash(model, fmi_version=fmi_version, model_identifier=ident)):
            return stem, ident
    return None
