"""Typed fields of scenario tables: each field kind is a small class that parses and checks a value.

A table's schema is a mapping ``{key: Field}``; :func:`validate_table` rejects unknown keys,
fills defaults and raises :class:`SchemaError` naming the key (the scenario loader adds the file
name). Numbers must be finite: TOML admits ``nan`` and ``inf``, a design never does.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from modelgen.errors import ModelgenError
from modelgen.model.validate import InvalidValue, check_number

__all__ = [
    "SchemaError",
    "Field",
    "Text",
    "Number",
    "Integer",
    "Flag",
    "Choice",
    "Names",
    "Vector",
    "Matrix",
    "Matrices",
    "WordOrNumber",
    "Expressions",
    "validate_table",
]

_MISSING = object()


class SchemaError(ModelgenError):
    """A value that does not fit its field; ``where`` names the key (``[rde] alpha``)."""

    def __init__(self, where: str, message: str) -> None:
        super().__init__(f"{where}: {message}")
        self.where = where


def _number(value: Any, where: str) -> float:
    # the model layer's one rule for user numbers (finite int or float, not a boolean)
    try:
        return check_number(value)
    except InvalidValue as err:
        raise SchemaError(where, str(err)) from None


@dataclass(frozen=True)
class Field:
    """One key of a table: required, or optional with a default; ``doc`` for the docs."""

    required: bool = False
    default: Any = None
    doc: str = ""

    def parse(self, value: Any, where: str) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError


@dataclass(frozen=True)
class Text(Field):
    """A string, at most ``max_len`` printable characters."""

    max_len: int = 2000

    def parse(self, value: Any, where: str) -> str:
        if not isinstance(value, str):
            raise SchemaError(where, f"expected a string, got {value!r}")
        if len(value) > self.max_len:
            raise SchemaError(where, f"longer than {self.max_len} characters")
        if not value.isprintable():
            raise SchemaError(where, "contains control or line-separator characters")
        return value


@dataclass(frozen=True)
class Number(Field):
    """A finite number; ``positive`` demands > 0, ``nonnegative`` >= 0."""

    positive: bool = False
    nonnegative: bool = False

    def parse(self, value: Any, where: str) -> float:
        v = _number(value, where)
        if self.positive and not v > 0:
            raise SchemaError(where, f"expected a positive number, got {value!r}")
        if self.nonnegative and v < 0:
            raise SchemaError(where, f"expected a non-negative number, got {value!r}")
        return v


@dataclass(frozen=True)
class Integer(Field):
    """An integer >= ``minimum``."""

    minimum: int = 0

    def parse(self, value: Any, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < self.minimum:
            raise SchemaError(where, f"expected an integer >= {self.minimum}, got {value!r}")
        return value


@dataclass(frozen=True)
class Flag(Field):
    """true or false."""

    def parse(self, value: Any, where: str) -> bool:
        if not isinstance(value, bool):
            raise SchemaError(where, f"expected true or false, got {value!r}")
        return value


@dataclass(frozen=True)
class Choice(Field):
    """One of ``choices`` (strings)."""

    choices: tuple[str, ...] = ()

    def parse(self, value: Any, where: str) -> str:
        if value not in self.choices:
            raise SchemaError(
                where, f"expected one of {', '.join(map(repr, self.choices))}, got {value!r}"
            )
        return value


@dataclass(frozen=True)
class Names(Field):
    """A non-empty list of strings."""

    def parse(self, value: Any, where: str) -> list[str]:
        if not isinstance(value, list) or not value or not all(isinstance(s, str) for s in value):
            raise SchemaError(where, "expected a non-empty list of strings")
        return [Text().parse(s, where) for s in value]


@dataclass(frozen=True)
class Vector(Field):
    """A non-empty list of finite numbers, of ``length`` entries when given."""

    length: int | None = None

    def parse(self, value: Any, where: str) -> list[float]:
        if not isinstance(value, list) or not value:
            raise SchemaError(where, "expected a non-empty list of numbers")
        out = [_number(x, where) for x in value]
        if self.length is not None and len(out) != self.length:
            raise SchemaError(where, f"expected {self.length} entries, got {len(out)}")
        return out


def _matrix(value: Any, where: str) -> np.ndarray:
    if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
        raise SchemaError(where, "expected a matrix (a list of rows)")
    widths = {len(r) for r in value}
    if len(widths) != 1 or 0 in widths:
        raise SchemaError(where, "matrix rows have different lengths")
    return np.array([[_number(x, where) for x in r] for r in value], dtype=float)


@dataclass(frozen=True)
class Matrix(Field):
    """One matrix (a list of rows)."""

    def parse(self, value: Any, where: str) -> np.ndarray:
        return _matrix(value, where)


@dataclass(frozen=True)
class Matrices(Field):
    """A non-empty list of matrices; with ``one_or_many``, a single matrix is a list of one."""

    one_or_many: bool = False

    def parse(self, value: Any, where: str) -> list[np.ndarray]:
        single = (
            isinstance(value, list)
            and value
            and isinstance(value[0], list)
            and value[0]
            and not isinstance(value[0][0], list)
        )
        if self.one_or_many and single:
            return [_matrix(value, where)]
        if not isinstance(value, list) or not value:
            raise SchemaError(where, "expected a non-empty list of matrices")
        return [_matrix(m, f"{where}[{k + 1}]") for k, m in enumerate(value)]


@dataclass(frozen=True)
class WordOrNumber(Field):
    """The word ``word`` (a rule the docs describe) or a non-negative finite number."""

    word: str = "rule"

    def parse(self, value: Any, where: str) -> str | float:
        if value == self.word:
            return value
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
            or value < 0
        ):
            raise SchemaError(
                where, f"expected {self.word!r} or a non-negative number, got {value!r}"
            )
        return float(value)


@dataclass(frozen=True)
class Expressions(Field):
    """A list of numbers or expression strings (parsed later, where the symbols are known)."""

    def parse(self, value: Any, where: str) -> list[float | str]:
        if not isinstance(value, list) or not value:
            raise SchemaError(where, "expected a non-empty list of numbers or expressions")
        return [
            Text(max_len=2000).parse(v, where) if isinstance(v, str) else _number(v, where)
            for v in value
        ]


def validate_table(
    table: Any, fields: Mapping[str, Field], where: str, ignore: Sequence[str] = ()
) -> dict[str, Any]:
    """``table`` checked against ``fields``: unknown keys rejected, defaults filled in.

    Keys in ``ignore`` are left to the caller (e.g. a case's ``name`` and ``kind``).
    """
    if not isinstance(table, dict):
        raise SchemaError(where, "expected a table")
    for key in table:
        if key not in fields and key not in ignore:
            known = ", ".join([*ignore, *fields]) or "none"
            raise SchemaError(f"{where} {key}", f"unknown key (known: {known})")
    out: dict[str, Any] = {}
    for key, field in fields.items():
        if key in table:
            out[key] = field.parse(table[key], f"{where} {key}")
        elif field.required:
            raise SchemaError(f"{where} {key}", "missing field")
        else:
            out[key] = field.default
    return out
