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
