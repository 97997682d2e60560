"""bench/codegen.py --quick: every model, function, floor, baked row and numpy batch."""

from __future__ import annotations

import shutil

import pytest

from modelgen.model.catalog import get_model, model_names

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


def _functions(name: str) -> list[str]:
    return ["rhs", "rhs_jac_x"] + (["rhs_jac_u"] if get_model(name).inputs else [])


def test_codegen_quick_writes_every_row(run_quick):
    result = run_quick("codegen.py")
    assert result["quick"] is True and result["build_s"] == {}  # no cold build
    expected = {f"{m}_{f}" for m in model_names() for f in _functions(m)}
    expected.add("auv_earth_4dof_full_riccati")
    fns = result["functions"]
    assert set(fns) == expected
    for name, row in fns.items():
        assert row["modelgen_ns"] > 0 and row["casadi_ns"] > 0, name
        assert len(row["modelgen_rounds_ns"]) == len(row["casadi_rounds_ns"]) > 1, name
        assert row["harness_floor_ns"] > 0 and row["libm_floor_ns"] > 0, name
        assert row["modelgen_ir"] is None  # no callgrind in a quick run
        has_p = (
            name != "auv_earth_4dof_full_riccati"
            and get_model(name.rsplit("_rhs", 1)[0]).parameters
        )
        assert ("baked" in row) == bool(has_p), name
    assert set(result["numpy"]) == {f"{m}_rhs" for m in model_names()}
    targets = result["targets"]
    assert {
        "c_time_vs_casadi<=1",
        "riccati_time_vs_casadi<=0.5",
        "fossen_6dof_rhs_time_vs_casadi<=0.3",
        "numpy_10k_vs_lambdify<=1",
    } <= set(targets)
    # three rounds judge nothing: a quick run never claims a target met
    assert all(t["met"] is None and t["detail"].startswith("not judged") for t in targets.values())
