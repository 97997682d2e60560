"""The scratch folder of a verify run, and the ones killed runs left behind.

A run compiles the generated code and the scenarios' loops into a folder of its own in the
temporary directory (``$TMPDIR``, ``modelgen-verify-XXXXXXXX``), removed when the run ends. A run
killed with SIGKILL cannot remove it, so each folder holds a lock file that its run keeps an
exclusive ``flock`` on while it lives: the next run takes the lock of every such folder of the
same user, and removes those whose lock it gets (their run is gone; its workers died with it,
:mod:`modelgen.parallel`). The lock file is locked before it gets its name, so a live run's
folder never shows an unlocked lock; a folder without one (a run being set up, a modelgen from
before the lock) is left alone.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["PREFIX", "LOCK", "work_folder", "stale_folders", "remove_stale_folders"]

#: The name of a run's scratch folder starts with this (then ``mkdtemp``'s eight characters).
PREFIX = "modelgen-verify-"
#: The lock file inside it.
LOCK = ".lock"


@contextlib.contextmanager
def work_folder() -> Iterator[Path]:
    """A new scratch folder, locked while the ``with`` block runs and removed after it; the
    folders of killed runs go first (:func:`remove_stale_folders`)."""
    remove_stale_folders()
    with tempfile.TemporaryDirectory(prefix=PREFIX) as tmp:
        folder = Path(tmp)
        fd = os.open(folder / f"{LOCK}.new", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            os.rename(folder / f"{LOCK}.new", folder / LOCK)  # appears locked
            yield folder
        finally:
            os.close(fd)


def _unlocked(folder: Path) -> bool:
    """Whether ``folder``'s lock file exists and no process holds its lock."""
    try:
        fd = os.open(folder / LOCK, os.O_RDWR)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    finally:
        os.close(fd)  # also releases the lock just taken
    return True


def stale_folders(root: Path | None = None) -> list[Path]:
    """The scratch folders in ``root`` (default: the temporary directory) that runs of this
    user left when they were killed, sorted."""
    root = Path(root or tempfile.gettempdir())
    pattern = re.compile(rf"{re.escape(PREFIX)}[a-z0-9_]{{8}}")
    try:
        entries = sorted(root.iterdir())
    except OSError:
        return []
    out = []
    for entry in entries:
        if not pattern.fullmatch(entry.name) or entry.is_symlink() or not entry.is_dir():
            continue
        try:
            mine = entry.stat().st_uid == os.getuid()
        except OSError:
            continue
        if mine and _unlocked(entry):
            out.append(entry)
    return out


def remove_stale_folders(root: Path | None = None) -> list[str]:
    """Remove :func:`stale_folders`; their names (errors ignored: only disk space)."""
    found = stale_folders(root)
    for folder in found:
        shutil.rmtree(folder, ignore_errors=True)
    return [f.name for f in found]
