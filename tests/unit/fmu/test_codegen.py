"""Variable table and generated sources: layout, names, causality, dependencies."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from labsuite.errors import BuildError
from labsuite.fmu.codegen import FIXED_PARAMETER_UNITS, generate_model_sources, variable_table
from labsuite.models import get_plant
from labsuite.models.base import PlantModel, Variable


@pytest.mark.parametrize("plant", ["twin-rotor", "helicopter-3dof"])
def test_layout_and_names(plant):
    m = get_plant(plant)
    t = variable_table(m)
    nx, nu = len(m.states), len(m.inputs)
    assert [v.vr for v in t.variables] == list(range(len(t.variables)))
    assert t.variables[0].name == "time" and t.variables[0].causality == "independent"
    assert [v.name for v in t.variables[1:1 + nx]] == list(m.state_names)
    assert [v.name for v in t.variables[1 + nx:1 + 2 * nx]] == [f"der({n})" for n in m.state_names]
    assert [v.name for v in t.variables[1 + 2 * nx:1 + 2 * nx + nu]] == list(m.input_names)
    assert [v.name for v in t.variables[1 + 2 * nx + nu:]] == list(m.parameter_names)
    for v in t.variables[1:1 + nx]:
        assert v.causality == ("output" if v.name in m.output_names else "local")
    for k, v in enumerate(t.variables[1 + nx:1 + 2 * nx]):
        assert v.derivative_of == 1 + k
    op = m.default_operating_point()
    # start values are the default operating point, bit for bit
    assert [v.start for v in t.variables[1:1 + nx]] == op.x0.tolist()
    assert [v.start for v in t.variables[1 + 2 * nx:1 + 2 * nx + nu]] == op.u0.tolist()
    for q, v in zip(m.parameters, t.variables[1 + 2 * nx + nu:], strict=True):
        assert v.variability == ("fixed" if q.unit in FIXED_PARAMETER_UNITS else "tunable")
        assert v.start == m.parameter_values[q.name]
    kinds = {v.variability for v in t.variables if v.kind == "parameter"}
    assert kinds == {"fixed", "tunable"}


@pytest.mark.parametrize("plant", ["twin-rotor", "helicopter-3dof"])
def test_dependencies_cover_numeric_jacobian(plant, rng):
    # every non-zero of the numeric Jacobian at random points is a declared dependency, and every
    # declared dependency is non-zero at some point (the structure is not padded)
    m = get_plant(plant)
    t = variable_table(m)
    nx, nu = len(m.states), len(m.inputs)
    seen: dict[int, set[int]] = {vr: set() for vr in t.derivative_deps}
    op = m.default_operating_point()
    for _ in range(5):
        x = op.x0 + rng.normal(scale=0.5, size=nx)
        u = op.u0 + rng.normal(scale=0.5, size=nu)
        A, B = (np.asarray(M) for M in m.jac_f(x, u, m.p_nominal))
        AB = np.hstack([A, B])
        for i in range(nx):
            cols = np.flatnonzero(AB[i] != 0.0)
            vrs = {1 + c if c < nx else 1 + nx + c for c in cols}
            assert vrs <= set(t.derivative_deps[1 + nx + i]), m.state_names[i]
            seen[1 + nx + i] |= vrs
    for vr, deps in t.derivative_deps.items():
        assert set(deps) == seen[vr]
    for vr, deps in t.output_deps.items():
        assert deps == (vr,)  # an output is its own state
    for vr, deps in t.initial_deps.items():
        assert set(t.derivative_deps[vr]) <= set(deps)


def _toy_model(y_of_x):
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("p", 0)
    from labsuite.models.base import OperatingPoint

    return PlantModel(
        name="toy", title="toy", states=[Variable("a", "m", ""), Variable("b", "m/s", "")],
        inputs=[Variable("f", "N", "", "control")], outputs=[Variable("a", "m", "")], parameters=[],
        x=x, u=u, p=p, xdot=ca.vertcat(x[1], u[0] - x[0]), y=y_of_x(x), variant={}, decisions=[],
        operating_point=lambda model, pv: OperatingPoint(np.zeros(2), np.zeros(1), "rest"))


def test_output_must_equal_its_state():
    variable_table(_toy_model(lambda x: x[0]))
    with pytest.raises(BuildError, match="output 'a' is not equal to state 'a'"):
        variable_table(_toy_model(lambda x: x[0] + x[1]))


def test_generated_sources_use_the_identifier_prefix():
    m = get_plant("helicopter-3dof")
    src = generate_model_sources(m, model_identifier="heli", instantiation_token="{x}", table=variable_table(m))
    assert set(src) == {"config.h", "model_data.c", "model_eqs.c", "model_eqs.h"}
    assert "int heli_f(" in src["model_eqs.h"] and "int heli_jac_f(" in src["model_eqs.h"]
    assert "#define LS_NX 6" in src["config.h"] and '"{x}"' in src["config.h"]
    with pytest.raises(BuildError, match="not a C identifier"):
        generate_model_sources(m, model_identifier="3dof", instantiation_token="{x}", table=variable_table(m))
