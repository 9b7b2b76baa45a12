"""Meta-tests of the design API: docstrings present, doctest examples correct, results frozen."""

from __future__ import annotations

import dataclasses
import doctest
import importlib
import inspect

import pytest

import labsuite.control.design as design

MODULES = ("lqr", "kalman", "linear", "cost", "structure", "trim", "delay_lmi")


@pytest.mark.parametrize("name", design.__all__)
def test_public_names_documented(name):
    obj = getattr(design, name)
    assert inspect.getdoc(obj), f"{name} has no docstring"
    if inspect.isfunction(obj):
        doc = inspect.getdoc(obj)
        params = [p for p in inspect.signature(obj).parameters if p not in ("self",)]
        if params and "Parameters and errors as" not in doc:
            missing = [p for p in params if p not in doc]
            assert not missing, f"{name}: parameters not documented: {missing}"
    if inspect.isclass(obj) and dataclasses.is_dataclass(obj):
        assert obj.__dataclass_params__.frozen, f"{name} must be a frozen dataclass"


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name):
    module = importlib.import_module(f"labsuite.control.design.{name}")
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
