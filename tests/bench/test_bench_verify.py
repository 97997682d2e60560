"""bench/verify.py --quick: the verify timing harness on a one-model build."""

from __future__ import annotations


def test_verify_quick_times_a_passing_run(run_quick):
    result = run_quick("verify.py")
    assert result["quick"] is True and result["exit_code"] == 0 and result["passed"] is True
    assert result["wall_s"] > 0 and "equivalence_s" in result["timing"]
