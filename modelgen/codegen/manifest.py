"""``manifest.json`` of a build: its entries, reading the previous one, comparing trees (--check).

The manifest records the tool and library versions, per module its input hash, real type,
templates hash, op counts and per-file SHA-256 (a float build's module also its ``accuracy``,
:mod:`modelgen.codegen.accuracy`), for a model from a spec or vehicle file that file
(``source``, relative to the output folder, and ``source_sha256``: :func:`source_entry`, so
that ``modelgen verify --generated DIR`` finds every model's symbolic reference by itself), and
for a cross target the flash and stack per function.
``--check`` compares everything but the versions, the sizes and the accuracy sections, which
legitimately differ between machines, compilers and their libm.
"""

from __future__ import annotations

import json
from pathlib import Path

from modelgen.codegen.cache import sha
from modelgen.codegen.outdir import disk_files

__all__ = ["MANIFEST", "read_manifest", "module_entry", "source_entry", "source_path",
           "keep_previous", "stale_files", "manifest_bytes"]  # fmt: skip

MANIFEST = "manifest.json"


def read_manifest(out_dir: Path) -> dict | None:
    """The manifest in ``out_dir``, or None when it is missing or unreadable."""
    try:
        return json.loads((out_dir / MANIFEST).read_text())
    except (OSError, ValueError):
        return None


def module_entry(out, precision: str, tmpl_hash: str, files: dict[str, bytes]) -> dict:
    """The manifest entry of one rendered module (a :class:`~modelgen.codegen.render.
    ModelOutput` whose files, encoded, are ``files``)."""
    return {
        "input_hash": out.input_hash,
        "precision": precision,
        "templates_hash": tmpl_hash,
        "functions": out.functions,
        "files": {rel: sha(data) for rel, data in sorted(files.items())},
    }


def source_entry(spec: str, out_dir: Path) -> dict:
    """The manifest keys naming the file a model came from: ``source``, the spec or vehicle
    file as a POSIX path relative to ``out_dir`` (absolute when there is no relative path,
    another drive), and ``source_sha256``, its content's hash; none for a catalog model.
    Relative, so the entry is the same on any machine and survives moving the folder and the
    file together."""
    import os

    from modelgen.model.catalog import model_file

    path = model_file(spec)
    if path is None:
        return {}
    file, base = path.resolve(), Path(out_dir).resolve()
    try:
        shown = Path(os.path.relpath(file, base)).as_posix()
    except ValueError:
        shown = file.as_posix()
    return {"source": shown, "source_sha256": sha(file.read_bytes())}


def source_path(out_dir: Path, entry: dict) -> Path | None:
    """The file a manifest entry's ``source`` names (relative to ``out_dir``), or None."""
    import os

    source = entry.get("source")
    if not isinstance(source, str) or not source:
        return None
    return Path(os.path.normpath(Path(out_dir) / source))


def keep_previous(entries: dict, done, out_dir: Path, tree: dict[str, bytes],
                  target: dict) -> None:  # fmt: skip
    """A partial build keeps what it did not rebuild: every entry of ``entries`` (a section
    of the previous manifest) not in ``done`` goes into ``target`` and its files on disk into
    ``tree``."""
    for name, entry in entries.items():
        if name in done:
            continue
        for rel in entry.get("files", {}):
            path = out_dir / rel
            if path.is_file():
                tree[rel] = path.read_bytes()
        target[name] = entry


def manifest_bytes(manifest: dict) -> bytes:
    """The manifest as written: sorted keys, two-space indent, one final newline."""
    return (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode()


def _comparable_manifest(data: bytes) -> dict | None:
    try:
        m = json.loads(data)
    except ValueError:
        return None
    m.pop("tools", None)  # versions may legitimately differ between machines
    m.pop("sizes", None)  # and so do the code sizes their compilers give
    for section in ("models", "controllers"):  # and a float build's measured errors (libm)
        for entry in (m.get(section) or {}).values():
            if isinstance(entry, dict):
                entry.pop("accuracy", None)
    return m


def stale_files(tree: dict[str, bytes], out_dir: Path) -> list[str]:
    """Paths whose content on disk differs from ``tree``, is missing, or is not in ``tree``."""
    stale = []
    for rel, data in sorted(tree.items()):
        path = out_dir / rel
        try:
            disk = path.read_bytes()
        except OSError:
            stale.append(f"{rel} (missing)")
            continue
        if rel == MANIFEST:
            if _comparable_manifest(disk) != _comparable_manifest(data):
                stale.append(rel)
        elif disk != data:
            stale.append(rel)
    for rel in sorted(disk_files(out_dir) - set(tree)):
        stale.append(f"{rel} (not generated)")
    return stale
