"""FMI 3.0 export (issue 32) and units on every model variable: `--fmi-version 3` builds FMUs that
FMPy validates and simulates, with the FMI 2.0 FMUs' variables and value references, agreeing
with them and with the generated numpy module at test_fmu.py's tolerances. One model and one
closed loop (appendix D's, whose reference is a function of t) are built in both versions.

FMPy is a test dependency (the ``test`` extra): a missing FMPy fails here, it is not skipped.
"""

from __future__ import annotations

import ctypes
import zipfile
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from modelgen.cli import main
from modelgen.codegen.controllers import build_targets
from modelgen.codegen.fmu import (
    FMI_VERSIONS,
    compile_fmu,
    derivative_unit,
    loop_fmu_source,
    model_fmu_source,
    render_fmu,
    zip_fmu,
)
from modelgen.codegen.integrators import DEFAULT_INTEGRATOR, reference_step, tableau
from modelgen.model.catalog import get_model
from tests.codegen.test_fmu import DT, _model_case, _outputs

MODEL = "auv_lateral_2dof"
LOOP = "thesis_appD_backstepping_sta"  # a reference of t, its functions inside the FMU
NAMES = (MODEL, f"{LOOP}_loop")


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict[str, Path]:
    """The model's and the loop's FMUs in FMI 2.0 and 3.0, by version ("2", "3"): each
    FmuSource made once (the loop's design is most of the time), rendered, compiled and zipped
    as ``plan_fmus`` does for each version (the CLI test below runs the whole build)."""
    recipe = build_targets()[LOOP]
    sources = [model_fmu_source(get_model(MODEL)), loop_fmu_source(recipe)]
    out = {}
    for version in ("2", "3"):
        folder = tmp_path_factory.mktemp(f"fmi{version}")
        platform = FMI_VERSIONS[version].platform
        for src in sources:
            files = render_fmu(src, fmi=version)
            members = {k: v.encode() for k, v in files.items()}
            members[f"binaries/{platform}/{src.identifier}.so"] = compile_fmu(
                src.identifier, files, "gcc", version)  # fmt: skip
            (folder / f"{src.identifier}.fmu").write_bytes(zip_fmu(members))
        out[version] = folder
    return out


def _path(built, version: str, name: str) -> str:
    return str(built[version] / f"{name}.fmu")


@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validates_the_fmi3_fmu_with_its_binary_and_build_description(built, name):
    path = _path(built, "3", name)
    assert validate_fmu(path) == []
    md = read_model_description(path)
    assert md.fmiVersion == "3.0" and md.modelExchange and md.coSimulation
    with zipfile.ZipFile(path) as zf:
        members = zf.namelist()
    assert f"binaries/x86_64-linux/{name}.so" in members
    assert {f"sources/{name}_fmi3.c", "sources/buildDescription.xml"} <= set(members)
    assert not any(m.endswith("fmi3Functions.h") for m in members)  # the importer brings them


@pytest.mark.parametrize("name", NAMES)
def test_fmi3_keeps_the_fmi2_variables_and_value_references_and_adds_time(built, name):
    v2 = read_model_description(_path(built, "2", name))
    v3 = read_model_description(_path(built, "3", name))

    def table(md):
        return [(v.name, v.valueReference, v.causality, v.unit, v.start)
                for v in md.modelVariables if v.causality != "independent"]  # fmt: skip

    assert table(v3) == table(v2)
    (time,) = [v for v in v3.modelVariables if v.causality == "independent"]
    assert time.name == "time" and time.valueReference == len(v2.modelVariables)
    assert v3.guid != v2.guid  # the version is part of the token's hash


def _simulate(built, version: str, name: str, kind: str, stop: float, dt: float, start=None):
    solver = {"solver": "CVode", "relative_tolerance": 1e-10} if kind == "ModelExchange" else {}
    return simulate_fmu(_path(built, version, name), fmi_type=kind, stop_time=stop,
                        output_interval=dt, start_values=start or {}, **solver)  # fmt: skip


def test_the_fmi3_model_exchange_matches_the_numpy_reference_to_1e_6(built):
    md = read_model_description(_path(built, "3", MODEL))
    model, mod, start, x0, args = _model_case(MODEL, md)
    res = _simulate(built, "3", MODEL, "ModelExchange", 1.0, DT, start)
    ref = solve_ivp(lambda t, x: mod.rhs(x, *args), (0.0, 1.0), x0, method="DOP853",
                    t_eval=res["time"], rtol=1e-12, atol=1e-12)  # fmt: skip
    y_ref = np.array([mod.output(x, *args) for x in ref.y.T])
    assert np.max(np.abs(_outputs(res, model.outputs) - y_ref)) < 1e-6


def test_the_fmi3_co_simulation_is_the_integrator_step_to_1e_9(built):
    md = read_model_description(_path(built, "3", MODEL))
    model, mod, start, x0, args = _model_case(MODEL, md)
    res = _simulate(built, "3", MODEL, "CoSimulation", 1.0, DT, start)
    method, x, ys = tableau(DEFAULT_INTEGRATOR), x0, [mod.output(x0, *args)]
    for _ in range(len(res) - 1):
        x = reference_step(method, lambda b: {"x": mod.rhs(b["x"], *args)}, {"x": x}, DT)["x"]
        ys.append(mod.output(x, *args))
    assert np.max(np.abs(_outputs(res, model.outputs) - np.array(ys))) < 1e-9


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


@pytest.mark.parametrize(("name", "kind"), [(MODEL, "ModelExchange"), (MODEL, "CoSimulation"),
                                            (f"{LOOP}_loop", "CoSimulation")])  # fmt: skip
def test_fmi3_and_fmi2_runs_agree_to_1e_9(built, name, kind):
    """The same generated calls under both wrappers: the outputs agree (CoSimulation: the same
    arithmetic; Model Exchange: CVode at 1e-10 on the same right-hand side). The loop runs 200
    of its scenario's fixed steps (appendix D: 10 us)."""
    md = read_model_description(_path(built, "3", name))
    outs = [v.name for v in md.modelVariables if v.causality == "output"]
    start = _model_case(MODEL, md)[2] if name == MODEL else {}
    dt = DT if name == MODEL else float(md.defaultExperiment.stepSize)
    stop = 1.0 if name == MODEL else 200 * dt
    a = _outputs(_simulate(built, "2", name, kind, stop, dt, start), outs)
    b = _outputs(_simulate(built, "3", name, kind, stop, dt, start), outs)
    assert a.shape == b.shape == (int(round(stop / dt)) + 1, len(outs)) and _rel(b, a) < 1e-9


def _model_exchange_point(path: str, version: str, t: float, z: np.ndarray) -> np.ndarray:
    """The derivatives and outputs of a Model Exchange instance at (t, z), by FMPy's API."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Model
    from fmpy.fmi3 import FMU3Model

    md = read_model_description(path)
    cls = FMU3Model if version == "3" else FMU2Model
    fmu = cls(guid=md.guid, unzipDirectory=extract(path),
              modelIdentifier=md.modelExchange.modelIdentifier, instanceName="p")  # fmt: skip
    fmu.instantiate()
    if version == "2":
        fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    n = len(z)
    fmu.setTime(t)
    fmu.setContinuousStates((ctypes.c_double * n)(*z), n)
    der = (ctypes.c_double * n)()
    (fmu.getContinuousStateDerivatives if version == "3" else fmu.getDerivatives)(der, n)
    refs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    outs = (fmu.getFloat64 if version == "3" else fmu.getReal)(refs)
    fmu.terminate()
    fmu.freeInstance()
    return np.concatenate([np.array(der), np.array(outs)])


def test_the_loops_fmi3_and_fmi2_model_exchange_agree_pointwise(built):
    """Appendix D's loop is too stiff for FMPy's CVode at 1e-10 (test_fmu.py checks it
    pointwise too): its derivatives and outputs at several (t, z), the reference of t moving."""
    name = f"{LOOP}_loop"
    md = read_model_description(_path(built, "3", name))
    z0 = np.array([float(v.start) for v in md.modelVariables
                   if v.causality == "local" and not v.name.startswith("der(")])  # fmt: skip
    rng = np.random.default_rng(32)
    for t in (0.0, 0.37, 2.5):
        z = z0 + 0.1 * rng.standard_normal(len(z0))
        a = _model_exchange_point(_path(built, "2", name), "2", t, z)
        b = _model_exchange_point(_path(built, "3", name), "3", t, z)
        assert np.isfinite(a).all() and np.array_equal(a, b), t


@pytest.mark.parametrize("version", ["2", "3"])
def test_every_model_variable_carries_its_unit(built, version):
    """States, derivatives, inputs, outputs and parameters: the model's units; an output that
    measures one state has that state's unit, a derivative its state's unit per second."""
    model = get_model(MODEL)
    units = model.unit_map
    md = read_model_description(_path(built, version, MODEL))
    by = {v.name: v.unit for v in md.modelVariables}
    assert all(by[n] for n in by), [n for n in by if not by[n]]
    for s in (*model.states, *model.inputs, *model.disturbances, *model.parameters):
        assert by[s.name] == units[s.name], s.name
    for out, expr in zip(model.outputs, model.h, strict=True):
        assert by[out] == units[str(expr)]  # y_x = x, y_xdot = xdot, ...
    assert by["der(x)"] == "m/s" and by["der(xdot)"] == "m/s^2"
    assert {u.name for u in md.unitDefinitions} == {u for u in by.values() if u}


@pytest.mark.parametrize("version", ["2", "3"])
def test_the_loops_plant_outputs_and_reference_carry_the_plant_units(built, version):
    md = read_model_description(_path(built, version, f"{LOOP}_loop"))
    by = {v.name: v.unit for v in md.modelVariables}
    units = get_model("auv_earth_4dof").unit_map
    assert by["plant.y_x"] == units["x"] == "m" and by["plant.y_psidot"] == units["psidot"]
    assert by["reference.x_ref"] == by["reference.z_ref"] == "m"
    assert by["controller.m"] == units["m"]  # the design's copy of the plant's mass
    assert by["der(plant.xdot)"] == derivative_unit(units["xdot"]) == "m/s^2"


def test_derivative_units_add_one_power_of_seconds():
    assert [derivative_unit(u) for u in ("m", "rad/s", "m/s^2", "N m", "")] == [
        "m/s", "rad/s^2", "m/s^3", "N m/s", ""]  # fmt: skip


def test_the_cli_builds_fmi3_and_check_finds_it_up_to_date(tmp_path):
    args = ["build", "--fmu", "--fmi-version", "3", "--model", MODEL, "--out", str(tmp_path / "o")]
    first = CliRunner().invoke(main, args)
    assert first.exit_code == 0, first.output
    assert "1 FMU(s)" in first.output
    assert CliRunner().invoke(main, [*args, "--check"]).exit_code == 0  # byte-identical
    fmi2 = CliRunner().invoke(main, [*args[:2], *args[4:], "--check"])  # a bare --fmu: FMI 2.0
    assert fmi2.exit_code == 1 and f"{MODEL}.fmu" in fmi2.output


@pytest.mark.parametrize(("args", "message"), [
    (["--fmu", "--fmi-version", "4"], "--fmi-version '4': unknown FMI version; known: 2, 3"),
    (["--fmi-version", "3"], "--fmi-version applies to --fmu builds"),
])  # fmt: skip
def test_a_bad_fmi_version_is_one_line_and_nothing_is_written(tmp_path, args, message):
    out = tmp_path / "o"
    res = CliRunner().invoke(main, ["build", *args, "--model", MODEL, "--out", str(out)])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code != 0 and len(lines) == 1 and message in lines[0], res.output
    assert not out.exists()


def test_a_source_only_fmi3_fmu_validates_with_its_build_description(tmp_path):
    """Without a compiler: no binaries/, and FMPy's validation (which reads
    sources/buildDescription.xml against the FMI 3.0 schema) finds no problem."""
    from modelgen.codegen.fmu import FmuOptions, plan_fmus

    warnings: list[str] = []
    options = FmuOptions(out_dir=tmp_path / "o", models=(MODEL,), controllers=(),
                         compiler="modelgen-no-such-cc", fmi_version="3")  # fmt: skip
    tree = plan_fmus(options, warn=warnings.append)
    assert len(warnings) == 1 and "binaries/x86_64-linux" in warnings[0]
    (tmp_path / "m.fmu").write_bytes(tree[f"{MODEL}.fmu"])
    with zipfile.ZipFile(tmp_path / "m.fmu") as zf:
        members = zf.namelist()
    assert "sources/buildDescription.xml" in members
    assert not [n for n in members if n.startswith("binaries/")]
    assert validate_fmu(str(tmp_path / "m.fmu")) == []
