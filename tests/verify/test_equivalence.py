"""Function equivalence on hand-written implementations: a correct one passes, a wrong value,
a missing output or a function with nothing comparable fails (never a silent pass)."""

from __future__ import annotations

import sympy as sp

from modelgen.codegen.function import Argument, Output, SymbolicFunction
from modelgen.verify.equivalence import check_module

x0, x1 = sp.symbols("x0 x1", real=True)
FN = SymbolicFunction("f", (Argument.vector("x", (x0, x1), "input"),),
                      (Output("y", sp.ImmutableMatrix([x0 * x1, sp.sin(x0)]), doc="y"),
                       Output("z", sp.ImmutableMatrix([x0 + x1]), doc="z")), "test function")


def _check(tmp_path, body: str):
    path = tmp_path / "impl.py"
    path.write_text("import numpy as np\n\n\ndef f(x):\n" + body)
    (res,) = check_module(tmp_path, "impl", [FN], tmp_path / "work", compilers=(),
                          backends=("numpy",))
    return res


def test_a_correct_implementation_passes(tmp_path):
    res = _check(tmp_path, "    return np.array([x[0] * x[1], np.sin(x[0])]), "
                           "np.array([x[0] + x[1]])\n")
    assert res.passed and res.points > 0 and res.worst_error <= 1e-12


def test_a_wrong_value_fails_with_its_input(tmp_path):
    res = _check(tmp_path, "    return np.array([x[0] * x[1], np.sin(x[0]) * (1 + 1e-9)]), "
                           "np.array([x[0] + x[1]])\n")
    assert not res.passed and res.worst_error > 1e-12 and res.worst_output == "y"
    assert res.worst_input["x"]


def test_a_missing_output_fails(tmp_path):
    res = _check(tmp_path, "    return (np.array([x[0] * x[1], np.sin(x[0])]),)\n")
    assert not res.passed and "expected 2" in res.message


def test_nothing_compared_is_not_a_pass(tmp_path):
    t = sp.Symbol("t", real=True)
    never = 1 / (t - sp.UnevaluatedExpr(t))  # 1/0 at every point, kept unevaluated
    fn = SymbolicFunction("g", (Argument.vector("x", (t,), "input"),),
                          (Output("y", sp.ImmutableMatrix([never]), doc="y"),),
                          "undefined everywhere")
    path = tmp_path / "impl.py"
    path.write_text("import numpy as np\n\n\ndef g(x):\n    return np.array([np.nan])\n")
    (res,) = check_module(tmp_path, "impl", [fn], tmp_path / "work", compilers=(),
                          backends=("numpy",))
    assert not res.passed and res.points == 0
