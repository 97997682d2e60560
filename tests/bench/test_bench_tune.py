"""bench/tune.py --quick: the thesis-6.6 tuning run, small; its rates and held-out verdict."""

from __future__ import annotations

import shutil

import pytest

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


def test_tune_quick_runs_the_thesis_6_6_target(run_quick):
    r = run_quick("tune.py")
    assert (r["generations"], r["population"], r["samples"]) == (2, 8, 4)
    assert r["evaluations"] == 16 and r["runs"] == 16 * 4 + 3 * 4
    assert r["single_run_c_s"] > 0 and r["loops_per_s"] > 0
    assert r["ratio"] == r["loops_per_s"] * r["single_run_c_s"] / 2
    assert set(r["printed"]["fields"]) == {"kp_x", "kd_x", "kp_z", "kd_z"}
    assert r["beats_printed_heldout"] == (
        r["best"]["heldout"]["objective"] < r["printed"]["heldout"]["objective"]
    )
    assert (r["why_not"] is None) == r["beats_printed_heldout"]
