"""The benchmarks judge their targets by the rules they document (their --quick runs are in
tests/bench/).

Nothing here checks a speed (the machines are shared): the benchmark's own run does that.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _bench_module():
    spec = importlib.util.spec_from_file_location("bench_codegen", ROOT / "bench" / "codegen.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _row(bench, mg, cs, mg_ir=None, cs_ir=None):
    return bench._row(mg, cs, mg_ir, cs_ir, 10)


def test_targets_follow_the_documented_rules():
    bench = _bench_module()
    steady = [10.0, 10.1, 9.9, 10.0, 10.2, 10.0, 9.8]
    slower = [t * 1.2 for t in steady]  # slower in every round: significant
    noisy = [10.3, 9.6, 10.4, 9.9, 10.2, 9.7, 10.1]  # median ratio above 1, rounds disagree
    result = {
        "functions": {
            "a_rhs": _row(bench, slower, steady, 120, 100),
            "b_rhs": _row(bench, noisy, steady, 90, 100),
            "c_rhs": _row(bench, steady, slower, 80, 100),
            bench.RICCATI: _row(bench, [t * 0.45 for t in steady], steady, 45, 100),
        },
        "numpy": {"a_rhs": {"batch_ratio": 0.9}, "b_rhs": {"batch_ratio": 1.1}},
        "build_s": {"catalog_cold_total": 31.0, "catalog_no_change_rebuild": 1.0},
    }
    t = bench.targets(result)
    assert result["functions"]["a_rhs"]["p_slower"] < bench.ALPHA
    assert t["c_time_vs_casadi<=1"]["met"] is False
    assert "a_rhs" in t["c_time_vs_casadi<=1"]["detail"].split(";")[0]
    assert "b_rhs" not in t["c_time_vs_casadi<=1"]["detail"].split(";")[0]
    # without its status check a_rhs is as fast as CasADi's: the check's own verdict says so
    nocheck = "ours:c_time_vs_casadi<=1_without_status_check"
    assert t[nocheck]["met"] is False and "a_rhs" in t[nocheck]["detail"]
    result["functions"]["a_rhs"].update(bench._nocheck_fields(steady, 95, steady))
    t = bench.targets(result)
    assert t["c_time_vs_casadi<=1"]["met"] is False and t[nocheck]["met"] is True
    ir = t["ours:c_ir_vs_casadi<=1"]
    assert ir["met"] is False and "a_rhs" in ir["detail"]
    assert t["riccati_time_vs_casadi<=0.5"]["met"] is True
    assert t["riccati_ir_vs_casadi<=0.5"]["met"] is True
    assert t["numpy_10k_vs_lambdify<=1"]["met"] is False
    # the C rows' rule: a numpy batch above 1 but not significantly so is not slower
    result["numpy"]["b_rhs"]["batch_p_slower"] = 0.3
    assert bench.targets(result)["numpy_10k_vs_lambdify<=1"]["met"] is True
    result["numpy"]["b_rhs"]["batch_p_slower"] = 0.01
    assert t["catalog_build<15s"]["met"] is False and t["no_change_rebuild<3s"]["met"] is True
    # geometric mean of 1.2, ~1, 1/1.2 and 0.45: below 1, above 0.65
    gm = t["c_time_geometric_mean<=0.65"]
    assert gm["met"] is False and gm["detail"].endswith("over 4 functions")
    result["functions"]["fossen_6dof_rhs"] = _row(bench, [t * 0.25 for t in steady], steady)
    t = bench.targets(result)
    assert t["fossen_6dof_rhs_time_vs_casadi<=0.3"]["met"] is True
    result["functions"]["fossen_6dof_rhs"] = _row(bench, [t * 0.4 for t in steady], steady)
    t = bench.targets(result)
    assert t["fossen_6dof_rhs_time_vs_casadi<=0.3"]["met"] is False
    result["functions"][bench.RICCATI] = _row(bench, [t * 0.55 for t in steady], steady, 55, 100)
    t = bench.targets(result)
    assert t["riccati_time_vs_casadi<=0.5"]["met"] is False
    assert t["riccati_ir_vs_casadi<=0.5"]["met"] is False


def test_libm_floor_is_the_calls_of_the_function_alone():
    import sympy as sp

    from modelgen.codegen import Argument, Output, SymbolicFunction

    bench = _bench_module()
    a, b = sp.symbols("a b", real=True)
    fn = SymbolicFunction(
        "f",
        (Argument.vector("x", (a, b)),),
        (Output("o", sp.Matrix([a * sp.sin(b) + sp.exp(a) * b, b**2])),),
    )
    floor = bench.libm_floor_function(fn)
    (expr,) = floor.outputs[0].flat
    assert expr == sp.sin(b) + sp.exp(a)  # the calls, none of the arithmetic around them
    assert (
        bench.libm_floor_function(
            SymbolicFunction(
                "g", (Argument.vector("x", (a, b)),), (Output("o", sp.Matrix([a * b])),)
            )
        )
        is None
    )
    # a call whose argument is an intermediate defined through an earlier one
    from modelgen.codegen import build_program
    from modelgen.codegen.function import INTERMEDIATE_PREFIX

    i1, i2 = sp.symbols(f"{INTERMEDIATE_PREFIX}i1 {INTERMEDIATE_PREFIX}i2", real=True)
    chained = SymbolicFunction(
        "h",
        (Argument.vector("x", (a, b)),),
        (Output("o", sp.Matrix([sp.cos(i2) * a])),),
        intermediates=((i1, a * b), (i2, i1 + 1)),
    )
    floor = bench.libm_floor_function(chained)
    build_program(floor)  # every symbol defined
    (value,) = floor.evaluate({"x": [0.3, 2.0]}, dps=20).values()
    assert abs(float(value[0]) - float(sp.cos(sp.Float(0.3) * 2 + 1))) < 1e-15


def test_avr_bench_counts_are_exact_and_outputs_agree(tmp_path):
    """bench/avr.py on one small function, twice: the simulator's cycle counts are the same in
    both runs, and the ATmega2560's float results agree with the double reference to 1e-5."""
    if not all(shutil.which(t) for t in ("avr-gcc", "pkg-config", "simavr")):
        pytest.skip("needs gcc-avr, simavr, libsimavr-dev (.ci/run installs them)")
    rows = []
    for k in range(2):
        out = tmp_path / f"avr{k}.json"
        subprocess.run([sys.executable, str(ROOT / "bench" / "avr.py"), "--models",
                        "auv_lateral_2dof", "--functions", "rhs", "--controllers",
                        "--no-firmware", "--json", str(out)], check=True, capture_output=True,
                       text=True)  # fmt: skip
        rows.append(json.loads(out.read_text())["rows"])
    (row,) = rows[0].values()
    assert rows[0] == rows[1]
    assert row["cycles"] > 100 and row["status"] == 0
    assert row["rel_err_vs_double"] <= 1e-5


def test_avr_budgets_follow_the_issue():
    spec = importlib.util.spec_from_file_location("bench_avr", ROOT / "bench" / "avr.py")
    avr = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(avr)
    firmware, neuro_fuzzy, backstepping = avr.LATERAL
    rows = {backstepping: {"cycles": 90_000}, neuro_fuzzy: {"cycles": 80_000},
            firmware: {"cycles": 80_001},
            "other_step_rk4": {"cycles": 150_000},
            f"{avr.RICCATI[0]}_rhs_P": {"cycles": 26_107}}  # fmt: skip
    b = avr.budgets(rows)
    assert firmware == "thesis_6_6_pd_step"  # section 6.6: the controller the thesis ran
    assert b["every_rk4_step<=160000"]["met"] is True
    assert b[f"{backstepping}<=80000"]["met"] is False
    assert b[f"{neuro_fuzzy}<=80000"]["met"] is True
    assert b[f"{firmware}<=80000"]["met"] is False  # the firmware step is no RK4 step
    assert b["ch3_riccati_rhs<=26107"]["met"] is True
    rows["other_step_rk4"]["cycles"] = 160_001
    assert avr.budgets(rows)["every_rk4_step<=160000"]["met"] is False
