"""Files replaced whole: a killed process leaves the previous file or the new one, never half.

The text is written to a temporary file beside the target (same folder, so the same file
system) and renamed over it: a rename is atomic, so a reader, or a rerun after a SIGKILL, sees
either version complete. A temporary file a kill interrupted is named ``.NAME.PID.tmp`` and is
never read.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

__all__ = ["replace_text", "replace_bytes"]


def replace_text(path: str | Path, text: str) -> None:
    """Make the file ``path`` hold ``text`` (UTF-8), atomically (see the module docstring)."""
    replace_bytes(path, text.encode("utf-8"))


def replace_bytes(path: str | Path, data: bytes) -> None:
    """Make the file ``path`` hold ``data``, atomically (see the module docstring)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
