"""FMI 2.0 export (issue 17): FMPy validates every FMU and simulates it as Model Exchange (CVode)
and as Co-Simulation; the results match modelgen's numpy reference, and the thesis-3.5 RDE
closed loop run as an FMU gives `modelgen verify`'s metrics.

FMPy is a test dependency (the ``test`` extra): a missing FMPy fails here, it is not skipped.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from modelgen.codegen.backends.numpy import load_numpy_module
from modelgen.codegen.controllers import build_targets, controller_structure, reference_functions
from modelgen.codegen.fmu import FmuOptions, fmi_name, plan_fmus, run_fmu_build
from modelgen.codegen.integrators import DEFAULT_INTEGRATOR, reference_step, tableau
from modelgen.controllers.base import (
    CONTROL_FUNCTION,
    Role,
    derivative_function,
    initial_value_field,
)
from modelgen.model.catalog import get_model, model_names
from modelgen.resources import repository_root

GENERATED = repository_root() / "generated"
MODELS = [m for m in model_names() if m != "fossen_6dof"]  # no parameter values: no FMU
# the closed loops the FMU backend expresses: a reference ODE (appendix D's functions of t are
# refused, see test_a_loop_with_a_reference_of_t_is_refused_in_one_line)
LOOPS = sorted(m for m, r in build_targets().items()
               if m.startswith(("thesis_3_5", "thesis_4_5")))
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
    tree = plan_fmus(FmuOptions(out_dir=fmus[0], models=("auv_lateral_2dof",), controllers=()))
    assert tree["auv_lateral_2dof.fmu"] == (fmus[0] / "auv_lateral_2dof.fmu").read_bytes()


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


# -- closed loops: the same comparisons, with the generated controller and plant ------------
def _loop_rhs(module: str, md):
    """The closed loop f(z) from the generated numpy plant and controller, the reference from
    its symbolic definition; parameters and z0 are the FMU's start values."""
    from modelgen.verify.closed_loop import ReferenceBackend

    recipe = build_targets()[module]
    ctrl = controller_structure(recipe)
    from modelgen.controllers.scenario import load_scenario

    sc = load_scenario(recipe.scenario)
    model = sc.model()
    n = model.n_states
    plant = load_numpy_module(GENERATED / model.name / f"{model.name}.py")
    cmod = load_numpy_module(GENERATED / "controllers" / module / f"{module}.py")
    ref = ReferenceBackend(reference_functions(sc))
    starts = _values(md, "parameter")
    params, off = {}, 0
    for a in ctrl.parameters:
        params[a.name] = np.array([starts[f"controller.{s.name}"] for s in a.stored()])
    blocks, off = [], 2 * n
    for b in ctrl.state_blocks:
        blocks.append((b.name, off, b.size))
        off += b.size
    fns = {f.name: f for f in ctrl.functions()}
    d0 = np.zeros(model.n_disturbances)

    def signals(z: np.ndarray) -> dict[Role, np.ndarray]:
        xr = z[n : 2 * n]
        out = {Role.PLANT_STATE: z[:n], Role.REFERENCE: xr,
               Role.REFERENCE_DOT: ref("reference_rhs", xr)}  # fmt: skip
        if model.outputs:  # y = h(x), independent of u
            u0 = np.zeros(model.n_inputs)
            out[Role.PLANT_OUTPUT] = np.asarray(plant.output(z[:n], u0, d0)).reshape(-1)
        return out

    def call(name: str, z: np.ndarray) -> np.ndarray:
        by_role = signals(z)
        values = {s.arg.name: by_role[s.role] for s in ctrl.signals} | params
        values |= {b: z[o : o + size] for b, o, size in blocks}
        args = [values[a.name] for a in fns[name].inputs]
        return np.asarray(getattr(cmod, name)(*args)).reshape(-1)

    def f(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The continuous closed loop's derivative, and u."""
        u = call(CONTROL_FUNCTION, z)
        parts = [plant.rhs(z[:n], u, d0), signals(z)[Role.REFERENCE_DOT]]
        parts += [call(derivative_function(b), z) for b, _, _ in blocks]
        return np.concatenate(parts), u

    def sample(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One controller sample with the generated numpy ``step`` (or the output law): the
        held u and the controller's next state."""
        if not blocks:
            return call(CONTROL_FUNCTION, z), z[2 * n :]
        state = {b: z[o : o + size].copy() for b, o, size in blocks}
        prm = params | {initial_value_field(b): z[o : o + size] for b, o, size in blocks}
        by_role = signals(z)
        u = cmod.step(state, prm, *[by_role[s.role] for s in ctrl.signals], DT)
        return np.asarray(u).reshape(-1), np.concatenate([state[b] for b, _, _ in blocks])

    def plant_rhs(zp: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.concatenate([plant.rhs(zp[:n], u, d0), ref("reference_rhs", zp[n:])])

    def measured(z: np.ndarray) -> np.ndarray:
        return np.asarray(plant.output(z[:n], np.zeros(model.n_inputs), d0)).reshape(-1)

    f.sample, f.plant_rhs, f.measured = sample, plant_rhs, measured
    states = [v for v in md.modelVariables if v.causality == "local" and v.start is not None]
    z0 = np.array([float(v.start) for v in states])
    y = [f"plant.{o}" for o in model.outputs] + [f"control.{s.name}" for s in model.inputs]
    return f, z0, n, y


def _loop_outputs(f, z: np.ndarray, n: int) -> np.ndarray:
    return np.concatenate([f.measured(z), f(z)[1]])  # the plant's y = h(x), then u


@pytest.mark.parametrize("module", LOOPS)
def test_closed_loop_model_exchange_matches_the_reference_to_1e_6(fmus, module):
    path = str(fmus[0] / f"{module}_loop.fmu")
    md = read_model_description(path)
    f, z0, n, names = _loop_rhs(module, md)
    res = simulate_fmu(path, fmi_type="ModelExchange", solver="CVode", stop_time=1.0,
                       output_interval=DT, relative_tolerance=1e-10)  # fmt: skip
    ref = solve_ivp(lambda t, z: f(z)[0], (0.0, 1.0), z0, method="DOP853", t_eval=res["time"],
                    rtol=1e-12, atol=1e-12)  # fmt: skip
    expect = np.array([_loop_outputs(f, z, n) for z in ref.y.T])
    assert np.max(np.abs(_outputs(res, names) - expect)) < 1e-6


@pytest.mark.parametrize("module", LOOPS)
def test_closed_loop_co_simulation_is_the_sampled_loop_to_1e_9(fmus, module):
    """Each communication step: the generated numpy ``step`` (or output law) samples the
    controller, then RK4 moves the plant and reference with u held."""
    path = str(fmus[0] / f"{module}_loop.fmu")
    md = read_model_description(path)
    f, z0, n, names = _loop_rhs(module, md)
    res = simulate_fmu(path, fmi_type="CoSimulation", stop_time=1.0, output_interval=DT)
    method, z, expect = tableau(DEFAULT_INTEGRATOR), z0, [_loop_outputs(f, z0, n)]
    for _ in range(len(res) - 1):  # sample the controller, then the plant with u held
        u, ctrl_next = f.sample(z)
        zp = reference_step(method, lambda b, u=u: {"p": f.plant_rhs(b["p"], u)},
                            {"p": z[: 2 * n]}, DT)["p"]  # fmt: skip
        z = np.concatenate([zp, ctrl_next])
        expect.append(_loop_outputs(f, z, n))
    expect = np.array(expect)
    # 1e-9 relative to the output's size (the chapter 4 loop's u reaches 2e3)
    assert np.max(np.abs(_outputs(res, names) - expect) / np.maximum(1.0, np.abs(expect))) < 1e-9


def test_the_thesis_3_5_rde_loop_as_an_fmu_gives_the_verifier_metrics(fmus):
    """The RDE closed loop over the scenario's horizon: FMPy (ME, CVode) against
    `modelgen verify`'s own design, simulation (``simulate``: its solver and samples) and
    metric functions."""
    from modelgen.codegen.standard import model_functions
    from modelgen.controllers.scenario import load_scenario
    from modelgen.verify.closed_loop import (
        ReferenceBackend,
        ReferenceSignals,
        ScenarioSetup,
        design_case,
        evaluate_signals,
        simulate,
    )
    from modelgen.verify.simulate import tracking_metrics

    sc = load_scenario("thesis-3.5")
    model = sc.model()
    n = model.n_states
    setup = ScenarioSetup(sc, model, sc.x0, sc.xr0, None, ReferenceSignals(sc, n),
                          lambda t: np.zeros(model.n_disturbances), [],
                          context=sc.design_context())  # fmt: skip
    case, reason = design_case(sc.case("rde_stable"), sc, setup.context, 2 * n)
    assert reason is None
    plant = ReferenceBackend(model_functions(model, ("rhs", "output")))
    ctrl = ReferenceBackend(case.functions)
    traj = simulate(setup, case, plant, ctrl)
    verify = evaluate_signals(setup, case, traj, ctrl, plant)["metrics"]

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


def test_a_loop_with_a_reference_of_t_is_refused_in_one_line():
    from modelgen.codegen.fmu import UnsupportedLoop, loop_fmu_source

    recipe = build_targets()["thesis_appD_backstepping_true_velocity"]
    with pytest.raises(UnsupportedLoop, match="needs a reference ODE"):
        loop_fmu_source(recipe)
