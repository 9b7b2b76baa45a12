"""twin-delay-pi with criteria tightened until its verdicts fail: every failed verdict gets a finding (diagnosis and
next step) that renders cleanly in both languages and never claims what the verdicts deny.

One short run (small map, 6 s horizon) on the real FMUs; the generic checks are those of
test_experiments_all.py, applied to this result.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import pytest

from labsuite.experiments.registry import get_spec
from labsuite.experiments.runner import run_many

HERE = Path(__file__).resolve().parent

#: Thresholds no run meets (the measured values of the smoke run are in the comments).
TIGHT = {
    "completes": 1.5,               # fraction simulated: 1.0
    "map_time": 1e-9,               # s: ~0.3
    "prop1_time": 1e-9,             # s: ~0.2
    "mu_flat_over_h": 1e-12,        # spread of mu over h: ~1e-6
    "sigma_follows_rule": 0.0,      # |sigma - rule| = 0, and the op is "<"
    "certificate": -1.0,            # min_mu design: max(lmi eig, -Q eig) ~ -4e-5
    "K1_zero": -1.0,                # max|K1| / max(1, max|K0|) = 0
    "delay_stable": -1.0,           # rightmost root ~ -0.22 1/s
    "delay_decays": -1.0,           # rightmost root + sigma ~ -0.02 1/s
    "reduction_agrees": 1e-9,       # rad: 1e-6 .. 1e-4
    "separated": 1e-6,              # ratio ~3e-4
    "bound_holds": 1e-3,            # ratio 0.02 .. 0.3
    "ultimate_bound": 1e-6,         # ~1e-3
    "better": 0.5,                  # only the peak voltage (77 %) passes
}


def _generic():
    spec = importlib.util.spec_from_file_location("_experiments_all", HERE / "test_experiments_all.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def failing(tmp_path_factory):
    spec = get_spec("twin-delay-pi").with_params(
        t_final_s=6.0, intervals_s=[[2.0, 4.0], [4.5, 1e9]], sweep_T_rec_s=6.0, map_sigmas=[0.1, 0.2],
        map_hs_s=[0.01, 0.1], step_t_final_s=2.0)
    crit = {n: dataclasses.replace(c, threshold=TIGHT[n]) for n, c in spec.criteria.items()}
    spec = dataclasses.replace(spec, criteria=crit)
    rep = run_many([spec], cache_dir=tmp_path_factory.mktemp("cache"), workers=1)[0]
    assert rep.result.status == "ok", rep.result.error
    return rep.result


def test_tightened_criteria_fail_and_are_recorded_as_such(failing):
    assert set(TIGHT) == {v.criterion for v in failing.verdicts}
    failed = {v.criterion for v in failing.verdicts if not v.passed}
    assert failed == set(TIGHT)  # every criterion fails somewhere ("better" on all metrics but one controller)
    for v in failing.verdicts:
        assert v.threshold == TIGHT[v.criterion]
    keys = {f.key for f in failing.findings}
    for k in ("twin_delay.map_time_over", "twin_delay.design_time_over", "twin_delay.map_h_matters",
              "twin_delay.sigma_off_rule", "twin_delay.certificate_fails", "twin_delay.delay_margin_exceeded",
              "twin_delay.reduction_fails", "twin_delay.separation_fails", "twin_delay.bound_fails",
              "twin_delay.ultimate_fails", "twin_delay.run_cut_short", "twin_delay.compare_pi",
              "twin_delay.compare_comparable"):
        assert k in keys, k
    # no stability claim is made when no delay passed the stability criterion
    assert "twin_delay.delay_margin" not in keys
    assert failing.numbers["delayed_measurement.J"] > 0  # the numbers are kept when verdicts fail


def test_failed_verdicts_are_discussed_and_never_contradicted(failing):
    g = _generic()
    results = {failing.name: failing}
    g.test_every_failed_verdict_is_discussed(results)
    g.test_findings_agree_with_the_verdicts_they_name(results)
    g.test_numbers_quoted_in_findings_are_shown_numbers(results)
    for lang in ("es", "en"):
        g.test_qualitative_words_only_with_a_verdict_that_backs_them(results, lang)


@pytest.mark.parametrize("lang", ["es", "en"])
def test_failure_findings_name_a_next_step(failing, lang):
    from labsuite.report.catalog import load_catalog

    cat = load_catalog(lang)
    step = {"en": "Next step", "es": "Siguiente paso"}[lang]
    for f in failing.findings:
        if f.key.endswith(("_fails", "_over", "_exceeded", "_h_matters", "_off_rule", "_cut_short")):
            assert step in cat.text(f.key, f.params), f.key
