"""Ownership of the output folder: modelgen replaces only a folder it wrote, and deletes only
files its own manifest lists.

A build swaps a whole new folder in for the old one (:mod:`modelgen.codegen.build`), so whatever
the old folder holds is deleted. Before that can happen, :func:`claim` checks that the folder is

- absent or empty, or
- marked by :data:`MARKER`, a JSON file ``{"tool": "modelgen", "format": 1}`` that every build
  writes (or, for a folder of a modelgen from before the marker, holding a ``manifest.json``
  whose ``generator`` is ``"modelgen build"``), and holding nothing but the files its
  ``manifest.json`` lists, the manifest, the marker and Python's ``__pycache__`` folders (byte
  code of the generated modules, rebuilt on the next import).

Anything else (a user's folder that happens to hold a ``manifest.json``, object files built
inside the folder, the file system root) is refused with a message naming the folder and the
first foreign file. Concurrent builds into one folder are serialised by an exclusive
``flock`` on :func:`lock_path`, a file beside the folder (inside it, it would be swapped away
with the folder). The temporary folder a build writes gets the permissions of a folder made
under the current umask (``mkdtemp`` would leave 0700).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from modelgen.errors import ModelgenError

__all__ = ["MARKER", "MARKER_FORMAT", "claim", "check_target", "lock", "lock_path",
           "marker_bytes", "make_temp_dir"]  # fmt: skip

#: The marker file that says "modelgen wrote this folder".
MARKER = ".modelgen-output"
#: The marker's format; a marker with another format (a newer modelgen) is not replaced.
MARKER_FORMAT = 1
_MANIFEST = "manifest.json"


def marker_bytes() -> bytes:
    """The content of :data:`MARKER` (no version or time: a build stays byte-identical)."""
    return (json.dumps({"tool": "modelgen", "format": MARKER_FORMAT}) + "\n").encode()


def check_target(out_dir: Path) -> None:
    """Refuse an output path that can never be a modelgen folder: the root, or a non-folder."""
    resolved = out_dir.resolve()
    if resolved == Path(resolved.anchor):
        raise ModelgenError(f"refusing to use {str(out_dir)!r} as the output folder: it is the "
                            "file system root; pass --out with a folder of its own")  # fmt: skip
    if out_dir.exists() and not out_dir.is_dir():
        raise ModelgenError(f"output path {str(out_dir)!r} exists and is not a folder")


def _manifest(out_dir: Path) -> dict:
    try:
        data = json.loads((out_dir / _MANIFEST).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _listed(manifest: dict) -> set[str]:
    """The files ``manifest`` lists, plus the manifest and the marker."""
    listed = {_MANIFEST, MARKER, *manifest.get("files", {})}
    for section in ("models", "controllers", "firmware"):
        for entry in manifest.get(section, {}).values():
            listed.update(entry.get("files", {}))
    return listed


def _marked(out_dir: Path, manifest: dict) -> bool:
    """The marker is ours; without a marker, a manifest of a modelgen from before it."""
    try:
        data = json.loads((out_dir / MARKER).read_text())
    except FileNotFoundError:
        return manifest.get("generator") == "modelgen build"
    except (OSError, ValueError):
        return False
    return data == {"tool": "modelgen", "format": MARKER_FORMAT}


def _present(out_dir: Path) -> list[str]:
    """Every file and link in the folder (relative, sorted), skipping ``__pycache__``."""
    out = []
    for dirpath, dirnames, filenames in os.walk(out_dir):
        dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
        rel = Path(dirpath).relative_to(out_dir)
        out += [(rel / f).as_posix() for f in filenames]
        out += [(rel / d).as_posix() for d in dirnames if (Path(dirpath) / d).is_symlink()]
    return sorted(out)


def claim(out_dir: Path) -> None:
    """Refuse to replace ``out_dir`` unless it is absent, empty, or wholly modelgen's."""
    check_target(out_dir)
    if not out_dir.exists():
        return
    with os.scandir(out_dir) as entries:
        if next(entries, None) is None:
            return
    where = f"refusing to replace {str(out_dir)!r}"
    manifest = _manifest(out_dir)
    # Checked before walking the folder: a mistyped --out (a home folder) is refused at once.
    if not _marked(out_dir, manifest):
        raise ModelgenError(
            f"{where}: it is not empty and has no valid {MARKER} marker, so modelgen did not "
            "write it; choose another --out"
        )
    listed = _listed(manifest)
    foreign = [rel for rel in _present(out_dir) if rel not in listed]
    if foreign:
        raise ModelgenError(
            f"{where}: it holds {len(foreign)} file(s) its {_MANIFEST} does not list, "
            f"e.g. {foreign[0]!r}; move them out of the folder first"
        )


def lock_path(out_dir: Path) -> Path:
    """The lock file of ``out_dir``: ``.NAME.lock`` beside it."""
    return out_dir.parent / f".{out_dir.name}.lock"


@contextlib.contextmanager
def lock(out_dir: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out_dir``'s lock file; a second build waits for the first."""
    path = lock_path(out_dir)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as err:
        raise ModelgenError(f"cannot write the output folder {str(out_dir)!r}: {err}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock; the file stays (removing it would race)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def make_temp_dir(out_dir: Path) -> Path:
    """A new empty sibling of ``out_dir`` with the mode a plain ``mkdir`` would give it."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=out_dir.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    return tmp
