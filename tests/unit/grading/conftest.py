"""Shared fixtures of the grading tests: a secret, the shipped specs, reduced specs for fast sandbox tests."""

from __future__ import annotations

import copy
import tomllib

import pytest

from labsuite.grading.spec import parse_assignment, shipped_assignments

SECRET = b"test-secret-0123456789abcdef"


@pytest.fixture(scope="session")
def secret() -> bytes:
    return SECRET


def _raw(name: str) -> dict:
    return tomllib.loads(shipped_assignments()[name].read_text(encoding="utf-8"))


@pytest.fixture(scope="session")
def twin_raw() -> dict:
    return _raw("twin-rotor-lqg")


@pytest.fixture(scope="session")
def twin_numeric(twin_raw):
    """The guide's assignment without its closed-loop task (numeric checks only: fast)."""
    raw = copy.deepcopy(twin_raw)
    raw["tasks"] = [t for t in raw["tasks"] if t["kind"] != "closed_loop"]
    return parse_assignment(raw, source="twin-numeric.toml")


@pytest.fixture(scope="session")
def twin_short(twin_raw):
    """The guide's assignment with only a short (0.3 s) closed-loop task, for the sandbox tests."""
    raw = copy.deepcopy(twin_raw)
    loop = next(t for t in raw["tasks"] if t["kind"] == "closed_loop")
    loop = copy.deepcopy(loop) | {"t_final_s": 0.3, "points": 1.0,
                                  "checks": {"stable": {"points": 0.5, "tol": 0.5}, "input_limits": {"points": 0.5}}}
    raw["tasks"] = [next(t for t in raw["tasks"] if t["id"] == "op"), loop]
    return parse_assignment(raw, source="twin-short.toml")
