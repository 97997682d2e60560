"""Build targets: the host, the ATmega2560 (avr-gcc) and the Cortex-M4F (arm-none-eabi-gcc).

A target fixes the C real type a build uses by default, the compiler and flags recorded in the
CMake/Make fragments, and, for a cross target, how the flash (code and constant data, from
``nm -S``) and the stack (``-fstack-usage``) of every generated function are measured for
``generated/manifest.json``. A float build uses the ``math.h`` float functions (``sinf``, ...);
on avr-gcc ``double`` is 32 bits, the same type as ``float``, which the header says.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from modelgen.errors import ModelgenError

__all__ = ["Target", "TARGETS", "DEFAULT_TARGET", "WARNING_FLAGS", "get_target",
           "require_compiler", "measure_module"]  # fmt: skip

#: The flags every cross-compiled generated file must pass warning-free (issue 20).
WARNING_FLAGS: tuple[str, ...] = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion")


@dataclass(frozen=True)
class Target:
    """One build target. ``flags`` select the machine and the optimisation level;
    ``double_bits`` is the width of C ``double`` there; ``packages`` are the Debian packages
    that provide ``compiler`` (named when it is missing)."""

    name: str
    compiler: str
    flags: tuple[str, ...]
    precision: str
    double_bits: int
    packages: str
    description: str
    #: bytes of RAM (stack included) of a microcontroller; None for no fixed limit
    ram_bytes: int | None = None

    @property
    def cross(self) -> bool:
        """Whether code for it is compiled by a cross compiler (and measured in the manifest)."""
        return self.name != "host"

    def nm(self) -> str:
        """The ``nm`` of the target's binutils."""
        return self.compiler[: -len("gcc")] + "nm" if self.cross else "nm"

    def header_note(self, precision: str) -> str:
        """What the generated header says about the target (empty for the host)."""
        if not self.cross:
            return ""
        note = f"Target: {self.name} ({self.description}; {self.compiler} {' '.join(self.flags)})."
        if precision == "double" and self.double_bits == 32:
            note += f" On {self.compiler} double is 32-bit: this double build is the float build."
        return note


TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target("host", "cc", ("-O2",), "double", 64, "gcc", "the build machine"),
        Target("atmega2560", "avr-gcc", ("-mmcu=atmega2560", "-Os"), "float", 32,
               "gcc-avr avr-libc binutils-avr", "8-bit AVR, 16 MHz, soft float", 8192),
        Target("cortex-m4f", "arm-none-eabi-gcc",
               ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16", "-O2"),
               "float", 64, "gcc-arm-none-eabi libnewlib-arm-none-eabi",
               "Cortex-M4 with its single-precision FPU"),
    )
}  # fmt: skip
DEFAULT_TARGET = "host"


def get_target(name: str) -> Target:
    """The target called ``name`` (a one-line ModelgenError listing the known ones)."""
    try:
        return TARGETS[name]
    except KeyError:
        raise ModelgenError(f"unknown target {name!r}; known targets: "
                            + ", ".join(TARGETS)) from None  # fmt: skip


def require_compiler(target: Target) -> str:
    """The path of the target's compiler; a one-line ModelgenError naming it (and the Debian
    packages that provide it) when it is not installed."""
    exe = shutil.which(target.compiler)
    if exe is None:
        raise ModelgenError(f"target {target.name} needs {target.compiler}, which is not "
                            f"installed (Debian: apt-get install {target.packages})")  # fmt: skip
    return exe


def measure_module(target: Target, source_dir: Path, module: str, precision: str,
                   include_dirs: tuple[Path, ...] = ()) -> dict[str, dict[str, int]]:  # fmt: skip
    """``{function: {"flash": bytes, "stack": bytes}}`` of every function of
    ``source_dir/{module}.c`` compiled for ``target`` with :data:`WARNING_FLAGS` (a warning is
    an error). flash is the symbol's size in ``nm -S`` (its code); stack is its frame from
    ``-fstack-usage``; ``include_dirs`` are searched after ``source_dir`` (a fast-math module
    includes ``modelgen_fastmath.h`` from the build folder's top)."""
    cc = require_compiler(target)
    nm = shutil.which(target.nm())
    if nm is None:
        raise ModelgenError(f"target {target.name} needs {target.nm()}, which is not installed "
                            f"(Debian: apt-get install {target.packages})")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="modelgen-size-") as tmp:
        obj = Path(tmp) / f"{module}.o"
        cmd = [cc, *WARNING_FLAGS, *target.flags, "-fstack-usage", f"-I{source_dir}",
               *(f"-I{d}" for d in include_dirs), "-c",
               str(source_dir / f"{module}.c"), "-o", str(obj)]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
        if proc.returncode != 0:
            first = (proc.stderr.strip().splitlines() or ["(no output)"])[0]
            raise ModelgenError(f"{target.compiler} failed on {module}.c: {first}")
        sizes = subprocess.run([nm, "-S", str(obj)], capture_output=True, text=True, check=True)
        stack_text = obj.with_suffix(".su").read_text()
    out: dict[str, dict[str, int]] = {}
    prefix = f"{module}_"
    for line in sizes.stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "Tt" and parts[3].startswith(prefix):
            out.setdefault(parts[3][len(prefix) :], {})["flash"] = int(parts[1], 16)
    for line in stack_text.splitlines():
        m = re.match(r".*:(\w+)\s+(\d+)\s+\w+", line)
        if m and m.group(1).startswith(prefix):
            out.setdefault(m.group(1)[len(prefix) :], {})["stack"] = int(m.group(2))
    return dict(sorted(out.items()))
