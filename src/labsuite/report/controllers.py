"""The controller FMUs of the designs the report uses (guide §4: the annex lists plant *and* controller models).

:func:`controller_designs` reads, from the experiments' results, the designs the report presents as its choices:
the LQG of guide 3.2.9 (the spec's Q, R, W, V at its operating point), the rig's integral-action LQG (LQI) of
guide 3.3.4 (Q scaled by the chosen ``chosen.q_scale``, Qi with it, V scaled by the observer factor carried from
3.3.3, the anti-windup time of the spec) and the Twin Rotor's delayed PI of ``twin-delay-pi`` (the delay-LMI design
the recipe exports, when it is the experiment's: see :func:`_twin_delayed_pi`) and the helicopter's delayed PI of
paper 4.3 (the gains the experiment designed and simulated: :func:`_heli_delayed_pi`). :func:`ensure_controller_fmus`
exports each with :func:`labsuite.control.export.export_controller` into a cache folder keyed by the SHA-256 of
its design inputs and of labsuite's code (:func:`labsuite.experiments.runner.code_version`), so a second report
does not compile again; the report then copies the cached files into ``annex/fmu/`` and lists them with their hashes.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import signal
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labsuite.experiments.results import ExperimentResult

__all__ = ["ControllerDesignInputs", "controller_designs", "controller_digest", "cached_path", "ensure_controller_fmu",
           "ensure_controller_fmus", "start_controller_fmus"]

log = logging.getLogger(__name__)

#: The experiments whose designs become controller FMUs: experiment -> (file stem, controller kind).
CONTROLLER_EXPERIMENTS = {"guide-3.2.9-lqg": ("controller-lqg", "lqg"),
                          "guide-3.3.4-rig-lqg": ("controller-rig-lqi", "lqi"),
                          "twin-delay-pi": ("controller-twin-delayed-pi", "delayed-pi"),
                          "paper-4.3-simulation": ("controller-heli-delayed-pi", "delayed-pi")}


@dataclass(frozen=True)
class ControllerDesignInputs:
    """Everything a controller FMU is built from (and keyed by in the cache).

    Attributes
    ----------
    stem : str
        File name without ``.fmu`` (``controller-lqg``).
    experiment : str
        The experiment whose design it is.
    plant, variant, parameters
        The plant (registry name, the spec's variant: a preset name or choices, parameter overrides).
    kind : {"lqr", "lqg", "lqi", ...}
        :data:`labsuite.control.export.CONTROLLER_KINDS`.
    weights : mapping
        Diagonals ``Q``, ``R``, ``W``, ``V`` (and ``Qi`` for ``lqi``), in the plant's units.
    operating_point : mapping
        Keywords of ``plant.operating_point`` (``phi0_rad``, ``theta0_rad``, ``dtheta0_rad_s``).
    aw_time_s : float or None
        Anti-windup tracking time of ``lqi`` in s.
    delay_s : float or None
        Delay ``h`` of ``delayed-pi`` in s (its gains: ``gains`` when given, else the Twin Rotor's delay-LMI design at
        ``operating_point["phi0_rad"]``).
    gains : mapping
        ``{"K0": rows, "K1": rows}`` of a ``delayed-pi`` whose gains the experiment computed (the helicopter's
        mu-minimizing LMI solution of paper 4.3), empty otherwise.
    sample_time_s : float or None
        Sample time ``T_s`` of such a ``delayed-pi`` in s (None: the export's default).
    fmi_version : int
        FMI version of the FMU.
    """

    stem: str
    experiment: str
    plant: str
    kind: str
    weights: Mapping[str, tuple[float, ...]]
    operating_point: Mapping[str, float]
    variant: str | Mapping[str, str] | None = None
    parameters: Mapping[str, float] = field(default_factory=dict)
    aw_time_s: float | None = None
    delay_s: float | None = None
    gains: Mapping[str, tuple[tuple[float, ...], ...]] = field(default_factory=dict)
    sample_time_s: float | None = None
    fmi_version: int = 2

    @property
    def file_name(self) -> str:
        """``<stem>-fmi<v>.fmu``."""
        return f"{self.stem}-fmi{self.fmi_version}.fmu"


def _params(result: ExperimentResult) -> dict[str, Any]:
    """The parameters the experiment ran with: its kind's defaults under the spec's ``[params]``."""
    from labsuite.experiments.registry import KINDS, load_kinds

    spec = result.meta.get("spec") if isinstance(result.meta, Mapping) else None
    if not isinstance(spec, Mapping):
        return {}
    load_kinds()
    kind = KINDS.get(str(spec.get("kind", "")))
    return dict(kind.defaults if kind else {}) | dict(spec.get("params") or {})


def _variant(v: Any) -> str | dict[str, str] | None:
    if isinstance(v, Mapping):
        return {str(k): str(x) for k, x in v.items()}
    return str(v) if v else None


def _diag(values: Any, scale: float = 1.0) -> tuple[float, ...]:
    return tuple(float(scale) * float(v) for v in values)


def controller_designs(results: Mapping[str, ExperimentResult]) -> list[ControllerDesignInputs]:
    """The design inputs of the controllers the report uses (:data:`CONTROLLER_EXPERIMENTS`), from their results.

    A missing or failed experiment, or one without the numbers its design needs, contributes nothing.
    """
    out = []
    for name, (stem, kind) in CONTROLLER_EXPERIMENTS.items():
        r = results.get(name)
        if r is None or r.status != "ok":
            continue
        P = _params(r)
        spec = r.meta["spec"]
        if kind == "delayed-pi":
            d = (_heli_delayed_pi if name == "paper-4.3-simulation" else _twin_delayed_pi)(name, stem, r, P, spec)
            if d is not None:
                out.append(d)
            continue
        try:
            op = {k: float(P[k]) for k in ("phi0_rad", "theta0_rad", "dtheta0_rad_s")}
            weights = {"Q": _diag(P["Q_diag"]), "R": _diag(P["R_diag"]), "W": _diag(P["W_diag"]),
                       "V": _diag(P["V_diag"])}
            aw = None
            if kind == "lqi":
                q = float(r.numbers["chosen.q_scale"])
                v = float(r.numbers.get("carried.vw_ratio_factor", P.get("vw_ratio_factor", 1.0)))
                weights |= {"Q": _diag(P["Q_diag"], q), "V": _diag(P["V_diag"], v), "Qi": _diag(P["Qi_diag"], q)}
                aw = float(P["aw_time_s"]) if P.get("aw_time_s") is not None else None
        except (KeyError, TypeError, ValueError) as exc:
            log.warning("annex: the controller of %s has no complete design (%s)", name, exc)
            continue
        out.append(ControllerDesignInputs(stem=stem, experiment=name, plant=str(spec.get("plant", "")), kind=kind,
                                          weights=weights, operating_point=op,
                                          variant=_variant(spec.get("variant")),
                                          parameters=dict(spec.get("parameters") or {}), aw_time_s=aw))
    return out


def _twin_delayed_pi(name: str, stem: str, r: ExperimentResult, P: Mapping[str, Any], spec: Mapping[str, Any]
                     ) -> ControllerDesignInputs | None:
    """The delayed PI of ``twin-delay-pi`` as design inputs, when the exported law is the experiment's: the
    export designs with :func:`labsuite.control.design.twin_delay.design_twin_delayed_pi` at its defaults (sigma,
    phi0) and the given delay on the spec's plant, so a spec with another sigma or phi0 is left out (logged)
    rather than exported with gains the experiment did not use."""
    from labsuite.control.design.twin_delay import PHI0_RAD, SIGMA

    try:
        sigma, h, phi0 = float(P["sigma"]), float(P["h_s"]), float(P["phi0_rad"])
    except (KeyError, TypeError, ValueError) as exc:
        log.warning("annex: the controller of %s has no complete design (%s)", name, exc)
        return None
    if sigma != SIGMA or phi0 != PHI0_RAD:
        log.warning("annex: the delayed PI of %s (sigma %g 1/s, phi0 %g rad) is not the exported design (sigma "
                    "%g 1/s, phi0 %g rad): not in the annex", name, sigma, phi0, SIGMA, PHI0_RAD)
        return None
    # the experiment and the export both design on the spec's plant (variant, parameters) at (sigma, h, phi0)
    return ControllerDesignInputs(stem=stem, experiment=name, plant=str(spec.get("plant", "twin-rotor")),
                                  kind="delayed-pi", weights={}, operating_point={"phi0_rad": phi0},
                                  variant=_variant(spec.get("variant")),
                                  parameters=dict(spec.get("parameters") or {}), delay_s=h)


def _heli_delayed_pi(name: str, stem: str, r: ExperimentResult, P: Mapping[str, Any], spec: Mapping[str, Any]
                     ) -> ControllerDesignInputs | None:
    """The helicopter's delayed PI of paper 4.3 as design inputs: the gains the experiment designed and simulated
    (``meta["delayed_pi_law"]``: the mu-minimizing LMI solution, full precision), its delay and sample time. A
    run without saturation is left out (logged): the exported law always saturates."""
    law = r.meta.get("delayed_pi_law")
    try:
        K0 = tuple(tuple(float(v) for v in row) for row in law["K0"])
        K1 = tuple(tuple(float(v) for v in row) for row in law["K1"])
        h, ts, sat = float(law["delay_s"]), float(law["sample_time_s"]), bool(law["saturate"])
    except (KeyError, TypeError, ValueError) as exc:
        log.warning("annex: the controller of %s has no complete design (%s)", name, exc)
        return None
    if not sat:
        log.warning("annex: the delayed PI of %s ran without saturation; the exported law saturates: not in the "
                    "annex", name)
        return None
    return ControllerDesignInputs(stem=stem, experiment=name, plant=str(spec.get("plant", "helicopter-3dof")),
                                  kind="delayed-pi", weights={}, operating_point={},
                                  variant=_variant(spec.get("variant")), parameters=dict(spec.get("parameters") or {}),
                                  delay_s=h, gains={"K0": K0, "K1": K1}, sample_time_s=ts)


def controller_digest(d: ControllerDesignInputs) -> str:
    """SHA-256 of a controller's design inputs and of the code that builds it (the cache key)."""
    from labsuite.experiments.runner import code_version

    payload = {"code_version": code_version(), "stem": d.stem, "plant": d.plant, "kind": d.kind,
               "variant": d.variant, "parameters": {k: repr(float(v)) for k, v in d.parameters.items()},
               "weights": {k: [repr(x) for x in v] for k, v in d.weights.items()},
               "operating_point": {k: repr(v) for k, v in d.operating_point.items()},
               "aw_time_s": repr(d.aw_time_s), "delay_s": repr(d.delay_s), "fmi": d.fmi_version,
               "gains": {k: [[repr(x) for x in row] for row in v] for k, v in d.gains.items()},
               "sample_time_s": repr(d.sample_time_s)}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def cached_path(d: ControllerDesignInputs, cache_dir: str | Path | None) -> Path:
    """Where the FMU of ``d`` lives in the cache (``<cache_dir>/<digest16>/<file_name>``; None: a new temporary
    folder, i.e. no cache)."""
    root = Path(cache_dir) if cache_dir is not None else Path(tempfile.mkdtemp(prefix="labsuite-controllers-"))
    return root / controller_digest(d)[:16] / d.file_name


def ensure_controller_fmu(d: ControllerDesignInputs, cache_dir: str | Path | None) -> Path:
    """The controller FMU of ``d``: ``<cache_dir>/<digest16>/<file_name>``, exported only when absent.

    Parameters
    ----------
    d : ControllerDesignInputs
        The design.
    cache_dir : path or None
        Cache folder (None: a fresh temporary folder, i.e. no cache).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    InputError, DesignError, BuildError
        From :func:`labsuite.control.export.export_controller`.
    """
    from labsuite.control.export import export_controller
    from labsuite.models.registry import get_plant

    path = cached_path(d, cache_dir)
    if path.is_file():
        return path
    folder = path.parent
    folder.mkdir(parents=True, exist_ok=True)
    plant = get_plant(d.plant, variant=d.variant, parameters=dict(d.parameters) or None)
    if d.kind == "delayed-pi":  # given gains (paper 4.3), or the recipe's design at operating_point["phi0_rad"]
        given = {"K0": [list(r) for r in d.gains["K0"]], "K1": [list(r) for r in d.gains["K1"]]} if d.gains else {}
        return export_controller(plant, fmi_version=d.fmi_version, out_dir=folder, file_name=d.file_name,
                                 kind="delayed-pi", delay_s=d.delay_s, sample_time_s=d.sample_time_s, **given)
    op = plant.operating_point(**dict(d.operating_point))
    w = {k: list(v) for k, v in d.weights.items()}
    kw: dict[str, Any] = {"Qi": w["Qi"], "aw_time_s": d.aw_time_s} if d.kind == "lqi" else {}
    # export_controller writes through a scratch folder and renames into place: a crash leaves no partial FMU
    return export_controller(plant, fmi_version=d.fmi_version, out_dir=folder, file_name=d.file_name, kind=d.kind,
                             Q=w["Q"], R=w["R"], W=w["W"], V=w["V"], op=op, **kw)


def start_controller_fmus(results: Mapping[str, ExperimentResult], cache_dir: str | Path | None,
                          ) -> list[tuple[ControllerDesignInputs, Any]]:
    """Start building the controller FMUs that are not cached, in one forked process (CasADi's code generation and
    the C compiler overlap with the figures and the document); :func:`ensure_controller_fmus` collects them.

    Returns ``(design, handle)`` pairs; ``handle.result()`` is the FMU's path or raises the build's error. A
    cached FMU is a finished handle (no process is started for a warm report). The process is forked directly
    (no executor, so no thread in this process: the report forks its PDF renderer only without threads).
    """
    designs = controller_designs(results)
    if cache_dir is None and designs:  # no cache: one temporary folder for this report
        cache_dir = tempfile.mkdtemp(prefix="labsuite-controllers-")
    jobs = _Jobs()
    todo = []
    for d in designs:
        path = cached_path(d, cache_dir)
        if path.is_file():
            jobs.append((d, _Done(path)))
        else:
            todo.append(d)
    if todo:
        if hasattr(os, "fork"):
            builds = _ForkedBuilds(todo, cache_dir)
            jobs.builds = builds
            jobs += [(d, _Pending(builds, i)) for i, d in enumerate(todo)]
        else:  # pragma: no cover - no fork: built now, in this process
            for d in todo:
                try:
                    jobs.append((d, _Done(ensure_controller_fmu(d, cache_dir))))
                except Exception as exc:  # noqa: BLE001 - reported by ensure_controller_fmus
                    jobs.append((d, _Done(exc)))
    return jobs


def ensure_controller_fmus(jobs: Sequence[tuple[ControllerDesignInputs, Any]]
                           ) -> list[tuple[ControllerDesignInputs, Path]]:
    """Wait for :func:`start_controller_fmus`; a controller that could not be built is logged and left out."""
    out = []
    for d, handle in jobs:
        try:
            out.append((d, Path(handle.result())))
        except Exception as exc:  # noqa: BLE001 - the annex must not break the report
            log.warning("annex: controller FMU %s of %s not built: %s", d.stem, d.experiment, exc)
    builds = getattr(jobs, "builds", None)
    if builds is not None:
        builds.close()
    return out


class _Jobs(list):
    """The ``(design, handle)`` pairs of :func:`start_controller_fmus`, with the process that builds them."""

    builds: Any = None


class _Done:
    """A finished build: its path, or the exception it raised."""

    def __init__(self, value: Path | BaseException):
        self._value = value

    def result(self) -> Path:
        if isinstance(self._value, BaseException):
            raise self._value
        return self._value


class _ForkedBuilds:
    """One forked process exporting ``designs`` in order into the cache; a failure leaves ``<i>.err`` (its message)
    in a scratch folder. The process dies with the report (:func:`labsuite.processes.die_with_parent`)."""

    def __init__(self, designs: Sequence[ControllerDesignInputs], cache_dir: str | Path | None):
        self.designs, self.cache_dir = list(designs), cache_dir
        self.folder = Path(tempfile.mkdtemp(prefix="labsuite-controller-builds-"))
        self.status: int | None = None
        self._outcomes: dict[int, _Done] = {}
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the build process (its FMUs and errors are tested)
            try:
                from labsuite.processes import die_with_parent

                die_with_parent(parent)
                for i, d in enumerate(self.designs):
                    try:
                        ensure_controller_fmu(d, cache_dir)
                    except BaseException as exc:  # noqa: BLE001 - reported by ensure_controller_fmus
                        (self.folder / f"{i}.err").write_text(f"{type(exc).__name__}: {exc}", encoding="utf-8")
            finally:
                os._exit(0)
        self.pid = pid

    def wait(self) -> int:
        if self.status is None:
            try:
                _, status = os.waitpid(self.pid, 0)
            except BaseException:  # Ctrl-C while waiting: stop the build too
                self.close()
                raise
            self.status = os.waitstatus_to_exitcode(status)
        return self.status

    def result(self, i: int) -> Path:
        if i not in self._outcomes:  # read once: the scratch folder goes with close()
            status = self.wait()
            err = self.folder / f"{i}.err"
            path = cached_path(self.designs[i], self.cache_dir)
            if err.exists():
                self._outcomes[i] = _Done(RuntimeError(err.read_text(encoding="utf-8", errors="replace")))
            elif not path.is_file():
                self._outcomes[i] = _Done(RuntimeError(f"the build process ended (exit status {status}; negative: "
                                                       "that signal) before writing this FMU"))
            else:
                self._outcomes[i] = _Done(path)
        return self._outcomes[i].result()

    def close(self) -> None:
        """Stop the build if it still runs, reap it, remove the scratch folder."""
        if self.status is None:
            try:
                os.kill(self.pid, signal.SIGKILL)
                _, status = os.waitpid(self.pid, 0)
                self.status = os.waitstatus_to_exitcode(status)
            except (ProcessLookupError, ChildProcessError):
                self.status = -1
        shutil.rmtree(self.folder, ignore_errors=True)


class _Pending:
    """The result of design ``i`` of a :class:`_ForkedBuilds`."""

    def __init__(self, builds: _ForkedBuilds, i: int):
        self.builds, self.i = builds, i

    def result(self) -> Path:
        return self.builds.result(self.i)
