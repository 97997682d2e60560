"""FMI 2.0 export (issue 17; issue 27: the closed loops around the generated loop module): FMPy
validates every FMU and simulates it as Model Exchange (CVode) and as Co-Simulation. A model FMU
matches modelgen's numpy reference; a closed-loop FMU matches the verifier's symbolic loop
(CasADi) pointwise and along trajectories, its Co-Simulation is the loop driver's sampled-data
method, and the thesis-3.5 RDE loop run as an FMU gives `modelgen verify`'s metrics.

FMPy is a test dependency (the ``test`` extra): a missing FMPy fails here, it is not skipped.
"""

from __future__ import annotations

import functools
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from modelgen.codegen.backends.numpy import load_numpy_module
from modelgen.codegen.controllers import build_targets
from modelgen.codegen.fmu import FmuOptions, fmi_name, plan_fmus, run_fmu_build
from modelgen.codegen.integrators import DEFAULT_INTEGRATOR, reference_step, tableau
from modelgen.controllers.scenario import load_scenario
from modelgen.model.catalog import get_model, model_names
from modelgen.resources import repository_root
from modelgen.verify import closed_loop as cl

GENERATED = repository_root() / "generated"
MODELS = [m for m in model_names() if m != "fossen_6dof"]  # no parameter values: no FMU
LOOPS = sorted(build_targets())  # every closed loop of the build, references of t included
DT = 0.01  # the Co-Simulation communication step of the comparisons


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> tuple[Path, list[str]]:
    """The FMUs of the catalog (but fossen_6dof, whose derivation alone takes half a minute to
    find it has no parameter values) and of every closed loop, built once, with its warnings."""
    out = tmp_path_factory.mktemp("fmu") / "fmu"
    warnings: list[str] = []
    run_fmu_build(FmuOptions(out_dir=out, models=tuple(MODELS), controllers=tuple(LOOPS)),
                  warn=warnings.append)  # fmt: skip
    return out, warnings


def _values(md, causality: str) -> dict[str, float]:
    return {v.name: float(v.start) for v in md.modelVariables if v.causality == causality}


def test_one_fmu_per_model_and_closed_loop_and_no_warning(fmus):
    out, warnings = fmus
    assert sorted(p.stem for p in out.glob("*.fmu")) == sorted(
        MODELS + [f"{c}_loop" for c in LOOPS]
    )
    assert warnings == []


@pytest.mark.parametrize("name", MODELS + [f"{c}_loop" for c in LOOPS])
def test_fmpy_validate_finds_no_problem_and_the_binary_is_there(fmus, name):
    path = fmus[0] / f"{name}.fmu"
    assert validate_fmu(str(path)) == []
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    assert f"binaries/linux64/{name}.so" in names and f"sources/{name}_fmi2.c" in names
    assert not any(n.endswith("fmi2Functions.h") for n in names)  # the importer brings them


def test_the_fmpy_command_line_validates_them_all(fmus):
    import subprocess
    import sys

    fmpy = str(Path(sys.executable).with_name("fmpy"))  # the console script of the venv
    for path in sorted(str(p) for p in fmus[0].glob("*.fmu")):
        proc = subprocess.run([fmpy, "validate", path], capture_output=True, text=True)
        assert proc.returncode == 0 and "No problems found." in proc.stdout, (path, proc.stdout)


def test_a_rebuild_is_byte_identical(fmus):
    tree = plan_fmus(FmuOptions(out_dir=fmus[0], models=("auv_lateral_2dof",),
                                controllers=("thesis_3_5_rde_stable",)))  # fmt: skip
    for name in ("auv_lateral_2dof.fmu", "thesis_3_5_rde_stable_loop.fmu"):
        assert tree[name] == (fmus[0] / name).read_bytes(), name


def test_parameters_carry_units_and_the_parameter_set_values(fmus):
    md = read_model_description(str(fmus[0] / "auv_lateral_2dof.fmu"))
    params = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    assert float(params["m"].start) == 4.28 and params["m"].unit == "kg"
    assert md.guid.startswith("{") and len(md.guid) == 38


def test_the_name_rule_keeps_identifiers_and_maps_the_rest():
    assert fmi_name("X_udot") == "X_udot"
    assert fmi_name("tau-E 1") == "tau_E_1"
    assert fmi_name("2nd") == "_2nd"


# -- models: ME and CS against the generated numpy module ------------------------------------
def _model_case(name: str, md):
    model = get_model(name)
    mod = load_numpy_module(GENERATED / name / f"{name}.py")
    inputs = {v: 0.3 + 0.1 * k for k, v in enumerate(_values(md, "input"))}
    x0 = {s.name: 0.1 + 0.05 * k for k, s in enumerate(model.states)}
    u = np.array([inputs[s.name] for s in model.inputs])
    d = np.array([inputs[s.name] for s in model.disturbances])
    p = np.array([_values(md, "parameter")[s.name] for s in model.parameters])
    args = [a for a, group in ((u, model.inputs), (d, model.disturbances), (p, model.parameters))
            if group]  # fmt: skip
    return model, mod, {**inputs, **x0}, np.array(list(x0.values())), args


def _outputs(result, names) -> np.ndarray:
    return np.column_stack([result[n] for n in names])


@pytest.mark.parametrize("name", MODELS)
def test_model_exchange_matches_the_numpy_reference_to_1e_6(fmus, name):
    path = str(fmus[0] / f"{name}.fmu")
    md = read_model_description(path)
    model, mod, start, x0, args = _model_case(name, md)
    res = simulate_fmu(path, fmi_type="ModelExchange", solver="CVode", start_values=start,
                       stop_time=1.0, output_interval=DT, relative_tolerance=1e-10)  # fmt: skip
    ref = solve_ivp(lambda t, x: mod.rhs(x, *args), (0.0, 1.0), x0, method="DOP853",
                    t_eval=res["time"], rtol=1e-12, atol=1e-12)  # fmt: skip
    y_ref = np.array([mod.output(x, *args) for x in ref.y.T])
    assert np.max(np.abs(_outputs(res, model.outputs) - y_ref)) < 1e-6


@pytest.mark.parametrize("name", MODELS)
def test_co_simulation_is_the_integrator_step_to_1e_9(fmus, name):
    path = str(fmus[0] / f"{name}.fmu")
    md = read_model_description(path)
    model, mod, start, x0, args = _model_case(name, md)
    res = simulate_fmu(path, fmi_type="CoSimulation", start_values=start, stop_time=1.0,
                       output_interval=DT)  # fmt: skip
    method, x, ys = tableau(DEFAULT_INTEGRATOR), x0, [mod.output(x0, *args)]
    for _ in range(len(res) - 1):
        x = reference_step(method, lambda b: {"x": mod.rhs(b["x"], *args)}, {"x": x}, DT)["x"]
        ys.append(mod.output(x, *args))
    assert np.max(np.abs(_outputs(res, model.outputs) - np.array(ys))) < 1e-9


def test_a_model_parameter_set_while_running_is_prepared_anew(fmus, tmp_path):
    """The model FMU prepares its parameters once after they change: a parameter set between
    two reads of the derivatives (the states unchanged) takes effect."""
    name = "auv_lateral_2dof"
    path = fmus[0] / f"{name}.fmu"
    md = read_model_description(str(path))
    model, mod, start, x0, args = _model_case(name, md)
    refs = {v.name: v.valueReference for v in md.modelVariables}
    fmu = _instance(path, md, tmp_path)
    fmu.setReal([refs[k] for k in start], list(start.values()))
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.enterContinuousTimeMode()
    np.testing.assert_allclose(_derivatives(fmu, x0), mod.rhs(x0, *args), rtol=1e-13)
    k = [s.name for s in model.parameters].index("m")
    fmu.setReal([refs["m"]], [args[-1][k] * 1.5])
    args[-1] = args[-1].copy()
    args[-1][k] *= 1.5
    got = _derivatives(fmu, x0, set_states=False)
    np.testing.assert_allclose(got, mod.rhs(x0, *args), rtol=1e-13)
    fmu.terminate()
    fmu.freeInstance()


# -- closed loops: the generated loop module against the symbolic loop and the loop driver ------
@functools.cache
def _verifier_case(module: str):
    """The verifier's own setup and case of a build target (its design and wiring, not the
    FMU's): ``build_setup`` and the case's loop and parameters."""
    recipe = build_targets()[module]
    setup = cl.build_setup(load_scenario(recipe.scenario), only=[recipe.case])
    return setup, setup.cases[0]


def _loop_starts(md, layout) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """z0 and the loop parameter vector p from the FMU's start values (its states; its
    parameters, then its disturbance inputs, the loop's p order), and the value references."""
    by_vr = sorted(md.modelVariables, key=lambda v: v.valueReference)
    states = [v for v in by_vr if v.causality == "local" and not v.name.startswith("der(")]
    p = [float(v.start) for c in ("parameter", "input") for v in by_vr if v.causality == c]
    assert len(states) == layout.n_z and len(p) == layout.n_p
    refs = {v.name: v.valueReference for v in by_vr}
    return np.array([float(v.start) for v in states]), np.array(p), refs


def _with_inputs(layout, model):
    """The verifier's loop layout with the FMU's disturbance inputs counted in p."""
    from dataclasses import replace

    return replace(layout, p_names=(*layout.p_names, *(s.name for s in model.disturbances)))


def _loop_columns(module: str, md) -> list[tuple[str, str, int]]:
    """Each FMU output as ``(name, loop output, entry)``: ``plant.<y>``, ``control.<u>``
    and, for a reference of t, ``reference.<state>``."""
    sc = load_scenario(build_targets()[module].scenario)
    model = sc.model()
    cols = [(f"plant.{o}", "y", k) for k, o in enumerate(model.outputs)]
    cols += [(f"control.{s.name}", "u", k) for k, s in enumerate(model.inputs)]
    if sc.reference_t is not None:
        cols += [(f"reference.{s.name}", "xr", k) for k, s in enumerate(sc.reference_states)]
    assert sorted(c[0] for c in cols) == sorted(
        v.name for v in md.modelVariables if v.causality == "output"
    )
    return cols


def _expected(cols, outs: dict[str, np.ndarray]) -> np.ndarray:
    return np.column_stack([outs[o][:, k] for _, o, k in cols])


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """The largest deviation relative to the value's size (at least 1)."""
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


def _symbolic_run(ref, z0: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The symbolic loop (CasADi, ``ReferenceLoop``) integrated by SciPy's DOP853 at 1e-12: the
    states at ``times`` (CVODES needs the loop's Jacobian, which the neuro-fuzzy loops' rules
    leave NaN at their switching points)."""
    run = solve_ivp(ref.rhs, (0.0, float(times[-1])), z0, method="DOP853", t_eval=times,
                    rtol=1e-12, atol=1e-12)  # fmt: skip
    assert run.success and run.y.shape[1] == len(times)
    return run.y.T


def _stiff(module: str) -> bool:
    method = load_scenario(build_targets()[module].scenario).section("simulation")["method"]
    return method in cl.IMPLICIT_METHODS


def _short_horizon(module: str) -> float:
    """1 s, or the scenario's own shorter fixed-step horizon (appendix D: 20 ms)."""
    sim = load_scenario(build_targets()[module].scenario).section("simulation")
    return min(1.0, sim["rk4_horizon"] or 1.0)


def test_a_closed_loop_fmu_keeps_the_variables_of_the_fmus_before_the_loop_module():
    """The names and value references that users' models connect to (the FMU of thesis-3.5's
    RDE loop as it was when the FMI template composed plant, controller and reference)."""
    from modelgen.codegen.fmu import _variables, loop_fmu_source

    src = loop_fmu_source(build_targets()["thesis_3_5_rde_stable"])
    P = [f"controller.P_{i}_{j}" for i in range(3) for j in range(i, 3)]
    states = ["plant.p", "plant.q", "plant.w", "reference.p_ref", "reference.q_ref",
              "reference.w_ref", *P]  # fmt: skip
    assert [v.name for v in _variables(src)] == [
        *states, *[f"der({s})" for s in states], "plant.xi", "plant.y_p", "plant.y_q",
        "plant.y_w", "control.tau_p", "control.tau_w", "controller.alpha",
        *[f"controller.lambda_{k}" for k in range(1, 5)], "controller.f1",
    ]  # fmt: skip
    assert [v.causality for v in src.inputs] == ["input"]


@pytest.mark.parametrize("module", LOOPS)
def test_closed_loop_start_values_are_the_verifiers_design_and_scenario(fmus, module):
    md = read_model_description(str(fmus[0] / f"{module}_loop.fmu"))
    setup, case = _verifier_case(module)
    layout = cl.case_loop(setup, case).layout
    n_d = setup.model.n_disturbances
    z0, p, _ = _loop_starts(md, _with_inputs(layout, setup.model))
    np.testing.assert_array_equal(z0, cl.loop_initial_state(setup, case))
    # the design runs twice (the FMU's, the verifier's): solver numbers, not bits
    np.testing.assert_allclose(p[: layout.n_p], cl.loop_parameters(setup, case), rtol=1e-9)
    assert np.array_equal(p[layout.n_p :], np.zeros(n_d))  # the disturbance inputs start at 0


def _instance(path: Path, md, tmp_path: Path):
    """The FMU instantiated for Model Exchange and in continuous-time mode (FMPy's wrapper)."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Model

    fmu = FMU2Model(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / "x")),
                    modelIdentifier=md.modelExchange.modelIdentifier,
                    instanceName="check")  # fmt: skip
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    return fmu


def _derivatives(fmu, z: np.ndarray, set_states: bool = True) -> np.ndarray:
    """The FMU's derivatives at z: the states set first, or (``set_states`` False) as they
    are, so that only what was set since counts."""
    import ctypes

    dbl = ctypes.POINTER(ctypes.c_double)
    z = np.ascontiguousarray(z, dtype=float)
    if set_states:
        fmu.setContinuousStates(z.ctypes.data_as(dbl), z.size)
    dz = np.zeros(z.size)
    fmu.getDerivatives(dz.ctypes.data_as(dbl), dz.size)
    return dz


@pytest.mark.parametrize("module", LOOPS)
def test_closed_loop_derivatives_and_outputs_are_the_symbolic_loops_pointwise(
    fmus, module, tmp_path
):
    """Model Exchange at moved states, times, tuned parameters and disturbance inputs against
    the symbolic loop (CasADi): the time alone, and a parameter set while running, take
    effect (the lazy update and the prepared parameters follow them)."""
    from modelgen.codegen.loop import closed_loop_functions

    path = fmus[0] / f"{module}_loop.fmu"
    md = read_model_description(str(path))
    setup, case = _verifier_case(module)
    loop = closed_loop_functions(setup.scenario, case.controller, disturbance_inputs=True)
    z0, p0, refs = _loop_starts(md, loop.layout)
    p = p0 * (1.0 + 0.01 * np.cos(np.arange(p0.size)))  # every entry moved, none to 0
    p[p0 == 0.0] = 0.1  # the disturbance inputs and zero knobs (a phase) too
    by_vr = sorted(md.modelVariables, key=lambda v: v.valueReference)
    names = [v.name for c in ("parameter", "input") for v in by_vr if v.causality == c]
    fmu = _instance(path, md, tmp_path)
    fmu.setReal([refs[n] for n in names], list(p))
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.enterContinuousTimeMode()
    cols = _loop_columns(module, md)
    ref = cl.ReferenceLoop(loop, p)
    zs = [z0 * (1.0 + 0.05 * k) + 0.01 * k for k in range(3)]
    # (0.3, zs[1]) after (0, zs[1]): the time alone changes (a reference or disturbance of t)
    for k, (t, z) in enumerate([(0.0, zs[0]), (0.0, zs[1]), (0.3, zs[1]), (0.7, zs[2])]):
        fmu.setTime(t)
        got = _derivatives(fmu, z, set_states=k != 2)
        assert _rel(got, ref.rhs(t, z)) < 1e-9, t
        outs = {k: v[None, :] for k, v in ref.outputs_at(t, z).items()}
        got = np.array(fmu.getReal([refs[c[0]] for c in cols]))
        assert _rel(got, _expected(cols, outs)[0]) < 1e-9, t
    fmu.setReal([refs[names[0]]], [p[0] * 1.5])  # while running: prepared anew
    moved = p.copy()
    moved[0] *= 1.5
    assert _rel(_derivatives(fmu, zs[2]), cl.ReferenceLoop(loop, moved).rhs(0.7, zs[2])) < 1e-9
    fmu.terminate()
    fmu.freeInstance()


def _state_names(md) -> list[str]:
    by_vr = sorted(md.modelVariables, key=lambda v: v.valueReference)
    return [v.name for v in by_vr if v.causality == "local" and not v.name.startswith("der(")]


@pytest.mark.parametrize("module", [m for m in LOOPS if not _stiff(m)])
def test_closed_loop_model_exchange_matches_the_symbolic_loop_to_1e_6(fmus, module):
    """FMPy's CVode on the FMU against the verifier's symbolic loop (CasADi) integrated by
    DOP853, from the FMU's start values: the loop state to 1e-6, and the outputs the symbolic
    loop gives at the FMU's states to 1e-9 (the neuro-fuzzy loops' u amplifies the integrators'
    1e-7 in the states a thousandfold). Appendix D's stiff loops are checked pointwise only:
    FMPy's CVode at 1e-10 takes its step budget within 0.2 ms there."""
    path = str(fmus[0] / f"{module}_loop.fmu")
    md = read_model_description(path)
    setup, case = _verifier_case(module)
    loop = cl.case_loop(setup, case)
    z0, p, _ = _loop_starts(md, _with_inputs(loop.layout, setup.model))
    cols, states = _loop_columns(module, md), _state_names(md)
    T = _short_horizon(module)
    res = simulate_fmu(path, fmi_type="ModelExchange", solver="CVode", stop_time=T,
                       output_interval=T / 100, relative_tolerance=1e-10,
                       output=states + [c[0] for c in cols])  # fmt: skip
    ref = cl.ReferenceLoop(loop, p[: loop.layout.n_p])
    z, z_ref = _outputs(res, states), _symbolic_run(ref, z0, res["time"])
    # relative to each state's size over the run: a neuro-fuzzy weight crossing zero on its
    # way to 500 is not resolved to 1e-6 of its value by CVode at 1e-10
    assert np.max(np.abs(z - z_ref) / np.maximum(1.0, np.abs(z_ref).max(axis=0))) < 1e-6
    expect = _expected(cols, ref.outputs(res["time"], z))
    assert _rel(_outputs(res, [c[0] for c in cols]), expect) < 1e-9


@pytest.mark.parametrize("module", LOOPS)
def test_closed_loop_co_simulation_is_the_drivers_sampled_loop_to_1e_9(fmus, module, tmp_path):
    """Each communication step is one sample of the loop driver's sampled-data method; the
    FMU's sources are the loop module rendered from the loop functions, and its driver run with
    method ``sampled`` (RK4 blocks, one RK4 plant step per sample) from the FMU's start values
    gives the FMU's states and outputs."""
    from modelgen.codegen.loop import closed_loop_functions
    from modelgen.codegen.loop.module import render_loop
    from modelgen.codegen.loop.runtime import compile_loop

    path = fmus[0] / f"{module}_loop.fmu"
    md = read_model_description(str(path))
    recipe = build_targets()[module]
    setup, case = _verifier_case(module)  # its wiring holds no design number: same functions
    loop = closed_loop_functions(setup.scenario, case.controller, disturbance_inputs=True)
    name = f"{module}_loop"
    files = render_loop(loop, name, f"the closed loop of {recipe.origin}").files
    with zipfile.ZipFile(path) as zf:
        for rel in (f"{name}.c", f"{name}.h", f"{name}_driver.c", f"{name}_driver.h"):
            assert zf.read(f"sources/{rel}").decode() == files[rel], rel
    z0, p, refs = _loop_starts(md, loop.layout)
    dt = min(DT, float(md.defaultExperiment.stepSize))
    steps = int(round(min(1.0, 200 * dt) / dt))
    cols, states = _loop_columns(module, md), _state_names(md)
    names = states + [c[0] for c in cols]
    got = _co_simulate(path, md, tmp_path, dt, steps, [refs[n] for n in names])
    run = compile_loop(files, name, loop, tmp_path / name).simulate(
        p, z0, np.arange(steps + 1) * dt, method="sampled", dt=dt, tableau=DEFAULT_INTEGRATOR
    )
    assert run.status == "ok"
    n = len(states)
    assert _rel(got[:, :n], run.z) < 1e-9
    assert _rel(got[:, n:], _expected(cols, run.outputs)) < 1e-9
    # FMPy's own master steps by differences of (k + 1) dt, a few ulp off dt: the same run
    res = simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=steps * dt,
                       output_interval=dt, output=names)  # fmt: skip
    assert len(res) == steps + 1 and _rel(_outputs(res, names), got) < 1e-6


def _co_simulate(path: Path, md, tmp_path: Path, dt: float, steps: int, refs: list[int]):
    """The FMU as Co-Simulation stepped by exactly dt from t_k = k dt (FMPy's wrapper), the
    values of ``refs`` at every communication point, one row each."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave

    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / "cs")),
                    modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="cs")  # fmt: skip
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    rows = [fmu.getReal(refs)]
    for k in range(steps):
        fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
        rows.append(fmu.getReal(refs))
    fmu.terminate()
    fmu.freeInstance()
    return np.array(rows)


def test_a_disturbance_input_is_added_to_the_loops_disturbance(fmus):
    """plant.xi of the thesis-3.5 RDE loop (its scenario has no disturbance of its own) moves
    the loop as the symbolic loop with that disturbance."""
    from modelgen.codegen.loop import closed_loop_functions

    module = "thesis_3_5_rde_stable"
    path = str(fmus[0] / f"{module}_loop.fmu")
    md = read_model_description(path)
    setup, case = _verifier_case(module)
    loop = closed_loop_functions(setup.scenario, case.controller, disturbance_inputs=True)
    z0, p, _ = _loop_starts(md, loop.layout)
    p[-1] = 0.2
    cols = _loop_columns(module, md)
    res = simulate_fmu(path, fmi_type="ModelExchange", solver="CVode", stop_time=1.0,
                       output_interval=0.01, relative_tolerance=1e-10,
                       start_values={"plant.xi": 0.2})  # fmt: skip
    got, ts = _outputs(res, [c[0] for c in cols]), res["time"]
    ref = cl.ReferenceLoop(loop, p)
    assert _rel(got, _expected(cols, ref.outputs(ts, _symbolic_run(ref, z0, ts)))) < 1e-6
    calm = cl.ReferenceLoop(loop, np.append(p[:-1], 0.0))
    assert _rel(got, _expected(cols, calm.outputs(ts, _symbolic_run(calm, z0, ts)))) > 1e-3


def test_a_loop_with_a_reference_of_t_has_its_reference_and_disturbance_knobs(fmus):
    """thesis-6.5: the reference (functions of t) is an output, not a state; the scenario's
    disturbance has its amplitude and phase as parameters, the model's disturbances as inputs."""
    md = read_model_description(str(fmus[0] / "thesis_6_5_neuro_fuzzy_loop.fmu"))
    by = {c: [v.name for v in md.modelVariables if v.causality == c]
          for c in ("local", "input", "output", "parameter")}  # fmt: skip
    assert not [n for n in by["local"] if n.startswith(("reference.", "der(reference."))]
    assert {"reference.x_ref", "reference.z_ref"} <= set(by["output"])
    assert by["input"] == ["plant.tau_E1", "plant.tau_E3"]
    assert by["parameter"][-2:] == ["disturbance.amplitude", "disturbance.phase"]
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    assert (starts["disturbance.amplitude"], starts["disturbance.phase"]) == (1.0, 0.0)


def test_the_thesis_3_5_rde_loop_as_an_fmu_gives_the_verifier_metrics(fmus):
    """The RDE closed loop over the scenario's horizon: FMPy (ME, CVode) against
    `modelgen verify`'s own design, simulation (the symbolic loop by solve_ivp with the
    scenario's method, at its samples) and metric functions."""
    from modelgen.verify.simulate import tracking_metrics

    setup, case = _verifier_case("thesis_3_5_rde_stable")
    sc, model = setup.scenario, setup.model
    ref = cl.ReferenceLoop(cl.case_loop(setup, case), cl.loop_parameters(setup, case))
    traj = cl.simulate_loop(setup, case, ref, "ivp")
    verify = cl.loop_signals(setup, case, traj, ref)["metrics"]

    path = str(fmus[0] / "thesis_3_5_rde_stable_loop.fmu")
    x_names = [f"plant.{s.name}" for s in model.states]
    r_names = [f"reference.{s.name}" for s in sc.reference_states]
    u_names = [f"control.{s.name}" for s in model.inputs]
    res = simulate_fmu(path, fmi_type="ModelExchange", solver="CVode", stop_time=sc.horizon,
                       output_interval=sc.horizon / (len(traj.t) - 1), relative_tolerance=1e-10,
                       output=x_names + r_names + u_names)  # fmt: skip
    assert np.allclose(res["time"], traj.t)
    x, xr, u = (np.column_stack([res[k] for k in ks]) for ks in (x_names, r_names, u_names))
    idx = [[s.name for s in model.states].index(s) for s in sc.section("claims")["states"]]
    ours = tracking_metrics(res["time"], x - xr, u, np.array([]),
                            sc.section("checks")["settling_band"], idx)  # fmt: skip
    for key in ("final_error", "iae", "control_energy"):
        assert ours[key] == pytest.approx(verify[key], rel=1e-5), key
    step = sc.horizon / (len(traj.t) - 1)
    for key in ("settling_time_s", "settling_time_claim_states_s"):
        assert (ours[key] is None) == (verify[key] is None), key
        if ours[key] is not None:
            assert abs(ours[key] - verify[key]) <= step, key


# -- bad input ---------------------------------------------------------------------------------
def test_a_singular_parameter_set_and_a_negative_step_are_errors_with_their_reason(
    fmus, tmp_path, capfd
):
    """The thesis-3.5 RDE loop's prepared parameters divide by lambda_2: with lambda_2 = 0 the
    FMU says so (fmi2Error and a logged reason) instead of returning NaN, and goes on once the
    parameter is valid again; a negative communication step is refused likewise."""
    from fmpy import extract
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    path = fmus[0] / "thesis_3_5_rde_stable_loop.fmu"
    md = read_model_description(str(path))
    refs = {v.name: v.valueReference for v in md.modelVariables}
    lambda_2 = next(float(v.start) for v in md.modelVariables if v.name == "controller.lambda_2")
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / "x")),
                    modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="bad")  # fmt: skip
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    with pytest.raises(FMICallException):
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=-0.01)
    fmu.setReal([refs["controller.lambda_2"]], [0.0])
    with pytest.raises(FMICallException):
        fmu.getReal([refs["control.tau_p"]])
    fmu.setReal([refs["controller.lambda_2"]], [lambda_2])
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)  # prepared again
    assert np.isfinite(fmu.getReal([refs["control.tau_p"]])).all()
    fmu.terminate()
    fmu.freeInstance()
    logged = capfd.readouterr()
    text = logged.out + logged.err
    assert "communication step is negative" in text and "parameters hit a singularity" in text


def test_without_a_compiler_the_fmu_is_source_only_and_a_warning_names_the_compiler(tmp_path):
    warnings: list[str] = []
    options = FmuOptions(out_dir=tmp_path, models=("auv_lateral_2dof",), controllers=(),
                         compiler="modelgen-no-such-cc")  # fmt: skip
    tree = plan_fmus(options, warn=warnings.append)
    assert len(warnings) == 1 and "modelgen-no-such-cc" in warnings[0]
    (tmp_path / "m.fmu").write_bytes(tree["auv_lateral_2dof.fmu"])
    with zipfile.ZipFile(tmp_path / "m.fmu") as zf:
        assert not [n for n in zf.namelist() if n.startswith("binaries/")]
    assert validate_fmu(str(tmp_path / "m.fmu")) == []


def test_without_fmpy_build_fmu_says_so_in_one_line(tmp_path, monkeypatch):
    import importlib.util

    from click.testing import CliRunner

    from modelgen.cli import main

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "fmpy" else real(name, *a))  # fmt: skip
    res = CliRunner().invoke(main, ["build", "--fmu", "--out", str(tmp_path / "o"),
                                    "--model", "auv_lateral_2dof"])  # fmt: skip
    assert res.exit_code == 1
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert lines == ["modelgen: error: modelgen build --fmu needs the FMI 2.0 headers that FMPy "
                     "ships: pip install fmpy"]  # fmt: skip
    assert not (tmp_path / "o").exists()


def _no_values_model():
    import sympy as sp

    from modelgen.model.model import Model

    z, k = sp.symbols("z k", real=True)
    return Model("no_values", (z,), (), (), (k,), sp.Matrix([-k * z]), sp.zeros(1, 0),
                 sp.zeros(1, 0), sp.zeros(0, 1), ())  # fmt: skip


def test_a_model_without_parameter_values_is_skipped_with_a_warning_in_a_catalog_build(
    tmp_path, monkeypatch
):
    import modelgen.model.catalog as catalog

    real = catalog.load_model
    monkeypatch.setattr(catalog, "model_names", lambda: ("no_values", "auv_lateral_2dof"))
    monkeypatch.setattr(
        catalog,
        "load_model",
        lambda name: _no_values_model() if name == "no_values" else real(name),
    )
    warnings: list[str] = []
    tree = plan_fmus(FmuOptions(out_dir=tmp_path, controllers=()), warn=warnings.append)
    assert sorted(k for k in tree if k.endswith(".fmu")) == ["auv_lateral_2dof.fmu"]
    assert len(warnings) == 1 and warnings[0].startswith("no_values: no FMU")
    assert "no value for k" in warnings[0]


def test_a_model_without_parameter_values_is_an_error_when_named():
    from modelgen.codegen.fmu import model_fmu_source
    from modelgen.errors import ModelgenError

    with pytest.raises(ModelgenError, match="'no_values' has no value for k"):
        model_fmu_source(_no_values_model())


def test_the_fmu_folder_is_modelgen_s_own(fmus, tmp_path):
    from modelgen.errors import ModelgenError

    (tmp_path / "mine.txt").write_text("a user's file")
    with pytest.raises(ModelgenError, match="refusing to replace"):
        run_fmu_build(FmuOptions(out_dir=tmp_path, models=("auv_lateral_2dof",), controllers=()))
    assert "auv_lateral_2dof.fmu" in json.loads((fmus[0] / "manifest.json").read_text())["files"]


def test_the_cli_writes_the_folder_and_check_finds_it_up_to_date(tmp_path):
    from click.testing import CliRunner

    from modelgen.cli import main

    args = ["build", "--fmu", "--out", str(tmp_path / "o"), "--model", "auv_lateral_2dof"]
    first = CliRunner().invoke(main, args)
    assert first.exit_code == 0, first.output
    assert "1 FMU(s)" in first.output
    assert CliRunner().invoke(main, [*args, "--check"]).exit_code == 0
    (tmp_path / "o" / "auv_lateral_2dof.fmu").write_bytes(b"stale")
    stale = CliRunner().invoke(main, [*args, "--check"])
    assert stale.exit_code == 1 and "auv_lateral_2dof.fmu" in stale.output
    float_build = CliRunner().invoke(main, [*args, "--precision", "float"])
    assert float_build.exit_code == 1 and "double precision only" in float_build.output
