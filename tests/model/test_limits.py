"""Work limits: an input that asks for minutes of work is refused at once, naming the override."""

from __future__ import annotations

import time

import pytest
import sympy as sp

from modelgen.analysis.observability import observability
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model
from modelgen.model.limits import expanded_terms, limit
from modelgen.model.spec import load_spec

SPEC = """\
name = "big"
states = ["x"]
inputs = ["u"]
[equations]
x = "{rhs}"
"""


def spec(tmp_path, rhs: str):
    path = tmp_path / "big.toml"
    path.write_text(SPEC.format(rhs=rhs))
    return path


def test_a_product_of_2000_sums_is_refused_at_once_naming_the_override(tmp_path):
    rhs = "*".join(f"(x + {k})" for k in range(2000)) + " + u"  # ~21 KB, as reported
    start = time.perf_counter()
    with pytest.raises(ModelgenError, match=r"big.toml:5: .*multiplied out.*MODELGEN_MAX_EXPANDED"):
        load_spec(spec(tmp_path, rhs))
    assert time.perf_counter() - start < 10


def test_a_huge_expression_is_refused_by_its_node_count(tmp_path):
    rhs = " + ".join(f"sin(x + {k})" for k in range(6000)) + " + u"  # 6000 distinct terms
    with pytest.raises(
        ModelgenError, match="nodes of one parsed expression.*MODELGEN_MAX_EXPR_NODES"
    ):
        load_spec(spec(tmp_path, rhs))


def test_a_limit_is_raised_by_its_environment_variable(tmp_path, monkeypatch):
    rhs = "(x + 1)**3 * (x + 2)**3 + u"  # 4 * 4 + 1 = 17 terms at most once multiplied out
    monkeypatch.setenv("MODELGEN_MAX_EXPANDED_TERMS", "16")
    with pytest.raises(ModelgenError, match=r"more than 16 terms"):
        load_spec(spec(tmp_path, rhs))
    monkeypatch.setenv("MODELGEN_MAX_EXPANDED_TERMS", "17")
    assert load_spec(spec(tmp_path, rhs)).n_states == 1
    monkeypatch.setenv("MODELGEN_MAX_EXPANDED_TERMS", "many")
    with pytest.raises(ModelgenError, match="MODELGEN_MAX_EXPANDED_TERMS must be a positive"):
        limit("expanded_terms")


def test_expanded_terms_bounds_the_expansion_from_above():
    x, y = sp.symbols("x y")
    for expr in ((x + 1) * (y + 2), (x + y + 1) ** 3, (x + 1) ** 2 * (y - 1) + x):
        assert len(sp.Add.make_args(sp.expand(expr))) <= expanded_terms(expr, 10**6)


def test_observability_order_is_bounded_naming_the_override():
    start = time.perf_counter()
    with pytest.raises(
        ModelgenError, match=r"order 100000 is over the limit of 50.*MODELGEN_MAX_ORDER"
    ):
        observability(get_model("auv_lateral_2dof"), order=100000)
    assert time.perf_counter() - start < 5
