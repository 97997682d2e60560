"""Jacobians of large expressions, differentiated on their common-subexpression DAG.

Differentiating a big expression tree with ``Matrix.jacobian`` multiplies its size (every
product-rule application copies subtrees). Instead :func:`dag_jacobian` first runs ``sympy.cse``,
then applies forward-mode differentiation to the resulting straight-line program:

    t_k = e_k(inputs, t_0..t_{k-1}),   dt_k/dv = sum_s  (d e_k / d s) * (ds/dv),

where ``s`` ranges over the free symbols of the (small) ``e_k``. Temporaries that do not depend
on the differentiation variables (for a vehicle: everything built from parameters only, such as
the entries of an inverted mass matrix) have a zero gradient and are never touched again.
The result is exact (no numerical differentiation) and is returned as intermediates plus
Jacobian entries for a :class:`SymbolicFunction`.
"""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sp

from modelgen.codegen.function import INTERMEDIATE_PREFIX

__all__ = ["dag_jacobian", "chain_jacobian"]


def dag_jacobian(
    exprs: Sequence[sp.Expr],
    wrt: Sequence[sp.Symbol],
    *,
    tag: str = "j",
) -> tuple[list[tuple[sp.Symbol, sp.Expr]], sp.ImmutableMatrix]:
    """The Jacobian d exprs / d wrt, as ``(intermediates, J)``.

    ``intermediates`` is an ordered list of ``(symbol, expr)`` definitions (symbols named
    ``_mg<tag>v<k>`` / ``_mg<tag>d<k>``) that ``J`` (len(exprs) x len(wrt)) refers to; pass both
    to :class:`~modelgen.codegen.function.SymbolicFunction`. ``tag`` keeps the symbols of two
    Jacobians in one function apart.
    """
    value_syms = sp.numbered_symbols(f"{INTERMEDIATE_PREFIX}{tag}v", real=True)
    replacements, reduced = sp.cse(list(exprs), symbols=value_syms, order="canonical")
    return chain_jacobian(replacements, reduced, wrt, tag=tag)


def chain_jacobian(
    chain: Sequence[tuple[sp.Symbol, sp.Expr]],
    exprs: Sequence[sp.Expr],
    wrt: Sequence[sp.Symbol],
    *,
    tag: str = "j",
) -> tuple[list[tuple[sp.Symbol, sp.Expr]], sp.ImmutableMatrix]:
    """The Jacobian d exprs / d wrt of expressions that use the ordered definitions ``chain``
    (each ``(symbol, expr)`` using ``wrt``, other inputs and earlier definitions): forward
    mode along the chain, each definition's gradient entry a new intermediate
    ``_mg<tag>d<k>`` unless it is an atom. Returns ``(chain + gradients, J)``."""
    wrt = list(wrt)
    index = {v: j for j, v in enumerate(wrt)}
    deriv_names = sp.numbered_symbols(f"{INTERMEDIATE_PREFIX}{tag}d", real=True)

    intermediates: list[tuple[sp.Symbol, sp.Expr]] = []
    # gradient of each known symbol: {column: expr}; inputs are unit vectors.
    grad: dict[sp.Symbol, dict[int, sp.Expr]] = {v: {j: sp.Integer(1)} for v, j in index.items()}

    def gradient_of(e: sp.Expr) -> dict[int, sp.Expr]:
        result: dict[int, sp.Expr] = {}
        active = sorted((s for s in e.free_symbols if grad.get(s)), key=lambda s: s.name)
        for s in active:
            partial = sp.diff(e, s)
            if partial == 0:
                continue
            for j, g in sorted(grad[s].items()):
                term = partial * g
                result[j] = result[j] + term if j in result else term
        return {j: g for j, g in result.items() if g != 0}

    for sym, e in chain:
        intermediates.append((sym, e))
        g = gradient_of(e)
        named: dict[int, sp.Expr] = {}
        for j, gj in sorted(g.items()):
            if gj.is_Atom:
                named[j] = gj
            else:
                d = next(deriv_names)
                intermediates.append((d, gj))
                named[j] = d
        if named:
            grad[sym] = named

    rows = []
    for e in exprs:
        g = gradient_of(e)
        rows.append([g.get(j, sp.Integer(0)) for j in range(len(wrt))])
    J = sp.ImmutableMatrix(len(rows), len(wrt), [x for r in rows for x in r])
    return intermediates, J
