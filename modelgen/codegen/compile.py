"""Compile generated C with a system compiler and call it from Python through ctypes.

Used by the tests, the benchmark and the verifier::

    lib = compile_c_module(files_dir, "auv_earth_4dof", functions, workdir, compiler="clang")
    status, (xdot,) = lib["rhs"](x, u, d, p)        # numpy arrays in, numpy arrays out

Compilation always uses :data:`STRICT_FLAGS` (plus :data:`FLOAT_FLAGS` for a float build), so a
warning is a failure.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.codegen.function import SymbolicFunction
from modelgen.errors import ModelgenError

__all__ = [
    "STRICT_FLAGS",
    "FLOAT_FLAGS",
    "find_compiler",
    "compile_shared",
    "CFunction",
    "CModule",
    "compile_c_module",
]

STRICT_FLAGS: tuple[str, ...] = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror")
FLOAT_FLAGS: tuple[str, ...] = ("-Wdouble-promotion", "-Wconversion")


def find_compiler(name: str = "gcc") -> str | None:
    """Path of a C compiler (``gcc``, ``clang``, ...) or None when absent."""
    return shutil.which(name)


def compile_shared(
    sources: Sequence[str | Path],
    output: str | Path,
    *,
    compiler: str = "gcc",
    include_dirs: Sequence[str | Path] = (),
    precision: str = "double",
    extra_flags: Sequence[str] = ("-O2",),
    cwd: str | Path | None = None,
) -> Path:
    """Compile ``sources`` into the shared library ``output`` with the strict flags (paths
    relative to ``cwd`` when given: the FMU build compiles with relative paths, so that no
    temporary folder name lands in the binary).

    Raises ModelgenError with the compiler's diagnostics on any warning or error.
    """
    exe = find_compiler(compiler)
    if exe is None:
        raise ModelgenError(f"C compiler {compiler!r} not found")
    flags = [*STRICT_FLAGS, *(FLOAT_FLAGS if precision == "float" else ()), *extra_flags]
    cmd = [exe, *flags, "-fPIC", "-shared", *(f"-I{d}" for d in include_dirs)]
    cmd += [str(s) for s in sources] + ["-o", str(output), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if proc.returncode != 0:
        raise ModelgenError(
            f"{compiler} failed on {', '.join(str(s) for s in sources)}:\n{proc.stderr}"
        )
    return Path(output)


@dataclass
class CFunction:
    """A generated C function callable with numpy arrays (one point, no batch axes).

    Calling it with the inputs (positionally, in the function's order, or by name) returns
    ``(status, outputs)`` where ``outputs`` is a tuple of 1-D arrays in storage order.
    """

    function: SymbolicFunction
    c_function: ctypes._CFuncPtr
    dtype: type

    def __call__(self, *args, **kwargs) -> tuple[int, tuple[np.ndarray, ...]]:
        fn = self.function
        if len(args) + len(kwargs) != len(fn.inputs):
            raise ModelgenError(f"{fn.name} takes {len(fn.inputs)} inputs")
        values = list(args) + [kwargs[a.name] for a in fn.inputs[len(args):]]
        ins = []
        for a, v in zip(fn.inputs, values, strict=True):
            arr = np.ascontiguousarray(np.asarray(v, dtype=self.dtype).reshape(-1))
            if arr.size != a.size:
                raise ModelgenError(f"{fn.name}: input {a.name} needs {a.size} values")
            ins.append(arr)
        outs = [np.zeros(o.size, dtype=self.dtype) for o in fn.outputs]
        ptr = ctypes.POINTER(ctypes.c_double if self.dtype is np.float64 else ctypes.c_float)
        status = self.c_function(*(a.ctypes.data_as(ptr) for a in ins + outs))
        return int(status), tuple(outs)


class CModule:
    """A loaded shared library of one generated module; ``module["rhs"]`` is a CFunction."""

    def __init__(self, path: Path, module: str, functions: Sequence[SymbolicFunction],
                 precision: str) -> None:  # fmt: skip
        self.path = Path(path)
        self.lib = ctypes.CDLL(str(self.path))
        self.dtype = np.float64 if precision == "double" else np.float32
        ctype = ctypes.c_double if precision == "double" else ctypes.c_float
        self.functions: dict[str, CFunction] = {}
        for f in functions:
            c_fn = getattr(self.lib, f"{module}_{f.name}")
            c_fn.restype = ctypes.c_int
            c_fn.argtypes = [ctypes.POINTER(ctype)] * (len(f.inputs) + len(f.outputs))
            self.functions[f.name] = CFunction(f, c_fn, self.dtype)

    def __getitem__(self, name: str) -> CFunction:
        return self.functions[name]


def compile_c_module(
    source_dir: str | Path,
    module: str,
    functions: Sequence[SymbolicFunction],
    workdir: str | Path,
    *,
    compiler: str = "gcc",
    precision: str = "double",
    extra_flags: Sequence[str] = ("-O2",),
) -> CModule:
    """Compile ``source_dir/{module}.c`` strictly and load it as a :class:`CModule`."""
    source_dir, workdir = Path(source_dir), Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    lib = workdir / f"lib{module}_{compiler}_{precision}.so"
    compile_shared(
        [source_dir / f"{module}.c"],
        lib,
        compiler=compiler,
        include_dirs=[source_dir],
        precision=precision,
        extra_flags=extra_flags,
    )
    return CModule(lib, module, functions, precision)
