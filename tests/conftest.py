"""Shared pytest configuration: headless matplotlib, figures closed after each test."""

from __future__ import annotations

import os
import tempfile

os.environ.setdefault("MPLBACKEND", "Agg")
# Tests never write into the repository: FMUs built by ensure_fmu and experiment caches go to a temporary
# folder, so tests/unit/fmu's staleness check of the committed fmus/ cannot be masked by a rebuild.
_SCRATCH = tempfile.mkdtemp(prefix="labsuite-tests-")
os.environ["LABSUITE_FMU_DIR"] = os.path.join(_SCRATCH, "fmus")
os.environ["LABSUITE_CACHE_DIR"] = os.path.join(_SCRATCH, "cache")

import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    """Close every matplotlib figure a test opened (only if matplotlib was imported)."""
    yield
    import sys

    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")


@pytest.fixture
def rng():
    """A seeded generator for tests that need random points (never the global numpy state)."""
    import numpy as np

    return np.random.default_rng(20261214)


def import_optional(name: str, *, needs: str = ""):
    """Import the optional dependency ``name``, or skip the test saying why.

    ``pytest.importorskip`` catches only ImportError; a Python package whose native library is missing
    (ecospy without Debian's ``libtbb12``: ``OSError: libtbb.so.12``) raises OSError instead. Both skip,
    with the reason and ``needs`` (what to install).
    """
    import importlib

    try:
        return importlib.import_module(name)
    except (ImportError, OSError) as exc:
        hint = f"; needs {needs}" if needs else ""
        pytest.skip(f"optional dependency {name} unavailable ({type(exc).__name__}: {exc}){hint}")


@pytest.fixture
def optional_import():
    """:func:`import_optional` as a fixture (conftest modules are not importable with --import-mode=importlib)."""
    return import_optional


def pytest_collection_modifyitems(config, items):
    """Tests marked ``sandbox`` run student code and need the grading sandbox (bubblewrap + user namespaces):
    on a machine without it they are skipped with the reason (the grader then fails closed, which
    tests/unit/grading/test_isolation.py checks); .ci/run installs bubblewrap, so CI runs them."""
    marked = [item for item in items if item.get_closest_marker("sandbox")]
    if not marked:
        return
    from labsuite.grading.sandbox import isolation_status

    iso = isolation_status()
    if not iso.available:
        skip = pytest.mark.skip(reason=f"the grading sandbox is not available here: {iso.problem}")
        for item in marked:
            item.add_marker(skip)
