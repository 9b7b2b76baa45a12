"""Write a complete report directory atomically.

Layout of ``reports/<name>/``::

    report.html      self-contained (CSS inline, figures as data: URIs)
    report.pdf       WeasyPrint rendering of the same HTML (print CSS)
    results.json     every number of the report under stable keys (see docs/report.md)
    figures/<experiment>/<figure>.svg   (and .png with ``png=True``)

Everything is rendered into a temporary directory next to the target and each file renamed into
place at the end (:func:`labsuite.outputs.staged_output_dir`), so an interrupted or failing run never
leaves a half-written report. The directory is marked as a labsuite output: a non-empty directory
that is not a previous labsuite output, or an existing file, is refused; replacing a previous report
removes only the files it listed, and files the user added are kept.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from labsuite.experiments.results import ExperimentResult, to_jsonable
from labsuite.outputs import OutputWrite, check_output_dir, staged_output_dir
from labsuite.report.catalog import load_catalog
from labsuite.report.render import Document, build_document, render_html

__all__ = ["ReportFiles", "write_report", "results_json", "RESULTS_SCHEMA"]

log = logging.getLogger(__name__)

#: Version tag of the results.json layout (documented in docs/report.md).
RESULTS_SCHEMA = "labsuite-report/1"


@dataclass(frozen=True)
class ReportFiles:
    """What :func:`write_report` produced.

    Parameters
    ----------
    directory : pathlib.Path
        The report directory.
    html, pdf, results : pathlib.Path or None
        The files (``pdf`` None when disabled).
    figures : tuple of pathlib.Path
        Figure files.
    missing_keys : tuple of str
        Message keys absent from the catalog (rendered as the key itself).
    failed : tuple of str
        Names of the failed experiments.
    timings_s : mapping
        Wall time of each stage in s: ``document`` (built, the figures that are not cached still being
        drawn), ``figures`` (waiting for them), ``html``, ``files``, ``pdf`` (waiting for the PDF, which is
        laid out while the figures are drawn).
    output : OutputWrite or None
        What was written, removed and kept in the directory (see :mod:`labsuite.outputs`).
    """

    directory: Path
    html: Path
    pdf: Path | None
    results: Path
    figures: tuple[Path, ...]
    missing_keys: tuple[str, ...]
    failed: tuple[str, ...]
    timings_s: Mapping[str, float]
    output: OutputWrite | None = None


def results_json(doc: Document) -> dict[str, Any]:
    """The machine-readable twin of the report (JSON-safe; NaN/inf -> null).

    Keys: ``schema``, ``lang``, ``command``, ``generated_utc``, ``versions``, ``missing_message_keys``,
    ``experiments`` (name -> ``ExperimentResult.to_json_dict()`` plus ``report`` with the figure and table
    numbers), ``models`` (name -> variant and parameters), ``paper_reference``, ``student_specs`` (the
    ``--spec`` files: experiment name, file, shipped experiment replaced), ``figures`` and ``tables``
    (number -> experiment, key, file), ``annex`` (the copied FMUs, specs and parameter files with their
    SHA-256) and ``title_page`` (authors, course, experiment, institution, date as given).
    """
    exps = {}
    for name, r in doc.results.items():
        d = r.to_json_dict()
        ev = doc.experiments.get(name)
        if ev is not None:
            d["report"] = {"section_number": ev.number, "anchor": ev.id,
                           "figures": {f.key: f.number for f in ev.figures},
                           "tables": {t.key: t.number for t in ev.tables}}
        exps[name] = d
    return to_jsonable({
        "schema": RESULTS_SCHEMA, "lang": doc.lang, "command": doc.command, "generated_utc": doc.generated_utc,
        "versions": doc.versions, "missing_message_keys": sorted(doc.catalog.missing),
        "experiments": exps,
        "models": {m["name"]: {"variant": m["variant"],
                               "parameters": {q["name"]: {"value": q["value_si"], "unit": q["unit"]}
                                              for q in m["parameters"]}}
                   for m in doc.models},
        "paper_reference": doc.paper,
        "student_specs": [{k: d[k] for k in ("name", "file", "based_on")} for d in doc.student_specs],
        "figures": [{"number": f.number, "experiment": f.experiment, "key": f.key, "file": f.file}
                    for f in doc.figures],
        "tables": [{"number": t.number, "key": t.key, "anchor": t.id} for t in doc.tables],
        "annex": [{"kind": a.kind, "file": a.file, "sha256": a.sha256, "size_bytes": a.size_bytes,
                   "used_by": list(a.used_by), "recorded_sha256": a.recorded_sha256, "matches": a.matches}
                  for a in doc.annex],
        "title_page": {"authors": list(doc.info.authors) if doc.info else [],
                       **({k: getattr(doc.info, k) for k in ("course", "experiment", "institution", "date")}
                          if doc.info else {})},
    })


def write_report(results: Mapping[str, ExperimentResult], out_dir: str | Path, *, lang: str = "es",
                 command: str = "labsuite report", pdf: bool = True, png: bool = False,
                 models: Sequence[Any] | None = None, figure_cache: str | Path | None = None,
                 workers: int | None = None, generated_utc: str | None = None,
                 info: Any = None, controller_cache: str | Path | None = None,
                 controllers: bool = True) -> ReportFiles:
    """Render and write a report directory atomically.

    Parameters
    ----------
    results : mapping of str to ExperimentResult
        Experiment name -> result (failed ones render as marked failures).
    out_dir : path
        Target directory: new, empty or a previous labsuite output (see :mod:`labsuite.outputs`).
    lang : {"es", "en"}
        Language.
    command : str
        The command that reproduces the report.
    pdf : bool
        Also write report.pdf (WeasyPrint).
    png : bool
        Also write every figure as PNG (150 dpi) next to its SVG.
    models : sequence of PlantModel, optional
        Plants of the model chapter (default: every registered plant).
    figure_cache : path, optional
        Rendered-figure cache directory (None: no cache).
    workers : int, optional
        Processes for rendering uncached figures (default: the local cores, at most 4).
    generated_utc : str, optional
        Timestamp for the title page.
    info : ReportInfo, optional
        Title-page data (authors, course, experiment, institution, date).
    controller_cache : path, optional
        Cache folder of the controller FMUs of the annex (:mod:`labsuite.report.controllers`); default
        ``.controller-fmu-cache`` next to ``figure_cache`` when that is given, else none (built every time).
    controllers : bool
        Export the controller FMUs of the designs the report uses into the annex.

    Returns
    -------
    ReportFiles

    Raises
    ------
    InputError
        ``out_dir`` is refused (a file, a non-empty directory that is not a labsuite output, a
        read-only location), checked before any rendering.
    """
    from labsuite.report import pdf as pdf_engine

    target = check_output_dir(out_dir)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    catalog = load_catalog(lang)
    if workers is None:
        workers = min(4, len(os.sched_getaffinity(0))) if hasattr(os, "sched_getaffinity") else 1
    jobs = []
    if controllers:  # compiled in a background process while the figures and the document are built
        from labsuite.report.controllers import start_controller_fmus

        try:
            if controller_cache is None and figure_cache is not None:
                controller_cache = Path(figure_cache).parent / ".controller-fmu-cache"
            jobs = start_controller_fmus(results, controller_cache)
        except Exception as exc:  # noqa: BLE001 - the annex must not break the report
            log.warning("annex: controller FMUs not started: %s", exc)
    kw = dict(lang=lang, command=command, models=models, catalog=catalog, figure_cache=figure_cache,
              print_png=pdf or png, workers=workers, generated_utc=generated_utc, info=info, controllers=jobs)
    # The PDF is laid out while the figures are drawn (module docstring of labsuite.report.farm).
    doc = build_document(results, defer_figures=pdf, **kw)
    timings["document"] = time.perf_counter() - t0
    pdf_job = None
    try:
        with staged_output_dir(target, command=command) as stage:
            tmp = stage.path
            pdf_path = tmp / "report.pdf"
            if pdf and doc.farm is not None:
                pdf_job = pdf_engine.start_html_to_pdf(render_html(doc, media="print"), pdf_path,
                                                       figures_dir=doc.farm.folder)
            t0 = time.perf_counter()
            failed = doc.finish_figures()
            if failed:  # the numbering assumed every figure: number again without the failed ones
                log.debug("figures not drawn (%s): the document is built again", ", ".join(map(str, failed)))
                drawn = {(f.experiment, f.key): {"svg": f.svg, **({"png": f.png} if f.png else {})}
                         for f in doc.figures if f.pending is None}
                farm = doc.farm
                doc = build_document(results, figure_images={**drawn, **failed}, **kw)
                doc.farm = farm  # its folder is removed at the end (a PDF child may still read it)
            timings["figures"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            html_text = render_html(doc)
            (tmp / "report.html").write_text(html_text, encoding="utf-8")
            timings["html"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            fig_files = []
            for f in doc.figures:
                p = tmp / f.file
                p.parent.mkdir(parents=True, exist_ok=True)
                p.write_bytes(f.svg)
                fig_files.append(target / f.file)
            if png:
                for f in doc.figures:
                    (tmp / f.file).with_suffix(".png").write_bytes(f.png or b"")
                    fig_files.append(target / Path(f.file).with_suffix(".png"))
            for a in doc.annex:  # the FMUs, specs and parameter files behind the report (guide §4: the annex)
                p = tmp / a.file
                p.parent.mkdir(parents=True, exist_ok=True)
                p.write_bytes(a.source.read_bytes())
            timings["files"] = time.perf_counter() - t0
            if pdf:
                t0 = time.perf_counter()
                if pdf_job is not None and failed:
                    pdf_job.kill()
                if pdf_job is None or failed or not pdf_job.wait():  # no background renderer, or a stale layout
                    pdf_engine.html_to_pdf(render_html(doc, media="print"), pdf_path)
                timings["pdf"] = time.perf_counter() - t0
            # results.json last: it records the missing keys found while rendering everything else.
            (tmp / "results.json").write_text(json.dumps(results_json(doc), indent=2, sort_keys=True,
                                                         ensure_ascii=False), encoding="utf-8")
    finally:
        if pdf_job is not None:
            pdf_job.kill()
        if doc.farm is not None:
            doc.farm.close()
        if getattr(jobs, "builds", None) is not None:
            jobs.builds.close()  # collected by now unless something failed: then stopped
    if catalog.missing:
        log.warning("report %s: %d message keys missing from the %s catalog: %s", target.name,
                    len(catalog.missing), lang, ", ".join(sorted(catalog.missing)))
    return ReportFiles(directory=target, html=target / "report.html", pdf=target / "report.pdf" if pdf else None,
                       results=target / "results.json",
                       figures=tuple(fig_files), missing_keys=tuple(sorted(catalog.missing)),
                       failed=tuple(e.name for e in doc.failed), timings_s=timings, output=stage.result)

