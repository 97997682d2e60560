"""Near-valid TOML documents for the parser fuzz tests: shipped files with a few mutations.

A document is a shipped example, parameter set or scenario with one to four edits of its
lines: a line deleted, duplicated (a repeated key or table), swapped or truncated; a value
replaced by one of the wrong type, a huge or tiny or non-finite number, odd Unicode, an empty
or very long string; a key renamed or added; a number inside an array replaced (by another
or by an expression in a vehicle file's grammar); a unit replaced (known to pint, unknown,
of another dimension, malformed); an expression replaced by a hostile one; sometimes the
bytes themselves broken (not UTF-8, a NUL, CR line ends). :func:`check_rejection` is the
property every parser must keep.

``MODELGEN_FUZZ_SCALE`` (default 1) multiplies every test's number of documents; above 1 the
documents are random rather than the same in every run (``docs/security.md``).
"""

from __future__ import annotations

import os
import random
import re
from pathlib import Path

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

SCALE = max(1, int(os.environ.get("MODELGEN_FUZZ_SCALE", "1") or 1))

#: Replacement values: wrong types, extreme and non-finite numbers, odd text.
VALUES = (
    '""', '"x"', '"1"', "0", "-0.0", "-1", "1e308", "-1e308", "1e400", "5e-324", "2.5e-310",
    "inf", "-inf", "nan", "9" * 400, "-" + "9" * 30, "0x7fffffffffffffff", "true", "false",
    "[]", "[[]]", "[[1.0]]", "{}", "[1, 2]", '[1.0, "a"]', '["a", 1]', "{ value = 1 }",
    '{ value = "1", unit = "kg" }', '{ value = 1e309, unit = "kg" }', '{ value = nan }',
    "1979-05-27T07:32:00Z", "07:32:00", "'''multi\nline'''", '"\\u202e\\u0085"',
    '"\\u0000"', '"\\t"', '"é ü 𝔁 ∞"', '"' + "y" * 5000 + '"', '"a\\nb"', '"\\\\"',
    '"*/ /* ??/"', '"$(rm -rf /)"', "[" + ", ".join(["1.0"] * 2000) + "]",
)  # fmt: skip
#: Expression texts (spec equations, scenario right-hand sides and references).
EXPRESSIONS = (
    "x**99999", "2**2**2**2**2", "sin(", "1/0", "0/0", "__import__('os')", "x.y", "x[0]",
    "lambda: 1", "x if x else 1", "exp(1000)", "log(-1)", "acos(2)", "sqrt(-1)", "x" * 5000,
    "(" * 300 + "1" + ")" * 300, "1e400", "nan", "t", "sign(t)", "abs(", "9" * 5000, "",
    "x # comment", "α + β", "\u202ex",
)  # fmt: skip
#: Unit texts (a vehicle file's units go through pint's registry): known, unknown, offset,
#: of another dimension, malformed, huge powers.
UNITS = (
    "g", "cm", "mm", "deg", "knot", "lbf", "kgf", "rpm", "kg/deg", "g cm^2", "N s/m", "1/s",
    "kg*m**2", "flurg", "kg m2", "degC", "dB", "kg^x", "(kg)", "kg/", "/", "", " ", "kg^999",
    "km^-999", "pi", "e", "__class__", "kg m^2/rad^2", "m/s^2", "kg/m^3", "kg" * 40,
)  # fmt: skip
#: Values in a vehicle file's grammar: expressions of constants, a division by zero, overflow.
VALUE_TEXTS = (
    "rho*2", "4/3*pi*rho*a*b**2", "L/2", "1/0", "0/0", "exp(1000)", "10**400", "sqrt(-1)",
    "sin(pi)", "log(0)", "nope", "1e400", "-0.5", "2**2**2**2**2", "a.b", "(1", "x" * 300,
)  # fmt: skip
_UNIT = re.compile(r'unit\s*=\s*"[^"]*"')
_KEY_LINE = re.compile(r"^(\s*)([A-Za-z0-9_\"'.|-]+)(\s*=\s*)(.*)$")
_NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?(?![\w.])")


def _toml_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


#: One drawn number per edit seeds that edit's choices: Hypothesis's time per draw, not the
#: parsers', was most of a first version's (a strategy per choice); a failing document still
#: shrinks to fewer edits, and its bytes are in the report.
_N = st.integers(0, 2**16)
_SEED = st.integers(0, 2**32 - 1)
_KINDS = ("delete", "duplicate", "swap", "truncate", "value", "value", "value", "rename", "add",
          "header", "number", "expression", "unit", "unit", "number expression")  # fmt: skip
_NAMES = ("X_udot", "m", "nope", "name", "kind", "value", "unit", "x0", "Name", "m ", "é", "a.b",
          '"quoted key"', "extra", "description", "rho", "X_u", "pi", "L")  # fmt: skip
_HEADERS = ("[parameters]", "[equations]", "[[case]]", "[extra]", "[vehicle]", "[rigid_body]",
            "[models.x]", "[scenario]", "[claims]", "[[claims.settling]]", "[plant]",
            "[constants]", "[models.x.overrides]")  # fmt: skip
_DAMAGE = ("none",) * 12 + ("utf8", "nul", "crlf", "bom")


def _pick(draw, options):
    return options[draw(_N) % len(options)]


def _edit(rng: random.Random, lines: list[str]) -> list[str]:
    """One edit of ``lines`` (a new list), its choices from ``rng``."""

    def draw(_strategy) -> int:
        return rng.randrange(2**16)

    lines = list(lines)
    n = len(lines)
    i = draw(_N) % max(n, 1)
    kind = _pick(draw, _KINDS)
    line = lines[i] if n else ""
    key = _KEY_LINE.match(line)
    if kind == "delete" and n:
        del lines[i]
    elif kind == "duplicate" and n:
        lines.insert(draw(_N) % (n + 1), line)
    elif kind == "swap" and n:
        j = draw(_N) % n
        lines[i], lines[j] = lines[j], lines[i]
    elif kind == "truncate" and n:
        lines = lines[:i] + [line[: draw(_N) % (len(line) + 1)]]
    elif kind == "value" and key:
        lines[i] = key.group(1) + key.group(2) + key.group(3) + _pick(draw, VALUES)
    elif kind == "rename" and key:
        lines[i] = key.group(1) + _pick(draw, _NAMES) + key.group(3) + key.group(4)
    elif kind == "add":
        lines.insert(i, f"{_pick(draw, _NAMES)} = {_pick(draw, VALUES)}")
    elif kind == "header":
        lines.insert(i, _pick(draw, _HEADERS))
    elif kind == "number" and _NUMBER.search(line):
        m = _pick(draw, list(_NUMBER.finditer(line)))
        lines[i] = line[: m.start()] + _pick(draw, VALUES[:18]) + line[m.end() :]
    elif kind == "unit" and _UNIT.search(line):
        m = _pick(draw, list(_UNIT.finditer(line)))
        lines[i] = (
            line[: m.start()] + f"unit = {_toml_string(_pick(draw, UNITS))}" + line[m.end() :]
        )
    elif kind == "number expression" and _NUMBER.search(line):
        m = _pick(draw, list(_NUMBER.finditer(line)))
        lines[i] = line[: m.start()] + _toml_string(_pick(draw, VALUE_TEXTS)) + line[m.end() :]
    elif kind == "expression" and key and '"' in key.group(4):
        text = _toml_string(_pick(draw, EXPRESSIONS))
        lines[i] = key.group(1) + key.group(2) + key.group(3) + text
    return lines


@st.composite
def mutated(draw, documents: dict[str, str]) -> tuple[str, bytes]:
    """(base name, bytes) of a shipped document after one to four edits, and rarely broken
    bytes."""
    name = _pick(draw, sorted(documents))
    lines = documents[name].splitlines()
    for _ in range(1 + draw(_N) % 4):
        lines = _edit(random.Random(draw(_SEED)), lines)
    data = ("\n".join(lines) + "\n").encode("utf-8", "surrogatepass")
    damage = _pick(draw, _DAMAGE)
    if damage == "utf8":
        data = data[: len(data) // 2] + b"\xff\xfe" + data[len(data) // 2 :]
    elif damage == "nul":
        data = data.replace(b"=", b"=\x00", 1)
    elif damage == "crlf":
        data = data.replace(b"\n", b"\r\n")
    elif damage == "bom":
        data = b"\xef\xbb\xbf" + data
    return name, data


def fuzz_settings(examples: int) -> settings:
    """``examples`` documents (times MODELGEN_FUZZ_SCALE), no deadline (the machines are
    shared), nothing saved between runs; the same documents in every run unless scaled up."""
    return settings(
        max_examples=examples * SCALE,
        deadline=None,
        database=None,
        derandomize=SCALE == 1,
        suppress_health_check=[
            HealthCheck.too_slow,
            HealthCheck.data_too_large,
            HealthCheck.filter_too_much,
        ],  # fmt: skip
    )


_LINE = re.compile(r"^(?P<file>.+?):(?P<line>\d+): ")
#: Messages about something the document lacks, or about the whole file: no line to give.
_NO_LINE = re.compile(
    r"missing|no value for|is required|with at least one|has no equation|not UTF-8|"
    r"larger than|give exactly one of|expected at least one"
)


def check_rejection(message: str, path: Path) -> None:
    """A rejection is one line that starts with the file (its name for a scenario) and, unless
    it is about something the document lacks, the line it is about."""
    assert "\n" not in message and "\r" not in message, message
    assert message.startswith((str(path), path.name)), message
    # tomllib's own location of a syntax error is the line too
    has_line = _LINE.match(message) or re.search(
        r"\(at line \d+, column \d+\)|\(at end of document\)", message
    )
    assert has_line or _NO_LINE.search(message), message
