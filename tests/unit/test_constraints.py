"""constraints.txt, the lock file for reproducible reports: exact pins covering every dependency."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[2]


def _pins() -> dict[str, Version]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"([A-Za-z0-9._-]+)==([A-Za-z0-9.+!-]+)", line)
        assert m, f"constraints.txt: '{line}' is not an exact pin NAME==VERSION"
        pins[canonicalize_name(m[1])] = Version(m[2])
    return pins


def _requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in project["optional-dependencies"].values():
        reqs += [Requirement(r) for r in extra if not r.startswith("labsuite")]
    return reqs


def test_every_pin_is_exact_and_labsuite_is_not_pinned():
    pins = _pins()
    assert "labsuite" not in pins
    assert len(pins) > 20


def test_every_declared_dependency_is_pinned_within_its_bounds():
    pins = _pins()
    problems = []
    for req in _requirements():
        name = canonicalize_name(req.name)
        if name not in pins:
            problems.append(f"{req.name}: not in constraints.txt")
        elif not req.specifier.contains(pins[name], prereleases=True):
            problems.append(f"{req.name}=={pins[name]} violates pyproject's '{req}'")
    assert problems == []


def test_the_pins_are_closed_under_dependencies():
    # Every requirement (of every pinned distribution installed here) that applies on this platform is
    # pinned too, so `pip install -c constraints.txt` leaves nothing to float.
    from importlib import metadata

    pins = _pins()
    missing = set()
    for name in pins:
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue  # not installed in this environment (another platform's)
        for text in dist.requires or ():
            req = Requirement(text)
            if req.marker is not None and not req.marker.evaluate({"extra": ""}):
                continue
            if canonicalize_name(req.name) not in pins:
                missing.add(f"{req.name} (required by {name})")
    assert sorted(missing) == []
