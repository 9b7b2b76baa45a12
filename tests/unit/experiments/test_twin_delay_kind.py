"""The twin.delay_pi kind's verdict helpers and its report placement (fast: no FMU run)."""

from __future__ import annotations

import math

from labsuite.experiments.library.twin_delay import BETTER_LABELS, CRITERIA, METRIC_LABELS, _advantage, _better
from labsuite.experiments.registry import KINDS, get_spec, load_kinds
from labsuite.experiments.verdicts import Criterion, evaluate


def test_better_needs_a_margin_of_the_criterion():
    better = Criterion(name="better", **CRITERIA["better"])
    assert (better.op, better.threshold) == (">", 0.05)
    # exact: (2 - 1) / 2 and (1.04 - 1) / 1.04 in binary floating point are far from the 5 % threshold
    assert _advantage(1.0, 2.0) == 0.5 and _advantage(2.0, 1.0) == -0.5
    assert evaluate(better, _advantage(1.0, 2.0)) and not evaluate(better, _advantage(2.0, 1.0))
    assert not evaluate(better, _advantage(1.0, 1.04))  # 3.8 % of the larger: within the 5 % margin
    assert not evaluate(better, _advantage(1.04, 1.0))
    assert _advantage(0.0, 0.0) == 0.0
    assert math.isnan(_advantage(math.nan, 1.0)) and not evaluate(better, _advantage(math.nan, 1.0))
    assert _better(True, False, True) == "pi" and _better(False, True, True) == "lqg"
    assert _better(False, False, True) == "comparable" and _better(False, False, False) == "undetermined"
    assert set(BETTER_LABELS) == {"pi", "lqg", "comparable", "undetermined"}
    assert len(METRIC_LABELS) == 7


def test_thresholds_are_criteria_not_params():
    # the thresholds that were parameters before the verdict framework, with the same values
    spec = get_spec("twin-delay-pi")
    for name in ("map_flat_rel", "prop1_budget_s", "map_budget_s", "compare_rel", "reduction_atol_rad",
                 "separation_max"):
        assert name not in spec.params
    got = {n: (c.op, c.threshold) for n, c in spec.criteria.items()}
    assert got["mu_flat_over_h"] == ("<=", 0.01) and got["prop1_time"] == ("<=", 1.0)
    assert got["map_time"] == ("<=", 30.0) and got["better"] == (">", 0.05)
    assert got["reduction_agrees"] == ("<=", 1e-3) and got["separated"] == ("<=", 0.01)
    assert set(got) == set(CRITERIA)


def test_spec_is_registered_and_placed_in_its_chapter():
    from labsuite.report.render import CHAPTERS, chapter_of

    load_kinds()
    spec = get_spec("twin-delay-pi")
    assert spec.kind == "twin.delay_pi" and KINDS[spec.kind].uses_fmu
    assert chapter_of(spec.section) == "paper_on_guide"
    assert CHAPTERS.index("paper_on_guide") == CHAPTERS.index("paper") + 1
    assert chapter_of("paper 4 item 2") == "paper"  # the helicopter's chapter is unchanged
