"""The CasADi backend: a SymbolicFunction as a ``casadi.Function`` (SX), for CasADi/acados users.

Each input becomes one ``SX`` argument: an (r, c) matrix for the ``matrix`` layout, a column of
n entries for ``vector`` and a column of n(n+1)/2 packed entries for ``symmetric``; outputs
follow the same rule. The expression DAG is translated node by node with memoisation, so shared
subexpressions stay shared; CasADi's own code generator can then be run on the result (that is
the baseline of ``bench/codegen.py``).
"""

from __future__ import annotations

import casadi as ca
import sympy as sp

from modelgen.codegen.function import Layout, SymbolicFunction
from modelgen.errors import ModelgenError

__all__ = ["to_casadi", "sympy_to_sx"]

_FUNCTIONS = {
    sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.asin: ca.asin, sp.acos: ca.acos,
    sp.atan: ca.atan, sp.sinh: ca.sinh, sp.cosh: ca.cosh, sp.tanh: ca.tanh, sp.exp: ca.exp,
    sp.log: ca.log, sp.Abs: ca.fabs, sp.sign: ca.sign, sp.floor: ca.floor, sp.ceiling: ca.ceil,
}  # fmt: skip


def sympy_to_sx(expr: sp.Basic, memo: dict) -> ca.SX:
    """Translate ``expr``; ``memo`` maps symbols to SX (and caches translated subexpressions)."""
    if expr in memo:
        return memo[expr]
    if expr.is_Symbol:
        raise ModelgenError(f"CasADi export: symbol {expr.name!r} has no SX counterpart")
    if expr.is_Number or expr in (sp.pi, sp.E):
        value = ca.SX(float(expr))
    else:
        args = [sympy_to_sx(a, memo) for a in expr.args]
        if isinstance(expr, sp.Add):
            value = args[0]
            for a in args[1:]:
                value = value + a
        elif isinstance(expr, sp.Mul):
            value = args[0]
            for a in args[1:]:
                value = value * a
        elif isinstance(expr, sp.Pow):
            e = expr.exp
            if e == -1:
                value = 1 / args[0]
            elif e == sp.S.Half:
                value = ca.sqrt(args[0])
            else:
                value = args[0] ** args[1]
        elif isinstance(expr, sp.atan2):
            value = ca.atan2(args[0], args[1])
        elif isinstance(expr, (sp.Min, sp.Max)):
            pick = ca.fmin if isinstance(expr, sp.Min) else ca.fmax
            value = args[0]
            for a in args[1:]:
                value = pick(value, a)
        elif isinstance(expr, sp.Piecewise):
            value = _piecewise(expr, memo)
        elif expr.func in _FUNCTIONS:
            value = _FUNCTIONS[expr.func](*args)
        else:
            raise ModelgenError(f"CasADi export cannot translate {type(expr).__name__!r}")
    memo[expr] = value
    return value


def _piecewise(expr: sp.Piecewise, memo: dict) -> ca.SX:
    """``Piecewise((e1, c1), (e2, c2), ...)`` as nested ``if_else`` (the first true condition
    wins, as in sympy)."""
    value = None
    for e, c in reversed(expr.args):
        branch = sympy_to_sx(e, memo)
        if c == sp.true:
            value = branch
            continue
        cond = _condition(c, memo)
        value = ca.if_else(cond, branch, value if value is not None else ca.SX(float("nan")))
    return value


def _condition(c: sp.Basic, memo: dict) -> ca.SX:
    """A sympy relational or boolean combination as an SX truth value."""
    if isinstance(c, sp.And):
        out = _condition(c.args[0], memo)
        for a in c.args[1:]:
            out = ca.logic_and(out, _condition(a, memo))
        return out
    if isinstance(c, sp.Or):
        out = _condition(c.args[0], memo)
        for a in c.args[1:]:
            out = ca.logic_or(out, _condition(a, memo))
        return out
    if isinstance(c, sp.Not):
        return ca.logic_not(_condition(c.args[0], memo))
    ops = {sp.StrictLessThan: lambda a, b: a < b, sp.LessThan: lambda a, b: a <= b,
           sp.StrictGreaterThan: lambda a, b: a > b, sp.GreaterThan: lambda a, b: a >= b,
           sp.Eq: lambda a, b: a == b, sp.Ne: lambda a, b: a != b}  # fmt: skip
    for kind, op in ops.items():
        if isinstance(c, kind):
            return op(sympy_to_sx(c.lhs, memo), sympy_to_sx(c.rhs, memo))
    raise ModelgenError(f"CasADi export cannot translate the condition {type(c).__name__!r}")


def _sx_argument(name: str, shape: tuple[int, int], layout: Layout) -> ca.SX:
    r, c = shape
    if layout is Layout.MATRIX:
        return ca.SX.sym(name, r, c)
    n = r * (r + 1) // 2 if layout is Layout.SYMMETRIC else r
    return ca.SX.sym(name, n, 1)


def to_casadi(fn: SymbolicFunction, name: str | None = None, **options) -> ca.Function:
    """``fn`` as a ``casadi.Function`` named ``name`` (default: the function's name)."""
    memo: dict = {}
    sx_inputs = []
    for a in fn.inputs:
        sx = _sx_argument(a.name, a.shape, a.layout)
        sx_inputs.append(sx)
        if a.layout is Layout.MATRIX:
            for i in range(a.shape[0]):
                for j in range(a.shape[1]):
                    memo[a.symbols[i, j]] = sx[i, j]
        else:
            for k, s in enumerate(a.flat):
                memo[s] = sx[k]
    try:
        for s, e in fn.intermediates:
            memo[s] = sympy_to_sx(e, memo)
        sx_outputs = []
        for o in fn.outputs:
            if o.layout is Layout.MATRIX:
                r, c = o.shape
                out = ca.SX(r, c)
                for i in range(r):
                    for j in range(c):
                        out[i, j] = sympy_to_sx(o.exprs[i, j], memo)
            else:
                out = ca.vertcat(*[sympy_to_sx(e, memo) for e in o.flat])
            sx_outputs.append(out)
    except ModelgenError as err:
        raise ModelgenError(f"function {fn.name!r}: {err}") from None
    return ca.Function(
        name or fn.name,
        sx_inputs,
        sx_outputs,
        [a.name for a in fn.inputs],
        [o.name for o in fn.outputs],
        options,
    )
