"""Registries of the controllers layer: scenario case kinds, T-S models, and controller plug-ins.

A case kind is a :class:`~modelgen.controllers.base.Controller` subclass registered under its
``kind`` by :func:`register_kind` (the built-in ones are registered when their module is
imported; :func:`case_kind` imports every controller module of the package on first use). A
*plug-in* is a Python file the user names on the command line (``--plugin FILE``): it is
executed like any Python module (it is trusted, as a ``--templates`` folder is) and registers
its kinds with :func:`register_kind` (or what a later layer's registry takes, such as a claim
type with :func:`modelgen.verify.claims.register_claim`, or a code backend; each such registry
answers through :data:`modelgen.plugins.PLUGIN_REGISTRIES`). Scenario files can never load code.
"""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
import sys
from pathlib import Path

from modelgen.analysis.fuzzy.thesis import THESIS_FUZZY_MODELS
from modelgen.errors import ModelgenError
from modelgen.plugins import PLUGIN_REGISTRIES

__all__ = [
    "register_kind",
    "case_kind",
    "case_kinds",
    "never_metrics",
    "load_plugin",
    "FUZZY_MODELS",
    "fuzzy_model",
]

_KINDS: dict[str, type] = {}
#: Modules of this package that are infrastructure, not controllers: every other module of
#: ``modelgen.controllers`` is imported on first use, and its ``@register_kind`` classes are the
#: built-in case kinds (so a new controller is one new module, with no list to edit).
_INFRASTRUCTURE = frozenset(
    {"base", "registry", "schema", "signals", "scenario", "tracking", "sta"}
)


#: The T-S model names a scenario's ``fuzzy_model`` can take (the analysis layer's data).
FUZZY_MODELS = tuple(THESIS_FUZZY_MODELS)


def fuzzy_model(name: str):
    """The analysis layer's T-S model registered under ``name``."""
    if name not in THESIS_FUZZY_MODELS:
        raise ModelgenError(f"unknown fuzzy model {name!r} (known: {', '.join(FUZZY_MODELS)})")
    return THESIS_FUZZY_MODELS[name]()


def register_kind(cls: type) -> type:
    """Class decorator: register a Controller subclass under its ``kind``."""
    kind = getattr(cls, "kind", None)
    if not isinstance(kind, str) or not kind.isidentifier():
        raise ModelgenError(f"controller class {cls.__name__}: 'kind' must be an identifier")
    other = _KINDS.get(kind)
    if other is not None and other.__qualname__ != cls.__qualname__:
        raise ModelgenError(
            f"case kind {kind!r} is registered twice ({other.__name__} and {cls.__name__})"
        )
    _KINDS[kind] = cls
    return cls


def _load_builtins() -> None:
    import modelgen.controllers as package

    for info in pkgutil.iter_modules(package.__path__):
        if info.name not in _INFRASTRUCTURE and not info.name.startswith("_"):
            importlib.import_module(f"{package.__name__}.{info.name}")


def case_kinds() -> dict[str, type]:
    """Every registered case kind (built-in and plug-in), by name."""
    _load_builtins()
    return dict(sorted(_KINDS.items()))


def case_kind(kind: str) -> type:
    """The Controller class of case kind ``kind``; a ModelgenError listing the known ones."""
    kinds = case_kinds()
    if kind not in kinds:
        raise ModelgenError(f"unknown case kind {kind!r} (known: {', '.join(kinds)})")
    return kinds[kind]


def never_metrics() -> frozenset[str]:
    """The ``never_metrics`` every registered case kind declares (metrics that are None when
    they never came within the horizon)."""
    return frozenset(m for cls in case_kinds().values() for m in getattr(cls, "never_metrics", ()))


def load_plugin(path: str | Path) -> list[str]:
    """Execute the plug-in file ``path`` and return the case kinds it registered."""
    path = Path(path)
    if not path.is_file() or path.suffix != ".py":
        raise ModelgenError(f"plug-in {str(path)!r} is not a Python file")
    before = set(_KINDS)
    name = f"modelgen_plugin_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ModelgenError(f"plug-in {str(path)!r} cannot be loaded")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except ModelgenError:
        raise
    except Exception as err:
        raise ModelgenError(f"plug-in {path.name}: {type(err).__name__}: {err}") from None
    added = sorted(set(_KINDS) - before)
    if (not added and not any(getattr(c, "__module__", "") == name for c in _KINDS.values())
            and not any(registered(name) for registered in PLUGIN_REGISTRIES)):  # fmt: skip
        raise ModelgenError(
            f"plug-in {path.name} registers no case kind (decorate a "
            "Controller subclass with @register_kind) and nothing else (a claim type: "
            "modelgen.verify.claims.register_claim; a backend: "
            "modelgen.codegen.backends.register_backend)"
        )
    return added
