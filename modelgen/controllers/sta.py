"""The super-twisting (STA) robust exact differentiator with a sigmoid (eqs. 6.3 and 8.63).

One channel estimates the derivative of a measured signal y:

    d/dt gamma1 = gamma2 + k1 |e|^(1/2) s(e),    d/dt gamma2 = k2 s(e),    e = y - gamma1,

with the sigmoid s(e) = 2 / (1 + exp(-b e)) - 1 in place of sign(e). The identity
2 / (1 + exp(-x)) - 1 = tanh(x / 2) is used for s (same function; tanh cannot overflow where
exp(-b e) would). gamma2 is the derivative estimate.

The thesis prints neither k1, k2 for appendix D nor b anywhere; modelgen's documented rules
(docs/controllers.md, "STA differentiator"):

* gains from a Lipschitz bound L of the measured signal's second derivative, Levant's (2003)
  standard choice k1 = 1.5 sqrt(L), k2 = 1.1 L (:func:`levant_gains`);
* b from a resolution delta: s(delta) = 0.99, i.e. b = 2 artanh(0.99) / delta
  (:func:`sigmoid_slope`).

This is not a case kind: controllers embed channels as a state block (:func:`sta_block`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import sympy as sp

from modelgen.controllers.base import ArgSpec, StateBlock

__all__ = ["sigmoid", "sta_rhs", "sta_block", "levant_gains", "sigmoid_slope", "SIGMOID_LEVEL"]

#: The level the sigmoid reaches at the resolution delta: s(delta) = SIGMOID_LEVEL.
SIGMOID_LEVEL = 0.99


def sigmoid(e: sp.Expr, b: sp.Expr) -> sp.Expr:
    """s(e) = 2 / (1 + exp(-b e)) - 1 (eq. 8.63), written as tanh(b e / 2)."""
    return sp.tanh(b * e / 2)


def sta_rhs(
    y: sp.Expr, gamma1: sp.Expr, gamma2: sp.Expr, k1: sp.Expr, k2: sp.Expr, b: sp.Expr
) -> tuple[sp.Expr, sp.Expr]:
    """(d gamma1/dt, d gamma2/dt) of one channel measuring ``y`` (eq. 8.63)."""
    e = y - gamma1
    s = sigmoid(e, b)
    return gamma2 + k1 * sp.sqrt(sp.Abs(e)) * s, k2 * s


def sta_block(
    name: str,
    measured: Sequence[sp.Expr],
    states: Sequence[sp.Symbol],
    gains: Sequence[sp.Symbol],
) -> StateBlock:
    """A state block of one STA channel per measured signal.

    ``states`` are [gamma1_1, gamma2_1, gamma1_2, gamma2_2, ...] and ``gains`` [k1_1, k2_1,
    b_1, k1_2, ...] (both interleaved per channel)."""
    rhs: list[sp.Expr] = []
    for c, y in enumerate(measured):
        g1, g2 = states[2 * c : 2 * c + 2]
        k1, k2, b = gains[3 * c : 3 * c + 3]
        rhs += sta_rhs(y, g1, g2, k1, k2, b)
    doc = "STA differentiator states per channel: gamma1 (signal), gamma2 (its derivative)"
    return StateBlock(
        ArgSpec(name, sp.ImmutableMatrix(list(states)), "vector", doc),
        sp.ImmutableMatrix(rhs),
        derivative_doc="Super-twisting differentiators with a sigmoid (eq. 8.63), one channel "
        "per measured position.",
    )


def levant_gains(lipschitz: float) -> tuple[float, float]:
    """(k1, k2) = (1.5 sqrt(L), 1.1 L): Levant's standard gains for |y''| <= L."""
    if not lipschitz > 0:
        raise ValueError(f"the Lipschitz bound must be positive, got {lipschitz}")
    return 1.5 * math.sqrt(lipschitz), 1.1 * lipschitz


def sigmoid_slope(resolution: float) -> float:
    """b such that s(resolution) = :data:`SIGMOID_LEVEL` (b = 2 artanh(level) / delta)."""
    if not resolution > 0:
        raise ValueError(f"the resolution must be positive, got {resolution}")
    return 2.0 * math.atanh(SIGMOID_LEVEL) / resolution
