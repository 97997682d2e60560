"""bench/loop.py --quick: the overhead ratios, the CasADi peer and the Python-driven run."""

from __future__ import annotations

import shutil

import pytest

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")

CASES = {"thesis-3.5/rde_stable", "thesis-5.7/neuro_fuzzy_corrected"}


def test_loop_quick_measures_every_ratio(run_quick):
    result = run_quick("loop.py")
    assert result["quick"] is True and set(result["cases"]) == CASES
    for row in result["cases"].values():
        assert row["steps"] == 200 and 0 < row["sampled_steps"] <= row["steps"]
        for key, target in (("overhead_rk4", "<= 1.3"), ("overhead_sampled", "<= 1.3"),
                            ("peer", "<= 1.0")):  # fmt: skip
            r = row[key]
            assert r["ratio"] > 0 and r["target"] == target and r["met"] is None, key
            assert r["modelgen_ms"] > 0 and r["against_ms"] > 0
        rounds = row["rounds_ns"]
        assert {"rk4", "step", "sampled", "rk4_rows", "casadi"} <= set(rounds)
        assert all(len(v) == 3 and min(v) > 0 for v in rounds.values())
    py = result["python"]
    assert py["case"] == "thesis-5.7/neuro_fuzzy_corrected" and py["steps"] == 200
    assert py["python_s"] > 0 and py["c_s"] > 0 and py["speedup"] > 0 and py["met"] is None
    assert len(result["load_start"]) == len(result["load_end"]) == 3
