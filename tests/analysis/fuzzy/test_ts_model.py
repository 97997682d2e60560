"""T-S models: weights alpha_i(z), blended A(z), B(z), C(z), local errors."""

import itertools

import numpy as np
import pytest
import sympy as sp

from modelgen.analysis.fuzzy.partition import nzp_partition
from modelgen.analysis.fuzzy.thesis import (
    THESIS_3_5_MAPPING,
    thesis_3_5_fuzzy_model,
    thesis_4_5_fuzzy_model,
)
from modelgen.analysis.fuzzy.ts_model import jacobian_ts_model
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model

RNG = np.random.default_rng(12345)


def test_operating_point_outside_a_partition_is_an_error():
    ts = thesis_3_5_fuzzy_model()
    with pytest.raises(ModelgenError, match="w=7.*range"):
        ts.rule_base.alpha_at({"p": 0, "q": 0, "w": 7})
    parts = ts.rule_base.partitions
    with pytest.raises(ModelgenError, match="p=9"):
        jacobian_ts_model(get_model("auv_body_3dof"), parts, [{"p": 9, "q": 0, "w": 0}], [0] * 27)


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
        return {
            "N": np.clip(-z / 6, 0, 1),
            "Z": np.maximum(0, 1 - np.abs(z) / 6),
            "P": np.clip(z / 6, 0, 1),
        }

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
    points = {
        f"{a}{b}": {"p": 0.4, "q": {"N": -2, "Z": 0, "P": 2}[a], "w": {"N": -3, "Z": 0, "P": 3}[b]}
        for a, b in rb_rules
    }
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
