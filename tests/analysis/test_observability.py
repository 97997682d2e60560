"""Observability and controllability: Kalman rank tests, Hermann-Krener matrix, singular set."""

import json

import numpy as np
import pytest
import sympy as sp
from click.testing import CliRunner

from modelgen.analysis.observability import (
    controllability_matrix,
    controllability_test,
    kalman_observability_matrix,
    lie_derivatives,
    numeric_rank,
    observability,
    observability_matrix,
    observability_test,
    singular_set,
    ts_rank_tests,
)
from modelgen.analysis.takagi_sugeno import thesis_3_5_fuzzy_model, thesis_4_5_fuzzy_model
from modelgen.cli import main
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model

MODEL = get_model("auv_body_3dof_output")
P, Q, W = MODEL.states

# Section 4.5 prints O(chi)^T; this is O(chi) typed from it (rows = columns of the print).
PRINTED_O = sp.Matrix([
    [1, 0, 0],
    [0, 0, 1],
    [0, W, Q],
    [-W, 0, -P],
    [-W**2, 0, -2 * P * W],
    [0, -W**2, -2 * Q * W],
])  # fmt: skip


def test_hermann_krener_matrix_of_eq_2_3():
    o = observability_matrix(MODEL)
    # d/dx of [q, w, L_f q, L_f w, L_f^2 q, L_f^2 w] with L_f q = -p w, L_f^2 q = -q w^2
    assert o == sp.Matrix([
        [0, 1, 0], [0, 0, 1], [-W, 0, -P], [0, 0, 0], [0, -W**2, -2 * Q * W], [0, 0, 0],
    ])  # fmt: skip
    lie = lie_derivatives(MODEL, 2)
    assert lie[1] == sp.Matrix([-P * W, 0]) and lie[2] == sp.Matrix([-Q * W**2, 0])


def test_rank_two_at_w_zero_and_three_at_w_0_9():
    assert observability(MODEL, at={"p": 0.7, "q": -0.4, "w": 0}).rank == 2
    assert observability(MODEL, at={"p": 0.7, "q": -0.4, "w": 0.9}).rank == 3
    assert observability(MODEL).rank == 3  # generic


def test_singular_set_is_w_equal_zero():
    assert singular_set(observability_matrix(MODEL), MODEL.states) == ["w = 0"]
    # a matrix with full rank everywhere and one never of full rank
    assert singular_set(sp.eye(3), MODEL.states) == []
    assert singular_set(sp.Matrix([[P, Q, 0], [0, 0, 0]]), MODEL.states) == ["everywhere"]
    # a point condition: rank of [[p, 0], [0, q], [q, p]] drops only at p = q = 0
    assert singular_set(sp.Matrix([[P, 0], [0, Q], [Q, P]]), [P, Q]) == ["p = 0 and q = 0"]


def test_printed_matrix_is_the_one_for_outputs_p_and_w_not_q_and_w():
    # Erratum: the printed rows are d/dx of [p, w, L_f p, L_f q, L_f^2 p, L_f^2 q]; with the
    # stated output y = [q, w] they are [q, w, L_f q, L_f w, L_f^2 q, L_f^2 w] (ours).
    x = sp.Matrix(MODEL.states)
    f = sp.Matrix(MODEL.f)

    def lie(h):
        return (sp.Matrix([h]).jacobian(x) * f)[0]

    rows = [P, W, lie(P), lie(Q), lie(lie(P)), lie(lie(Q))]
    assert sp.Matrix(rows).jacobian(x).applyfunc(sp.expand) == PRINTED_O
    assert observability_matrix(MODEL) != PRINTED_O
    # both lose rank exactly on w = 0, so the printed conclusion "observable if w != 0" stands
    assert singular_set(PRINTED_O, MODEL.states) == ["w = 0"]


def test_order_below_one_is_an_error():
    with pytest.raises(ModelgenError, match="order must be"):
        observability_matrix(MODEL, order=0)
    with pytest.raises(ModelgenError, match="order must be"):
        observability(MODEL, order=-2)


def test_numeric_rank_reports_its_tolerance():
    test = numeric_rank(np.diag([1.0, 1e-20, 2.0]))
    assert test.rank == 2 and test.tol == pytest.approx(3 * np.finfo(float).eps * 2.0)
    assert numeric_rank(np.diag([1.0, 1e-6]), tol=1e-3).rank == 1
    with pytest.raises(ModelgenError, match="needs values for w"):
        numeric_rank(sp.Matrix([[1, W]]))
    for bad in (-1.0, float("nan")):
        with pytest.raises(ModelgenError, match="tolerance"):
            numeric_rank(np.eye(2), tol=bad)


def test_kalman_matrices_are_the_printed_block_forms():
    a = np.array([[0.0, 1.0], [-2.0, -3.0]])
    b = np.array([[0.0], [1.0]])
    c = np.array([[1.0, 0.0]])
    np.testing.assert_array_equal(controllability_matrix(a, b), np.hstack([b, a @ b]))
    np.testing.assert_array_equal(kalman_observability_matrix(c, a), np.vstack([c, c @ a]))
    assert controllability_test(a, b).n == 2 and observability_test(c, a).n == 2


def test_kalman_tests_of_every_thesis_local_model():
    for ts in (thesis_3_5_fuzzy_model(), thesis_4_5_fuzzy_model()):
        rows = ts_rank_tests(ts)
        assert all(r["controllable"] for r in rows)  # assumption A1 (ch. 3), A3 (ch. 4)
    rows = ts_rank_tests(thesis_4_5_fuzzy_model())
    assert all(r["observable"] for r in rows)  # assumption A4 of chapter 4: every w_i != 0
    # a pair with w = 0 is not observable from y = [q, w]
    a0 = np.array([[0, 0, 1.0], [0, 0, -2.0], [0, 0, 0]])
    assert not observability_test(np.array([[0, 1.0, 0], [0, 0, 1.0]]), a0).full
    b = np.array([[1.0, 0], [0, 0], [0, 1.0]])
    assert controllability_test(a0, b).full  # p = 2 couples the yaw input into sway
    a_pw0 = np.array([[0, 0, 1.0], [0, 0, 0], [0, 0, 0]])  # p = w = 0: sway is unreachable
    assert controllability_test(a_pw0, b).rank == 2


def run(*args):
    return CliRunner().invoke(main, list(args))


def test_cli_observability_json_contract():
    result = run("observability", "auv_body_3dof_output", "--at", "p=0.7,q=-0.4,w=0", "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    # the shape, plus the order and SVD tolerance the text output also prints
    assert list(data) == ["matrix", "rank", "n", "point", "singular_set", "order", "tol"]
    assert data["order"] == 2 and 0 < data["tol"] < 1e-12
    assert data["rank"] == 2 and data["n"] == 3
    assert data["singular_set"] == ["w = 0"]
    assert data["point"]["p"] == 0.7
    assert data["matrix"][2] == ["-w", "0", "-p"]
    result = run("observability", "auv_body_3dof_output", "--at", "p=0.7,q=-0.4,w=0.9", "--json")
    assert json.loads(result.stdout)["rank"] == 3


def test_cli_observability_generic_rank_and_errors():
    data = json.loads(run("observability", "auv_body_3dof_output", "--json").stdout)
    assert data["rank"] == 3 and data["point"] is None
    result = run("observability", "auv_body_3dof_output", "--order", "0")
    assert result.exit_code == 1 and "order" in result.output
    result = run("observability", "auv_body_3dof_output", "--at", "v=1")
    assert result.exit_code == 1 and "'v'" in result.output
    result = run("observability", "auv_body_3dof_output", "--at", "w=0", "--tol", "-1")
    assert result.exit_code == 1 and "tolerance" in result.output


def test_input_fields_make_eq_2_3_observable_even_at_w_zero():
    # Hermann-Krener's observation space also differentiates along g_1 = e_p, g_2 = e_w:
    # L_g2 L_f q = -p and L_g1 L_f q = -w add dp and dw, so the rank is 3 everywhere.
    o = observability_matrix(MODEL, input_fields=True)
    assert o.shape == (2 * (1 + 3 + 9), 3)
    assert sp.Matrix([[-1, 0, 0]]) in [o.row(i) for i in range(o.rows)]
    assert observability(MODEL, at={"w": 0}, input_fields=True).rank == 3
    assert singular_set(o, MODEL.states) == []
    result = run("observability", "auv_body_3dof_output", "--at", "w=0", "--input-fields",
                 "--json")
    assert json.loads(result.stdout)["rank"] == 3
