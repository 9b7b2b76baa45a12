"""labsuite.report: experiment results -> figures (matplotlib) -> jinja2 HTML -> PDF (WeasyPrint).

See ``docs/report.md``. Public API: :func:`write_report` (the whole report directory, atomically),
:func:`build_document` / :func:`render_html` (the document model and its HTML), :func:`render_figure`
(one figure), :func:`load_catalog` (the es/en message catalogs). Imported lazily, so that the CLI does not
load matplotlib for other commands.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["write_report", "ReportFiles", "results_json", "build_document", "render_html", "render_figure",
           "load_catalog", "Catalog", "LANGUAGES"]

_WHERE = {"write_report": "build", "ReportFiles": "build", "results_json": "build", "build_document": "render",
          "render_html": "render", "render_figure": "figures", "load_catalog": "catalog", "Catalog": "catalog",
          "LANGUAGES": "catalog"}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"labsuite.report.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'labsuite.report' has no attribute {name!r}")
