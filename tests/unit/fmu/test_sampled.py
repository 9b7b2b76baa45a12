"""labsuite.fmu.sampled: the hand-written C FMUs' builder checks its input and writes honest descriptions."""

from __future__ import annotations

import pytest

from labsuite.errors import InputError
from labsuite.fmu.sampled import SampledVariable, build_sampled_fmu, c_array, c_double


def test_c_literals_round_trip():
    assert c_double(0.1) == "0.1" and float(c_double(1 / 3)) == 1 / 3
    assert c_double(float("inf")) == "INFINITY" and c_double(float("-inf")) == "(-INFINITY)"
    with pytest.raises(InputError, match="NaN"):
        c_double(float("nan"))
    assert c_array("int", "a", []) == "static const int a[1] = {0};\n"  # C has no empty arrays


def test_bad_variables_are_all_listed(tmp_path):
    bad = [SampledVariable("u", "input", "V", "an input", variability="discrete"),
           SampledVariable("u", "output", "V", "twice", depends_on=("nope",)),
           SampledVariable("p", "parameter", "s", "a parameter", variability="continuous")]
    with pytest.raises(InputError) as info:
        build_sampled_fmu(model_file="other.c", variables=bad, constants_c="", model_name="m", description="",
                          model_identifier="1x", fmi_version=4, out_path=tmp_path / "m.fmu")
    text = "\n".join(info.value.problems)
    for needle in ("'u': causality 'input' with variability 'discrete'", "'u': name used twice",
                   "depends on 'nope'", "'p': causality 'parameter'", "fmi_version = 4", "model_file = 'other.c'",
                   "model_identifier = '1x'"):
        assert needle in text, needle
