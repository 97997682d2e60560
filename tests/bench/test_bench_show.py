"""bench/show.py --quick: show and show --matrices timed side by side on one small model."""

from __future__ import annotations


def test_show_quick_times_both_ways(run_quick):
    result = run_quick("show.py")
    assert result["quick"] is True and result["repeat"] == 1
    (row,) = result["models"]
    assert row["model"] == "auv_lateral_2dof"
    assert row["show_s"] > 0 and row["matrices_s"] > 0
    assert row["ratio"] == row["show_s"] / row["matrices_s"]
