"""Locating data shipped with modelgen: templates and scenarios, installed or in a checkout."""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
_DATA = _PACKAGE / "_data"
_REPO = _PACKAGE.parent


def _find(installed: str, checkout: str) -> Path:
    # A wheel carries the folders under modelgen/_data (see pyproject's force-include);
    # an editable install or a plain checkout reads them from the repository root.
    for candidate in (_DATA / installed, _REPO / checkout):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(
        f"modelgen data folder {checkout!r} not found (looked in {_DATA}, {_REPO})"
    )


def templates_dir() -> Path:
    """The folder holding the Jinja2 templates (``templates/`` in the repository)."""
    return _find("templates", "templates")


def scenarios_dir() -> Path:
    """The folder holding the verification scenarios (``verify/scenarios/`` in the repository)."""
    return _find("scenarios", "verify/scenarios")


def repository_root() -> Path | None:
    """The checkout this package runs from, or None when it runs from an installed wheel."""
    return _REPO if (_REPO / "pyproject.toml").is_file() and (_REPO / "modelgen").is_dir() else None
