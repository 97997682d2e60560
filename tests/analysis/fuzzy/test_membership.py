"""Membership functions: one class per family, symbolic and numpy forms agree."""

import dataclasses

import numpy as np
import pytest
import sympy as sp

from modelgen.analysis.fuzzy.membership import (
    Bell,
    Gaussian,
    MembershipFunction,
    Sigmoid,
    Trapezoidal,
    Triangular,
    bell,
    gaussian,
    sigmoid,
    trapezoidal,
    triangular,
)
from modelgen.errors import ModelgenError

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


def test_each_family_is_its_own_class_with_its_parameters_as_fields():
    classes = (Triangular, Triangular, Trapezoidal, Trapezoidal, Sigmoid, Sigmoid, Gaussian, Bell)
    for mf, cls in zip(FAMILIES, classes, strict=True):
        assert type(mf) is cls and isinstance(mf, MembershipFunction)
        assert mf.params == tuple(getattr(mf, f.name) for f in dataclasses.fields(cls))
        assert all(type(v) is float for v in mf.params)
    assert Sigmoid(2, 0).slope == 2.0 and Gaussian(0, 3).sigma == 3.0
    assert triangular(0, 1, 2).breakpoints == (0.0, 1.0, 2.0)
    assert sigmoid(1, 0).breakpoints == () and gaussian(0, 1).breakpoints == ()


def test_membership_function_by_family_name_is_the_family_class():
    # the older MembershipFunction(kind, params) call builds the same object
    assert MembershipFunction("triangular", (-1, 0.5, 2)) == triangular(-1, 0.5, 2)
    assert MembershipFunction(kind="bell", params=[1.5, 2, -0.2]) == bell(1.5, 2.0, -0.2)
    assert MembershipFunction.of("sigmoid", (2.5, 0.3)) == sigmoid(2.5, 0.3)
    with pytest.raises(ModelgenError, match="unknown membership family 'cubic'"):
        MembershipFunction("cubic", (1.0,))
    with pytest.raises(ModelgenError, match="bell membership function needs 3 parameters"):
        MembershipFunction("bell", (1.0, 2.0))
    with pytest.raises(ModelgenError, match="non-finite"):
        MembershipFunction("gaussian", (float("inf"), 1.0))


def test_monotone_families_say_where_they_peak():
    assert sigmoid(2, 0).monotone_peak(-1, 3) == 3.0
    assert sigmoid(-2, 0).monotone_peak(-1, 3) == -1.0
    assert triangular(-1, 0, 1).monotone_peak(-1, 1) is None
    assert gaussian(0, 1).monotone_peak(-1, 1) is None
