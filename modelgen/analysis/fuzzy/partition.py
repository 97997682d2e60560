"""Partitions: the fuzzy sets of one premise variable (Figs. 3.2, 5.3, 6.10), checked on a range."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from modelgen.analysis.fuzzy.membership import (
    ArrayLike,
    MembershipFunction,
    sigmoid,
    trapezoidal,
    triangular,
)
from modelgen.errors import ModelgenError

#: Number of grid points used by :meth:`Partition.check` (plus every breakpoint of the sets).
PARTITION_CHECK_POINTS = 2001
#: A partition "covers" its range when the sum of its sets stays above this everywhere.
PARTITION_TOLERANCE = 1e-9
#: Largest allowed |sum of sets - 1| on the check grid (un-normalised partitions). Rounding in the
#: set evaluations is ~1e-15; 1e-9 still admits breakpoints typed to about nine digits.
PARTITION_SUM_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Partition:
    """The fuzzy sets of one premise variable over the declared range [lo, hi].

    Construction checks (:meth:`check`) that the sets cover the range (their sum is positive) and
    sum to one. With ``normalize=True`` each set is divided by the sum of all sets, which makes
    any covering family (e.g. Gaussians) sum to one; the division is then part of the symbolic
    expressions. The expressions are defined on all of R (shoulders and sigmoids saturate beyond
    the range); the range is the domain for checks and for operating points
    (:meth:`require_in_range`).
    """

    variable: str
    labels: tuple[str, ...]
    functions: tuple[MembershipFunction, ...]
    lo: float
    hi: float
    normalize: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "labels", tuple(self.labels))
        object.__setattr__(self, "functions", tuple(self.functions))
        object.__setattr__(self, "lo", float(self.lo))
        object.__setattr__(self, "hi", float(self.hi))
        if not (np.isfinite(self.lo) and np.isfinite(self.hi) and self.lo < self.hi):
            raise ModelgenError(
                f"partition of {self.variable!r}: range [{self.lo}, {self.hi}] is empty or infinite"
            )
        if len(self.labels) != len(self.functions) or not self.labels:
            raise ModelgenError(
                f"partition of {self.variable!r}: {len(self.labels)} labels for "
                f"{len(self.functions)} membership functions"
            )
        if len(set(self.labels)) != len(self.labels):
            raise ModelgenError(f"partition of {self.variable!r}: repeated labels {self.labels}")
        self.check()

    def check(self) -> None:
        """Raise ModelgenError unless the sets cover [lo, hi] and sum to one on it.

        Checked on a grid of PARTITION_CHECK_POINTS points plus every breakpoint inside the range.
        For piecewise-linear sets this is a proof: the sum is piecewise linear with kinks only at
        breakpoints, so equal to one at all kinks and both ends means equal to one everywhere.
        """
        grid = np.linspace(self.lo, self.hi, PARTITION_CHECK_POINTS)
        kinks = [b for f in self.functions for b in f.breakpoints if self.lo < b < self.hi]
        grid = np.unique(np.concatenate([grid, np.asarray(kinks, dtype=float)]))
        raw = np.array([f(grid) for f in self.functions])
        total = raw.sum(axis=0)
        if np.min(total) <= PARTITION_TOLERANCE:
            where = float(grid[int(np.argmin(total))])
            raise ModelgenError(
                f"partition of {self.variable!r} does not cover its range [{self.lo}, {self.hi}]: "
                f"no set is active at {self.variable}={where:g}"
            )
        if not self.normalize:
            worst = int(np.argmax(np.abs(total - 1.0)))
            if abs(total[worst] - 1.0) > PARTITION_SUM_TOLERANCE:
                raise ModelgenError(
                    f"partition of {self.variable!r}: memberships sum to {total[worst]:.6g} "
                    f"at {self.variable}={grid[worst]:g}, not 1 (use normalize=True)"
                )

    @property
    def size(self) -> int:
        """The number of fuzzy sets."""
        return len(self.labels)

    def index(self, label: str) -> int:
        """Position of set ``label``; ModelgenError naming it if the partition has no such set."""
        try:
            return self.labels.index(label)
        except ValueError:
            raise ModelgenError(
                f"partition of {self.variable!r} has no set {label!r}; sets: {self.labels}"
            ) from None

    def exprs(self, z: sp.Expr) -> list[sp.Expr]:
        """The membership degrees of all sets as SymPy expressions in ``z``."""
        raw = [f.expr(z) for f in self.functions]
        if self.normalize:
            total = sp.Add(*raw)
            return [r / total for r in raw]
        return raw

    def evaluate(self, z: ArrayLike) -> np.ndarray:
        """Membership degrees, shape ``(size, *z.shape)``, vectorised."""
        raw = np.array([f(z) for f in self.functions])
        if self.normalize:
            raw = raw / raw.sum(axis=0)
        return raw

    def require_in_range(self, value: float) -> None:
        """ModelgenError if ``value`` lies outside [lo, hi] (an operating point off the domain)."""
        if not (self.lo <= value <= self.hi):
            raise ModelgenError(
                f"{self.variable}={value:g} is outside the range [{self.lo:g}, {self.hi:g}] of the "
                f"partition of {self.variable!r}"
            )

    def modal_value(self, label: str) -> float:
        """Where set ``label`` is largest (the plateau's midpoint, clipped to the range)."""
        i = self.index(label)
        peak = self.functions[i].monotone_peak(self.lo, self.hi)
        if peak is not None:  # monotone: largest at the end it rises towards
            return peak
        grid = np.linspace(self.lo, self.hi, PARTITION_CHECK_POINTS)
        vals = self.evaluate(grid)[i]
        top = grid[vals >= vals.max() - 1e-12]  # the plateau, up to rounding
        return float(0.5 * (top[0] + top[-1]))


def nzp_partition(
    variable: str,
    lo: float,
    hi: float,
    shape: str = "triangular",
    core: float = 0.0,
    support: float | None = None,
) -> Partition:
    """Negative / Zero / Positive sets on the sign of ``variable`` (thesis Fig. 3.2).

    N is a left shoulder (1 for z <= -support, falling to 0 at -core), Z a trapezoid with plateau
    [-core, core] and feet at +-support, P the mirror of N. ``shape="triangular"`` forces
    ``core = 0`` (Z a triangle); ``support`` defaults to min(-lo, hi). The three sets sum to one
    everywhere. Requires lo < 0 < hi and 0 <= core < support.
    """
    if not (lo < 0 < hi):
        raise ModelgenError(f"N/Z/P partition of {variable!r} needs lo < 0 < hi, got [{lo}, {hi}]")
    if shape not in ("triangular", "trapezoidal"):
        raise ModelgenError(f"N/Z/P partition shape must be triangular or trapezoidal: {shape!r}")
    s = float(min(-lo, hi) if support is None else support)
    c = 0.0 if shape == "triangular" else float(core)
    if shape == "trapezoidal" and c <= 0:
        raise ModelgenError(f"trapezoidal N/Z/P partition of {variable!r} needs core > 0")
    if not (0 <= c < s):
        raise ModelgenError(f"N/Z/P partition of {variable!r}: need 0 <= core < support")
    fns = (
        trapezoidal(-s, -s, -s, -c) if c > 0 else triangular(-s, -s, 0.0),
        trapezoidal(-s, -c, c, s) if c > 0 else triangular(-s, 0.0, s),
        trapezoidal(c, s, s, s) if c > 0 else triangular(0.0, s, s),
    )
    return Partition(variable, ("N", "Z", "P"), fns, lo, hi)


def two_set_partition(
    variable: str,
    lo: float,
    hi: float,
    shape: str = "sigmoid",
    centre: float | None = None,
    slope: float | None = None,
    width: float | None = None,
    labels: tuple[str, str] = ("POS1", "POS2"),
) -> Partition:
    """Two complementary sets POS1 (low end), POS2 (high end) on a range (Figs. 5.3, 6.10).

    ``shape="sigmoid"``: POS2 = 1 / (1 + exp(-slope (z - centre))), POS1 = the same with -slope
    (they sum to one exactly); slope defaults to 10 / (hi - lo). ``shape="trapezoidal"``: POS1 is 1
    up to centre - width/2 and falls linearly to 0 at centre + width/2, POS2 = 1 - POS1; width
    defaults to (hi - lo) / 2. ``centre`` defaults to the middle of the range.
    """
    c = 0.5 * (lo + hi) if centre is None else float(centre)
    if not (lo < c < hi):
        raise ModelgenError(f"two-set partition of {variable!r}: centre {c} outside ({lo}, {hi})")
    if shape == "sigmoid":
        a = 10.0 / (hi - lo) if slope is None else float(slope)
        if a <= 0:
            raise ModelgenError(f"two-set partition of {variable!r}: slope must be > 0")
        fns = (sigmoid(-a, c), sigmoid(a, c))
    elif shape == "trapezoidal":
        w = 0.5 * (hi - lo) if width is None else float(width)
        if w <= 0:
            raise ModelgenError(f"two-set partition of {variable!r}: width must be > 0")
        fns = (
            trapezoidal(c - w / 2, c - w / 2, c - w / 2, c + w / 2),
            trapezoidal(c - w / 2, c + w / 2, c + w / 2, c + w / 2),
        )
    else:
        raise ModelgenError(f"two-set partition shape must be sigmoid or trapezoidal: {shape!r}")
    return Partition(variable, tuple(labels), fns, lo, hi)
