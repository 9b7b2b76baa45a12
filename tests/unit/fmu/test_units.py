"""Unit strings -> FMI base-unit exponents."""

from __future__ import annotations

import pytest

from labsuite.errors import BuildError
from labsuite.fmu.units import base_unit_exponents
from labsuite.models import get_plant


@pytest.mark.parametrize(("unit", "expected"), [
    ("rad", {"rad": 1}),
    ("rad/s", {"s": -1, "rad": 1}),
    ("V", {"kg": 1, "m": 2, "s": -3, "A": -1}),
    ("N.m", {"kg": 1, "m": 2, "s": -2}),
    ("N.m.s/rad", {"kg": 1, "m": 2, "s": -1, "rad": -1}),
    ("N.m/A", {"kg": 1, "m": 2, "s": -2, "A": -1}),
    ("N.s2/rad2", {"kg": 1, "m": 1, "rad": -2}),
    ("kg.m2", {"kg": 1, "m": 2}),
    ("Ohm", {"kg": 1, "m": 2, "s": -3, "A": -2}),
    ("H", {"kg": 1, "m": 2, "s": -2, "A": -2}),
    ("1", {}),
])
def test_exponents(unit, expected):
    assert base_unit_exponents(unit) == expected


def test_ohm_times_ampere_is_volt():
    # consistency of the derived units: V = Ohm.A and H = V.s/A
    assert base_unit_exponents("Ohm.A") == base_unit_exponents("V")
    assert base_unit_exponents("V.s/A") == base_unit_exponents("H")


def test_unknown_factor_raises():
    with pytest.raises(BuildError, match="unknown factor 'furlong'"):
        base_unit_exponents("furlong/s")


@pytest.mark.parametrize("plant", ["twin-rotor", "helicopter-3dof"])
def test_every_model_unit_is_known(plant):
    m = get_plant(plant)
    for v in (*m.states, *m.inputs, *m.parameters):
        base_unit_exponents(v.unit)
