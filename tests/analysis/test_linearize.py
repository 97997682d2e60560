"""Linearisation: the local matrices printed in sections 3.5 and 4.5 are Jacobians of eq. 2.1."""

import json

import numpy as np
import pytest
import sympy as sp
from click.testing import CliRunner

from modelgen.analysis.linearize import (
    jacobians,
    linearize,
    operating_point,
    parse_assignments,
    resolve_parameter_values,
)
from modelgen.analysis.takagi_sugeno import (
    THESIS_3_5_OPERATING_POINTS,
    THESIS_4_5_OPERATING_POINTS,
)
from modelgen.cli import main
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model
from modelgen.model.params import PhysicalityWarning, load_parameter_set

# Typed from the thesis, section 3.5 (after eq. 3.28).
PRINTED_3_5 = {
    "1": [[0, 1, 1], [-1, 0, -2], [0, 0, 0]],
    "2": [[0, 1, 0.5], [-1, 0, -1], [0, 0, 0]],
    "3": [[0, 2, 0.8], [-2, 0, -0.5], [0, 0, 0]],
    "4": [[0, 5.3, 1.2], [-5.3, 0, -3.5], [0, 0, 0]],
}
# Typed from the thesis, section 4.5 (after eq. 4.31).
PRINTED_4_5 = {
    "1": [[0, 3, 2.5], [-3, 0, -2], [0, 0, 0]],
    "2": [[0, 1, 0.5], [-1, 0, -1], [0, 0, 0]],
    "3": [[0, 2, 0.8], [-2, 0, -0.5], [0, 0, 0]],
    "4": [[0, 1.3, 5.2], [-1.3, 0, -4.5], [0, 0, 0]],
    "5": [[0, 3, 2], [-3, 0, -4], [0, 0, 0]],
    "6": [[0, 1, -0.2], [-1, 0, 0.3], [0, 0, 0]],
}
PRINTED_B = [[1, 0], [0, 0], [0, 1]]  # eq. 2.2
PRINTED_C = [[0, 1, 0], [0, 0, 1]]  # eq. 2.4


def test_jacobians_of_eq_2_1_are_symbolic():
    m = get_model("auv_body_3dof")
    p, q, w = m.states
    jac = jacobians(m)
    assert jac.A == sp.Matrix([[0, w, q], [-w, 0, -p], [0, 0, 0]])
    assert jac.B == sp.Matrix(PRINTED_B)
    assert jac.E == sp.Matrix([[1], [0], [0]])


@pytest.mark.parametrize("name", sorted(PRINTED_3_5))
def test_section_3_5_local_matrices_are_jacobians(name):
    local = linearize(get_model("auv_body_3dof"), THESIS_3_5_OPERATING_POINTS[name])
    num = local.numeric()
    np.testing.assert_allclose(num["A"], PRINTED_3_5[name], atol=1e-12)
    np.testing.assert_allclose(num["B"], PRINTED_B, atol=0)


@pytest.mark.parametrize("name", sorted(PRINTED_4_5))
def test_section_4_5_local_matrices_are_jacobians(name):
    local = linearize(get_model("auv_body_3dof_output"), THESIS_4_5_OPERATING_POINTS[name])
    num = local.numeric()
    np.testing.assert_allclose(num["A"], PRINTED_4_5[name], atol=1e-12)
    np.testing.assert_allclose(num["B"], PRINTED_B, atol=0)
    np.testing.assert_allclose(num["C"], PRINTED_C, atol=0)


def test_affine_offset_makes_the_taylor_model_exact_at_the_point():
    m = get_model("auv_body_3dof")
    pt = {"p": 0.3, "q": -1.1, "w": 2.0, "tau_p": 0.5, "tau_w": -0.2, "xi": 0.1}
    local = linearize(m, pt)
    num = local.numeric()
    x0 = np.array([0.3, -1.1, 2.0])
    u0 = np.array([0.5, -0.2])
    d0 = np.array([0.1])
    rhs = np.array(m.rhs.subs({m.symbols_by_name[k]: v for k, v in pt.items()}), dtype=float)
    taylor = num["A"] @ x0 + num["B"] @ u0 + num["E"] @ d0 + num["offset"].ravel()
    np.testing.assert_allclose(taylor, rhs.ravel(), atol=1e-12)


def test_names_not_given_default_to_zero_and_unknown_names_are_errors():
    m = get_model("auv_body_3dof")
    assert operating_point(m, {"w": 1}) == {
        "p": 0.0, "q": 0.0, "w": 1.0, "tau_p": 0.0, "tau_w": 0.0, "xi": 0.0,
    }  # fmt: skip
    with pytest.raises(ModelgenError, match="'r'"):
        operating_point(m, {"r": 1.0})


def test_parse_assignments_rejects_malformed_items():
    assert parse_assignments("p=1, q=-2.5") == {"p": 1.0, "q": -2.5}
    with pytest.raises(ModelgenError, match="name=value"):
        parse_assignments("p1")
    with pytest.raises(ModelgenError, match="'q'"):
        parse_assignments("q=abc")
    with pytest.raises(ModelgenError, match="'p' is given twice"):
        parse_assignments("p=1,p=2")
    with pytest.raises(ModelgenError, match="'=1'"):
        parse_assignments("=1")
    with pytest.raises(ModelgenError, match="'w'.*not finite"):
        parse_assignments("w=nan")


def test_non_finite_operating_point_is_an_error_naming_the_variable():
    with pytest.raises(ModelgenError, match="w = inf"):
        linearize(get_model("auv_body_3dof"), {"w": float("inf")})


def test_parameters_without_values_stay_symbolic_and_are_reported():
    m = get_model("auv_lateral_2dof")
    local = linearize(m, {})
    assert not local.is_numeric
    assert {s.name for s in local.free_symbols} >= {"m", "X_u"}
    with pytest.raises(ModelgenError, match="X_u"):
        local.numeric()
    with pytest.warns(PhysicalityWarning, match="E2"):
        values = resolve_parameter_values(m, "thesis-5.7")
    num = linearize(m, {}, values).numeric()
    expected = values["X_u"] / (values["m"] - values["X_udot"])
    assert num["A"][2, 2] == pytest.approx(expected)


def run(*args):
    return CliRunner().invoke(main, list(args))


def test_cli_linearize_json_contract():
    result = run("linearize", "auv_body_3dof", "--at", "p=3.5,q=1.2,w=5.3", "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert list(data) == ["point", "A", "B", "E", "C", "modes", "stable", "stability"]
    assert data["point"]["p"] == 3.5 and data["point"]["tau_p"] == 0.0
    np.testing.assert_allclose(data["A"], PRINTED_3_5["4"])
    assert data["B"] == PRINTED_B
    assert data["E"] == [[1.0], [0.0], [0.0]]  # xi enters the p equation (eq. 2.2)
    assert data["C"] == np.eye(3).tolist()  # auv_body_3dof measures the full state


def test_cli_linearize_unknown_name_is_one_line_error():
    result = run("linearize", "auv_body_3dof", "--at", "r=1")
    assert result.exit_code == 1
    assert "'r'" in result.output and "Traceback" not in result.output


@pytest.mark.parametrize("args", [(), ("--params", "thesis-5.7")])
def test_cli_linearize_uses_the_default_or_given_parameter_set(args):
    # eq. 2.12 of the lateral model: xdot' = (X + X_u xdot + tau_E1) / (m - X_udot), likewise z
    with pytest.warns(PhysicalityWarning, match="E2"):
        values = load_parameter_set("thesis-5.7").values
    result = run("linearize", "auv_lateral_2dof", *args, "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    mx, mz = values["m"] - values["X_udot"], values["m"] - values["Z_wdot"]
    np.testing.assert_allclose(
        data["A"],
        [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, values["X_u"] / mx, 0], [0, 0, 0, values["Z_w"] / mz]],
        rtol=1e-15,
    )
    np.testing.assert_allclose(data["B"], [[0, 0], [0, 0], [1 / mx, 0], [0, 1 / mz]], rtol=1e-15)


def test_cli_linearize_text_output_lists_matrices():
    result = run("linearize", "auv_body_3dof_output", "--at", "w=1")
    assert result.exit_code == 0
    assert "A =" in result.output and "C =" in result.output
