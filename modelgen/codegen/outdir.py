"""The output folder: its ownership (modelgen replaces only a folder it wrote, and deletes only
files its own manifest lists) and the atomic swap that writes it (:func:`write_tree`).

A build swaps a whole new folder in for the old one (:func:`write_tree`), so whatever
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

:func:`write_tree` writes nothing if nothing differs from the folder on disk. Otherwise the new
tree is written into a temporary sibling folder (unchanged files are hard-linked, so they keep
their inode and time stamp) and swapped in: one atomic exchange of the two folders on Linux
(``renameat2`` with ``RENAME_EXCHANGE``, :func:`exchange`), elsewhere (or on a file system
without it) two renames with a short window in which the folder is absent. A failure before
the swap leaves the previous folder untouched.

A build killed midway (SIGKILL, a power cut) leaves the folder old or new, and may leave its
temporary sibling behind (``.NAME.tmp-XXXXXXXX``, or ``.NAME.old-PID`` between the two renames).
The next build into the folder removes such leftovers while it holds the lock
(:func:`remove_leftovers`), and puts an ``.old`` folder back first when the folder itself is
missing. A leftover is recognised by its name and by the marker: a temporary folder gets
:data:`MARKER` before any other file and loses it after all the others (:func:`_remove`), so
one that holds anything holds the marker, and a folder of someone else's is never removed.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from modelgen.errors import ModelgenError

__all__ = ["MARKER", "MARKER_FORMAT", "claim", "check_target", "lock", "lock_path",
           "marker_bytes", "make_temp_dir", "BuildResult", "disk_files", "exchange",
           "leftovers", "remove_leftovers", "write_tree"]  # fmt: skip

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


def _old_path(out_dir: Path) -> Path:
    """Where the fallback swap parks the previous folder between its two renames."""
    return out_dir.parent / f".{out_dir.name}.old-{os.getpid()}"


def _leftover_kind(out_dir: Path, entry: Path) -> str | None:
    """``"tmp"`` or ``"old"`` if ``entry`` is a temporary sibling of ``out_dir`` that a killed
    build left: its exact name pattern (``mkdtemp``'s eight characters, or a pid), a real folder
    (not a link), and empty or holding the marker (see the module docstring)."""
    name = re.escape(out_dir.name)
    found = re.fullmatch(rf"\.{name}\.(?:(tmp)-[a-z0-9_]{{8}}|(old)-\d+)", entry.name)
    if found is None or entry.is_symlink() or not entry.is_dir():
        return None
    try:
        names = os.listdir(entry)
    except OSError:
        return None
    if names and MARKER not in names:
        return None
    return found.group(1) or found.group(2)


def leftovers(out_dir: Path) -> list[Path]:
    """The temporary siblings of ``out_dir`` that killed builds left behind, sorted."""
    try:
        entries = sorted(out_dir.parent.iterdir())
    except OSError:
        return []
    return [e for e in entries if _leftover_kind(out_dir, e) is not None]


def remove_leftovers(out_dir: Path) -> list[str]:
    """Remove what killed builds left beside ``out_dir`` (the caller holds :func:`lock`, so no
    build is writing them); when ``out_dir`` itself is missing, a previous folder that the
    fallback swap had parked (``.old``) is put back first. Returns the names removed."""
    found = leftovers(out_dir)
    parked = [p for p in found if _leftover_kind(out_dir, p) == "old"]
    if parked and not out_dir.exists():
        try:
            os.rename(parked[-1], out_dir)  # the complete previous build: the old state
            found.remove(parked[-1])
        except OSError:
            pass
    for path in found:
        _remove(path)
    return [p.name for p in found]


def _remove(folder: Path) -> None:
    """Delete a temporary folder with its marker last: killed midway, it still holds the
    marker, so the next build still knows it as its own (errors ignored: only disk space)."""
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return
    for entry in entries:
        if entry.name == MARKER:
            continue
        if entry.is_dir(follow_symlinks=False):
            shutil.rmtree(entry.path, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                os.unlink(entry.path)
    with contextlib.suppress(OSError):
        os.unlink(folder / MARKER)
    with contextlib.suppress(OSError):
        os.rmdir(folder)


# -- the atomic swap --------------------------------------------------------------------------
@dataclass
class BuildResult:
    """What a build did: files written, files unchanged, files removed, per-model seconds."""

    out_dir: Path
    written: list[str] = field(default_factory=list)
    unchanged: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    cached: list[str] = field(default_factory=list)
    #: a float build's precision report of each module it built, by module name
    accuracy: dict[str, dict] = field(default_factory=dict)


def disk_files(out_dir: Path) -> set[str]:
    """The files under ``out_dir`` (relative POSIX paths), Python caches left out."""
    if not out_dir.is_dir():
        return set()
    return {
        p.relative_to(out_dir).as_posix()
        for p in out_dir.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }


def exchange(a: Path, b: Path) -> bool:
    """Atomically swap two existing paths (Linux ``renameat2(RENAME_EXCHANGE)``); False when
    the platform, libc or file system does not offer it (nothing was changed then)."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_uint]  # fmt: skip
    renameat2.restype = ctypes.c_int
    return renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


def write_tree(tree: dict[str, bytes], out_dir: Path, result: BuildResult) -> BuildResult:
    """Make ``out_dir`` hold exactly ``tree`` (``{relative path: bytes}``): nothing is written
    when nothing differs, else a temporary sibling is filled (unchanged files hard-linked) and
    swapped in. The caller holds :func:`lock` and has called :func:`claim`. What killed builds
    left beside the folder goes first (:func:`remove_leftovers`)."""
    remove_leftovers(out_dir)
    existing = disk_files(out_dir)
    changed = []
    for rel, data in tree.items():
        path = out_dir / rel
        try:
            same = path.read_bytes() == data
        except OSError:
            same = False
        (result.unchanged if same else changed).append(rel)
    result.removed = sorted(existing - set(tree))
    result.written = sorted(changed)
    if not changed and not result.removed:
        return result
    parent = out_dir.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = make_temp_dir(out_dir)
    except OSError as err:
        raise ModelgenError(f"cannot write the output folder {str(out_dir)!r}: {err}") from None
    try:
        if MARKER in tree:  # first: a killed build's folder is then known as modelgen's
            (tmp / MARKER).write_bytes(tree[MARKER])
        for rel, data in tree.items():
            if rel == MARKER:
                continue
            target = tmp / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            if rel in result.unchanged:
                try:
                    os.link(out_dir / rel, target)
                    continue
                except OSError:
                    pass
            target.write_bytes(data)
        if out_dir.exists() and exchange(tmp, out_dir):
            _remove(tmp)  # tmp now holds the previous output
            return result
        old = None
        if out_dir.exists():
            old = _old_path(out_dir)
            os.rename(out_dir, old)
        try:
            os.rename(tmp, out_dir)
        except OSError:
            if old is not None:
                os.rename(old, out_dir)
            raise
        if old is not None:
            _remove(old)
    except OSError as err:
        _remove(tmp)
        raise ModelgenError(f"cannot write the output folder {str(out_dir)!r}: {err}") from None
    return result
