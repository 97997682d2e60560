"""The Jinja2 environment shared by every backend: strict, trimmed, cached, and escaping.

Templates are looked up first in a user folder (``modelgen build --templates DIR``; a partial
folder is fine: missing templates fall back to the shipped ones) and then in
:func:`modelgen.resources.templates_dir`. Nothing version- or time-dependent is ever passed to a
template, so rendering is deterministic.

**Escaping.** Every ``{{ value }}`` a template prints passes through the escaping function of
the template's output language (picked from its file name: ``*.c.jinja``/``*.h.jinja`` C,
``*.py.jinja`` Python, ``*.mk.jinja`` Make, ``*.cmake.jinja`` CMake, ``*.tex.jinja`` LaTeX,
``*.xml.jinja`` XML) as the environment's ``finalize`` hook, so a template cannot forget it. Only
a value the Python generator wrapped in :class:`Code` (a statement, a signature: text it built
itself from checked identifiers and printed numbers) is emitted as it is. The escapers turn any
text into text that is inert in every place a shipped template puts free text (a C block
comment, a Python docstring, a Make/CMake comment or value, a LaTeX comment or text, XML
character data or attribute), and they leave identifiers and numbers unchanged; the rules are
in ``docs/security.md``.
"""

from __future__ import annotations

import hashlib
import re
import unicodedata
from collections.abc import Callable, Sequence
from functools import lru_cache
from pathlib import Path

import jinja2

from modelgen.errors import ModelgenError
from modelgen.resources import templates_dir

__all__ = [
    "Code",
    "ESCAPERS",
    "environment",
    "escape_c",
    "escape_latex",
    "escape_make",
    "escape_python",
    "escape_xml",
    "language_of",
    "register_language",
    "render",
    "templates_hash",
    "template_search_path",
]


class Code(str):
    """Text the generator produced as code; a template prints it without escaping.

    Only wrap text built from checked identifiers, printed numbers and fixed punctuation: never
    text that came from a user's file or the command line.
    """

    __slots__ = ()


#: Unicode categories that are never written literally: controls (NUL, newline, U+0085, ...),
#: format characters (bidirectional overrides), surrogates, private use, unassigned, and the
#: line and paragraph separators U+2028 and U+2029.
_UNSAFE_CATEGORIES = frozenset({"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"})


def _is_unsafe(char: str) -> bool:
    return unicodedata.category(char) in _UNSAFE_CATEGORIES


def _replace_chars(text: str, bad: Callable[[str], bool], notation: Callable[[str], str]) -> str:
    return "".join(notation(c) if bad(c) else c for c in text)


def _u_plus(char: str) -> str:
    return f"<U+{ord(char):04X}>"


def _break_up(text: str, pairs: tuple[str, ...]) -> str:
    """Put a space inside every occurrence of each two-character sequence, until none is left
    (``*/*`` becomes ``* / *``, ``???`` becomes ``? ? ?``)."""
    changed = True
    while changed:
        changed = False
        for pair in pairs:
            if pair in text:
                text = text.replace(pair, f"{pair[0]} {pair[1]}")
                changed = True
    return text


def escape_c(text: str) -> str:
    """Text inert in a C comment (block or line): unsafe characters and the backslash (a line
    continuation) become ``<U+XXXX>``; ``*/``, ``/*`` and ``??`` (a trigraph: ``??/`` is a
    backslash under ``-std=c99``) get a space inside."""
    text = _replace_chars(text, lambda c: c == "\\" or _is_unsafe(c), _u_plus)
    return _break_up(text, ("*/", "/*", "??"))


def _py_escape(char: str) -> str:
    if char in '\\"':
        return "\\" + char
    code = ord(char)
    return f"\\u{code:04x}" if code <= 0xFFFF else f"\\U{code:08x}"


def escape_python(text: str) -> str:
    """Text inert in a Python (non-raw) docstring, ``"``-quoted string or comment: the backslash
    and ``"`` are backslash-escaped, unsafe characters written as ``\\uXXXX`` escapes (the
    docstring's value keeps the original text)."""
    return _replace_chars(text, lambda c: c in '\\"' or _is_unsafe(c), _py_escape)


_MAKE_SAFE = re.compile(r"[A-Za-z0-9 _.,:/+=@-]")


def escape_make(text: str) -> str:
    """Text inert in a Make or CMake comment or value: every character outside letters, digits
    and `` _.,:/+=@-`` (``$``, ``#``, ``\\``, quotes, ``;``, parentheses, unsafe characters)
    becomes ``<U+XXXX>``."""
    return _replace_chars(text, lambda c: not _MAKE_SAFE.fullmatch(c), _u_plus)


_LATEX_SPECIALS = {
    "\\": r"\textbackslash{}", "{": r"\{", "}": r"\}", "$": r"\$", "&": r"\&", "#": r"\#",
    "^": r"\textasciicircum{}", "_": r"\_", "~": r"\textasciitilde{}", "%": r"\%",
}  # fmt: skip


def escape_latex(text: str) -> str:
    """Text inert in LaTeX text or a ``%`` comment: the ten special characters become their
    text commands, unsafe characters (a newline ends a comment) ``[U+XXXX]``."""
    return _replace_chars(
        text,
        lambda c: c in _LATEX_SPECIALS or _is_unsafe(c),
        lambda c: _LATEX_SPECIALS.get(c) or f"[U+{ord(c):04X}]",
    )


def escape_xml(text: str) -> str:
    """Text inert in XML character data or a quoted attribute: ``& < > " '`` as entities,
    unsafe characters (most are not allowed in XML 1.0 at all) as ``[U+XXXX]``."""
    entities = {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&apos;"}
    return _replace_chars(
        text,
        lambda c: c in entities or _is_unsafe(c),
        lambda c: entities.get(c) or f"[U+{ord(c):04X}]",
    )


#: The escaping function of each output language.
ESCAPERS: dict[str, Callable[[str], str]] = {
    "c": escape_c,
    "python": escape_python,
    "make": escape_make,
    "cmake": escape_make,
    "latex": escape_latex,
    "xml": escape_xml,
}
_LANGUAGES = {".c": "c", ".h": "c", ".py": "python", ".mk": "make", ".cmake": "cmake",
              ".tex": "latex", ".xml": "xml"}  # fmt: skip


def register_language(language: str, suffixes: Sequence[str], escaper: Callable[[str], str],
                      origin: str = "") -> None:  # fmt: skip
    """Add an output language (a backend's, :func:`modelgen.codegen.backends.register_backend`):
    templates named ``*<suffix>.jinja`` are escaped with ``escaper``. Registering a language
    again with the same escaper and suffixes is a no-op; a name or suffix already taken by
    something else is refused, naming ``origin``."""
    if ESCAPERS.get(language, escaper) is not escaper:
        raise ModelgenError(f"{origin}: output language {language!r} already has an escaper")
    for suffix in suffixes:
        if _LANGUAGES.get(suffix, language) != language:
            raise ModelgenError(f"{origin}: template suffix {suffix!r} is already the "
                                f"{_LANGUAGES[suffix]!r} language's")  # fmt: skip
    ESCAPERS[language] = escaper
    for suffix in suffixes:
        _LANGUAGES[suffix] = language


def language_of(template: str) -> str:
    """The output language of a template, from its name (``c/source.c.jinja`` -> ``"c"``)."""
    stem = template.removesuffix(".jinja")
    language = _LANGUAGES.get(Path(stem).suffix)
    if language is None or stem == template:
        known = ", ".join(f"*{s}.jinja" for s in _LANGUAGES)
        raise ModelgenError(f"template {template!r}: no escaping rule for its name ({known})")
    return language


def _finalize(escape: Callable[[str], str]) -> Callable[[object], str]:
    def finalize(value: object) -> str:
        return value if isinstance(value, Code) else escape(str(value))

    return finalize


def template_search_path(user_dir: str | Path | None = None) -> tuple[Path, ...]:
    """The folders searched for templates, highest priority first."""
    paths = []
    if user_dir is not None:
        user = Path(user_dir)
        if not user.is_dir():
            raise ModelgenError(f"templates folder {str(user)!r} does not exist")
        paths.append(user.resolve())
    paths.append(templates_dir().resolve())
    return tuple(paths)


@lru_cache(maxsize=32)
def _environment(paths: tuple[Path, ...], language: str) -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader([str(p) for p in paths]),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
        finalize=_finalize(ESCAPERS[language]),
    )


def environment(user_dir: str | Path | None = None, language: str = "c") -> jinja2.Environment:
    """The cached strict environment for a template search path and output language."""
    return _environment(template_search_path(user_dir), language)


def render(template: str, context: dict, user_dir: str | Path | None = None) -> str:
    """Render ``template`` (a path like ``"c/source.c.jinja"``) with ``context``; every printed
    value that is not :class:`Code` is escaped for the template's language."""
    env = environment(user_dir, language_of(template))
    try:
        return env.get_template(template).render(**context)
    except jinja2.TemplateNotFound:
        raise ModelgenError(f"template {template!r} not found in {env.loader.searchpath}") from None
    except jinja2.UndefinedError as err:
        raise ModelgenError(f"template {template!r}: {err}") from None
    except jinja2.TemplateSyntaxError as err:
        raise ModelgenError(f"template {template!r} line {err.lineno}: {err.message}") from None
    except Exception as err:  # a broken user template: name it, no traceback
        raise ModelgenError(f"template {template!r}: {type(err).__name__}: {err}") from None


def templates_hash(
    user_dir: str | Path | None = None, folders: tuple[str, ...] | None = None
) -> str:
    """SHA-256 over every template file that can be picked up (names and contents); with
    ``folders``, only those under these top-level folders (``("c", "numpy")``: the templates
    of ``generated/``, so a new backend's templates leave its manifest unchanged)."""
    h = hashlib.sha256()
    seen: set[str] = set()
    for root in template_search_path(user_dir):
        for f in sorted(root.rglob("*.jinja")):
            rel = f.relative_to(root).as_posix()
            if rel in seen or (folders is not None and rel.split("/")[0] not in folders):
                continue  # shadowed by a higher-priority folder, or not asked for
            seen.add(rel)
            h.update(rel.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()
