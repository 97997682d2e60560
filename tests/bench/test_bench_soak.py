"""bench/soak.py --quick: two controllers' float builds soaked on the host, one on the AVR."""

from __future__ import annotations

import shutil

import pytest

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")

STATEFUL, STATELESS = "thesis_appD_backstepping_sta", "thesis_appD_backstepping_true_velocity"


def test_soak_quick_steps_both_controllers_and_paints_the_avr_stack(run_quick):
    result = run_quick("soak.py")
    assert (result["steps"], result["values"], result["bound"]) == (100_000, "design", 1.0)
    host = result["host"]
    assert set(host) == {STATEFUL, STATELESS}
    for r in host.values():
        assert (r["steps"], r["finite"], r["first_nonfinite"]) == (100_000, True, None)
        assert 0 < r["max_output_norm"] < float("inf")
    assert set(host[STATEFUL]["block_norms"]) == {"sta"}
    assert host[STATEFUL]["max_state_norm"] == pytest.approx(host[STATEFUL]["block_norms"]["sta"])
    assert (host[STATELESS]["max_state_norm"], host[STATELESS]["block_norms"]) == (0.0, {})
    if result["avr_skipped"]:  # .ci/run installs avr-gcc and simavr
        assert result["avr"] == {} and "not installed" in result["avr_skipped"]
        return
    assert set(result["avr"]) == {STATEFUL}
    run = result["avr"][STATEFUL]
    assert (run["steps"], run["finite"]) == (100, True)
    avr = run["avr"]
    assert 0 < avr["step_stack_bytes"] < avr["stack_peak_bytes"]
    assert avr["data_bss_bytes"] + avr["stack_peak_bytes"] < avr["ram_bytes"] == 8192
    assert avr["manifest_stack"]["function"] == "step"
    assert 0 < avr["manifest_stack"]["frame"] <= avr["manifest_stack"]["frame_plus_deepest_callee"]
