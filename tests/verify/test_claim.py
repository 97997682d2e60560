"""The settling-time claim verdict: every outcome is reachable, and a claim with nothing to be
read on is reported as not checked (a failed check), never passed silently."""

from __future__ import annotations

import numpy as np

from modelgen.controllers.neuro_fuzzy import NEVER_CONVERGED, NeuroFuzzyController
from modelgen.controllers.registry import case_kinds
from modelgen.verify.claims import never_metrics
from modelgen.verify.runner import ABOUT_FACTOR, claim_verdict
from modelgen.verify.simulate import NEVER_SETTLED, state_settling, tracking_metrics

FAST = {"text": "A needs about 2 s", "cases": ["fast"], "about_s": 2.0, "more_than_s": None}
SLOW = {"text": "B needs more than 7 s", "cases": ["slow"], "about_s": None, "more_than_s": 7.0}
CLAIMS = {"states": ["p", "q"], "settling": [FAST, SLOW]}
KEY = "settling_time_claim_states_s"


def _metrics(fast, slow):
    return {"fast": {KEY: fast, "final_error": 0.1}, "slow": {KEY: slow, "final_error": 0.2}}


def _holds(v):
    return [p["holds"] for p in v["parts"]]


def test_both_parts_hold():
    v = claim_verdict(CLAIMS, _metrics(1.9, 8.0))
    assert v["overall"] == "CONFIRMED" and v["established"] and _holds(v) == [True, True]


def test_about_is_read_with_the_documented_factor():
    assert claim_verdict(CLAIMS, _metrics(2.0 * ABOUT_FACTOR, None))["overall"] == "CONFIRMED"
    v = claim_verdict(CLAIMS, _metrics(2.0 * ABOUT_FACTOR * 1.01, None))
    assert _holds(v) == [False, True] and v["overall"].startswith("NOT CONFIRMED")


def test_one_part_fails():
    v = claim_verdict(CLAIMS, _metrics(1.0, 3.0))
    assert _holds(v) == [True, False]
    assert v["overall"].startswith("NOT CONFIRMED (holds: A needs about 2 s; does not hold: B")


def test_both_parts_fail():
    v = claim_verdict(CLAIMS, _metrics(None, 3.0))
    assert v["overall"] == "REFUTED" and v["established"]


def test_a_part_whose_case_was_not_simulated_is_not_checked():
    v = claim_verdict(CLAIMS, {"slow": {KEY: 8.0, "final_error": 0.2}}, {"fast": "LMIs infeasible"})
    assert not v["established"] and v["overall"].startswith("NOT CHECKED")
    assert "LMIs infeasible" in v["verdict"] and _holds(v) == [None, True]


def test_every_case_of_a_part_must_agree():
    claims = {"states": None, "settling": [{**SLOW, "cases": ["fast", "slow"]}]}
    metrics = {"fast": {"settling_time_s": 3.0}, "slow": {"settling_time_s": 9.0}}
    assert _holds(claim_verdict(claims, metrics)) == [False]


def test_a_time_that_never_came_is_read_as_infinite_not_as_missing():
    # a per-state settling time or an STA convergence time of None means "not within the
    # horizon": a "below" reading of it is refuted, not left unchecked
    claims = {"metric": [{"text": "x settles in about 5 s", "cases": ["nf"],
                          "metric": "by_state.x.settling_time_s", "below": 6.25, "above": None},
                         {"text": "the STA converges", "cases": ["nf"],
                          "metric": "sta_t_converged_max", "below": 0.0125, "above": None}]}
    metrics = {"nf": {"by_state": {"x": {"settling_time_s": None}}, "sta_t_converged_max": None}}
    v = claim_verdict(claims, metrics)
    assert v["overall"] == "REFUTED"
    # an absent metric is still not checked
    v = claim_verdict(claims, {"nf": {"by_state": {"x": {}}}})
    assert v["overall"].startswith("NOT CHECKED")


def test_a_never_time_in_a_per_channel_table_is_read_as_infinite_too():
    claims = {"metric": [{"text": "the x estimate converges", "cases": ["nf"],
                          "metric": "sta.t_converged.x", "below": 0.0125, "above": None}]}
    v = claim_verdict(claims, {"nf": {"sta": {"t_converged": {"x": None}}}})
    assert v["overall"] == "REFUTED" and "sta.t_converged.x = never" in v["verdict"]
    # a None of a metric that is not a time is missing, not infinite
    claims["metric"][0]["metric"] = "sta.chattering_rms.x"
    v = claim_verdict(claims, {"nf": {"sta": {"chattering_rms": {"x": None}}}})
    assert v["overall"].startswith("NOT CHECKED")


def test_the_never_settled_declaration_names_what_the_settling_metrics_record():
    t = np.linspace(0.0, 1.0, 11)
    err = np.ones((11, 2))  # never settles
    recorded = {**tracking_metrics(t, err, np.zeros((11, 1)), np.zeros(0), 0.02, [0]),
                **state_settling(t, err[:, 0], np.zeros(11), 0.02)}
    assert set(NEVER_SETTLED) <= set(recorded)
    assert all(recorded[k] is None for k in NEVER_SETTLED)
    assert never_metrics() >= set(NEVER_SETTLED) | set(NEVER_CONVERGED)


def test_never_metrics_are_the_kinds_declarations_gathered_from_the_registry():
    # the verifier names no kind: each kind declares its own "never" times on the protocol
    assert NeuroFuzzyController.never_metrics == NEVER_CONVERGED
    declared = {m for cls in case_kinds().values() for m in cls.never_metrics}
    assert never_metrics() == set(NEVER_SETTLED) | declared


def test_the_band_and_states_phrase_goes_with_settling_claims_only():
    settling = claim_verdict(CLAIMS, _metrics(1.9, 8.0))["verdict"]
    assert "on p, q, 2 % band" in settling
    metric_only = {"states": ["x", "z"], "metric": [
        {"text": "x is near zero", "cases": ["fast"], "metric": "peak_error_x_late", "below": 0.1,
         "above": None}]}  # fmt: skip
    fast = {"peak_error_x_late": 0.05, "final_error": 0.1,
            "settling_claim_states_by_band_s": {"2%": None, "5%": 1.0}}  # fmt: skip
    v = claim_verdict(metric_only, {"fast": fast})
    assert v["overall"] == "CONFIRMED"
    assert "band" not in v["verdict"] and "on x, z" not in v["verdict"]
    assert "final ||Delta||: fast 0.1" in v["verdict"]
