"""The TOML reader of model files: text, parsed data and the line of every key.

A spec, a vehicle file, a parameter file and a scenario all read their TOML through here, so a
mistake names ``FILE:LINE: key`` the same way everywhere (:class:`Where`).
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from modelgen.errors import ModelgenError

__all__ = ["TomlFile", "Where", "parse_toml", "read_text", "read_toml", "toml_key_lines"]

#: The largest model file read (a guard against a file that is not one).
MAX_FILE_BYTES = 10_000_000


@dataclass(frozen=True)
class Where:
    """Where a value sits: the file, the dotted TOML key, and its line (0 when unknown)."""

    path: Path
    key: str
    line: int

    def error(self, message: str) -> ModelgenError:
        loc = f"{self.path}:{self.line}" if self.line else str(self.path)
        return ModelgenError(f"{loc}: {self.key}: {message}")


@dataclass(frozen=True)
class TomlFile:
    """A read TOML file: its path, its parsed data and the 1-based line of each key."""

    path: Path
    data: dict[str, Any]
    lines: dict[tuple[str, ...], int]


def read_toml(path: str | Path) -> TomlFile:
    """Read, parse and scan the TOML file at ``path`` (one-line ModelgenErrors, with the line
    of a syntax error)."""
    path = Path(path)
    text = read_text(path)
    return TomlFile(path, parse_toml(path, text), toml_key_lines(text))


def read_text(path: Path) -> str:
    """The UTF-8 text of a model file (a spec or a vehicle file); a one-line ModelgenError when
    it does not exist, is too large or is not UTF-8."""
    if not path.is_file():
        raise ModelgenError(f"spec file {str(path)!r} does not exist")
    if path.stat().st_size > MAX_FILE_BYTES:
        raise ModelgenError(f"{path}: spec file larger than {MAX_FILE_BYTES // 10**6} MB")
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise ModelgenError(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    except OSError as err:
        raise ModelgenError(f"{path}: cannot read spec file: {err.strerror}") from None


_TOML_AT_RE = re.compile(r"\s*\(at line (\d+), column (\d+)\)$")


def parse_toml(path: Path, text: str) -> dict[str, Any]:
    """The parsed TOML; a syntax error is ``FILE:LINE: invalid TOML (syntax error ...)``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        # tomllib (3.11) puts the place only in its message: "... (at line 3, column 5)"
        reason = str(err)
        if at := _TOML_AT_RE.search(reason):
            line, column = at.groups()
            raise ModelgenError(f"{path}:{line}: invalid TOML (syntax error at line {line}, "
                                f"column {column}): {reason[: at.start()]}") from None  # fmt: skip
        raise ModelgenError(f"{path}: invalid TOML (syntax error): {reason}") from None


_BARE_OR_QUOTED = r'(?:[A-Za-z0-9_-]+|"(?:[^"\\]|\\.)*"|\'[^\']*\')'
_DOTTED = rf"{_BARE_OR_QUOTED}(?:\s*\.\s*{_BARE_OR_QUOTED})*"
_HEADER_RE = re.compile(rf"\s*\[\s*({_DOTTED})\s*\]")
_ARRAY_HEADER_RE = re.compile(rf"\s*\[\[\s*({_DOTTED})\s*\]\]")
_KEY_RE = re.compile(rf"\s*({_DOTTED})\s*=")
_PART_RE = re.compile(_BARE_OR_QUOTED)


def _split_key(dotted: str) -> tuple[str, ...]:
    parts = []
    for raw in _PART_RE.findall(dotted):
        if raw[0] in "\"'":
            raw = raw[1:-1]
        parts.append(raw)
    return tuple(parts)


def toml_key_lines(text: str) -> dict[tuple[str, ...], int]:
    """The 1-based line of each key and table header in a TOML text (first occurrence).

    A small scanner, not a TOML parser (tomllib has already checked the syntax): it follows
    ``[table]`` headers and ``key = value`` lines, and skips over the rest of each value,
    including strings, comments and arrays or inline tables that continue on later lines. The
    n-th ``[[name]]`` table is the key ``(name, "#n")`` (1-based), its keys below it.
    """
    found: dict[tuple[str, ...], int] = {}
    table: tuple[str, ...] = ()
    entries: dict[tuple[str, ...], int] = {}
    depth, delim = 0, None
    for number, line in enumerate(text.splitlines(), start=1):
        start = 0
        if depth == 0 and delim is None:
            array = _ARRAY_HEADER_RE.match(line)
            if array:
                # [[case]]: the n-th table of the array is ("case", "#n"); its keys follow it
                path = _split_key(array.group(1))
                entries[path] = entries.get(path, 0) + 1
                table = (*path, f"#{entries[path]}")
                _record(found, table, number)
                continue
            if line.lstrip().startswith("[["):
                table = ("[[array of tables]]",)  # unreadable header: keys go nowhere
                continue
            header = _HEADER_RE.match(line)
            if header:
                table = _split_key(header.group(1))
                _record(found, table, number)
                continue
            key = _KEY_RE.match(line)
            if not key:
                continue
            _record(found, table + _split_key(key.group(1)), number)
            start = key.end()
        depth, delim = _skip_value(line, start, depth, delim)
    return found


def _record(found: dict[tuple[str, ...], int], key: tuple[str, ...], number: int) -> None:
    """``key`` and each of its parents (``[a.b]`` also defines ``a``) at line ``number``,
    unless an earlier line has them."""
    for depth in range(1, len(key) + 1):
        found.setdefault(key[:depth], number)


def _skip_value(line: str, i: int, depth: int, delim: str | None) -> tuple[int, str | None]:
    """Scan a TOML value's text on one line; return the bracket depth and open multi-line string
    delimiter at its end."""
    while i < len(line):
        c = line[i]
        if delim is not None:
            if c == "\\" and delim in ('"', '"""'):
                i += 2
                continue
            if line.startswith(delim, i):
                i += len(delim)
                if len(delim) == 3:  # up to two quotes may end the content: """a""""
                    while i < len(line) and line[i] == delim[0]:
                        i += 1
                delim = None
                continue
            i += 1
            continue
        if c == "#":
            break
        if line.startswith('"""', i) or line.startswith("'''", i):
            delim = line[i : i + 3]
            i += 3
            continue
        if c in "\"'":
            delim = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
        i += 1
    if delim in ('"', "'"):
        delim = None  # a one-line string cannot continue on the next line
    return depth, delim
