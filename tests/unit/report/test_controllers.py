"""Controller FMUs of the annex (report/controllers.py): design inputs from the results, cache, annex listing.

The FMU export itself (CasADi code generation + C compiler, several seconds) is exercised by the integration tests
of the report and of the controller FMUs; here a file placed at the cache path stands for a cached build, which is
exactly what a warm report finds.
"""

from __future__ import annotations

import hashlib
import json
import os

import pytest

from labsuite.experiments.results import ExperimentResult
from labsuite.report import controllers as ctl
from labsuite.report.build import write_report

LQG_PARAMS = {"phi0_rad": 0.2, "theta0_rad": 0.0, "dtheta0_rad_s": 0.0, "Q_diag": [200.0, 1.0, 100.0, 1.0, 0, 0, 0, 0],
              "R_diag": [1.0, 1.0], "V_diag": [8.6e-4, 3.0e-4], "W_diag": [1.3e-6, 1.7e-6]}


def _results() -> dict[str, ExperimentResult]:
    lqg = ExperimentResult(name="guide-3.2.9-lqg", title_key="t", section="guide 3.2 item 9",
                           meta={"seed": 1, "spec": {"kind": "twin.lqg", "plant": "twin-rotor", "variant": "physical",
                                                     "params": LQG_PARAMS}})
    rig = ExperimentResult(name="guide-3.3.4-rig-lqg", title_key="t", section="guide 3.3 item 4",
                           numbers={"chosen.q_scale": 0.3, "carried.vw_ratio_factor": 0.01},
                           meta={"seed": 2, "spec": {"kind": "twin.rig_lqg", "plant": "twin-rotor",
                                                     "variant": "physical", "params": LQG_PARAMS}})
    return {r.name: r for r in (lqg, rig)}


def test_designs_are_the_ones_the_experiments_chose():
    ds = {d.stem: d for d in ctl.controller_designs(_results())}
    assert set(ds) == {"controller-lqg", "controller-rig-lqi"}
    lqg, lqi = ds["controller-lqg"], ds["controller-rig-lqi"]
    assert lqg.kind == "lqg" and lqg.weights["Q"] == tuple(float(v) for v in LQG_PARAMS["Q_diag"])
    assert lqg.operating_point == {"phi0_rad": 0.2, "theta0_rad": 0.0, "dtheta0_rad_s": 0.0}
    assert lqi.kind == "lqi"
    # exact products of binary floats written the same way as the experiment computes them (q * Q): rtol 1e-15
    assert lqi.weights["Q"] == pytest.approx([0.3 * v for v in LQG_PARAMS["Q_diag"]], rel=1e-15)
    assert lqi.weights["V"] == pytest.approx([0.01 * v for v in LQG_PARAMS["V_diag"]], rel=1e-15)
    # Qi and the anti-windup time come from the kind's defaults (the spec does not set them)
    assert lqi.weights["Qi"] == pytest.approx([0.3 * 1000.0, 0.3 * 10000.0], rel=1e-15)
    assert lqi.aw_time_s == pytest.approx(0.2, rel=1e-15)


def test_a_failed_or_incomplete_experiment_gives_no_controller():
    rs = _results()
    rs["guide-3.2.9-lqg"] = ExperimentResult(name="guide-3.2.9-lqg", title_key="t", section="s", status="failed",
                                             error="x", meta=rs["guide-3.2.9-lqg"].meta)
    rs["guide-3.3.4-rig-lqg"] = ExperimentResult(name="guide-3.3.4-rig-lqg", title_key="t", section="s",
                                                 meta=rs["guide-3.3.4-rig-lqg"].meta)  # no chosen.q_scale
    assert ctl.controller_designs(rs) == []


def test_the_cache_key_follows_the_design():
    d = {x.stem: x for x in ctl.controller_designs(_results())}["controller-lqg"]
    from dataclasses import replace

    assert ctl.controller_digest(d) == ctl.controller_digest(replace(d))
    assert ctl.controller_digest(d) != ctl.controller_digest(replace(d, weights=dict(d.weights) | {"R": (2.0, 1.0)}))
    assert ctl.controller_digest(d) != ctl.controller_digest(replace(d, fmi_version=3))


def test_a_cached_controller_is_not_rebuilt_and_the_annex_lists_it_with_its_hash(tmp_path, monkeypatch):
    rs = _results()
    cache = tmp_path / "ctrl-cache"
    fake = {}
    for d in ctl.controller_designs(rs):
        p = ctl.cached_path(d, cache)
        p.parent.mkdir(parents=True)
        p.write_bytes(f"fmu of {d.stem}".encode())  # stands for a built FMU
        fake[d.file_name] = p.read_bytes()

    def no_build(*a, **k):
        raise AssertionError("a cached controller FMU was rebuilt")

    monkeypatch.setattr(ctl, "ensure_controller_fmu", no_build)
    files = write_report(rs, tmp_path / "report", lang="en", pdf=False, controller_cache=cache)
    annex = {a["file"]: a for a in json.loads(files.results.read_text(encoding="utf-8"))["annex"]
             if a["kind"] == "controller"}
    assert set(annex) == {f"annex/fmu/{n}" for n in fake}
    for name, data in fake.items():
        copied = files.directory / "annex" / "fmu" / name
        assert copied.read_bytes() == data
        assert annex[f"annex/fmu/{name}"]["sha256"] == hashlib.sha256(data).hexdigest()
    html = files.html.read_text(encoding="utf-8")
    assert 'href="annex/fmu/controller-lqg-fmi2.fmu"' in html and "controller FMU" in html
    # written through the output manifest (labsuite.outputs): a later report may replace them, nothing else
    manifest = json.loads((files.directory / ".labsuite-output.json").read_text(encoding="utf-8"))
    for name, data in fake.items():
        assert manifest["files"][f"annex/fmu/{name}"] == hashlib.sha256(data).hexdigest()


def test_a_failing_build_leaves_the_report_without_that_controller(tmp_path, monkeypatch, caplog):
    def broken(d, cache_dir):
        raise RuntimeError("no C compiler")

    monkeypatch.setattr(ctl, "ensure_controller_fmu", broken)
    jobs = ctl.start_controller_fmus(_results(), tmp_path / "c")
    assert ctl.ensure_controller_fmus(jobs) == []
    assert "not built" in caplog.text


def _twin_delay(sigma: float) -> ExperimentResult:
    return ExperimentResult(name="twin-delay-pi", title_key="t", section="paper on the guide's plant",
                            meta={"seed": 3, "spec": {"kind": "twin.delay_pi", "plant": "twin-rotor",
                                                      "variant": "physical",
                                                      "params": {"sigma": sigma, "h_s": 0.01, "phi0_rad": 0.2}}})


def test_the_twin_rotors_delayed_pi_is_exported_only_when_it_is_the_experiments_design(caplog):
    from labsuite.control.design.twin_delay import SIGMA

    rs = {"twin-delay-pi": _twin_delay(SIGMA)}
    (d,) = ctl.controller_designs(rs)
    assert (d.stem, d.kind, d.delay_s, d.variant) == ("controller-twin-delayed-pi", "delayed-pi", 0.01, "physical")
    assert d.operating_point == {"phi0_rad": 0.2}
    # another sigma: the export (which designs at the default sigma) would not be the experiment's law
    caplog.set_level("WARNING", logger="labsuite.report.controllers")
    assert ctl.controller_designs({"twin-delay-pi": _twin_delay(2 * SIGMA)}) == []
    assert "not the exported design" in caplog.text
    # the delay is part of the cache key
    from dataclasses import replace

    assert ctl.controller_digest(d) != ctl.controller_digest(replace(d, delay_s=0.02))


def _heli_sim(saturate: bool = True) -> ExperimentResult:
    from labsuite.models.helicopter import PAPER_K0, PAPER_K1

    law = {"K0": (1.1 * PAPER_K0).tolist(), "K1": PAPER_K1.tolist(), "delay_s": 0.01, "sample_time_s": 0.005,
           "saturate": saturate, "u_trim": [2.0, 0.0], "design": "min_mu", "sigma_per_s": 0.3}
    return ExperimentResult(name="paper-4.3-simulation", title_key="t", section="paper 4.3",
                            meta={"seed": 4, "spec": {"kind": "heli.sim", "plant": "helicopter-3dof",
                                                      "params": {"sigma": 0.3, "h_s": 0.01}},
                                  "delayed_pi_law": law})


def test_the_helicopters_delayed_pi_carries_the_experiments_gains(caplog):
    import numpy as np

    from labsuite.models.helicopter import PAPER_K0, PAPER_K1

    (d,) = ctl.controller_designs({"paper-4.3-simulation": _heli_sim()})
    assert (d.stem, d.kind, d.delay_s, d.sample_time_s) == ("controller-heli-delayed-pi", "delayed-pi", 0.01, 0.005)
    np.testing.assert_array_equal(np.asarray(d.gains["K0"]), 1.1 * PAPER_K0)  # full precision, not the printed table
    np.testing.assert_array_equal(np.asarray(d.gains["K1"]), PAPER_K1)
    from dataclasses import replace

    other = replace(d, gains={"K0": d.gains["K1"], "K1": d.gains["K0"]})
    assert ctl.controller_digest(d) != ctl.controller_digest(other)  # the gains are part of the cache key
    assert ctl.controller_digest(d) != ctl.controller_digest(replace(d, sample_time_s=0.01))
    caplog.set_level("WARNING", logger="labsuite.report.controllers")
    assert ctl.controller_designs({"paper-4.3-simulation": _heli_sim(saturate=False)}) == []
    assert "without saturation" in caplog.text


def test_the_exported_helicopter_law_is_the_one_the_experiment_simulates():
    """The block export_controller turns into C (delayed_pi_block with the given gains, delay and sample time)
    equals the block of the experiment's own loop recipe, parameter for parameter (exactly: same numbers in)."""
    import numpy as np

    from labsuite.control.export import delayed_pi_block
    from labsuite.control.recipe import build_loop_simulation
    from labsuite.experiments.library._sim import HeliRun, heli_recipe
    from labsuite.models import get_plant

    d = ctl.controller_designs({"paper-4.3-simulation": _heli_sim()})[0]
    plant = get_plant("helicopter-3dof")
    u_trim = tuple(float(v) for v in plant.default_operating_point().u0[list(plant.control_indices)])
    run = HeliRun(t_final_s=1.0, dt_s=d.sample_time_s, x_init=(0.1, 0, 0, 0, 0, 0), K0=np.asarray(d.gains["K0"]),
                  K1=np.asarray(d.gains["K1"]), h_s=d.delay_s, u_trim=u_trim)
    sim_block = build_loop_simulation(heli_recipe(plant, run), model=plant).simulation.blocks["delayed_pi"]
    fmu_block, info = delayed_pi_block(plant, K0=[list(r) for r in d.gains["K0"]], K1=[list(r) for r in d.gains["K1"]],
                                       delay_s=d.delay_s, sample_time_s=d.sample_time_s, dt_s=d.sample_time_s)
    assert info["gains_source"] == "given"
    for attr in ("K0", "K1", "x0", "u0", "y_ref", "lo", "hi", "sample_time_s", "delay_samples", "history"):
        np.testing.assert_array_equal(np.asarray(getattr(fmu_block, attr)), np.asarray(getattr(sim_block, attr)),
                                      err_msg=attr)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the controller builds are forked where fork exists")
def test_the_builds_start_no_thread_and_a_killed_build_is_an_error(tmp_path, monkeypatch, caplog):
    """No executor thread: the report forks its PDF renderer and figure workers only in a one-thread process."""
    import signal
    import threading

    monkeypatch.setattr(ctl, "ensure_controller_fmu", lambda d, cache_dir: os.kill(os.getpid(), signal.SIGKILL))
    before = threading.active_count()
    jobs = ctl.start_controller_fmus(_results(), tmp_path / "c")
    assert jobs and threading.active_count() == before
    assert ctl.ensure_controller_fmus(jobs) == []
    assert "before writing this FMU" in caplog.text and "-9" in caplog.text
    assert not jobs.builds.folder.exists()
    caplog.clear()
    assert ctl.ensure_controller_fmus(jobs) == []  # asked again (a rebuilt document): the same outcome
    assert "before writing this FMU" in caplog.text
