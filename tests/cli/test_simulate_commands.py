"""`modelgen simulate`: a vehicle's open loop from the command line, its plot, table and summary.

The table is checked against a path that shares no generated code: SciPy's DOP853 at
rtol = atol = 1e-12 on the model's own rhs (SymPy's lambdify of f + G u(t)). The tolerances are
the integrators' errors at these steps, measured with a margin: RK4 at dt = 0.02 s is fourth
order, its global error over 20 s here is about 2e-8 (tolerance 1e-6); the driver's
Dormand-Prince at rtol 1e-6 ends about 2e-6 off (tolerance 1e-4).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest
import sympy as sp
from click.testing import CliRunner
from scipy.integrate import solve_ivp

from modelgen.cli import main
from modelgen.model.catalog import load_model
from modelgen.model.params import parameters_for
from tests.codegen.conftest import require_compiler

VEHICLE = Path(__file__).resolve().parents[2] / "examples" / "remus100.toml"
INPUTS = ("--input", "X=10", "--input", "N=0.5*sin(t)", "--x0", "u=1.5", "--x0", "psi=pi/4")
TOLERANCE = {"rk4": 1e-6, "dopri5": 1e-4}


def run(*args):
    return CliRunner().invoke(main, ["simulate", *map(str, args)])


def independent_final_state(seconds: float) -> np.ndarray:
    """The vehicle's state at ``seconds`` by SciPy's DOP853 on the model's rhs (no generated
    code), from x0 = (psi = pi/4, u = 1.5) under X = 10, N = sin(t)/2."""
    m = load_model(str(VEHICLE))
    values = parameters_for(m, None)
    t = sp.Symbol("t", real=True)
    u = [10, 0, 0, 0, 0, sp.sin(t) / 2]
    subs = {**dict(zip(m.inputs, u, strict=True)), **{d: 0 for d in m.disturbances},
            **{s: values[s.name] for s in m.parameters}}  # fmt: skip
    f = sp.lambdify((t, m.states), list(m.rhs.xreplace(subs)), "numpy")
    x0 = np.zeros(m.n_states)
    x0[5], x0[6] = np.pi / 4, 1.5
    sol = solve_ivp(lambda tt, x: np.array(f(tt, x), dtype=float), (0, seconds), x0,
                    method="DOP853", rtol=1e-12, atol=1e-12)  # fmt: skip
    return sol.y[:, -1]


@pytest.mark.parametrize("integrator", ["rk4", "dopri5"])
def test_simulate_writes_the_plot_and_a_table_ending_in_the_true_state(tmp_path, integrator):
    require_compiler("gcc")
    plot, table, summary = tmp_path / "run.png", tmp_path / "run.parquet", tmp_path / "s.json"
    result = run(VEHICLE, *INPUTS, "--seconds", 20, "--dt", 0.02, "--integrator", integrator,
                 "--plot", plot, "--table", table, "--json", summary)  # fmt: skip
    assert result.exit_code == 0, result.output
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = pq.read_table(table).to_pydict()
    states = [s.name for s in load_model(str(VEHICLE)).states]
    assert len(data["t"]) == 1001 and data["t"][-1] == pytest.approx(20.0, abs=1e-12)
    last = np.array([data[n][-1] for n in states])
    np.testing.assert_allclose(last, independent_final_state(20.0), atol=TOLERANCE[integrator])
    out = json.loads(summary.read_text())
    assert out["backend"] == "c (gcc)" and out["status"] == "ok" and out["path"] == "3-D"
    assert [out["final"]["state"][n] for n in states] == last.tolist()
    assert out["extremes"]["u"]["max"] == max(data["u"])
    assert data["N"][-1] == pytest.approx(0.5 * np.sin(20.0), rel=1e-14)


def test_the_numpy_backend_gives_the_c_table(tmp_path):
    """Without a compiler the same loop runs on its numpy module: the same steps."""
    require_compiler("gcc")
    tables = {}
    for backend in ("c", "numpy"):
        tables[backend] = tmp_path / f"{backend}.csv"
        summary = tmp_path / f"{backend}.json"
        result = run(VEHICLE, *INPUTS, "--seconds", 2, "--backend", backend,
                     "--table", tables[backend], "--json", summary)  # fmt: skip
        assert result.exit_code == 0, result.output
    c, py = (np.array(list(pcsv.read_csv(tables[k]).to_pydict().values()))
             for k in ("c", "numpy"))  # fmt: skip
    np.testing.assert_allclose(py, c, rtol=1e-11, atol=1e-11)
    assert json.loads((tmp_path / "numpy.json").read_text())["backend"] == "numpy"


def test_the_envelope_is_the_files_ranges(tmp_path):
    """A vehicle file declaring [ranges] u = [0, 1.8]: the run leaves it where the table first
    shows u above 1.8."""
    require_compiler("gcc")
    vehicle = tmp_path / "remus.toml"
    vehicle.write_text(VEHICLE.read_text() + "\n[ranges]\nu = [0.0, 1.8]\n")
    table, summary = tmp_path / "t.csv", tmp_path / "s.json"
    result = run(vehicle, *INPUTS, "--seconds", 10, "--table", table, "--json", summary)
    assert result.exit_code == 0, result.output
    data = pcsv.read_csv(table).to_pydict()
    first = next(t for t, u in zip(data["t"], data["u"], strict=True) if u > 1.8)
    env = json.loads(summary.read_text())["envelope"]
    assert env["left"] is True and env["states"]["u"]["first_exit_t"] == first
    assert "u" not in env["unbounded"] and "x" in env["unbounded"]


def test_a_planar_model_draws_a_planar_path_as_svg(tmp_path):
    require_compiler("gcc")
    plot = tmp_path / "lateral.svg"
    result = run("auv_lateral_2dof", "--input", "X=1", "--seconds", 1, "--plot", plot,
                 "--json", "-")  # fmt: skip
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["path"] == "planar x-z"
    assert plot.read_text().lstrip().startswith("<?xml")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--input", "Q=1"), "--input 'Q' is not an input of remus100_6dof"),
        (("--x0", "speed=1"), "--x0 'speed' is not a state of remus100_6dof"),
        (("--input", "X=speed*t"), "undeclared name 'speed'"),
        (("--input", "X=1/0"), "undefined (division by zero?)"),
        (("--input", "X=log(t)"), "not finite at t = 0 s"),
        (("--x0", "u=exp(1000)"), "not a finite real number"),
        (("--plot", "missing/run.png"), "folder 'missing' does not exist"),
        (("--plot", "run.jpg"), "give a .png or .svg file"),
        (("--table", "run.dat"), "give --format"),
        (("--seconds", 1, "--dt", 0.3), "not a whole number"),
        (("--input", "X"), "expected NAME=EXPR"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    result = run(VEHICLE, "--seconds", 1, "--table", "t.csv", "--json", "s.json", *args)
    assert result.exit_code == 1
    lines = [ln for ln in result.output.splitlines() if ln.startswith("modelgen: error")]
    assert len(lines) == 1 and message in lines[0], result.output
    assert list(tmp_path.iterdir()) == []
