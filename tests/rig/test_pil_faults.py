"""modelgen.rig.faults: the --faults SPEC of modelgen pil parses, or fails in one line."""

from __future__ import annotations

import pytest

from modelgen.errors import ModelgenError
from modelgen.rig.faults import parse_faults


def test_the_issue_example_parses_into_each_fault():
    f = parse_faults("drop=0.05,corrupt=0.01,stuck=depth@20,late=0.1@10,brownout=40")
    assert (f.drop, f.corrupt) == (0.05, 0.01)
    assert f.sensors == (("stuck", "depth", 20.0),)
    assert (f.late_s, f.late_from_s, f.brownout_s) == (0.1, 10.0, 40.0)
    assert f.as_dict()["spec"] == "drop=0.05,corrupt=0.01,stuck=depth@20,late=0.1@10,brownout=40"


def test_no_spec_is_no_fault():
    f = parse_faults(None)
    assert (f.drop, f.corrupt, f.sensors, f.late_from_s, f.brownout_s) == (0.0, 0.0, (), None, None)


@pytest.mark.parametrize(
    "spec, words",
    [
        ("drop", "KEY=VALUE"),
        ("drop=x", "number"),
        ("drop=1.5", "at most 1"),
        ("stuck=depth", "stuck=VALUE@T"),
        ("late=0.1@-3", "number >= 0"),
        ("melt=3", "unknown fault"),
        ("drop=0.1,drop=0.2", "twice"),
        ("brownout=nan", "number"),
    ],
)
def test_a_spec_that_does_not_parse_is_one_line(spec, words):
    with pytest.raises(ModelgenError) as err:
        parse_faults(spec)
    assert words in str(err.value) and "\n" not in str(err.value)
