"""Chapter 5: the neuro-fuzzy adaptive controller (DNN identifiers per T-S rule, eqs. 5.13-5.40).

The plant has the second-order structure of eq. 5.1: x = [x_a; x_b], x_a' = x_b,
x_b' = f(x) + g(x_a) u + xi. Only g is known (Remark 11): it is taken from the model's own
right-hand side (the Jacobian of the accelerations in u); f is what the identifier learns.

* **Identifier** (eq. 5.20), one differential neural network per rule j of the scenario's T-S
  rule base (weights alpha_j(x_a), eq. 5.7):
  xhat_a' = xhat_b, xhat_b' = sum_j alpha_j [A1^j xhat_a + A2^j xhat_b + W^j sigma(xhat)] + g u,
  with sigma_l = 2 / (1 + exp(-2 xhat_b,l)) - 0.5 (section 5.7).
* **Learning law** (eq. 5.32): W^j' = 1/2 k_j alpha_j B1^T P1 Delta_id sigma^T
  + alpha_B / 2 (W_to^j - W^j), Delta_id = x - xhat.
* **Riccati equation** (eq. 5.27), as printed, integrated forward:
  P1' = -(P1 Abar1 + Abar1^T P1 + P1 R1 P1 + Q1), Abar1 = A(t) + alpha_B / 2 I,
  R1 = B1 Wbar Lambda_2 Wbar^T B1^T + Lambda_3 + B1 (Lambda_4 + Lambda_5) B1^T
  (Wbar = sum_j alpha_j W_to^j: section 5.5 puts the known off-line weights in place of the
  unknown W_0), Q1 = K_id^T K_id / lambda_1 + (L_sigma / lambda_2 + 2 f1 / lambda_4) I
  (Lambda_i = lambda_i I, Lambda_sigma = I, and sum_j sum_s alpha_j alpha_s = 1).
* **Control law** (eq. 5.29): u = g^+ (-sum_j alpha_j W^j sigma(xhat) - K_id Delta_id
  - K_tr Delta_tr), Delta_tr = xhat - x_ref, with g^+ = g^T (g g^T)^-1 as printed; for a
  square g it is g^-1 (derived symbolically). Section 5.1 allows m < n, for which g g^T is
  singular everywhere: such a model is refused (docs/errata.md).

Why the forward integration of eq. 5.27 is the equation the proof needs: with
V = Delta^T P1 Delta, Theorem 15's argument bounds the cross terms by Delta^T (P1 R1 P1 + Q1)
Delta, so V' <= -alpha_B V + ... requires exactly P1' + P1 Abar1 + Abar1^T P1 + P1 R1 P1 +
Q1 = 0. Its frozen-coefficient equilibria solve Abar1^T P + P Abar1 + P R1 P + Q1 = 0; the one
forward integration converges to is the *anti-stabilising* one (Abar1 + R1 P anti-Hurwitz),
which is scipy's stabilising solution of the CARE with a = -Abar1, q = -Q1
(:func:`attracting_equilibrium`). It exists only when Q1 is small enough against Abar1 and R1.

Two modes, one generated module (they differ in run-time constants only):

``as-printed``
    Lambda_i = I (the thesis prints none): with the printed K_id, Q1 has entries ~1e4 and the
    Hamiltonian of the equilibrium equation has imaginary eigenvalues at every vertex, so no
    equilibrium exists and P1 leaves the positive definite cone (a finding, monitored).
``well-posed``
    the same equation with lambda_1 chosen by a documented rule (:func:`solvable_lambda_1`):
    twice the smallest value for which every vertex has a positive definite equilibrium.
    Theorem 15 leaves Lambda_1 > 0 free, so this is within the theorem.

Both start from P1(0) = the attracting equilibrium of the well-posed constants at the initial
weights, W^j(0) = W_to^j and xhat(0) = ``xhat0`` (default 0: the identifier knows nothing, and
Fig. 5.6 starts from a non-zero identification error). The P2 equation (eq. 5.28), "not
necessary for the simulation" (section 5.7), is integrated after the run along its weights so
that the ultimate bounds of eqs. 5.30-5.31 have values (:meth:`NeuroFuzzyController.run_metrics`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy as sp

from modelgen.analysis.metrics import settling_time
from modelgen.analysis.riccati import pack
from modelgen.controllers.base import (
    DOMAIN_ROLE,
    ArgSpec,
    CaseCheck,
    CaseRun,
    Controller,
    DesignContext,
    FunctionSpec,
    Role,
    Signal,
    StateBlock,
    signal_vector,
)
from modelgen.controllers.registry import register_kind
from modelgen.controllers.schema import Choice, Flag, Matrix, Number, Vector, WordOrNumber
from modelgen.controllers.sta import sigmoid_slope, sta_block
from modelgen.controllers.sta_discrete import chattering, converged_at, settle_band
from modelgen.controllers.sta_implicit import replay_channels
from modelgen.controllers.tracking import weights_function
from modelgen.errors import ModelgenError

__all__ = [
    "MODES",
    "CONSTANT_NAMES",
    "NEVER_CONVERGED",
    "NeuroFuzzyDesign",
    "NeuroFuzzyController",
    "second_order_split",
    "input_matrix",
    "right_inverse",
    "attracting_equilibrium",
    "solvable_lambda_1",
    "alpha_b_by_rule",
    "sigma",
]

MODES = ("as-printed", "well-posed")

#: The run-time constants of the ``c`` argument: alpha_B, lambda_1..lambda_5 (Lambda_i =
#: lambda_i I in eq. 5.27), L_sigma (eq. 5.36), f1 (f~1, eq. 5.36) and the sign of det g at the
#: scenario's initial state (so that the domain margin starts positive).
CONSTANT_NAMES = ("alpha_B", "lambda_1", "lambda_2", "lambda_3", "lambda_4", "lambda_5",
                  "L_sigma", "f1", "g_sign")  # fmt: skip

#: The generated function whose output is sgn(det g(x_a(0))) det g(x_a): where it crosses
#: zero g is singular and u of eq. 5.29 does not exist (role ``domain``).
DOMAIN_FUNCTION = "input_matrix_margin"

#: "the identification error converges almost to the origin": modelgen reads "almost at the
#: origin" as ||Delta_id|| within this fraction of its peak, for good.
IDENTIFICATION_BAND = 0.02

#: "the identification error converges almost to the origin in approximately 7 seconds"
CLAIM_TIME_S = 7.0

#: The times of :meth:`NeuroFuzzyController.run_metrics` and its ``sta_metrics``
#: (``t_converged`` holds one per channel) that are None when they never came within the
#: horizon: a claim reads them as infinite, not as missing.
NEVER_CONVERGED = (
    "t_identification_converged",
    "sta_t_converged_max",
    "t_converged",
    "t_converged_max",
)

#: The margin factor of the lambda_1 rule (:func:`solvable_lambda_1`).
LAMBDA_1_MARGIN = 2.0

#: Where velocities come from: the plant (measured) or super-twisting differentiators of the
#: measured positions (eq. 6.3, section 6.4).
VELOCITY_SOURCES = ("true", "sta")


_PREFIX = "_mg_"  # the code generator's reserved prefix for intermediates (layer rule)


def sigma(z: sp.Expr) -> sp.Expr:
    """The activation of section 5.7: 2 / (1 + exp(-2 z)) - 1/2."""
    return 2 / (1 + sp.exp(-2 * z)) - sp.Rational(1, 2)


def second_order_split(model) -> tuple[tuple[sp.Symbol, ...], tuple[sp.Symbol, ...]]:
    """(x_a, x_b) of eq. 5.1: the first half of the states, whose derivatives are the second
    half in order; a ModelgenError when the model lacks that structure."""
    n2 = model.n_states
    if n2 % 2:
        raise ModelgenError(f"model {model.name}: eq. 5.1 needs x = [x_a; x_b] of even length")
    n = n2 // 2
    xa, xb = tuple(model.states[:n]), tuple(model.states[n:])
    for a, b, r in zip(xa, xb, model.rhs[:n], strict=True):
        if sp.sympify(r) != b:
            raise ModelgenError(f"model {model.name}: eq. 5.1 needs d/dt {a.name} = {b.name}, "
                                f"got {r}")  # fmt: skip
    return xa, xb


def input_matrix(model) -> sp.ImmutableMatrix:
    """g(x) of eq. 5.1: the Jacobian of the accelerations in u (disturbances at 0); a
    ModelgenError unless the accelerations are affine in u."""
    n = model.n_states // 2
    zero_d = {d: 0 for d in model.disturbances}
    acc = sp.Matrix([sp.sympify(e).xreplace(zero_d) for e in model.rhs[n:]])
    g = acc.jacobian(sp.Matrix(model.inputs))
    if any(s in model.inputs for s in g.free_symbols):
        raise ModelgenError(f"model {model.name}: eq. 5.1 needs accelerations affine in u")
    return sp.ImmutableMatrix(g.applyfunc(sp.simplify))


def right_inverse(g: sp.MatrixBase, model_name: str = "") -> tuple[sp.ImmutableMatrix, sp.Expr]:
    """g^+ = g^T (g g^T)^-1 of eq. 5.29 and the determinant whose zero makes it singular.

    For a square g this is g^-1 (g^T (g g^T)^-1 = g^T g^-T g^-1), taken as adj(g) / det g and
    simplified; for m > n the printed form with det(g g^T). m < n: g g^T has rank m < n
    everywhere (erratum E25), a ModelgenError.
    """
    n, m = g.shape
    if m < n:
        raise ModelgenError(
            f"model {model_name}: eq. 5.29's g^T (g g^T)^-1 needs at least as many inputs as "
            f"positions (m = {m} < n = {n}: g g^T is singular everywhere, docs/errata.md E25)"
        )
    G = sp.Matrix(g)
    if m == n:
        det = sp.factor(sp.simplify(G.det()))
        return sp.ImmutableMatrix((G.adjugate() / det).applyfunc(sp.simplify)), det
    M = G * G.T
    det = sp.factor(sp.simplify(M.det()))
    return sp.ImmutableMatrix((G.T * M.adjugate() / det).applyfunc(sp.simplify)), det


def identifier_matrix(a1: np.ndarray, a2: np.ndarray) -> np.ndarray:
    """The script A of eq. 5.27 for one rule: [[0, I], [A1, A2]]."""
    n = a1.shape[0]
    return np.block([[np.zeros((n, n)), np.eye(n)], [a1, a2]])


def alpha_b_by_rule(a1s: Sequence[np.ndarray], a2s: Sequence[np.ndarray]) -> tuple[float, str]:
    """alpha_B of Theorem 15 ("|min_t lambda_min(A(t))| > alpha_B"): the smallest decay rate
    -max Re lambda(A^j) over the rules' identifier matrices, so Abar1 = A + alpha_B / 2 I keeps
    half of it. Read literally on the most negative eigenvalue (~ -150) the condition would let
    alpha_B shift the slowest mode (~ -0.33) unstable."""
    rates = [-float(np.linalg.eigvals(identifier_matrix(a, b)).real.max())
             for a, b in zip(a1s, a2s, strict=True)]  # fmt: skip
    if min(rates) <= 0:
        raise ModelgenError("the identifier matrices [[0, I], [A1^j, A2^j]] must be Hurwitz "
                            f"(decay rates {rates})")  # fmt: skip
    return min(rates), "alpha_B = min_j (-max Re lambda([[0, I], [A1^j, A2^j]]))"


def attracting_equilibrium(Abar: np.ndarray, R: np.ndarray, Q: np.ndarray) -> np.ndarray | None:
    """The solution of Abar^T P + P Abar + P R P + Q = 0 that P' = -(...) converges to
    (Abar + R P anti-Hurwitz), or None when none exists or it is not positive definite."""
    from scipy.linalg import solve_continuous_are

    try:
        P = solve_continuous_are(-Abar, np.eye(len(Abar)), -Q, np.linalg.inv(R))
    except (np.linalg.LinAlgError, ValueError):
        return None
    P = 0.5 * (P + P.T)
    terms = (Abar.T @ P, P @ R @ P, Q)
    scale = max(float(np.abs(t).max()) for t in terms)
    res = terms[0] + terms[0].T + terms[1] + terms[2]
    if not np.all(np.isfinite(P)) or np.abs(res).max() > 1e-8 * max(scale, 1e-300):
        return None
    return P if np.linalg.eigvalsh(P).min() > 0 else None


def solvable_lambda_1(vertex: Callable, lo: float = 1.0, hi: float = 1e12) -> float:
    """The lambda_1 rule of the well-posed mode: :data:`LAMBDA_1_MARGIN` times the smallest
    lambda_1 (bisection in log scale) for which ``vertex(lambda_1)`` (every rule's
    (Abar1, R1, Q1)) has an attracting positive definite equilibrium at every vertex."""

    def ok(lam: float) -> bool:
        return all(attracting_equilibrium(*m) is not None for m in vertex(lam))

    if ok(lo):
        return LAMBDA_1_MARGIN * lo
    if not ok(hi):
        raise ModelgenError(f"eq. 5.27 has no positive definite equilibrium even for "
                            f"lambda_1 = {hi:g}")  # fmt: skip
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
        if hi / lo < 1.001:
            break
    return LAMBDA_1_MARGIN * hi


@dataclass(frozen=True)
class NeuroFuzzyDesign:
    """The numbers of one case: the printed ones and those chosen by the module's rules."""

    a1: tuple[np.ndarray, ...]
    a2: tuple[np.ndarray, ...]
    w_to: np.ndarray
    gains: dict[str, np.ndarray]
    k: np.ndarray
    lambdas: tuple[float, ...]
    alpha_b: float
    alpha_b_rule: str
    lambda_1_rule: str
    constants: dict[str, float]
    P1_0: np.ndarray
    notes: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "A1_diagonals": [np.diag(a).tolist() for a in self.a1],
            "A2_diagonals": [np.diag(a).tolist() for a in self.a2],
            "W_to": self.w_to.tolist(),
            "gain_diagonals": {k: v.tolist() for k, v in self.gains.items()},
            "learning_gains": self.k.tolist(),
            "lambda": list(self.lambdas),
            "alpha_B": self.alpha_b,
            "alpha_B_rule": self.alpha_b_rule,
            "lambda_1_rule": self.lambda_1_rule,
            "constants": dict(self.constants),
            "P1_0_eig": np.linalg.eigvalsh(self.P1_0).tolist(),
            "P1_0_rule": "the attracting equilibrium of eq. 5.27 (well-posed constants) at the "
            "initial weights alpha(x_a(0))",
            "notes": list(self.notes),
        }


def _diag_rows(M: np.ndarray, rules: int, n: int, label: str) -> tuple[np.ndarray, ...]:
    """A (rules x n) table of diagonals as diagonal matrices; shape errors name the field."""
    M = np.asarray(M, dtype=float)
    if M.shape != (rules, n):
        raise ModelgenError(f"{label}: expected {rules} diagonals (one per rule) of {n} entries, "
                            f"got a {M.shape[0]} x {M.shape[1]} table")  # fmt: skip
    return tuple(np.diag(row) for row in M)


#: The fields of a ``neuro_fuzzy`` case.
CASE_FIELDS = {
    "mode": Choice(required=True, choices=MODES, doc="as-printed (Lambda_i = I) or well-posed"),
    "A1": Matrix(required=True, doc="one row per rule: the diagonal of A1^[j] (eq. 5.34)"),
    "A2": Matrix(required=True, doc="one row per rule: the diagonal of A2^[j]"),
    "W_to": Matrix(required=True, doc="off-line weights W_to^[j] (n x p, the same for every rule)"),
    "k": Vector(required=True, doc="learning gains k_j, one per rule (eq. 5.32)"),
    "Kp_tr": Vector(required=True),
    "Kd_tr": Vector(required=True),
    "Kp_id": Vector(required=True),
    "Kd_id": Vector(required=True),
    "L_sigma": Number(required=True, nonnegative=True, doc="eq. 5.36"),
    "f1": Number(required=True, nonnegative=True, doc="f~1 of eq. 5.36"),
    "eps1": Number(default=1.0, positive=True, doc="epsilon_1 of eq. 5.39"),
    "L_sigma_bar": Number(default=1e-6, nonnegative=True, doc="L-bar_sigma of eq. 5.39"),
    "gamma_ref_a": Number(required=True, positive=True, doc="eq. 5.37"),
    "L_sb": Number(default=0.0, nonnegative=True, doc="L_s,b of eq. 5.37"),
    "disturbance_bound": Number(
        default=0.0,
        nonnegative=True,
        doc="a bound on |tau_E| per channel, for gamma_xi of eq. 5.23",
    ),
    "lambda": Vector(default=[1.0] * 9, length=9, doc="Lambda_i = lambda_i I, i = 1..9"),
    "alpha_B": WordOrNumber(default="rule", doc="alpha_B of Theorem 15, or 'rule'"),
    "xhat0": Vector(doc="identifier initial state (default 0)"),
    "W0": Matrix(doc="initial weights W^[j](0), the same for every rule (default W_to)"),
    "velocities": Choice(
        default="true",
        choices=VELOCITY_SOURCES,
        doc="the controller's velocities: the plant's (true) or STA estimates from the "
        "measured positions (sta, eq. 6.3)",
    ),
    "sta_k1": Vector(doc="STA gain k1 per position channel (eq. 6.3)"),
    "sta_k2": Vector(doc="STA gain k2 per position channel (eq. 6.3)"),
    "sta_resolution": Number(
        default=1e-3,
        positive=True,
        doc="the position resolution delta the sigmoid slope b is set from: s(delta) = 0.99",
    ),
    "sta_x0": Vector(doc="STA position estimates gamma1(0) (default x_a(0); gamma2(0) = 0)"),
    "report_entries": Flag(
        default=False,
        doc="this case's riccati and bounds are the "
        "scenario's top-level report entries (the chapter 5 JSON contract)",
    ),
}


@register_kind
class NeuroFuzzyController(Controller):
    """Theorem 15's identifier and controller (module docstring); the case kind
    ``neuro_fuzzy``. The rule base is the scenario's T-S model (its weights alpha_j(x_a));
    the identifier matrices, W_to and sigma are folded into the generated code, the gains,
    learning gains, constants and model parameters are run-time parameters."""

    kind = "neuro_fuzzy"
    fields = CASE_FIELDS
    structural = ("velocities",)
    needs_fuzzy_model = True
    never_metrics = NEVER_CONVERGED

    def __init__(self, name: str, ts_model, a1, a2, w_to, mode: str = "well-posed",
                 design: NeuroFuzzyDesign | None = None, context: DesignContext | None = None,
                 values: dict[str, Any] | None = None,
                 velocities: str = "true") -> None:  # fmt: skip
        self.name, self.ts, self.mode = name, ts_model, mode
        self.model = ts_model.model
        self.design, self.context, self.values = design, context, values
        self.description = f"neuro-fuzzy DNN identifier and controller (Theorem 15), {mode}"
        self.xa, self.xb = second_order_split(self.model)
        n = self.n = len(self.xa)
        self.rules = len(ts_model.local_models)
        self.a1, self.a2 = tuple(a1), tuple(a2)
        if len(self.a1) != self.rules or len(self.a2) != self.rules:
            raise ModelgenError(f"case {name}: {len(self.a1)} identifiers for the "
                                f"{self.rules} rules of the T-S model")  # fmt: skip
        self.w_to = np.asarray(w_to, dtype=float)
        if self.w_to.shape != (n, n):
            raise ModelgenError(f"case {name}: W_to must be {n} x {n} (n x p, sigma has one "
                                f"entry per velocity), got {self.w_to.shape[0]} x "
                                f"{self.w_to.shape[1]}")  # fmt: skip
        self.g = input_matrix(self.model)
        if self.g.free_symbols & set(self.xb):
            raise ModelgenError(f"model {self.model.name}: eq. 5.1 needs g to depend on the "
                                "positions x_a only")  # fmt: skip
        self.g_plus, self.det_g = right_inverse(self.g, self.model.name)
        self.r = sp.ImmutableMatrix([sp.Symbol(f"{s.name}_ref", real=True) for s in self.xa])
        self.rd = sp.ImmutableMatrix([sp.Symbol(f"{s.name}_ref_dot", real=True)
                                      for s in self.xa])  # fmt: skip
        self.xhat = sp.ImmutableMatrix([sp.Symbol(f"{s.name}_hat", real=True)
                                        for s in self.model.states])  # fmt: skip
        self.W = [sp.ImmutableMatrix(n, n, lambda i, j, r=r: sp.Symbol(f"W{r + 1}_{i}_{j}",
                                                                       real=True))
                  for r in range(self.rules)]  # fmt: skip
        N = 2 * n
        self.P = sp.ImmutableMatrix(
            N, N, lambda i, j: sp.Symbol(f"P1_{min(i, j)}_{max(i, j)}", real=True)
        )
        self.c = sp.ImmutableMatrix([sp.Symbol(nm, real=True) for nm in CONSTANT_NAMES])
        self.gain_syms = {k: sp.ImmutableMatrix([sp.Symbol(f"{k}_{i + 1}", real=True)
                                                 for i in range(n)])
                          for k in ("Kp_tr", "Kd_tr", "Kp_id", "Kd_id")}  # fmt: skip
        self.k = sp.ImmutableMatrix([sp.Symbol(f"k_{j + 1}", real=True) for j in range(self.rules)])
        self.p = list(self.model.parameters)
        if velocities not in VELOCITY_SOURCES:
            raise ModelgenError(f"case {name}: velocities must be one of {VELOCITY_SOURCES}")
        self.velocities = velocities
        if velocities == "sta":
            self.gamma = [sp.Symbol(f"gamma{j}_{s.name}", real=True) for s in self.xa
                          for j in (1, 2)]  # fmt: skip
            self.sta_k = [sp.Symbol(f"{g}_{s.name}", real=True) for s in self.xa
                          for g in ("k1", "k2", "b")]  # fmt: skip
            self.vmeas = self.gamma[1::2]
        else:
            self.gamma, self.sta_k, self.vmeas = [], [], list(self.xb)
        self._law = self._derive()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_case(
        cls, name: str, fields: dict[str, Any], context: DesignContext, design: bool = True
    ) -> NeuroFuzzyController:
        """The controller of one case; the design numbers by the module's rules."""
        ts = context.ts_model
        n = len(second_order_split(context.model)[0])
        rules = len(ts.local_models)
        a1 = _diag_rows(fields["A1"], rules, n, f"case {name}: A1")
        a2 = _diag_rows(fields["A2"], rules, n, f"case {name}: A2")
        ctrl = cls(name, ts, a1, a2, fields["W_to"], fields["mode"], None, context, fields,
                   fields.get("velocities") or "true")  # fmt: skip
        if design:
            context.say(f"{name}: neuro-fuzzy design constants")
            ctrl.design = ctrl._design(fields, context)
        return ctrl

    def _design(self, v: dict[str, Any], context: DesignContext) -> NeuroFuzzyDesign:
        n, R = self.n, self.rules
        gains = {}
        for key in ("Kp_tr", "Kd_tr", "Kp_id", "Kd_id"):
            if len(v[key]) != n:
                raise ModelgenError(f"case {self.name}: {key} needs {n} entries (a diagonal)")
            gains[key] = np.array(v[key], dtype=float)
        k = np.array(v["k"], dtype=float)
        if len(k) != R or np.any(k <= 0):
            raise ModelgenError(f"case {self.name}: k needs {R} positive learning gains, one "
                                f"per rule (got {len(k)})")  # fmt: skip
        lam = tuple(float(x) for x in v["lambda"])
        if min(lam) <= 0:
            raise ModelgenError(f"case {self.name}: every lambda_i must be positive")
        if v["alpha_B"] == "rule":
            alpha_b, rule = alpha_b_by_rule(self.a1, self.a2)
        else:
            alpha_b, rule = float(v["alpha_B"]), "given"
        if alpha_b <= 0:
            raise ModelgenError(f"case {self.name}: alpha_B must be positive")
        x0 = context.case_x0(self.name)
        a0 = self.ts.rule_base.alpha({s.name: np.asarray(x0[i]) for i, s in
                                      enumerate(self.model.states)})  # fmt: skip
        a0 = np.asarray(a0, dtype=float).ravel()
        consts = {"L_sigma": v["L_sigma"], "f1": v["f1"]}

        def vertices(lam1: float, weights=None):
            ls = (lam1, *lam[1:5])
            rows = np.eye(R) if weights is None else [weights]
            return [
                self.riccati_matrices(w, alpha_b, ls, consts["L_sigma"], consts["f1"], gains)
                for w in rows
            ]

        lam1 = solvable_lambda_1(vertices)
        notes = []
        if self.mode == "well-posed":
            lam_used = (lam1, *lam[1:])
            l1_rule = (
                f"lambda_1 = {LAMBDA_1_MARGIN:g} x the smallest value for which every "
                f"vertex of eq. 5.27 has a positive definite equilibrium"
            )
        else:
            lam_used = lam
            l1_rule = "as printed: no Lambda_i is printed, Lambda_i = I"
            if any(attracting_equilibrium(*m) is None for m in vertices(lam[0])):
                notes.append(
                    f"with lambda_1 = {lam[0]:g} eq. 5.27 has no positive definite "
                    f"equilibrium at some vertex (well-posed needs {lam1 / 2:.4g})"
                )
        P0 = attracting_equilibrium(*vertices(lam1, a0)[0])
        if P0 is None:
            raise ModelgenError(f"case {self.name}: eq. 5.27 has no equilibrium at the initial "
                                "weights to start P1 from")  # fmt: skip
        det0 = float(
            sp.lambdify(self.xa + tuple(self.p), self.det_g)(
                *x0[:n], *[context.parameter_values[s.name] for s in self.p]
            )
        )
        if det0 == 0:
            raise ModelgenError(f"case {self.name}: g(x_a(0)) is singular")
        consts["g_sign"] = 1.0 if det0 > 0 else -1.0
        return NeuroFuzzyDesign(
            self.a1,
            self.a2,
            self.w_to,
            gains,
            k,
            lam_used,
            alpha_b,
            rule,
            l1_rule,
            consts,
            P0,
            tuple(notes),
        )

    def riccati_matrices(self, weights, alpha_b, lambdas, L_sigma, f1, gains):
        """(Abar1, R1, Q1) of eq. 5.27 at rule weights ``weights`` (numeric)."""
        n, w = self.n, np.asarray(weights, dtype=float)
        a1 = sum(wj * a for wj, a in zip(w, self.a1, strict=True))
        a2 = sum(wj * a for wj, a in zip(w, self.a2, strict=True))
        Abar = identifier_matrix(a1, a2) + alpha_b / 2 * np.eye(2 * n)
        l1, l2, l3, l4, l5 = lambdas[:5]
        R = l3 * np.eye(2 * n)
        R[n:, n:] += l2 * self.w_to @ self.w_to.T + (l4 + l5) * np.eye(n)
        Kid = np.hstack([np.diag(gains["Kp_id"]), np.diag(gains["Kd_id"])])
        Q = Kid.T @ Kid / l1 + (L_sigma / l2 + 2 * f1 / l4) * np.eye(2 * n)
        return Abar, R, Q

    # ------------------------------------------------------------------ the derivation
    def _derive(self) -> dict[str, Any]:
        n, R = self.n, self.rules
        defs: list[tuple[sp.Symbol, sp.Expr]] = []

        def let(name: str, expr: sp.Expr) -> sp.Symbol:
            sym = sp.Symbol(f"{_PREFIX}{name}", real=True)
            defs.append((sym, sp.sympify(expr)))
            return sym

        # the rule weights through named memberships and firing strengths, so that every
        # membership is evaluated once (eq. 5.7)
        rb = self.ts.rule_base
        names = {s.name: s for s in self.model.states}
        mus = {p.variable: [let(f"mu_{p.variable}_{lab}", e) for lab, e in
                            zip(p.labels, p.exprs(names[p.variable]), strict=True)]
               for p in rb.partitions}  # fmt: skip
        w = [let(f"w_{k + 1}", e) for k, e in enumerate(rb.firing_from(mus))]
        alpha = [let(f"alpha_{j + 1}", a) for j, a in enumerate(rb.alpha_from(w))]
        xh = list(self.xhat)
        sig = [let(f"sigma_{i + 1}", sigma(xh[n + i])) for i in range(n)]
        # the measured state: positions, and velocities from the plant or the STA (eq. 6.3)
        x = list(self.xa) + list(self.vmeas)
        delta_id = [x[i] - xh[i] for i in range(2 * n)]
        ref = list(self.r) + list(self.rd)
        delta_tr = [xh[i] - ref[i] for i in range(2 * n)]
        G = self.gain_syms
        kid = [G["Kp_id"][i] * delta_id[i] + G["Kd_id"][i] * delta_id[n + i] for i in range(n)]
        ktr = [G["Kp_tr"][i] * delta_tr[i] + G["Kd_tr"][i] * delta_tr[n + i] for i in range(n)]
        Wsig = [let(f"Wsigma_{i + 1}", sum(alpha[j] * sum(self.W[j][i, l] * sig[l]
                                                          for l in range(n))
                                           for j in range(R)))
                for i in range(n)]  # fmt: skip
        v = sp.Matrix([-Wsig[i] - kid[i] - ktr[i] for i in range(n)])
        u_expr = sp.Matrix(self.g_plus) * v
        u = [let(f"u_{k + 1}", u_expr[k]) for k in range(self.model.n_inputs)]
        gu = sp.Matrix(self.g) * sp.Matrix(u)
        a1 = [_blend(alpha, [float(a[i, i]) for a in self.a1]) for i in range(n)]
        a2 = [_blend(alpha, [float(a[i, i]) for a in self.a2]) for i in range(n)]
        dxhat = [xh[n + i] for i in range(n)] + [
            a1[i] * xh[i] + a2[i] * xh[n + i] + Wsig[i] + gu[i] for i in range(n)
        ]
        # B1^T P1 Delta_id: the velocity rows of P1 times the identification error
        pd = [let(f"P1delta_{i + 1}", sum(self.P[n + i, k] * delta_id[k] for k in range(2 * n)))
              for i in range(n)]  # fmt: skip
        aB, l1, l2, l3, l4, l5, Ls, f1 = self.c[:8]
        # the learning law's factors, named so that each product is formed once
        gain_j = [let(f"learn_{j + 1}", sp.Rational(1, 2) * self.k[j] * alpha[j]) for j in range(R)]
        leak = let("leak", aB / 2)
        dW = []
        for j in range(R):
            row = [let(f"learn_{j + 1}_{i + 1}", gain_j[j] * pd[i]) for i in range(n)]
            dW.append(
                sp.ImmutableMatrix(
                    n,
                    n,
                    lambda i, l, j=j, row=row: (
                        row[i] * sig[l] + leak * (_num(self.w_to[i, l]) - self.W[j][i, l])
                    ),
                )
            )
        N2 = 2 * n
        Abar = sp.zeros(N2, N2)
        for i in range(n):
            Abar[i, n + i] = 1
            Abar[n + i, i] = a1[i]
            Abar[n + i, n + i] = a2[i]
        Abar += aB / 2 * sp.eye(N2)
        wbar = self.w_to @ self.w_to.T
        Rm = l3 * sp.eye(N2)
        for i in range(n):
            for j in range(n):
                Rm[n + i, n + j] += l2 * _num(wbar[i, j]) + (l4 + l5) * (1 if i == j else 0)
        Kid = sp.zeros(n, N2)
        for i in range(n):
            Kid[i, i], Kid[i, n + i] = G["Kp_id"][i], G["Kd_id"][i]
        Q = Kid.T * Kid / l1 + (Ls / l2 + 2 * f1 / l4) * sp.eye(N2)
        P = sp.Matrix(self.P)
        dP = -(P * Abar + Abar.T * P + P * Rm * P + Q)
        dP = sp.ImmutableMatrix(N2, N2, lambda i, j: sp.expand(dP[min(i, j), max(i, j)]))
        self._defs = tuple(defs)
        margin = self.c[8] * self.det_g
        return {"u": u, "dxhat": dxhat, "dW": dW, "dP": dP, "margin": margin}

    @property
    def intermediates(self) -> tuple[tuple[sp.Symbol, sp.Expr], ...]:
        return self._defs

    # ------------------------------------------------------------------ the Controller protocol
    @property
    def signals(self) -> tuple[Signal, ...]:
        """x (plant state), r (reference positions x_ref,a) and rd = r' (x_ref,b, eq. 5.24).
        With STA velocities the controller reads only the positions of x."""
        what = "plant state" + (" (only the positions are read)" if self.gamma else "")
        return (
            signal_vector("x", self.model.states, Role.PLANT_STATE, what),
            signal_vector("r", list(self.r), Role.REFERENCE, "reference positions x_ref,a"),
            signal_vector(
                "rd",
                list(self.rd),
                Role.REFERENCE_DOT,
                "reference velocities x_ref,b = d/dt x_ref,a",
            ),
        )

    @property
    def parameters(self) -> tuple[ArgSpec, ...]:
        """c (constants), gains (K_p,tr, K_d,tr, K_p,id, K_d,id diagonals), k, p (model)."""
        gains = [s for key in ("Kp_tr", "Kd_tr", "Kp_id", "Kd_id") for s in self.gain_syms[key]]
        sta = (
            (
                ArgSpec(
                    "sta_k",
                    sp.ImmutableMatrix(self.sta_k),
                    "vector",
                    "STA gains per position channel: k1, k2, b (eq. 6.3)",
                ),
            )
            if self.sta_k
            else ()
        )
        return (
            ArgSpec("c", self.c, "vector", "constants: " + ", ".join(CONSTANT_NAMES)),
            ArgSpec(
                "gains",
                sp.ImmutableMatrix(gains),
                "vector",
                "diagonals of K_p,tr, K_d,tr, K_p,id, K_d,id (eq. 5.29)",
            ),
            ArgSpec("k", self.k, "vector", "learning gains k_j (eq. 5.32)"),
            ArgSpec(
                "p",
                sp.ImmutableMatrix(self.p),
                "vector",
                "model parameters: " + ", ".join(s.name for s in self.p),
            ),
            *sta,
        )

    @property
    def state_blocks(self) -> tuple[StateBlock, ...]:
        """xhat (identifier state), W (W^[1]..W^[R] stacked, row-major), P1 (packed)."""
        law, n, R = self._law, self.n, self.rules
        Wstack = sp.ImmutableMatrix(sp.Matrix.vstack(*[sp.Matrix(w) for w in self.W]))
        dWstack = sp.ImmutableMatrix(sp.Matrix.vstack(*[sp.Matrix(w) for w in law["dW"]]))
        return (
            StateBlock(
                ArgSpec("xhat", self.xhat, "vector", "identifier state xhat = [xhat_a; xhat_b]"),
                sp.ImmutableMatrix(law["dxhat"]),
                derivative_doc="Neuro-fuzzy identifier (eq. 5.20).",
            ),
            StateBlock(
                ArgSpec(
                    "W",
                    Wstack,
                    "matrix",
                    f"DNN weights W^[1]..W^[{R}] stacked ({n} x {n} each, row-major)",
                ),
                dWstack,
                derivative_doc="Learning law (eq. 5.32).",
            ),
            StateBlock(
                ArgSpec(
                    "P1",
                    self.P,
                    "symmetric",
                    f"Riccati state P1, {2 * n} x {2 * n} symmetric, packed",
                ),
                law["dP"],
                positive_definite=True,
                derivative_doc="Riccati differential equation of eq. 5.27 as printed, "
                "integrated forward.",
            ),
            *((sta_block("sta", self.xa, self.gamma, self.sta_k),) if self.gamma else ()),
        )

    @property
    def output(self) -> ArgSpec:
        return ArgSpec(
            "u",
            sp.ImmutableMatrix(self._law["u"]),
            "vector",
            "control input: " + ", ".join(s.name for s in self.model.inputs),
        )

    @property
    def output_doc(self) -> str:
        return (
            "Neuro-fuzzy control u = g^+ (-sum_j alpha_j W^j sigma(xhat) - K_id Delta_id "
            "- K_tr Delta_tr) (eq. 5.29)."
        )

    def extra_functions(self) -> tuple[FunctionSpec, ...]:
        """``alpha(x)`` and the domain margin of g^+ (role ``domain``)."""
        out = ArgSpec(
            "margin",
            sp.ImmutableMatrix([self._law["margin"]]),
            "vector",
            "sgn(det g(x_a(0))) det g(x_a)",
        )
        return (
            weights_function(self.ts, self.signals[0].arg),
            FunctionSpec(
                DOMAIN_FUNCTION,
                self.arguments(),
                (out,),
                f"Where g^+ of eq. 5.29 exists: det g = {self.det_g} keeps its sign.",
                self.intermediates,
                role=DOMAIN_ROLE,
            ),
        )

    # ------------------------------------------------------------------ numbers
    def _need(self) -> NeuroFuzzyDesign:
        if self.design is None:
            raise ModelgenError(f"controller {self.name}: structure only (no design)")
        return self.design

    def parameter_values(self) -> dict[str, np.ndarray]:
        d = self._need()
        c = [
            d.alpha_b,
            *d.lambdas[:5],
            d.constants["L_sigma"],
            d.constants["f1"],
            d.constants["g_sign"],
        ]
        gains = np.concatenate([d.gains[k] for k in ("Kp_tr", "Kd_tr", "Kp_id", "Kd_id")])
        pv = self.context.parameter_values
        out = {
            "c": np.array(c),
            "gains": gains,
            "k": d.k,
            "p": np.array([pv[s.name] for s in self.p], dtype=float),
        }
        if self.sta_k:
            out["sta_k"] = np.array([[g["k1"], g["k2"], g["b"]] for g in self.sta_gains()]).ravel()
        return out

    def sta_gains(self) -> list[dict[str, float]]:
        """Per position channel: k1, k2 as given, b from ``sta_resolution`` (s(delta) = 0.99,
        :func:`modelgen.controllers.sta.sigmoid_slope`: the thesis prints no b)."""
        v, n = self.values or {}, self.n
        k1, k2 = v.get("sta_k1"), v.get("sta_k2")
        if k1 is None or k2 is None or len(k1) != n or len(k2) != n:
            raise ModelgenError(f"case {self.name}: velocities = 'sta' needs sta_k1 and sta_k2, "
                                f"{n} entries each (one per position)")  # fmt: skip
        if min(k1) <= 0 or min(k2) <= 0:
            raise ModelgenError(f"case {self.name}: the STA gains k1, k2 must be positive")
        b = sigmoid_slope(v.get("sta_resolution") or 1e-3)
        return [{"k1": a, "k2": c, "b": b} for a, c in zip(k1, k2, strict=True)]

    def initial_state(self) -> dict[str, np.ndarray]:
        d = self._need()
        x0 = (self.values or {}).get("xhat0")
        if x0 is not None and len(x0) != 2 * self.n:
            raise ModelgenError(f"case {self.name}: xhat0 needs {2 * self.n} entries")
        out = {
            "xhat": np.zeros(2 * self.n) if x0 is None else np.array(x0, dtype=float),
            "W": np.concatenate([self.initial_weights().ravel()] * self.rules),
            "P1": np.array(pack(d.P1_0), dtype=float),
        }
        if self.gamma:
            g1 = (self.values or {}).get("sta_x0")
            if g1 is None:
                g1 = self.context.case_x0(self.name)[: self.n]
            if len(g1) != self.n:
                raise ModelgenError(f"case {self.name}: sta_x0 needs {self.n} entries")
            out["sta"] = np.array([[g, 0.0] for g in g1], dtype=float).ravel()
        return out

    def initial_weights(self) -> np.ndarray:
        """W^[j](0): ``W0`` when given (section 6.5 prints W_o^[i] apart from W_to^[i]),
        else W_to (section 5.7)."""
        w0 = (self.values or {}).get("W0")
        if w0 is None:
            return self.w_to
        w0 = np.asarray(w0, dtype=float)
        if w0.shape != self.w_to.shape:
            raise ModelgenError(f"case {self.name}: W0 must be {self.n} x {self.n}, got "
                                f"{w0.shape[0]} x {w0.shape[1]}")  # fmt: skip
        return w0

    def example_inputs(self) -> dict[str, list[float]]:
        out = super().example_inputs()
        n = self.n
        out["c"] = [0.3, 1e4, 1.0, 1.0, 1.0, 1.0, 1e-6, 1e-6, -1.0]
        out["gains"] = [100.0] * n + [10.0] * n + [5.0] * n + [5.0] * n
        out["k"] = [50.0] * self.rules
        out["W"] = np.concatenate([np.eye(n).ravel()] * self.rules).tolist()
        if self.context is not None:
            pv = self.context.parameter_values
            out["p"] = [pv[s.name] for s in self.p]
        if self.sta_k:
            out["sta_k"] = [40.0, 60.0, 100.0] * n
            out["sta"] = [0.1, 0.05] * n
        return out

    def structure(self) -> dict[str, Any]:
        return {
            "rules": self.rules,
            "A1": [np.diag(a).tolist() for a in self.a1],
            "A2": [np.diag(a).tolist() for a in self.a2],
            "W_to": self.w_to.tolist(),
        }

    # ------------------------------------------------------------------ verification hooks
    def run_metrics(self, run: CaseRun) -> dict[str, Any]:
        """The identification error ||Delta_id|| (at 7 s, when it settles within
        :data:`IDENTIFICATION_BAND` of its peak), the weight norms of figs. 5.8, the tracking
        error of the identifier ||Delta_tr|| and the ultimate bounds of eqs. 5.30-5.31 with the
        run's P1 and the P2 of eq. 5.28 integrated along the run's weights."""
        s = run.samples
        t, x, xh = s["t"], s["x"], s["xhat"]
        ok = np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(xh), axis=1)
        t, x, xh = t[ok], x[ok], xh[ok]
        did = np.linalg.norm(x - xh, axis=1)
        peak = float(did.max()) if len(did) else 0.0
        wn = np.column_stack(list(self.weight_norms({"W": s["W"][ok]}).values()))
        out: dict[str, Any] = {
            "identification_error_peak": peak,
            "identification_error_final": float(did[-1]) if len(did) else None,
            "identification_error_at_7s": (
                float(np.interp(7.0, t, did)) if len(t) and t[-1] >= 7.0 else None
            ),
            "t_identification_converged": settling_time(t, did, IDENTIFICATION_BAND * peak)
            if len(t)
            else None,
            "identification_band": IDENTIFICATION_BAND * peak,
            # the claim's reading: max ||Delta_id|| / peak from 1.25 x 7 s on
            "identification_error_relative_after_7s": (
                float(did[t >= CLAIM_TIME_S * 1.25].max() / peak)
                if peak > 0 and t[-1] >= CLAIM_TIME_S * 1.25
                else None
            ),
            "weight_norms": {
                f"W{j + 1}": {"final": float(wn[-1, j]), "max": float(wn[:, j].max())}
                for j in range(self.rules)
            }
            if len(t)
            else {},
        }
        ref = self._reference_at(t)
        if ref is not None:
            dtr = np.linalg.norm(xh - ref, axis=1)
            out["identifier_tracking_error_final"] = float(dtr[-1])
            out["identifier_tracking_error_limsup_sq"] = float(np.max(dtr[t >= 0.75 * t[-1]] ** 2))
        out["identification_error_limsup_sq"] = float(np.max(did[t >= 0.75 * t[-1]] ** 2))
        out["bounds"] = self.ultimate_bounds(run, t, ok, ref)
        if self.gamma and len(t):
            out["sta"] = self.sta_metrics(t, x, np.asarray(s["sta"])[ok])
            out["sta_t_converged_max"] = out["sta"]["t_converged_max"]
        return out

    def sta_metrics(self, t: np.ndarray, x: np.ndarray, gamma: np.ndarray) -> dict[str, Any]:
        """Per position channel, by the chapter 6 rule of
        :func:`modelgen.controllers.sta_discrete.judge`: the time from which the velocity
        estimate gamma2 stays within max(10 % of the peak |x_b|, 4 x the error's RMS over the
        run's second half) (``t_converged``), the RMS estimate error from then on
        (``chattering_rms``), the peak estimate error and the peak acceleration."""
        n, out = self.n, {"t_converged": {}, "chattering_rms": {}, "peak_error": {},
                          "band": {}, "max_acceleration": {}}  # fmt: skip
        for i, s in enumerate(self.xa):
            v, err = x[:, n + i], gamma[:, 2 * i + 1] - x[:, n + i]
            band = settle_band(err, float(np.abs(v).max()))
            tc = converged_at(t, err, band)
            out["t_converged"][s.name] = tc
            out["chattering_rms"][s.name] = chattering(t, err, tc)
            out["peak_error"][s.name] = float(np.abs(err).max())
            out["band"][s.name] = band
            # eq. 6.3 bounds |gamma2'| by k2: an estimate cannot follow a faster acceleration
            # (sampled, so a lower estimate of the peak)
            acc = np.abs(np.gradient(v, t)) if len(t) > 1 else np.zeros(1)
            out["max_acceleration"][s.name] = float(acc.max())
        tcs = list(out["t_converged"].values())
        out["t_converged_max"] = None if None in tcs else float(max(tcs))
        out["rule"] = ("converged: |gamma2 - x_b| within max(10 % of max |x_b|, 4 x its RMS over "
                       "the second half) for good (sta_discrete.settle_band); chattering_rms: the "
                       "RMS of gamma2 - x_b from then on; max_acceleration: max |x_b'| on the "
                       "samples, against |gamma2'| <= k2 (eq. 6.3)")  # fmt: skip
        out["gains"] = dict(zip((s.name for s in self.xa), self.sta_gains(), strict=True))
        # the same run's positions through the discrete STA, explicit and implicit
        # (docs/thrusters.md, "Implicit STA")
        out["discretisations"] = replay_channels(
            t, x[:, :n], x[:, n : 2 * n], [s.name for s in self.xa], self.sta_gains(),
            np.asarray(gamma[0], dtype=float).reshape(n, 2))  # fmt: skip
        return out

    def weight_norms(self, blocks: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """||W^[j]||_F over a run's samples (Fig. 5.8), from the sampled state blocks."""
        W = np.asarray(blocks["W"]).reshape(-1, self.rules, self.n, self.n)
        return {f"W^[{j + 1}]": np.linalg.norm(W[:, j], axis=(1, 2)) for j in range(self.rules)}

    def _reference_at(self, t: np.ndarray) -> np.ndarray | None:
        sig = self.context.reference_t if self.context is not None else None
        if sig is None:
            return None
        from modelgen.controllers.signals import TIME

        f = sp.lambdify(TIME, [*sig.exprs, *sig.first], modules="numpy")
        return np.column_stack([np.broadcast_to(np.asarray(v, dtype=float), t.shape)
                                for v in f(t)])  # fmt: skip

    def p2_matrices(self, weights) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Abar2, R2, Q2) of eq. 5.28 at rule weights ``weights``: Abar2 = A - B1 K_tr +
        alpha_B / 2 I, R2 = Lambda_1 + B2 (Lambda_6 + Lambda_7) B2^T + B1 A1 Lambda_8 A1^T B1^T
        + B1 A2 Lambda_8 A2^T B1^T + B1 Lambda_9 B1^T, Q2 = (2 eps1 L-bar_sigma / lambda_3
        + 4 f1 / lambda_4) I (Lambda_i = lambda_i I). With B1 = [0; I] the B1 X B1^T terms are
        X in the lower right block, which is how they are formed (the P2 run calls this at every
        right-hand side evaluation)."""
        c = self._p2_constants()
        n = self.n
        w = np.asarray(weights, dtype=float)
        a1 = np.tensordot(w, c["A1"], axes=1)
        a2 = np.tensordot(w, c["A2"], axes=1)
        Abar = c["Abar_fixed"].copy()
        Abar[n:, :n] += a1
        Abar[n:, n:] += a2
        R = c["R_fixed"].copy()
        R[n:, n:] += c["l8"] * (a1 @ a1.T + a2 @ a2.T)
        return Abar, R, c["Q"]

    def _p2_constants(self) -> dict[str, Any]:
        """The weight-independent parts of :meth:`p2_matrices`, computed once."""
        if getattr(self, "_p2_cache", None) is None:
            d, v, n = self._need(), self.values, self.n
            Ktr = np.hstack([np.diag(d.gains["Kp_tr"]), np.diag(d.gains["Kd_tr"])])
            B1 = np.vstack([np.zeros((n, n)), np.eye(n)])
            B2 = np.vstack([np.eye(n), np.zeros((n, n))])
            l1, _l2, l3, l4, _l5, l6, l7, l8, l9 = d.lambdas
            top = np.hstack([np.zeros((n, n)), np.eye(n)])  # the identifier's [0, I] rows
            fixed = np.vstack([top, np.zeros((n, 2 * n))])
            self._p2_cache = {
                "A1": np.asarray(self.a1, dtype=float),
                "A2": np.asarray(self.a2, dtype=float),
                "Abar_fixed": fixed - B1 @ Ktr + d.alpha_b / 2 * np.eye(2 * n),
                "R_fixed": l1 * np.eye(2 * n) + (l6 + l7) * B2 @ B2.T + l9 * B1 @ B1.T,
                "l8": l8,
                "Q": (2 * v["eps1"] * v["L_sigma_bar"] / l3 + 4 * d.constants["f1"] / l4)
                * np.eye(2 * n),
            }
        return self._p2_cache

    def gamma_xi(self) -> float:
        """gamma_xi of eq. 5.23 for xi = g(x_a) tau_E with |tau_E,k| <= disturbance_bound:
        bound^2 max ||g 1||^2 over a grid of the positions g depends on."""
        b = float(self.values["disturbance_bound"])
        pv = self.context.parameter_values
        g = self.g.xreplace({s: pv[s.name] for s in self.p})
        deps = sorted(g.free_symbols, key=lambda s: s.name)
        f = sp.lambdify(deps, g * sp.ones(g.cols, 1), modules="numpy")
        grids = np.meshgrid(*[np.linspace(-np.pi, np.pi, 73)] * len(deps)) if deps else []
        pts = zip(*[gr.ravel() for gr in grids], strict=True) if deps else [()]
        return b * b * max(float(np.sum(np.asarray(f(*p), dtype=float) ** 2)) for p in pts)

    def ultimate_bounds(
        self, run: CaseRun, t: np.ndarray, ok: np.ndarray, ref: np.ndarray | None
    ) -> dict[str, Any]:
        """eqs. 5.30-5.31: delta / min_t lambda_min(P_i), delta = 2 sum_j eps / k_j +
        beta / alpha_B (eps = eps1: modelgen's reading of the unnamed bound on W0 - W_to;
        f~0 = 0, so the bounds are lower estimates of the printed ones)."""
        d, v = self._need(), self.values
        l = d.lambdas
        gref_b = float(np.max(np.sum(ref[:, self.n :] ** 2, axis=1))) if ref is not None else 0.0
        gref_a = float(v["gamma_ref_a"])
        gxi = self.gamma_xi()
        beta = (
            2 * v["eps1"] * v["L_sigma_bar"] * gref_a / l[2]
            + 4 * (d.constants["f1"] * gref_a / l[3] + gxi / l[4])
            + gref_b / l[5]
            + gref_b / l[6]
            + gref_a / l[7]
            + gref_b / l[7]
            + v["L_sb"] * gref_b / l[8]
        )
        delta = 2 * float(np.sum(v["eps1"] / d.k)) + beta / d.alpha_b
        # min_t lambda_min(P1): the verifier's monitor of the block, over the same samples
        p1_min = run.metrics.get("min_eig_P1")
        p2 = self.integrate_p2(t, run.samples["x"][ok])
        out = {
            "delta": delta,
            "beta": beta,
            "gamma_xi": gxi,
            "gamma_ref_b": gref_b,
            "min_eig_P1": p1_min,
            "P2": p2,
            "eq_5_30": delta / p1_min if p1_min and p1_min > 0 else None,
            "eq_5_31": (delta / p2["min_eig"] if p2.get("min_eig") and p2["min_eig"] > 0 else None),
            "rule": "eps = eps1, f~0 = 0, gamma_ref = gamma_ref,a, gamma_ref,b = max "
            "||x_ref,b(t)||^2 on the run, gamma_xi from disturbance_bound",
        }
        return out

    def integrate_p2(self, t: np.ndarray, x: np.ndarray) -> dict[str, Any]:
        """P2 of eq. 5.28 as printed, integrated forward along the run's rule weights
        (linear between samples) from its attracting equilibrium at t = 0."""
        from scipy.integrate import solve_ivp

        if len(t) < 2:
            return {"status": "not_run"}
        names = [s.name for s in self.model.states]
        alpha = np.asarray(self.ts.rule_base.alpha(
            {p.variable: x[:, names.index(p.variable)] for p in self.ts.rule_base.partitions}),
            dtype=float)  # fmt: skip
        N = 2 * self.n
        A0, R0, Q0 = self.p2_matrices(alpha[:, 0])
        P0 = attracting_equilibrium(A0, R0, Q0)
        if P0 is None:
            H = np.block([[A0, R0], [-Q0, -A0.T]])
            return {
                "status": "no_equilibrium_at_t0",
                "hamiltonian_min_abs_real": float(np.abs(np.linalg.eigvals(H).real).min()),
                "why": "eq. 5.28's equilibrium equation has no positive definite solution "
                "at the initial weights (its Hamiltonian has eigenvalues on the "
                "imaginary axis), so there is no P2 to start from and eq. 5.31 has "
                "no value",
            }

        # A1, A2 of eq. 5.28 at every sample; the weights are linear between samples, and so
        # are A1 and A2 (linear in the weights): the solver's calls (one every few ms of the
        # run, the weights' kinks at every sample keep LSODA's steps short) only interpolate
        c = self._p2_constants()
        n = self.n
        a1s = np.tensordot(alpha.T, c["A1"], axes=1)
        a2s = np.tensordot(alpha.T, c["A2"], axes=1)
        abars = np.repeat(c["Abar_fixed"][None], len(t), axis=0)
        abars[:, n:, :n] += a1s
        abars[:, n:, n:] += a2s
        da1, da2, dabar = np.diff(a1s, axis=0), np.diff(a2s, axis=0), np.diff(abars, axis=0)
        last = len(t) - 1

        def matrices(tt):
            k = min(max(int(np.searchsorted(t, tt, side="right")), 1), last)
            f = min(max((tt - t[k - 1]) / (t[k] - t[k - 1]), 0.0), 1.0)
            a1 = a1s[k - 1] + f * da1[k - 1]
            a2 = a2s[k - 1] + f * da2[k - 1]
            R = c["R_fixed"].copy()
            R[n:, n:] += c["l8"] * (a1 @ a1.T + a2 @ a2.T)
            return abars[k - 1] + f * dabar[k - 1], R, c["Q"]

        def rhs(tt, p):
            A, R, Q = matrices(tt)
            P = p.reshape(N, N)
            return (-(P @ A + A.T @ P + P @ R @ P + Q)).ravel()

        sol = solve_ivp(rhs, (t[0], t[-1]), P0.ravel(), method="LSODA", t_eval=t,
                        rtol=1e-8, atol=1e-14)  # fmt: skip
        eig = [np.linalg.eigvalsh(0.5 * (c.reshape(N, N) + c.reshape(N, N).T))
               for c in sol.y.T]  # fmt: skip
        return {
            "status": "ok" if sol.success else "integration_failed",
            "min_eig": float(min(e[0] for e in eig)) if eig else None,
            "max_eig": float(max(e[-1] for e in eig)) if eig else None,
            "P2_0_eig": np.linalg.eigvalsh(P0).tolist(),
        }

    def checks(self, run: CaseRun) -> list[CaseCheck]:
        """As printed: eq. 5.27's behaviour is established and reported (a finding).
        Well-posed: P1 stays positive definite and bounded over the horizon."""
        m = run.metrics
        if self.mode == "as-printed":
            established = m["status"] in ("ok", "finite_escape", "lost_positive_definiteness",
                                          "left_domain")  # fmt: skip
            what = (
                "P1 stays positive definite and bounded"
                if m["status"] == "ok"
                else f"{m['status'].replace('_', ' ')} at t = {m['t_event']:.4g} s"
            )
            return [
                CaseCheck(
                    "behaviour_reported",
                    established,
                    f"eq. 5.27 with Lambda_i = I: {what}",
                    "as-printed RDE behaviour reported (finding)",
                )
            ]
        ok = m["status"] == "ok" and (m.get("min_eig_P1") or 0) > 0
        return [
            CaseCheck(
                "positive_definite_bounded",
                ok,
                f"status {m['status']}; eig P1 in [{_g(m.get('min_eig_P1'))}, "
                f"{_g(m.get('max_eig_P1'))}] with lambda_1 = {self._need().lambdas[0]:.4g}",
                "well-posed eq. 5.27 keeps P1 positive definite and bounded",
            )
        ]

    def scenario_entries(self, run: CaseRun | None) -> dict[str, Any]:
        """``riccati`` (status, t_event, eig range of P1) and ``bounds`` (eqs. 5.30-5.31) of
        the case with ``report_entries``: the JSON contract of the chapter 5 report."""
        if not (self.values or {}).get("report_entries") or run is None:
            return {}
        m = run.metrics
        b = m.get("bounds", {})
        sta = {"sta": m["sta"]} if "sta" in m else {}
        return {
            **sta,
            "riccati": {
                "status": m["status"],
                "t_event": m.get("t_event"),
                "eig_min": m.get("min_eig_P1"),
                "eig_max": m.get("max_eig_P1"),
            },
            "bounds": {
                "eq_5_30": b.get("eq_5_30"),
                "eq_5_31": b.get("eq_5_31"),
                "delta": b.get("delta"),
                "measured_identification_limsup_sq": m.get("identification_error_limsup_sq"),
                "measured_tracking_limsup_sq": m.get("identifier_tracking_error_limsup_sq"),
            },
        }

    def report(self) -> dict[str, Any]:
        out = self._need().to_dict()
        out["g"] = str(self.g)
        out["det_g"] = str(self.det_g)
        out["g_plus"] = str(self.g_plus)
        return out


def _g(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.4g}"


def _num(v: float) -> sp.Expr:
    return sp.Integer(int(v)) if float(v).is_integer() else sp.Float(v)


def _blend(alpha: Sequence[sp.Symbol], values: Sequence[float]) -> sp.Expr:
    """sum_j alpha_j v_j, or v when every rule has the same v (the alpha_j sum to one)."""
    if all(v == values[0] for v in values):
        return _num(values[0])
    return sum(a * _num(v) for a, v in zip(alpha, values, strict=True))
