"""bench/neuro_fuzzy.py --quick: the chapter 5 controller's functions and its closed loop."""

from __future__ import annotations

import shutil

import pytest

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


def test_neuro_fuzzy_quick_times_every_function_and_the_loop(run_quick):
    result = run_quick("neuro_fuzzy.py")
    assert set(result["rows"]) == {"control", "rhs_xhat", "rhs_W", "rhs_P1"}
    assert all(r["modelgen_ns"] > 0 and r["casadi_ns"] > 0 for r in result["rows"].values())
    assert result["step_rhs_ratio"] > 0 and result["met"] is None  # not judged
    assert result["closed_loop_c_s"] > 0
