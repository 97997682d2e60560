"""Symbolic controllers: internal state, its dynamics, the output law; and LMI baselines.

Controllers come before code generation in the layering, so they describe the functions to
generate as plain data (:class:`FunctionSpec`, :class:`ArgSpec`: names, SymPy matrices, a layout
word, docs); the code generator turns them into ``SymbolicFunction`` objects
(``modelgen.codegen.controllers.symbolic_functions``).

:data:`FUZZY_MODELS` names the T-S models controllers are designed on (scenario files and the
build refer to them by these names).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

__all__ = ["ArgSpec", "FunctionSpec", "FUZZY_MODELS", "fuzzy_model"]

#: T-S model names (scenario ``fuzzy_model``) -> builders in modelgen.analysis.takagi_sugeno.
FUZZY_MODELS = {
    "thesis-3.5": "thesis_3_5_fuzzy_model",
    "thesis-4.5": "thesis_4_5_fuzzy_model",
}


def fuzzy_model(name: str):
    """The analysis layer's T-S model registered under ``name`` (see :data:`FUZZY_MODELS`)."""
    from modelgen.analysis import takagi_sugeno
    from modelgen.errors import ModelgenError

    if name not in FUZZY_MODELS:
        raise ModelgenError(f"unknown fuzzy model {name!r} (known: {', '.join(FUZZY_MODELS)})")
    return getattr(takagi_sugeno, FUZZY_MODELS[name])()


@dataclass(frozen=True)
class ArgSpec:
    """One argument: a matrix of symbols (inputs) or expressions (outputs) with a layout.

    ``layout`` is ``"vector"`` (n x 1), ``"matrix"`` (row-major) or ``"symmetric"`` (packed
    upper triangle, row by row).
    """

    name: str
    matrix: sp.ImmutableMatrix
    layout: str
    doc: str = ""


@dataclass(frozen=True)
class FunctionSpec:
    """A function ``outputs = F(inputs)``; ``intermediates`` are ordered ``(symbol, expr)``
    definitions (e.g. the T-S weights alpha_i) that the outputs use by symbol."""

    name: str
    inputs: tuple[ArgSpec, ...]
    outputs: tuple[ArgSpec, ...]
    doc: str = ""
    intermediates: tuple[tuple[sp.Symbol, sp.Expr], ...] = field(default=())
