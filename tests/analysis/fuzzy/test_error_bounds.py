"""Modelling-error bounds ||e||^2 <= f0 + f1 ||x||^2 over a box."""

import dataclasses

import numpy as np
import pytest
import sympy as sp

from modelgen.analysis.fuzzy.error_bounds import error_bound, ts_error_bounds
from modelgen.analysis.fuzzy.thesis import thesis_3_5_fuzzy_model, thesis_4_5_fuzzy_model
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model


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
