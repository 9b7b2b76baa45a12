"""labsuite.fmu: PlantModel -> C code (CasADi) -> FMI 2.0 / 3.0 FMUs (ModelExchange + CoSimulation).

Public API: :func:`build_fmu`, :func:`ensure_fmu`, :func:`validate`, :func:`model_hash`.
"""

from labsuite.fmu.build import (
    BuildInfo,
    build_fmu,
    default_fmu_dir,
    ensure_fmu,
    fmu_build_info,
    model_hash,
    published_fmu,
    published_models,
    read_manifest,
)
from labsuite.fmu.codegen import GENERATOR_VERSION, INTERNAL_STEP_MAX_S, variable_table
from labsuite.fmu.validate import ValidationReport, validate

__all__ = [
    "BuildInfo",
    "GENERATOR_VERSION",
    "INTERNAL_STEP_MAX_S",
    "ValidationReport",
    "build_fmu",
    "default_fmu_dir",
    "ensure_fmu",
    "fmu_build_info",
    "model_hash",
    "published_fmu",
    "published_models",
    "read_manifest",
    "validate",
    "variable_table",
]
