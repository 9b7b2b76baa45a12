"""labsuite.experiments: the guide's and the paper's experiments as named, cached, seeded TOML specs.

Public API::

    from labsuite.experiments import get_spec, spec_names, run_experiment, run_many, load_result

* :func:`spec_names` / :func:`get_spec` / :func:`load_spec` / :func:`parse_spec`: the shipped specs and
  user spec files, validated (:class:`ExperimentSpec`).
* :func:`run_experiment` / :func:`run_many`: run through the cache (``.labsuite-cache/``), failures
  recorded as ``status = "failed"`` results, parallel on the local cores; both return :class:`RunReport`.
* :func:`load_result`: an :class:`ExperimentResult` (figures included) from a result directory.

See ``docs/experiments.md`` for every result key and ``docs/findings_keys.md`` for the message keys.
"""

from labsuite.experiments.registry import KINDS, get_spec, load_kinds, shipped_specs, spec_names
from labsuite.experiments.results import ExperimentResult, FigureSpec, Finding, Line, Panel, Table
from labsuite.experiments.runner import RunReport, cache_key, default_cache_dir, run_experiment, run_many
from labsuite.experiments.spec import ExperimentSpec, load_spec, parse_spec
from labsuite.experiments.store import load_result, write_result

__all__ = [
    "KINDS", "get_spec", "load_kinds", "shipped_specs", "spec_names",
    "ExperimentResult", "FigureSpec", "Finding", "Line", "Panel", "Table",
    "RunReport", "cache_key", "default_cache_dir", "run_experiment", "run_many",
    "ExperimentSpec", "load_spec", "parse_spec", "load_result", "write_result",
]
