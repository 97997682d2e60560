"""A vehicle file's numbers: units by pint's registry, converted exactly to SI with their
dimension checked; values as exact numbers or spec-grammar expressions over [constants]."""

from pathlib import Path

import pytest
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.quantities import (
    conversion,
    dimension,
    exact_value,
    finite,
    read_constants,
    unit_factor,
)
from modelgen.model.toml_reader import Where
from modelgen.model.validate import InvalidValue

HERE = Where(Path("v.toml"), "rigid_body.m", 7)

#: Exact definitions, independent of pint: the international pound (1959), standard gravity
#: (3rd CGPM, 1901), the nautical mile (1852 m, 1929) and the degree.
POUND, GRAVITY = sp.Rational("0.45359237"), sp.Rational("9.80665")


def test_units_compare_by_dimension():
    assert dimension("N s/m") == dimension("kg/s")
    assert dimension("N m s^2") == dimension("kg m^2")
    assert dimension("kg") != dimension("kg m^2")
    assert dimension("flurg") is None


@pytest.mark.parametrize(
    "unit, factor",
    [
        ("cm", sp.Rational(1, 100)),
        ("mm", sp.Rational(1, 1000)),
        ("g", sp.Rational(1, 1000)),
        ("deg", sp.pi / 180),
        ("knot", sp.Rational(1852, 3600)),
        ("kgf", GRAVITY),
        ("lbf", POUND * GRAVITY),
        ("rpm", 2 * sp.pi / 60),
        ("kg/deg", 180 / sp.pi),
        ("g cm^2", sp.Rational(1, 10**7)),
    ],
)
def test_a_unit_converts_to_si_by_its_exact_factor(unit, factor):
    assert sp.simplify(unit_factor(unit)[0] - factor) == 0


@pytest.mark.parametrize(
    "given, expected",
    [
        ("N s/m", "kg/s"),
        ("kg m^2/rad", "kg m^2"),  # rad counts as 1, as SI has it
        ("N m s^2/rad^2", "kg m^2"),
        ("kg/m/rad", "kg/m"),
        ("kg/m s", "kg/s/m"),  # after '/', the whole group divides, as modelgen always read it
        ("kg*m**2/s", "kg m^2/s"),
        ("1/s", "rad/s"),
    ],
)
def test_every_spelling_modelgen_read_before_pint_still_reads_the_same(given, expected):
    assert conversion(given, expected) == 1


@pytest.mark.parametrize(
    "unit, message",
    [
        ("flurg", "unknown unit 'flurg' (pint's registry has no such unit)"),
        ("kg m2", "unknown unit 'm2'"),
        ("degC", "unit 'degC' is not a multiple of an SI unit"),
        ("kg^x", "unreadable unit 'kg^x'"),
        ("(kg)", "unreadable unit '(kg)'"),
        ("kg/", "unreadable unit 'kg/'"),
        ("kg", "unit 'kg' does not match the quantity (expected 'kg m^2')"),
        ("knot", "unit 'knot' does not match the quantity (expected 'kg m^2')"),
    ],
)
def test_an_unknown_or_wrong_unit_is_refused_naming_it(unit, message):
    with pytest.raises(InvalidValue, match=None) as err:
        conversion(unit, "kg m^2")
    assert message in str(err.value)


def test_a_value_is_the_decimal_written_or_an_exact_expression():
    rho, a, b = sp.Integer(1026), sp.Rational(4, 5), sp.Rational(19, 200)
    constants = {"rho": rho, "a": a, "b": b}
    assert exact_value(0.1, {}, HERE) == sp.Rational(1, 10)
    assert exact_value("1/3", {}, HERE) == sp.Rational(1, 3)
    m = exact_value("4/3*pi*rho*a*b**2", constants, HERE)
    assert m == sp.Rational(4, 3) * sp.pi * rho * a * b**2
    assert exact_value("sin(pi)", {}, HERE) == 0  # not 1.2e-16
    assert finite(m, HERE) == float(sp.N(m, 40))


@pytest.mark.parametrize(
    "raw, message",
    [
        ("rho*2", "v.toml:7: rigid_body.m: undeclared name 'rho'"),
        ("1/0", "v.toml:7: rigid_body.m: expression '1/0' is undefined (division by zero?)"),
        ("log(0)", "is undefined"),
        ("sqrt(-1)", "is not real"),
        ("__import__('os')", "unknown function '__import__'"),
        ("x.y", "attribute access is not allowed"),
        (True, "v.toml:7: rigid_body.m: must be a number or an expression (a string), got bool"),
        (float("nan"), "v.toml:7: rigid_body.m: value must be finite"),
    ],
)
def test_a_bad_value_is_one_line_with_file_line_and_key(raw, message):
    with pytest.raises(ModelgenError) as err:
        exact_value(raw, {}, HERE)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_value_beyond_the_largest_double_is_refused():
    with pytest.raises(ModelgenError, match=r"v.toml:7: rigid_body.m: 'exp\(1000\)' is not finite"):
        finite(exact_value("exp(1000)", {}, HERE), HERE, "exp(1000)")


def where(key: str) -> Where:
    return Where(Path("v.toml"), f"constants.{key}", 3)


def test_constants_build_on_earlier_ones_with_their_units_converted():
    constants = read_constants(
        {"L": {"value": 160, "unit": "cm"}, "a": "L/2", "rho": 1026, "U": {"value": 3,
         "unit": "knot", "note": "cruise"}},
        where,
    )  # fmt: skip
    assert constants == {"L": sp.Rational(8, 5), "a": sp.Rational(4, 5), "rho": 1026,
                         "U": sp.Rational(3 * 1852, 3600)}  # fmt: skip


@pytest.mark.parametrize(
    "table, message",
    [
        ({"a": "L/2", "L": 1.6}, "v.toml:3: constants.a: undeclared name 'L'"),  # order matters
        ({"pi": 3}, "'pi' is the name of a built-in function or constant"),
        ({"x": {"value": 1, "unit": "furlongz"}}, "unknown unit 'furlongz'"),
        ({"x": {"value": 1, "units": "m"}}, "a constant is a number, an expression or {"),
        ({"a": "0", "b": "1/a"}, "v.toml:3: constants.b: expression '1/a' is undefined"),
        ({"a": "exp(800)"}, "constants.a: 'exp(800)' is not finite"),
        (
            {"a": "3**1500/(3**1500 + 1)", "b": "a*a"},
            "constants.b: the exact value has more than 4096 bits",
        ),
    ],
)
def test_a_bad_constant_is_one_line_naming_it(table, message):
    with pytest.raises(ModelgenError) as err:
        read_constants(table, where)
    assert message in str(err.value) and "\n" not in str(err.value)
