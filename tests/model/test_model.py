"""The Model contract: shapes checked, symbols declared, and a content hash of the mathematics."""

import hashlib

import pytest
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model, model_names
from modelgen.model.model import Model


def plain_hash(model: Model) -> str:
    """The content hash's definition, with sympy's own (tree-walking) srepr."""
    parts = [
        model.name,
        repr([s.name for s in model.states]),
        repr([s.name for s in model.inputs]),
        repr([s.name for s in model.disturbances]),
        repr([s.name for s in model.parameters]),
        repr(list(model.outputs)),
        *(sp.srepr(m) for m in (model.f, model.G, model.E, model.h)),
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


@pytest.mark.parametrize("name", model_names())
def test_content_hash_is_the_sha256_of_the_srepr(name):
    model = get_model(name)
    assert model.content_hash == plain_hash(model)


def test_shapes_are_checked():
    x, u = sp.symbols("x u", real=True)
    with pytest.raises(ModelgenError, match="G has shape"):
        Model(
            "bad",
            (x,),
            (u,),
            (),
            (),
            sp.Matrix([x]),
            sp.Matrix([[1, 2]]),
            sp.Matrix(),
            sp.Matrix([x]),
            ("y",),
        )


def test_undeclared_symbols_are_refused():
    x, k = sp.symbols("x k", real=True)
    with pytest.raises(ModelgenError, match="undeclared or forbidden symbols: k"):
        Model(
            "bad",
            (x,),
            (),
            (),
            (),
            sp.Matrix([k * x]),
            sp.Matrix(),
            sp.Matrix(),
            sp.Matrix([x]),
            ("y",),
        )


def test_inputs_may_not_appear_in_f():
    x, u = sp.symbols("x u", real=True)
    with pytest.raises(ModelgenError, match="f uses undeclared or forbidden symbols: u"):
        Model(
            "bad",
            (x,),
            (u,),
            (),
            (),
            sp.Matrix([u]),
            sp.Matrix([[1]]),
            sp.Matrix(),
            sp.Matrix([x]),
            ("y",),
        )


def test_memoised_repr_prints_what_srepr_prints():
    """The content hashes (written into every generated header) print expressions with
    MemoisedRepr: its text must be srepr's, also where equal-looking leaves differ (an Integer
    and a Float, a real and a plain symbol, two precisions) and subtrees repeat."""
    from modelgen.model.model import MemoisedRepr

    x, y = sp.symbols("x y", real=True)
    shared = sp.sin(x * y + 2) / (x - sp.Rational(1, 3))
    exprs = [
        shared**2 + shared * sp.cos(shared) + x,
        sp.Float(2.0) * x + 2 * y + sp.Float("2.0", 30) * x * y,
        sp.Symbol("x") + x,
        sp.ImmutableMatrix([[shared, shared + 1], [x, sp.Integer(0)]]),
    ]
    printer = MemoisedRepr()  # one memo across all of them, as content_hash uses it
    for e in exprs:
        assert printer.doprint(e) == sp.srepr(e)


def test_affine_split_derivative_is_sympys_diff():
    """affine_split differentiates with its own walk (sympy's re-walks every subtree's free
    symbols at every level): the result must be sympy's diff, expression for expression, on
    shared subtrees, float coefficients, products of several factors, powers and functions,
    also where the variable sits inside a function (a non-affine entry)."""
    from modelgen.model.model import _derivative

    x, y, u, w = sp.symbols("x y u w", real=True)
    shared = sp.cos(x) * (y + sp.Float(0.25)) / (x**2 + 1)
    exprs = [
        shared * u + shared * (2 * u - w) + sp.sin(y) * shared**2 * w,
        sp.Float(1.5) * x * y * u * w + 3 * (u + x) * (w - y) * (u - 2),
        sp.Abs(u) * x + sp.sqrt(u**2 + y) + sp.exp(u * x) * sp.tanh(w),
        (u + w) ** 3 / (x - sp.Rational(1, 3)) + x,
    ]
    free: dict = {}
    for v in (u, w, x):
        memo: dict = {}
        for e in exprs:
            assert sp.srepr(_derivative(e, v, memo, free)) == sp.srepr(e.diff(v))
