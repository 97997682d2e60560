"""A vehicle file's numbers: exact values of numbers or spec-grammar expressions, units by pint.

A value is a TOML number or a string in the spec grammar (``"4/3*pi*rho*a*b**2"``) over ``pi``
and the file's ``[constants]``; both are read exactly (the decimal written, 0.1 is 1/10, and
sympy's exact arithmetic), and rounded to a double once, at the end. A unit is a product of
names from pint's own registry (``kg``, ``cm``, ``deg``, ``knot``, ``lbf``, ...) with integer
powers and ``/``; its factor to SI is exact too (pint's definitions are decimals; its ``pi``,
held to 50 digits, is recognised and made sympy's ``pi``). Nothing is evaluated with ``eval``
and a file cannot define units: the registry is pint's shipped one (``docs/security.md``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from fractions import Fraction
from functools import cache, lru_cache
from typing import Any

import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.limits import check_expression
from modelgen.model.spec import _check_name, _expression, _short
from modelgen.model.toml_reader import Where
from modelgen.model.validate import MAX_UNIT_CHARS, InvalidValue, check_number, check_text

__all__ = ["Dimension", "conversion", "dimension", "exact_value", "finite", "read_constants",
           "unit_factor"]  # fmt: skip

#: A unit's dimension: pint's dimensionality as sorted ((base dimension, exponent), ...).
Dimension = tuple[tuple[str, Fraction], ...]

_FACTOR = re.compile(r"(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?:\^(?P<power>[-+]?\d{1,3}))?")
_GRAMMAR = "names of pint's registry joined by spaces or *, with ^ or ** integer powers, and /"
#: Bits of an exact constant's numerator or denominator: a chain of products doubles them.
_MAX_BITS = 4096
#: An irrational constant of more operations than this is kept as a 40-digit number rather than a
#: tree: every later use would evaluate the whole tree again (Lamb's k-factors: seconds).
_MAX_EXACT_OPS, _DIGITS = 12, 40


@cache
def _registry():
    """pint's shipped registry with exact (Fraction) factors, built on first use (about 1 s)."""
    import pint

    return pint.UnitRegistry(non_int_type=Fraction)


@cache
def _pi() -> Fraction:
    return Fraction(_registry().Quantity(1, "pi").to_base_units().magnitude)


def _exact(factor: Fraction) -> sp.Expr:
    """pint's factor as a sympy number: its definitions are decimals, but for ``pi`` (degree =
    pi/180 rad), which it holds to 50 digits: a power of it is recognised by what is left
    being a short fraction."""
    for k in (0, 1, -1, 2, -2, 3, -3):
        rest = factor / _pi() ** k
        if rest.denominator < 10**30:
            return sp.Rational(rest.numerator, rest.denominator) * sp.pi**k
    return sp.Rational(factor.numerator, factor.denominator)


@lru_cache(maxsize=1024)
def _name(name: str) -> tuple[sp.Expr, dict[str, Fraction]]:
    """(exact factor to SI base units, dimensionality) of one registry name, e.g. ``cm``."""
    import pint

    try:
        one, two = (_registry().Quantity(k, name).to_base_units() for k in (1, 2))
    except (pint.PintError, AttributeError, ValueError):
        raise InvalidValue(f"unknown unit {name!r} (pint's registry has no such unit)") from None
    except (TypeError, ArithmeticError):  # a logarithmic unit in exact arithmetic
        one, two = None, None
    if one is None or two.magnitude != 2 * one.magnitude:  # degC, dB: an offset, a logarithm
        raise InvalidValue(f"unit {name!r} is not a multiple of an SI unit")
    return _exact(Fraction(one.magnitude)), dict(one.dimensionality)


def _terms(text: str) -> list[tuple[str, int]]:
    """(name, power) of each factor of ``kg m^2/s``: after each ``/`` the whole group divides,
    so that ``kg/m s`` is kg/(m s), as modelgen has always read it."""
    groups = text.replace("**", "^").replace("*", " ").split("/")
    out: list[tuple[str, int]] = []
    for sign, group in enumerate(groups):
        tokens = group.split()
        if tokens == ["1"] and sign == 0 and len(groups) > 1:
            continue  # 1/s
        if not tokens:
            raise InvalidValue(f"unreadable unit {text!r} (use {_GRAMMAR})")
        for token in tokens:
            match = _FACTOR.fullmatch(token)
            if not match:
                raise InvalidValue(f"unreadable unit {text!r} (use {_GRAMMAR})")
            power = int(match["power"] or 1)
            out.append((match["name"], -power if sign else power))
    return out


@lru_cache(maxsize=1024)
def unit_factor(text: str) -> tuple[sp.Expr, Dimension]:
    """The exact factor of unit ``text`` to SI base units and its dimension (``deg`` ->
    (pi/180, ()), ``N s/m`` -> (1, kg/s)); InvalidValue for text pint cannot read."""
    check_text(text, MAX_UNIT_CHARS)
    factor: sp.Expr = sp.Integer(1)
    total: dict[str, Fraction] = {}
    for name, power in _terms(text):
        scale, dims = _name(name)
        factor *= scale**power
        for key, exponent in dims.items():
            total[key] = total.get(key, Fraction(0)) + exponent * power
    return factor, tuple(sorted((k, v) for k, v in total.items() if v))


def dimension(unit: str) -> Dimension | None:
    """The dimension of ``unit`` ('kg m^2/s', 'N s/m', 'knot'), None if pint cannot read it."""
    try:
        return unit_factor(unit)[1]
    except InvalidValue:
        return None


def conversion(given: object, expected: str) -> sp.Expr:
    """The exact factor from unit ``given`` to the SI unit ``expected`` (1 for ``N s/m`` to
    ``kg/s``, 180/pi for ``kg/deg`` to ``kg/rad``); InvalidValue if unreadable or of another
    dimension (radians count as 1, as SI has them)."""
    if not isinstance(given, str):
        raise InvalidValue(f"a unit must be a string, got {given!r}")
    factor, dims = unit_factor(given)
    want, want_dims = unit_factor(expected)
    if dims != want_dims:
        raise InvalidValue(f"unit {given!r} does not match the quantity (expected {expected!r})")
    return factor / want


# -- values ---------------------------------------------------------------------------------------
def exact_value(raw: object, constants: Mapping[str, sp.Expr], at: Where) -> sp.Expr:
    """A number (the decimal written, exactly) or an expression in the spec grammar over ``pi``
    and ``constants``, as an exact sympy number; a one-line error at ``at`` otherwise."""
    if isinstance(raw, str):
        expr = _expression(raw, constants, at)
        if expr.free_symbols:  # the names are the constants' values: cannot happen
            raise at.error(f"expression {_short(raw)!r} is not a number")
        return expr
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        kind = type(raw).__name__ if not isinstance(raw, list | dict) else "a list or table"
        raise at.error(f"must be a number or an expression (a string), got {kind}")
    try:  # the shared rule: finite, and an integer too large for a double is refused
        check_number(raw)
    except InvalidValue as err:
        raise at.error(str(err)) from None
    return sp.Integer(raw) if isinstance(raw, int) else sp.Rational(repr(raw))


def finite(expr: sp.Expr, at: Where, what: object = None) -> float:
    """The double nearest ``expr``, which must be real and finite; ``what`` is the text the
    file wrote, for the message."""
    shown = _short(str(expr if what is None else what), 60)
    try:
        value = float(expr) if expr.is_Rational else float(sp.N(expr, 30))
    except (TypeError, ValueError, ArithmeticError):
        raise at.error(f"{shown!r} is not a real number") from None
    if not math.isfinite(value):
        raise at.error(f"{shown!r} is not finite (beyond the largest double)")
    return value


def _bounded(expr: sp.Expr, at: Where) -> sp.Expr:
    """``expr`` if a later expression can build on it: not too many digits or nodes."""
    if expr.is_Rational:
        p, q = expr.as_numer_denom()
        if max(abs(int(p)).bit_length(), int(q).bit_length()) > _MAX_BITS:
            raise at.error(f"the exact value has more than {_MAX_BITS} bits: simplify it")
    try:
        check_expression(expr, "the exact value")
    except ModelgenError as err:
        raise at.error(str(err)) from None
    return expr


def read_constants(
    table: Mapping[str, Any], where: Callable[[str], Where], reserved: Sequence[str] = ()
) -> dict[str, sp.Expr]:
    """``[constants]``: name = number, expression of earlier constants, or ``{ value = ...,
    unit = "..." }`` (converted to SI base units), each a sympy number by name: exact, but for
    a long irrational expression, which is kept to 40 digits."""
    out: dict[str, sp.Expr] = {}
    for name, raw in table.items():
        at = where(name)
        _check_name(name, at)
        if name in reserved:
            raise at.error(f"{name!r} is a name the file already uses; choose another")
        value = _bounded(_constant(raw, out, at), at)
        finite(value, at, raw.get("value") if isinstance(raw, dict) else raw)
        if not value.is_Rational and sp.count_ops(value) > _MAX_EXACT_OPS:
            value = sp.Float(sp.N(value, _DIGITS), _DIGITS)
        out[name] = value
    return out


def _constant(raw: object, constants: Mapping[str, sp.Expr], at: Where) -> sp.Expr:
    if not isinstance(raw, dict):
        return exact_value(raw, constants, at)
    extra = sorted(set(raw) - {"value", "unit", "note"})
    if extra or "value" not in raw:
        raise at.error('a constant is a number, an expression or { value = ..., unit = "..." }')
    value = exact_value(raw["value"], constants, at)
    if "note" in raw:
        _checked_text(raw["note"], at)
    if "unit" not in raw:
        return value
    unit = raw["unit"]
    if not isinstance(unit, str):
        raise at.error(f"a unit must be a string, got {unit!r}")
    try:
        return value * unit_factor(unit)[0]
    except InvalidValue as err:
        raise at.error(str(err)) from None


def _checked_text(value: object, at: Where) -> str:
    try:
        return check_text(value)
    except InvalidValue as err:
        raise at.error(str(err)) from None
