"""bench/avr.py --quick: a few exact cycle counts on the simulated ATmega2560."""

from __future__ import annotations

import shutil

import pytest

pytestmark = pytest.mark.skipif(
    not all(shutil.which(t) for t in ("avr-gcc", "pkg-config", "simavr")),
    reason="needs gcc-avr, simavr, libsimavr-dev (.ci/run installs them)",
)


def test_avr_quick_counts_its_rows_and_the_firmware_step(run_quick):
    result = run_quick("avr.py")
    rows = result["rows"]
    assert set(rows) == {"auv_lateral_2dof_rhs", "thesis_3_5_rde_stable_rhs_P",
                         "thesis_3_5_rde_stable_step_euler", "thesis_3_5_rde_stable_step_rk4",
                         "thesis_6_6_pd_step", "thesis_6_6_pd_step_implicit_sigmoid",
                         "thesis_6_6_pd_step_implicit_sign"}  # fmt: skip
    for name, row in rows.items():
        assert row["status"] == 0 and row["cycles"] > 100, name
        assert row["rel_err_vs_double"] <= 1e-5, name
    assert {"every_rk4_step<=160000", "thesis_6_6_pd_step<=80000",
            "ch3_riccati_rhs<=26107"} <= set(result["budgets"])  # fmt: skip
    # the implicit STA rows against issue 30's 40,000-cycle target; the closed-form sign update
    # has no sub-steps and one square root per channel, so it is cheaper than the RK4 step
    assert {"thesis_6_6_pd_step_implicit_sign<=40000",
            "thesis_6_6_pd_step_implicit_sigmoid<=40000"} <= set(result["budgets"])  # fmt: skip
    assert rows["thesis_6_6_pd_step_implicit_sign"]["cycles"] < rows["thesis_6_6_pd_step"]["cycles"]
    assert set(result["step_floors"]) == {"thesis_3_5_rde_stable_step_rk4"}
    assert all(v > 0 for k, v in result["op_cycles"].items() if k != "fabsf")


def test_avr_quick_fastmath_counts_each_function_and_matches_the_host_bits(run_quick):
    from modelgen.codegen.fastmath import FUNCTIONS

    rows = run_quick("avr.py", "--fastmath-only")["fastmath"]
    assert set(rows) == {f.name for f in FUNCTIONS}
    for name, r in rows.items():
        assert len(r["cycles"]) == len(r["avr_libc"]) == 1, name
        assert r["cycles"][0] > 50 and r["avr_libc"][0] > 50, name
        assert r["avr_equals_host"], name
        # the verdict is the comparison it names (not a speed assertion: it is printed)
        assert r["met"] is None or r["met"] == (r["max"] <= r["target"]), name


def test_avr_quick_fast_math_counts_the_function_both_ways_and_the_certified_build_is_cheaper(
    run_quick,
):
    rows = run_quick("avr.py", "--fast-math", "1e-5")["rows"]
    libm, fast = rows["auv_earth_4dof_rhs_jac_u"], rows["auv_earth_4dof_rhs_jac_u_fast_math_1e-05"]
    assert set(rows) == {"auv_earth_4dof_rhs_jac_u", "auv_earth_4dof_rhs_jac_u_fast_math_1e-05"}
    assert libm["status"] == 0 and fast["status"] == 0
    # its sin and cos calls are the certified ones, each cheaper than avr-libc's (the table)
    assert fast["cycles"] < libm["cycles"]
    assert fast["rel_err_vs_double"] <= 1e-5
