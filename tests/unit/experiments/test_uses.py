"""`uses`: an experiment reads earlier results through the runner; ordering, cache invalidation, errors."""

from __future__ import annotations

import pytest

from labsuite.errors import InputError
from labsuite.experiments.registry import KINDS, kind
from labsuite.experiments.runner import cache_key, run_experiment, run_many
from labsuite.experiments.spec import parse_spec


@pytest.fixture(scope="module", autouse=True)
def kinds():
    @kind("test.up", defaults={"value": 1.0})
    def up(ctx):
        ctx.number("chosen.value", 2.0 * float(ctx.params["value"]))

    @kind("test.down", defaults={})
    def down(ctx):
        ctx.number("got", ctx.upstream("up:chosen.value"))

    yield
    KINDS.pop("test.up")
    KINDS.pop("test.down")


def spec(name, kind_, *, uses=(), **params):
    data = {"name": name, "kind": kind_, "section": "s", "title_key": "t", "seed": 1, "plant": "twin-rotor",
            "params": params}
    if uses:
        data["uses"] = list(uses)
    return parse_spec(data)


def test_the_user_gets_the_upstream_value_and_runs_after_it(tmp_path):
    order = []
    reps = run_many([spec("down", "test.down", uses=["up:chosen.value"]), spec("up", "test.up", value=3.0)],
                    cache_dir=tmp_path, workers=1, progress=lambda d, t, r: order.append(r.result.name))
    assert order == ["up", "down"]
    down = reps[0].result
    assert down.status == "ok" and down.numbers["got"] == 6.0
    assert down.meta["uses"] == {"up:chosen.value": 6.0}


def test_a_changed_upstream_result_changes_the_cache_key(tmp_path):
    d = spec("down", "test.down", uses=["up:chosen.value"])
    k1, ing = cache_key(d, upstream={"up:chosen.value": 6.0})
    k2, _ = cache_key(d, upstream={"up:chosen.value": 8.0})
    assert k1 != k2 and ing["uses"] == {"up:chosen.value": 6.0}
    r1 = run_many([spec("up", "test.up", value=3.0), d], cache_dir=tmp_path, workers=1)
    r2 = run_many([spec("up", "test.up", value=3.0), d], cache_dir=tmp_path, workers=1)
    r3 = run_many([spec("up", "test.up", value=4.0), d], cache_dir=tmp_path, workers=1)
    assert not r1[1].cached and r2[1].cached and not r3[1].cached
    assert r3[1].result.numbers["got"] == 8.0


def test_errors_name_the_experiment_and_the_reference(tmp_path):
    bad = run_many([spec("up", "test.up"), spec("down", "test.down", uses=["up:chosen.valeu"])],
                   cache_dir=tmp_path, workers=1)[1].result
    assert bad.status == "failed" and "has no number 'chosen.valeu'" in bad.error and "chosen.value" in bad.error
    cyc = run_many([spec("a", "test.down", uses=["b:x"]), spec("b", "test.down", uses=["a:x"])],
                   cache_dir=tmp_path, workers=1)
    assert all(r.result.status == "failed" and "cycle" in r.result.error for r in cyc)
    alone = run_experiment(spec("down", "test.down", uses=["nosuch-experiment:x"]), cache_dir=tmp_path)
    assert alone.result.status == "failed" and "unknown experiment 'nosuch-experiment'" in alone.result.error
    with pytest.raises(InputError, match="expected '<experiment name>:<number key>'"):
        spec("down", "test.down", uses=["no-colon"])
