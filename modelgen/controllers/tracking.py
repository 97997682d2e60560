"""What the T-S tracking controllers share: reference symbols, their signals, the weights."""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sp

from modelgen.controllers.base import ArgSpec, FunctionSpec, Role, Signal, signal_vector
from modelgen.errors import ModelgenError

__all__ = ["reference_symbols", "tracking_signals", "tracking_target", "weights_function"]


def reference_symbols(
    states: Sequence[sp.Symbol], reference_states: Sequence[sp.Symbol] | None = None
) -> tuple[sp.ImmutableMatrix, sp.ImmutableMatrix]:
    """x_ref (the scenario's reference states, default ``<state>_ref``) and the symbols of its
    derivative (``<x_ref name>_dot``), as columns."""
    if reference_states is None:
        reference_states = [sp.Symbol(f"{s.name}_ref", real=True) for s in states]
    xr = sp.ImmutableMatrix(list(reference_states))
    return xr, sp.ImmutableMatrix([sp.Symbol(f"{s.name}_dot", real=True) for s in xr])


def tracking_target(model, xr: sp.MatrixBase, xrdot: sp.MatrixBase) -> sp.Matrix:
    """What each plant state tracks: x_ref for a reference over every state; for a reference
    over some states (``[reference] states``, e.g. positions) each covered state tracks its
    reference and each state that is a covered state's rate tracks that reference's
    derivative (eq. 5.24: x_ref,b = d/dt x_ref,a). Any other state: a ModelgenError."""
    states = list(model.states)
    if len(xr) == len(states):
        return sp.Matrix(xr)
    by_name = {s.name: k for k, s in enumerate(xr)}
    rate_of = {sp.sympify(r): q for q, r in zip(states, model.rhs, strict=True)}
    out = []
    for s in states:
        if f"{s.name}_ref" in by_name:
            out.append(xr[by_name[f"{s.name}_ref"]])
        elif s in rate_of and f"{rate_of[s].name}_ref" in by_name:
            out.append(xrdot[by_name[f"{rate_of[s].name}_ref"]])
        else:
            raise ModelgenError(f"the reference covers neither state {s.name!r} nor a state "
                                "whose rate it is")  # fmt: skip
    return sp.Matrix(out)


def tracking_signals(
    states: Sequence[sp.Symbol], xr: sp.MatrixBase, xrdot: sp.MatrixBase | None = None
) -> tuple[Signal, ...]:
    """x (the plant state), xr (the reference) and, when given, xrdot = s(xr) (eq. 3.8)."""
    out = [
        signal_vector("x", states, Role.PLANT_STATE, "plant state"),
        signal_vector("xr", list(xr), Role.REFERENCE, "reference state"),
    ]
    if xrdot is not None:
        doc = "reference derivative s(xr) (eq. 3.8), from the reference generator"
        out.append(Signal(ArgSpec("xrdot", sp.ImmutableMatrix(xrdot), "vector", doc),
                          Role.REFERENCE_DOT))  # fmt: skip
    return tuple(out)


def weights_function(ts_model, x_arg: ArgSpec) -> FunctionSpec:
    """``alpha(x)``: the normalised rule weights of the T-S model per local model (eq. 3.4)."""
    a = list(ts_model.alpha_exprs)
    out = ArgSpec("alpha", sp.ImmutableMatrix(len(a), 1, a), "vector",
                  "normalised T-S weights alpha_i(x) per local model")  # fmt: skip
    return FunctionSpec("alpha", (x_arg,), (out,),
                        "Takagi-Sugeno weights alpha_i(x) (eq. 3.4: product inference, "
                        "centre average).")  # fmt: skip
