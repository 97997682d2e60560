"""Takagi-Sugeno modelling: memberships, partitions, rule bases, blending, sector models, bounds."""

import dataclasses
import itertools

import numpy as np
import pytest
import sympy as sp

from modelgen.analysis.takagi_sugeno import (
    THESIS_3_5_MAPPING,
    THESIS_4_5_MAPPING,
    Partition,
    assign_rules_by_jacobian_fit,
    bell,
    error_bound,
    gaussian,
    jacobian_ts_model,
    nzp_partition,
    product_rule_base,
    sector_nonlinearity_model,
    sigmoid,
    thesis_3_5_fuzzy_model,
    thesis_4_5_fuzzy_model,
    trapezoidal,
    triangular,
    ts_error_bounds,
    two_set_partition,
)
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model

Z = sp.Symbol("z", real=True)
RNG = np.random.default_rng(12345)

FAMILIES = [
    triangular(-1.0, 0.5, 2.0),
    triangular(-3.0, -3.0, 0.0),  # left shoulder
    trapezoidal(-2.0, -1.0, 1.0, 3.0),
    trapezoidal(0.0, 1.0, 4.0, 4.0),  # right shoulder
    sigmoid(2.5, 0.3),
    sigmoid(-1.0, -0.5),
    gaussian(0.4, 0.8),
    bell(1.5, 2.0, -0.2),
]


@pytest.mark.parametrize("mf", FAMILIES, ids=lambda f: f"{f.kind}{f.params}")
def test_symbolic_and_numpy_memberships_agree(mf):
    z = np.concatenate([RNG.uniform(-6, 6, 500), np.array(mf.breakpoints)])
    sym = sp.lambdify(Z, mf.expr(Z), "numpy")
    np.testing.assert_allclose(np.broadcast_to(sym(z), z.shape), mf(z), atol=1e-12)
    assert np.all((mf(z) >= 0) & (mf(z) <= 1))
    # vectorised over any shape
    assert mf(z.reshape(-1, 1)).shape == (z.size, 1)


def test_membership_expressions_print_as_c():
    text = sp.ccode(trapezoidal(-2, -1, 1, 3).expr(Z))
    assert "fmax" in text and "fmin" in text
    assert "exp" in sp.ccode(sigmoid(1, 0).expr(Z))


def test_bad_membership_parameters_are_errors():
    with pytest.raises(ModelgenError, match="non-decreasing"):
        triangular(1, 0, 2)
    with pytest.raises(ModelgenError, match="sigma"):
        gaussian(0, -1)


@pytest.mark.parametrize("shape", ["triangular", "trapezoidal"])
def test_nzp_partitions_sum_to_one(shape):
    part = nzp_partition("w", -4, 5, shape=shape, core=1.0 if shape == "trapezoidal" else 0.0)
    z = RNG.uniform(-10, 10, 2000)  # also beyond the range: shoulders saturate
    np.testing.assert_allclose(part.evaluate(z).sum(axis=0), 1.0, atol=1e-12)
    total = sp.lambdify(Z, sp.Add(*part.exprs(Z)), "numpy")
    np.testing.assert_allclose(total(z), 1.0, atol=1e-12)
    assert part.labels == ("N", "Z", "P")


@pytest.mark.parametrize("shape", ["sigmoid", "trapezoidal"])
def test_pos1_pos2_partitions_are_complementary(shape):
    part = two_set_partition("x1", 0.0, 2.0, shape=shape)
    z = RNG.uniform(0, 2, 1000)
    mu = part.evaluate(z)
    np.testing.assert_allclose(mu.sum(axis=0), 1.0, atol=1e-12)
    assert mu[0, z.argmin()] > 0.5 > mu[0, z.argmax()]  # POS1 is the low end
    assert part.labels == ("POS1", "POS2")


def test_partition_checks_cover_and_sum_naming_the_variable():
    with pytest.raises(ModelgenError, match="'q'.*cover"):
        Partition("q", ("A", "B"), (triangular(-1, 0, 1), triangular(2, 3, 4)), -1, 4)
    with pytest.raises(ModelgenError, match="'q'.*sum"):
        Partition("q", ("A", "B"), (gaussian(-1, 1), gaussian(1, 1)), -2, 2)
    # a covering Gaussian family is fine once normalised
    part = Partition("q", ("A", "B"), (gaussian(-1, 1), gaussian(1, 1)), -2, 2, normalize=True)
    np.testing.assert_allclose(part.evaluate(np.linspace(-2, 2, 9)).sum(axis=0), 1.0)


def test_premise_values_where_no_rule_fires_are_an_error_naming_them():
    # two sets that cover [-1, 1] but are both 0 beyond 1.5
    part = Partition("q", ("A", "B"), (triangular(-1.5, -1, 1), triangular(-1, 1, 1.5)), -1, 1)
    rb = product_rule_base([part], [0, 1], ["a", "b"])
    np.testing.assert_allclose(rb.alpha({"q": np.array([-1.0, 0.0, 1.0])}).sum(axis=0), 1.0)
    with pytest.raises(ModelgenError, match="no rule fires at q=2"):
        rb.alpha({"q": np.array([0.0, 2.0])})


def test_operating_point_outside_a_partition_is_an_error():
    ts = thesis_3_5_fuzzy_model()
    with pytest.raises(ModelgenError, match="w=7.*range"):
        ts.rule_base.alpha_at({"p": 0, "q": 0, "w": 7})
    parts = ts.rule_base.partitions
    with pytest.raises(ModelgenError, match="p=9"):
        jacobian_ts_model(get_model("auv_body_3dof"), parts, [{"p": 9, "q": 0, "w": 0}], [0] * 27)


def test_a_rule_without_local_model_is_an_error_naming_it():
    parts = [nzp_partition("q", -1, 1), nzp_partition("w", -1, 1)]
    mapping = {rule: 0 for rule in itertools.product("NZP", repeat=2)}
    del mapping[("Z", "P")]
    with pytest.raises(ModelgenError, match="R6 \\(q is Z and w is P\\)"):
        product_rule_base(parts, mapping, ["one"])
    with pytest.raises(ModelgenError, match="R9"):
        product_rule_base(parts, [0] * 8, ["one"])
    with pytest.raises(ModelgenError, match="local model 3"):
        product_rule_base(parts, [3] * 9, ["one", "two"])


def test_thesis_3_5_rule_base_shape():
    ts = thesis_3_5_fuzzy_model()
    assert ts.rule_base.n_rules == 27 and ts.rule_base.n_local == 4
    assert ts.rule_base.premise_variables == ("p", "q", "w")
    assert not ts.rule_base.unused_local_models
    table = ts.mapping_table()
    assert table[0] == {"rule": 1, "p": "N", "q": "N", "w": "N",
                        "local_model": THESIS_3_5_MAPPING[0]}
    assert {k: table[13][k] for k in "pqw"} == {"p": "Z", "q": "Z", "w": "Z"}  # p slowest
    assert [row["local_model"] for row in table] == list(THESIS_3_5_MAPPING)


def test_thesis_4_5_rule_base_shape():
    ts = thesis_4_5_fuzzy_model()
    assert ts.rule_base.n_rules == 9 and ts.rule_base.n_local == 6
    assert ts.rule_base.premise_variables == ("q", "w")
    assert not ts.rule_base.unused_local_models
    assert [row["local_model"] for row in ts.mapping_table()] == list(THESIS_4_5_MAPPING)


@pytest.mark.parametrize("build", [thesis_3_5_fuzzy_model, thesis_4_5_fuzzy_model])
def test_frozen_thesis_mappings_are_what_the_documented_algorithm_gives(build):
    ts = build()
    names = [lm.name for lm in ts.local_models]
    fit = assign_rules_by_jacobian_fit(ts.model, ts.rule_base.partitions, ts.local_models)
    assert [names[i] for i in fit] == [names[i] for i in ts.rule_base.mapping]


@pytest.mark.parametrize("build", [thesis_3_5_fuzzy_model, thesis_4_5_fuzzy_model])
def test_alphas_sum_to_one_everywhere_on_the_domain(build):
    ts = build()
    n = 4000
    values = {v: RNG.uniform(-6, 6, n) for v in ts.rule_base.premise_variables}
    # include the grid of breakpoints and the range ends
    grid = np.array(list(itertools.product([-6, -3, 0, 1e-9, 3, 6], repeat=len(values))))
    for j, v in enumerate(values):
        values[v] = np.concatenate([values[v], grid[:, j]])
    al = ts.alpha(values)
    assert np.all(al >= -1e-15) and np.all(al <= 1 + 1e-12)
    np.testing.assert_allclose(al.sum(axis=0), 1.0, atol=1e-12)
    # the symbolic alpha_i(z) agree with the vectorised ones
    syms = [ts.premise_symbols[v] for v in values]
    sym = sp.lambdify(syms, list(ts.alpha_exprs), "numpy")
    got = np.array([np.broadcast_to(a, al.shape[1:]) for a in sym(*values.values())])
    np.testing.assert_allclose(got, al, atol=1e-12)


def test_alpha_is_product_inference_grouped_by_consequent():
    # Erratum E9: alpha_i = sum over the rules k mapped to model i of w_k / sum_k w_k, with
    # w_k the product of the premise memberships. Triangular N/Z/P on [-6, 6], by hand:
    def nzp(z):
        return {"N": np.clip(-z / 6, 0, 1), "Z": np.maximum(0, 1 - np.abs(z) / 6),
                "P": np.clip(z / 6, 0, 1)}

    ts = thesis_3_5_fuzzy_model()
    pts = {v: RNG.uniform(-6, 6, 300) for v in "pqw"}
    mu = {v: nzp(z) for v, z in pts.items()}
    rules = list(itertools.product("NZP", repeat=3))  # p slowest
    w = np.array([mu["p"][a] * mu["q"][b] * mu["w"][c] for a, b, c in rules])
    names = [lm.name for lm in ts.local_models]
    expected = np.zeros((len(names), 300))
    for k, target in enumerate(THESIS_3_5_MAPPING):
        expected[names.index(target)] += w[k]
    np.testing.assert_allclose(ts.alpha(pts), expected / w.sum(axis=0), atol=1e-14)


def test_blended_matrices_are_symbolic_and_match_numeric_blending():
    ts = thesis_4_5_fuzzy_model()
    assert ts.A.free_symbols <= {ts.premise_symbols["q"], ts.premise_symbols["w"]}
    q, w = 0.7, -2.2
    num = ts.blended_numeric({"q": np.array([q]), "w": np.array([w])})
    sym = ts.A.subs({ts.premise_symbols["q"]: q, ts.premise_symbols["w"]: w})
    np.testing.assert_allclose(np.array(sym, dtype=float), num["A"][0], atol=1e-12)
    # B(z) = B and C(z) = C because every local model has them (eq. 4.31)
    np.testing.assert_allclose(num["B"][0], [[1, 0], [0, 0], [0, 1]], atol=1e-12)
    np.testing.assert_allclose(num["C"][0], [[0, 1, 0], [0, 0, 1]], atol=1e-12)
    # entries shared by all local models are kept exactly (the weights sum to one identically)
    assert ts.B == sp.Matrix([[1, 0], [0, 0], [0, 1]])
    assert ts.C == sp.Matrix([[0, 1, 0], [0, 0, 1]])
    assert ts.A[2, :] == sp.zeros(1, 3) and ts.A[0, 0] == 0


def test_blended_affine_model_equals_rhs_at_each_operating_point_it_owns():
    # Local models placed at the modal points of rules that own them: there alpha_i = 1, so the
    # blended affine (Taylor) model reproduces the nonlinear rhs exactly.
    m = get_model("auv_body_3dof")
    parts = [nzp_partition("q", -2, 2), nzp_partition("w", -3, 3)]
    rb_rules = list(itertools.product("NZP", repeat=2))
    points = {f"{a}{b}": {"p": 0.4, "q": {"N": -2, "Z": 0, "P": 2}[a],
                          "w": {"N": -3, "Z": 0, "P": 3}[b]} for a, b in rb_rules}
    ts = jacobian_ts_model(m, parts, points, list(range(9)))
    rhs = ts.rhs(affine=True)
    syms = m.symbols_by_name
    for name, pt in points.items():
        subs = {syms[k]: v for k, v in pt.items()}
        subs.update({syms["tau_p"]: 0.3, syms["tau_w"]: -0.1, syms["xi"]: 0.2})
        al = ts.rule_base.alpha_at(pt)
        assert al[list(points).index(name)] == pytest.approx(1.0)
        diff = (rhs - m.rhs).subs(subs)
        assert max(abs(float(v)) for v in diff) < 1e-12, name


def test_thesis_linear_local_models_miss_rhs_at_their_own_points_by_f():
    # Thesis local models are A^i x + B u without offset; for eq. 2.1 (bilinear) A(x0) x0 =
    # 2 f(x0), so at its own operating point the local error f~^i equals -f(x0), not 0.
    ts = thesis_3_5_fuzzy_model()
    m = ts.model
    for lm, err in zip(ts.local_models, ts.local_error_exprs(), strict=True):
        subs = {m.symbols_by_name[k]: v for k, v in lm.point.items()}
        f0 = m.f.subs(subs)
        assert sp.Matrix(err.subs(subs)) == -sp.Matrix(f0)


@pytest.mark.parametrize("state_matrix", ["default", "w-only"])
def test_sector_nonlinearity_model_is_exact_on_its_region(state_matrix):
    m = get_model("auv_body_3dof")
    p, q, w = m.states
    region = {"p": (-2, 2), "q": (-1.5, 2.5), "w": (-3, 1)}
    a_x = None if state_matrix == "default" else sp.Matrix([[0, w, 0], [-w, 0, 0], [0, 0, 0]])
    sec = sector_nonlinearity_model(m, region, state_matrix=a_x)
    assert sec.n_rules == (8 if state_matrix == "default" else 2)
    names = [s.name for s in (*m.states, *m.inputs, *m.disturbances)]
    syms = [m.symbols_by_name[n] for n in names]
    model_fn = sp.lambdify(syms, list(m.rhs), "numpy")
    ts_fn = sp.lambdify(syms, list(sec.rhs()), "numpy")
    h_fn = sp.lambdify(syms[:3], list(sec.weight_exprs), "numpy")
    n = 3000
    x = [RNG.uniform(*region[s.name], n) for s in m.states]
    extra = [RNG.uniform(-2, 2, n) for _ in names[3:]]
    np.testing.assert_allclose(
        np.array([np.broadcast_to(v, (n,)) for v in ts_fn(*x, *extra)]),
        np.array([np.broadcast_to(v, (n,)) for v in model_fn(*x, *extra)]),
        atol=1e-12,
    )
    h = np.array([np.broadcast_to(v, (n,)) for v in h_fn(*x)])
    assert np.all(h >= 0) and np.all(h <= 1)
    np.testing.assert_allclose(h.sum(axis=0), 1.0, atol=1e-12)


def test_sector_model_rejects_a_wrong_factorisation():
    m = get_model("auv_body_3dof")
    p, q, w = m.states
    with pytest.raises(ModelgenError, match="does not factor"):
        sector_nonlinearity_model(m, {"p": (-1, 1), "q": (-1, 1), "w": (-1, 1)},
                                  state_matrix=sp.Matrix([[0, w, 0], [0, 0, 0], [0, 0, 0]]))


def _fresh_check(model, err_expr, region, bound, n=20000, seed=99):
    names = list(region)
    syms = [model.symbols_by_name[k] for k in names]
    zero = {s: 0 for s in (*model.inputs, *model.disturbances)}
    fn = sp.lambdify(syms, list(err_expr.xreplace(zero)), "numpy")
    rng = np.random.default_rng(seed)
    pts = [rng.uniform(*region[k], n) for k in names]
    e2 = sum(np.broadcast_to(np.asarray(c, dtype=float), (n,)) ** 2 for c in fn(*pts))
    x2 = sum(pts[names.index(s.name)] ** 2 for s in model.states)
    return bound.holds(e2, x2)


def test_error_bounds_hold_on_fresh_random_samples():
    ts = thesis_3_5_fuzzy_model()
    region = {"p": (-3, 3), "q": (-3, 3), "w": (-4, 4)}
    bounds = ts_error_bounds(ts, region, samples=4000, seed=1)
    assert len(bounds.local) == 4
    assert bounds.f0 == pytest.approx(sum(b.f0 for b in bounds.local))
    assert bounds.f1 == pytest.approx(sum(b.f1 for b in bounds.local))
    for b, err in zip(bounds.local, ts.local_error_exprs(), strict=True):
        assert b.f0 >= 0 and b.f1 >= 0 and b.samples == 4000
        assert "L-BFGS-B" in b.method and set(b.worst_point) == {"p", "q", "w"}
        assert np.all(_fresh_check(ts.model, err, region, b))
    eta = sp.Matrix(ts.model.rhs) - sp.Matrix(ts.rhs())
    assert np.all(_fresh_check(ts.model, eta, region, bounds.integrated))
    # eq. 3.15: the summed local bounds also bound eta, since ||sum a_i e_i||^2 <= sum ||e_i||^2
    # for weights 0 <= a_i, sum a_i = 1 (Jensen)
    summed = dataclasses.replace(bounds.integrated, f0=bounds.f0, f1=bounds.f1)
    assert np.all(_fresh_check(ts.model, eta, region, summed))


def test_error_bound_with_fixed_f1_and_margin():
    m = get_model("auv_body_3dof")
    p, q, w = m.states
    err = sp.Matrix([q * w, -p * w, 0])
    region = {"p": (-1, 1), "q": (-1, 1), "w": (-1, 1)}
    b0 = error_bound(m, err, region, f1=0.0, samples=3000)
    # ||(qw, -pw)||^2 = w^2 (p^2 + q^2) <= 2 on the unit box, attained at a corner
    assert b0.f0 == pytest.approx(2.0, rel=1e-9)
    assert abs(b0.worst_point["w"]) == pytest.approx(1.0)
    b1 = error_bound(m, err, region, f1=0.0, samples=3000, safety_margin=0.1)
    assert b1.f0 == pytest.approx(2.2, rel=1e-9) and b1.safety_margin == 0.1
    with pytest.raises(ModelgenError, match="region must bound"):
        error_bound(m, err, {"p": (-1, 1)})


def test_output_error_bounds_vanish_for_the_linear_output_of_section_4_5():
    ts = thesis_4_5_fuzzy_model()
    region = {"p": (-2, 2), "q": (-2, 2), "w": (-2, 2)}
    bounds = ts_error_bounds(ts, region, samples=500)
    assert len(bounds.output_local) == 6
    assert bounds.delta0 == 0.0 and bounds.delta1 == 0.0  # h = C x exactly (eq. 4.9)
    assert bounds.output_integrated.f0 == 0.0
    assert "delta0" in bounds.to_json()
    m = get_model("auv_body_3dof_output")
    p, q, w = m.states
    # a nonlinear output error q w: with f1 = 0, f0 = max (q w)^2 = 2^2 * 2^2 at a corner
    b = error_bound(m, sp.Matrix([q * w]), region, f1=0.0, samples=500)
    assert b.f0 == pytest.approx(16.0, rel=1e-12)
