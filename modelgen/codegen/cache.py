"""The build's content-hash cache and the hashes that key it (sources, templates, versions).

Caching (``$MODELGEN_CACHE_DIR``, else ``.modelgen-cache/`` at the repository root, else
``~/.cache/modelgen`` when installed): a *recipe key* (model name or spec file contents, the
model layer's source, sympy and modelgen versions) maps to the model's ``content_hash``
without deriving it; an *output key* (``content_hash``, the code generator's source, the
templates, the C configuration) maps to the rendered files. So a rebuild with unchanged inputs
neither derives nor renders anything. A controller's output key covers the controllers,
analysis and model layers' sources, the code generator, the templates and the C configuration
(its integrator included).
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from importlib import metadata
from pathlib import Path

from modelgen import __version__
from modelgen.resources import repository_root

__all__ = ["Cache", "sha", "tree_hash", "versions", "generator_hash", "model_layer_hash",
           "controller_layer_hash", "default_cache_dir"]  # fmt: skip

_PACKAGE = Path(__file__).resolve().parents[1]


def default_cache_dir() -> Path:
    """``$MODELGEN_CACHE_DIR`` if set, else ``.modelgen-cache/`` at the repository root, else
    ``$XDG_CACHE_HOME/modelgen`` (``~/.cache/modelgen``)."""
    if os.environ.get("MODELGEN_CACHE_DIR"):
        return Path(os.environ["MODELGEN_CACHE_DIR"])
    root = repository_root()
    if root is not None:
        return root / ".modelgen-cache"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "modelgen"


def sha(data: bytes | str) -> str:
    """The SHA-256 hex digest of ``data`` (text as UTF-8)."""
    return hashlib.sha256(data.encode() if isinstance(data, str) else data).hexdigest()


def tree_hash(*roots: Path, suffixes: tuple[str, ...] = ()) -> str:
    """One hash of the files under ``roots`` (paths relative to the package, and contents)."""
    h = hashlib.sha256()
    for root in roots:
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        for f in files:
            if "__pycache__" in f.parts or (suffixes and f.suffix not in suffixes):
                continue
            h.update(f.as_posix().split("modelgen/")[-1].encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def versions() -> dict[str, str]:
    """The versions of modelgen, Python and the libraries the output depends on."""
    out = {"modelgen": __version__, "python": platform.python_version()}
    for dist in ("sympy", "numpy", "jinja2", "casadi"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "absent"
    return out


def generator_hash() -> str:
    """The code generator's own source: a change to it invalidates every cached output."""
    return tree_hash(_PACKAGE / "codegen", _PACKAGE / "analysis" / "riccati.py", suffixes=(".py",))


def model_layer_hash() -> str:
    """The sources a model is derived from."""
    return tree_hash(_PACKAGE / "model", _PACKAGE / "errors.py")


def controller_layer_hash() -> str:
    """The sources a controller module is derived from (controllers, analysis, model)."""
    return tree_hash(_PACKAGE / "controllers", _PACKAGE / "analysis", _PACKAGE / "model",
                     suffixes=(".py",))  # fmt: skip


class Cache:
    """``{kind}-{key}.json`` files under ``root`` (None: no cache); a missing, unreadable or
    unwritable entry only makes the build slower."""

    def __init__(self, root: Path | None) -> None:
        self.root = root

    def get(self, kind: str, key: str) -> dict | None:
        """The stored value, or None."""
        if self.root is None:
            return None
        path = self.root / f"{kind}-{key}.json"
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            return None

    def put(self, kind: str, key: str, value: dict) -> None:
        """Store ``value`` atomically (a temporary file renamed into place)."""
        if self.root is None:
            return
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            tmp = self.root / f".{kind}-{key}.{os.getpid()}.tmp"
            tmp.write_text(json.dumps(value, sort_keys=True))
            os.replace(tmp, self.root / f"{kind}-{key}.json")
        except OSError:
            pass  # a cache that cannot be written is only slower
