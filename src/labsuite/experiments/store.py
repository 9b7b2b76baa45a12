"""On-disk layout of one experiment's results, and loading it back.

``DIR/result.json``  the :meth:`ExperimentResult.to_json_dict` (numbers, tables, findings, meta),
``DIR/figures.json`` the figure structure (panels, labels, styles) with references into
``DIR/data.npz``     every array of every figure (``<figure>/<panel>/<line>/x`` ...),
``DIR/complete.json`` written last: the SHA-256 of each file above (a directory without it, or whose
                     files are missing or differ, is incomplete: :func:`is_complete`).

:func:`load_result` rebuilds the identical :class:`ExperimentResult` (figures included), which is what
the report layer and the cache use.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from labsuite.experiments.results import (
    ExperimentResult,
    FigureSpec,
    Finding,
    Line,
    Panel,
    Table,
    to_jsonable,
)
from labsuite.experiments.verdicts import verdict_from_dict
from labsuite.outputs import file_sha256

__all__ = ["write_result", "load_result", "is_complete", "RESULT_FILE", "FIGURES_FILE", "DATA_FILE",
           "COMPLETE_FILE"]

RESULT_FILE = "result.json"
FIGURES_FILE = "figures.json"
DATA_FILE = "data.npz"
COMPLETE_FILE = "complete.json"
LAYOUT_VERSION = 1


def _figures_to_json(figures, arrays: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    out = []
    for f in figures:
        panels = []
        for ip, p in enumerate(f.panels):
            lines = []
            for il, ln in enumerate(p.lines):
                base = f"{f.key}/{ip}/{il}"
                arrays[base + "/x"] = np.asarray(ln.x, dtype=float)
                arrays[base + "/y"] = np.asarray(ln.y, dtype=float)
                lines.append({"ref": base, "label": ln.label, "style": ln.style})
            zref = None
            if p.z is not None:
                zref = f"{f.key}/{ip}/z"
                arrays[zref] = np.asarray(p.z, dtype=float)
            panels.append({"lines": lines, "xlabel": p.xlabel, "ylabel": p.ylabel, "title": p.title,
                           "kind": p.kind, "categories": list(p.categories), "z": zref,
                           "hlines": [[float(v), str(lab)] for v, lab in p.hlines]})
        out.append({"key": f.key, "caption_key": f.caption_key, "ncols": f.ncols,
                    "caption_params": to_jsonable(dict(f.caption_params)), "panels": panels})
    return out


def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=path.suffix)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.chmod(tmp, 0o644)  # mkstemp's 0600 would be the file's mode
    os.replace(tmp, path)


def write_result(result: ExperimentResult, directory: str | Path) -> Path:
    """Write ``result`` into ``directory`` (created); returns the directory.

    Files are written to temporary names and renamed, so a crash never leaves a half-written result.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    figs = _figures_to_json(result.figures, arrays)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=".npz")
    os.close(fd)
    np.savez_compressed(tmp, **arrays)
    os.chmod(tmp, 0o644)
    os.replace(tmp, d / DATA_FILE)
    _atomic_write(d / FIGURES_FILE, json.dumps({"layout_version": LAYOUT_VERSION, "figures": figs}, indent=1,
                                               sort_keys=True, ensure_ascii=False))
    _atomic_write(d / RESULT_FILE, json.dumps(result.to_json_dict(), indent=2, sort_keys=True,
                                              ensure_ascii=False))
    # last: the completeness marker (a crash before this line leaves an entry that is recomputed)
    _atomic_write(d / COMPLETE_FILE, json.dumps({"layout_version": LAYOUT_VERSION, "files": {
        name: file_sha256(d / name) for name in (DATA_FILE, FIGURES_FILE, RESULT_FILE)}}, indent=1, sort_keys=True))
    return d


def is_complete(directory: str | Path) -> bool:
    """Whether ``directory`` holds a complete result: its :data:`COMPLETE_FILE` lists every file with the
    SHA-256 it has now (a missing ``figures.json``, a truncated ``data.npz`` ... make it incomplete)."""
    d = Path(directory)
    try:
        files = json.loads((d / COMPLETE_FILE).read_text(encoding="utf-8"))["files"]
        return (set(files) >= {DATA_FILE, FIGURES_FILE, RESULT_FILE}
                and all(file_sha256(d / name) == sha for name, sha in files.items()))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def _table(d: dict[str, Any]) -> Table:
    return Table(key=d["key"], caption_key=d["caption_key"], columns=tuple(d["columns"]),
                 rows=tuple(tuple(r) for r in d["rows"]), units=tuple(d.get("units", ())),
                 caption_params=d.get("caption_params", {}))


def load_result(directory: str | Path) -> ExperimentResult:
    """Load a result written by :func:`write_result` (figures with their data).

    Raises
    ------
    FileNotFoundError
        If ``result.json`` is missing, or ``data.npz`` when ``figures.json`` refers to it.
    """
    d = Path(directory)
    res = json.loads((d / RESULT_FILE).read_text(encoding="utf-8"))
    figures: tuple[FigureSpec, ...] = ()
    if (d / FIGURES_FILE).exists():
        figs = json.loads((d / FIGURES_FILE).read_text(encoding="utf-8"))["figures"]
        with np.load(d / DATA_FILE) as data:
            arrays = {k: data[k] for k in data.files}
        figures = tuple(
            FigureSpec(key=f["key"], caption_key=f["caption_key"], ncols=int(f["ncols"]),
                       caption_params=f["caption_params"], panels=tuple(
                           Panel(lines=tuple(Line(x=arrays[ln["ref"] + "/x"], y=arrays[ln["ref"] + "/y"],
                                                  label=ln["label"], style=ln["style"]) for ln in p["lines"]),
                                 xlabel=p["xlabel"], ylabel=p["ylabel"], title=p["title"], kind=p["kind"],
                                 categories=tuple(p["categories"]),
                                 z=arrays[p["z"]] if p["z"] else None,
                                 hlines=tuple((float(v), str(lab)) for v, lab in p["hlines"]))
                           for p in f["panels"]))
            for f in figs)
    return ExperimentResult(
        name=res["name"], title_key=res["title_key"], section=res["section"], status=res["status"],
        error=res["error"], numbers=res["numbers"], tables=tuple(_table(t) for t in res["tables"]),
        figures=figures, findings=tuple(Finding(f["key"], f["params"]) for f in res["findings"]),
        meta=res["meta"], verdicts=tuple(verdict_from_dict(v) for v in res.get("verdicts", ())))
