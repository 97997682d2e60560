"""Compile generated C with a system compiler and call it from Python through ctypes.

Used by the tests, the benchmark and the verifier::

    lib = compile_c_module(files_dir, "auv_earth_4dof", functions, workdir, compiler="clang")
    status, (xdot,) = lib["rhs"](x, u, d, p)        # numpy arrays in, numpy arrays out

Compilation always uses :data:`STRICT_FLAGS` (plus :data:`FLOAT_FLAGS` for a float build), so a
warning is a failure.
"""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.codegen.function import SymbolicFunction
from modelgen.codegen.prepared import PREPARE_FUNCTION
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

#: The input a module's ``prepare`` turns into its prepared struct (the parameter vector).
PREPARE_FROM = "p"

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
    libraries: Sequence[str] = (),
) -> Path:
    """Compile ``sources`` into the shared library ``output`` with the strict flags (paths
    relative to ``cwd`` when given: the FMU build compiles with relative paths, so that no
    temporary folder name lands in the binary); ``libraries``: linker arguments after the
    sources (``-lsimavr``).

    Raises ModelgenError with the compiler's diagnostics on any warning or error.
    """
    exe = find_compiler(compiler)
    if exe is None:
        raise ModelgenError(f"C compiler {compiler!r} not found")
    flags = [*STRICT_FLAGS, *(FLOAT_FLAGS if precision == "float" else ()), *extra_flags]
    cmd = [exe, *flags, "-fPIC", "-shared", *(f"-I{d}" for d in include_dirs)]
    cmd += [str(s) for s in sources] + ["-o", str(output), *libraries, "-lm"]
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
    For a module with prepared parameters the caller still passes ``p``: it is prepared
    (``<module>_prepare``) before the call, and a singular set gives status 1 (outputs zero).
    """

    function: SymbolicFunction
    c_function: ctypes._CFuncPtr
    dtype: type
    prepare: Callable[[np.ndarray], tuple[int, np.ndarray]] | None = None

    def __call__(self, *args, **kwargs) -> tuple[int, tuple[np.ndarray, ...]]:
        fn = self.function
        if len(args) + len(kwargs) != len(fn.inputs):
            raise ModelgenError(f"{fn.name} takes {len(fn.inputs)} inputs")
        values = list(args) + [kwargs[a.name] for a in fn.inputs[len(args) :]]
        ins = []
        for a, v in zip(fn.inputs, values, strict=True):
            arr = np.ascontiguousarray(np.asarray(v, dtype=self.dtype).reshape(-1))
            if arr.size != a.size:
                raise ModelgenError(f"{fn.name}: input {a.name} needs {a.size} values")
            ins.append(arr)
        outs = [np.zeros(o.size, dtype=self.dtype) for o in fn.outputs]
        if self.prepare is not None:
            k = [i for i, a in enumerate(fn.inputs) if a.name == PREPARE_FROM]
            if k:
                bad, ins[k[0]] = self.prepare(ins[k[0]])
                if bad:
                    return 1, tuple(outs)
        ptr = ctypes.POINTER(ctypes.c_double if self.dtype is np.float64 else ctypes.c_float)
        status = self.c_function(*(a.ctypes.data_as(ptr) for a in ins + outs))
        return int(status), tuple(outs)


class CModule:
    """A loaded shared library of one generated module; ``module["rhs"]`` is a CFunction."""

    def __init__(self, path: Path, module: str, functions: Sequence[SymbolicFunction],
                 precision: str, header: Path | None = None) -> None:  # fmt: skip
        self.path = Path(path)
        self.lib = ctypes.CDLL(str(self.path))
        self.dtype = np.float64 if precision == "double" else np.float32
        ctype = ctypes.c_double if precision == "double" else ctypes.c_float
        self.functions: dict[str, CFunction] = {}
        self.prepare = self._prepare_function(module, header, ctype)
        for f in functions:
            c_fn = getattr(self.lib, f"{module}_{f.name}")
            c_fn.restype = ctypes.c_int
            c_fn.argtypes = [ctypes.POINTER(ctype)] * (len(f.inputs) + len(f.outputs))
            self.functions[f.name] = CFunction(f, c_fn, self.dtype, self.prepare)

    def _prepare_function(self, module: str, header: Path | None, ctype
                          ) -> Callable[[np.ndarray], tuple[int, np.ndarray]] | None:  # fmt: skip
        """``p -> (status, struct)`` when the module has prepared parameters, else None.
        The struct ``{real p[n_p]; real k[n_k];}`` has no padding (one type throughout), so
        it is passed as one array of n_p + n_k reals; both sizes are read from the header's
        ``<MODULE>_N_PARAMETERS`` and ``<MODULE>_N_PREPARED`` (the module's own, whatever
        subset of its functions the caller loads)."""
        c_prepare = getattr(self.lib, f"{module}_{PREPARE_FUNCTION}", None)
        if c_prepare is None:
            return None
        text = header.read_text() if header is not None and header.is_file() else ""
        sizes = [re.search(rf"^#define {module.upper()}_{k} (\d+)$", text, re.M)
                 for k in ("N_PARAMETERS", "N_PREPARED")]  # fmt: skip
        if not all(sizes):
            raise ModelgenError(f"{module}: has {module}_{PREPARE_FUNCTION} but its header "
                                f"does not give {module.upper()}_N_PREPARED")  # fmt: skip
        size = sum(int(m.group(1)) for m in sizes)
        c_prepare.restype = ctypes.c_int
        c_prepare.argtypes = [ctypes.POINTER(ctype)] * 2
        ptr = ctypes.POINTER(ctype)

        def prepare(p: np.ndarray) -> tuple[int, np.ndarray]:
            struct = np.zeros(size, dtype=self.dtype)
            status = c_prepare(p.ctypes.data_as(ptr), struct.ctypes.data_as(ptr))
            return int(status), struct

        return prepare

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
    extra_sources: Sequence[str] = (),
) -> CModule:
    """Compile ``source_dir/{module}.c`` strictly and load it as a :class:`CModule`;
    ``extra_sources`` are more files of ``source_dir`` linked with it (a fast-math module's
    ``modelgen_fastmath.c``)."""
    source_dir, workdir = Path(source_dir), Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    lib = workdir / f"lib{module}_{compiler}_{precision}.so"
    compile_shared(
        [source_dir / f"{module}.c", *(source_dir / f for f in extra_sources)],
        lib,
        compiler=compiler,
        include_dirs=[source_dir],
        precision=precision,
        extra_flags=extra_flags,
    )
    return CModule(lib, module, functions, precision, source_dir / f"{module}.h")
