"""The fast-math budget rule: which call sites may use the certified functions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from modelgen.codegen.fastmath import load_table
from modelgen.codegen.fastmath.budget import choose_sites, measure_sites, parse_budget
from modelgen.errors import ModelgenError

x = sp.Symbol("x", real=True)
#: x from 0.5 to 1.0 (both ends included: the maxima below sit at x = 1).
POINTS = np.linspace(0.5, 1.0, 101).reshape(-1, 1)


def _a(name: str) -> float:
    return load_table()["functions"][name]["bound"]["a"]


@pytest.mark.parametrize("text", ["0", "-1e-5", "nan", "inf", "-inf", "abc", ""])
def test_a_budget_that_is_not_a_positive_finite_number_is_one_line(text):
    with pytest.raises(ModelgenError) as err:
        parse_budget(text)
    assert "\n" not in str(err.value) and "positive finite" in str(err.value)


def test_a_positive_budget_is_its_value():
    assert parse_budget("1e-5") == 1e-5


def test_the_propagated_bound_is_the_derivative_times_the_certified_error_over_the_magnitude():
    # y = tanh(x) + x: dy/dc = 1, |dc| <= A tanh(x), largest at x = 1; |y| largest at x = 1
    (site,) = measure_sites([sp.tanh(x) + x], [x], POINTS)
    expected = _a("tanh") * math.tanh(1.0) / (math.tanh(1.0) + 1.0)
    assert site.function == "tanh" and site.in_domain
    assert site.bound == pytest.approx(expected, rel=1e-12)


def test_an_absolute_metric_site_propagates_its_constant_bound_through_the_chain_rule():
    # y = 2 sin(x)^2: dy/dc = 4 sin(x), |dc| <= A; at x = 1: 4 A sin(1) / (2 sin(1)^2)
    (site,) = measure_sites([2 * sp.sin(x) ** 2], [x], POINTS)
    assert site.bound == pytest.approx(_a("sin") * 2.0 / math.sin(1.0), rel=1e-12)


def test_sites_saving_more_cycles_take_the_budget_first():
    sites = measure_sites([sp.tanh(x) + sp.sqrt(x)], [x], POINTS)
    tanh, sqrt = sorted(sites, key=lambda s: s.function != "tanh")
    budget = max(tanh.bound, sqrt.bound) * 1.5  # room for either alone, not for both
    assert tanh.bound + sqrt.bound > budget
    chosen = {s.function: s for s in choose_sites(sites, budget)}
    assert chosen["tanh"].fast and not chosen["sqrt"].fast
    assert "left of the budget" in chosen["sqrt"].reason
    assert chosen["tanh"].as_dict()["choice"] == "modelgen_fm_tanhf"
    assert chosen["sqrt"].as_dict()["choice"] == "libm"


def test_a_site_no_approximation_meets_keeps_libm_and_says_so():
    (site,) = choose_sites(measure_sites([sp.tanh(x) + x], [x], POINTS), 1e-12)
    assert not site.fast and "alone exceeds the budget 1e-12" in site.reason


def test_a_site_whose_argument_leaves_the_certified_domain_keeps_libm():
    wide = np.linspace(0.0, 100.0, 11).reshape(-1, 1)  # exp is certified on [-87, 88]
    (site,) = choose_sites(measure_sites([sp.exp(x)], [x], wide), 1.0)
    assert not site.in_domain and not site.fast and "outside the certified domain" in site.reason


def test_an_entry_that_cancels_over_the_box_keeps_its_call_in_libm():
    # y = tanh(x) - tanh(1) is rounding noise at x = 1 (its magnitude), dy/dc = 1: the
    # certified error is huge against that magnitude
    (site,) = measure_sites([sp.tanh(x) - math.tanh(1.0)], [x], np.array([[1.0]]))
    assert site.bound > 1.0
    assert not choose_sites([site], 1.0)[0].fast


def test_sqrt_is_in_its_domain_at_zero_but_not_at_a_subnormal():
    at_zero = measure_sites([sp.sqrt(x) + 1], [x], np.array([[0.0], [1.0]]))
    subnormal = measure_sites([sp.sqrt(x) + 1], [x], np.array([[1e-40], [1.0]]))
    assert at_zero[0].in_domain and not subnormal[0].in_domain
