"""Session fixtures of the FMU tests: every plant's FMI 2 and FMI 3 FMU built once into a tmp dir."""

from __future__ import annotations

import numpy as np
import pytest
from fmu_cases import PLANTS, STOP_TIME_S, VERSIONS, step_inputs
from scipy.integrate import solve_ivp

from labsuite.fmu import build_fmu
from labsuite.models import get_plant


@pytest.fixture(scope="session")
def models():
    """Plant models by name (default variant)."""
    return {name: get_plant(name) for name in PLANTS}


@pytest.fixture(scope="session")
def fmus(tmp_path_factory, models):
    """``{(plant, fmi_version): Path}`` of freshly built FMUs."""
    out = tmp_path_factory.mktemp("fmus")
    return {(name, v): build_fmu(models[name], fmi_version=v, out_dir=out) for name in PLANTS for v in VERSIONS}


@pytest.fixture(scope="session")
def references(models):
    """Dense scipy Radau (rtol 1e-10, atol 1e-12) solutions of the voltage-step run, per plant."""
    out = {}
    for name, m in models.items():
        u = np.array(list(step_inputs(m).values()))
        p = m.p_nominal
        sol = solve_ivp(lambda t, x, m=m, u=u, p=p: m.eval_f(x, u, p), (0.0, STOP_TIME_S),
                        m.default_operating_point().x0, method="Radau", rtol=1e-10, atol=1e-12,
                        jac=lambda t, x, m=m, u=u, p=p: np.asarray(m.jac_f(x, u, p)[0]), dense_output=True)
        assert sol.status == 0, sol.message
        out[name] = sol
    return out
