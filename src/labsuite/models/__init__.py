"""Plant equations (CasADi), parameters with units: the only place equations are written."""

from labsuite.models.base import Decision, OperatingPoint, Parameter, PlantModel, Variable, load_parameter_file
from labsuite.models.registry import PLANTS, get_plant, list_plants, parameter_file_path, plant_module

__all__ = [
    "Decision", "OperatingPoint", "Parameter", "PlantModel", "Variable", "load_parameter_file",
    "PLANTS", "get_plant", "list_plants", "parameter_file_path", "plant_module",
]
