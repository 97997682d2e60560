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
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from modelgen.codegen.loop.module import LOOP_STAGED, render_loop, staged_controller
from modelgen.codegen.loop.runtime import compile_loop
from modelgen.codegen.loop.vectorised import load_numpy_loop
from modelgen.codegen.render import _model_programs
from modelgen.verify import closed_loop as cl
from tests.codegen.conftest import require_compiler

TOY = Path(__file__).resolve().parents[2] / "verify" / "toy"


def _builds(setup, case, workdir: Path) -> dict:
    """Per rendering (True: staged) its files, compiled loop and numpy loop."""
    loop, name = cl.case_loop(setup, case), cl.loop_module_name(case)
    out = {}
    for staged in (True, False):
        files = render_loop(loop, name, "test", staged=staged).files
        out[staged] = (files, compile_loop(files, name, loop, workdir / f"staged_{staged}"),
                       load_numpy_loop(files, name, loop))  # fmt: skip
    return out


@pytest.fixture(scope="module")
def thesis_3_5(tmp_path_factory):
    """thesis-3.5's rde_stable: setup, case and both builds."""
    from modelgen.controllers.scenario import load_scenario

    require_compiler("gcc")
    setup = cl.build_setup(load_scenario("thesis-3.5"), only=["rde_stable"])
    case = setup.cases[0]
    return setup, case, _builds(setup, case, tmp_path_factory.mktemp("staged-3.5"))


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    """The plug-in toy's pd case: setup, case and both builds."""
    from modelgen.controllers.registry import load_plugin
    from modelgen.controllers.scenario import load_scenario

    require_compiler("gcc")
    load_plugin(TOY / "filtered_pd.py")
    setup = cl.build_setup(load_scenario(TOY / "toy-pd.toml"), only=["pd"])
    case = setup.cases[0]
    return setup, case, _builds(setup, case, tmp_path_factory.mktemp("staged-toy"))


def _assert_same(a, b, rtol: float = 1e-14) -> None:
    """Two runs' states and outputs agree to ``rtol`` of each column's largest magnitude."""
    assert a.status == b.status and a.z.shape == b.z.shape
    for got, want in [(a.z, b.z), *((a.outputs[k], b.outputs[k]) for k in b.outputs)]:
        scale = np.maximum(np.max(np.abs(want), axis=0), 1e-300)
        assert np.all(np.abs(got - want) <= rtol * scale), np.max(np.abs(got - want) / scale)


def test_the_staged_sampled_step_gives_the_whole_calls_numbers(thesis_3_5):
    setup, case, builds = thesis_3_5
    p, z0 = cl.loop_parameters(setup, case), cl.loop_initial_state(setup, case)
    dt = setup.scenario.section("simulation")["rk4_dt"]
    t_out = np.arange(0, 5001, 2) * dt  # the scenario's 10 s
    runs = {s: builds[s][1].simulate(p, z0, t_out, method="sampled", dt=dt) for s in builds}
    assert runs[True].status == "ok" and len(runs[True].t) == len(t_out)
    _assert_same(runs[True], runs[False])
    assert runs[True].stats == runs[False].stats
    # the controller did move its blocks (a staged step that left them would not agree either)
    P = cl.case_loop(setup, case).layout.block("P")
    assert not np.allclose(runs[True].z[-1, P.offset :], z0[P.offset :])


@pytest.mark.parametrize("tableau, substeps", [("rk4", 1), ("heun", 3), ("euler", 2)])
def test_every_tableau_staged_agrees_with_the_whole_calls_and_numpy(toy, tableau, substeps):
    setup, case, builds = toy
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


def _sampled_body(driver_c: str) -> str:
    return driver_c.split("static int run_sampled(")[1].split("\n}\n")[0]


def test_the_driver_computes_the_invariants_once_a_sample(thesis_3_5):
    _, case, builds = thesis_3_5
    name = cl.loop_module_name(case)
    body = _sampled_body(builds[True][0][f"{name}_driver.c"])
    stage_loop = body.split("for (s = 1; s < stages; ++s)")[1].split("\n            }\n")[0]
    inv, first, stage = (f"{name}_{n}(" for n in (LOOP_STAGED.invariants, LOOP_STAGED.first,
                                                  LOOP_STAGED.stage))  # fmt: skip
    assert body.count(inv) == body.count(first) == 1 and inv not in stage_loop
    assert stage in stage_loop and "loop_controller_rhs(" not in body
    assert "outputs(r, t, z, row)" not in body  # u comes with the first stage
    plain = _sampled_body(builds[False][0][f"{name}_driver.c"])
    assert inv not in plain and plain.count("loop_controller_rhs(") == 1


def test_the_invariants_hold_the_memberships_and_read_no_block(thesis_3_5):
    setup, case, _ = thesis_3_5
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


def test_the_staged_functions_are_the_loop_modules_documented_api(thesis_3_5):
    _, case, builds = thesis_3_5
    name = cl.loop_module_name(case)
    files = builds[True][0]
    for fn in (LOOP_STAGED.invariants, LOOP_STAGED.first, LOOP_STAGED.stage):
        assert re.search(rf"^int {name}_{fn}\(", files[f"{name}.h"], re.M)
        assert f"def {fn}(" in files[f"{name}.py"]
    unstaged = builds[False][0]
    assert LOOP_STAGED.invariants not in unstaged[f"{name}.h"] + unstaged[f"{name}_driver.c"]
