"""The tuning problem as the user states it: ranges, expressions, the robust set, the rules
that judge a candidate."""

import math

import pytest

from modelgen.errors import ModelgenError
from modelgen.tune.problem import (
    parse_constraint,
    parse_expression,
    parse_range,
    parse_robust,
)


def test_a_range_names_a_field_or_an_entry_and_its_scale():
    r = parse_range("W0[0,1]=0.5:4,log")
    assert (r.field, r.index, r.lo, r.hi, r.log, r.name) == (
        "W0",
        (0, 1),
        0.5,
        4.0,
        True,
        "W0[0,1]",
    )
    assert r.from_unit(r.to_unit(2.0)) == pytest.approx(2.0)
    assert r.from_unit(0.5) == pytest.approx(math.sqrt(0.5 * 4))  # the geometric middle
    assert parse_range("kp_x = -1:1").from_unit(0.75) == pytest.approx(0.5)


@pytest.mark.parametrize("text, message", [
    ("kp=2:1", "below HI"), ("kp=1:1", "below HI"), ("kp=0:1,log", "LO > 0"),
    ("kp=a:1", "not a number"), ("kp=1:inf", "not finite"), ("kp", "expected FIELD"),
])  # fmt: skip
def test_a_bad_range_is_refused(text, message):
    with pytest.raises(ModelgenError, match=message):
        parse_range(text)


def test_an_objective_is_a_weighted_sum_of_metrics():
    e = parse_expression("iae + 0.01*control_energy - by_state.z.rms_error/2")
    assert e.names == ("iae", "control_energy", "by_state.z.rms_error")
    assert e({"iae": 1.0, "control_energy": 100.0, "by_state.z.rms_error": 4.0}) == 0.0
    for bad in ("iae**2", "abs(iae)", "iae +", "3"):
        with pytest.raises(ModelgenError):
            parse_expression(bad)


def test_a_constraint_and_the_robust_set():
    c = parse_constraint("settling_time_s<=2")
    assert (c.expr.names, c.limit) == (("settling_time_s",), 2.0)
    assert parse_robust("samples=64,quantile=0.9") == (64, 0.9)
    assert parse_robust(None) == (1, 1.0)
    for bad in ("samples=0,quantile=0.5", "samples=4,quantile=0", "samples=4", "n=4,q=1"):
        with pytest.raises(ModelgenError):
            parse_robust(bad)


def test_an_infeasible_sample_counts_as_inf_and_ranks_last(toy_spec):
    from modelgen.tune.optimise import _fitness, score

    spec = toy_spec(samples=4, quantile=0.5, constraints=(parse_constraint("iae<=1"),))
    ok = {"status": "ok", "skipped": "", "mse": 0.1, "control_energy": 1.0, "iae": 0.5}
    rows = [ok, ok, ok, {"status": "integration_failed", "skipped": "", "mse": math.nan}]
    s = score(spec, rows)
    assert s["infeasible"] == 1 and s["feasible"]
    assert s["objective"] == pytest.approx(12 * 0.1 + 0.1)
    # a quantile reaching into the infeasible samples is inf
    bad = score(spec, rows[:1] + rows[3:] * 3)
    assert bad["objective"] == math.inf and not bad["feasible"]
    # a broken constraint: infeasible, ranked after every feasible candidate
    broken = score(spec, [dict(ok, iae=3.0)] * 4)
    assert not broken["feasible"] and broken["excess"] == pytest.approx(2.0)
    assert broken["violations"] == 4
    worse = score(spec, [dict(ok, iae=3.0, mse=1.0)] * 4)
    f = _fitness([s, bad, worse, broken])
    assert f[0] < f[3] < f[2] < f[1]  # the objective breaks the tie of equal violations
    # candidates whose every sample stops: the one whose runs get further ranks first
    stops = [{"status": "integration_failed", "skipped": "", "mse": math.nan, "t_end": t}
             for t in (1.0, 5.0)]  # fmt: skip
    early, late = score(spec, [stops[0]] * 4), score(spec, [stops[1]] * 4)
    assert _fitness([early, late])[1] < _fitness([early, late])[0]


def test_a_candidate_is_the_case_with_its_entries_replaced(toy_spec):
    from modelgen.tune.evaluate import context
    from modelgen.tune.problem import check_ranges, with_fields

    spec = toy_spec()
    sc = context(spec).campaign.scenario
    assert check_ranges(sc.case("pd").fields, spec.ranges, "pd") == [1.0, 1.0]
    tuned = with_fields(sc, "pd", spec.ranges, (2.0, 3.0)).case("pd").fields
    assert (tuned["kp"], tuned["kd"], tuned["tau"]) == (2.0, 3.0, 0.05)
    fields = {"W0": [[1.0, 2.0], [3.0, 4.0]], "flag": "on", "lam": [1.0, 2.0]}
    with pytest.raises(ModelgenError, match="no field"):
        check_ranges(fields, (parse_range("nope=0:1"),), "c")
    with pytest.raises(ModelgenError, match="not numeric"):
        check_ranges(fields, (parse_range("flag=0:1"),), "c")
    with pytest.raises(ModelgenError, match="give 2 0-based indices"):
        check_ranges(fields, (parse_range("W0=0:1"),), "c")
    with pytest.raises(ModelgenError, match="outside"):
        check_ranges(fields, (parse_range("lam[1]=3:4"),), "c")
    assert check_ranges(fields, (parse_range("W0[1,0]=0:5"),), "c") == [3.0]


def test_a_diverging_candidate_is_infeasible_not_a_crash(toy_spec):
    from modelgen.tune.evaluate import evaluate
    from modelgen.tune.optimise import score

    spec = toy_spec(ranges=("kp=0.1:1e7,log", "kd=0.1:30,log"))
    rows = evaluate(spec, (1e6, 1.0), 0, 1)  # RK4 at 2 ms cannot hold a 1e6 gain
    assert rows[0]["status"] != "ok"
    s = score(spec, rows)
    assert (s["infeasible"], s["feasible"], s["objective"]) == (1, False, math.inf)
    # a start that diverges can still be tuned: its run names its metrics (NaN)
    from modelgen.tune.optimise import check_metrics

    check_metrics(spec, rows)
    with pytest.raises(ModelgenError, match="unknown metric 'nope'"):
        check_metrics(toy_spec(objective="nope"), rows)
