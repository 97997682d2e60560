"""The chapter 4 controller: T-S output feedback with a fuzzy observer and two Riccati equations.

Thesis Theorem 7 (eqs. 4.14-4.22, 4.29-4.30), symbols as printed:

* the observer x̂' = A(y) x̂ + B(y) u + L (y - C(y) x̂) (eq. 4.14), A, B, C blended by the T-S
  weights of the *measured* premises (each premise variable must be an output y_k = x_j);
* Δ1 = x - x̂, Δ2 = x̂ - x_ref (eqs. 4.15-4.16); u = -K Δ2 (eq. 4.21), with the feed-forward
  v = B+ s(x_ref) of eq. 4.6 added only when the case asks for it (eq. 4.21 prints none);
* Abar = A + (alpha/2) I; Λ_i = λ_i I (i = 1..8);
  Q1 = (1/λ1 + 3 (1/λ4 + 1/λ5) δ1 + 3 η1/λ6) I, Q2 = (3 (1/λ4 + 1/λ5) δ1 + 3 η1/λ6) I;
  S1 = L C, S2 = T T+ and S3 = T_perp with T = B (the smallest T with Im T ⊇ Im g; S3 with the
  pseudo-inverse, docs/errata.md); R2 = λ1 S1 S1^T + λ2 A A^T + λ5 L L^T + λ7 S2 S2^T +
  λ8 S3 S3^T; R̄2 = (B^T B)^-1 B^T R2 B (B^T B)^-1; K = 2 R̄2 B^T P2 (eq. 4.21);
  Q̃2 = Q2 - K^T R̄2^-1 K / 2 = Q2 - 2 P2 B R̄2 B^T P2.

The observer gain as printed is implicit: L = P1^-1 C^T R̄1^-1 / 2 (eq. 4.22) with
R̄1 = (C L)^-1 C R1 C^T (L^T C^T)^-1 and R1 = λ4 L L^T + (λ3 + λ6) I (eq. 4.19). Integrating P1
does not break this loop (section 4.4 says it does): L and R̄1 are both algebraic in P1. modelgen
solves it exactly at each instant. With W = C P1^-1 C^T and S = (λ3 + λ6) C C^T, write
G = C R1 C^T; then C L = 2 G W^-1 and the loop is the quadratic G E G - G + S = 0 with
E = 4 λ4 W^-2. In G' = E^½ G E^½ = 4 λ4 W^-1 G W^-1 it reads (G' - I/2)^2 = I/4 - 𝒦 with
𝒦 = 4 λ4 W^-1 S W^-1, so

    the fixed point exists  iff  λ_max(𝒦) <= 1/4,
    G' = I/2 + (I/4 - 𝒦)^½  (the branch with R̄1 in [Λ4, 2 Λ4], continuing R̄1 -> Λ4 as the
                            output injection grows), R̄1 = λ4 G'^-1, L = P1^-1 C^T G' / (2 λ4).

The generated code evaluates it in closed form (a 2 x 2 square root), so the as-printed mode
takes at most two outputs; its ``domain`` function returns λ_min(I/4 - 𝒦), and a run stops and
reports when the fixed point ceases to exist.

Two modes:

``as-printed``
    eqs. 4.29-4.30 exactly: P1' = -P1 Abar - Abar^T P1 + P1 R1 P1 - Q̃1, Q̃1 = Q1 - C^T R̄1^-1 C/2,
    and P2' = -P2 Abar - Abar^T P2 + P2 R2 P2 - Q̃2, with the fixed-point L.

``well-posed`` (modelgen's)
    * R̄1 is the printed definition where the output injection C L is the identity:
      R̄1 = Λ4 + C (Λ3 + Λ6) C^T, a constant, so L = P1^-1 C^T R̄1^-1 / 2 is explicit;
    * P1 follows the information form of the Kalman-Bucy filter Riccati equation,
      P1' = -P1 Abar - Abar^T P1 - P1 Q1 P1 + C^T R̄1^-1 C / 2. With Σ = P1^-1 this is
      Σ' = Abar Σ + Σ Abar^T + Q1 - Σ C^T (2 R̄1)^-1 C Σ, the filter equation with process
      intensity Q1 (the modelling-error bound η1 enters as process noise) and measurement
      intensity 2 R̄1: with (Abar(t), C) uniformly observable and Q1 > 0, Σ, hence P1, stays
      symmetric positive definite and bounded above and below (Kalman-Bucy; Bucy 1967). And it
      is exact for the observer: V = Δ1^T P1 Δ1 has V' = -Δ1^T (alpha P1 + P1 Q1 P1 +
      C^T R̄1^-1 C / 2) Δ1 <= -alpha V for the nominal error dynamics (P1 L C = C^T R̄1^-1 C/2).
      The printed equation differs in the signs of P1 R1 P1 and Q1: in Σ it has process
      intensity -R1 < 0, which drives Σ out of the cone;
    * P2 follows chapter 3's forward Riccati flow, the sign-flipped 4.30:
      P2' = P2 Abar + Abar^T P2 - P2 R2 P2 + Q̃2 = P2 Abar + Abar^T P2 - P2 (R2 + 2 B R̄2 B^T) P2
      + Q2, whose cone is forward invariant (Q2 > 0) and which stays bounded
      (see :mod:`modelgen.controllers.rde_tracking`).

Constants the thesis leaves open (:func:`output_design`): alpha as in chapter 3 (half the
smallest |λ_min(sym A^i)|); η1 the sector bound of the integrated modelling error on the box of
the premise ranges (states that are not premises take the widest premise range); δ1 likewise for
the output error δ = h(x) - C(x) x (0 when h is linear and C^i = C); P1(0) and P2(0) the
equilibria of the well-posed flows at t = 0 (Lemma 10 (c): starting at the frozen equilibrium),
used by both modes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import sympy as sp

from modelgen.analysis.riccati import pack, unpack
from modelgen.controllers.base import (
    DOMAIN_ROLE,
    GAIN_ROLE,
    ArgSpec,
    CaseCheck,
    CaseRun,
    Controller,
    DesignContext,
    FunctionSpec,
    Role,
    Signal,
    StateBlock,
    packed_values,
    signal_vector,
)
from modelgen.controllers.registry import register_kind
from modelgen.controllers.schema import Choice, Expressions, Flag, Number, Vector, WordOrNumber
from modelgen.controllers.signals import TIME
from modelgen.controllers.tracking import reference_symbols
from modelgen.errors import ModelgenError

__all__ = [
    "MODES",
    "CONSTANT_NAMES",
    "OutputDesign",
    "RDEOutputController",
    "estimation_metrics",
    "output_design",
    "premise_outputs",
]

MODES = ("as-printed", "well-posed")

#: The run-time constants of a generated controller, in the order of its ``c`` argument.
CONSTANT_NAMES = ("alpha", *(f"lambda_{i}" for i in range(1, 9)), "eta1", "delta1")

CASE_FIELDS = {
    "mode": Choice(required=True, choices=MODES, doc="as-printed (eqs. 4.29-4.30) or well-posed"),
    "lambda": Vector(default=[1.0] * 8, length=8, doc="Lambda_i = lambda_i I, i = 1..8"),
    "alpha": WordOrNumber(default="rule", doc="alpha of Theorem 7, or 'rule'"),
    "eta1": WordOrNumber(default="rule", doc="sector bound of eq. 4.12, or 'rule'"),
    "delta1": WordOrNumber(default="rule", doc="sector bound of eq. 4.13, or 'rule'"),
    "feedforward": Flag(default=False, doc="add v = B+ s(x_ref) (eq. 4.6) to u = -K Delta2"),
    "open_loop_input": Expressions(doc="run the observer alone: u(t) as functions of t"),
    "xhat0": Vector(doc="the observer's initial state (default 0)"),
    "final_error_tol": Number(
        positive=True, doc="pass when ||x(T) - x_ref(T)|| <= tol ||x(0) - x_ref(0)||"
    ),
}


@dataclass(frozen=True)
class OutputDesign:
    """The constants of Theorem 7 and how each was chosen."""

    constants: np.ndarray
    rules: dict[str, str]
    P1_0: np.ndarray
    P2_0: np.ndarray | None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "constants": dict(zip(CONSTANT_NAMES, self.constants.tolist(), strict=True)),
            "rules": dict(self.rules),
            "P1_0": self.P1_0.tolist(),
            "P2_0": None if self.P2_0 is None else self.P2_0.tolist(),
            **self.extra,
        }


def premise_outputs(model, ts_model) -> dict[str, sp.Symbol]:
    """Each premise state's output symbol (y_k with h_k(x) = that state); refuses others."""
    if not model.n_outputs:
        raise ModelgenError(f"model {model.name} has no output map: an observer needs y = h(x)")
    by_state = {}
    for name, h in zip(model.outputs, model.h, strict=True):
        if isinstance(h, sp.Symbol) and h in model.states:
            by_state[h.name] = sp.Symbol(name, real=True)
    out = {}
    for v in ts_model.rule_base.premise_variables:
        if v not in by_state:
            raise ModelgenError(
                f"premise variable {v!r} is not measured (outputs: "
                f"{', '.join(f'{o} = {h}' for o, h in zip(model.outputs, model.h, strict=True))}"
                "): the observer cannot use the state's premises"
            )
        out[v] = by_state[v]
    return out


def _sqrtm_2x2(D: sp.Matrix) -> sp.Matrix:
    """The principal square root of a symmetric positive semi-definite 1x1 or 2x2 matrix."""
    if D.rows == 1:
        return sp.Matrix([[sp.sqrt(D[0, 0])]])
    s = sp.sqrt(D.det())
    return (D + s * sp.eye(2)) / sp.sqrt(D.trace() + 2 * s)


def _min_eig_2x2(D: sp.Matrix) -> sp.Expr:
    """λ_min of a symmetric 1x1 or 2x2 matrix."""
    if D.rows == 1:
        return D[0, 0]
    a, b, d = D[0, 0], D[0, 1], D[1, 1]
    return (a + d) / 2 - sp.sqrt(((a - d) / 2) ** 2 + b**2)


def _symbols(prefix: str, rows: int, cols: int) -> sp.ImmutableMatrix:
    return sp.ImmutableMatrix(rows, cols, lambda i, j: sp.Symbol(f"{prefix}_{i}_{j}", real=True))


def _sym_symbols(prefix: str, n: int) -> sp.ImmutableMatrix:
    return sp.ImmutableMatrix(
        n, n, lambda i, j: sp.Symbol(f"{prefix}_{min(i, j)}_{max(i, j)}", real=True)
    )


@register_kind
class RDEOutputController(Controller):
    """Theorem 7's controller-observer (or the observer alone) on a T-S model with measured
    premises; the scenario case kind ``rde_output``. See the module docstring."""

    kind = "rde_output"
    fields = CASE_FIELDS
    structural = ("mode", "feedforward", "open_loop_input")
    needs_fuzzy_model = True

    def __init__(
        self,
        ts_model,
        mode: str,
        name: str,
        reference_states=None,
        feedforward: bool = False,
        open_loop_input: Sequence[sp.Expr] | None = None,
        design: OutputDesign | None = None,
        xhat0: Sequence[float] | None = None,
        final_error_tol: float | None = None,
    ) -> None:
        self.ts, self.model, self.mode, self.name = ts_model, ts_model.model, mode, name
        self.design, self.final_error_tol = design, final_error_tol
        self.feedforward = feedforward
        self.open_loop = tuple(open_loop_input) if open_loop_input is not None else None
        m = self.model
        self.n, self.m, self.p = m.n_states, m.n_inputs, m.n_outputs
        self.premises = premise_outputs(m, ts_model)
        loc = ts_model.numeric_locals()
        if loc["C"].shape[1:] != (self.p, self.n):
            raise ModelgenError(
                f"the local C^i have shape {loc['C'].shape[1:]}, expected "
                f"{(self.p, self.n)} (outputs x states)"
            )
        if mode == "as-printed" and self.p > 2:
            raise ModelgenError(
                "the as-printed fixed point of eqs. 4.19/4.22 is generated in "
                f"closed form for at most 2 outputs; this model has {self.p}"
            )
        if self.open_loop is not None and len(self.open_loop) != self.m:
            raise ModelgenError(f"open_loop_input: expected {self.m} entries (one per input)")
        self.description = (
            "T-S observer (eq. 4.14) run open loop"
            if self.open_loop
            else "RDE output-feedback controller (Theorem 7)"
        ) + f", {mode}"
        self.x_hat = sp.ImmutableMatrix([sp.Symbol(f"{s.name}_hat", real=True) for s in m.states])
        self.y = sp.ImmutableMatrix([sp.Symbol(o, real=True) for o in m.outputs])
        self.xr, self.xrdot = reference_symbols(m.states, reference_states)
        self.P1 = _sym_symbols("P1", self.n)
        self.P2 = _sym_symbols("P2", self.n)
        self.c = sp.ImmutableMatrix([sp.Symbol(nm, real=True) for nm in CONSTANT_NAMES])
        self.t = TIME
        self.xhat0 = np.zeros(self.n) if xhat0 is None else np.asarray(xhat0, dtype=float)

    @property
    def tracks_reference(self) -> bool:  # type: ignore[override]
        return self.open_loop is None

    @classmethod
    def from_case(
        cls, name: str, fields: dict[str, Any], context: DesignContext, design: bool = True
    ) -> RDEOutputController:
        """The controller of an ``rde_output`` case; constants chosen by :func:`output_design`."""
        from modelgen.controllers.signals import time_signal

        ol = fields["open_loop_input"]
        inputs = time_signal(ol, "open_loop_input").exprs if ol is not None else None
        if fields["xhat0"] is not None and len(fields["xhat0"]) != context.model.n_states:
            raise ModelgenError(f"xhat0: expected {context.model.n_states} entries")
        ctrl = cls(
            context.ts_model,
            fields["mode"],
            name,
            context.reference_states,
            fields["feedforward"],
            inputs,
            None,
            fields["xhat0"],
            fields["final_error_tol"],
        )
        if design:
            context.say(f"{name}: Theorem 7 design constants")
            ctrl.design = output_design(ctrl, fields, context)
        return ctrl

    # ------------------------------------------------------------------ symbolic pieces
    @cached_property
    def alpha_symbols(self) -> tuple[sp.Symbol, ...]:
        """One intermediate symbol per local-model weight."""
        return tuple(sp.Symbol(f"alpha_{lm.name}", real=True) for lm in self.ts.local_models)

    @cached_property
    def alpha_exprs(self) -> tuple[sp.Expr, ...]:
        """The T-S weights in the measured outputs (premise states replaced by their y_k)."""
        sub = {self.ts.premise_symbols[v]: y for v, y in self.premises.items()}
        return tuple(a.xreplace(sub) for a in self.ts.alpha_exprs)

    def _blend(self, key: str) -> sp.Matrix:
        mats = [np.asarray(M, dtype=float) for M in self.ts.numeric_locals()[key]]
        if all(np.array_equal(M, mats[0]) for M in mats):
            return sp.Matrix(mats[0].tolist()).applyfunc(sp.nsimplify)
        out = sp.zeros(*mats[0].shape)
        for a, M in zip(self.alpha_symbols, mats, strict=True):
            out += a * sp.Matrix(M.tolist()).applyfunc(sp.nsimplify)
        return out

    @cached_property
    def A(self) -> sp.Matrix:
        """A(y) = sum alpha_i(y) A^i."""
        return self._blend("A")

    @cached_property
    def B(self) -> sp.Matrix:
        """B(y) (constant when every B^i is the same)."""
        return self._blend("B")

    @cached_property
    def C(self) -> sp.Matrix:
        """C(y) (constant when every C^i is the same)."""
        return self._blend("C")

    @cached_property
    def decomposition(self):
        """T = B: T+, the projectors S2 = T T+ and S3 = T_perp (eq. 4.20, pseudo-inverse)."""
        from modelgen.analysis.decomposition import orthogonal_decomposition

        return orthogonal_decomposition(self.B, "T = B(y)")

    @cached_property
    def P1_inverse(self) -> sp.ImmutableMatrix:
        """Symbols of P1^-1 (intermediates, defined by :attr:`intermediates`)."""
        return _sym_symbols("P1inv", self.n)

    @cached_property
    def L_sym(self) -> sp.ImmutableMatrix:
        """Symbols of the observer gain L (n x p), defined by :attr:`intermediates`."""
        return _symbols("L", self.n, self.p)

    @cached_property
    def K_sym(self) -> sp.ImmutableMatrix:
        """Symbols of the tracking gain K (m x n), defined by :attr:`intermediates`."""
        return _symbols("K", self.m, self.n)

    @cached_property
    def _lam(self) -> tuple[sp.Symbol, ...]:
        return tuple(self.c[1:9])

    @cached_property
    def fixed_point_symbols(self) -> dict[str, sp.ImmutableMatrix]:
        """Symbols of W^-1 = (C P1^-1 C^T)^-1, 𝒦 and G' (intermediates, as printed)."""
        return {
            "Winv": _sym_symbols("Winv", self.p),
            "Kc": _sym_symbols("Kc", self.p),
            "Gp": _sym_symbols("Gp", self.p),
        }

    @cached_property
    def fixed_point(self) -> dict[str, Any]:
        """The as-printed fixed point of eqs. 4.19/4.22 (module docstring): the ordered
        definitions of W^-1, 𝒦 and G', and the existence margin λ_min(I/4 - 𝒦)."""
        l3, l4, l6 = self._lam[2], self._lam[3], self._lam[5]
        sym = self.fixed_point_symbols
        C, Pinv = self.C, sp.Matrix(self.P1_inverse)
        W = C * Pinv * C.T
        Winv = W.adjugate() / W.det(method="berkowitz")
        Wi = sp.Matrix(sym["Winv"])
        Kc = 4 * l4 * (l3 + l6) * Wi * C * C.T * Wi
        D = sp.eye(self.p) / 4 - sp.Matrix(sym["Kc"])
        Gp = sp.eye(self.p) / 2 + _sqrtm_2x2(D)
        defs = []
        for key, M in (("Winv", Winv), ("Kc", Kc), ("Gp", Gp)):
            defs += [(sym[key][i, j], M[i, j]) for i in range(self.p) for j in range(i, self.p)]
        return {"definitions": tuple(defs), "margin": _min_eig_2x2(D)}

    @cached_property
    def Rbar1(self) -> sp.Matrix:
        """R̄1: the fixed point's (as printed) or Λ4 + C (Λ3 + Λ6) C^T (well-posed)."""
        if self.mode == "as-printed":
            return self._lam[3] * sp.Matrix(self.fixed_point_symbols["Gp"]).inv()
        l3, l4, l6 = self._lam[2], self._lam[3], self._lam[5]
        return l4 * sp.eye(self.p) + (l3 + l6) * self.C * self.C.T

    @cached_property
    def L_expr(self) -> sp.Matrix:
        """L = P1^-1 C^T R̄1^-1 / 2 (eq. 4.22); as printed, P1^-1 C^T G' / (2 λ4)."""
        Pinv = sp.Matrix(self.P1_inverse)
        if self.mode == "as-printed":
            return Pinv * self.C.T * sp.Matrix(self.fixed_point_symbols["Gp"]) / (2 * self._lam[3])
        return Pinv * self.C.T * self.Rbar1.inv() / 2

    @cached_property
    def constants(self) -> dict[str, sp.Expr]:
        """Q1, Q2 scalars (eq. 4.19) in the constant symbols."""
        l1, _, _, l4, l5, l6, _, _ = self._lam
        eta1, delta1 = self.c[9], self.c[10]
        q2 = 3 * (1 / l4 + 1 / l5) * delta1 + 3 * eta1 / l6
        return {"q1": 1 / l1 + q2, "q2": q2}

    @cached_property
    def Abar(self) -> sp.Matrix:
        """Abar = A + alpha/2 I."""
        return self.A + self.c[0] / 2 * sp.eye(self.n)

    @cached_property
    def R2(self) -> sp.Matrix:
        """R2 of eq. 4.19 (in the L symbols)."""
        l1, l2, _, _, l5, _, l7, l8 = self._lam
        L = sp.Matrix(self.L_sym)
        S1 = L * self.C
        S2, S3 = sp.Matrix(self.decomposition.S_range), sp.Matrix(self.decomposition.S_perp)
        R = l1 * S1 * S1.T + l2 * self.A * self.A.T + l5 * L * L.T + l7 * S2 * S2.T + l8 * S3 * S3.T
        return (R + R.T) / 2

    @cached_property
    def Rbar2(self) -> sp.Matrix:
        """R̄2 = (B^T B)^-1 B^T R2 B (B^T B)^-1 (eq. 4.22)."""
        Bp = sp.Matrix(self.decomposition.B_plus)
        return Bp * self.R2 * Bp.T

    @cached_property
    def K_expr(self) -> sp.Matrix:
        """K = 2 R̄2 B^T P2 (eq. 4.21)."""
        return 2 * self.Rbar2 * self.B.T * sp.Matrix(self.P2)

    @cached_property  # built once: the weights' and blocks' sympy work takes a second
    def intermediates(self) -> tuple[tuple[sp.Symbol, sp.Expr], ...]:
        """alpha_i(y), P1^-1 (adjugate over determinant), L, then K (controller only)."""
        out = list(zip(self.alpha_symbols, self.alpha_exprs, strict=True))
        P1 = sp.Matrix(self.P1)
        det = sp.Symbol("P1_det", real=True)
        out.append((det, P1.det(method="berkowitz")))
        adj = P1.adjugate()
        n = self.n
        out += [(self.P1_inverse[i, j], adj[i, j] / det) for i in range(n) for j in range(i, n)]
        if self.mode == "as-printed":
            out += list(self.fixed_point["definitions"])
        L = self.L_expr
        out += [(self.L_sym[i, j], L[i, j]) for i in range(n) for j in range(self.p)]
        if self.open_loop is None:
            K = self.K_expr
            out += [(self.K_sym[i, j], K[i, j]) for i in range(self.m) for j in range(n)]
        return tuple(out)

    @cached_property
    def u_expr(self) -> sp.Matrix:
        """u = -K Δ2 (+ B+ xrdot), or the open-loop input u(t)."""
        if self.open_loop is not None:
            return sp.Matrix(list(self.open_loop))
        u = -sp.Matrix(self.K_sym) * (sp.Matrix(self.x_hat) - sp.Matrix(self.xr))
        if self.feedforward:
            u += sp.Matrix(self.decomposition.B_plus) * sp.Matrix(self.xrdot)
        return u

    def _riccati(self, P: sp.Matrix, quad: sp.Matrix, const: sp.Matrix, sign: int) -> sp.Matrix:
        """sign * (P Abar + Abar^T P) + quad-and-constant terms, symmetrised."""
        M = sign * (P * self.Abar + self.Abar.T * P) + quad + const
        return (M + M.T) / 2

    @cached_property
    def dP1(self) -> sp.Matrix:
        """The P1 dynamics of the mode (module docstring)."""
        P1, C, q1 = sp.Matrix(self.P1), self.C, self.constants["q1"]
        if self.mode == "as-printed":
            l3, l4, l6 = self._lam[2], self._lam[3], self._lam[5]
            L = sp.Matrix(self.L_sym)
            R1 = l4 * L * L.T + (l3 + l6) * sp.eye(self.n)
            Gp = sp.Matrix(self.fixed_point_symbols["Gp"])
            Q1t = q1 * sp.eye(self.n) - C.T * Gp * C / (2 * l4)
            return self._riccati(P1, P1 * R1 * P1, -Q1t, -1)
        inner = C.T * self.Rbar1.inv() * C / 2
        return self._riccati(P1, -q1 * P1 * P1, inner, -1)

    @cached_property
    def dP2(self) -> sp.Matrix:
        """The P2 dynamics of the mode: 4.30, or its sign flip (forward flow)."""
        P2, B, q2 = sp.Matrix(self.P2), self.B, self.constants["q2"]
        quad = P2 * (self.R2 + 2 * B * self.Rbar2 * B.T) * P2
        if self.mode == "as-printed":
            return self._riccati(P2, quad, -q2 * sp.eye(self.n), -1)
        return self._riccati(P2, -quad, q2 * sp.eye(self.n), 1)

    @cached_property
    def dx_hat(self) -> sp.Matrix:
        """The observer (eq. 4.14)."""
        xh = sp.Matrix(self.x_hat)
        return (
            self.A * xh
            + self.B * self.u_expr
            + sp.Matrix(self.L_sym) * (sp.Matrix(self.y) - self.C * xh)
        )

    # ------------------------------------------------------------------ the protocol
    @property
    def signals(self) -> tuple[Signal, ...]:
        """y (measured), and x_ref (and s(x_ref)) for tracking, or t for an open-loop input."""
        out = [signal_vector("y", list(self.y), Role.PLANT_OUTPUT, "measured output")]
        if self.open_loop is not None:
            out.append(signal_vector("t", [self.t], Role.TIME, "time"))
            return tuple(out)
        out.append(signal_vector("xr", list(self.xr), Role.REFERENCE, "reference state"))
        if self.feedforward:
            out.append(
                signal_vector(
                    "xrdot", list(self.xrdot), Role.REFERENCE_DOT, "reference derivative s(xr)"
                )
            )
        return tuple(out)

    @property
    def parameters(self) -> tuple[ArgSpec, ...]:
        return (
            ArgSpec(
                "c",
                sp.ImmutableMatrix(self.c),
                "vector",
                "design constants: " + ", ".join(CONSTANT_NAMES) + " (Theorem 7)",
            ),
        )

    @cached_property  # built once: the weights' and blocks' sympy work takes a second
    def state_blocks(self) -> tuple[StateBlock, ...]:
        """xhat (the observer), P1 and, for the controller, P2 (packed symmetric)."""
        n = self.n
        eqs = (
            "eqs. 4.29"
            if self.mode == "as-printed"
            else "the information-form Kalman-Bucy flow replacing eq. 4.29"
        )
        blocks = [
            StateBlock(
                ArgSpec("xhat", sp.ImmutableMatrix(self.x_hat), "vector", "observer state"),
                sp.ImmutableMatrix(self.dx_hat),
                derivative_doc="The T-S observer xhat' = A xhat + B u + L (y - C xhat) (eq. 4.14).",
            ),
            StateBlock(
                ArgSpec("P1", self.P1, "symmetric", f"observer Riccati state, {n} x {n}"),
                unpack(list(pack(self.dP1)), n),
                positive_definite=True,
                derivative_doc=f"The observer Riccati state P1 ({eqs}, {self.mode}).",
            ),
        ]
        if self.open_loop is None:
            blocks.append(
                StateBlock(
                    ArgSpec("P2", self.P2, "symmetric", f"controller Riccati state, {n} x {n}"),
                    unpack(list(pack(self.dP2)), n),
                    positive_definite=True,
                    derivative_doc=f"The controller Riccati state P2 (eq. 4.30, {self.mode}).",
                )
            )
        return tuple(blocks)

    @property
    def output(self) -> ArgSpec:
        return ArgSpec(
            "u",
            sp.ImmutableMatrix(self.u_expr),
            "vector",
            "control input: " + ", ".join(s.name for s in self.model.inputs),
        )

    @property
    def output_doc(self) -> str:
        if self.open_loop is not None:
            return "The open-loop input u(t) applied while the observer runs alone."
        ff = " + B+ xrdot" if self.feedforward else ""
        return f"Output-feedback tracking u = -K (xhat - xr){ff}, K = 2 Rbar2 B^T P2 (eq. 4.21)."

    def extra_functions(self) -> tuple[FunctionSpec, ...]:
        """``observer_gain`` (L, role gain), ``gain`` (K, role gain) and, as printed,
        ``fixed_point_margin`` (role domain)."""
        args = self.arguments()
        inter = self.intermediates
        out = []
        if self.open_loop is None:
            out.append(
                FunctionSpec(
                    "gain",
                    args,
                    (
                        ArgSpec(
                            "K",
                            sp.ImmutableMatrix(self.K_sym),
                            "matrix",
                            f"K, {self.m} x {self.n} row-major",
                        ),
                    ),
                    "Tracking gain K = 2 Rbar2 B^T P2 (eq. 4.21).",
                    inter,
                    role=GAIN_ROLE,
                )
            )
        out.append(
            FunctionSpec(
                "observer_gain",
                args,
                (
                    ArgSpec(
                        "L",
                        sp.ImmutableMatrix(self.L_sym),
                        "matrix",
                        f"L, {self.n} x {self.p} row-major",
                    ),
                ),
                "Observer gain L = P1^-1 C^T Rbar1^-1 / 2 (eq. 4.22).",
                inter,
                role=GAIN_ROLE,
            )
        )
        if self.mode == "as-printed":
            out.append(
                FunctionSpec(
                    "fixed_point_margin",
                    args,
                    (
                        ArgSpec(
                            "margin",
                            sp.ImmutableMatrix([self.fixed_point["margin"]]),
                            "vector",
                            "lambda_min(I/4 - Kc): >= 0 where L and Rbar1 have a fixed point",
                        ),
                    ),
                    "Existence margin of the fixed point of eqs. 4.19/4.22.",
                    inter,
                    role=DOMAIN_ROLE,
                )
            )
        return tuple(out)

    # ------------------------------------------------------------------ numbers
    def _need_design(self) -> OutputDesign:
        if self.design is None:
            raise ModelgenError(f"controller {self.name}: no design constants")
        return self.design

    def parameter_values(self) -> dict[str, np.ndarray]:
        return {"c": self._need_design().constants}

    def initial_state(self) -> dict[str, np.ndarray]:
        d = self._need_design()
        out = {"xhat": self.xhat0, "P1": packed_values(d.P1_0, "symmetric")}
        if self.open_loop is None:
            out["P2"] = packed_values(d.P2_0, "symmetric")
        return out

    def example_inputs(self) -> dict[str, list[float]]:
        out = super().example_inputs()
        # P1 small enough that the as-printed fixed point exists (its margin is positive)
        n = self.n
        out["P1"] = [0.01 if i == j else 0.0 for i in range(n) for j in range(i, n)]
        out["c"] = [0.25] + [1.0] * 8 + [2.0, 0.0]
        return out

    @property
    def step_point_scale(self) -> float:
        # the as-printed fixed point exists only for small P1 (large C P1^-1 C^T)
        return 0.01 if self.mode == "as-printed" else 1.0

    def structure(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "feedforward": self.feedforward,
            "open_loop_input": [str(e) for e in self.open_loop] if self.open_loop else None,
        }

    def report(self) -> dict[str, Any]:
        return self._need_design().to_dict()

    def run_metrics(self, run: CaseRun) -> dict[str, Any]:
        """The estimation error metrics (:func:`estimation_metrics`)."""
        return estimation_metrics(self.model, self.premises, run, self.open_loop is None)

    def checks(self, run: CaseRun) -> list[CaseCheck]:
        """As printed: the behaviour is reported (a finding). Well-posed: P1 (and P2) stay
        positive definite over the run; with ``final_error_tol``, the tracking error ends
        below it."""
        m = run.metrics
        if self.mode == "as-printed":
            ok = m["status"] in ("ok", "finite_escape", "lost_positive_definiteness", "left_domain")
            what = (
                "P1, P2 stay positive definite and the fixed point exists over the horizon"
                if m["status"] == "ok"
                else f"{m['status'].replace('_', ' ')} at t = {m['t_event']:.4g} s"
                + (
                    " (the fixed point of L and Rbar1 ceases to exist)"
                    if m["status"] == "left_domain"
                    else ""
                )
            )
            return [
                CaseCheck(
                    "behaviour_reported",
                    ok,
                    f"eqs. 4.29-4.30 as printed: {what}",
                    "as-printed Riccati pair behaviour reported (finding)",
                )
            ]
        blocks = [b.name for b in self.state_blocks if b.positive_definite]
        pd = m["status"] == "ok" and all((m[f"min_eig_{b}"] or 0.0) > 0 for b in blocks)
        eigs = "; ".join(
            f"eig {b} in [{_num(m[f'min_eig_{b}'])}, {_num(m[f'max_eig_{b}'])}]" for b in blocks
        )
        out = [
            CaseCheck(
                "positive_definite",
                pd,
                f"status {m['status']}; {eigs}",
                "well-posed Riccati pair stays positive definite",
            )
        ]
        if self.final_error_tol is not None and self.open_loop is None:
            lim = self.final_error_tol * run.initial_error
            out.append(
                CaseCheck(
                    "tracks",
                    m["final_error"] <= lim,
                    f"final ||x - x_ref|| = {m['final_error']:.4g} vs {lim:.4g}",
                    "tracks the reference",
                )
            )
        return out

    def scenario_entries(self, run: CaseRun | None) -> dict[str, Any]:
        """``observer`` (the observer run alone) and ``rde_as_printed`` (the as-printed
        controller's status)."""
        if run is None:
            return {}
        m = run.metrics
        if self.open_loop is not None and self.mode == "well-posed":
            return {
                "observer": {
                    "case": self.name,
                    "rms_error_p": m.get("rms_error_p"),
                    "max_error_qw": m["max_error_measured"],
                    **{k: v for k, v in m.items() if k.startswith("rms_error_")},
                }
            }
        if self.open_loop is None and self.mode == "as-printed":
            ev = run.event
            return {
                "rde_as_printed": {
                    "case": self.name,
                    "status": m["status"],
                    "t_event": m["t_event"],
                    "matrix": _event_matrix(m["status"], ev),
                }
            }
        return {}


def _num(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.4g}"


def _event_matrix(status: str, event: dict[str, Any]) -> str | None:
    """Which block (or the fixed point) stopped a run."""
    if status == "left_domain":
        return "fixed point of L and Rbar1 (eqs. 4.19/4.22)"
    if status == "ok":
        return None
    for name in ("P1", "P2"):
        e = event.get(f"eig_{name}")
        if e is None:
            continue
        if status == "lost_positive_definiteness" and min(e) <= 0:
            return name
        if status == "finite_escape" and (not np.all(np.isfinite(e)) or max(e) > 1e6):
            return name
    return None


def estimation_metrics(model, premises, run: CaseRun, tracking: bool = True) -> dict[str, Any]:
    """The estimation error Δ1 = x - x̂ of an observer's run: the RMS per state once the
    observer has converged (modelgen's window: the second half of the run), the largest
    |error| of the measured states there and, when tracking, ||x̂(T) - x_ref(T)||."""
    t, x, xh = run.samples["t"], run.samples["x"], run.samples["xhat"]
    e = x - xh
    late = t >= t[-1] / 2
    names = [s.name for s in model.states]
    out: dict[str, Any] = {
        f"rms_error_{nm}": float(np.sqrt(np.mean(e[late, k] ** 2))) for k, nm in enumerate(names)
    }
    measured = [names.index(v) for v in premises] or list(range(len(names)))
    out["max_error_measured"] = float(np.abs(e[late][:, measured]).max())
    out["estimation_window_s"] = [float(t[-1] / 2), float(t[-1])]
    if tracking:
        out["final_error_estimate"] = float(np.linalg.norm(xh[-1] - run.samples["xr"][-1]))
    return out


# ----------------------------------------------------------------------------- design


def _sector_box(ts_model) -> dict[str, tuple[float, float]]:
    """The premise partitions' box; states that are not premises take the widest premise
    range (modelgen's rule: the thesis bounds only the premises)."""
    box = {p.variable: (float(p.lo), float(p.hi)) for p in ts_model.rule_base.partitions}
    lo = min(v[0] for v in box.values())
    hi = max(v[1] for v in box.values())
    return {s.name: box.get(s.name, (lo, hi)) for s in ts_model.model.states}


def _output_sector(ctrl: RDEOutputController, box) -> tuple[float, float, str]:
    """(delta0, delta1, rule) for the output error delta = h(x) - C(x) x (eq. 4.13)."""
    from modelgen.analysis.takagi_sugeno import error_bound

    m = ctrl.model
    Cx = ctrl.C.xreplace(dict(zip(ctrl.alpha_symbols, ctrl.ts.alpha_exprs, strict=True)))
    delta = sp.Matrix(m.h) - Cx * sp.Matrix(m.states)
    delta = delta.applyfunc(sp.simplify)
    if all(e == 0 for e in delta):
        return 0.0, 0.0, "delta = h(x) - C(x) x is identically 0 (h linear, C^i = C)"
    b = error_bound(m, sp.ImmutableMatrix(delta), box, label="delta", samples=20000, seed=0)
    return float(b.f0), float(b.f1), "integrated delta on the premise box: " + b.method


def _numeric(expr: sp.MatrixBase, values: dict) -> np.ndarray:
    return np.array(sp.Matrix(expr).xreplace(values).evalf().tolist(), dtype=float)


def _initial_riccati(ctrl: RDEOutputController, c: np.ndarray, y0: np.ndarray):
    """P1(0), P2(0): the equilibria of the well-posed flows frozen at t = 0 (Lemma 10 (c))."""
    from scipy.linalg import solve_continuous_are

    values = dict(zip(ctrl.c, (sp.Float(v) for v in c), strict=True))
    premise_y = dict(zip(ctrl.y, (sp.Float(v) for v in y0), strict=True))
    values.update(
        {
            a: sp.Float(float(e.xreplace(premise_y)))
            for a, e in zip(ctrl.alpha_symbols, ctrl.alpha_exprs, strict=True)
        }
    )
    Abar, C = _numeric(ctrl.Abar, values), _numeric(ctrl.C, values)
    l3, l4, l6 = c[3], c[4], c[6]
    Rbar1 = l4 * np.eye(ctrl.p) + (l3 + l6) * C @ C.T  # the well-posed R̄1
    q1 = float(_numeric(sp.Matrix([ctrl.constants["q1"]]), values)[0, 0])
    q2 = float(_numeric(sp.Matrix([ctrl.constants["q2"]]), values)[0, 0])
    try:
        Sigma = solve_continuous_are(Abar.T, C.T, q1 * np.eye(ctrl.n), 2 * Rbar1)
        P1 = np.linalg.inv(0.5 * (Sigma + Sigma.T))
    except (np.linalg.LinAlgError, ValueError) as err:
        raise ModelgenError(
            f"no equilibrium of the P1 flow at t = 0 ((A, C) not detectable?): {err}"
        ) from None
    P1 = 0.5 * (P1 + P1.T)
    if ctrl.open_loop is not None:
        return P1, None
    Pinv = np.linalg.inv(P1)
    L = Pinv @ C.T @ np.linalg.inv(Rbar1) / 2
    values.update({s: sp.Float(v) for s, v in zip(ctrl.L_sym, L.reshape(-1), strict=True)})
    Rt = _numeric(ctrl.R2 + 2 * ctrl.B * ctrl.Rbar2 * ctrl.B.T, values)
    Rt = 0.5 * (Rt + Rt.T)
    try:
        P2 = solve_continuous_are(Abar, np.linalg.cholesky(Rt), q2 * np.eye(ctrl.n), np.eye(ctrl.n))
    except (np.linalg.LinAlgError, ValueError) as err:
        raise ModelgenError(f"no equilibrium of the P2 flow at t = 0: {err}") from None
    return P1, 0.5 * (P2 + P2.T)


def output_design(
    ctrl: RDEOutputController, fields: dict[str, Any], context: DesignContext
) -> OutputDesign:
    """The constants of Theorem 7 by the rules of the module docstring (or as given)."""
    from modelgen.controllers.rde_tracking import alpha_by_rule, sector_f1

    ts = ctrl.ts
    loc = ts.numeric_locals()["A"]
    alpha, alpha_rule, notes, extra = alpha_by_rule(loc, fields["alpha"], "Theorem 7")
    box = _sector_box(ts)
    rules = {"alpha": alpha_rule}
    if fields["eta1"] == "rule":
        key = ("rde_output_eta", tuple(sorted(box.items())))
        bound = context.cached(key, lambda: sector_f1(ts, region=box))
        eta1, rules["eta1"] = bound["f1"], bound["method"]
        extra["eta0"], extra["eta_box"] = bound["f0"], bound["box"]
    else:
        eta1, rules["eta1"] = float(fields["eta1"]), "given"
    if fields["delta1"] == "rule":
        delta0, delta1, rules["delta1"] = _output_sector(ctrl, box)
        extra["delta0"] = delta0
    else:
        delta1, rules["delta1"] = float(fields["delta1"]), "given"
    c = np.array([alpha, *fields["lambda"], eta1, delta1], dtype=float)
    if min(c[1:9]) <= 0:
        raise ModelgenError("every lambda_i must be positive (Lambda_i > 0)")
    x0 = context.case_x0(ctrl.name)
    h = sp.lambdify([list(ctrl.model.states)], list(ctrl.model.h), modules="numpy")
    y0 = np.asarray(h(np.asarray(x0, dtype=float)), dtype=float).ravel()
    P1, P2 = _initial_riccati(ctrl, c, y0)
    rules["P0"] = (
        "P1(0), P2(0): equilibria of the well-posed flows frozen at t = 0 "
        "(Lemma 10 (c)), for both modes"
    )
    if c[9] == 0 and c[10] == 0:
        notes.append("eta1 = delta1 = 0 make Q2 = 0: the P2 cone is then not strictly invariant")
    extra["notes"] = notes
    extra["theorem7_condition"] = {
        "alpha": alpha,
        "min_abs_lambda_min_sym_A": float(min(abs(v) for v in extra["lambda_min_sym_A"])),
        "holds_on_symmetric_part": bool(alpha < min(abs(v) for v in extra["lambda_min_sym_A"])),
    }
    return OutputDesign(c, rules, P1, P2, extra)
