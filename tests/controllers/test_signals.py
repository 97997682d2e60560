"""References and disturbances as functions of t: parsed with the spec grammar, differentiated
symbolically up to second order."""

from __future__ import annotations

import pytest
import sympy as sp

from modelgen.controllers.signals import TIME, time_signal
from modelgen.errors import ModelgenError


def test_sums_of_sines_sigmoids_and_polynomials_with_exact_derivatives():
    sig = time_signal(["2*sin(0.5*t) + cos(t)", "1/(1 + exp(-t))", "t**3 - t", 4.0], "x")
    t = TIME
    assert sp.simplify(sig.first[0] - (sp.cos(t / 2) - sp.sin(t))) == 0
    sigmoid = 1 / (1 + sp.exp(-t))
    assert sp.simplify(sig.second[1] - sp.diff(sigmoid, t, 2)) == 0
    assert sig.derivative(2)[2] == 6 * t and sig.first[3] == 0
    assert len(sig) == 4


def test_an_unknown_function_or_symbol_names_the_entry():
    with pytest.raises(ModelgenError, match=r"\[reference\] x\[2\]: .*wobble"):
        time_signal(["t", "wobble(t)"], "[reference] x")
    with pytest.raises(ModelgenError, match=r"x\[1\]"):
        time_signal(["t + s"], "x")


def test_derivatives_stop_at_the_third():
    sig = time_signal(["t**4"], "x")
    assert sig.derivative(3) == (24 * TIME,)
    with pytest.raises(ModelgenError, match="up to order 3"):
        sig.derivative(4)
