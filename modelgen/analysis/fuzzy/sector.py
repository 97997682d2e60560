"""Sector-nonlinearity T-S models (Tanaka & Wang 2001): exact on a bounded box region."""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import sympy as sp

from modelgen.analysis.fuzzy.box import Region, box_extrema, check_region
from modelgen.analysis.fuzzy.ts_model import default_state_matrix
from modelgen.errors import ModelgenError
from modelgen.model.model import Model


def _vanishes_on_box(
    expr: sp.MatrixBase,
    reference: sp.MatrixBase,
    states: Sequence[sp.Symbol],
    box: Mapping[str, tuple[float, float]],
    samples: int,
    seed: int,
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
    # one state after the other (not Box.samples' row order): the draws of takagi_sugeno.py
    pts = [rng.uniform(*box[s.name], n) for s in states]
    vals = np.array([np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in fn(*pts)])
    res, ref = vals[: len(expr)], vals[len(expr) :]
    if not np.all(np.isfinite(vals)):
        return False
    return bool(np.max(np.abs(res)) <= 1e-12 * (1.0 + np.max(np.abs(ref))))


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
    box = check_region(model, region, state_names)
    f0 = sp.ImmutableMatrix(model.f.xreplace({s: 0 for s in model.states}))
    a_x = _checked_state_matrix(model, f0, state_matrix, box, samples, seed)
    terms = _nonlinear_terms(a_x, model.G)
    bounds = []
    for j, t in enumerate(terms):
        fn = sp.lambdify(list(model.states), t, "numpy")
        lo, hi = box_extrema(fn, state_names, box, samples, seed + j)
        pad = 1e-9 * max(1.0, abs(lo), abs(hi))
        bounds.append((lo - pad, hi + pad))
    vertices = tuple(itertools.product((0, 1), repeat=len(terms)))
    a_rules = _vertex_matrices(a_x, terms, bounds, vertices)
    b_rules = _vertex_matrices(model.G, terms, bounds, vertices)
    return SectorTSModel(
        model=model,
        region=box,
        terms=tuple(terms),
        bounds=tuple(bounds),
        vertices=vertices,
        A_rules=a_rules,
        B_rules=b_rules,
        offset=f0,
        state_matrix=a_x,
    )


def _checked_state_matrix(
    model: Model,
    f0: sp.MatrixBase,
    state_matrix: sp.MatrixBase | None,
    box: Mapping[str, tuple[float, float]],
    samples: int,
    seed: int,
) -> sp.ImmutableMatrix:
    """``state_matrix`` (default: :func:`default_state_matrix`) once checked to factor f."""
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
    return a_x


def _nonlinear_terms(*matrices: sp.MatrixBase) -> list[sp.Expr]:
    """The distinct non-constant entries of ``matrices`` up to a numeric factor.

    One membership pair per distinct term: 2 w and -w share the term w, so scaled copies of a
    nonlinearity do not double the rule count. More than 10 terms is a ModelgenError.
    """
    terms: list[sp.Expr] = []
    for mat in matrices:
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
    return terms


def _vertex_matrices(
    mat: sp.MatrixBase,
    terms: Sequence[sp.Expr],
    bounds: Sequence[tuple[float, float]],
    vertices: Sequence[tuple[int, ...]],
) -> tuple[sp.ImmutableMatrix, ...]:
    """``mat`` with every term at its upper (vertex entry 0) or lower (1) bound, per vertex."""
    placeholders = [sp.Dummy(f"z{j}") for j in range(len(terms))]

    def rep(e: sp.Expr) -> sp.Expr:
        if not e.free_symbols:
            return e
        c, t = sp.expand(e).as_coeff_Mul()
        if t in terms:
            return c * placeholders[terms.index(t)]
        return -c * placeholders[terms.index(-t)]

    with_ph = sp.Matrix(mat).applyfunc(rep)
    out = []
    for v in vertices:
        subs = {
            placeholders[j]: sp.Float(bounds[j][1] if s == 0 else bounds[j][0])
            for j, s in enumerate(v)
        }
        out.append(sp.ImmutableMatrix(with_ph.xreplace(subs)))
    return tuple(out)
