"""The sampled-data method's staged controller step against the whole calls it replaces.

The loop module is rendered twice, staged (the default) and with ``staged=False`` (u from
``loop_outputs``, ``loop_controller_rhs`` at every stage), compiled, and run side by side: the
numbers agree to rounding, and each numpy loop gives its own C's numbers. thesis-3.5's
``rde_stable`` is the case the staging is for (its T-S memberships and weights read only the
plant state); the plug-in toy (tests/verify/toy) has parameters, a disturbance and a reference
as functions of t.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import sympy as sp

from modelgen.codegen.loop.module import LOOP_STAGED, staged_controller
from modelgen.codegen.render import _model_programs
from modelgen.verify import closed_loop as cl


def _assert_same(a, b, rtol: float = 1e-14) -> None:
    """Two runs' states and outputs agree to ``rtol`` of each column's largest magnitude."""
    assert a.status == b.status and a.z.shape == b.z.shape
    for got, want in [(a.z, b.z), *((a.outputs[k], b.outputs[k]) for k in b.outputs)]:
        scale = np.maximum(np.max(np.abs(want), axis=0), 1e-300)
        assert np.all(np.abs(got - want) <= rtol * scale), np.max(np.abs(got - want) / scale)


def test_the_staged_sampled_step_gives_the_whole_calls_numbers(thesis_3_5_builds):
    setup, case, builds = thesis_3_5_builds
    p, z0 = cl.loop_parameters(setup, case), cl.loop_initial_state(setup, case)
    dt = setup.scenario.section("simulation")["rk4_dt"]
    t_out = np.arange(0, 5001, 2) * dt  # the scenario's 10 s
    runs = {s: builds[s][1].simulate(p, z0, t_out, method="sampled", dt=dt) for s in builds}
    assert runs[True].status == "ok" and len(runs[True].t) == len(t_out)
    _assert_same(runs[True], runs[False])
    assert runs[True].stats == runs[False].stats
    # numpy's staged loop is the C's arithmetic (a second, at the sweep's rows)
    n = builds[True][2].simulate_batch(p[None], z0[None], t_out[:251], method="sampled", dt=dt)
    np.testing.assert_allclose(n.z[:, 0], runs[True].z[:251], rtol=1e-13, atol=1e-15)
    # the controller did move its blocks (a staged step that left them would not agree either)
    P = cl.case_loop(setup, case).layout.block("P")
    assert not np.allclose(runs[True].z[-1, P.offset :], z0[P.offset :])


@pytest.mark.parametrize("tableau, substeps", [("rk4", 1), ("heun", 3), ("euler", 2)])
def test_every_tableau_staged_agrees_with_the_whole_calls_and_numpy(toy_builds, tableau, substeps):
    setup, case, builds = toy_builds
    P = np.array([cl.loop_parameters(setup, case, knobs=k) for k in [(1.0, 0.0), (1.7, 0.2)]])
    Z = np.tile(cl.loop_initial_state(setup, case), (2, 1))
    Z[:, 0] += [0.0, 0.3]
    t_out = np.arange(0, 301, 3) * 1e-3
    opts = {"method": "sampled", "dt": 1e-3, "substeps": substeps, "tableau": tableau}
    c = {s: builds[s][1].simulate_batch(P, Z, t_out, **opts) for s in builds}
    n = {s: builds[s][2].simulate_batch(P, Z, t_out, **opts) for s in builds}
    assert list(c[True].status) == [0, 0]
    for got in (c[False], n[True], n[False]):
        for want_v, got_v in [(c[True].z, got.z), *((c[True].outputs[k], got.outputs[k])
                                                    for k in got.outputs)]:  # fmt: skip
            np.testing.assert_allclose(got_v, want_v, rtol=1e-13, atol=1e-15)


def _function(source: str, name: str) -> str:
    """The body of the C function ``name`` of a generated source."""
    return source.split(f" {name}(")[1].split("\n}\n")[0]


def test_the_driver_computes_the_invariants_once_a_sample(thesis_3_5_builds):
    _, case, builds = thesis_3_5_builds
    name = cl.loop_module_name(case)
    inv, first, stage = (f"{name}_{n}(" for n in (LOOP_STAGED.invariants, LOOP_STAGED.first,
                                                  LOOP_STAGED.stage))  # fmt: skip
    driver = builds[True][0][f"{name}_driver.c"]
    for tb_id, stages in enumerate((1, 2, 4)):  # euler, heun, rk4
        body = _function(driver, f"blocks_{tb_id}")
        assert body.count(inv) == body.count(first) == 1 and body.count(stage) == stages - 1
        assert body.index(inv) < body.index(first) and "loop_controller_rhs(" not in body
    sampled = _function(driver, "sample_step")
    assert "blocks(r, tableau" in sampled and "outputs(r, t, z, row)" not in sampled
    plain = builds[False][0][f"{name}_driver.c"]
    assert inv not in plain and _function(plain, "blocks_2").count("loop_controller_rhs(") == 4
    assert "outputs(r, t, z, row)" in _function(plain, "sample_step")


def test_the_invariants_hold_the_memberships_and_read_no_block(thesis_3_5_builds):
    setup, case, _ = thesis_3_5_builds
    loop = cl.case_loop(setup, case)
    _, programs = _model_programs("m", list(loop.functions))
    staged = staged_controller(loop, programs)
    P = loop.layout.block("P")
    assert not set(staged.invariants.used_inputs["z"]) & set(range(P.offset, P.offset + P.size))
    assert set(staged.stage.used_inputs["z"]) <= set(range(P.offset, P.offset + P.size))
    # the T-S memberships (saturations: fmin/fmax) are computed once a sample, never per stage
    calls = [a.expr for a in staged.invariants.assignments if a.expr.has(sp.Max, sp.Min)]
    assert calls and not any(a.expr.has(sp.Max, sp.Min) for a in staged.stage.assignments)
    rhs = next(p for p in programs if p.name == "loop_controller_rhs")
    assert staged.derivative_operations(4) < 4 * rhs.op_count.total


def test_the_staged_functions_are_the_loop_modules_documented_api(thesis_3_5_builds):
    _, case, builds = thesis_3_5_builds
    name = cl.loop_module_name(case)
    files = builds[True][0]
    for fn in (LOOP_STAGED.invariants, LOOP_STAGED.first, LOOP_STAGED.stage):
        assert re.search(rf"^int {name}_{fn}\(", files[f"{name}.h"], re.M)
        assert f"def {fn}(" in files[f"{name}.py"]
    unstaged = builds[False][0]
    assert LOOP_STAGED.invariants not in unstaged[f"{name}.h"] + unstaged[f"{name}_driver.c"]
