"""The Jinja2 environment shared by every backend: strict, trimmed, cached.

Templates are looked up first in a user folder (``modelgen build --templates DIR``; a partial
folder is fine: missing templates fall back to the shipped ones) and then in
:func:`modelgen.resources.templates_dir`. Nothing version- or time-dependent is ever passed to a
template, so rendering is deterministic.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

import jinja2

from modelgen.errors import ModelgenError
from modelgen.resources import templates_dir

__all__ = ["environment", "render", "templates_hash", "template_search_path"]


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


@lru_cache(maxsize=8)
def _environment(paths: tuple[Path, ...]) -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader([str(p) for p in paths]),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
    )


def environment(user_dir: str | Path | None = None) -> jinja2.Environment:
    """The cached strict environment for a template search path."""
    return _environment(template_search_path(user_dir))


def render(template: str, context: dict, user_dir: str | Path | None = None) -> str:
    """Render ``template`` (a path like ``"c/source.c.jinja"``) with ``context``."""
    env = environment(user_dir)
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


def templates_hash(user_dir: str | Path | None = None) -> str:
    """SHA-256 over every template file that can be picked up (names and contents)."""
    h = hashlib.sha256()
    seen: set[str] = set()
    for root in template_search_path(user_dir):
        for f in sorted(root.rglob("*.jinja")):
            rel = f.relative_to(root).as_posix()
            if rel in seen:  # shadowed by a higher-priority folder
                continue
            seen.add(rel)
            h.update(rel.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()
