"""The chapter 4 output-feedback controller: its fixed point, its modes and its bad input."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from modelgen.analysis.fuzzy.thesis import thesis_3_5_fuzzy_model, thesis_4_5_fuzzy_model
from modelgen.controllers.rde_output import CONSTANT_NAMES, RDEOutputController
from modelgen.errors import ModelgenError

CONSTANTS = {
    "alpha": 0.09,
    "eta1": 47.9,
    "delta1": 0.0,
    **{f"lambda_{i}": 1.0 for i in range(1, 9)},
}


def _values(ctrl: RDEOutputController, P1: np.ndarray, y=(0.3, 1.2)) -> dict:
    """Numbers for every symbol the intermediates read: constants, P1, y, the weights."""
    vals = {s: sp.Float(CONSTANTS[s.name]) for s in ctrl.c}
    n = ctrl.n
    vals.update({ctrl.P1[i, j]: sp.Float(P1[i, j]) for i in range(n) for j in range(n)})
    vals.update({s: sp.Float(v) for s, v in zip(ctrl.y, y, strict=True)})
    vals.update({ctrl.P2[i, j]: sp.Float(np.eye(n)[i, j]) for i in range(n) for j in range(n)})
    return vals


def _intermediates(ctrl: RDEOutputController, vals: dict) -> dict:
    out = dict(vals)
    for s, e in ctrl.intermediates:
        out[s] = sp.N(e.xreplace(out))
    return out


def _mat(M, vals) -> np.ndarray:
    return np.array(sp.Matrix(M).xreplace(vals).evalf().tolist(), dtype=float)


@pytest.fixture(scope="module")
def printed() -> RDEOutputController:
    return RDEOutputController(thesis_4_5_fuzzy_model(), "as-printed", "as_printed")


@pytest.fixture(scope="module")
def well_posed() -> RDEOutputController:
    return RDEOutputController(thesis_4_5_fuzzy_model(), "well-posed", "stable")


def test_erratum_e21_the_closed_form_fixed_point_solves_the_printed_implicit_definitions(printed):
    # L = P1^-1 C^T Rbar1^-1 / 2 with Rbar1 = (C L)^-1 C R1 C^T (L^T C^T)^-1 and
    # R1 = L L^T + 2 I (Lambda_i = I): the generated closed form must satisfy both
    P1 = np.array([[0.02, 0.003, 0.0], [0.003, 0.03, 0.002], [0.0, 0.002, 0.025]])
    v = _intermediates(printed, _values(printed, P1))
    assert float(printed.fixed_point["margin"].xreplace(v)) > 0
    L = _mat(printed.L_sym, v)
    C = _mat(printed.C, v)
    R1 = L @ L.T + 2 * np.eye(3)
    CL = C @ L
    Rbar1 = np.linalg.inv(CL) @ C @ R1 @ C.T @ np.linalg.inv(CL.T)
    assert np.allclose(L, 0.5 * np.linalg.inv(P1) @ C.T @ np.linalg.inv(Rbar1), rtol=1e-10)


def test_erratum_e21_the_fixed_point_does_not_exist_for_a_large_p1(printed):
    # the existence margin lambda_min(I/4 - Kc) is negative at P1 = I: no L satisfies
    # eqs. 4.19 and 4.22 together there (Kc = 8 (C P1^-1 C^T)^-2 = 8 I)
    v = _intermediates(printed, _values(printed, np.eye(3)))
    assert float(printed.fixed_point["margin"].xreplace(v)) == pytest.approx(0.25 - 8.0)


def test_well_posed_p1_makes_the_observer_lyapunov_function_decrease(well_posed):
    # with A the observer's own A(y): P1' + P1 (A - L C) + (A - L C)^T P1
    #   = -(alpha P1 + q1 P1^2 + C^T Rbar1^-1 C / 2), negative definite (module docstring)
    rng = np.random.default_rng(3)
    M = rng.uniform(-1, 1, (3, 3))
    P1 = M @ M.T + 0.5 * np.eye(3)
    v = _intermediates(well_posed, _values(well_posed, P1))
    A, C, L = _mat(well_posed.A, v), _mat(well_posed.C, v), _mat(well_posed.L_sym, v)
    dP1 = _mat(well_posed.dP1, v)
    lhs = dP1 + P1 @ (A - L @ C) + (A - L @ C).T @ P1
    q1 = 1.0 + 3 * CONSTANTS["eta1"]
    Rbar1 = np.eye(2) + 2 * C @ C.T
    rhs = -(CONSTANTS["alpha"] * P1 + q1 * P1 @ P1 + 0.5 * C.T @ np.linalg.inv(Rbar1) @ C)
    assert np.allclose(lhs, rhs, atol=1e-9)
    assert np.linalg.eigvalsh(rhs).max() < 0


def test_erratum_e22_as_printed_p1_leaves_the_positive_definite_cone_at_once(printed):
    # at a small P1 (where the fixed point exists) eq. 4.29 is dominated by -Q1 = -(1 + 3 eta1) I:
    # lambda_min(P1) falls at a rate that empties it within a millisecond
    P1 = 0.01 * np.eye(3)
    v = _intermediates(printed, _values(printed, P1))
    dP1 = _mat(printed.dP1, v)
    w, V = np.linalg.eigh(P1)
    rate = float(V[:, 0] @ dP1 @ V[:, 0])
    assert rate < 0 and w[0] / -rate < 1e-3


def test_generated_functions_and_their_roles(printed, well_posed):
    assert [f.name for f in well_posed.functions()] == [
        "control",
        "rhs_xhat",
        "rhs_P1",
        "rhs_P2",
        "gain",
        "observer_gain",
    ]
    roles = {f.name: f.role for f in printed.functions()}
    assert roles["fixed_point_margin"] == "domain" and roles["observer_gain"] == "gain"
    assert [s.role.value for s in well_posed.signals] == ["plant_output", "reference"]
    assert len(well_posed.parameters[0].matrix) == len(CONSTANT_NAMES)


def test_the_observer_alone_reads_time_and_has_no_p2():
    t = sp.Symbol("t", real=True)
    ctrl = RDEOutputController(
        thesis_4_5_fuzzy_model(),
        "well-posed",
        "obs",
        open_loop_input=[sp.sin(t) / 10, sp.Integer(0)],
    )
    assert [b.name for b in ctrl.state_blocks] == ["xhat", "P1"]
    assert [s.role.value for s in ctrl.signals] == ["plant_output", "time"]
    assert not ctrl.tracks_reference


def test_a_model_without_outputs_is_refused():
    from modelgen.analysis.fuzzy.ts_model import TSModel

    ts = thesis_3_5_fuzzy_model()
    blind = TSModel(ts.model.replace(outputs=(), h=()), ts.rule_base, ts.local_models)
    with pytest.raises(ModelgenError, match="no output map"):
        RDEOutputController(blind, "well-posed", "x")


def test_an_unmeasured_premise_is_refused_by_name():
    from modelgen.analysis.fuzzy.thesis import thesis_partitions
    from modelgen.analysis.fuzzy.ts_model import jacobian_ts_model
    from modelgen.model.catalog import get_model

    model = get_model("auv_body_3dof_output")
    ts = jacobian_ts_model(
        model, thesis_partitions(("p", "q")), [{"p": 1.0, "q": 1.0, "w": 1.0}], mapping=[0] * 9
    )
    with pytest.raises(ModelgenError, match="premise variable 'p' is not measured"):
        RDEOutputController(ts, "well-posed", "x")


def test_erratum_e24_alpha_rule_on_the_section_4_5_models():
    from modelgen.controllers.rde_tracking import alpha_by_rule

    loc = thesis_4_5_fuzzy_model().numeric_locals()["A"]
    alpha, rule, notes, extra = alpha_by_rule(loc, "rule", "Theorem 7")
    assert max(abs(v) for v in extra["min_real_eig_A"]) < 1e-12  # no alpha on eigenvalues
    assert notes and "Theorem 7" in notes[0]
    assert alpha == pytest.approx(0.5 * min(abs(v) for v in extra["lambda_min_sym_A"]))
    assert alpha == pytest.approx(0.0901, abs=1e-4)
