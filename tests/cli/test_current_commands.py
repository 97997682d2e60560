"""`--current SPEED,DIR` on `simulate` and `linearize`: a vehicle in a current, end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from click.testing import CliRunner
from scipy.integrate import solve_ivp

from modelgen.cli import main
from modelgen.model.catalog import load_model
from modelgen.model.params import parameters_for
from tests.codegen.conftest import require_compiler

MODEL = str(Path(__file__).resolve().parents[2] / "examples" / "thesis_auv.toml")
CURRENT = f"{MODEL}#thesis_earth_4dof_current"


def run(*args):
    return CliRunner().invoke(main, list(map(str, args)))


def final_state(path: Path) -> dict[str, float]:
    return json.loads(path.read_text())["final"]["state"]


def test_a_vehicle_moving_with_the_water_drifts_with_it(tmp_path):
    """nu_r = 0: no hydrodynamic force, so the earth-frame velocity stays the current's, whatever
    the heading; x(T) = V_c cos(beta_c) T, y(T) = V_c sin(beta_c) T."""
    speed, direction, seconds = 0.1, 30.0, 10.0
    vx, vy = speed * math.cos(math.radians(direction)), speed * math.sin(math.radians(direction))
    summary = tmp_path / "s.json"
    result = run("simulate", CURRENT, "--current", f"{speed},{direction}", "--x0", f"xdot={vx!r}",
                 "--x0", f"ydot={vy!r}", "--x0", "psi=0.7", "--seconds", seconds,
                 "--backend", "numpy", "--json", summary)  # fmt: skip
    assert result.exit_code == 0, result.output
    state = final_state(summary)
    assert abs(state["x"] - vx * seconds) < 1e-12 and abs(state["y"] - vy * seconds) < 1e-12
    assert json.loads(summary.read_text())["current"]["speed"] == speed


def independent_final_state(speed: float, direction_deg: float, seconds: float) -> np.ndarray:
    """DOP853 at 1e-12 on the model's own rhs (no generated code), from rest under X = 1."""
    m = load_model(CURRENT)
    values = {**parameters_for(m, None), "V_c": speed, "beta_c": math.radians(direction_deg)}
    subs = {**dict(zip(m.inputs, [1, 0, 0, 0], strict=True)), **{d: 0 for d in m.disturbances},
            **{s: values[s.name] for s in m.parameters}}  # fmt: skip
    f = sp.lambdify((m.states,), list(m.rhs.xreplace(subs)), "numpy")
    sol = solve_ivp(lambda t, x: np.array(f(x), float), (0, seconds), np.zeros(m.n_states),
                    method="DOP853", rtol=1e-12, atol=1e-12)  # fmt: skip
    return sol.y[:, -1]


def test_the_c_driver_takes_the_current_through_p(tmp_path):
    require_compiler("gcc")
    summary, still = tmp_path / "s.json", tmp_path / "still.json"
    args = ("simulate", CURRENT, "--input", "X=1", "--seconds", 5, "--backend", "c")
    assert run(*args, "--current", "0.3,120", "--json", summary).exit_code == 0
    assert run(*args, "--json", still).exit_code == 0
    got = np.array(list(final_state(summary).values()))
    want = independent_final_state(0.3, 120.0, 5.0)
    assert np.max(np.abs(got - want)) < 1e-6  # RK4 at dt = 0.02 s (test_simulate_commands.py)
    # still water: the thrust along x leaves y = 0; the current moves the vehicle off it
    assert final_state(still)["y"] == 0.0 and abs(final_state(summary)["y"]) > 0.01


def test_linearize_in_a_current_reports_it_and_differs_from_still_water():
    point = "psi=0.4,xdot=0.2"
    moving = run("linearize", CURRENT, "--at", point, "--current", "0.5,90", "--json")
    still = run("linearize", CURRENT, "--at", point, "--json")
    assert moving.exit_code == 0 and still.exit_code == 0, moving.output
    a, b = json.loads(moving.stdout), json.loads(still.stdout)
    assert a["current"] == {"speed": 0.5, "direction_deg": 90.0, "vertical_deg": 0.0}
    assert "current" in b and b["current"]["speed"] == 0.0  # the file's still water, reported
    assert np.max(np.abs(np.array(a["A"]) - np.array(b["A"]))) > 1e-3


@pytest.mark.parametrize(
    ("model", "value", "message"),
    [
        (CURRENT, "-0.1,0", "speed must be finite and >= 0"),
        (CURRENT, "inf,0", "speed must be finite"),
        (CURRENT, "0.1,nan", "direction must be finite"),
        (CURRENT, "0.1", "expected SPEED,DIR"),
        (CURRENT, "fast,0", "SPEED and DIR must be numbers"),
        (f"{MODEL}#thesis_earth_4dof", "0.1,0", "the model has no current"),
    ],
)
def test_bad_current_is_one_line_and_writes_nothing(tmp_path, model, value, message):
    summary = tmp_path / "s.json"
    result = run("simulate", model, "--current", value, "--seconds", 1, "--backend", "numpy",
                 "--json", summary)  # fmt: skip
    assert result.exit_code != 0
    lines = result.output.strip().splitlines()
    assert message in lines[-1] and "--current" in lines[-1] and "Traceback" not in result.output
    assert not summary.exists()


def test_verify_model_checks_the_generated_code_in_a_current(tmp_path):
    """The file's set is still water; the equivalence samples V_c, beta_c, alpha_c over their
    documented ranges anyway, so the current's terms are compared too."""
    require_compiler("gcc")
    report = tmp_path / "r.json"
    result = run("verify", "--model", CURRENT, "--no-float", "--compiler", "gcc",
                 "--json", report)  # fmt: skip
    assert result.exit_code == 0, result.output
    data = json.loads(report.read_text())
    assert data["passed"]
    names = [s.name for s in load_model(CURRENT).parameters]
    rhs = [e for e in data["equivalence"] if e["function"] == "rhs"]
    assert rhs and all(e["points"] > 0 for e in rhs)
    assert all(e["worst_input"]["p"][names.index("V_c")] > 0 for e in rhs)
