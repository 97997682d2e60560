"""The open loop is the model driven by u(t): its loop functions, its C and numpy runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from modelgen.codegen.loop import open_loop as ol
from modelgen.codegen.loop.runtime import compile_loop
from modelgen.controllers.signals import TIME
from modelgen.errors import ModelgenError
from modelgen.model.catalog import load_model
from modelgen.model.params import parameters_for
from modelgen.verify.closed_loop import ReferenceLoop
from tests.codegen.conftest import require_compiler

VEHICLE = Path(__file__).resolve().parents[3] / "examples" / "remus100.toml"
INPUTS = {"X": "10", "N": "0.5*sin(t)"}


@pytest.fixture(scope="module")
def remus():
    """The 6-DOF REMUS 100, its parameter vector, u(t) and the open loop rendered."""
    m = load_model(str(VEHICLE))
    values = parameters_for(m, None)
    p = np.array([values[s.name] for s in m.parameters])
    signal = ol.input_signal(m, INPUTS)
    return m, p, signal, ol.build_open_loop(m, signal)


def test_the_loop_state_is_the_model_state_and_p_its_parameters(remus):
    m, _, _, loop = remus
    L = loop.loop.layout
    assert L.z_names == tuple(s.name for s in m.states)
    assert L.p_names == tuple(s.name for s in m.parameters)
    assert L.blocks == () and L.n_xr == 0 and L.knobs is None


def test_loop_rhs_is_f_plus_g_u_of_t_pointwise(remus):
    """The symbolic loop (CasADi) against the model's own rhs with u(t) substituted by SymPy."""
    m, p, signal, loop = remus
    subs = {**dict(zip(m.inputs, signal.exprs, strict=True)), **{d: 0 for d in m.disturbances}}
    f = sp.lambdify((TIME, m.states, m.parameters), list(m.rhs.xreplace(subs)), "numpy")
    ref = ReferenceLoop(loop.loop, p)
    rng = np.random.default_rng(3)
    for _ in range(5):
        t, x = rng.uniform(0, 10), rng.normal(0, 0.5, m.n_states)
        np.testing.assert_allclose(ref.rhs(t, x), np.array(f(t, x, p), dtype=float),
                                   rtol=1e-12, atol=1e-12)  # fmt: skip


def test_loop_outputs_give_u_of_t(remus):
    _, p, _, loop = remus
    u = ReferenceLoop(loop.loop, p).outputs_at(2.0, np.zeros(12))["u"]
    np.testing.assert_allclose(u, [10, 0, 0, 0, 0, 0.5 * np.sin(2.0)], rtol=1e-15)


@pytest.mark.parametrize("method", ["euler", "heun", "rk4", "dopri5"])
def test_run_c_is_the_driver_and_numpy_agrees(remus, method, tmp_path):
    """run_c is the compiled driver's run (compiled again here); the numpy path takes the same
    fixed steps (equal to rounding), and SciPy's RK45 meets the driver's dopri5 within a few
    times their shared tolerance (rtol 1e-6: different step controls)."""
    require_compiler("gcc")
    _, p, _, loop = remus
    t = ol.time_grid(5.0, 0.02)
    x0 = np.zeros(12)
    x0[6] = 1.0
    run = ol.run_c(loop, p, x0, t, method)
    driver = compile_loop(loop.files, loop.module, loop.loop, tmp_path)
    options = {"rtol": 1e-6, "atol": 1e-9} if method == "dopri5" else {"dt": 0.02}
    direct = driver.simulate(p, x0, t, method=method, **options)
    np.testing.assert_array_equal(run.x, direct.z)
    np.testing.assert_array_equal(run.u, direct.outputs["u"])
    numpy = ol.run_numpy(loop, p, x0, t, method)
    tol = 1e-4 if method == "dopri5" else 1e-11
    np.testing.assert_allclose(numpy.x, run.x, rtol=tol, atol=tol)
    assert run.status == numpy.status == "ok" and run.backend == "c (gcc)"


def test_inputs_are_checked_one_by_one(remus):
    m = remus[0]
    with pytest.raises(ModelgenError, match="'Q' is not an input of remus100_6dof"):
        ol.input_signal(m, {"Q": "1"})
    with pytest.raises(ModelgenError, match="undeclared name 'speed'"):
        ol.input_signal(m, {"X": "speed*t"})
    with pytest.raises(ModelgenError, match="undefined"):
        ol.input_signal(m, {"X": "1/0"})
    with pytest.raises(ModelgenError, match="not finite at t = 0"):
        ol.check_finite(m, ol.input_signal(m, {"X": "log(t)"}), ol.time_grid(1, 0.5))


def test_x0_takes_constants_and_refuses_other_states(remus):
    m = remus[0]
    x0 = ol.initial_state(m, {"psi": "pi/4", "u": "1.5"})
    assert x0[5] == pytest.approx(np.pi / 4, rel=1e-15) and x0[6] == 1.5
    with pytest.raises(ModelgenError, match="'speed' is not a state"):
        ol.initial_state(m, {"speed": "1"})
    with pytest.raises(ModelgenError, match="not a finite real number"):
        ol.initial_state(m, {"u": "exp(1000)"})
    with pytest.raises(ModelgenError, match="not real"):
        ol.initial_state(m, {"u": "sqrt(-1)"})


def test_the_grid_is_whole_steps():
    assert len(ol.time_grid(20, 0.02)) == 1001
    with pytest.raises(ModelgenError, match="whole number"):
        ol.time_grid(1, 0.3)
    with pytest.raises(ModelgenError, match="more than"):
        ol.time_grid(1e7, 1e-3)


def test_summary_envelope_follows_the_declared_ranges(remus):
    """A state with a [ranges] entry leaves its envelope at the first sample outside it; the
    others are unbounded and count only when not finite."""
    m = remus[0].replace(ranges=(("u", 0.0, 1.2), ("z", -5.0, 5.0)))
    t = np.array([0.0, 1.0, 2.0])
    x = np.zeros((3, 12))
    x[:, 6] = [1.0, 1.1, 1.3]
    x[2, 0] = np.nan
    run = ol.OpenLoopRun(t, x, np.zeros((3, 6)), "non_finite", 2.0, "x", "c (gcc)")
    env = ol.summary(m, run)["envelope"]
    assert env["left"] is True
    assert env["states"]["u"] == {"low": 0.0, "high": 1.2, "left": True, "first_exit_t": 2.0}
    assert env["states"]["z"]["left"] is False
    assert env["states"]["x"] == {"low": None, "high": None, "left": True, "first_exit_t": 2.0}
    assert "u" not in env["unbounded"] and "x" in env["unbounded"]
    out = ol.summary(m, run)
    assert out["extremes"]["u"] == {"min": 1.0, "max": 1.3, "t_min": 0.0, "t_max": 2.0}
    assert out["final"]["state"]["x"] is None and out["final"]["state"]["u"] == 1.3
