"""Rule bases: product grids of partitions, rule -> local-model mappings, product inference."""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import sympy as sp

from modelgen.analysis.fuzzy.membership import ArrayLike
from modelgen.analysis.fuzzy.partition import Partition
from modelgen.analysis.linearize import LocalModel
from modelgen.errors import ModelgenError
from modelgen.model.model import Model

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
        return self.firing_from({p.variable: p.exprs(symbols[p.variable])
                                 for p in self.partitions})  # fmt: skip

    def firing_from(self, memberships: Mapping[str, Sequence[sp.Expr]]) -> list[sp.Expr]:
        """Firing strengths from given membership values (one per set label, by premise
        variable): a caller may pass symbols it defines once, e.g. generated intermediates."""
        mus = [memberships[p.variable] for p in self.partitions]
        return [
            sp.Mul(
                *(
                    mus[j][p.index(lab)]
                    for j, (p, lab) in enumerate(zip(self.partitions, rule, strict=True))
                )
            )
            for rule in self.rules
        ]

    def alpha_exprs(self, symbols: Mapping[str, sp.Expr]) -> list[sp.Expr]:
        """Normalised local-model weights alpha_i(z) as SymPy expressions (centre average)."""
        return self.alpha_from(self.firing_exprs(symbols))

    def alpha_from(self, w: Sequence[sp.Expr]) -> list[sp.Expr]:
        """Normalised local-model weights from the firing strengths ``w`` (centre average)."""
        total = sp.Add(*w)
        grouped = [
            sp.Add(*(w[k] for k in range(self.n_rules) if self.mapping[k] == i))
            for i in range(self.n_local)
        ]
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

    base = RuleBase(
        tuple(partitions),
        tuple([0] * int(np.prod([p.size for p in partitions]))),
        tuple(lm.name for lm in local_models),
    )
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
