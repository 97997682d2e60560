"""The one validation of user-supplied values, shared by spec files and parameter-set files.

Every parameter source goes through these checks, so that a value means the same thing wherever
it is written:

- **numbers** are int or float (not booleans) and finite: ``nan`` and ``inf`` are refused;
- **keys** of a table are among the documented ones, and a typo is named with a suggestion;
- **free text** (a description, a reference, a unit, a note) is *printable* text of bounded
  length: ``str.isprintable()`` holds, i.e. no control character (NUL, tab, newline, carriage
  return, U+0085, ...), no format character (bidirectional overrides), no line or paragraph
  separator (U+2028, U+2029) and no space other than the ASCII space, and at most
  :data:`MAX_TEXT_CHARS` characters (:data:`MAX_UNIT_CHARS` for a unit). Free text still goes
  through the escaping of :mod:`modelgen.codegen.templating` when it reaches generated files:
  this rule keeps the output one line and readable, the escaping keeps it inert.

The checks raise :class:`InvalidValue` with a message that does not say where the value is;
each file format adds its own location (file, line, key).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable

__all__ = ["InvalidValue", "MAX_TEXT_CHARS", "MAX_UNIT_CHARS", "check_keys", "check_number",
           "check_range", "check_text"]  # fmt: skip

#: Longest free-text field (description, reference, source, note), in characters.
MAX_TEXT_CHARS = 500
#: Longest unit string, in characters.
MAX_UNIT_CHARS = 64


class InvalidValue(ValueError):
    """A value breaks the shared rules; ``str(error)`` says how, without a location."""


def _type_name(value: object) -> str:
    return {
        bool: "a boolean", int: "an integer", float: "a number", str: "a string",
        list: "a list", dict: "a table",
    }.get(type(value), type(value).__name__)  # fmt: skip


def check_number(value: object) -> float:
    """``value`` as a float if it is a finite int or float (not a boolean)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidValue(f"value must be a number, got {_type_name(value)}")
    try:
        out = float(value)
    except OverflowError:
        bits = value.bit_length()  # type: ignore[union-attr]
        raise InvalidValue(f"value must be finite, got an integer of {bits} bits") from None
    if not math.isfinite(out):
        raise InvalidValue(f"value must be finite, got {value}")
    return out


def check_range(value: object) -> tuple[float, float]:
    """``value`` as ``(low, high)`` if it is a list of two finite numbers with low <= high (an
    entry of a ``[ranges]`` table: the operating box of one state, input or disturbance)."""
    if not isinstance(value, list) or len(value) != 2:
        got = f"{len(value)} values" if isinstance(value, list) else _type_name(value)
        raise InvalidValue(f"a range must be [low, high], got {got}")
    low, high = (check_number(v) for v in value)
    if low > high:
        raise InvalidValue(f"a range must be [low, high] with low <= high, got [{low}, {high}]")
    return low, high


def check_text(value: object, limit: int = MAX_TEXT_CHARS) -> str:
    """``value`` if it is a printable string of at most ``limit`` characters."""
    if not isinstance(value, str):
        raise InvalidValue(f"must be a string, got {_type_name(value)}")
    if len(value) > limit:
        raise InvalidValue(f"text longer than {limit} characters ({len(value)})")
    for i, char in enumerate(value):
        if not char.isprintable():
            raise InvalidValue(
                f"text must be printable on one line: character {i + 1} is U+{ord(char):04X}"
            )
    return value


def check_keys(keys: Iterable[str], allowed: Iterable[str], what: str) -> None:
    """Refuse the first key of ``keys`` not in ``allowed``, naming the closest allowed one."""
    allowed = list(allowed)
    for key in keys:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise InvalidValue(f"unknown {what} {key!r}{hint}; allowed: {', '.join(allowed)}")
