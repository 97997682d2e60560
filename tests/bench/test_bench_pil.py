"""bench/pil.py --quick: thesis-6.6 pd_2d for 2 simulated seconds on the simulated ATmega2560."""

from __future__ import annotations

import shutil

import pytest

pytestmark = pytest.mark.skipif(
    not all(shutil.which(t) for t in ("avr-gcc", "avr-nm", "pkg-config", "simavr")),
    reason="needs gcc-avr, simavr, libsimavr-dev (.ci/run installs them)",
)


def test_pil_quick_runs_the_case_and_reports_its_cost_side_by_side(run_quick):
    result = run_quick("pil.py")
    assert result["seconds"] == 2.0 and set(result["rows"]) == {"thesis-6.6:pd_2d"}
    row = result["rows"]["thesis-6.6:pd_2d"]
    assert row["samples"] == 101 and row["fits"] and row["pulse_mismatches"] == 0
    assert 0 < row["cycles_max"] <= row["deadline_cycles"] < row["period_cycles"]
    assert row["realtime_x_wall"] > 0 and row["realtime_x_cpu"] > 0
