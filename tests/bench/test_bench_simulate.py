"""bench/simulate.py --quick: the build, the run in the C driver, the C step and their ratio."""

from __future__ import annotations

import shutil

import pytest

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


def test_simulate_quick_measures_the_run_against_the_c_step(run_quick):
    result = run_quick("simulate.py")
    assert result["quick"] is True and result["model"] == "remus100_6dof"
    assert result["steps"] == 100 and result["met"] is None
    for key in ("build_s", "run_s", "step_ns", "command_s"):
        assert result[key] > 0, key
    expected = result["run_s"] / (result["steps"] * 4 * result["step_ns"] * 1e-9)
    assert result["ratio"] == pytest.approx(expected, rel=1e-12)
    assert len(result["load_start"]) == len(result["load_end"]) == 3
