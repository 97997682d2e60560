"""The settling-time claim verdict: every outcome is reachable, and a claim with nothing to be
read on is reported as not checked (a failed check), never passed silently."""

from __future__ import annotations

from modelgen.verify.runner import ABOUT_FACTOR, claim_verdict

CLAIMS = {"rde_settling_s": 2.0, "lmi_settling_s": 7.0, "states": ["p", "q"]}
KEY = "settling_time_claim_states_s"


def _ctrl(rde, lmi):
    return {"rde_stable": {KEY: rde, "final_error": 0.1},
            "lmi_pdc": {KEY: lmi, "final_error": 0.2}}


def test_both_halves_hold():
    v = claim_verdict(CLAIMS, _ctrl(1.9, 8.0))
    assert v["overall"] == "CONFIRMED" and v["established"]


def test_about_is_read_with_the_documented_factor():
    assert claim_verdict(CLAIMS, _ctrl(2.0 * ABOUT_FACTOR, None))["overall"] == "CONFIRMED"
    v = claim_verdict(CLAIMS, _ctrl(2.0 * ABOUT_FACTOR * 1.01, None))
    assert v["overall"].startswith("NOT CONFIRMED (the LMI half holds")


def test_one_half_fails():
    assert claim_verdict(CLAIMS, _ctrl(1.0, 3.0))["overall"].startswith(
        "NOT CONFIRMED (the RDE half holds")


def test_both_halves_fail():
    v = claim_verdict(CLAIMS, _ctrl(None, 3.0))
    assert v["overall"] == "REFUTED" and v["established"]


def test_a_claimed_half_without_a_controller_is_not_checked():
    v = claim_verdict(CLAIMS, {"lmi_pdc": {KEY: 8.0, "final_error": 0.2}})
    assert not v["established"] and v["overall"].startswith("NOT CHECKED")
    assert "RDE" in v["overall"]
    v = claim_verdict(CLAIMS, {"rde_stable": {KEY: 1.0, "final_error": 0.2}})
    assert not v["established"] and "LMI" in v["overall"]
