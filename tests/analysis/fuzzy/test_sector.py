"""Sector-nonlinearity T-S models: exact on their box, wrong factorisations rejected."""

import numpy as np
import pytest
import sympy as sp

from modelgen.analysis.fuzzy.sector import sector_nonlinearity_model
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model

RNG = np.random.default_rng(12345)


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
        sector_nonlinearity_model(
            m,
            {"p": (-1, 1), "q": (-1, 1), "w": (-1, 1)},
            state_matrix=sp.Matrix([[0, w, 0], [0, 0, 0], [0, 0, 0]]),
        )
