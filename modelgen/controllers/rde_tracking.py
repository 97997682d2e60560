"""The chapter 3 controller: T-S fuzzy tracking with a Riccati differential equation (Theorem 2).

Symbols (thesis eqs. 3.5, 3.10-3.12, 3.17-3.19, 3.27):

* the T-S model x' = A(x) x + B(x) u with A(x) = sum_i alpha_i(x) A^i, B(x) likewise (the
  blending comes from :class:`modelgen.analysis.takagi_sugeno.TSModel`, never rebuilt here);
* B+ = (B^T B)^-1 B^T, B_perp = I - B B+ (eq. 3.12);
* S1 = B_perp [(B_perp)^T B_perp]^-1 (B_perp)^T (eq. 3.18). As printed the inverse does not exist
  (B_perp is a singular projector). With the Moore-Penrose pseudo-inverse, and B_perp symmetric
  and idempotent, (B_perp^T B_perp)^+ = B_perp, so S1 = B_perp: the orthogonal projector onto
  the complement of Im B (docs/errata.md);
* Abar1 = A + (alpha/2) I, R1 = 3 (A L1 A^T + S1 L4 S1^T + L2 + L3), Q1 = 2 lmax(L2^-1) f1 I;
* the internal state P (symmetric, stored packed upper triangle, n(n+1)/2 values);
* K = 2 B+ R1 P (eq. 3.19), v = B+ s(x_ref) (eq. 3.11), u = -K (x - x_ref) + v.

Two modes of the P dynamics:

``as-printed``
    eq. 3.27 exactly, dP/dt = P R1 P - P Abar1 - Abar1^T P - Q1, integrated forward from
    P(0) = p0_factor * P2 where P2 solves the ARE of eq. 3.26 (A2^T P2 + P2 A2 - P2 R2 P2 + Q2 = 0,
    stabilising solution), so P(0) > P2 as Lemma 4 asks. Eq. 3.17 is a *backward* Riccati
    equation (its natural direction is from a terminal condition); integrated forward its
    quadratic term P R1 P > 0 drives large P to a finite escape time, and for small P the
    constant -Q1 drives it out of the positive definite cone. Both are monitored and reported.

``forward-flow`` (modelgen's well-posed mode)
    dP/dt = P Abar1 + Abar1^T P - P R1 P + Q1, the sign-flipped (time-reversed) equation, from
    the same P(0). Why it is well posed: with bounded Abar1(t), R1(t) >= r I > 0 and Q1 = q I > 0,
    (i) the positive definite cone is forward invariant: if v^T P v = 0 with P >= 0 then
    v^T P' v = v^T Q1 v > 0; (ii) P stays bounded: for the unit eigenvector v of lmax(P),
    d lmax/dt <= 2 a lmax - r lmax^2 + q with a = sup ||sym(Abar1)||, so
    lmax(P(t)) <= max(lmax(P(0)), (a + sqrt(a^2 + r q)) / r) for all t >= 0 (no finite escape);
    (iii) with frozen coefficients it converges to the stabilising solution of the ARE
    Abar1^T P + P Abar1 - P R1 P + Q1 = 0 (the Riccati flow), so P(t) tracks the pointwise ARE
    solution along the trajectory. :meth:`RDETrackingController.forward_flow_bound` returns the
    bound of (ii) for the monitor.

The constants the thesis leaves open are chosen by documented rules (:func:`design_constants`):

* alpha: Theorem 2 asks |min_t lambda_min(A(t))| > alpha. The local A^i of section 3.5 have
  purely imaginary and zero eigenvalues, so read literally no alpha > 0 exists; modelgen reads
  lambda_min as that of the symmetric part and takes alpha = 0.5 min_i |lambda_min(sym A^i)|
  (half the smallest vertex value, so the inequality holds with margin at every vertex);
* f1: the sector bound of eq. 3.15 for the integrated modelling error eta(x) = f(x) - A(x) x
  over the box of the T-S partitions' ranges, from the analysis layer's ``error_bound``
  (the integrated bound is the one assumption A4 states; eq. 3.15's sum of per-model bounds is
  looser and is reported beside it);
* P(0) = p0_factor * P2 (default 2 P2).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import sympy as sp

from modelgen.analysis.riccati import pack, riccati_rhs, unpack
from modelgen.controllers.base import (
    GAIN_ROLE,
    ArgSpec,
    CaseCheck,
    CaseRun,
    Controller,
    DesignContext,
    FunctionSpec,
    Signal,
    StateBlock,
)
from modelgen.controllers.registry import register_kind
from modelgen.controllers.schema import Choice, Number, Vector, WordOrNumber
from modelgen.controllers.tracking import reference_symbols, tracking_signals, weights_function
from modelgen.errors import ModelgenError

__all__ = [
    "CONSTANT_NAMES",
    "MODES",
    "RDEDesign",
    "RDETrackingController",
    "design_constants",
    "are_solution",
    "sector_f1",
]

MODES = ("as-printed", "forward-flow")


def are_solution(A2: np.ndarray, Q2: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """The stabilising solution P2 of A2^T P2 + P2 A2 - P2 R2 P2 + Q2 = 0 (eq. 3.26)."""
    from scipy.linalg import solve_continuous_are

    n = A2.shape[0]
    # scipy: A^T X + X A - X B R^-1 B^T X + Q = 0  with B = I, R = R2^-1.
    try:
        P2 = solve_continuous_are(A2, np.eye(n), Q2, np.linalg.inv(R2))
    except (np.linalg.LinAlgError, ValueError) as err:
        raise ModelgenError(f"the ARE of eq. 3.26 has no stabilising solution: {err}") from None
    return 0.5 * (P2 + P2.T)


def sector_f1(ts_model, samples: int = 20000, seed: int = 0,
              region: dict[str, tuple[float, float]] | None = None) -> dict[str, Any]:
    """Sector bound ||eta||^2 <= f0 + f1 ||x||^2 (eq. 3.15) for the integrated modelling error.

    eta(x, u) = f(x) + g(x) u - A(x) x - B(x) u (disturbances 0) over the box of the T-S
    partitions' ranges (or ``region``, a box per state), computed by
    :func:`modelgen.analysis.takagi_sugeno.error_bound` (sampling, an LP for f1, local polishing
    of f0). Returns {"f0", "f1", "method", "samples", "worst_point", "box"}.
    """
    from modelgen.analysis.takagi_sugeno import error_bound

    m = ts_model.model
    if region is None:
        region = {p.variable: (float(p.lo), float(p.hi)) for p in ts_model.rule_base.partitions}
    missing = [s.name for s in m.states if s.name not in region]
    if missing:
        raise ModelgenError("sector_f1: the T-S partitions do not bound the states "
                            + ", ".join(missing) + "; give f1 explicitly")
    zero_d = {s: 0 for s in m.disturbances}
    eta = sp.Matrix(m.rhs.xreplace(zero_d)) - sp.Matrix(ts_model.rhs().xreplace(zero_d))
    # The u-terms of eta are (g(x) - sum_i alpha_i B^i) u; error_bound holds u at 0, which is
    # exact when every B^i equals g (section 3.5) because the alpha_i sum to one.
    eta = eta.xreplace({s: 0 for s in m.inputs})
    bound = error_bound(m, eta, region, label="eta", samples=samples, seed=seed)
    return {
        "f0": float(bound.f0),
        "f1": float(bound.f1),
        "method": "integrated eta = f(x) - A(x) x on the partitions' box, "
                  "modelgen.analysis.takagi_sugeno.error_bound: " + bound.method,
        "samples": int(bound.samples),
        "worst_point": dict(bound.worst_point),
        "box": {k: list(v) for k, v in region.items()},
    }


@dataclass(frozen=True)
class RDEDesign:
    """The constants of Theorem 2 / Lemma 4 and how each was chosen."""

    alpha: float
    alpha_rule: str
    f0: float
    f1: float
    f1_rule: str
    lambdas: tuple[float, float, float, float]
    A2: np.ndarray
    Q2: np.ndarray
    R2: np.ndarray
    P2: np.ndarray
    P0: np.ndarray
    p0_rule: str
    notes: tuple[str, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary of the constants and their rules."""
        return {
            "alpha": self.alpha,
            "alpha_rule": self.alpha_rule,
            "f0": self.f0,
            "f1": self.f1,
            "f1_rule": self.f1_rule,
            "lambda": list(self.lambdas),
            "A2": self.A2.tolist(),
            "Q2": self.Q2.tolist(),
            "R2": self.R2.tolist(),
            "P2": self.P2.tolist(),
            "P0": self.P0.tolist(),
            "p0_rule": self.p0_rule,
            "notes": list(self.notes),
            **self.extra,
        }


def design_constants(
    ts_model,
    A2: Sequence[float],
    Q2: Sequence[float],
    R2: Sequence[float],
    lambdas: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
    alpha: float | str = "rule",
    f1: float | str = "rule",
    p0_factor: float = 2.0,
) -> RDEDesign:
    """Choose alpha, f1 and P(0) by the rules of the module docstring (or take given numbers).

    ``A2``, ``Q2``, ``R2`` are the diagonals of the constant matrices of eq. 3.26.
    """
    loc = ts_model.numeric_locals()["A"]
    alpha_v, alpha_rule, notes, extra = alpha_by_rule(loc, alpha, "Theorem 2")
    if f1 == "rule":
        bound = sector_f1(ts_model)
        f0_v, f1_v, f1_rule = bound["f0"], bound["f1"], bound["method"]
        extra["f1_worst_point"] = bound["worst_point"]
        extra["f1_box"] = bound["box"]
    else:
        f0_v, f1_v, f1_rule = 0.0, float(f1), "given"
    n = loc.shape[1]
    A2m, Q2m, R2m = (np.diag(np.asarray(v, dtype=float)) for v in (A2, Q2, R2))
    for label, M in (("A2", A2m), ("Q2", Q2m), ("R2", R2m)):
        if M.shape != (n, n):
            raise ModelgenError(f"[rde] {label}: expected {n} diagonal entries")
    P2 = are_solution(A2m, Q2m, R2m)
    if p0_factor <= 1:
        raise ModelgenError(f"p0_factor must exceed 1 so that P(0) > P2 (Lemma 4), got {p0_factor}")
    P0 = p0_factor * P2
    frequency = A2m.T @ np.linalg.inv(R2m) @ A2m - Q2m  # eq. 3.25
    extra["frequency_condition_3_25_min_eig"] = float(np.linalg.eigvalsh(frequency).min())
    return RDEDesign(
        alpha_v, alpha_rule, f0_v, f1_v, f1_rule, tuple(float(v) for v in lambdas), A2m, Q2m,
        R2m, P2, P0, f"P(0) = {p0_factor:g} * P2 (P2: stabilising solution of eq. 3.26)",
        tuple(notes), extra,
    )


def alpha_by_rule(
    local_A: np.ndarray, alpha: float | str, theorem: str
) -> tuple[float, str, list[str], dict[str, Any]]:
    """alpha of Theorems 2 and 7 (|min_t lambda_min(A(t))| > alpha): given, or by the rule
    alpha = 0.5 min_i |lambda_min(sym A^i)| (module docstring); with the notes and the
    vertex values it was read from."""
    notes = []
    lam_min = [float(np.linalg.eigvalsh(0.5 * (a + a.T)).min()) for a in local_A]
    eig_re = [float(np.linalg.eigvals(a).real.min()) for a in local_A]
    if alpha == "rule":
        alpha_v = 0.5 * min(abs(v) for v in lam_min)
        rule = "alpha = 0.5 * min_i |lambda_min(sym A^i)|"
        if max(abs(v) for v in eig_re) < 1e-12:
            notes.append(f"every A^i has eigenvalues with zero real part: {theorem}'s condition "
                         "|min lambda_min(A(t))| > alpha read on eigenvalues admits no alpha > 0; "
                         "read on the symmetric part instead")
    else:
        alpha_v, rule = float(alpha), "given"
    if alpha_v <= 0:
        raise ModelgenError(f"alpha must be positive, got {alpha_v}")
    return alpha_v, rule, notes, {"lambda_min_sym_A": lam_min, "min_real_eig_A": eig_re}


def _symmetric_from_upper(M: sp.MatrixBase) -> sp.ImmutableMatrix:
    """The symmetric matrix built from M's upper triangle (expanded), exactly symmetric."""
    M = sp.Matrix(M)
    n = M.rows
    up = {(i, j): sp.expand(M[i, j]) for i in range(n) for j in range(i, n)}
    return sp.ImmutableMatrix(n, n, lambda i, j: up[(min(i, j), max(i, j))])


#: The design constants a generated RDE controller takes at run time, in the order of its ``c``
#: argument: alpha of eq. 3.18, Lambda_i = lambda_i I (i = 1..4) and f1 of eq. 3.15.
CONSTANT_NAMES = ("alpha", "lambda_1", "lambda_2", "lambda_3", "lambda_4", "f1")


#: The fields of an ``rde_tracking`` case (``[[case]]`` table of a scenario).
CASE_FIELDS = {
    "mode": Choice(required=True, choices=MODES,
                   doc="as-printed (eq. 3.27) or forward-flow (modelgen's well-posed mode)"),
    "lambda": Vector(default=[1.0, 1.0, 1.0, 1.0], length=4, doc="Lambda_i = lambda_i I"),
    "A2": Vector(required=True, doc="diagonal of A2 (eq. 3.26)"),
    "Q2": Vector(required=True, doc="diagonal of Q2 (eq. 3.26)"),
    "R2": Vector(required=True, doc="diagonal of R2 (eq. 3.26)"),
    "alpha": WordOrNumber(default="rule", doc="alpha of Theorem 2, or 'rule'"),
    "f1": WordOrNumber(default="rule", doc="sector bound of eq. 3.15, or 'rule'"),
    "p0_factor": Number(default=2.0, positive=True, doc="P(0) = p0_factor * P2 (Lemma 4)"),
    "final_error_tol": Number(positive=True, doc="forward-flow: pass when ||Delta(T)|| <= "
                                                  "final_error_tol * ||Delta(0)||"),
}


@register_kind
class RDETrackingController(Controller):
    """Theorem 2's controller on a T-S model, symbolic, in one of :data:`MODES`; the scenario
    case kind ``rde_tracking``.

    ``reference_states`` / ``reference_rhs`` define the reference model x_ref' = s(x_ref)
    (eq. 3.8). Everything is a SymPy expression over the plant state x (the model's state
    symbols), x_ref and the packed P.

    Two forms of every expression: the *parametric* one (``*_c`` attributes), in which the
    design constants of :data:`CONSTANT_NAMES` are symbols (the vector :attr:`c`) and the
    feed-forward uses the reference derivative as a symbol vector :attr:`xrdot`; and the
    *numeric* one (``Abar``, ``R1``, ``Q1``, ``dP_packed``, ``K``, ``v``, ``u``), with the
    constants of ``design`` and xrdot = s(x_ref) substituted. The Controller protocol hands the
    parametric form to code generation (signals x, xr, xrdot; state block P; parameter c;
    extra functions ``alpha`` and ``gain``), so the generated controller needs no design
    numbers at generation time. ``design`` and ``reference_rhs`` may be None when only the
    structure is needed.
    """

    kind = "rde_tracking"
    fields = CASE_FIELDS
    structural = ("mode",)
    needs_fuzzy_model = True

    def __init__(
        self,
        ts_model,
        design: RDEDesign | None,
        reference_states: Sequence[sp.Symbol] | None = None,
        reference_rhs: Sequence[sp.Expr] | None = None,
        mode: str = "forward-flow",
        name: str | None = None,
        final_error_tol: float | None = None,
    ) -> None:
        if mode not in MODES:
            raise ModelgenError(f"unknown RDE mode {mode!r} (known: {', '.join(MODES)})")
        self.ts = ts_model
        self.design = design
        self.mode = mode
        self.final_error_tol = final_error_tol
        self.model = ts_model.model
        self.name = name or ("rde_as_printed" if mode == "as-printed" else "rde_stable")
        self.description = f"RDE tracking controller (Theorem 2), {mode}"
        self.x = sp.ImmutableMatrix(self.model.states)
        n = self.model.n_states
        self.xr, self.xrdot = reference_symbols(self.model.states, reference_states)
        if self.xr.rows != n:
            raise ModelgenError(f"the reference model needs {n} states")
        self.s: sp.ImmutableMatrix | None = None
        if reference_rhs is not None:
            self.s = sp.ImmutableMatrix(list(reference_rhs))
            if self.s.rows != n:
                raise ModelgenError(f"the reference model needs {n} right-hand sides")
            stray = self.s.free_symbols - set(self.xr)
            if stray:
                raise ModelgenError("reference rhs uses unknown symbols: "
                                    + ", ".join(sorted(s.name for s in stray)))
        self.n, self.m = n, self.model.n_inputs
        self.P = sp.ImmutableMatrix(n, n, lambda i, j: sp.Symbol(
            f"P_{min(i, j)}_{max(i, j)}", real=True))
        self.c = sp.ImmutableMatrix([sp.Symbol(nm, real=True) for nm in CONSTANT_NAMES])
        self.initial_points: tuple[np.ndarray | None, np.ndarray | None] = (None, None)

    @classmethod
    def from_case(cls, name: str, fields: dict[str, Any], context: DesignContext,
                  design: bool = True) -> RDETrackingController:
        """The controller of an ``rde_tracking`` case; the design constants are shared by
        every RDE case of a scenario with the same design fields (computed once)."""
        ts = context.ts_model
        constants = None
        if design:
            keys = ("lambda", "A2", "Q2", "R2", "alpha", "f1", "p0_factor")
            key = ("rde_design", *(repr(fields[k]) for k in keys))
            context.say(f"{name}: RDE design constants")
            constants = context.cached(key, lambda: design_constants(
                ts, fields["A2"], fields["Q2"], fields["R2"], fields["lambda"], fields["alpha"],
                fields["f1"], fields["p0_factor"]))
        ctrl = cls(ts, constants, context.reference_states, context.reference_rhs,
                   mode=fields["mode"], name=name, final_error_tol=fields["final_error_tol"])
        ctrl.initial_points = (context.x0, context.xr0)
        return ctrl

    # ------------------------------------------------------------------ symbolic pieces
    @cached_property
    def alpha_symbols(self) -> tuple[sp.Symbol, ...]:
        """One intermediate symbol per local-model weight alpha_i (defined by alpha_exprs)."""
        return tuple(sp.Symbol(f"alpha_{lm.name}", real=True) for lm in self.ts.local_models)

    @property
    def intermediates(self) -> tuple[tuple[sp.Symbol, sp.Expr], ...]:
        """(alpha_i symbol, alpha_i(x)) pairs: every expression below uses the symbols."""
        return tuple(zip(self.alpha_symbols, self.alpha_exprs, strict=True))

    @cached_property
    def A(self) -> sp.ImmutableMatrix:
        """Blended A(x) = sum_i alpha_i A^i (eq. 3.5), in the alpha_i intermediate symbols."""
        loc = self.ts.numeric_locals()["A"]
        out = sp.zeros(self.n, self.n)
        for a, Ai in zip(self.alpha_symbols, loc, strict=True):
            out += a * sp.Matrix(Ai.tolist()).applyfunc(sp.nsimplify)
        return sp.ImmutableMatrix(out)

    @cached_property
    def B(self) -> sp.ImmutableMatrix:
        """Blended B(x) (eq. 3.5); when every local B^i is the same matrix, that matrix (the
        alpha_i sum to one), so B+ and B_perp stay constant and small."""
        mats = [sp.ImmutableMatrix(lm.B) for lm in self.ts.local_models]
        if all(M == mats[0] for M in mats):
            return sp.ImmutableMatrix(mats[0].applyfunc(sp.nsimplify))
        loc = self.ts.numeric_locals()["B"]
        out = sp.zeros(self.n, self.m)
        for a, Bi in zip(self.alpha_symbols, loc, strict=True):
            out += a * sp.Matrix(Bi.tolist()).applyfunc(sp.nsimplify)
        return sp.ImmutableMatrix(out)

    @cached_property
    def decomposition(self):
        """B+, B_perp and the projectors of B(x) from the analysis layer (eqs. 3.12, 3.18)."""
        from modelgen.analysis.decomposition import orthogonal_decomposition

        return orthogonal_decomposition(self.B, "B(x)")

    @cached_property
    def B_plus(self) -> sp.ImmutableMatrix:
        """B+ = (B^T B)^-1 B^T (eq. 3.12); a singular B^T B is a ModelgenError."""
        return self.decomposition.B_plus

    @cached_property
    def B_perp(self) -> sp.ImmutableMatrix:
        """B_perp = I - B B+ (eq. 3.12): the projector onto the complement of Im B."""
        return self.decomposition.B_perp

    @cached_property
    def S1(self) -> sp.ImmutableMatrix:
        """S1 of eq. 3.18 with the pseudo-inverse: equals B_perp (errata E7)."""
        return self.decomposition.S_perp

    # -- parametric form (constants c and the reference derivative xrdot are symbols)
    @cached_property
    def Abar_c(self) -> sp.ImmutableMatrix:
        """Abar1 = A + alpha/2 I (eq. 3.18), alpha a symbol of :attr:`c`."""
        return sp.ImmutableMatrix(sp.Matrix(self.A) + self.c[0] / 2 * sp.eye(self.n))

    @cached_property
    def R1_c(self) -> sp.ImmutableMatrix:
        """R1 = 3 (A L1 A^T + S1 L4 S1^T + L2 + L3) (eq. 3.18), Lambda_i = lambda_i I symbols."""
        l1, l2, l3, l4 = self.c[1:5]
        A, S1 = sp.Matrix(self.A), sp.Matrix(self.S1)
        R = 3 * (l1 * A * A.T + l4 * S1 * S1.T + (l2 + l3) * sp.eye(self.n))
        return _symmetric_from_upper(R)

    @cached_property
    def Q1_c(self) -> sp.ImmutableMatrix:
        """Q1 = 2 lambda_max(Lambda_2^-1) f1 I = (2 f1 / lambda_2) I (eq. 3.18)."""
        return sp.ImmutableMatrix(2 * self.c[5] / self.c[2] * sp.eye(self.n))

    @cached_property
    def dP_c(self) -> sp.ImmutableMatrix:
        """The packed right-hand side of the P dynamics (mode-dependent, see module doc)."""
        return riccati_rhs(self.P, self.Abar_c, self.R1_c, self.Q1_c,
                           forward=self.mode != "as-printed")

    @cached_property
    def K_c(self) -> sp.ImmutableMatrix:
        """K(x, P) = 2 B+ R1 P (eq. 3.19), m x n."""
        return sp.ImmutableMatrix(2 * sp.Matrix(self.B_plus) * sp.Matrix(self.R1_c) *
                                  sp.Matrix(self.P))

    @cached_property
    def u_c(self) -> sp.ImmutableMatrix:
        """u = -K (x - x_ref) + B+ xrdot (eqs. 3.11, 3.19), xrdot = s(x_ref) given as input."""
        delta = sp.Matrix(self.x) - sp.Matrix(self.xr)
        return sp.ImmutableMatrix(-sp.Matrix(self.K_c) * delta
                                  + sp.Matrix(self.B_plus) * sp.Matrix(self.xrdot))

    # -- numeric form (the design's constants, xrdot = s(x_ref))
    def constant_values(self) -> np.ndarray:
        """The run-time design constants :data:`CONSTANT_NAMES` of ``design``, in order."""
        d = self._need_design()
        return np.array([d.alpha, *d.lambdas, d.f1], dtype=float)

    def _need_design(self) -> RDEDesign:
        if self.design is None:
            raise ModelgenError(f"controller {self.name}: no design constants given")
        return self.design

    def _numeric(self, M: sp.MatrixBase) -> sp.ImmutableMatrix:
        values = dict(zip(self.c, (sp.Float(v) for v in self.constant_values()), strict=True))
        if self.s is not None:
            values.update(zip(self.xrdot, self.s, strict=True))
        return sp.ImmutableMatrix(sp.Matrix(M).xreplace(values))

    @cached_property
    def Abar(self) -> sp.ImmutableMatrix:
        """Abar1 with the design's alpha."""
        return self._numeric(self.Abar_c)

    @cached_property
    def R1(self) -> sp.ImmutableMatrix:
        """R1 with the design's Lambda_i."""
        return self._numeric(self.R1_c)

    @cached_property
    def Q1(self) -> sp.ImmutableMatrix:
        """Q1 with the design's f1 and lambda_2."""
        return self._numeric(self.Q1_c)

    @cached_property
    def dP_packed(self) -> sp.ImmutableMatrix:
        """The packed P dynamics with the design's constants."""
        return self._numeric(self.dP_c)

    @cached_property
    def K(self) -> sp.ImmutableMatrix:
        """K(x, P) = 2 B+ R1 P with the design's constants."""
        return self._numeric(self.K_c)

    @cached_property
    def v(self) -> sp.ImmutableMatrix:
        """Feed-forward v = B+ s(x_ref) (eq. 3.11)."""
        if self.s is None:
            raise ModelgenError(f"controller {self.name}: no reference model given")
        return sp.ImmutableMatrix(sp.Matrix(self.B_plus) * sp.Matrix(self.s))

    @cached_property
    def u(self) -> sp.ImmutableMatrix:
        """u = -K (x - x_ref) + v (eq. 3.19) with the design's constants and v = B+ s(x_ref)."""
        if self.s is None:
            raise ModelgenError(f"controller {self.name}: no reference model given")
        return self._numeric(self.u_c)

    @property
    def alpha_exprs(self) -> tuple[sp.Expr, ...]:
        """The normalised rule weights alpha_i(x) per local model."""
        return tuple(self.ts.alpha_exprs)

    @property
    def p_symbols(self) -> tuple[sp.Symbol, ...]:
        """The packed P symbols in storage order."""
        return tuple(pack(self.P))

    # ------------------------------------------------------------------ numbers
    def packed_initial(self) -> np.ndarray:
        """P(0) in packed storage."""
        P0 = self._need_design().P0
        return np.array([P0[i, j] for i in range(self.n) for j in range(i, self.n)])

    def unpack_numeric(self, packed: np.ndarray) -> np.ndarray:
        """A full symmetric matrix from packed values (last axis)."""
        n = self.n
        idx = np.array([[self._pidx(i, j) for j in range(n)] for i in range(n)])
        return np.asarray(packed)[..., idx]

    def _pidx(self, i: int, j: int) -> int:
        if i > j:
            i, j = j, i
        return i * self.n - i * (i - 1) // 2 + (j - i)

    def forward_flow_bound(self) -> float:
        """The a-priori bound on lambda_max(P) of the forward-flow mode (module docstring, (ii)).

        a = max_i ||sym(Abar1^i)||_2 over the local models (||sym(.)|| is convex, so the vertex
        maximum bounds every blend A(x)); r = 3 (lambda_2 + lambda_3), a lower bound of
        lambda_min(R1(x)) for every x (A L1 A^T and S1 L4 S1^T are >= 0); q = Q1's eigenvalue.
        """
        loc = self.ts.numeric_locals()["A"]
        self._need_design()
        l1, l2, l3, l4 = self.design.lambdas
        a_max = 0.0
        for Ai in loc:
            Ab = Ai + self.design.alpha / 2 * np.eye(self.n)
            a_max = max(a_max, float(np.linalg.norm(0.5 * (Ab + Ab.T), 2)))
        r = 3.0 * (l2 + l3)
        q = 2.0 / l2 * self.design.f1
        lam0 = float(np.linalg.eigvalsh(self.design.P0).max())
        return max(lam0, (a_max + np.sqrt(a_max ** 2 + r * q)) / r)

    def lemma4_diagnostics(self, x_samples: np.ndarray) -> dict[str, Any]:
        """Check eq. 3.23 H2 >= H(t) >= 0 at sample states (columns of ``x_samples``).

        H(t) = [[Q1, Abar1^T], [Abar1, -R1]], H2 = [[Q2, A2^T], [A2, -R2]]. With R1 > 0 the
        lower-right block of H(t) is negative definite, so H(t) >= 0 cannot hold; reported as
        min eigenvalues.
        """
        fA = self.lambdify([], self.Abar)
        fR = self.lambdify([], self.R1)
        Q1 = np.array(self.Q1.tolist(), dtype=float)
        d = self.design
        H2 = np.block([[d.Q2, d.A2.T], [d.A2, -d.R2]])
        min_h, min_gap = np.inf, np.inf
        for k in range(x_samples.shape[1]):
            xs = x_samples[:, k]
            Ab = np.asarray(fA(xs), dtype=float)
            R = np.asarray(fR(xs), dtype=float)
            H = np.block([[Q1, Ab.T], [Ab, -R]])
            min_h = min(min_h, float(np.linalg.eigvalsh(H).min()))
            min_gap = min(min_gap, float(np.linalg.eigvalsh(H2 - H).min()))
        return {
            "min_eig_H": min_h,
            "min_eig_H2_minus_H": min_gap,
            "H_nonnegative": bool(min_h >= 0),
            "H2_dominates": bool(min_gap >= 0),
            "samples": int(x_samples.shape[1]),
        }

    def lambdify(self, extra_args: Sequence[Sequence[sp.Symbol]], expr, modules: str = "numpy"):
        """A numeric function ``f(x, *extra)`` of ``expr`` (which may use the alpha symbols):
        alpha_i(x) is evaluated first, then ``expr`` (sympy.lambdify with CSE; the symbolic
        reference the verifier compares generated code with)."""
        fa = sp.lambdify([list(self.x)], list(self.alpha_exprs), modules=modules, cse=True)
        fe = sp.lambdify([list(self.x), list(self.alpha_symbols), *[list(a) for a in extra_args]],
                         sp.Matrix(expr), modules=modules, cse=True)

        def f(x, *extra):
            a = fa(x)
            return fe(x, a, *extra)

        return f

    def numeric(self) -> dict[str, Any]:
        """Reference numeric callables: alpha(x), dP(x, Ppacked), K(x, Ppacked),
        u(x, xr, Ppacked), s(xr) (all sympy.lambdify, float64)."""
        Pp = self.p_symbols
        fa = sp.lambdify([list(self.x)], list(self.alpha_exprs), modules="numpy", cse=True)
        fs = sp.lambdify([list(self.xr)], list(self.s), modules="numpy", cse=True)
        return {
            "alpha": lambda x: np.asarray(fa(x), dtype=float),
            "dP": self._flat(self.lambdify([Pp], self.dP_packed)),
            "K": self._mat(self.lambdify([Pp], self.K)),
            "u": self._flat(self.lambdify([list(self.xr), Pp], self.u)),
            "s": lambda xr: np.asarray(fs(xr), dtype=float).ravel(),
        }

    @staticmethod
    def _flat(f):
        return lambda *a: np.asarray(f(*a), dtype=float).ravel()

    @staticmethod
    def _mat(f):
        return lambda *a: np.asarray(f(*a), dtype=float)

    # ------------------------------------------------------------------ the Controller protocol
    @property
    def signals(self) -> tuple[Signal, ...]:
        """x (plant state), xr (reference), xrdot = s(xr) (its derivative, eq. 3.8)."""
        return tracking_signals(self.model.states, self.xr, self.xrdot)

    @property
    def parameters(self) -> tuple[ArgSpec, ...]:
        """c: the design constants :data:`CONSTANT_NAMES`."""
        return (ArgSpec("c", self.c, "vector", "design constants: alpha (eq. 3.18), "
                        "Lambda_i = lambda_i I (i = 1..4), f1 (eq. 3.15)"),)

    @property
    def _constants_doc(self) -> str:
        return ("Abar1 = A(x) + alpha/2 I, R1 = 3 (lambda_1 A A^T + lambda_4 S1 S1^T "
                "+ (lambda_2 + lambda_3) I), Q1 = 2 f1 / lambda_2 I (eq. 3.18)")

    @property
    def state_blocks(self) -> tuple[StateBlock, ...]:
        """P: the Riccati state (symmetric, packed), with the mode's dynamics."""
        n = self.n
        mode_doc = ("eq. 3.27 as printed: dP/dt = P R1 P - P Abar1 - Abar1^T P - Q1"
                    if self.mode == "as-printed" else
                    "forward Riccati flow: dP/dt = P Abar1 + Abar1^T P - P R1 P + Q1")
        return (StateBlock(
            ArgSpec("P", self.P, "symmetric", f"Riccati state P, {n} x {n} symmetric, packed"),
            unpack(list(self.dP_c), n), positive_definite=True,
            derivative_doc=f"Right-hand side of the controller's Riccati state ({mode_doc}); "
                           f"{self._constants_doc}."),)

    @property
    def output(self) -> ArgSpec:
        """u = -K (x - xr) + B+ xrdot (eqs. 3.11, 3.19)."""
        return ArgSpec("u", self.u_c, "vector", "control input: "
                       + ", ".join(s.name for s in self.model.inputs))

    @property
    def output_doc(self) -> str:
        return ("Tracking control u = -K (x - xr) + v, v = B+ xrdot (eqs. 3.11, 3.19); "
                f"{self._constants_doc}.")

    def extra_functions(self) -> tuple[FunctionSpec, ...]:
        """``alpha(x)`` (the T-S weights) and ``gain(x, P, c) -> K`` (role ``gain``)."""
        x_arg, P_arg, c_arg = self.signals[0].arg, self.state_blocks[0].arg, self.parameters[0]
        return (
            weights_function(self.ts, x_arg),
            FunctionSpec("gain", (x_arg, P_arg, c_arg), (ArgSpec(
                "K", self.K_c, "matrix", f"K = 2 B+ R1 P, {self.m} x {self.n} row-major"),),
                "Time-varying gain K = 2 (B^T B)^-1 B^T R1 P (eq. 3.19); "
                f"{self._constants_doc}.", self.intermediates, role=GAIN_ROLE),
        )

    def parameter_values(self) -> dict[str, np.ndarray]:
        return {"c": self.constant_values()}

    def example_inputs(self) -> dict[str, list[float]]:
        # alpha = 0.25 and every other constant 1: a valid (if arbitrary) set of constants
        return {**super().example_inputs(), "c": [0.25, 1.0, 1.0, 1.0, 1.0, 1.0]}

    def initial_state(self) -> dict[str, np.ndarray]:
        return {"P": self.packed_initial()}

    def structure(self) -> dict[str, Any]:
        return {"mode": self.mode}

    def checks(self, run: CaseRun) -> list[CaseCheck]:
        """As printed: the behaviour of eq. 3.27 is established and reported (a finding).
        Forward flow: P stays positive definite under the a-priori bound, and the error ends
        below ``final_error_tol`` * ||Delta(0)||."""
        m = run.metrics
        if self.mode == "as-printed":
            established = m["status"] in ("ok", "finite_escape", "lost_positive_definiteness")
            detail = (f"eq. 3.27 as printed from {self._need_design().p0_rule}: "
                      + ("P stays positive definite and bounded over the horizon"
                         if m["status"] == "ok" else
                         f"{m['status'].replace('_', ' ')} at t = {m['t_event']:.4g} s (eig P = "
                         f"{[round(v, 6) for v in run.event.get('eig_P', [])]})"))
            return [CaseCheck("behaviour_reported", established, detail,
                              "as-printed RDE behaviour reported (finding)")]
        bound = self.forward_flow_bound()
        ok = m["status"] == "ok" and m["min_eig_P"] > 0 and m["max_eig_P"] <= bound * (1 + 1e-9)
        out = [CaseCheck("positive_definite_bounded", ok,
                         f"status {m['status']}; eig P in [{m['min_eig_P']:.4g}, "
                         f"{m['max_eig_P']:.4g}], a-priori bound {bound:.4g}",
                         "well-posed RDE keeps P positive definite and bounded")]
        if self.final_error_tol is not None:
            lim = self.final_error_tol * run.initial_error
            settles = ("never settles within the horizon" if m["settling_time_s"] is None
                       else f"settles at {m['settling_time_s']:.3g} s")
            out.append(CaseCheck(
                "tracks", m["final_error"] <= lim,
                f"final ||Delta|| = {m['final_error']:.4g} vs {self.final_error_tol:g} * "
                f"||Delta(0)|| = {lim:.4g} (final_error_tol: a threshold chosen after seeing the "
                f"first simulation, not derived from Theorem 2, whose eq. 3.20 only bounds the "
                f"limsup); IAE {m['iae']:.4g}; all states: {settles}",
                "well-posed RDE tracks the reference"))
        return out

    def report(self) -> dict[str, Any]:
        """The design constants and their rules; Lemma 4's eq. 3.23 at the initial state."""
        out = self._need_design().to_dict()
        x0, xr0 = self.initial_points
        if x0 is not None and xr0 is not None:
            out["lemma4_eq_3_23"] = self.lemma4_diagnostics(np.column_stack([x0, xr0]))
        return out
