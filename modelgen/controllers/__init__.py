"""Symbolic controllers: internal state, its dynamics, the output law; and LMI baselines.

Controllers come before code generation in the layering, so they describe the functions to
generate as plain data (:class:`FunctionSpec`, :class:`ArgSpec`: names, SymPy matrices, a layout
word, docs); the verifier (or any later layer) turns them into
``modelgen.codegen.function.SymbolicFunction`` objects.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

__all__ = ["ArgSpec", "FunctionSpec"]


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
