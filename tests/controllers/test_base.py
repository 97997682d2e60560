"""The Controller protocol: what a controller declares is checked where it is declared."""

from __future__ import annotations

import pytest
import sympy as sp

from modelgen.controllers.base import ArgSpec, Controller, Role, Signal, StateBlock
from modelgen.errors import ModelgenError

x = sp.ImmutableMatrix(sp.symbols("a b", real=True))
f = sp.ImmutableMatrix(sp.symbols("f0 f1", real=True))


def test_a_state_block_derivative_must_have_the_block_shape():
    with pytest.raises(ModelgenError, match=r"state block 'f': derivative has shape \(3, 1\)"):
        StateBlock(ArgSpec("f", f, "vector"), sp.ImmutableMatrix([1, 2, 3]))


def test_a_symmetric_block_needs_a_symmetric_derivative_and_only_it_is_monitored():
    P = sp.ImmutableMatrix(2, 2, lambda i, j: sp.Symbol(f"P{min(i, j)}{max(i, j)}"))
    with pytest.raises(ModelgenError, match="symmetric derivative"):
        StateBlock(ArgSpec("P", P, "symmetric"), sp.ImmutableMatrix([[0, 1], [0, 0]]))
    with pytest.raises(ModelgenError, match="only a symmetric block"):
        StateBlock(ArgSpec("f", f, "vector"), f, positive_definite=True)
    assert StateBlock(ArgSpec("P", P, "symmetric"), P).size == 3


class _Toy(Controller):
    kind = "toy"

    def __init__(self, block_name="f"):
        self.name = "toy"
        self.block_name = block_name

    @classmethod
    def from_case(cls, name, fields, context, design=True):
        return cls()

    @property
    def signals(self):
        return (Signal(ArgSpec("x", x, "vector"), Role.PLANT_STATE),)

    @property
    def state_blocks(self):
        return (StateBlock(ArgSpec(self.block_name, f, "vector"), -f),)

    @property
    def output(self):
        return ArgSpec("u", sp.ImmutableMatrix([x[0] + f[0]]), "vector")


def test_a_kind_draws_no_report_figures_of_its_own_by_default():
    assert _Toy().figures({"t": [0.0, 1.0], "x": [[0.0, 0.0]] * 2}) == []


def test_functions_are_the_output_law_one_rhs_per_block_and_the_extras():
    fns = {fn.name: fn for fn in _Toy().functions()}
    assert set(fns) == {"control", "rhs_f"}
    assert [a.name for a in fns["control"].inputs] == ["x", "f"]
    assert fns["rhs_f"].outputs[0].matrix == -f
    example = _Toy().example_inputs()
    assert example == {"x": [0.1, 0.15000000000000002], "f": [0.0, 0.0]}


@pytest.mark.parametrize("name", ["state", "dt", "y_f", "k2_f", "not an identifier"])
def test_names_the_generated_step_uses_are_refused(name):
    with pytest.raises(ModelgenError, match="reserved or not an identifier"):
        _Toy(name).functions()


def test_extra_functions_need_identifier_names_that_do_not_repeat():
    from modelgen.controllers.base import FunctionSpec

    class Extra(_Toy):
        def __init__(self, name):
            super().__init__()
            self.extra = name

        def extra_functions(self):
            return (FunctionSpec(self.extra, (), (ArgSpec("y", x, "vector"),)),)

    for name in ('bad"name', "control"):
        with pytest.raises(ModelgenError, match="is not an identifier or repeats"):
            Extra(name).functions()
