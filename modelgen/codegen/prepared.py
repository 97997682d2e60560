"""Prepared parameters: the work that depends on the parameters alone, done once per set.

A model's functions take a parameter vector ``p``. Much of their arithmetic depends on ``p``
alone: reciprocals of effective inertias, products of parameter differences, the entries of the
inverse (Schur complement) of a parameter-only mass matrix. :func:`prepare_functions` moves
every such subexpression out of the functions into one ``prepare`` function, whose outputs are
stored in a ``params`` struct (``p`` as given, then the derived entries ``k``); the functions
then read ``prm->p[i]`` and ``prm->k[j]`` instead of recomputing them per call.

The pass is generic (it knows nothing about vehicles): walking each expression, a subtree whose
free symbols are all parameters becomes one entry; in a sum or a product, the parameter-only
terms or factors (with the numeric coefficient of a product) are grouped into one entry, so
``2*m*u*r/(m - X_udot)`` becomes ``k_j*u*r`` with ``k_j = 2*m/(m - X_udot)``. Intermediates
(``SymbolicFunction.intermediates``) that depend on the parameters alone become entries too.
Equal subexpressions share one entry; entries are numbered in the order first met, outputs
walked in order, so equal inputs give equal entries (deterministic files).

A division in ``prepare`` is a parameter-only singularity: ``prepare`` returns 1 when one of
its entries is not finite, and the functions no longer check what ``prepare`` checked.

With ``collect`` (``modelgen build --combine-coefficients``), each non-parameter-only sum or
product is first expanded into monomials of what is not a parameter (states, inputs, calls such
as ``sin(phi)`` or ``Abs(r)``), and the parameter-only coefficients of each monomial are summed
into one entry: ``-p*(Iy*q + ...) - q*(-Ix*p + ...)`` becomes ``k_j*p*q + ...`` with
``k_j = Iy - Ix + ...``. Terms that cancel exactly (``m*zg*p*u - m*zg*p*u``) disappear, and a
combination that nearly cancels (``Ix - Iy`` of a vehicle with ``Ix = Iy = 1.2e10``) is
computed once in ``prepare`` instead of at run time as the difference of two large products,
whose rounding errors survive it (docs/codegen.md, the float precision report). A product whose
expansion would exceed :data:`MAX_MONOMIALS` monomials is left as it is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import sympy as sp

from modelgen.codegen.function import (
    INTERMEDIATE_PREFIX,
    Argument,
    Layout,
    Output,
    SymbolicFunction,
)
from modelgen.codegen.names import PREPARE
from modelgen.errors import ModelgenError

__all__ = ["PreparedParams", "prepare_functions", "PREPARED_ARG", "PREPARE_FUNCTION"]

#: The name of the prepared-parameter argument of the functions (the C struct pointer).
PREPARED_ARG = "prm"
#: The name of the function that fills the struct.
PREPARE_FUNCTION = PREPARE
_ENTRY_PREFIX = "prm_k"
#: Entries longer than this (characters of their sympy form) are documented by size only.
_DOC_LIMIT = 160
#: ``collect``: a product expanding into more monomials than this is kept unexpanded.
MAX_MONOMIALS = 512
#: ``collect``: integer powers up to this exponent are expanded as products.
_MAX_EXPANDED_POWER = 4


@dataclass(frozen=True)
class PreparedParams:
    """The prepared struct of a module: the raw parameters ``p`` and the derived ``entries``.

    ``entries`` holds ``(symbol, expr)`` in computation order; ``expr`` uses parameters and the
    symbols of earlier entries. ``prepare`` is the SymbolicFunction ``p -> k``.
    """

    arg: Argument
    entries: tuple[tuple[sp.Symbol, sp.Expr], ...]
    prepare: SymbolicFunction

    @cached_property
    def program(self):  # -> Program (a cycle-free import kept local)
        """The straight-line program of ``prepare`` (built once: fossen_6dof's takes seconds)."""
        from modelgen.codegen.program import build_program

        return build_program(self.prepare)

    @property
    def n_parameters(self) -> int:
        """Size of ``p``."""
        return self.arg.size

    @property
    def n_entries(self) -> int:
        """Number of derived entries ``k``."""
        return len(self.entries)

    @property
    def struct_argument(self) -> Argument:
        """The functions' ``prm`` argument: ``p``'s symbols, then the entries' symbols."""
        symbols = [*self.arg.flat, *(s for s, _ in self.entries)]
        return Argument.vector(PREPARED_ARG, symbols, f"prepared parameters (from {self.arg.name})")

    def c_names(self, pointer: str = PREPARED_ARG) -> dict[sp.Symbol, str]:
        """How C code reads each struct symbol: ``prm->p[i]``, ``prm->k[j]``."""
        names = {s: f"{pointer}->p[{i}]" for i, s in enumerate(self.arg.flat)}
        names.update({s: f"{pointer}->k[{j}]" for j, (s, _) in enumerate(self.entries)})
        return names

    def entry_docs(self) -> list[str]:
        """One line per entry, ``k[j] = expr`` in the parameters' names (long ones by size)."""
        names = {s: sp.Symbol(f"k[{j}]") for j, (s, _) in enumerate(self.entries)}
        out = []
        for j, (_, e) in enumerate(self.entries):
            text = _short_text(e.xreplace(names))
            if text is None:
                text = f"an expression of {sp.count_ops(e)} operations of p (see prepare)"
            out.append(f"k[{j}] = {text}")
        return out

    def singularities(self) -> list[str]:
        """The parameter-only denominators (and restricted-domain calls) prepare checks."""
        names = {s: sp.Symbol(f"k[{j}]") for j, (s, _) in enumerate(self.entries)}
        found: dict[str, None] = {}
        seen: set[sp.Basic] = set()
        for _, e in self.entries:
            for node in _first_visits(e, seen):
                if isinstance(node, sp.Pow) and node.exp.is_negative:
                    text = _short_text(node.base.xreplace(names))
                    found.setdefault(f"{text} = 0" if text is not None
                                     else f"a denominator of {sp.count_ops(node.base)} "
                                          "operations = 0", None)  # fmt: skip
                elif isinstance(node, (sp.log, sp.asin, sp.acos)) or (
                    isinstance(node, sp.Pow) and not node.exp.is_Integer
                ):
                    found.setdefault(f"{sp.sstr(node.xreplace(names))} off its domain", None)
        return list(found)


def _first_visits(e: sp.Basic, seen: set[sp.Basic]):
    """The nodes of ``e`` in preorder, each shared subtree once (``seen`` carries over between
    calls): the order in which ``sp.preorder_traversal`` first meets them, without walking a
    repeated subtree again (combined coefficients share large subtrees many times)."""
    stack = [e]
    while stack:
        node = stack.pop()
        if node in seen:
            continue
        seen.add(node)
        yield node
        stack.extend(reversed(node.args))


def _short_text(e: sp.Expr) -> str | None:
    """``sstr(e)`` when it has at most :data:`_DOC_LIMIT` characters, else None. Every leaf of
    the tree prints at least one character, so a tree of more leaves than that is long without
    printing it (fossen_6dof's entries have thousands)."""
    if _leaves(e, {}) > _DOC_LIMIT:
        return None
    text = sp.sstr(e)
    return text if len(text) <= _DOC_LIMIT else None


def _leaves(e: sp.Basic, memo: dict) -> int:
    """The number of leaves of ``e`` as a tree, counted on its DAG."""
    if not e.args:
        return 1
    hit = memo.get(e)
    if hit is None:
        hit = memo[e] = sum(_leaves(a, memo) for a in e.args)
    return hit


class _Hoister:
    """The shared state of one module's pass: parameter symbols and the entries found."""

    def __init__(self, params: Sequence[sp.Symbol], collect: bool = False) -> None:
        self.collect = collect
        self.monomials: dict[sp.Expr, dict | None] = {}
        self.params = set(params)
        self.entries: dict[sp.Expr, sp.Symbol] = {}  # expr -> entry symbol
        self.order: list[tuple[sp.Symbol, sp.Expr]] = []
        self.memo: dict[sp.Expr, sp.Expr] = {}
        self.fixed: dict[sp.Expr, bool] = {}

    def _param_only(self, e: sp.Expr) -> bool:
        """Whether ``e`` depends on parameters (or entries) and nothing else (memoised: the
        trees are DAGs with much sharing, and ``free_symbols`` walks them whole)."""
        if e.is_Atom:
            return isinstance(e, sp.Symbol) and e in self.params
        hit = self.fixed.get(e)
        if hit is None:
            flags = [a.is_Number or self._param_only(a) for a in e.args]
            hit = all(flags) and any(not a.is_Number for a in e.args)
            self.fixed[e] = hit
        return hit

    def entry(self, e: sp.Expr) -> sp.Expr:
        if isinstance(e, sp.Symbol) and e in self.params:
            return e
        sym = self.entries.get(e)
        if sym is None:
            sym = sp.Symbol(f"{_ENTRY_PREFIX}{len(self.order)}", real=True)
            self.entries[e] = sym
            self.order.append((sym, e))
            self.params.add(sym)  # later entries and expressions may build on it
        return sym

    def visit(self, e: sp.Expr) -> sp.Expr:
        hit = self.memo.get(e)
        if hit is not None:
            return hit
        if self.collect and isinstance(e, (sp.Add, sp.Mul)) and not self._param_only(e):
            out = self._collected(e)
            self.memo[e] = out
            return out
        return self._visit(e)

    def _visit(self, e: sp.Expr) -> sp.Expr:
        """:meth:`visit` without the monomial collection (memoised alike)."""
        hit = self.memo.get(e)
        if hit is not None:
            return hit
        if e.is_Atom:
            out = e
        elif self._param_only(e):
            out = self.entry(self._rebuild(e))
        elif isinstance(e, (sp.Add, sp.Mul)):
            fixed = [a for a in e.args if self._param_only(a)]
            numbers = [a for a in e.args if a.is_Number]
            rest = [self.visit(a) for a in e.args if not a.is_Number and not self._param_only(a)]
            if fixed:
                group = e.func(*numbers, *(self._rebuild(a) for a in fixed))
                out = e.func(self.entry(group), *rest)
            else:
                out = e.func(*numbers, *rest)
        else:
            out = e.func(*(self.visit(a) for a in e.args))
        self.memo[e] = out
        return out

    def _collected(self, e: sp.Expr) -> sp.Expr:
        """``e`` as a sum of (one entry or number) x (a monomial), monomials in a fixed order."""
        parts = []
        terms = self._terms(e)
        for key in sorted(terms, key=lambda k: sp.default_sort_key(sp.Mul(*k))):
            c = terms[key]
            if c == 0:
                continue
            coefficient = c if c.is_Number else self.entry(self._rebuild(c))
            parts.append(coefficient * sp.Mul(*key))
        return sp.Add(*parts)

    def _terms(self, e: sp.Expr) -> dict[tuple[sp.Expr, ...], sp.Expr]:
        """``e`` as ``{monomial: coefficient}``: a monomial is a sorted tuple of non-parameter
        factors (repeated for powers), its coefficient an expression of the parameters."""
        hit = self.monomials.get(e)
        if hit is None:
            hit = self.monomials[e] = self._expand(e)
        return hit

    def _expand(self, e: sp.Expr) -> dict[tuple[sp.Expr, ...], sp.Expr]:
        if e.is_Number:
            return {(): e}
        if self._param_only(e):
            # not an entry of its own: only the monomial's whole coefficient is stored, so that
            # no factor of it (a**2 of a**2/(a + b)) has to fit the real type
            return {(): self._rebuild(e)}
        if isinstance(e, sp.Add):
            acc: dict[tuple[sp.Expr, ...], sp.Expr] = {}
            for a in e.args:
                for key, c in self._terms(a).items():
                    acc[key] = acc.get(key, sp.S.Zero) + c
            return acc
        if isinstance(e, sp.Pow) and e.exp.is_Integer and 1 < e.exp <= _MAX_EXPANDED_POWER:
            return self._product(e, [e.base] * int(e.exp))
        if isinstance(e, sp.Mul):
            return self._product(e, e.args)
        return {(self._visit(e),): sp.S.One}  # a symbol, a call, a reciprocal: one factor

    def _product(self, e: sp.Expr, factors) -> dict[tuple[sp.Expr, ...], sp.Expr]:
        acc: dict[tuple[sp.Expr, ...], sp.Expr] = {(): sp.S.One}
        for f in factors:
            terms = self._terms(f)
            if len(acc) * len(terms) > MAX_MONOMIALS:
                return {(self._visit(e),): sp.S.One}  # too many: the product stays one factor
            out: dict[tuple[sp.Expr, ...], sp.Expr] = {}
            for k1, c1 in acc.items():
                for k2, c2 in terms.items():
                    key = tuple(sorted(k1 + k2, key=sp.default_sort_key))
                    out[key] = out.get(key, sp.S.Zero) + c1 * c2
            acc = out
        return acc

    def _rebuild(self, e: sp.Expr) -> sp.Expr:
        """A parameter-only expression with its parameter-only intermediates' entries in."""
        return e if e.is_Atom else e.func(*(self._rebuild(a) for a in e.args))


def prepare_functions(
    functions: Sequence[SymbolicFunction], param_arg: str = "p", collect: bool = False
) -> tuple[PreparedParams, tuple[SymbolicFunction, ...]] | None:
    """The prepared struct and the functions rewritten to take it (argument ``prm`` in place of
    ``param_arg``), or None when no function has a ``param_arg`` input. ``collect`` sums the
    parameter-only coefficients of each monomial into one entry (see the module docstring).

    Every function having that input must have the same one (one struct per module).
    """
    args = [a for f in functions for a in f.inputs if a.name == param_arg]
    if not args:
        return None
    arg = args[0]
    if any(a != arg for a in args):
        raise ModelgenError(f"functions disagree on their {param_arg!r} argument")
    hoist = _Hoister(arg.flat, collect)
    rewritten: list[tuple[SymbolicFunction, tuple, tuple]] = []
    for fn in functions:
        if param_arg not in {a.name for a in fn.inputs}:
            rewritten.append((fn, (), ()))
            continue
        inters = []
        for s, e in fn.intermediates:
            new = hoist.visit(e)
            if isinstance(new, sp.Symbol) and new in hoist.params:
                # a parameter-only intermediate: its uses read the entry (or parameter) instead
                hoist.params.add(s)
                hoist.memo[s] = new
                hoist.entries.setdefault(s, new)
                continue
            inters.append((s, new))
        outs = tuple(
            Output(o.name, o.exprs.applyfunc(hoist.visit), o.layout, o.doc, o.element_names)
            for o in fn.outputs
        )  # fmt: skip
        rewritten.append((fn, tuple(inters), outs))
    # Intermediate symbols folded into entries: replace them by what they stand for.
    alias = {s: v for s, v in hoist.entries.items() if isinstance(s, sp.Symbol)
             and s.name.startswith(INTERMEDIATE_PREFIX)}  # fmt: skip
    order = [(s, e.xreplace(alias)) for s, e in hoist.order]
    prepared = _prepared(arg, tuple(order))
    struct = prepared.struct_argument
    out = []
    for fn, inters, outs in rewritten:
        if not outs:
            out.append(fn)
            continue
        inputs = tuple(struct if a.name == param_arg else a for a in fn.inputs)
        out.append(SymbolicFunction(
            fn.name, inputs,
            tuple(Output(o.name, o.exprs.xreplace(alias), o.layout, o.doc, o.element_names)
                  for o in outs),
            fn.doc, tuple((s, e.xreplace(alias)) for s, e in inters), fn.c_kernel,
        ))  # fmt: skip
    return prepared, tuple(out)


def _prepared(arg: Argument, entries: tuple[tuple[sp.Symbol, sp.Expr], ...]) -> PreparedParams:
    """The struct description and its ``prepare`` function (entries as intermediates)."""
    inter = {s: sp.Symbol(f"{INTERMEDIATE_PREFIX}prm{j}", real=True)
             for j, (s, _) in enumerate(entries)}  # fmt: skip
    defs = tuple((inter[s], e.xreplace(inter)) for s, e in entries)
    values = [inter[s] for s, _ in entries] or [sp.Integer(0)]
    fn = SymbolicFunction(
        PREPARE_FUNCTION, (arg,),
        (Output("k", sp.Matrix(values), Layout.VECTOR, "derived parameter entries"),),
        "Fills the prepared parameters from the parameter vector p.", defs,
    )  # fmt: skip
    return PreparedParams(arg, entries, fn)
