"""Limits on the work one input may cause, each with an environment override.

An input file or a command-line value can ask for arbitrarily much work (a product of thousands
of sums, an observability order of 100000). Rather than run for minutes or exhaust memory,
modelgen refuses such input early with a message naming the limit and its override. The
defaults are far above what the catalog and the thesis' models need; a larger value is set
with the environment variable of the limit (a positive integer), e.g.
``MODELGEN_MAX_EXPR_NODES=200000 modelgen build --model big.toml``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import sympy as sp

from modelgen.errors import ModelgenError

__all__ = ["LIMITS", "Limit", "check_expression", "expanded_terms", "limit"]


@dataclass(frozen=True)
class Limit:
    """One limit: its default, the environment variable that overrides it, what it bounds."""

    default: int
    env: str
    what: str


#: Every limit by key (docs/security.md lists them with the same words).
LIMITS: dict[str, Limit] = {
    "expr_nodes": Limit(20_000, "MODELGEN_MAX_EXPR_NODES", "nodes of one parsed expression"),
    "expr_depth": Limit(200, "MODELGEN_MAX_EXPR_DEPTH", "nesting depth of one parsed expression"),
    "expanded_terms": Limit(
        100_000, "MODELGEN_MAX_EXPANDED_TERMS", "terms of one expression once multiplied out"
    ),
    "order": Limit(50, "MODELGEN_MAX_ORDER", "observability order (--order)"),
}


def limit(key: str) -> int:
    """The value of limit ``key``: its environment variable if set, else the default."""
    spec = LIMITS[key]
    text = os.environ.get(spec.env, "").strip()
    if not text:
        return spec.default
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise ModelgenError(f"{spec.env} must be a positive integer, got {text!r}")
    return value


def over(key: str, value: int, subject: str) -> ModelgenError:
    """The error for ``subject`` exceeding limit ``key`` with ``value``."""
    spec, bound = LIMITS[key], limit(key)
    shown = f"more than {bound}" if value > bound else str(value)
    return ModelgenError(
        f"{subject} has {shown} {spec.what} (limit {bound}); simplify it, or raise the limit "
        f"with {spec.env}=N"
    )


def expanded_terms(expr: sp.Expr, cap: int) -> int:
    """How many terms ``sp.expand(expr)`` can have at most (an upper bound, without expanding);
    counting stops just above ``cap``."""
    if isinstance(expr, sp.Add):
        return min(cap + 1, sum(expanded_terms(a, cap) for a in expr.args))
    if isinstance(expr, sp.Mul):
        total = 1
        for a in expr.args:
            total = min(cap + 1, total * expanded_terms(a, cap))
        return total
    if isinstance(expr, sp.Pow) and expr.exp.is_Integer and expr.exp > 1:
        # A sum of t terms to the power n has at most C(t + n - 1, n) monomials.
        return min(cap + 1, math.comb(expanded_terms(expr.base, cap) + int(expr.exp) - 1,
                                      int(expr.exp)))  # fmt: skip
    return 1


def _size_and_depth(expr: sp.Expr, max_nodes: int) -> tuple[int, int]:
    """Node count (stopping just above ``max_nodes``) and depth, without recursion."""
    nodes, depth = 0, 0
    stack = [(expr, 1)]
    while stack and nodes <= max_nodes:
        node, level = stack.pop()
        nodes += 1
        depth = max(depth, level)
        stack.extend((a, level + 1) for a in node.args)
    return nodes, depth


def check_expression(expr: sp.Expr, subject: str) -> None:
    """Refuse ``expr`` if it is over the node, depth or expanded-terms limit."""
    max_nodes = limit("expr_nodes")
    nodes, depth = _size_and_depth(expr, max_nodes)
    if nodes > max_nodes:
        raise over("expr_nodes", nodes, subject)
    if depth > limit("expr_depth"):
        raise over("expr_depth", depth, subject)
    cap = limit("expanded_terms")
    terms = expanded_terms(expr, cap)
    if terms > cap:
        raise over("expanded_terms", terms, subject)
