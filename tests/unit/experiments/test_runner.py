"""Runner: cache hits and misses, failures isolated and never cached, parallel runs, progress."""

from __future__ import annotations

import numpy as np
import pytest

from labsuite.errors import InputError
from labsuite.experiments.context import line, panel
from labsuite.experiments.registry import kind
from labsuite.experiments.runner import cache_key, code_version, run_experiment, run_many
from labsuite.experiments.spec import parse_spec


@kind("test.ok", plant="twin-rotor", defaults={"value": 1.0})
def _ok(ctx):
    """A test kind that records a number, a figure and a seeded draw."""
    ctx.number("value", ctx.params["value"])
    ctx.number("draw", float(ctx.rng.normal()))
    ctx.figure("f", "fig.test", [panel([line([0, 1], [0, ctx.params["value"]], "v")])])
    ctx.finding("test.found", value=ctx.params["value"])


@kind("test.fail", plant="twin-rotor", defaults={"value": 1.0})
def _fail(ctx):
    """A test kind that fails after computing something."""
    ctx.number("before_failure", 42.0)
    raise RuntimeError("boom")


def _spec(name, kind_name="test.ok", **params):
    return parse_spec({"name": name, "kind": kind_name, "section": "test", "title_key": "t", "seed": 5,
                       "plant": "twin-rotor", "params": params})


def test_cache_hit_miss_and_no_cache(tmp_path):
    spec = _spec("a", value=2.0)
    r1 = run_experiment(spec, cache_dir=tmp_path / "c", out_dir=tmp_path / "o", workers=1)
    assert r1.result.status == "ok" and not r1.cached
    r2 = run_experiment(spec, cache_dir=tmp_path / "c", out_dir=tmp_path / "o", workers=1)
    assert r2.cached
    assert r2.result.numbers == r1.result.numbers  # same seed, same draw
    np.testing.assert_array_equal(r2.result.figures[0].panels[0].lines[0].y, [0.0, 2.0])
    r3 = run_experiment(spec, cache_dir=tmp_path / "c", use_cache=False, workers=1)
    assert not r3.cached and r3.result.numbers["draw"] == r1.result.numbers["draw"]
    r4 = run_experiment(spec.with_params(value=3.0), cache_dir=tmp_path / "c", workers=1)
    assert not r4.cached and r4.result.numbers["value"] == 3.0
    assert (tmp_path / "o" / "a" / "result.json").exists()
    assert r1.result.meta["cache_key"] == cache_key(spec)[0]
    assert r1.result.meta["code_version"] == code_version()


def test_failure_is_recorded_with_partial_results_and_not_cached(tmp_path):
    spec = _spec("b", "test.fail")
    rep = run_experiment(spec, cache_dir=tmp_path / "c", out_dir=tmp_path / "o", workers=1)
    assert rep.result.status == "failed"
    assert rep.result.error == "RuntimeError: boom"
    assert rep.result.numbers == {"before_failure": 42.0}
    assert "Traceback" in rep.result.meta["traceback"]
    assert not list((tmp_path / "c").glob("b-*"))  # never cached
    assert (tmp_path / "o" / "b" / "result.json").exists()  # but reported


@pytest.mark.parametrize("workers", [1, 2])
def test_run_many_isolates_failures_and_keeps_order(tmp_path, workers):
    specs = [_spec("x1", value=1.0), _spec("x2", "test.fail"), _spec("x3", value=3.0)]
    seen = []
    reps = run_many(specs, cache_dir=tmp_path / "c", out_dir=tmp_path / "o", workers=workers,
                    progress=lambda done, total, rep: seen.append((done, total, rep.result.name)))
    assert [r.result.name for r in reps] == ["x1", "x2", "x3"]
    assert [r.result.status for r in reps] == ["ok", "failed", "ok"]
    assert sorted(s[2] for s in seen) == ["x1", "x2", "x3"] and seen[-1][:2] == (3, 3)
    again = run_many(specs, cache_dir=tmp_path / "c", workers=workers)
    assert [r.cached for r in again] == [True, False, True]


def test_duplicate_names_rejected(tmp_path):
    with pytest.raises(InputError, match="more than once"):
        run_many([_spec("d"), _spec("d")], cache_dir=tmp_path)


def test_no_dynamic_imports_of_labsuite_modules_remain():
    # issue 15: the experiments import the co-simulation and control layers directly (no require(...))
    from pathlib import Path

    import labsuite.experiments.library as lib

    offenders = [p.name for p in Path(lib.__file__).parent.glob("*.py")
                 if "require(" in p.read_text(encoding="utf-8") or "import_module(" in p.read_text(encoding="utf-8")]
    assert offenders == []


@kind("test.fmu", plant="twin-rotor", uses_fmu=True, defaults={"value": 1.0})
def _fmu_kind(ctx):
    """A test kind declared as simulating the FMU (its cache key includes the FMU fingerprints)."""
    ctx.number("value", ctx.params["value"])


def test_cache_key_depends_on_model_parameters_and_fmu(monkeypatch):
    import labsuite.experiments.runner as runner

    base = _spec("k")
    over = parse_spec({"name": "k", "kind": "test.ok", "section": "test", "title_key": "t", "seed": 5,
                       "plant": "twin-rotor", "params": {}, "parameters": {"K_phi": 1.6e-4}})
    assert cache_key(base)[0] != cache_key(over)[0]  # a parameter override changes the model summary
    fmu = parse_spec({"name": "k", "kind": "test.fmu", "section": "test", "title_key": "t", "seed": 5,
                      "plant": "twin-rotor", "params": {}})
    monkeypatch.setattr(runner, "fmu_fingerprints", lambda spec: {"plant": "a" * 64})
    k1, ing = cache_key(fmu)
    assert ing["fmu_sha256"] == {"plant": "a" * 64}
    monkeypatch.setattr(runner, "fmu_fingerprints", lambda spec: {"plant": "b" * 64})
    assert cache_key(fmu)[0] != k1  # a rebuilt FMU invalidates the cache


def test_sweep_points_do_not_depend_on_parallelism(tmp_path):
    """A real experiment's sweep points (FMU runs with seeded noise) give the same numbers serially and on
    two processes: the seeds come from (seed, stream), not from the order of execution."""
    from labsuite.experiments.registry import get_spec

    spec = get_spec("guide-3.2.9-lqg").with_params(t_final_s=1.0, vw_changes_pct=[-50.0, 100.0])
    serial = run_experiment(spec, use_cache=False, workers=1).result
    parallel = run_experiment(spec, use_cache=False, workers=2).result
    assert serial.status == parallel.status == "ok"
    assert serial.numbers == parallel.numbers  # bitwise: same FMU, same seeds, same arithmetic


@pytest.mark.parametrize("damage", ["figures.json", "data.npz", "complete.json", "truncate data.npz"])
def test_an_incomplete_cache_entry_is_recomputed(tmp_path, damage):
    spec = _spec("trunc")
    first = run_experiment(spec, cache_dir=tmp_path / "c", workers=1)
    (entry,) = (tmp_path / "c").glob("trunc-*")
    if damage.startswith("truncate"):
        p = entry / damage.split()[1]
        p.write_bytes(p.read_bytes()[:10])
    else:
        (entry / damage).unlink()
    again = run_experiment(spec, cache_dir=tmp_path / "c", out_dir=tmp_path / "o", workers=1)
    assert not again.cached, f"an entry without {damage} must not be used"
    assert [f.key for f in again.result.figures] == ["f"], "the figure is back"
    assert again.result.numbers["draw"] == first.result.numbers["draw"]  # same seed, same result
    assert sorted(p.name for p in entry.iterdir()) == ["complete.json", "data.npz", "figures.json", "result.json"]
    third = run_experiment(spec, cache_dir=tmp_path / "c", workers=1)
    assert third.cached and [f.key for f in third.result.figures] == ["f"]
    assert not [p for p in (tmp_path / "c").iterdir() if p.name.startswith(".")], "no temporary entry left"
