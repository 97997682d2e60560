"""Signals as symbolic functions of time: references and disturbances, with exact derivatives.

A scenario may give its reference as expressions in ``t`` (sums of sines and cosines, sigmoids,
polynomials: eqs. 5.35 and 6.2, the wave profile of section 5.7) instead of a reference ODE, and
its disturbance likewise. They are parsed with the spec grammar (never evaluated as Python),
and their first to third derivatives are taken symbolically (appendix D's eq. 8.60 needs the
reference's third derivative, through V1').
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import sympy as sp

from modelgen.errors import ModelgenError

__all__ = ["TIME", "MAX_ORDER", "TimeSignal", "time_signal"]

#: The time symbol of every time signal.
TIME = sp.Symbol("t", real=True)

#: The highest derivative order a time signal provides.
MAX_ORDER = 3


@dataclass(frozen=True)
class TimeSignal:
    """A vector of expressions in :data:`TIME` and its exact time derivatives."""

    exprs: tuple[sp.Expr, ...]

    @cached_property
    def first(self) -> tuple[sp.Expr, ...]:
        """d/dt of every entry."""
        return tuple(sp.diff(e, TIME) for e in self.exprs)

    @cached_property
    def second(self) -> tuple[sp.Expr, ...]:
        """d^2/dt^2 of every entry."""
        return tuple(sp.diff(e, TIME) for e in self.first)

    @cached_property
    def third(self) -> tuple[sp.Expr, ...]:
        """d^3/dt^3 of every entry (appendix D's V1' reads the reference's third derivative)."""
        return tuple(sp.diff(e, TIME) for e in self.second)

    def derivative(self, order: int) -> tuple[sp.Expr, ...]:
        """The entries differentiated ``order`` times (0 to :data:`MAX_ORDER`)."""
        if order not in range(MAX_ORDER + 1):
            raise ModelgenError(
                f"time signals have derivatives up to order {MAX_ORDER}, not {order}"
            )
        return (self.exprs, self.first, self.second, self.third)[order]

    def __len__(self) -> int:
        return len(self.exprs)


def time_signal(entries: Sequence[float | str], where: str) -> TimeSignal:
    """A TimeSignal from numbers and expression strings over ``t`` (``where`` names the field)."""
    from modelgen.controllers.schema import SchemaError
    from modelgen.model.spec import parse_expression

    out = []
    for k, entry in enumerate(entries):
        if isinstance(entry, str):
            try:
                expr = parse_expression(entry, {"t": TIME})
            except ModelgenError as err:
                # a SchemaError names the field, so that the scenario reader gives its line
                raise SchemaError(f"{where}[{k + 1}]", str(err)) from None
        else:
            expr = sp.Float(entry) if entry != int(entry) else sp.Integer(int(entry))
        out.append(sp.sympify(expr))
    return TimeSignal(tuple(out))
