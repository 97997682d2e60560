"""`modelgen list` and `modelgen show`: the JSON contract and one-line errors."""

import json
import subprocess
import sys

import pytest
import sympy as sp
from click.testing import CliRunner

from modelgen.cli import main
from modelgen.model.catalog import get_model, model_names


def run(*args):
    result = CliRunner().invoke(main, list(args))
    return result


def test_list_prints_one_name_per_line():
    result = run("list")
    assert result.exit_code == 0
    assert result.output.split() == list(model_names())


def test_list_json_has_details():
    rows = json.loads(run("list", "--json").output)
    assert rows[1]["name"] == "auv_body_3dof" and rows[1]["states"] == ["p", "q", "w"]


def test_show_json_contract():
    result = run("show", "auv_earth_4dof", "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert list(data) == [
        "name", "states", "inputs", "disturbances", "outputs", "parameters", "rhs", "output_map",
        "inertia_about",
    ]  # fmt: skip
    assert data["inertia_about"] == "origin"  # it has Iz: I_o, the tensor in M_RB
    model = get_model("auv_earth_4dof")
    assert list(data["parameters"]) == [s.name for s in model.parameters]
    assert data["parameters"]["m"] == 4.28
    # the rhs strings are SymPy syntax in the model's own names
    names = {s.name: s for s in model.symbols_by_name.values()}
    parsed = [sp.sympify(text, locals=names) for text in data["rhs"]]
    assert sp.simplify(sp.Matrix(parsed) - model.rhs) == sp.zeros(8, 1)


def test_show_json_shorthand_equals_format_json():
    assert (
        run("show", "auv_lateral_2dof", "--json").stdout
        == run("show", "auv_lateral_2dof", "--format", "json").stdout
    )


def test_show_says_which_inertia_it_prints():
    assert "Iz" in run("show", "auv_earth_4dof").output
    assert (
        "inertia:      Ix, Iy, Iz, Ixy, Ixz, Iyz are about the body origin"
        in run("show", "auv_earth_4dof").output
    )
    assert "% inertia: " in run("show", "auv_earth_4dof", "--format", "latex").stdout
    lateral = run("show", "auv_lateral_2dof", "--json").stdout  # no inertia parameter in it
    assert json.loads(lateral)["inertia_about"] is None
    assert "inertia:" not in run("show", "auv_lateral_2dof").output


def test_show_text_and_latex():
    text = run("show", "auv_body_3dof").output
    assert "d/dt p = q*w + tau_p + xi" in text
    latex = run("show", "auv_earth_4dof", "--format", "latex").stdout
    assert "\\begin{aligned}" in latex and "X_{\\dot{u}}" in latex and "\\dot{\\psi}" in latex


def test_show_chosen_parameter_set():
    data = json.loads(run("show", "auv_lateral_2dof", "--params", "thesis-appD", "--json").stdout)
    assert data["parameters"]["X_u"] == 0.3


@pytest.mark.parametrize(
    "args, message",
    [
        (["show", "no_such_model"], "unknown model 'no_such_model'"),
        (["show", "auv_earth_4dof", "--params", "no-such-set"], "unknown parameter set"),
        (["show", "missing.toml"], "does not exist"),
        (["show", "fossen_6dof", "--params", "thesis-5.7"], "gives no value for xg"),
    ],
)
def test_bad_input_is_one_line_on_stderr_without_traceback(args, message, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "modelgen", *args], capture_output=True, text=True, cwd=tmp_path
    )
    assert proc.returncode != 0
    errors = [line for line in proc.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and message in errors[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""
    assert list(tmp_path.iterdir()) == []


def test_unphysical_user_parameter_set_needs_the_flag(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\n[parameters]\nm = 1.0\nX_udot = 2.0\n')
    refused = run("show", "auv_lateral_2dof", "--params", str(path))
    assert refused.exit_code == 1 and "--allow-unphysical" in refused.output


def test_latex_keeps_hostile_free_text_inside_its_comment_line():
    from modelgen.cli.model_commands import _latex

    model = get_model("auv_lateral_2dof").replace(
        description="x\n\\input{/etc/passwd}\u2028$", reference="}\\end{aligned}"
    )
    head, second, *_ = _latex(model, {}).splitlines()
    assert second == "\\begin{aligned}"
    assert "\\input{" not in head and "\\end{aligned}" not in head


def test_show_matrices_prints_each_matrix_on_its_own_in_every_format():
    data = json.loads(run("show", "auv_lateral_2dof", "--matrices", "--json").stdout)
    assert list(data["matrices"]) == ["M", "C", "D", "g", "J", "T"]
    assert data["velocities"] == ["u", "w"] and data["frame"] == "earth"
    assert data["matrices"]["M"] == [["-X_udot + m", "0"], ["0", "-Z_wdot + m"]]
    assert data["point"] is None
    text = run("show", "auv_lateral_2dof", "--matrices").stdout
    assert "C: Coriolis-centripetal C(nu) = C_RB(nu) + C_A(nu) (zero) =" in text
    latex = run("show", "auv_lateral_2dof", "--matrices", "--format", "latex").stdout
    assert "M = \\left[" in latex


def test_show_matrices_at_a_point_is_numeric_with_the_default_parameter_values():
    from modelgen.model.params import load_parameter_set

    result = run("show", "auv_lateral_2dof", "--matrices", "--at", "u=0.5", "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    p = load_parameter_set("thesis-5.7").values
    assert data["matrices"]["M"] == [[p["m"] - p["X_udot"], 0.0], [0.0, p["m"] - p["Z_wdot"]]]
    assert data["matrices"]["g"] == [[0.0], [-(p["W"] - p["B"])]]
    assert data["point"] == {"x": 0.0, "z": 0.0, "u": 0.5, "w": 0.0}


def test_show_matrices_mistakes_are_one_line():
    for args, fragment in (
        (["examples/planar_vehicle.toml", "--matrices"], "writes its equations directly"),
        (["auv_lateral_2dof", "--at", "u=1"], "give --matrices too"),
        (["auv_lateral_2dof", "--matrices", "--at", "tau=1"], "not a position or velocity"),
        (["fossen_6dof", "--matrices", "--at", "u=1"], "give values (--params SET)"),
    ):
        result = run("show", *args)
        assert result.exit_code == 1 and result.stdout == "", args
        assert fragment in result.stderr and result.stderr.count("\n") == 1, result.stderr
