"""bench/experiment.py --quick: the single run, the overhead ratio, a batch and a campaign."""

from __future__ import annotations

import shutil

import pytest

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


def test_experiment_quick_measures_every_part(run_quick):
    result = run_quick("experiment.py")
    assert result["single"]["samples"] == 3001 and result["single"]["c_s"] > 0
    assert result["overhead"]["ratio"] > 0 and result["overhead"]["samples"] == 3001
    assert result["batch"]["runs"] == 8 and result["batch"]["runs_per_second"] > 0
    c = result["campaign"]
    assert c["completed"] == c["samples"] == 20 and c["status"] == {"ok": 20}
    assert "sampled-data experiment" in c["backend"]
