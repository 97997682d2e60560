"""Model sources by registry: a catalog name, a spec file or a vehicle file -> LoadedModel.

A :class:`ModelSource` says which references it ``accepts`` and how to ``load`` one into a
:class:`LoadedModel` (the model and its own parameter values). The built-in sources register
themselves in their modules (:data:`BUILT_IN`: ``catalog``, ``vehicle``, ``spec``), which this
module imports by name on first use, so none of them imports another to find out what a file
is, and this module imports none of them.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from modelgen.errors import ModelgenError

if TYPE_CHECKING:  # types only: the sources' modules import this one
    from modelgen.model.matrices import FossenMatrices
    from modelgen.model.model import Model
    from modelgen.model.params import ParameterSet

__all__ = [
    "BUILT_IN",
    "LoadedModel",
    "ModelSource",
    "load",
    "matrices",
    "model_sources",
    "parameter_set",
    "register_source",
    "source_for",
    "split_model_reference",
]

#: The modules whose sources are built in, in the order a reference is offered to them (a
#: ``.toml`` file no source accepts is read as a spec, whose errors say what a spec lacks).
BUILT_IN = ("modelgen.model.catalog", "modelgen.model.vehicle", "modelgen.model.spec")
#: The source a ``.toml`` file that no source accepts is read by.
FALLBACK = "spec"


@dataclass(frozen=True)
class LoadedModel:
    """A model and the parameter values its source gives (None: a catalog model, whose
    default set is named by ``model.default_parameter_set`` and read on request)."""

    model: Model
    parameter_set: ParameterSet | None


#: ``load(reference, choice, allow_unphysical)``: the reference without ``#MODEL``, the
#: model chosen by ``#MODEL`` (None: the source's only or first one), and whether a vehicle
#: whose mass matrix is not positive definite goes through (with a warning).
Loader = Callable[[str, "str | None", bool], LoadedModel]


@dataclass(frozen=True)
class ModelSource:
    """One kind of model reference: which it ``accepts`` (the reference without ``#MODEL``),
    how to ``load`` it, and (optional) its parameter values alone and its Fossen matrices
    (``None``: it has none, and asking is an error naming the source)."""

    name: str
    accepts: Callable[[str], bool]
    load: Loader
    parameter_set: Callable[[Path, str | None, bool], ParameterSet] | None = None
    matrices: Callable[[str, str | None, bool], FossenMatrices] | None = None
    #: True when a file holds several models, chosen with ``FILE.toml#MODEL``.
    several_models: bool = False


_SOURCES: dict[str, ModelSource] = {}


def register_source(source: ModelSource) -> ModelSource:
    """Register ``source``; a name already taken by another source is refused, naming both."""
    other = _SOURCES.get(source.name)
    if other is not None and other.load.__module__ != source.load.__module__:
        raise ModelgenError(f"model source {source.name!r} is registered twice "
                            f"({other.load.__module__} and {source.load.__module__})")  # fmt: skip
    _SOURCES[source.name] = source
    return source


def model_sources() -> dict[str, ModelSource]:
    """Every registered model source, in the order references are offered to them."""
    for module in BUILT_IN:
        importlib.import_module(module)
    return dict(_SOURCES)


def split_model_reference(text: str) -> tuple[str, str | None]:
    """``file.toml#model`` -> (``file.toml``, ``model``); a plain path -> (path, None)."""
    head, sep, tail = text.rpartition("#")
    if sep and head.endswith(".toml") and tail:
        return head, tail
    return text, None


def source_for(reference: str | Path) -> ModelSource | None:
    """The first source that accepts ``reference`` (``#MODEL`` dropped), else None."""
    path, _ = split_model_reference(str(reference))
    return next((s for s in model_sources().values() if s.accepts(path)), None)


def _resolve(reference: str | Path) -> tuple[ModelSource, str, str | None]:
    path, choice = split_model_reference(str(reference))
    source = source_for(path)
    if source is None:
        source = model_sources()[FALLBACK]
    return source, path, choice


def load(reference: str | Path, allow_unphysical: bool = False) -> LoadedModel:
    """The model (and its values) a reference names: a catalog name, ``spec.toml``,
    ``vehicle.toml`` or ``vehicle.toml#NAME``."""
    source, path, choice = _resolve(reference)
    return source.load(path, choice, allow_unphysical)


def matrices(reference: str | Path, allow_unphysical: bool = False) -> FossenMatrices:
    """The Fossen matrices of the model a reference names; a ModelgenError when its source has
    none (a spec writes its equations directly)."""
    source, path, choice = _resolve(reference)
    if source.matrices is None:
        source.load(path, choice, allow_unphysical)  # its own errors first (a syntax error)
        raise ModelgenError(f"{path}: a {source.name} has no M, C, D, g, J or allocation")
    return source.matrices(path, choice, allow_unphysical)


def parameter_set(path: Path, choice: str | None, allow: bool) -> ParameterSet | None:
    """The parameter values of the model file ``path`` (``#choice``) from the source that
    accepts it, or None when none does (a plain parameter-set file)."""
    source = source_for(str(path))
    if source is None or source.parameter_set is None:
        return None
    return source.parameter_set(path, choice, allow)
