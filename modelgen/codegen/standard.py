"""The standard functions generated for every model, and other ready-made SymbolicFunctions.

For a model with states x (n), inputs u (m), disturbances d (q) and parameters p, every
standard function takes the same inputs, in this order: ``x, u, d, p`` (an argument of size
zero is left out; in particular ``p`` is present only when the model has parameters):

========================  ======================  ==========================================
name                      output                  meaning
========================  ======================  ==========================================
``rhs``                   ``xdot`` (n)            f(x) + G(x) u + E(x) d
``rhs_jac_x``             ``jac`` (n x n)         d rhs / d x, row-major
``rhs_jac_u``             ``jac`` (n x m)         d rhs / d u = G(x), row-major
``output``                ``y`` (p)               h(x)
========================  ======================  ==========================================

The C backend prefixes each name with ``<model>_``; the numpy backend does not.
"""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sp

from modelgen.analysis.riccati import packed_index, riccati_program
from modelgen.codegen.derivatives import dag_jacobian
from modelgen.codegen.function import (
    INTERMEDIATE_PREFIX,
    Argument,
    Layout,
    Output,
    SymbolicFunction,
)
from modelgen.codegen.names import OUTPUT, RHS, RHS_JAC_U, RHS_JAC_X
from modelgen.codegen.program import REWRITE_LIMIT, build_program, count_ops, tree_size
from modelgen.errors import ModelgenError
from modelgen.model.model import Model

__all__ = [
    "STANDARD_FUNCTIONS",
    "standard_function_names",
    "model_inputs",
    "model_functions",
    "riccati_function",
    "cheapest_form",
    "JACOBIANS",
    "jacobian_of_rhs",
]

STANDARD_FUNCTIONS = (RHS, RHS_JAC_X, RHS_JAC_U, OUTPUT)


def standard_function_names(model: Model) -> tuple[str, ...]:
    """The standard functions a model has: every one, ``rhs_jac_u`` only with inputs."""
    return tuple(f for f in STANDARD_FUNCTIONS if f != RHS_JAC_U or model.inputs)


def model_inputs(model: Model) -> tuple[Argument, ...]:
    """The input arguments ``x, u, d, p`` of a model's functions (size-zero ones left out)."""
    groups = (
        ("x", model.states, "state"),
        ("u", model.inputs, "input"),
        ("d", model.disturbances, "disturbance"),
        ("p", model.parameters, "parameters"),
    )
    return tuple(
        Argument.vector(name, symbols, f"{label}: " + ", ".join(s.name for s in symbols))
        for name, symbols, label in groups
        if symbols
    )


def _names(symbols: Sequence[sp.Symbol]) -> list[str]:
    return [s.name for s in symbols]


def model_functions(
    model: Model, names: Sequence[str] = STANDARD_FUNCTIONS
) -> tuple[SymbolicFunction, ...]:
    """The model's standard functions (see the module docstring), in the order of ``names``."""
    inputs = model_inputs(model)
    where = f"model {model.name}" + (f" ({model.reference})" if model.reference else "")
    n = model.n_states
    result = []
    for name in names:
        if name == RHS:
            out = Output(
                "xdot",
                model.rhs,
                Layout.VECTOR,
                "state derivative dx/dt",
                tuple(f"d{s}/dt" for s in _names(model.states)),
            )
            fn = SymbolicFunction(
                RHS, inputs, (out,), f"State derivative xdot = f(x) + G(x) u + E(x) d of {where}."
            )
        elif name == RHS_JAC_X:
            # Small trees: sympy's Jacobian (CSE then shares it well). Large trees (fossen_6dof):
            # differentiate the CSE DAG instead of multiplying the tree. Both are exact.
            memo: dict = {}
            if sum(tree_size(e, memo) for e in model.rhs) <= REWRITE_LIMIT:
                inter, J = [], model.rhs.jacobian(model.x)
            else:
                inter, J = dag_jacobian(list(model.rhs), model.states, tag="jx")
            out = Output(
                "jac",
                J,
                Layout.MATRIX,
                f"d xdot / d x, {n} x {n}: row i = state derivative i, column j = state j",
            )
            fn = SymbolicFunction(
                RHS_JAC_X,
                inputs,
                (out,),
                f"Jacobian of the state derivative with respect to the state x, {where}.",
                tuple(inter),
            )
        elif name == RHS_JAC_U:
            if not model.inputs:
                raise ModelgenError(f"model {model.name!r} has no inputs: no rhs_jac_u")
            out = Output(
                "jac",
                model.G,
                Layout.MATRIX,
                f"d xdot / d u = G(x), {n} x {model.n_inputs}: row i = state derivative i, "
                "column j = input j",
            )
            fn = SymbolicFunction(
                RHS_JAC_U,
                inputs,
                (out,),
                f"Jacobian of the state derivative with respect to the input u, {where}.",
            )
        elif name == OUTPUT:
            out = Output(
                "y",
                model.h,
                Layout.VECTOR,
                "measured output: " + ", ".join(model.outputs),
                tuple(model.outputs),
            )
            fn = SymbolicFunction(OUTPUT, inputs, (out,), f"Measured output y = h(x) of {where}.")
        else:
            raise ModelgenError(
                f"unknown standard function {name!r}; known: {', '.join(STANDARD_FUNCTIONS)}"
            )
        result.append(fn)
    return tuple(result)


#: The standard functions that are Jacobians of ``rhs``, and the argument each differentiates by.
JACOBIANS = {RHS_JAC_X: "x", RHS_JAC_U: "u"}


def jacobian_of_rhs(rhs: SymbolicFunction, like: SymbolicFunction) -> SymbolicFunction:
    """The Jacobian ``like`` (``rhs_jac_x`` or ``rhs_jac_u`` of :func:`model_functions`) as the
    exact Jacobian of ``rhs``'s own output, e.g. of an rhs whose monomials' coefficients the
    prepared pass combined (so that the Jacobian's entries use the combined coefficients too),
    with ``rhs``'s inputs and ``like``'s names and documentation."""
    (xdot,), (jac,) = rhs.outputs, like.outputs
    J = sp.Matrix(xdot.exprs).jacobian(list(rhs.input(JACOBIANS[like.name]).flat))
    out = Output(jac.name, J, jac.layout, jac.doc, jac.element_names)
    return SymbolicFunction(like.name, rhs.inputs, (out,), like.doc)


def riccati_function(
    name: str,
    A: sp.MatrixBase,
    R: sp.MatrixBase,
    Q: sp.MatrixBase,
    inputs: Sequence[Argument],
    *,
    forward: bool = False,
    p_name: str = "P",
    out_name: str = "dP",
    doc: str = "",
) -> SymbolicFunction:
    """A packed symmetric Riccati right-hand side as a SymbolicFunction.

    The function's inputs are ``P`` (packed symmetric n x n, first) followed by ``inputs`` (the
    arguments A, R and Q depend on); its output ``dP`` is packed symmetric:
    ``P R P - P A - A^T P - Q`` (``forward=False``) or ``P A + A^T P - P R P + Q``.

    The definition is program-shaped (:func:`modelgen.analysis.riccati.riccati_program`): the
    entries of ``A'`` (``A`` without its common diagonal shift) and ``R`` and the rows of
    ``N = P R - A'^T - 2 c I`` are intermediates, each packed entry one inner product of a row
    of N with a column of P minus the part of ``P A'`` it needs. The ``A'``/``R`` entries are
    first given the cheapest of a few exact rewrites (by the operation count of their CSE).
    """
    n = sp.Matrix(A).rows
    P = Argument.symmetric(p_name, n, f"Riccati matrix P, {n} x {n} symmetric")
    args = (P, *inputs)
    names = sp.numbered_symbols(f"{INTERMEDIATE_PREFIX}ric", real=True)
    prog = riccati_program(
        P.symbols, A, R, Q, forward=forward, symbols=names,
        rewrite=lambda exprs: cheapest_form(exprs, args),
    )  # fmt: skip
    form = "P A + A^T P - P R P + Q" if forward else "P R P - P A - A^T P - Q"
    sym = sp.ImmutableMatrix(n, n, lambda i, j: prog.packed[packed_index(i, j, n)])
    out = Output(out_name, sym, Layout.SYMMETRIC, f"dP/dt = {form}, {n} x {n} symmetric")
    return SymbolicFunction(
        name, args, (out,), doc or f"Riccati right-hand side dP/dt = {form}.", prog.intermediates,
    )  # fmt: skip


def _sin_squared_as_cos(e: sp.Expr) -> sp.Expr | None:
    """``e`` expanded with every ``sin(a)**2`` written ``1 - cos(a)**2`` (None without one)."""
    e = sp.expand(e)
    squares = {s**2: 1 - sp.cos(s.args[0]) ** 2 for s in e.atoms(sp.sin)}
    if not any(e.has(k) for k in squares):
        return None
    return sp.expand(e.xreplace(squares))


def cheapest_form(exprs: Sequence[sp.Expr], args: Sequence[Argument]) -> list[sp.Expr]:
    """``exprs`` as given, with common factors pulled out, collected on the symbols of every
    argument but the last (the parameters) first, or each entry in the shortest of these forms
    and of its expansion collected on those symbols with coefficients collected on its function
    calls (sin, cos, ...), then optionally on its denominators, also after writing sin(a)**2 as
    1 - cos(a)**2: whichever CSEs to the fewest operations (ties: the earlier). Every candidate
    is an exact rewrite."""
    exprs = list(exprs)
    memo: dict = {}
    if sum(tree_size(e, memo) for e in exprs) > REWRITE_LIMIT:
        return exprs
    order = [s for a in (args[:-1] if len(args) > 1 else args) for s in a.flat]

    def by_calls(e: sp.Expr, then_denominators: bool = False) -> sp.Expr:
        calls = sorted(e.atoms(sp.Function), key=sp.default_sort_key)
        dens = sorted({a for a in e.atoms(sp.Pow) if a.exp.is_negative}, key=sp.default_sort_key)
        last = (lambda t: sp.factor_terms(sp.collect(t, dens))) if then_denominators else None
        inner = lambda t: sp.factor_terms(sp.collect(t, calls, last))  # noqa: E731
        return sp.factor_terms(sp.collect(sp.expand(e), order, inner))

    candidates = [
        exprs,
        [sp.factor_terms(e) for e in exprs],
        [sp.factor_terms(sp.collect(e, order)) for e in exprs],
    ]
    per_entry = []
    for k, e in enumerate(exprs):
        forms = [c[k] for c in candidates] + [by_calls(e), by_calls(e, True)]
        squared_sines = _sin_squared_as_cos(e)
        if squared_sines is not None:
            forms += [by_calls(squared_sines), by_calls(squared_sines, True)]
        per_entry.append(min(forms, key=lambda f: count_ops(f).total))
    candidates.append(per_entry)
    best, best_ops = exprs, None
    for cand in candidates:
        fn = SymbolicFunction("riccati_entries", tuple(args),
                              (Output("y", sp.Matrix(cand), Layout.VECTOR),))  # fmt: skip
        ops = build_program(fn, rewrite=False).op_count.total
        if best_ops is None or ops < best_ops:
            best, best_ops = cand, ops
    return best
