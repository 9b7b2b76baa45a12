"""The twin.delay_pi kind's verdict helpers and its report placement (fast: no FMU run)."""

from __future__ import annotations

import math

from labsuite.experiments.library.twin_delay import BETTER_LABELS, METRIC_LABELS, _better
from labsuite.experiments.registry import KINDS, get_spec, load_kinds


def test_better_needs_a_margin_of_rel():
    assert _better(1.0, 2.0, 0.05) == "pi"
    assert _better(2.0, 1.0, 0.05) == "lqg"
    assert _better(1.0, 1.04, 0.05) == "comparable"  # 3.8 % of the larger: within the 5 % margin
    assert _better(0.0, 0.0, 0.05) == "comparable"
    assert _better(math.nan, 1.0, 0.05) == "undetermined"
    assert set(BETTER_LABELS) == {"pi", "lqg", "comparable", "undetermined"}
    assert len(METRIC_LABELS) == 7


def test_spec_is_registered_and_placed_in_its_chapter():
    from labsuite.report.render import CHAPTERS, chapter_of

    load_kinds()
    spec = get_spec("twin-delay-pi")
    assert spec.kind == "twin.delay_pi" and KINDS[spec.kind].uses_fmu
    assert chapter_of(spec.section) == "paper_on_guide"
    assert CHAPTERS.index("paper_on_guide") == CHAPTERS.index("paper") + 1
    assert chapter_of("paper 4 item 2") == "paper"  # the helicopter's chapter is unchanged
