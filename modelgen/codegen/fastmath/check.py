"""The exhaustive check of the fast-math functions: build the C program, run it, read its JSON."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from modelgen.codegen.compile import FLOAT_FLAGS, STRICT_FLAGS, find_compiler
from modelgen.codegen.fastmath.render import render_fastmath
from modelgen.codegen.templating import render
from modelgen.errors import ModelgenError

__all__ = ["CHECK_TEMPLATE", "build_check", "run_check"]

CHECK_TEMPLATE = "fastmath/check.c.jinja"


def build_check(folder: Path, compiler: str = "gcc", files: dict[str, str] | None = None) -> Path:
    """The check program in ``folder``, compiled (strict flags, ``-O2``, no contraction, so the
    host rounds as the bound assumes) against ``files`` (default: the committed table's)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in (files or render_fastmath()).items():
        (folder / name).write_text(text)
    (folder / "check.c").write_text(render(CHECK_TEMPLATE, {"template": CHECK_TEMPLATE}))
    exe = find_compiler(compiler)
    if exe is None:
        raise ModelgenError(f"C compiler {compiler!r} not found")
    out = folder / "check"
    cmd = [exe, *STRICT_FLAGS, *FLOAT_FLAGS, "-O2", "-ffp-contract=off", "check.c",
           "modelgen_fastmath.c", "-o", str(out), "-lm"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=folder)
    if proc.returncode != 0:
        raise ModelgenError(f"{compiler} failed on the fast-math check:\n{proc.stderr}")
    return out


def run_check(exe: Path, stride: int, name: str | None = None) -> dict[str, dict]:
    """Every ``stride``-th float32 input of each function's range (1: all of them), by name."""
    cmd = [str(exe), str(stride), *([name] if name else [])]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
    rows = [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]
    return {r["name"]: r for r in rows}
