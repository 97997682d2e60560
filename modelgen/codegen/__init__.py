"""Code generation: one IR (SymbolicFunction), one program builder, registered backends.

Public API (see docs/codegen.md)::

    from modelgen.codegen import (
        Argument, Output, Layout, SymbolicFunction,     # the IR
        build_program, Program,                         # CSE into a straight-line program
        model_functions, riccati_function,              # ready-made functions
        dag_jacobian,                                   # Jacobians on the CSE DAG
        generate_c, generate_numpy, write_module,       # backends (text / files)
        BACKENDS, Backend,                              # the backend registry
        to_casadi,                                      # casadi.Function export (lazy import)
        compile_c_module, load_numpy_module,            # compile + load for tests/verifier
    )
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from modelgen.codegen.backends import (
    BACKENDS,
    Backend,
    ModuleRequest,
    get_backend,
    loop_backends,
    resolve_backends,
)
from modelgen.codegen.backends.c import CConfig, generate_c
from modelgen.codegen.backends.numpy import generate_numpy, load_numpy_module
from modelgen.codegen.compile import CModule, compile_c_module, compile_shared
from modelgen.codegen.derivatives import dag_jacobian
from modelgen.codegen.function import Argument, Layout, Output, SymbolicFunction
from modelgen.codegen.program import OpCount, Program, build_program
from modelgen.codegen.standard import (
    STANDARD_FUNCTIONS,
    model_functions,
    model_inputs,
    riccati_function,
)

__all__ = [
    "Argument", "Output", "Layout", "SymbolicFunction", "Program", "OpCount", "build_program",
    "model_functions", "model_inputs", "riccati_function", "STANDARD_FUNCTIONS", "dag_jacobian",
    "generate_c", "generate_numpy", "write_module", "to_casadi", "compile_c_module",
    "compile_shared", "CModule", "load_numpy_module", "BACKENDS", "Backend",
]  # fmt: skip


def to_casadi(fn: SymbolicFunction, name: str | None = None, **options):
    """``fn`` as a ``casadi.Function`` (imports casadi on first use)."""
    from modelgen.codegen.casadi import to_casadi as _to_casadi

    return _to_casadi(fn, name, **options)


def write_module(
    module: str,
    functions: Sequence[SymbolicFunction],
    out_dir: str | Path,
    *,
    precision: str = "double",
    origin: str = "",
    input_hash: str = "",
    templates: str | Path | None = None,
    backends: Sequence[str] | None = None,
) -> dict[str, Path]:
    """Generate the files of ``backends`` (names of :data:`~modelgen.codegen.backends.
    BACKENDS`; None: those that run loops, C and numpy) for ``functions`` into ``out_dir``.

    Each program is built once and shared by the backends. Returns ``{filename: path}``. This is
    the entry point for extra functions (controllers, verifier harnesses) outside ``modelgen
    build``; C names are ``{module}_{function}``.
    """
    programs = []
    for f in functions:
        programs.append(build_program(f))
    files: dict[str, str] = {}
    request = ModuleRequest(
        "module",
        module,
        programs,
        CConfig(precision=precision),
        origin,
        input_hash,
        None if templates is None else Path(templates),
    )
    for name in resolve_backends(loop_backends() if backends is None else backends):
        files.update(get_backend(name).generate(request))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, text in files.items():
        path = out / name
        path.write_text(text)
        paths[name] = path
    return paths
