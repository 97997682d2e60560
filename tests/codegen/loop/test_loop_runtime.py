"""The loop module's runs: the compiled driver and the numpy sampled-data loop, side by side.

The loop is the plug-in recipe's toy (tests/verify/toy): a model with parameters (prepared),
a disturbance and a reference as functions of t, a controller with one state block.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from modelgen.codegen.loop.runtime import grid_steps
from modelgen.codegen.loop.vectorised import load_numpy_loop
from modelgen.errors import ModelgenError
from modelgen.verify import closed_loop as cl
from tests.codegen.conftest import require_compiler

TOY = Path(__file__).resolve().parents[2] / "verify" / "toy"
DT = 1e-3


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    """The toy case's setup, its loop compiled and its numpy loop."""
    from modelgen.controllers.registry import load_plugin
    from modelgen.controllers.scenario import load_scenario

    require_compiler("gcc")
    load_plugin(TOY / "filtered_pd.py")
    setup = cl.build_setup(load_scenario(TOY / "toy-pd.toml"), only=["pd"])
    case = setup.cases[0]
    compiled = cl.compiled_loop(setup, case, tmp_path_factory.mktemp("toy-loop"))
    numpy_loop = load_numpy_loop(cl.loop_files(setup, case), cl.loop_module_name(case),
                                 cl.case_loop(setup, case))  # fmt: skip
    return setup, case, compiled, numpy_loop


def _starts(setup, case, k: int = 3):
    """k starts: the case's, and two with moved plant states and disturbance knobs."""
    z0 = cl.loop_initial_state(setup, case)
    Z = np.tile(z0, (k, 1))
    Z[:, 0] += np.linspace(0.0, 0.3, k)
    knobs = [(1.0, 0.0), (1.7, 0.2), (0.4, -0.5)][:k]
    P = np.array([cl.loop_parameters(setup, case, knobs=kn) for kn in knobs])
    return P, Z


@pytest.mark.parametrize("tableau, substeps", [("rk4", 1), ("heun", 3)])
def test_the_numpy_loop_runs_the_drivers_sampled_method(toy, tableau, substeps):
    setup, case, compiled, numpy_loop = toy
    P, Z = _starts(setup, case)
    t_out = np.arange(0, 201, 4) * DT
    opts = {"method": "sampled", "dt": DT, "substeps": substeps, "tableau": tableau}
    c, n = (
        compiled.simulate_batch(P, Z, t_out, **opts),
        numpy_loop.simulate_batch(P, Z, t_out, **opts),
    )
    assert list(c.status) == list(n.status) == [0, 0, 0]
    assert np.all(np.isfinite(c.z)) and c.z.shape == (len(t_out), 3, Z.shape[1])
    np.testing.assert_allclose(n.z, c.z, rtol=1e-12, atol=1e-14)
    for name in c.outputs:
        np.testing.assert_allclose(n.outputs[name], c.outputs[name], rtol=1e-12, atol=1e-14)
    assert not np.allclose(c.z[-1, 0], c.z[-1, 1])  # the knobs and starts do change the runs


def test_a_samples_row_reused_as_the_next_steps_u_changes_no_number(toy):
    # the driver takes u from the row it has just written; without rows it computes it anew
    setup, case, compiled, _ = toy
    P, Z = _starts(setup, case, 1)
    t_out = np.arange(0, 101, 2) * DT
    with_rows = compiled.simulate(P[0], Z[0], t_out, method="sampled", dt=DT)
    without = compiled.simulate(P[0], Z[0], t_out, method="sampled", dt=DT, outputs=False)
    assert np.array_equal(with_rows.z, without.z) and with_rows.outputs and not without.outputs


@pytest.mark.parametrize("tableau, substeps", [("rk4", 1), ("heun", 3)])
def test_stepping_the_exported_sample_is_the_sampled_method_bit_for_bit(toy, tableau, substeps):
    # <module>_sample is the step run_sampled takes (a co-simulation master, the FMU, steps it)
    setup, case, compiled, _ = toy
    P, Z = _starts(setup, case, 2)
    t_out = np.arange(0, 31) * DT
    opts = {"dt": DT, "tableau": tableau, "substeps": substeps}
    for p, z in zip(P, Z, strict=True):  # the second start has other disturbance knobs
        run = compiled.simulate(p, z, t_out, method="sampled", **opts)
        zs, u = [z], []
        for t in t_out[:-1]:
            status, z_next, outs = compiled.sample(p, t, zs[-1], **opts)
            assert status == "ok"
            zs.append(z_next)
            u.append(outs["u"])
        assert np.array_equal(np.array(zs), run.z)
        assert np.array_equal(np.array(u), run.outputs["u"][:-1])


def test_the_exported_sample_refuses_bad_options_and_names_a_singularity(toy):
    setup, case, compiled, _ = toy
    P, Z = _starts(setup, case, 1)
    assert compiled.sample(P[0], 0.0, Z[0], 0.0)[0] == "bad_options"
    assert compiled.sample(P[0], 0.0, Z[0], DT, substeps=0)[0] == "bad_options"
    bad = Z[0].copy()
    bad[0] = np.inf
    assert compiled.sample(P[0], 0.0, bad, DT)[0] == "non_finite"


def test_concurrent_runs_of_one_library_keep_their_own_workspace(toy):
    # ctypes lets threads run side by side in the driver: each call needs its own workspace
    setup, case, compiled, _ = toy
    P, Z = _starts(setup, case)
    t_out = np.arange(0, 200_001, 1000) * DT  # long enough for the threads to overlap
    alone = [compiled.simulate(P[k], Z[k], t_out, method="sampled", dt=DT).z for k in range(3)]
    together: dict[int, np.ndarray] = {}

    def run(k: int) -> None:
        for _ in range(2):
            together[k] = compiled.simulate(P[k], Z[k], t_out, method="sampled", dt=DT).z

    threads = [threading.Thread(target=run, args=(k,)) for k in range(3)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert all(np.array_equal(together[k], alone[k]) for k in range(3))


def test_a_run_stopped_by_its_budget_keeps_its_rows_at_their_sample_times(toy):
    setup, case, compiled, _ = toy
    P, Z = _starts(setup, case, 1)
    t_out = np.arange(0, 21, 2) * DT
    run = compiled.simulate(P[0], Z[0], t_out, method="rk4", dt=DT, max_steps=5)
    assert run.status == "step_budget" and run.t_end == pytest.approx(5 * DT)
    assert list(run.t) == list(t_out[:3])  # the rows at 0, 2 and 4 steps: no event row


def test_an_event_at_the_start_stops_every_backend_at_t0_naming_the_state(toy):
    setup, case, compiled, numpy_loop = toy
    P, Z = _starts(setup, case, 2)
    Z[1, 2] = np.nan
    t_out = np.arange(0, 11) * DT
    for engine in (compiled, numpy_loop):
        run = engine.simulate_batch(P, Z, t_out, method="sampled", dt=DT)
        assert run.status_names == ("ok", "non_finite")
        assert run.t_end[1] == 0.0 and run.what[1] == cl.case_loop(setup, case).layout.z_names[2]
        assert np.all(np.isnan(run.z[:, 1])) and np.all(np.isfinite(run.z[:, 0]))


def test_an_external_disturbance_is_added_to_d_of_t_as_the_last_entries_of_p(toy):
    # the FMU's disturbance inputs: d = amplitude d(t + phase) + w, w the last p entries
    from modelgen.codegen.loop import closed_loop_functions

    setup, case, _, _ = toy
    plain = cl.case_loop(setup, case)
    loop = closed_loop_functions(setup.scenario, case.controller, disturbance_inputs=True)
    L, model = loop.layout, setup.model
    assert plain.layout.disturbance_inputs is None
    assert L.disturbance_inputs == plain.layout.n_p == L.knobs + 2
    assert L.p_names == plain.layout.p_names + tuple(s.name for s in model.disturbances)
    p = cl.loop_parameters(setup, case, knobs=(1.3, 0.1))
    z, t, w = cl.loop_initial_state(setup, case), [0.4], [0.7, -0.2]

    def zdot(fn, p) -> np.ndarray:
        return np.array(fn.evaluate({"t": t, "z": z, "p": p})["zdot"], dtype=float).ravel()

    base = zdot(plain.rhs, p)
    assert np.array_equal(zdot(loop.rhs, [*p, 0.0, 0.0]), base)
    n = model.n_states
    values = {s: setup.scenario.parameter_values[s.name] for s in model.parameters}
    values |= dict(zip(model.states, z[:n], strict=True))
    E = np.array(model.E.subs(values), dtype=float)
    moved = zdot(loop.rhs, [*p, *w]) - base
    np.testing.assert_allclose(moved[:n], E @ w, rtol=1e-12, atol=1e-15)
    assert np.array_equal(moved[n:], np.zeros(L.n_z - n))


def test_the_driver_compiles_with_clang_under_double_promotion_warnings(toy, tmp_path):
    # the strict flags and -Wdouble-promotion (INFINITY is a float: the driver says HUGE_VAL)
    from modelgen.codegen.loop.runtime import compile_loop

    require_compiler("clang")
    setup, case, _, _ = toy
    name = cl.loop_module_name(case)
    compiled = compile_loop(cl.loop_files(setup, case), name, cl.case_loop(setup, case),
                            tmp_path, compiler="clang",
                            extra_flags=("-O2", "-Wdouble-promotion"))  # fmt: skip
    P, Z = _starts(setup, case, 1)
    assert compiled.simulate(P[0], Z[0], [0.0, 0.01], method="dopri5").status == "ok"


def test_a_sample_time_off_the_grid_is_refused():
    assert grid_steps([0.0, 0.002, 0.004], 1e-3) == [0, 2, 4]
    with pytest.raises(ModelgenError, match="not on the grid"):
        grid_steps([0.0, 0.0015], 1e-3)
    with pytest.raises(ModelgenError, match="not on the grid"):
        grid_steps([0.0, 0.002, 0.001], 1e-3)
