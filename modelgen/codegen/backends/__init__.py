"""Code-generation backends: the :class:`Backend` protocol and the :data:`BACKENDS` registry.

A backend is one package ``modelgen/codegen/backends/<lang>/`` (its config, printer with its
function table, generation and loader) plus one :func:`register_backend` call; its templates
live in the top-level ``templates/<lang>/`` (the project's layout keeps every template under
``templates/``; ``modelgen build --templates DIR`` overrides them file by file). The shipped
backends are ``c`` (C99, with :class:`~.c.CConfig`), ``numpy`` and ``matlab`` (vectorised
MATLAB/Octave functions). The recipe for a new one is in ``docs/codegen.md``.

Everything that renders or checks a module iterates this registry: :func:`~modelgen.codegen.
render.render_module` (and so ``modelgen build``, its manifest and ``--check``), ``modelgen
build --backend NAME``, the equivalence check of ``modelgen verify``
(:func:`~modelgen.verify.equivalence.check_module`) and its closed loops (one loop runner per
backend that declares ``loop``, :func:`modelgen.verify.closed_loop.loop_backends`).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from modelgen.codegen.templating import register_language
from modelgen.errors import ModelgenError
from modelgen.plugins import PLUGIN_REGISTRIES

__all__ = [
    "Backend",
    "BackendConfig",
    "BACKENDS",
    "CallEach",
    "Evaluator",
    "ModuleRequest",
    "Tool",
    "backend_names",
    "build_backends",
    "get_backend",
    "loop_backends",
    "register_backend",
    "resolve_backends",
    "written_backends",
]


@dataclass(frozen=True)
class BackendConfig:
    """What shapes a backend's output besides the functions (the base of :class:`~.c.CConfig`;
    a backend without options of its own uses it as it is)."""

    def key(self) -> dict:
        """The configuration as JSON-ready data (it keys the build cache)."""
        return {}


@dataclass(frozen=True)
class Tool:
    """An external program a backend needs: its command and the Debian package holding it."""

    command: str
    package: str

    def missing(self) -> str | None:
        """None when the command is on PATH, else the one-line reason naming the package."""
        if shutil.which(self.command) is not None:
            return None
        return f"{self.command} not found (Debian package {self.package})"


@dataclass(frozen=True)
class ModuleRequest:
    """Everything :func:`~modelgen.codegen.render.render_module` hands every backend for one
    module: its ``kind`` (``"model"``, ``"controller"``, ``"loop"``, ``"module"``), ``name``
    and programs, the C configuration (the real type every backend reports), the banner's
    ``origin`` and ``input_hash``, a user ``templates`` folder, and what only some modules
    have: C ``defines``, a controller's ``stateful`` context (with ``staged``/``staged_data``
    its C step's private functions), a model's ``prepared`` parameters, header ``notes`` and
    ``parameters`` (names and defaults)."""

    kind: str
    name: str
    programs: Sequence
    config: Any
    origin: str
    input_hash: str
    templates: Path | None = None
    defines: Sequence = ()
    stateful: dict | None = None
    staged: Any = None
    staged_data: dict | None = None
    prepared: Any = None
    notes: Sequence[str] = ()
    #: the C backend's example ``main.c`` of a model or controller (None: none)
    main_c: str | None = None
    #: a model's parameter names and default values (the numpy module's ``PARAMETERS`` and
    #: ``DEFAULT_P``; :func:`modelgen.codegen.render._parameter_context`), None elsewhere
    parameters: dict | None = None


@runtime_checkable
class Evaluator(Protocol):
    """A loaded implementation of one module, called in batches.

    ``run({function: [args, ...]})`` (each ``args`` the function's inputs as arrays, in order)
    returns ``{function: [(status, outputs), ...]}``, one pair per call in the same order:
    ``status`` 0 for a regular result (the C functions' return value; a language without one
    reports 0) and ``outputs`` a tuple of arrays, one per output; a call that failed is its
    exception instead of the pair, and ``run`` raising fails every call. A backend whose
    language runs in another process evaluates a whole batch in one run of it."""

    def run(self, calls: Mapping[str, Sequence[Sequence]]) -> dict[str, list[tuple[int, tuple]]]:
        """Every call of every function, by function name."""
        ...


@runtime_checkable
class Backend(Protocol):
    """What a code backend declares.

    * ``name`` (``modelgen build --backend NAME``), ``title`` (one line for the docs);
    * ``config_class``: its :class:`BackendConfig` (``CConfig`` for C);
    * ``printer`` and ``functions``: its expression printer class and function table (sympy
      function -> name in the language);
    * ``template_folder`` (``templates/<folder>/``), ``language`` and ``suffixes`` (the output
      language of its templates, ``*<suffix>.jinja``) and ``escaper`` (text -> text inert in
      that language's comments and strings, see :mod:`modelgen.codegen.templating`);
    * ``generation_tool``: a :class:`Tool` generation needs (None: a plain ``modelgen build``
      writes this backend), ``tool``: the one :meth:`load` needs (None: in-process);
    * ``loop``: whether it runs the verifier's closed loops (C and numpy do);
    * :meth:`generate`, the files it writes for a module, :meth:`files`, their names, and
      :meth:`load`, its evaluators of a written module.
    """

    name: str
    title: str
    config_class: type
    printer: type
    functions: Mapping
    template_folder: str
    language: str
    suffixes: tuple[str, ...]
    escaper: Callable[[str], str]
    generation_tool: Tool | None
    tool: Tool | None
    loop: bool

    def generate(self, request: ModuleRequest) -> dict[str, str]:
        """``{file name: text}`` of one module."""
        ...

    def files(self, module: str, functions: Sequence[str]) -> tuple[str, ...]:
        """The names of the files :meth:`generate` writes for ``module`` with these
        functions."""
        ...

    def load(self, source_dir: Path, module: str, functions: Sequence, workdir: Path, *,
             precision: str, compilers: Sequence[str]) -> dict[str, Evaluator | str]:  # fmt: skip
        """The module in ``source_dir`` loaded, ``{label: Evaluator}`` (C: one per compiler,
        ``"c:gcc"``), a label's value the one-line reason when it cannot be loaded (a missing
        tool, a compile failure): a failed check, never a silent pass."""
        ...


class CallEach:
    """An :class:`~modelgen.codegen.backends.Evaluator` over in-process callables: each call
    made one after the other (``call(function, args) -> (status, outputs)``), a failing call
    reported as its exception."""

    def __init__(self, call) -> None:
        self._call = call

    def run(self, calls: Mapping[str, Sequence[Sequence]]) -> dict[str, list]:
        """Every call of every function, by function name (see the protocol)."""
        out: dict[str, list] = {}
        for fn, batch in calls.items():
            results = out[fn] = []
            for args in batch:
                try:
                    results.append(self._call(fn, args))
                except Exception as err:  # noqa: BLE001 - the checker reports it
                    results.append(err)
        return out


#: The registered backends by name, in registration order (the order files are rendered in).
BACKENDS: dict[str, Backend] = {}


#: Where each registered backend came from (a module or plug-in file), for the refusal.
_WHERE: dict[str, str] = {}


def register_backend(backend: Backend, origin: str = "") -> Backend:
    """Add ``backend`` to :data:`BACKENDS` and its template language to the templating layer;
    a name already taken is refused, naming both (``origin``: where the new one comes from)."""
    if not isinstance(backend, Backend):
        raise ModelgenError(f"backend {backend!r} does not declare what a Backend declares")
    here = origin or type(backend).__module__
    if backend.name in BACKENDS:
        raise ModelgenError(f"backend {backend.name!r} from {here} is already registered by "
                            f"{_WHERE[backend.name]}")  # fmt: skip
    register_language(backend.language, backend.suffixes, backend.escaper, here)
    BACKENDS[backend.name] = backend
    _WHERE[backend.name] = here
    return backend


def backend_names() -> tuple[str, ...]:
    """Every registered backend's name."""
    return tuple(BACKENDS)


def build_backends() -> tuple[str, ...]:
    """The backends a plain ``modelgen build`` writes: those whose generation needs no tool."""
    return tuple(n for n, b in BACKENDS.items() if b.generation_tool is None)


def loop_backends() -> tuple[str, ...]:
    """The backends that run the verifier's closed loops (the loop modules render only these)."""
    return tuple(n for n, b in BACKENDS.items() if b.loop)


def written_backends(folder: Path, module: str, functions: Sequence[str]) -> tuple[str, ...]:
    """The backends whose every file of ``module`` (with these functions) is in ``folder``:
    what the verifier checks of a generated module."""
    folder = Path(folder)
    return tuple(
        n
        for n, b in BACKENDS.items()
        if all((folder / f).is_file() for f in b.files(module, functions))
    )


def get_backend(name: str) -> Backend:
    """The registered backend ``name``; an unknown one is a one-line error listing the known."""
    try:
        return BACKENDS[name]
    except KeyError:
        raise ModelgenError(
            f"unknown backend {name!r}; known backends: {', '.join(BACKENDS)}"
        ) from None


def resolve_backends(names: Sequence[str] | None) -> tuple[str, ...]:
    """The requested backends in registry order (None or empty: :func:`build_backends`), each
    known and, when its generation needs a tool, with that tool present."""
    if not names:
        return build_backends()
    for n in names:
        tool = get_backend(n).generation_tool
        reason = tool.missing() if tool is not None else None
        if reason is not None:
            raise ModelgenError(f"backend {n!r}: {reason}")
    return tuple(n for n in BACKENDS if n in names)


def _register_shipped() -> None:
    from modelgen.codegen.backends.c.backend import C_BACKEND
    from modelgen.codegen.backends.matlab.backend import MATLAB_BACKEND
    from modelgen.codegen.backends.numpy.backend import NUMPY_BACKEND

    for b in (C_BACKEND, NUMPY_BACKEND, MATLAB_BACKEND):
        register_backend(b)


_register_shipped()
# a plug-in file that registers only a backend is a plug-in (modelgen build --plugin FILE)
PLUGIN_REGISTRIES.append(lambda module: any(w == module for w in _WHERE.values()))
