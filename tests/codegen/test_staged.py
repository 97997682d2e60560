"""The staged controller step: stage invariants once a step, the same derivatives per stage."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from modelgen.codegen.backends.c import CConfig
from modelgen.codegen.controllers import build_targets, controller_functions, controller_structure
from modelgen.codegen.integrators import tableau
from modelgen.codegen.program import build_program
from modelgen.codegen.render import _staged, _stateful_context, render_controller
from modelgen.codegen.staged import INVARIANTS_ARG, staged_step

MODULE = "thesis_3_5_rde_stable"


@pytest.fixture(scope="module")
def case():
    recipe = build_targets()[MODULE]
    ctrl = controller_structure(recipe)
    functions = controller_functions(recipe)
    return ctrl, functions, _stateful_context(ctrl, tableau("rk4"), "")


def _run(program, values: dict) -> dict:
    """Evaluate a straight-line program in double: its stores by (output, index)."""
    env = {k: sp.Float(v, 17) for k, v in values.items()}
    for a in program.assignments:
        env[a.symbol] = a.expr.xreplace(env).evalf(17)
    return {(s.output, s.index): float(sp.sympify(s.expr).xreplace(env).evalf(17))
            for s in program.stores}  # fmt: skip


def test_invariants_read_no_state_block_and_the_stages_give_every_derivative(case):
    ctrl, functions, st = case
    staged = staged_step(functions, ["P"], ["rhs_P"], "control")
    by_name = {f.name: f for f in functions}
    P = {s for s in by_name["rhs_P"].input("P").flat}
    for a in staged.invariants.assignments:
        assert not a.expr.free_symbols & P
    rng = np.random.default_rng(3)
    values = {s: float(v) for a in by_name["rhs_P"].inputs
              for s, v in zip(a.flat, rng.uniform(-2, 2, a.size), strict=True)}  # fmt: skip
    values.update({s: float(v) for s, v in zip(by_name["rhs_P"].input("c").flat,
                                               rng.uniform(0.5, 2, 6), strict=True)})  # fmt: skip
    inv = _run(staged.invariants, values)
    shared = staged.stage.function.input(INVARIANTS_ARG).flat
    values.update({s: inv[(INVARIANTS_ARG, j)] for j, s in enumerate(shared)})
    stage, first = _run(staged.stage, values), _run(staged.first, values)
    for fn_name, out in (("rhs_P", "dP"), ("control", "u")):
        want = _run(build_program(by_name[fn_name]), values)
        for (_, k), v in want.items():
            assert first[(out, k)] == pytest.approx(v, rel=1e-12, abs=1e-12), (fn_name, k)
            if fn_name == "rhs_P":
                assert stage[(out, k)] == pytest.approx(v, rel=1e-12, abs=1e-12), k


def test_a_step_is_staged_only_where_it_saves_operations(case):
    _, functions, st = case
    programs = [build_program(f) for f in functions]
    staged, data = _staged(functions, programs, st, tableau("rk4"))
    per_step = (staged.invariants.op_count.total + staged.first.op_count.total
                + 3 * staged.stage.op_count.total)  # fmt: skip
    ops = {p.name: p.op_count.total for p in programs}
    assert per_step < ops["control"] + 4 * ops["rhs_P"]
    assert data["outputs"] == ["P"] and data["n_inv"] == staged.n_invariants


def test_the_generated_step_calls_the_private_functions(case):
    src = render_controller(build_targets()[MODULE], CConfig(precision="float")).files[
        f"controllers/{MODULE}/{MODULE}.c"
    ]
    step = src.split(f"int {MODULE}_step(")[1]
    assert step.count(f"{MODULE}_step_invariants(") == 1
    assert step.count(f"{MODULE}_step_first(") == 1 and step.count(f"{MODULE}_step_stage(") == 3
    assert f"static int {MODULE}_step_stage(" in src and f"{MODULE}_rhs_P(" not in step
    euler = render_controller(build_targets()[MODULE],
                              CConfig(precision="float", integrator="euler")).files[
        f"controllers/{MODULE}/{MODULE}.c"
    ]
    assert f"{MODULE}_step_stage(" not in euler  # no later stage: no unused static function
