"""bench/sweep.py --quick: the target campaign, rates, Dask overhead and per-core rates, small."""

from __future__ import annotations

import shutil

import pytest

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


def test_sweep_quick_runs_every_part(run_quick):
    result = run_quick("sweep.py")
    assert result["target"]["completed"] == result["target"]["samples"] == 20
    assert set(result["rates"]) == {"c_1_worker", "c_2_worker", "numpy_1_worker"}
    assert all(r["samples_per_second"] > 0 for r in result["rates"].values())
    assert set(result["overhead"]["chunks"]) == {"5", "10"}
    per_core = result["per_core"]
    assert set(per_core) == {"thesis-3.5/rde_stable", "thesis-5.7/pdc"}
    for row in per_core.values():
        assert row["single_run_c_s"] > 0 and row["runs_per_s_per_core"] > 0
        assert row["ratio"] == row["runs_per_s_per_core"] * row["single_run_c_s"]
