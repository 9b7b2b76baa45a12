"""Fixtures: a third-party (CasADi DaeBuilder, FMI 3.0 ME) FMU and labsuite's own FMUs, built once."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest


def _helper():
    spec = importlib.util.spec_from_file_location("casadi_fmu", Path(__file__).with_name("casadi_fmu.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def twin_rotor():
    from labsuite.models import get_plant

    return get_plant("twin-rotor")


@pytest.fixture(scope="session")
def casadi_fmu(tmp_path_factory, twin_rotor):
    """FMI 3.0 model-exchange FMU exported by casadi.DaeBuilder (not built by labsuite)."""
    return _helper().build_casadi_me_fmu(twin_rotor, tmp_path_factory.mktemp("casadi"))


@pytest.fixture(scope="session")
def labsuite_fmus(tmp_path_factory, twin_rotor):
    """labsuite's FMI 2.0 and 3.0 FMUs (ME + CS) of the Twin Rotor, keyed by version."""
    from labsuite.fmu import ensure_fmu

    out = tmp_path_factory.mktemp("fmus")
    return {v: ensure_fmu(twin_rotor, fmi_version=v, out_dir=out) for v in (2, 3)}
