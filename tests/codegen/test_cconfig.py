"""CConfig (modelgen/codegen/backends/c/config.py): what it refuses, and what its fields change."""

from __future__ import annotations

import pytest
import sympy as sp

from modelgen.codegen import Argument, Output, SymbolicFunction, build_program
from modelgen.codegen.backends.c import CConfig, generate_c
from modelgen.codegen.build import BuildOptions, render_model
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("target", "pdp11", r"unknown target 'pdp11'; known targets: host, atmega2560"),
        ("precision", "half", r"precision must be 'double' or 'float', got 'half'"),
        ("integrator", "leapfrog", r"unknown integrator 'leapfrog'"),
        ("parameters", "runtime", r"parameters must be one of prepared, baked, got 'runtime'"),
    ],
)
def test_an_unknown_field_value_is_refused_in_one_line(field, value, message):
    with pytest.raises(ModelgenError, match=message) as err:
        CConfig(**{field: value})
    assert "\n" not in str(err.value)
    # a build's options are checked the same way, before anything is derived
    if field in ("target", "precision", "integrator"):
        with pytest.raises(ModelgenError, match=message):
            BuildOptions(out_dir=".", **{field: value}).c_config()


def _divides() -> SymbolicFunction:
    a, b = sp.symbols("a b", real=True)
    return SymbolicFunction(
        "f", (Argument.vector("v", (a, b)),), (Output("y", sp.Matrix([a / b])),)
    )


def test_without_the_status_check_a_dividing_function_has_no_check():
    program = build_program(_divides())
    checked = generate_c("m", [program])["m.c"]
    unchecked = generate_c("m", [program], config=CConfig(status_check=False))["m.c"]
    assert "isfinite(check_sum_)" in checked
    assert "check_sum_" not in unchecked and "isfinite" not in unchecked
    assert "y[0] = " in unchecked


def test_a_baked_config_refuses_a_model_that_still_has_parameters():
    model = get_model("auv_lateral_2dof")
    assert model.parameters
    with pytest.raises(ModelgenError, match="still has .* parameter"):
        render_model(model, CConfig(parameters="baked"))


def test_the_config_fixes_the_real_type_and_the_target_note():
    src = generate_c("m", [build_program(_divides())], config=CConfig("float", "atmega2560"))
    assert "typedef float m_real;" in src["m.h"]
    assert "Target: atmega2560" in src["m.h"]
    assert CConfig(target="atmega2560").real_bytes == 4  # avr-gcc's double is 32-bit
