"""Running experiments: cache, failure isolation, parallel execution, progress.

The cache key of an experiment is the SHA-256 of

* the validated spec (every default filled in),
* the plant model (its :meth:`PlantModel.summary`: parameters, variant, decisions),
* the plant FMU file(s), for kinds that simulate the FMU (``Kind.uses_fmu``),
* the code version: ``labsuite.__version__`` plus a hash of every ``.py`` file of the package,
* the content (SHA-256) of the data files named by ``*_path`` params (measured logs),
* the values of the earlier results the spec ``uses`` (``"<experiment>:<number key>"``): the upstream
  experiment runs (or is loaded from the cache) first, so a changed upstream result re-runs this one.

Results live in ``CACHE_DIR/<name>-<key[:16]>/`` (see :mod:`labsuite.experiments.store`), written into
a temporary directory and renamed into place once complete; an entry that is not complete (no
``complete.json``, a file missing or changed) is recomputed, never used. A failed experiment is never
cached (it runs again next time) but is written to the output directory with its error, and the other
experiments still complete. The output directory (``--out``) follows :mod:`labsuite.outputs`: it is
marked as labsuite's, each experiment is its own marked sub-directory, and files labsuite did not
write are never touched.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import os
import shutil
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from labsuite.errors import InputError, LabsuiteError, suggest
from labsuite.experiments.context import Context, default_workers
from labsuite.experiments.results import ExperimentResult
from labsuite.experiments.spec import ExperimentSpec, canonical_json
from labsuite.experiments.store import is_complete, load_result, write_result
from labsuite.outputs import TEMP_TAG, claim_output_dir, clean_stale_temp_dirs, staged_output_dir
from labsuite.processes import process_pool

__all__ = ["run_experiment", "run_many", "resolve_upstream", "cache_key", "code_version", "default_cache_dir",
           "RunReport", "CACHE_ENV"]

#: Environment variable overriding the default cache directory.
CACHE_ENV = "LABSUITE_CACHE_DIR"

_CODE_VERSION: str | None = None


def default_cache_dir() -> Path:
    """``$LABSUITE_CACHE_DIR`` or ``.labsuite-cache/`` in the current directory."""
    return Path(os.environ.get(CACHE_ENV) or ".labsuite-cache")


#: Parts of the package that cannot change an experiment's result (presentation and command line).
CODE_EXCLUDED = ("report", "grading", "cli.py", "commands.py")


def code_version() -> str:
    """``"<version>+<sha256 of the package's .py/.c/.h/.toml files>[:16]"`` (computed once per process).

    The report, grading and command-line modules are excluded (:data:`CODE_EXCLUDED`): they do not
    change what an experiment computes. Computed once per process (and inherited by forked workers),
    so it describes the code the process loaded.
    """
    global _CODE_VERSION
    if _CODE_VERSION is None:
        import labsuite

        root = Path(labsuite.__file__).parent
        h = hashlib.sha256()
        files = sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in (".py", ".c", ".h", ".toml")
                       and "__pycache__" not in p.parts)
        for path in files:
            rel = path.relative_to(root)
            if rel.parts[0] in CODE_EXCLUDED or rel.name in CODE_EXCLUDED:
                continue
            h.update(str(rel).encode())
            h.update(path.read_bytes())
        _CODE_VERSION = f"{labsuite.__version__}+{h.hexdigest()[:16]}"
    return _CODE_VERSION


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def fmu_fingerprints(spec: ExperimentSpec) -> dict[str, str]:
    """SHA-256 of the FMU(s) an FMU-simulating experiment uses (built on demand by ``labsuite.fmu``).

    Returns ``{"error": msg}`` when the FMU layer is unavailable (the experiment then fails when run).
    """
    from labsuite.experiments.library._sim import fmu_variants_for

    out = {}
    try:
        from labsuite.fmu import ensure_fmu
    except ImportError as exc:
        return {"error": f"labsuite.fmu.ensure_fmu unavailable: {exc}"}
    from labsuite.models.registry import get_plant

    for label, variant in fmu_variants_for(spec).items():
        try:
            path = ensure_fmu(get_plant(spec.plant, variant=variant), fmi_version=2)
            out[label] = _file_sha256(Path(path))
        except Exception as exc:  # noqa: BLE001 - recorded; the run reports it
            out[label] = f"error: {exc}"
    return out


def fmu_files(spec: ExperimentSpec) -> dict[str, Path]:
    """Label -> path of the FMU(s) an FMU-simulating experiment uses: the files :func:`fmu_fingerprints` hashes
    (the report copies them into its annex). An FMU that cannot be built is left out."""
    from labsuite.experiments.library._sim import fmu_variants_for
    from labsuite.fmu import ensure_fmu
    from labsuite.models.registry import get_plant

    out = {}
    for label, variant in fmu_variants_for(spec).items():
        try:
            out[label] = Path(ensure_fmu(get_plant(spec.plant, variant=variant), fmi_version=2))
        except Exception:  # noqa: BLE001 - fmu_fingerprints records the error; the annex lists what exists
            continue
    return out


def resolve_upstream(spec: ExperimentSpec, *, cache_dir: str | Path | None = None, use_cache: bool = True,
                     known: dict[str, ExperimentResult] | None = None) -> dict[str, Any]:
    """The values of the earlier results ``spec.uses`` lists (``{"<experiment>:<key>": value}``).

    An upstream experiment is taken from ``known`` (results of the same batch) or run through the cache
    (the shipped spec of that name, its own upstream resolved first); the results run here are added to
    ``known``, so a chain of experiments runs each one once.

    Raises
    ------
    InputError
        Unknown upstream experiment, failed upstream run or missing number (every problem listed).
    """
    from labsuite.experiments.registry import get_spec

    results: dict[str, ExperimentResult] = {}
    problems: list[str] = []
    memo = {} if known is None else known
    for name in spec.upstream_names():
        if name in memo:
            results[name] = memo[name]
            continue
        try:
            up = get_spec(name)
        except InputError as exc:
            problems.append(f"experiment '{spec.name}' uses '{name}': {exc}")
            continue
        try:  # the upstream's own upstream from the same memo (each experiment runs once per resolution)
            up_values = resolve_upstream(up, cache_dir=cache_dir, use_cache=use_cache, known=memo) if up.uses else None
        except InputError as exc:
            problems.append(f"experiment '{spec.name}' uses '{name}': {exc}")
            continue
        results[name] = run_experiment(up, cache_dir=cache_dir, use_cache=use_cache, workers=1,
                                       upstream=up_values).result
        memo[name] = results[name]
    out: dict[str, Any] = {}
    for ref in spec.uses:
        name, key = ref.split(":", 1)
        res = results.get(name)
        if res is None:
            continue
        if res.status != "ok":
            problems.append(f"experiment '{spec.name}' uses '{ref}', but '{name}' failed: {res.error}")
        elif key not in res.numbers:
            problems.append(f"experiment '{spec.name}' uses '{ref}', but '{name}' has no number '{key}'"
                            f"{suggest(key, list(res.numbers))}")
        else:
            out[ref] = res.numbers[key]
    if problems:
        raise InputError(problems)
    return out


def cache_key(spec: ExperimentSpec, *, upstream: dict[str, Any] | None = None) -> tuple[str, dict[str, Any]]:
    """The cache key of ``spec`` and the ingredients it hashes (stored in the result's meta).

    ``upstream``: the values of ``spec.uses`` (:func:`resolve_upstream`), hashed with the rest.
    """
    from labsuite.experiments.registry import KINDS, load_kinds
    from labsuite.models.registry import get_plant

    load_kinds()
    model = get_plant(spec.plant, variant=spec.variant, parameters=dict(spec.parameters) or None)
    ingredients: dict[str, Any] = {
        "spec_sha256": spec.digest(),
        "model_sha256": hashlib.sha256(canonical_json(model.summary()).encode()).hexdigest(),
        "code_version": code_version(),
    }
    if KINDS[spec.kind].uses_fmu:
        ingredients["fmu_sha256"] = fmu_fingerprints(spec)
    if spec.uses:
        ingredients["uses"] = dict(upstream or {})
    data_files = {k: _file_sha256(Path(v)) for k, v in spec.params.items()
                  if k.endswith("_path") and isinstance(v, str) and v and Path(v).is_file()}
    if data_files:  # measured data (e.g. a rig log): a changed file re-runs the experiment
        ingredients["data_files_sha256"] = data_files
    key = hashlib.sha256(canonical_json(ingredients).encode()).hexdigest()
    return key, ingredients


def _failed(spec: ExperimentSpec, ctx: Context | None, message: str, meta: dict[str, Any]) -> ExperimentResult:
    if ctx is None:
        return ExperimentResult(name=spec.name, title_key=spec.title_key, section=spec.section, status="failed",
                                error=message, meta=meta)
    return ExperimentResult(name=spec.name, title_key=spec.title_key, section=spec.section, status="failed",
                            error=message, numbers=dict(ctx.numbers), tables=tuple(ctx.tables),
                            figures=tuple(ctx.figures), findings=tuple(ctx.findings), meta=meta | ctx.meta,
                            verdicts=tuple(ctx.verdicts))


def execute(spec: ExperimentSpec, *, workers: int = 1, upstream: dict[str, Any] | None = None) -> ExperimentResult:
    """Run ``spec`` (no cache); a raised exception becomes a ``"failed"`` result with the error.

    ``upstream``: the values of ``spec.uses`` (resolved here through the cache when not given).
    """
    from labsuite.experiments.registry import KINDS, load_kinds

    load_kinds()
    meta: dict[str, Any] = {"seed": spec.seed, "spec": spec.to_dict(), "kind": spec.kind,
                            "code_version": code_version(), "python": sys.version.split()[0]}
    t0 = time.perf_counter()
    ctx = None
    try:
        if spec.uses and upstream is None:
            upstream = resolve_upstream(spec)
        if spec.uses:
            meta["uses"] = dict(upstream)
        ctx = Context(spec, workers=workers, upstream=upstream)
        KINDS[spec.kind].fn(ctx)
    except Exception as exc:  # noqa: BLE001 - a failing experiment is a result, not a crash
        meta["wall_time_s"] = time.perf_counter() - t0
        kind_of = "error" if isinstance(exc, LabsuiteError) else "exception"
        msg = f"{type(exc).__name__}: {exc}"
        meta["traceback"] = traceback.format_exc(limit=8)
        meta["error_kind"] = kind_of
        return _failed(spec, ctx, msg, meta)
    meta["wall_time_s"] = time.perf_counter() - t0
    return ExperimentResult(name=spec.name, title_key=spec.title_key, section=spec.section, status="ok",
                            numbers=dict(ctx.numbers), tables=tuple(ctx.tables), figures=tuple(ctx.figures),
                            findings=tuple(ctx.findings), meta=meta | ctx.meta, verdicts=tuple(ctx.verdicts))


@dataclass(frozen=True)
class RunReport:
    """Outcome of running one experiment.

    Parameters
    ----------
    result : ExperimentResult
        The result (``status`` ok or failed).
    cached : bool
        Whether it came from the cache.
    wall_time_s : float
        Time spent in this call (load or run).
    directory : Path or None
        Where it was written (output directory), if any.
    """

    result: ExperimentResult
    cached: bool
    wall_time_s: float
    directory: Path | None = None


def run_experiment(spec: ExperimentSpec, *, cache_dir: str | Path | None = None, out_dir: str | Path | None = None,
                   use_cache: bool = True, workers: int | None = None,
                   upstream: dict[str, Any] | None = None) -> RunReport:
    """Run one experiment through the cache.

    Parameters
    ----------
    spec : ExperimentSpec
        What to run.
    cache_dir : path, optional
        Cache directory (default :func:`default_cache_dir`).
    out_dir : path, optional
        If given, the result is also written to ``out_dir/<name>/`` (see :func:`write_output`).
    use_cache : bool
        Read the cache (a fresh successful result is always written to it).
    workers : int, optional
        Processes for the experiment's sweep points (default: the local cores).
    upstream : mapping, optional
        Values of ``spec.uses`` (default: resolved through the cache, :func:`resolve_upstream`).

    Returns
    -------
    RunReport
    """
    t0 = time.perf_counter()
    cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    workers = default_workers() if workers is None else workers
    if out_dir is not None:  # refuse a folder of the user's before running anything
        claim_output_dir(out_dir, command="labsuite run")
    try:
        if spec.uses and upstream is None:
            upstream = resolve_upstream(spec, cache_dir=cache_dir, use_cache=use_cache)
        key, ingredients = cache_key(spec, upstream=upstream)
    except InputError as exc:
        result = _failed(spec, None, f"uses: {exc}", {"seed": spec.seed})
        return _finish(result, False, t0, out_dir)
    except Exception as exc:  # noqa: BLE001
        result = _failed(spec, None, f"cache key: {type(exc).__name__}: {exc}", {"seed": spec.seed})
        return _finish(result, False, t0, out_dir)
    entry = cache_dir / f"{spec.name}-{key[:16]}"
    if use_cache and is_complete(entry):
        try:
            result = load_result(entry)
            if result.status == "ok":
                return _finish(result, True, t0, out_dir, source=entry)
        except Exception:  # noqa: BLE001 - a corrupt entry is recomputed
            pass
    result = execute(spec, workers=workers, upstream=upstream)
    result = _with_meta(result, {"cache_key": key, "cache_ingredients": ingredients})
    if result.status == "ok":
        _write_cache_entry(result, entry)
    return _finish(result, False, t0, out_dir)


def _write_cache_entry(result: ExperimentResult, entry: Path) -> None:
    """Write a cache entry atomically: into a temporary directory of the cache, then renamed.

    An existing entry at that name is incomplete or corrupt (a complete one would have been used) and
    lies in labsuite's own cache directory: it is replaced. When another process wins the race, its
    (identical) entry is kept.
    """
    entry.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temp_dirs(entry.parent)
    tmp = Path(tempfile.mkdtemp(prefix=f".{entry.name}{TEMP_TAG}{os.getpid()}-", dir=entry.parent))
    try:
        os.chmod(tmp, 0o755)  # mkdtemp's 0700 would be the entry's mode
        write_result(result, tmp)
        if (entry.exists() or entry.is_symlink()) and not is_complete(entry):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink()
        try:
            os.rename(tmp, entry)  # fails if a complete entry appeared meanwhile: keep that one
        except OSError:
            pass
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _with_meta(result: ExperimentResult, extra: dict[str, Any]) -> ExperimentResult:
    from dataclasses import replace

    return replace(result, meta=dict(result.meta) | extra)


def write_output(result: ExperimentResult, out_dir: str | Path, *, source: Path | None = None) -> Path:
    """Write ``result`` to ``out_dir/<name>/`` by the rules of :mod:`labsuite.outputs` (returns that directory).

    ``out_dir`` is claimed as a labsuite output; the experiment's sub-directory replaces a previous
    labsuite output of the same experiment (only its listed files) and never a folder of the user's.
    ``source``: a complete cache entry to copy instead of writing ``result`` again.
    """
    root = claim_output_dir(out_dir, command="labsuite run")
    with staged_output_dir(root / result.name, command="labsuite run") as stage:
        if source is not None:
            for p in sorted(source.iterdir()):
                if p.is_file():
                    shutil.copy2(p, stage.path / p.name)
        else:
            write_result(result, stage.path)
    return stage.target


def _finish(result: ExperimentResult, cached: bool, t0: float, out_dir, *, source: Path | None = None) -> RunReport:
    directory = None if out_dir is None else write_output(result, out_dir, source=source)
    return RunReport(result=result, cached=cached, wall_time_s=time.perf_counter() - t0, directory=directory)


def _run_one_in_worker(args) -> RunReport:
    spec, cache_dir, out_dir, use_cache, workers, upstream = (*args, None)[:6]
    try:
        return run_experiment(spec, cache_dir=cache_dir, out_dir=out_dir, use_cache=use_cache, workers=workers,
                              upstream=upstream)
    except Exception as exc:  # noqa: BLE001 - never lose the other experiments
        res = _failed(spec, None, f"{type(exc).__name__}: {exc}", {"seed": spec.seed})
        return RunReport(result=res, cached=False, wall_time_s=0.0)


def run_many(specs: Sequence[ExperimentSpec], *, cache_dir: str | Path | None = None,
             out_dir: str | Path | None = None, use_cache: bool = True, workers: int | None = None,
             progress: Callable[[int, int, RunReport], None] | None = None) -> list[RunReport]:
    """Run several independent experiments in parallel on the local cores.

    Each experiment runs in its own process (its sweep points then run serially), so a crash or a
    failure of one never affects the others. An experiment whose spec ``uses`` the results of another one
    of the batch starts when that one has finished (and gets its values); a failed upstream experiment
    fails its users with the reason. Results are returned in the order of ``specs``.

    Parameters
    ----------
    specs : sequence of ExperimentSpec
        Experiments (names must be unique).
    cache_dir, out_dir, use_cache
        As in :func:`run_experiment`.
    workers : int, optional
        Processes (default: the local cores); 1 runs everything in this process.
    progress : callable, optional
        ``progress(done, total, report)`` called as each experiment finishes.

    Raises
    ------
    InputError
        Duplicate experiment names, or an ``out_dir`` refused by :mod:`labsuite.outputs`.
    """
    names = [s.name for s in specs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError([f"experiment '{n}' is given more than once" for n in dup])
    cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    workers = default_workers() if workers is None else max(1, workers)
    # One code version per process, taken before the workers fork: it describes the code this
    # process has loaded (files edited afterwards are not what runs).
    code_version()
    if out_dir is not None:  # refuse a folder of the user's before running anything
        claim_output_dir(out_dir, command="labsuite run")
    clean_stale_temp_dirs(cache_dir)
    reports: dict[str, RunReport] = {}
    total = len(specs)
    by_name = {s.name: s for s in specs}
    deps = {s.name: [u for u in s.upstream_names() if u in by_name] for s in specs}
    cyclic = _cycles(deps)

    def prepare(spec: ExperimentSpec):
        """Upstream values of ``spec`` from this batch's results, or a failed report."""
        if spec.name in cyclic:
            msg = f"uses: the experiments {', '.join(sorted(cyclic))} use each other's results (a cycle)"
            return None, RunReport(result=_failed(spec, None, msg, {"seed": spec.seed}), cached=False,
                                   wall_time_s=0.0)
        if not spec.uses:
            return None, None
        try:
            known = {n: reports[n].result for n in deps[spec.name]}
            return resolve_upstream(spec, cache_dir=cache_dir, use_cache=use_cache, known=known), None
        except InputError as exc:
            return None, RunReport(result=_failed(spec, None, f"uses: {exc}", {"seed": spec.seed}), cached=False,
                                   wall_time_s=0.0)

    def done(spec: ExperimentSpec, rep: RunReport) -> None:
        reports[spec.name] = rep
        if out_dir is not None and rep.directory is None and rep.result.status != "ok" and rep.wall_time_s == 0.0:
            write_output(rep.result, out_dir)
        if progress:
            progress(len(reports), total, rep)

    # Longest remaining chain first (the kinds' declared costs plus those of the experiments waiting for this
    # one's results) keeps both cores busy until the end.
    prio = _chain_costs(specs, deps)
    waiting = sorted((s for s in specs), key=lambda s: -prio[s.name])
    if workers == 1 or total <= 1:
        while waiting:
            spec = next((s for s in waiting if all(d in reports for d in deps[s.name])), waiting[0])
            waiting.remove(spec)
            upstream, failed = prepare(spec)
            done(spec, failed or _run_one_in_worker((spec, cache_dir, out_dir, use_cache, workers, upstream)))
        return [reports[n] for n in names]
    n_workers = min(workers, total)
    with process_pool(n_workers) as pool:
        futures: dict[Any, ExperimentSpec] = {}
        while waiting or futures:
            ready = [s for s in waiting if all(d in reports for d in deps[s.name]) or s.name in cyclic]
            for spec in ready:
                if len(futures) >= n_workers:
                    break
                waiting.remove(spec)
                upstream, failed = prepare(spec)
                if failed is not None:
                    done(spec, failed)
                    continue
                futures[pool.submit(_run_one_in_worker, (spec, cache_dir, out_dir, use_cache, 1, upstream))] = spec
            if not futures:
                continue
            fin, _ = cf.wait(futures, return_when=cf.FIRST_COMPLETED)
            for fut in fin:
                spec = futures.pop(fut)
                try:
                    rep = fut.result()
                except Exception as exc:  # noqa: BLE001 - worker died
                    rep = RunReport(result=_failed(spec, None, f"worker crashed: {type(exc).__name__}: {exc}",
                                                   {"seed": spec.seed}), cached=False, wall_time_s=0.0)
                done(spec, rep)
    return [reports[n] for n in names]


def _cycles(deps: dict[str, list[str]]) -> set[str]:
    """Experiments on a cycle of ``uses`` (or waiting for one)."""
    state: dict[str, int] = {}
    bad: set[str] = set()

    def visit(n: str, path: list[str]) -> bool:
        if state.get(n) == 1:
            bad.update(path[path.index(n):])
            return True
        if state.get(n) == 2:
            return n in bad
        state[n] = 1
        hit = False
        for d in deps.get(n, []):
            hit = visit(d, path + [d]) or hit
        state[n] = 2
        if hit:
            bad.add(n)
        return hit

    for n in deps:
        visit(n, [n])
    return bad


def _chain_costs(specs: Sequence[ExperimentSpec], deps: dict[str, list[str]]) -> dict[str, float]:
    """Cost of each experiment plus the longest chain of experiments that wait for its results."""
    users: dict[str, list[str]] = {s.name: [] for s in specs}
    for n, ds in deps.items():
        for d in ds:
            users[d].append(n)
    cost = {s.name: _cost_hint(s) for s in specs}
    memo: dict[str, float] = {}

    def chain(n: str, seen: frozenset) -> float:
        if n in memo:
            return memo[n]
        rest = [chain(u, seen | {n}) for u in users[n] if u not in seen]
        memo[n] = cost[n] + (max(rest) if rest else 0.0)
        return memo[n]

    return {s.name: chain(s.name, frozenset()) for s in specs}


def _cost_hint(spec: ExperimentSpec) -> float:
    """Relative cost declared by the kind (used to schedule long experiments first)."""
    from labsuite.experiments.registry import KINDS

    return float(KINDS[spec.kind].cost) if spec.kind in KINDS else 1.0
