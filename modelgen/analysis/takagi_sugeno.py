"""Takagi-Sugeno fuzzy models: membership functions, partitions, rule bases, local models, blending.

The pieces of thesis eqs. 3.2-3.5 and 4.8-4.11:

* :class:`MembershipFunction` -- triangular, trapezoidal (with shoulders), sigmoid, Gaussian and
  generalised bell families; each gives a SymPy expression (:meth:`MembershipFunction.expr`,
  printable as C through ``fmax``/``fmin``/``exp``) and evaluates vectorised in numpy
  (``mf(array)``), the two implemented independently.
* :class:`Partition` -- the fuzzy sets of one premise variable over a declared range; checks that
  the sets cover the range and sum to one (Fig. 3.2 N/Z/P: :func:`nzp_partition`; Figs. 5.3 and
  6.10 POS1/POS2: :func:`two_set_partition`).
* :class:`RuleBase` -- the product grid of partitions (3 variables with N/Z/P give 27 rules) with
  an explicit rule -> local-model mapping; product inference and centre-average normalisation.
* :class:`TSModel` -- a rule base plus local models; the normalised weights alpha_i(z)
  (eqs. 3.4, 4.10, 5.7) and the blended A(z), B(z), C(z) as symbolic matrices.

Local models come from Jacobians (:func:`jacobian_ts_model`) or from the sector-nonlinearity
construction (:func:`sector_nonlinearity_model`, Tanaka & Wang 2001), which is exact on its region.
The thesis' models are :func:`thesis_3_5_fuzzy_model` and :func:`thesis_4_5_fuzzy_model`.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
import sympy as sp

from modelgen.analysis.linearize import LocalModel, linearize, operating_point, point_symbols
from modelgen.errors import ModelgenError
from modelgen.model.model import Model

ArrayLike = float | np.ndarray | Sequence[float]

#: Number of grid points used by :meth:`Partition.check` (plus every breakpoint of the sets).
PARTITION_CHECK_POINTS = 2001
#: A partition "covers" its range when the sum of its sets stays above this everywhere.
PARTITION_TOLERANCE = 1e-9
#: Largest allowed |sum of sets - 1| on the check grid (un-normalised partitions). Rounding in the
#: set evaluations is ~1e-15; 1e-9 still admits breakpoints typed to about nine digits.
PARTITION_SUM_TOLERANCE = 1e-9


# ---------------------------------------------------------------------------------------------
# membership functions
# ---------------------------------------------------------------------------------------------
_KINDS = ("triangular", "trapezoidal", "sigmoid", "gaussian", "bell")


@dataclass(frozen=True)
class MembershipFunction:
    """One membership function mu(z) of a known family with its parameters.

    * ``trapezoidal`` (a, b, c, d): 0 left of a, rising to 1 on [b, c], falling to 0 at d.
      ``a == b`` makes a left shoulder (1 for every z <= c), ``c == d`` a right shoulder.
    * ``triangular`` (a, b, c): the trapezoid (a, b, b, c).
    * ``sigmoid`` (slope, centre): 1 / (1 + exp(-slope (z - centre))); a negative slope falls.
    * ``gaussian`` (centre, sigma): exp(-(z - centre)^2 / (2 sigma^2)).
    * ``bell`` (a, b, c): generalised bell 1 / (1 + |(z - c) / a|^(2 b)).
    """

    kind: str
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ModelgenError(f"unknown membership family {self.kind!r}; known: {_KINDS}")
        p = tuple(float(v) for v in self.params)
        object.__setattr__(self, "params", p)
        want = {"triangular": 3, "trapezoidal": 4, "sigmoid": 2, "gaussian": 2, "bell": 3}
        if len(p) != want[self.kind]:
            raise ModelgenError(
                f"{self.kind} membership function needs {want[self.kind]} parameters, got {p}"
            )
        if not all(np.isfinite(p)):
            raise ModelgenError(f"{self.kind} membership function has non-finite parameters {p}")
        if self.kind in ("triangular", "trapezoidal") and list(p) != sorted(p):
            raise ModelgenError(f"{self.kind} breakpoints must be non-decreasing, got {p}")
        if self.kind == "triangular" and (p[0] == p[1] == p[2]):
            raise ModelgenError(f"triangular membership function is degenerate: {p}")
        if self.kind == "sigmoid" and p[0] == 0:
            raise ModelgenError("sigmoid membership function needs a non-zero slope")
        if self.kind == "gaussian" and p[1] <= 0:
            raise ModelgenError(f"gaussian membership function needs sigma > 0, got {p[1]}")
        if self.kind == "bell" and (p[0] == 0 or p[1] <= 0):
            raise ModelgenError(f"bell membership function needs a != 0 and b > 0, got {p}")

    @property
    def _trapezoid(self) -> tuple[float, float, float, float]:
        p = self.params
        return (p[0], p[1], p[1], p[2]) if self.kind == "triangular" else p  # type: ignore[return-value]

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """The kinks of a piecewise-linear function (empty for the smooth families)."""
        if self.kind in ("triangular", "trapezoidal"):
            return tuple(sorted(set(self._trapezoid)))
        return ()

    def expr(self, z: sp.Expr) -> sp.Expr:
        """The membership function as a SymPy expression in ``z`` (Max/Min for the linear ones)."""
        if self.kind in ("triangular", "trapezoidal"):
            a, b, c, d = (sp.nsimplify(v) for v in self._trapezoid)
            parts: list[sp.Expr] = []
            if b > a:
                parts.append((z - a) / (b - a))
            if d > c:
                parts.append((d - z) / (d - c))
            if not parts:
                return sp.Integer(1)
            if len(parts) == 1 or c > b:  # a shoulder or a plateau: cap at 1
                parts.append(sp.Integer(1))
            return sp.Max(0, sp.Min(*parts))
        if self.kind == "sigmoid":
            slope, centre = (sp.nsimplify(v) for v in self.params)
            return 1 / (1 + sp.exp(-slope * (z - centre)))
        if self.kind == "gaussian":
            centre, sigma = (sp.nsimplify(v) for v in self.params)
            return sp.exp(-((z - centre) ** 2) / (2 * sigma**2))
        a, b, c = (sp.nsimplify(v) for v in self.params)
        return 1 / (1 + sp.Abs((z - c) / a) ** (2 * b))

    def __call__(self, z: ArrayLike) -> np.ndarray:
        """Vectorised numpy evaluation (any array shape)."""
        z = np.asarray(z, dtype=float)
        if self.kind in ("triangular", "trapezoidal"):
            a, b, c, d = self._trapezoid
            out = np.ones_like(z)
            if b > a:
                out = np.minimum(out, (z - a) / (b - a))
            if d > c:
                out = np.minimum(out, (d - z) / (d - c))
            return np.maximum(out, 0.0)
        if self.kind == "sigmoid":
            slope, centre = self.params
            return 0.5 * (1.0 + np.tanh(0.5 * slope * (z - centre)))  # overflow-free logistic
        if self.kind == "gaussian":
            centre, sigma = self.params
            return np.exp(-((z - centre) ** 2) / (2.0 * sigma**2))
        a, b, c = self.params
        return 1.0 / (1.0 + np.abs((z - c) / a) ** (2.0 * b))


def triangular(a: float, b: float, c: float) -> MembershipFunction:
    """Triangle with feet a, c and peak b (``a == b`` or ``b == c`` gives a shoulder)."""
    return MembershipFunction("triangular", (a, b, c))


def trapezoidal(a: float, b: float, c: float, d: float) -> MembershipFunction:
    """Trapezoid with feet a, d and plateau [b, c] (``a == b``/``c == d``: shoulders)."""
    return MembershipFunction("trapezoidal", (a, b, c, d))


def sigmoid(slope: float, centre: float) -> MembershipFunction:
    """Logistic 1 / (1 + exp(-slope (z - centre)))."""
    return MembershipFunction("sigmoid", (slope, centre))


def gaussian(centre: float, sigma: float) -> MembershipFunction:
    """Gaussian exp(-(z - centre)^2 / (2 sigma^2))."""
    return MembershipFunction("gaussian", (centre, sigma))


def bell(a: float, b: float, c: float) -> MembershipFunction:
    """Generalised bell 1 / (1 + |(z - c) / a|^(2 b))."""
    return MembershipFunction("bell", (a, b, c))


# ---------------------------------------------------------------------------------------------
# partitions
# ---------------------------------------------------------------------------------------------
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
        f = self.functions[i]
        if f.kind == "sigmoid":  # monotone: largest at the end it rises towards
            return float(self.hi if f.params[0] > 0 else self.lo)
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


# ---------------------------------------------------------------------------------------------
# rule bases
# ---------------------------------------------------------------------------------------------
Rule = tuple[str, ...]


@dataclass(frozen=True)
class RuleBase:
    """The product grid of partitions with an explicit rule -> local-model mapping.

    ``rules[k]`` holds one set label per partition (itertools.product order: the first partition
    varies slowest); ``mapping[k]`` is the index of the local model rule k fires. Every rule must
    have a local model and every local model index must be in range; local models no rule uses
    are allowed but reported by :attr:`unused_local_models`.

    Inference is the product of the premise memberships (firing strength w_k) with centre-average
    normalisation; the weight of local model i is
    alpha_i(z) = sum_{k: mapping[k] = i} w_k(z) / sum_k w_k(z)  (eqs. 3.4, 4.10, 5.7 with the
    rules grouped by their consequent), so 0 <= alpha_i <= 1 and sum_i alpha_i = 1.
    """

    partitions: tuple[Partition, ...]
    mapping: tuple[int, ...]
    local_names: tuple[str, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "partitions", tuple(self.partitions))
        object.__setattr__(self, "mapping", tuple(int(i) for i in self.mapping))
        object.__setattr__(self, "local_names", tuple(self.local_names))
        names = [p.variable for p in self.partitions]
        if not names:
            raise ModelgenError("a rule base needs at least one partition")
        if len(set(names)) != len(names):
            raise ModelgenError(f"rule base: premise variables repeated: {names}")
        if len(self.mapping) != len(self.rules):
            raise ModelgenError(
                f"rule base has {len(self.rules)} rules but the mapping gives local models for "
                f"{len(self.mapping)}"
            )
        for k, i in enumerate(self.mapping):
            if not (0 <= i < len(self.local_names)):
                raise ModelgenError(
                    f"rule {self.rule_name(k)} maps to local model {i}, but there are only "
                    f"{len(self.local_names)} local models"
                )

    @cached_property
    def rules(self) -> tuple[Rule, ...]:
        """All label combinations, first partition slowest."""
        return tuple(itertools.product(*(p.labels for p in self.partitions)))

    @property
    def premise_variables(self) -> tuple[str, ...]:
        """The premise variable of each partition, in rule-label order."""
        return tuple(p.variable for p in self.partitions)

    @property
    def n_rules(self) -> int:
        """Number of rules (the product of the partition sizes)."""
        return len(self.rules)

    @property
    def n_local(self) -> int:
        """Number of local models the mapping may name."""
        return len(self.local_names)

    @property
    def unused_local_models(self) -> tuple[str, ...]:
        """Names of local models no rule maps to."""
        used = set(self.mapping)
        return tuple(nm for i, nm in enumerate(self.local_names) if i not in used)

    def rule_name(self, k: int) -> str:
        """E.g. ``R7: p is Z and q is N and w is P``."""
        pairs = zip(self.premise_variables, self.rules[k], strict=True)
        parts = " and ".join(f"{v} is {lab}" for v, lab in pairs)
        return f"R{k + 1}: {parts}"

    def mapping_table(self) -> list[dict]:
        """The mapping as data: one dict per rule with its labels and its local model's name."""
        return [
            {
                "rule": k + 1,
                **dict(zip(self.premise_variables, self.rules[k], strict=True)),
                "local_model": self.local_names[self.mapping[k]],
            }
            for k in range(self.n_rules)
        ]

    def firing_exprs(self, symbols: Mapping[str, sp.Expr]) -> list[sp.Expr]:
        """Product-inference firing strengths w_k(z) as SymPy expressions."""
        mus = [p.exprs(symbols[p.variable]) for p in self.partitions]
        return [
            sp.Mul(*(mus[j][p.index(lab)]
                     for j, (p, lab) in enumerate(zip(self.partitions, rule, strict=True))))
            for rule in self.rules
        ]

    def alpha_exprs(self, symbols: Mapping[str, sp.Expr]) -> list[sp.Expr]:
        """Normalised local-model weights alpha_i(z) as SymPy expressions (centre average)."""
        w = self.firing_exprs(symbols)
        total = sp.Add(*w)
        grouped = [sp.Add(*(w[k] for k in range(self.n_rules) if self.mapping[k] == i))
                   for i in range(self.n_local)]
        return [g / total for g in grouped]

    def firing(self, values: Mapping[str, ArrayLike]) -> np.ndarray:
        """Firing strengths, shape ``(n_rules, *batch)``, vectorised over the premise values."""
        mus = [p.evaluate(values[p.variable]) for p in self.partitions]
        out = []
        for rule in self.rules:
            prod = np.ones_like(np.asarray(values[self.partitions[0].variable], dtype=float))
            for j, (p, lab) in enumerate(zip(self.partitions, rule, strict=True)):
                prod = prod * mus[j][p.index(lab)]
            out.append(prod)
        return np.array(out)

    def alpha(self, values: Mapping[str, ArrayLike]) -> np.ndarray:
        """Normalised local-model weights, shape ``(n_local, *batch)``, vectorised."""
        missing = [v for v in self.premise_variables if v not in values]
        if missing:
            raise ModelgenError(f"rule base needs values for premise variables {missing}")
        w = self.firing(values)
        total = w.sum(axis=0)
        if np.any(total <= 0):
            k = np.unravel_index(int(np.argmin(total)), total.shape)
            where = ", ".join(
                f"{v}={float(np.broadcast_to(values[v], total.shape)[k]):g}"
                for v in self.premise_variables
            )
            raise ModelgenError(f"no rule fires at {where} (the partitions do not cover it)")
        grouped = np.zeros((self.n_local, *w.shape[1:]))
        for k, i in enumerate(self.mapping):
            grouped[i] += w[k]
        return grouped / total

    def alpha_at(self, point: Mapping[str, float]) -> np.ndarray:
        """alpha_i at one operating point; ModelgenError if it lies outside a partition's range."""
        for p in self.partitions:
            if p.variable not in point:
                raise ModelgenError(f"operating point lacks premise variable {p.variable!r}")
            p.require_in_range(float(point[p.variable]))
        return self.alpha({k: np.asarray(float(v)) for k, v in point.items()})

    def modal_point(self, k: int) -> dict[str, float]:
        """The premise values where rule k's sets all peak."""
        pairs = zip(self.partitions, self.rules[k], strict=True)
        return {p.variable: p.modal_value(lab) for p, lab in pairs}


def product_rule_base(
    partitions: Sequence[Partition],
    mapping: Sequence[int] | Mapping[Rule, int | str],
    local_names: Sequence[str],
) -> RuleBase:
    """The product-grid rule base with ``mapping`` given per rule (a sequence in rule order, or a
    dict from label tuples to a local-model index or name). A rule left without a local model is
    a ModelgenError naming the rule."""
    local_names = tuple(local_names)
    grid = tuple(itertools.product(*(p.labels for p in partitions)))
    if isinstance(mapping, Mapping):
        seq: list[int] = []
        for k, rule in enumerate(grid):
            if rule not in mapping:
                pairs = zip(partitions, rule, strict=True)
                parts = " and ".join(f"{p.variable} is {lab}" for p, lab in pairs)
                raise ModelgenError(f"rule R{k + 1} ({parts}) has no local model in the mapping")
            target = mapping[rule]
            if isinstance(target, str):
                if target not in local_names:
                    raise ModelgenError(f"rule R{k + 1} maps to unknown local model {target!r}")
                target = local_names.index(target)
            seq.append(int(target))
        extra = set(mapping) - set(grid)
        if extra:
            raise ModelgenError(f"mapping names rules that are not in the grid: {sorted(extra)}")
    else:
        seq = list(mapping)
        if len(seq) < len(grid):
            parts = " and ".join(
                f"{p.variable} is {lab}" for p, lab in zip(partitions, grid[len(seq)], strict=True)
            )
            raise ModelgenError(f"rule R{len(seq) + 1} ({parts}) has no local model in the mapping")
    return RuleBase(tuple(partitions), tuple(seq), local_names)


def assign_rules_by_jacobian_fit(
    model: Model,
    partitions: Sequence[Partition],
    local_models: Sequence[LocalModel],
) -> tuple[int, ...]:
    """A rule -> local-model mapping chosen by fit, for when the source does not give one.

    Cost of giving rule k local model i: ||A(m_k) - A^i||_F, with A(.) the model's state Jacobian
    evaluated at the rule's modal point m_k for the premise variables and at local model i's own
    operating point for everything else (inputs, non-premise states). The mapping minimises the
    total cost subject to every local model being used at least once (exact, as a rectangular
    assignment problem: one reserved rule per local model plus free rules at their nearest model).
    """
    from scipy.optimize import linear_sum_assignment

    from modelgen.analysis.linearize import jacobians

    base = RuleBase(tuple(partitions), tuple([0] * int(np.prod([p.size for p in partitions]))),
                    tuple(lm.name for lm in local_models))
    jac_a = jacobians(model).A
    syms = model.symbols_by_name
    cost = np.zeros((base.n_rules, len(local_models)))
    for k in range(base.n_rules):
        modal = base.modal_point(k)
        for i, lm in enumerate(local_models):
            pt = {**lm.point, **modal}
            subs = {syms[nm]: v for nm, v in pt.items()}
            subs.update({syms[nm]: v for nm, v in lm.parameters.items()})
            a_k = np.array(jac_a.xreplace(subs).tolist(), dtype=float)
            a_i = np.array(lm.A.tolist(), dtype=float)
            cost[k, i] = np.linalg.norm(a_k - a_i)
    n_r, n_m = cost.shape
    if n_m > n_r:
        raise ModelgenError(f"{n_m} local models cannot all be used by {n_r} rules")
    nearest = cost.min(axis=1, keepdims=True)
    big = np.hstack([cost, np.repeat(nearest, n_r - n_m, axis=1)])
    rows, cols = linear_sum_assignment(big)
    out = [0] * n_r
    for r, c in zip(rows, cols, strict=True):
        out[r] = int(c) if c < n_m else int(np.argmin(cost[r]))
    return tuple(out)


# ---------------------------------------------------------------------------------------------
# T-S models
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TSModel:
    """A Takagi-Sugeno model of ``model``: a rule base and one local model per consequent.

    The premise variables must be states of ``model``. Local matrices must be numeric.
    """

    model: Model
    rule_base: RuleBase
    local_models: tuple[LocalModel, ...]
    description: str = ""
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        object.__setattr__(self, "local_models", tuple(self.local_models))
        states = {s.name for s in self.model.states}
        for v in self.rule_base.premise_variables:
            if v not in states:
                raise ModelgenError(
                    f"premise variable {v!r} is not a state of model {self.model.name!r}"
                )
        if len(self.local_models) != self.rule_base.n_local:
            raise ModelgenError(
                f"rule base names {self.rule_base.n_local} local models, "
                f"{len(self.local_models)} given"
            )
        for lm in self.local_models:
            lm.numeric()  # raises if symbolic parameters remain

    @property
    def premise_symbols(self) -> dict[str, sp.Symbol]:
        """The model's state symbol of each premise variable, by name."""
        by = {s.name: s for s in self.model.states}
        return {v: by[v] for v in self.rule_base.premise_variables}

    @cached_property
    def alpha_exprs(self) -> tuple[sp.Expr, ...]:
        """alpha_i(z) as SymPy expressions in the model's state symbols."""
        return tuple(self.rule_base.alpha_exprs(self.premise_symbols))

    def _blend(self, attr: str) -> sp.ImmutableMatrix:
        """sum_i alpha_i M^i, entry by entry; an entry equal in every local model is kept as is
        (exact, because the centre-average weights sum to one identically)."""
        mats = [getattr(lm, attr) for lm in self.local_models]
        rows, cols = mats[0].shape
        out = sp.zeros(rows, cols)
        for r in range(rows):
            for c in range(cols):
                entries = [m[r, c] for m in mats]
                if all(e == entries[0] for e in entries):
                    out[r, c] = entries[0]
                else:
                    out[r, c] = sp.Add(*(a * e for a, e in zip(self.alpha_exprs, entries,
                                                                strict=True) if e != 0))
        return sp.ImmutableMatrix(out)

    @cached_property
    def A(self) -> sp.ImmutableMatrix:
        """Blended A(z) = sum_i alpha_i(z) A^i (eq. 3.5), symbolic."""
        return self._blend("A")

    @cached_property
    def B(self) -> sp.ImmutableMatrix:
        """Blended B(z) = sum_i alpha_i(z) B^i, symbolic."""
        return self._blend("B")

    @cached_property
    def C(self) -> sp.ImmutableMatrix:
        """Blended C(z) = sum_i alpha_i(z) C^i (eq. 4.11), symbolic."""
        return self._blend("C")

    @cached_property
    def E(self) -> sp.ImmutableMatrix:
        """Blended disturbance matrix E(z) = sum_i alpha_i(z) E^i, symbolic."""
        return self._blend("E")

    @cached_property
    def offset(self) -> sp.ImmutableMatrix:
        """Blended affine offsets (zero in the thesis' linear local models)."""
        return self._blend("offset")

    def rhs(self, affine: bool = False) -> sp.ImmutableMatrix:
        """The T-S right-hand side A(z) x + B(z) u + E(z) d (+ offset(z) when ``affine``)."""
        m = self.model
        out = sp.Matrix(self.A) * m.x
        if m.n_inputs:
            out += sp.Matrix(self.B) * m.u
        if m.n_disturbances:
            out += sp.Matrix(self.E) * m.d
        if affine:
            out += sp.Matrix(self.offset)
        return sp.ImmutableMatrix(out)

    def local_error_exprs(self) -> tuple[sp.ImmutableMatrix, ...]:
        """f~^i = f(x) + g(x) u - A^i x - B^i u for every local model (eq. 3.2), with d = 0."""
        m = self.model
        nominal = m.rhs.xreplace({s: 0 for s in m.disturbances})
        out = []
        for lm in self.local_models:
            e = sp.Matrix(nominal) - sp.Matrix(lm.A) * m.x
            if m.n_inputs:
                e -= sp.Matrix(lm.B) * m.u
            out.append(sp.ImmutableMatrix(e))
        return tuple(out)

    def alpha(self, values: Mapping[str, ArrayLike]) -> np.ndarray:
        """Vectorised alpha_i: ``values`` maps premise names to arrays; shape (n_local, *batch)."""
        return self.rule_base.alpha(values)

    def numeric_locals(self) -> dict[str, np.ndarray]:
        """Stacked local matrices: {"A": (M, n, n), "B": (M, n, m), "C", "E", "offset"}."""
        nums = [lm.numeric() for lm in self.local_models]
        return {k: np.array([d[k] for d in nums]) for k in ("A", "B", "C", "E", "offset")}

    def blended_numeric(self, values: Mapping[str, ArrayLike]) -> dict[str, np.ndarray]:
        """A(z), B(z), C(z) evaluated vectorised: arrays of shape (*batch, rows, cols)."""
        al = self.alpha(values)  # (M, *batch)
        loc = self.numeric_locals()
        return {k: np.tensordot(np.moveaxis(al, 0, -1), loc[k], axes=(-1, 0))
                for k in ("A", "B", "C", "E", "offset")}

    def mapping_table(self) -> list[dict]:
        """The rule -> local-model mapping as data (:meth:`RuleBase.mapping_table`)."""
        return self.rule_base.mapping_table()


def jacobian_ts_model(
    model: Model,
    partitions: Sequence[Partition],
    operating_points: Sequence[Mapping[str, float]] | Mapping[str, Mapping[str, float]],
    mapping: Sequence[int] | Mapping[Rule, int | str] | None = None,
    parameters: Mapping[str, float] | None = None,
    description: str = "",
) -> TSModel:
    """A T-S model whose local models are Jacobian linearisations of ``model``.

    ``operating_points`` is a list (local models named "1", "2", ...) or a dict name -> point.
    Each point's premise values must lie inside the partitions' ranges. ``mapping`` gives the
    rule -> local-model assignment; None chooses it with :func:`assign_rules_by_jacobian_fit`.
    """
    if isinstance(operating_points, Mapping):
        named = [(str(k), dict(v)) for k, v in operating_points.items()]
    else:
        named = [(str(i + 1), dict(v)) for i, v in enumerate(operating_points)]
    if not named:
        raise ModelgenError("a T-S model needs at least one operating point")
    by_var = {p.variable: p for p in partitions}
    locals_: list[LocalModel] = []
    for nm, pt in named:
        full = operating_point(model, pt)
        for v, part in by_var.items():
            if v in full:
                part.require_in_range(full[v])
        local = linearize(model, full, parameters, name=nm)
        local.numeric()  # parameters without values: a clear error before anything else
        locals_.append(local)
    if mapping is None:
        mapping = assign_rules_by_jacobian_fit(model, partitions, locals_)
    rb = product_rule_base(partitions, mapping, [nm for nm, _ in named])
    return TSModel(model, rb, tuple(locals_), description=description)


# ---------------------------------------------------------------------------------------------
# sector nonlinearity (exact T-S model on a bounded region)
# ---------------------------------------------------------------------------------------------
Region = Mapping[str, tuple[float, float]]


def _check_region(
    model: Model, region: Region, need: Sequence[str]
) -> dict[str, tuple[float, float]]:
    known = point_symbols(model)
    out: dict[str, tuple[float, float]] = {}
    for name, bounds in region.items():
        if name not in known:
            raise ModelgenError(f"region names {name!r}, which is not a symbol of {model.name!r}")
        lo, hi = (float(b) for b in bounds)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise ModelgenError(f"region of {name!r} is not a finite interval: [{lo}, {hi}]")
        out[name] = (lo, hi)
    missing = [v for v in need if v not in out]
    if missing:
        raise ModelgenError(f"region must bound {', '.join(missing)}")
    return out


def _box_extrema(
    fn, names: Sequence[str], box: Mapping[str, tuple[float, float]], samples: int, seed: int
) -> tuple[float, float]:
    """min and max of a scalar numpy function over a box: corners, samples, L-BFGS-B polish."""
    from scipy.optimize import minimize

    lo = np.array([box[n][0] for n in names])
    hi = np.array([box[n][1] for n in names])
    rng = np.random.default_rng(seed)
    pts = [lo + (hi - lo) * rng.random((samples, len(names)))]
    if len(names) <= 12:
        pts.append(np.array(list(itertools.product(*zip(lo, hi, strict=True)))))
    pts = np.vstack(pts)
    vals = np.broadcast_to(np.asarray(fn(*pts.T), dtype=float), (pts.shape[0],))
    best_lo, best_hi = float(vals.min()), float(vals.max())
    bounds = list(zip(lo, hi, strict=True))
    for sign, start in ((1.0, pts[int(np.argmin(vals))]), (-1.0, pts[int(np.argmax(vals))])):
        res = minimize(lambda v, s=sign: s * float(fn(*v)), start, method="L-BFGS-B", bounds=bounds)
        val = float(fn(*np.clip(res.x, lo, hi)))
        best_lo, best_hi = min(best_lo, val), max(best_hi, val)
    return best_lo, best_hi


def _vanishes_on_box(
    expr: sp.MatrixBase, reference: sp.MatrixBase, states, box, samples: int, seed: int
) -> bool:
    """True if ``expr`` is numerically zero at random box points, relative to ``reference``.

    The fallback when SymPy cannot simplify an identity such as x sinc(x) = sin(x). Zero means
    |expr| <= 1e-12 (1 + max |reference|): an exact identity leaves only rounding, a few eps
    times the size of the terms that cancel (``reference`` is f), so 1e-12 is ~1e4 eps of slack
    while a factorisation that is wrong by a coefficient fails by orders of magnitude.
    """
    fn = sp.lambdify(list(states), [*expr, *reference], "numpy")
    rng = np.random.default_rng(seed)
    n = max(200, min(samples, 2000))
    pts = [rng.uniform(*box[s.name], n) for s in states]
    vals = np.array([np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in fn(*pts)])
    res, ref = vals[: len(expr)], vals[len(expr):]
    if not np.all(np.isfinite(vals)):
        return False
    return bool(np.max(np.abs(res)) <= 1e-12 * (1.0 + np.max(np.abs(ref))))


def default_state_matrix(model: Model) -> sp.ImmutableMatrix:
    """A(x) with f(x) - f(0) = A(x) x, from A(x) = integral_0^1 J_f(s x) ds (exact identity)."""
    s = sp.Dummy("s", real=True)
    f = model.f
    jac = sp.Matrix(f).jacobian(sp.Matrix(model.states))
    scaled = jac.xreplace({x: s * x for x in model.states})
    out = scaled.applyfunc(lambda e: sp.integrate(sp.expand(e), (s, 0, 1)))
    if any(isinstance(e, sp.Integral) for e in out):
        raise ModelgenError(
            f"cannot factor f(x) = A(x) x for {model.name!r} symbolically: pass state_matrix"
        )
    return sp.ImmutableMatrix(out.applyfunc(sp.simplify))


@dataclass(frozen=True)
class SectorTSModel:
    """An exact T-S model by sector nonlinearity (Tanaka & Wang 2001, ch. 2).

    With f(x) = f(0) + A(x) x and the p distinct non-constant entries z_j(x) of A(x) and G(x)
    bounded on the region by [zmin_j, zmax_j], each z_j = M_j0 zmax_j + M_j1 zmin_j with
    M_j0 = (z_j - zmin_j) / (zmax_j - zmin_j), M_j1 = 1 - M_j0. The 2^p rules (vertex choices)
    have weights h_r = prod_j M_{j, s_j} and local matrices A_r, B_r; sum_r h_r (A_r x + B_r u)
    + E d + f(0) equals the model's rhs exactly wherever the z_j stay in their bounds.
    """

    model: Model
    region: dict[str, tuple[float, float]]
    terms: tuple[sp.Expr, ...]
    bounds: tuple[tuple[float, float], ...]
    vertices: tuple[tuple[int, ...], ...]
    A_rules: tuple[sp.ImmutableMatrix, ...]
    B_rules: tuple[sp.ImmutableMatrix, ...]
    offset: sp.ImmutableMatrix
    state_matrix: sp.ImmutableMatrix

    @property
    def n_rules(self) -> int:
        """2^p for p nonlinear terms."""
        return len(self.vertices)

    @cached_property
    def membership_exprs(self) -> tuple[tuple[sp.Expr, sp.Expr], ...]:
        """(M_j0, M_j1) for every term, symbolic in the states."""
        out = []
        for t, (lo, hi) in zip(self.terms, self.bounds, strict=True):
            lo_s, hi_s = sp.Float(lo), sp.Float(hi)
            m0 = (t - lo_s) / (hi_s - lo_s)
            out.append((m0, 1 - m0))
        return tuple(out)

    @cached_property
    def weight_exprs(self) -> tuple[sp.Expr, ...]:
        """h_r(x) = prod_j M_{j, s_j}(z_j(x)) for every rule (they sum to one identically)."""
        return tuple(
            sp.Mul(*(self.membership_exprs[j][s] for j, s in enumerate(v))) for v in self.vertices
        )

    @cached_property
    def A(self) -> sp.ImmutableMatrix:
        """Blended A(x) = sum_r h_r(x) A_r."""
        out = sp.zeros(*self.state_matrix.shape)
        for h, a in zip(self.weight_exprs, self.A_rules, strict=True):
            out += h * sp.Matrix(a)
        return sp.ImmutableMatrix(out)

    @cached_property
    def B(self) -> sp.ImmutableMatrix:
        """Blended B(x) = sum_r h_r(x) B_r."""
        out = sp.zeros(*self.model.G.shape)
        for h, b in zip(self.weight_exprs, self.B_rules, strict=True):
            out += h * sp.Matrix(b)
        return sp.ImmutableMatrix(out)

    def rhs(self) -> sp.ImmutableMatrix:
        """A(x) x + B(x) u + E(x) d + f(0), symbolic."""
        m = self.model
        out = sp.Matrix(self.A) * m.x + sp.Matrix(self.offset)
        if m.n_inputs:
            out += sp.Matrix(self.B) * m.u
        if m.n_disturbances:
            out += sp.Matrix(m.E) * m.d
        return sp.ImmutableMatrix(out)


def sector_nonlinearity_model(
    model: Model,
    region: Region,
    state_matrix: sp.MatrixBase | None = None,
    samples: int = 4000,
    seed: int = 0,
) -> SectorTSModel:
    """Build the exact sector-nonlinearity T-S model of ``model`` on the box ``region``.

    ``region`` bounds every state (name -> (lo, hi)). ``state_matrix`` is a factorisation A(x)
    with f(x) - f(0) = A(x) x (checked symbolically, or numerically on random points of the
    region when SymPy cannot simplify the identity); by default :func:`default_state_matrix`.
    Term bounds come from the region's corners, random samples and L-BFGS-B polishing, then
    widened by a relative 1e-9 so that the memberships stay in [0, 1]. The model must have
    numeric parameters (substitute them first).
    """
    if model.parameters:
        names = ", ".join(s.name for s in model.parameters)
        raise ModelgenError(
            f"sector nonlinearity needs numeric parameters: substitute {names} first"
        )
    state_names = [s.name for s in model.states]
    box = _check_region(model, region, state_names)
    f0 = sp.ImmutableMatrix(model.f.xreplace({s: 0 for s in model.states}))
    a_x = default_state_matrix(model) if state_matrix is None else sp.ImmutableMatrix(state_matrix)
    if a_x.shape != (model.n_states, model.n_states):
        raise ModelgenError(f"state_matrix must be {model.n_states} x {model.n_states}")
    residual = (sp.Matrix(a_x) * model.x + sp.Matrix(f0) - sp.Matrix(model.f)).applyfunc(
        sp.simplify
    )
    if residual != sp.zeros(model.n_states, 1) and not _vanishes_on_box(
        residual, model.f, model.states, box, samples, seed
    ):
        raise ModelgenError(
            f"state_matrix does not factor f: A(x) x + f(0) - f(x) = {list(residual)}"
        )
    # One membership pair per distinct term up to a numeric factor: 2 w and -w share the term w,
    # so scaled copies of a nonlinearity do not double the rule count.
    terms: list[sp.Expr] = []
    for mat in (a_x, model.G):
        for e in mat:
            if e.free_symbols:
                _, t = sp.expand(e).as_coeff_Mul()
                if t not in terms and -t not in terms:
                    terms.append(t)
    if len(terms) > 10:
        raise ModelgenError(
            f"{len(terms)} nonlinear terms would give 2^{len(terms)} rules: give a sparser "
            "state_matrix"
        )
    state_syms = list(model.states)
    bounds = []
    for j, t in enumerate(terms):
        fn = sp.lambdify(state_syms, t, "numpy")
        lo, hi = _box_extrema(fn, state_names, box, samples, seed + j)
        pad = 1e-9 * max(1.0, abs(lo), abs(hi))
        bounds.append((lo - pad, hi + pad))
    placeholders = [sp.Dummy(f"z{j}") for j in range(len(terms))]

    def with_placeholders(mat: sp.MatrixBase) -> sp.Matrix:
        def rep(e: sp.Expr) -> sp.Expr:
            if not e.free_symbols:
                return e
            c, t = sp.expand(e).as_coeff_Mul()
            if t in terms:
                return c * placeholders[terms.index(t)]
            return -c * placeholders[terms.index(-t)]

        return sp.Matrix(mat).applyfunc(rep)

    a_ph, b_ph = with_placeholders(a_x), with_placeholders(model.G)
    vertices = tuple(itertools.product((0, 1), repeat=len(terms)))
    a_rules, b_rules = [], []
    for v in vertices:
        subs = {placeholders[j]: sp.Float(bounds[j][1] if s == 0 else bounds[j][0])
                for j, s in enumerate(v)}
        a_rules.append(sp.ImmutableMatrix(a_ph.xreplace(subs)))
        b_rules.append(sp.ImmutableMatrix(b_ph.xreplace(subs)))
    return SectorTSModel(
        model=model,
        region=box,
        terms=tuple(terms),
        bounds=tuple(bounds),
        vertices=vertices,
        A_rules=tuple(a_rules),
        B_rules=tuple(b_rules),
        offset=f0,
        state_matrix=a_x,
    )


# ---------------------------------------------------------------------------------------------
# modelling-error bounds ||f~||^2 <= f0 + f1 ||x||^2
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ErrorBound:
    """A sector bound ||e(x, u)||^2 <= f0 + f1 ||x||^2 over a box (eqs. 3.3, 3.15, 4.9, 5.9).

    ``method`` says how it was found, ``samples`` how many random points were drawn,
    ``worst_point`` where e^2 - f1 ||x||^2 was largest (that value plus the margin is f0),
    ``safety_margin`` the relative inflation applied to both numbers.
    """

    label: str
    f0: float
    f1: float
    method: str
    samples: int
    worst_point: dict[str, float]
    worst_excess: float
    safety_margin: float

    def holds(self, err_sq: np.ndarray, x_sq: np.ndarray) -> np.ndarray:
        """Elementwise err_sq <= f0 + f1 x_sq."""
        return np.asarray(err_sq) <= self.f0 + self.f1 * np.asarray(x_sq)

    def to_json(self) -> dict:
        """All fields as a JSON-ready dict."""
        return {
            "label": self.label, "f0": self.f0, "f1": self.f1, "method": self.method,
            "samples": self.samples, "worst_point": self.worst_point,
            "worst_excess": self.worst_excess, "safety_margin": self.safety_margin,
        }


def error_bound(
    model: Model,
    error: sp.MatrixBase,
    region: Region,
    label: str = "f~",
    samples: int = 20000,
    seed: int = 0,
    f1: float | None = None,
    safety_margin: float = 0.0,
    polish: int = 8,
) -> ErrorBound:
    """Find f0, f1 >= 0 with ||error||^2 <= f0 + f1 ||x||^2 over the box ``region``.

    ``error`` is a column in the model's states and inputs (disturbances are set to 0; inputs
    the region does not bound are held at 0; every state must be bounded). Method: ``samples``
    uniform points plus the box corners; f1 (unless given) from the linear programme
    min f0 + f1 mean||x||^2 s.t. f0 + f1 ||x_s||^2 >= e_s on the samples; then f0 is the largest
    excess e - f1 ||x||^2 over the samples and ``polish`` L-BFGS-B local maximisations started
    from the worst samples. Both numbers are finally multiplied by (1 + safety_margin).
    """
    from scipy.optimize import linprog, minimize

    if samples < 1:
        raise ModelgenError(f"error bound needs samples >= 1, got {samples}")
    if safety_margin < 0:
        raise ModelgenError(f"safety_margin must be >= 0, got {safety_margin}")
    state_names = [s.name for s in model.states]
    box = _check_region(model, region, state_names)
    syms = point_symbols(model)
    free = [nm for nm in box if box[nm][0] < box[nm][1]]
    fixed = {nm: box[nm][0] for nm in box if nm not in free}
    expr = sp.Matrix(error).xreplace(
        {s: 0 for s in model.disturbances if s.name not in box}
    ).xreplace({s: 0 for s in model.inputs if s.name not in box})
    expr = expr.xreplace({syms[nm]: v for nm, v in fixed.items()})
    leftover = expr.free_symbols - {syms[nm] for nm in free}
    if leftover:
        raise ModelgenError(
            f"error bound {label}: expression depends on {sorted(s.name for s in leftover)}"
        )
    sq = sp.lambdify([syms[nm] for nm in free], list(expr), "numpy")
    state_idx = [free.index(nm) for nm in state_names if nm in free]
    state_fixed = np.array([fixed[nm] for nm in state_names if nm in fixed], dtype=float)

    def err_sq(pts: np.ndarray) -> np.ndarray:
        cols = sq(*pts.T)
        return sum(np.broadcast_to(np.asarray(c, dtype=float), (pts.shape[0],)) ** 2 for c in cols)

    def x_sq(pts: np.ndarray) -> np.ndarray:
        return (pts[:, state_idx] ** 2).sum(axis=1) + float((state_fixed**2).sum())

    lo = np.array([box[nm][0] for nm in free])
    hi = np.array([box[nm][1] for nm in free])
    rng = np.random.default_rng(seed)
    pts = lo + (hi - lo) * rng.random((samples, len(free)))
    if len(free) <= 12:
        pts = np.vstack([pts, np.array(list(itertools.product(*zip(lo, hi, strict=True))))])
    e = err_sq(pts)
    r = x_sq(pts)
    method = f"uniform sampling ({samples} points + {pts.shape[0] - samples} corners)"
    if f1 is None:
        res = linprog(
            c=[1.0, float(r.mean())],
            A_ub=-np.column_stack([np.ones_like(r), r]),
            b_ub=-e,
            bounds=[(0, None), (0, None)],
            method="highs",
        )
        if not res.success:
            raise ModelgenError(f"error bound {label}: linear programme failed ({res.message})")
        f1_val = float(res.x[1])
        method += ", f1 by LP on the samples"
    else:
        if f1 < 0:
            raise ModelgenError(f"f1 must be >= 0, got {f1}")
        f1_val = float(f1)
    excess = e - f1_val * r
    order = np.argsort(excess)[::-1][: max(0, polish)]
    best_val = float(excess.max())
    best_pt = pts[int(np.argmax(excess))]

    def neg_excess(v: np.ndarray) -> float:
        v = np.clip(v, lo, hi)[None, :]
        return -float(err_sq(v)[0] - f1_val * x_sq(v)[0])

    box_bounds = list(zip(lo, hi, strict=True))
    for idx in order:
        res = minimize(neg_excess, pts[idx], method="L-BFGS-B", bounds=box_bounds)
        if -res.fun > best_val:
            best_val, best_pt = float(-res.fun), np.clip(res.x, lo, hi)
    if len(order):
        method += f", f0 polished by L-BFGS-B from the {len(order)} worst samples"
    worst = {**{nm: float(v) for nm, v in zip(free, best_pt, strict=True)}, **fixed}
    grow = 1.0 + safety_margin
    return ErrorBound(
        label=label,
        f0=max(best_val, 0.0) * grow,
        f1=f1_val * grow,
        method=method,
        samples=samples,
        worst_point=worst,
        worst_excess=best_val,
        safety_margin=safety_margin,
    )


@dataclass(frozen=True)
class TSErrorBounds:
    """Per-local-model bounds (eq. 3.3) and their sums f0 = sum f0^i, f1 = sum f1^i (eq. 3.15),
    plus a direct bound on the integrated error eta = rhs - A(z) x - B(z) u (tighter). For
    models with outputs also the output errors h~^i = h - C^i x (eq. 4.9), their sums
    delta0, delta1 (eq. 4.13) and the integrated delta = h - C(z) x."""

    local: tuple[ErrorBound, ...]
    f0: float
    f1: float
    integrated: ErrorBound
    output_local: tuple[ErrorBound, ...] = ()
    delta0: float = 0.0
    delta1: float = 0.0
    output_integrated: ErrorBound | None = None

    def to_json(self) -> dict:
        """The bounds as a JSON-ready dict (output-error entries only for models with outputs)."""
        out = {
            "local": [b.to_json() for b in self.local],
            "f0": self.f0,
            "f1": self.f1,
            "integrated": self.integrated.to_json(),
        }
        if self.output_integrated is not None:
            out.update({
                "output_local": [b.to_json() for b in self.output_local],
                "delta0": self.delta0,
                "delta1": self.delta1,
                "output_integrated": self.output_integrated.to_json(),
            })
        return out


def ts_error_bounds(
    ts: TSModel,
    region: Region,
    samples: int = 20000,
    seed: int = 0,
    safety_margin: float = 0.0,
) -> TSErrorBounds:
    """Sector bounds for every local modelling error f~^i and for the integrated eta (d = 0);
    for a model with outputs also for h~^i = h - C^i x and the integrated delta."""
    kw = {"samples": samples, "seed": seed, "safety_margin": safety_margin}
    locals_ = tuple(
        error_bound(ts.model, e, region, label=f"f~^{lm.name}", **kw)
        for lm, e in zip(ts.local_models, ts.local_error_exprs(), strict=True)
    )
    m = ts.model
    eta = sp.Matrix(m.rhs.xreplace({s: 0 for s in m.disturbances})) - sp.Matrix(
        ts.rhs().xreplace({s: 0 for s in m.disturbances})
    )
    integrated = error_bound(m, eta, region, label="eta", **kw)
    out_local: tuple[ErrorBound, ...] = ()
    out_int = None
    if m.n_outputs:
        out_local = tuple(
            error_bound(m, sp.Matrix(m.h) - sp.Matrix(lm.C) * m.x, region,
                        label=f"h~^{lm.name}", **kw)
            for lm in ts.local_models
        )
        out_int = error_bound(m, sp.Matrix(m.h) - sp.Matrix(ts.C) * m.x, region,
                              label="delta", **kw)
    return TSErrorBounds(
        local=locals_,
        f0=float(sum(b.f0 for b in locals_)),
        f1=float(sum(b.f1 for b in locals_)),
        integrated=integrated,
        output_local=out_local,
        delta0=float(sum(b.f0 for b in out_local)),
        delta1=float(sum(b.f1 for b in out_local)),
        output_integrated=out_int,
    )


# ---------------------------------------------------------------------------------------------
# the thesis' T-S models (sections 3.5 and 4.5)
# ---------------------------------------------------------------------------------------------
#: Operating points (p, q, w) read off the local matrices of section 3.5: the Jacobian of eq. 2.1
#: is [[0, w, q], [-w, 0, -p], [0, 0, 0]], so A^i gives w = A[0,1], q = A[0,2], p = -A[1,2].
THESIS_3_5_OPERATING_POINTS: dict[str, dict[str, float]] = {
    "1": {"p": 2.0, "q": 1.0, "w": 1.0},
    "2": {"p": 1.0, "q": 0.5, "w": 1.0},
    "3": {"p": 0.5, "q": 0.8, "w": 2.0},
    "4": {"p": 3.5, "q": 1.2, "w": 5.3},
}
#: Operating points read off the six local matrices of section 4.5 (same reading).
THESIS_4_5_OPERATING_POINTS: dict[str, dict[str, float]] = {
    "1": {"p": 2.0, "q": 2.5, "w": 3.0},
    "2": {"p": 1.0, "q": 0.5, "w": 1.0},
    "3": {"p": 0.5, "q": 0.8, "w": 2.0},
    "4": {"p": 4.5, "q": 5.2, "w": 1.3},
    "5": {"p": 4.0, "q": 2.0, "w": 3.0},
    "6": {"p": -0.3, "q": -0.2, "w": 1.0},
}
#: Half-width of the premise range [-R, R] (covers every operating point above; the thesis'
#: Fig. 3.2 gives no numbers). Beyond the range the N and P shoulders stay at 1.
THESIS_PREMISE_RANGE = 6.0
#: Section 3.5 rule -> local model (1-based names), rules over (p, q, w) in N/Z/P, p slowest.
#: The thesis gives none; this table is the output of assign_rules_by_jacobian_fit for the
#: partitions of thesis_3_5_fuzzy_model (a test recomputes it).
THESIS_3_5_MAPPING: tuple[str, ...] = (
    "2", "2", "3", "2", "3", "3", "2", "3", "3",
    "2", "2", "4", "2", "2", "4", "1", "1", "4",
    "1", "1", "4", "1", "1", "4", "1", "1", "4",
)
#: Section 4.5 rule -> local model, rules over (q, w) in N/Z/P, q slowest (same provenance).
THESIS_4_5_MAPPING: tuple[str, ...] = ("6", "6", "3", "2", "6", "5", "4", "4", "1")


def thesis_partitions(variables: Sequence[str]) -> tuple[Partition, ...]:
    """Triangular N/Z/P partitions (Fig. 3.2) on [-6, 6] for each variable."""
    r = THESIS_PREMISE_RANGE
    return tuple(nzp_partition(v, -r, r, shape="triangular") for v in variables)


def _thesis_model(model_name: str, variables, points, mapping, description) -> TSModel:
    from modelgen.model.catalog import get_model

    model = get_model(model_name)
    parts = thesis_partitions(variables)
    names = list(points)
    seq = [names.index(m) for m in mapping]
    return jacobian_ts_model(model, parts, points, seq, description=description)


@lru_cache(maxsize=1)
def thesis_3_5_fuzzy_model() -> TSModel:
    """The section 3.5 T-S model of eq. 2.1: 27 rules over the signs of p, q, w (N/Z/P,
    triangular on [-6, 6]) and four Jacobian local models A^1..A^4 with B^i = B (eq. 3.28).

    Rule base: ``.rule_base`` (``.mapping_table()`` lists it), partitions
    ``.rule_base.partitions``, local models ``.local_models``; blended ``.A``, ``.B``, weights
    ``.alpha_exprs``. Used by the verifier's "thesis-3.5" scenario. Cached: the same immutable
    object is returned on every call.
    """
    return _thesis_model(
        "auv_body_3dof", ("p", "q", "w"), THESIS_3_5_OPERATING_POINTS, THESIS_3_5_MAPPING,
        "thesis section 3.5: 27 rules, 4 local models",
    )


@lru_cache(maxsize=1)
def thesis_4_5_fuzzy_model() -> TSModel:
    """The section 4.5 T-S model of eq. 2.3: 9 rules over the signs of the measured q, w
    (N/Z/P, triangular on [-6, 6]) and six Jacobian local models with B^i = B, C^i = C (eq. 4.31).
    """
    return _thesis_model(
        "auv_body_3dof_output", ("q", "w"), THESIS_4_5_OPERATING_POINTS, THESIS_4_5_MAPPING,
        "thesis section 4.5: 9 rules, 6 local models",
    )
