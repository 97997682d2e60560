"""bench/codegen.py --quick: every model, function, floor, baked row, numpy batch and the
SymForce column."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import sympy as sp

from modelgen.codegen.function import Argument, Output, SymbolicFunction
from modelgen.model.catalog import get_model, model_names

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


def _functions(name: str) -> list[str]:
    return ["rhs", "rhs_jac_x"] + (["rhs_jac_u"] if get_model(name).inputs else [])


def test_codegen_quick_writes_every_row(run_quick):
    result = run_quick("codegen.py", "--no-symforce")  # the SymForce column: the tests below
    assert result["quick"] is True and result["build_s"] == {}  # no cold build
    assert result["symforce"]["reason"] == "--no-symforce"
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


BENCH = Path(__file__).resolve().parents[2] / "bench"


def test_codegen_quick_times_symforce_in_the_same_rounds(run_quick):
    """SymForce's column on one model's rows and the Riccati RHS (the test extra installs
    SymForce, .ci/run Eigen: without them this fails with the column's one-line reason)."""
    result = run_quick("codegen.py", "--models", "auv_lateral_2dof", "--no-baked")
    assert result["symforce"]["available"], result["symforce"]["reason"]
    fns = result["functions"]
    assert set(fns) == {f"auv_lateral_2dof_{f}" for f in _functions("auv_lateral_2dof")} | {
        "auv_earth_4dof_full_riccati"
    }
    for name, row in fns.items():
        assert "symforce_cannot" not in row, (name, row.get("symforce_cannot"))
        assert len(row["symforce_rounds_ns"]) == len(row["modelgen_rounds_ns"]) > 1, name
        assert row["symforce_ns"] > 0 and row["symforce_ir"] is None, name
        assert row["symforce_floor_ratio"] > 0, name
    targets = result["targets"]
    for key in ("c_time_vs_symforce<=1", "c_time_geometric_mean_vs_symforce<=0.8"):
        assert targets[key]["met"] is None and targets[key]["detail"].startswith("not judged")


#: bench/codegen.py's SymForce column with symforce unimportable (as on a machine without the
#: bench extra): what the run records, prints and judges.
WITHOUT_SYMFORCE = f"""
import sys
sys.modules["symforce"] = None  # import symforce now raises ImportError
sys.path.insert(0, {str(BENCH)!r})
import codegen
peer = codegen._symforce_peer(False)
result = {{"symforce": peer, "functions": {{}}}}
codegen._print_symforce(result)
for key, t in codegen._symforce_targets(result).items():
    assert t["met"] is None and peer["reason"] in t["detail"], (key, t)
"""


def test_without_symforce_the_column_says_so_in_one_line():
    proc = subprocess.run([sys.executable, "-c", WITHOUT_SYMFORCE], capture_output=True,
                          text=True, check=True)  # fmt: skip
    assert proc.stdout.splitlines() == [
        "SymForce column not run: symforce is not installed (pip install 'modelgen[bench]')"
    ]


def _bench_codegen():
    spec = importlib.util.spec_from_file_location("bench_codegen", BENCH / "codegen.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_a_function_symforce_cannot_express_is_named_with_why():
    """SymForce's C++ printer has no Riemann zeta: the row says so and the target names it."""
    bench = _bench_codegen()
    x = sp.symbols("x0:2", real=True)
    fn = SymbolicFunction("zeta_rhs", (Argument.vector("x", x),),
                          (Output("out", sp.Matrix([sp.zeta(x[0]) + x[1]])),))  # fmt: skip
    cases: dict = {}
    notes: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        bench._add_symforce(cases, notes, Path(tmp), fn, "zeta_rhs", [("x", [2.5, 0.1])], 1)
    assert cases == {} and "zeta" in notes["symforce_cannot"]
    result = {"symforce": {"available": True}, "functions": {"zeta_rhs": notes}}
    met = bench._symforce_targets(result)["c_time_vs_symforce<=1"]
    assert met["met"] is False and "zeta_rhs (" in met["detail"]
