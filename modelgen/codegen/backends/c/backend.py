"""The C99 backend's registry entry (:class:`CBackend`): header and source per module."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from modelgen.codegen.backends import CallEach, Evaluator, ModuleRequest
from modelgen.codegen.backends.c.config import CConfig
from modelgen.codegen.backends.c.generate import generate_c
from modelgen.codegen.backends.c.printer import CPrinter
from modelgen.codegen.printers import C_FUNCTIONS
from modelgen.codegen.templating import escape_c
from modelgen.errors import ModelgenError

__all__ = ["CBackend", "C_BACKEND"]


class CBackend:
    """C99: ``<module>.h`` and ``<module>.c``, configured by :class:`CConfig`, checked by
    compiling with each compiler at the strict flags and calling through ctypes."""

    name = "c"
    title = "C99 header and source (no heap, no globals), configured by CConfig"
    config_class = CConfig
    printer = CPrinter
    functions = C_FUNCTIONS
    template_folder = "c"
    language = "c"
    suffixes = (".c", ".h")
    escaper = staticmethod(escape_c)
    generation_tool = None
    tool = None  # a compiler: load() names the missing one per label
    loop = True

    def generate(self, request: ModuleRequest) -> dict[str, str]:
        """The header and source (a controller's step with its staged private functions) and
        the example ``main.c`` the request carries."""
        r = request
        stateful = r.stateful if r.stateful is None else {**r.stateful, "staged": r.staged_data}
        files = generate_c(r.name, r.programs, config=r.config, origin=r.origin,
                           input_hash=r.input_hash, templates=r.templates, defines=r.defines,
                           stateful=stateful, prepared=r.prepared, staged=r.staged,
                           notes=r.notes)  # fmt: skip
        return files if r.main_c is None else {**files, "main.c": r.main_c}

    def files(self, module: str, functions: Sequence[str]) -> tuple[str, ...]:
        """``<module>.h``, ``<module>.c``."""
        return f"{module}.h", f"{module}.c"

    def load(self, source_dir: Path, module: str, functions: Sequence, workdir: Path, *,
             precision: str, compilers: Sequence[str]) -> dict[str, Evaluator | str]:  # fmt: skip
        """One evaluator per compiler (``"c:gcc"``), compiled into ``workdir/<compiler>``."""
        from modelgen.codegen.compile import compile_c_module, find_compiler

        out: dict[str, Evaluator | str] = {}
        for cc in compilers:
            label = f"{self.name}:{cc}"
            if find_compiler(cc) is None:
                out[label] = f"C compiler {cc!r} not found: not checked"
                continue
            try:
                lib = compile_c_module(source_dir, module, functions, workdir / cc,
                                       compiler=cc, precision=precision)  # fmt: skip
            except (ModelgenError, OSError, AttributeError) as err:
                out[label] = f"compile/load failed: {err}"
                continue
            out[label] = CallEach(lambda fn, args, lib=lib: lib[fn](*args))
        return out


C_BACKEND = CBackend()
