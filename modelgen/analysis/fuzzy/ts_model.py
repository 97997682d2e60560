"""T-S models: rule base, local models, weights alpha_i(z), blended A(z), B(z), C(z) (eq. 3.5)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import sympy as sp

from modelgen.analysis.fuzzy.membership import ArrayLike
from modelgen.analysis.fuzzy.partition import Partition
from modelgen.analysis.fuzzy.rules import (
    Rule,
    RuleBase,
    assign_rules_by_jacobian_fit,
    product_rule_base,
)
from modelgen.analysis.linearize import LocalModel, linearize, operating_point
from modelgen.errors import ModelgenError
from modelgen.model.model import Model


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
                    out[r, c] = sp.Add(
                        *(a * e for a, e in zip(self.alpha_exprs, entries, strict=True) if e != 0)
                    )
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
        return {
            k: np.tensordot(np.moveaxis(al, 0, -1), loc[k], axes=(-1, 0))
            for k in ("A", "B", "C", "E", "offset")
        }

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
