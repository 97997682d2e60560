"""The chapter 5 neuro-fuzzy controller: derived pieces, design rules, errata, bad input."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from modelgen.analysis.fuzzy.thesis import THESIS_5_7_CUBE, thesis_5_7_fuzzy_model
from modelgen.controllers.neuro_fuzzy import (
    NeuroFuzzyController,
    alpha_b_by_rule,
    attracting_equilibrium,
    input_matrix,
    right_inverse,
    sigma,
)
from modelgen.controllers.scenario import load_scenario
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model

THESIS_VALUES = {"m": 4.28, "X_udot": 0.5, "Y_vdot": 0.22, "Z_wdot": 0.3, "Iz": 0.04,
                 "N_rdot": 0.4}  # fmt: skip


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("thesis-5.7")


@pytest.fixture(scope="module")
def controllers(scenario):
    ctx = scenario.design_context()
    out = {}
    for name in ("neuro_fuzzy_as_printed", "neuro_fuzzy"):
        case = scenario.case(name)
        out[name] = NeuroFuzzyController.from_case(name, case.fields, ctx)
    return out


def test_g_is_the_printed_input_matrix_of_eq_5_33():
    # eq. 5.33: g = [[c5 cos, -c6 sin, 0, 0], [c5 sin, c6 cos, 0, 0], [0, 0, c9, 0],
    # [0, 0, 0, c13]] with c5 = 1/(m - X_udot), c6 = 1/(m - Y_vdot), c9 = 1/(m - Z_wdot),
    # c13 = 1/(Iz - N_rdot) (eqs. 2.10-2.11)
    model = get_model("auv_earth_4dof_full")
    g = input_matrix(model)
    v = THESIS_VALUES
    c5, c6 = 1 / (v["m"] - v["X_udot"]), 1 / (v["m"] - v["Y_vdot"])
    c9, c13 = 1 / (v["m"] - v["Z_wdot"]), 1 / (v["Iz"] - v["N_rdot"])
    sub = {s: v[s.name] for s in model.parameters if s.name in v}
    for psi in (0.0, 0.7, -2.1):
        G = np.array(g.xreplace(sub).subs(sp.Symbol("psi", real=True), psi), dtype=float)
        c, s = np.cos(psi), np.sin(psi)
        printed = np.array([[c5 * c, -c6 * s, 0, 0], [c5 * s, c6 * c, 0, 0], [0, 0, c9, 0],
                            [0, 0, 0, c13]])  # fmt: skip
        assert np.allclose(G, printed, rtol=1e-12)


def test_right_inverse_is_the_printed_pseudo_inverse():
    model = get_model("auv_earth_4dof_full")
    g = input_matrix(model)
    gp, det = right_inverse(g, model.name)
    sub = {s: THESIS_VALUES.get(s.name, 1.0) for s in model.parameters}
    for psi in (0.3, 2.5):
        G = np.array(g.xreplace(sub).subs(sp.Symbol("psi", real=True), psi), dtype=float)
        Gp = np.array(gp.xreplace(sub).subs(sp.Symbol("psi", real=True), psi), dtype=float)
        assert np.allclose(Gp, G.T @ np.linalg.inv(G @ G.T), rtol=1e-10)
        assert np.isclose(float(det.xreplace(sub)), np.linalg.det(G), rtol=1e-10)


def test_underactuated_model_is_refused_erratum_e25():
    # section 5.1 allows m < n, for which g g^T of eq. 5.29 is singular everywhere
    model = get_model("auv_earth_4dof")
    with pytest.raises(ModelgenError, match="E25"):
        right_inverse(input_matrix(model), model.name)


def test_sigma_violates_the_printed_sector_constants_errata_e26_e27():
    z = sp.Symbol("z", real=True)
    # sigma(0) = 1/2, not 0 as eq. 5.18 assumes
    assert sigma(z).subs(z, 0) == sp.Rational(1, 2)
    # its Lipschitz constant is 1 (slope at 0), so eq. 5.16 needs L_sigma >= 1, not 1e-6
    slope = sp.lambdify(z, sp.diff(sigma(z), z))
    grid = np.linspace(-5, 5, 2001)
    assert np.isclose(max(slope(grid)), 1.0, rtol=1e-6)


def test_alpha_b_rule_is_the_slowest_decay_rate(scenario):
    f = scenario.case("neuro_fuzzy").fields
    a1 = [np.diag(r) for r in f["A1"]]
    a2 = [np.diag(r) for r in f["A2"]]
    value, _ = alpha_b_by_rule(a1, a2)
    # channel x of every rule: s^2 + 150 s + 50 = 0, slow root (-150 + sqrt(150^2 - 200)) / 2
    assert np.isclose(value, (150 - np.sqrt(150**2 - 4 * 50)) / 2, rtol=1e-9)


def test_attracting_equilibrium_is_where_the_forward_flow_goes(controllers):
    ctrl = controllers["neuro_fuzzy"]
    d = ctrl.design
    A, R, Q = ctrl.riccati_matrices(
        np.eye(8)[0], d.alpha_b, d.lambdas[:5], d.constants["L_sigma"], d.constants["f1"], d.gains
    )
    P = attracting_equilibrium(A, R, Q)
    assert P is not None and np.linalg.eigvalsh(P).min() > 0
    assert np.abs(A.T @ P + P @ A + P @ R @ P + Q).max() < 1e-6 * np.abs(Q).max()

    def rhs(_t, p):
        M = p.reshape(8, 8)
        return (-(M @ A + A.T @ M + M @ R @ M + Q)).ravel()

    sol = solve_ivp(rhs, (0, 30), (1.3 * P).ravel(), method="LSODA", rtol=1e-10, atol=1e-12)
    assert np.allclose(sol.y[:, -1].reshape(8, 8), P, rtol=1e-5, atol=1e-8)


def test_as_printed_lambdas_admit_no_equilibrium(controllers):
    # with Lambda_i = I the Hamiltonian of eq. 5.27's equilibrium equation has eigenvalues on
    # the imaginary axis at every vertex: the finding behind the well-posed mode
    ctrl = controllers["neuro_fuzzy_as_printed"]
    d = ctrl.design
    for j in range(8):
        A, R, Q = ctrl.riccati_matrices(
            np.eye(8)[j], d.alpha_b, (1.0,) * 5, d.constants["L_sigma"], d.constants["f1"], d.gains
        )
        H = np.block([[A, R], [-Q, -A.T]])
        assert np.abs(np.linalg.eigvals(H).real).min() < 1e-6
        assert attracting_equilibrium(A, R, Q) is None


def test_well_posed_lambda_1_rule(controllers):
    ctrl = controllers["neuro_fuzzy"]
    d = ctrl.design
    lam1 = d.lambdas[0]

    def solvable(lam: float) -> bool:
        return all(
            attracting_equilibrium(
                *ctrl.riccati_matrices(
                    np.eye(8)[j],
                    d.alpha_b,
                    (lam, *d.lambdas[1:5]),
                    d.constants["L_sigma"],
                    d.constants["f1"],
                    d.gains,
                )
            )
            is not None
            for j in range(8)
        )

    assert solvable(lam1) and solvable(lam1 / 2 * 1.01)
    assert not solvable(lam1 / 2 * 0.98)


def test_cube_rule_is_centred_on_the_reference_path(scenario):
    # the 2 m cube is centred on the centre of the bounding box of eq. 5.35's path
    t = np.linspace(0, 200, 200001)
    f = sp.lambdify(sp.Symbol("t", real=True), list(scenario.reference_t.exprs[:3]))
    path = np.array([np.broadcast_to(v, t.shape) for v in f(t)])
    centre = 0.5 * (path.min(axis=1) + path.max(axis=1))
    for k, (lo, hi) in enumerate(THESIS_5_7_CUBE.values()):
        assert np.isclose(hi - lo, 2.0)
        assert np.isclose((lo + hi) / 2, round(centre[k] * 4) / 4, atol=1e-12)


def test_pdc_poles_follow_the_documented_rule(scenario):
    f = scenario.case("neuro_fuzzy").fields
    poles = scenario.case("pdc").fields["poles"]
    omega = [np.sqrt(kp - a1) for kp, a1 in zip(f["Kp_tr"], f["A1"][0], strict=True)]
    assert np.allclose(poles, [-w for w in omega for _ in (0, 1)], atol=1e-4)


def test_corrected_gains_follow_the_documented_rule(scenario):
    printed = scenario.case("neuro_fuzzy").fields
    fixed = scenario.case("neuro_fuzzy_corrected").fields
    for i, (kp, a1, a2) in enumerate(
        zip(printed["Kp_tr"], printed["A1"][0], printed["A2"][0], strict=True)
    ):
        critical = 2 * np.sqrt(kp - a1) + a2
        want = critical if printed["Kd_tr"][i] - a2 < critical - a2 else printed["Kd_tr"][i]
        assert np.isclose(fixed["Kd_tr"][i], want, atol=1e-3)
    assert fixed["Kp_id"] == [abs(v) for v in printed["Kp_id"]] == fixed["Kd_id"]


def test_shipped_mapping_one_identifier_per_rule():
    ts = thesis_5_7_fuzzy_model()
    assert ts.rule_base.n_rules == 8 and len(ts.local_models) == 8
    w = ts.rule_base.alpha({"x": np.array(0.3), "y": np.array(-0.2), "z": np.array(0.1)})
    assert np.isclose(float(np.sum(w)), 1.0)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("A1", "drop", "8 diagonals"),
        ("W_to", [[1.0, 0.0], [0.0, 1.0]], "W_to must be 4 x 4"),
        ("k", [50.0] * 7, "8 positive learning gains"),
        ("Kp_tr", [1.0, 2.0], "Kp_tr needs 4 entries"),
    ],
)
def test_bad_input_is_one_clear_error(scenario, field, value, message):
    fields = copy.deepcopy(scenario.case("neuro_fuzzy").fields)
    fields[field] = np.asarray(fields[field])[:-1] if value == "drop" else value
    with pytest.raises(ModelgenError, match=message):
        NeuroFuzzyController.from_case("bad", fields, scenario.design_context())


def test_domain_margin_changes_sign_where_g_is_singular(tmp_path):
    # a g(x_a) singular along the run is a finding (status left_domain): the margin function
    # crosses zero there. Spec model: x1' = x2, x2' = -x2 + cos(x1) u (g singular at pi/2).
    from modelgen.analysis.fuzzy.partition import two_set_partition
    from modelgen.analysis.fuzzy.ts_model import jacobian_ts_model
    from modelgen.model.spec import load_spec

    path = tmp_path / "gain_vanishes.toml"
    path.write_text("""
name = "gain_vanishes"
description = "a second-order test model whose input gain vanishes at x1 = pi/2"
states = [{ name = "x1", unit = "rad" }, { name = "x2", unit = "rad/s" }]
inputs = [{ name = "u", unit = "N" }]

[equations]
x1 = "x2"
x2 = "-x2 + cos(x1)*u"
""")
    spec = load_spec(path)
    ts = jacobian_ts_model(
        spec,
        [two_set_partition("x1", -2.0, 2.0)],
        [{"x1": -1.0, "x2": 0.0}, {"x1": 1.0, "x2": 0.0}],
        [0, 1],
    )
    ctrl = NeuroFuzzyController("t", ts, [np.diag([-1.0])] * 2, [np.diag([-2.0])] * 2,
                                np.eye(1))  # fmt: skip
    margin = ctrl._law["margin"].subs(ctrl.c[8], 1)
    x1 = sp.Symbol("x1", real=True)
    assert float(margin.subs(x1, 1.5)) > 0 > float(margin.subs(x1, 1.65))


def test_generated_functions_match_a_plain_numpy_transcription(controllers):
    # eqs. 5.20, 5.27, 5.29, 5.32 written out in numpy, independently of the symbolic
    # derivation, against the functions the code generator receives
    from modelgen.codegen.controllers import symbolic_functions
    from modelgen.verify.closed_loop import ReferenceBackend

    ctrl = controllers["neuro_fuzzy"]
    fns = ReferenceBackend(symbolic_functions(ctrl.functions()))
    pv = ctrl.parameter_values()
    rng = np.random.default_rng(5)
    n, R = 4, 8
    x = rng.normal(size=8) * 0.5
    r, rd = rng.normal(size=4), rng.normal(size=4)
    xh = rng.normal(size=8) * 0.5
    W = rng.normal(size=(R, n, n))
    M = rng.normal(size=(8, 8))
    P = M @ M.T + 8 * np.eye(8)
    Pp = np.array([P[i, j] for i in range(8) for j in range(i, 8)])
    args = (x, r, rd, xh, W.ravel(), Pp, pv["c"], pv["gains"], pv["k"], pv["p"])
    # --- the transcription
    ts = ctrl.ts
    alpha = ts.rule_base.alpha({"x": np.asarray(x[0]), "y": np.asarray(x[1]),
                                "z": np.asarray(x[2])}).ravel()  # fmt: skip
    sig = 2 / (1 + np.exp(-2 * xh[4:])) - 0.5
    v = dict(zip((s.name for s in ctrl.p), pv["p"], strict=True))
    c5, c6 = 1 / (v["m"] - v["X_udot"]), 1 / (v["m"] - v["Y_vdot"])
    c9, c13 = 1 / (v["m"] - v["Z_wdot"]), 1 / (v["Iz"] - v["N_rdot"])
    cs, sn = np.cos(x[3]), np.sin(x[3])
    g = np.array([[c5 * cs, -c6 * sn, 0, 0], [c5 * sn, c6 * cs, 0, 0], [0, 0, c9, 0],
                  [0, 0, 0, c13]])  # fmt: skip
    kp_tr, kd_tr, kp_id, kd_id = pv["gains"].reshape(4, 4)
    d_id = x - xh
    d_tr = xh - np.concatenate([r, rd])
    Wsig = sum(alpha[j] * W[j] @ sig for j in range(R))
    u = np.linalg.solve(g, -Wsig - (kp_id * d_id[:4] + kd_id * d_id[4:])
                        - (kp_tr * d_tr[:4] + kd_tr * d_tr[4:]))  # fmt: skip
    a1 = sum(alpha[j] * ctrl.a1[j] for j in range(R))
    a2 = sum(alpha[j] * ctrl.a2[j] for j in range(R))
    dxh = np.concatenate([xh[4:], a1 @ xh[:4] + a2 @ xh[4:] + Wsig + g @ u])
    aB, l1, l2, l3, l4, l5, Ls, f1, _ = pv["c"]
    pd = (P @ d_id)[4:]
    dW = np.array([0.5 * pv["k"][j] * alpha[j] * np.outer(pd, sig) + aB / 2 * (np.eye(4) - W[j])
                   for j in range(R)])  # fmt: skip
    Abar = np.block([[np.zeros((4, 4)), np.eye(4)], [a1, a2]]) + aB / 2 * np.eye(8)
    Rm = np.diag([l3] * 4 + [l3 + l2 + l4 + l5] * 4)
    Kid = np.hstack([np.diag(kp_id), np.diag(kd_id)])
    Q = Kid.T @ Kid / l1 + (Ls / l2 + 2 * f1 / l4) * np.eye(8)
    dP = -(P @ Abar + Abar.T @ P + P @ Rm @ P + Q)
    # --- against the symbolic functions
    assert np.allclose(fns("control", *args), u, rtol=1e-10)
    assert np.allclose(fns("rhs_xhat", *args), dxh, rtol=1e-10, atol=1e-10)
    assert np.allclose(fns("rhs_W", *args), dW.ravel(), rtol=1e-10, atol=1e-12)
    dPp = np.array([dP[i, j] for i in range(8) for j in range(i, 8)])
    assert np.allclose(fns("rhs_P1", *args), dPp, rtol=1e-10, atol=1e-8)


def test_no_small_f1_bounds_this_plant_erratum_e32(scenario):
    # f~ = f - A1 x_a - A2 x_b - W0 sigma(x) (eqs. 5.8-5.11). At rest f = 0 for thesis-5.7
    # (F_WB = 0), and sigma is bounded, so along x_a -> infinity ||f~||^2 / ||x_a||^2 tends to
    # ||A1 e||^2 >= 50^2 whatever W0: eq. 5.9 cannot hold with the printed f~1 = 1e-6.
    import warnings

    from modelgen.model.params import PhysicalityWarning, load_parameter_set

    model = get_model("auv_earth_4dof_full")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicalityWarning)
        values = load_parameter_set("thesis-5.7").values
    sub = {s: values[s.name] for s in model.parameters}
    rest = {s: 0 for s in (*model.states[4:], *model.inputs, *model.disturbances)}
    for psi in (0.0, 1.0):
        acc = [sp.sympify(e).xreplace(sub).xreplace(rest).subs(sp.Symbol("psi", real=True), psi)
               for e in model.rhs[4:]]  # fmt: skip
        assert all(abs(float(a)) < 1e-12 for a in acc)
    fields = scenario.case("neuro_fuzzy").fields
    lower = float(np.min(np.abs(np.asarray(fields["A1"])))) ** 2  # lim ||A1 x_a||^2 / ||x_a||^2
    assert lower >= 2500.0 > 1e9 * fields["f1"]
