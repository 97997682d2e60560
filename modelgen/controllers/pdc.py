"""LMI baselines for Takagi-Sugeno systems: parallel distributed compensation (PDC).

Convention (used everywhere in modelgen): the PDC state feedback is

    u = - sum_i alpha_i(z) K_i x            (tracking: x is the error Delta)

The thesis (section 3.5) prints ``tau = + K_LMI Delta``; its printed gains only stabilise the local
models with the minus sign (see docs/errata.md).

Closed loop: x' = sum_i sum_j alpha_i alpha_j (A_i - B_i K_j) x. With X = P^-1 and M_i = K_i X the
Lyapunov conditions become linear in (X, M_i). Writing

    Gamma_ij = He(A_i X - B_i M_j) + 2 a X,      He(S) = S + S^T,

the conditions implemented here are

* Tanaka & Wang (2001, Thm 9.2 style, common Lyapunov matrix):
  ``Gamma_ii < 0`` for every i and ``Gamma_ij + Gamma_ji <= 0`` for every pair i < j (imposed
  with the same margin as the strict ones, slightly conservative, and over every pair, i.e.
  without using which rules can fire together);
* Tuan, Apkarian, Narikiyo & Yamamoto (2001), relaxed:
  ``Gamma_ii < 0`` and ``2/(r-1) Gamma_ii + Gamma_ij + Gamma_ji < 0`` for every i != j
  (r the number of local models);

and, dually, for the observer ``xhat' = sum_i alpha_i (A_i xhat + B_i u + L_i (y - C_i xhat))``
with N_i = P L_i: ``He(P A_i - N_i C_j) + 2 a P`` in place of Gamma_ij.

``a >= 0`` is a decay rate: V = x^T P x then satisfies V' <= -2 a V. cvxpy has no strict
inequalities, so every ``< 0`` is imposed as ``<= -margin I`` and ``P > 0`` as ``X >= I`` (the
conditions are homogeneous in (X, M), so this normalisation loses nothing). Gains are bounded by
``||M_i||_2 <= gain_bound``, which with ``X >= I`` gives ``||K_i||_2 <= gain_bound``; without a
bound the decay rate of a controllable family is unbounded.

Every LMI block is built explicitly symmetric. Every solve is re-checked in numpy (eigenvalues of
the very same blocks, evaluated at the solution) before it is called feasible, and an infeasible
problem is a reported result (``status="infeasible"``), never an exception.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from modelgen.controllers.base import (
    GAIN_ROLE,
    ArgSpec,
    CaseCheck,
    Controller,
    DesignContext,
    FunctionSpec,
    LMIStep,
    Signal,
)
from modelgen.controllers.registry import register_kind
from modelgen.controllers.schema import (
    Choice,
    Field,
    Flag,
    Matrices,
    Number,
    SchemaError,
    Text,
    Vector,
    WordOrNumber,
)
from modelgen.controllers.tracking import (
    reference_symbols,
    tracking_signals,
    tracking_target,
    weights_function,
)
from modelgen.errors import ModelgenError

__all__ = [
    "LMIResult",
    "PDCController",
    "printed_gain_norms",
    "case_gain_bound",
    "pdc_blocks",
    "observer_blocks",
    "solve_pdc",
    "max_decay_pdc",
    "solve_observer",
    "max_decay_observer",
    "certify_gains",
    "certified_decay_rate",
    "check_pdc_conditions",
]

_RELAXATIONS = ("tanaka-wang", "tuan2001")
DEFAULT_MARGIN = 1e-6
#: Stopping rule of the decay-rate bisections: the bracket [a, hi] (a feasible, hi infeasible)
#: is narrower than DEFAULT_BISECTION_TOL * max(1, a).
DEFAULT_BISECTION_TOL = 1e-3


@dataclass
class LMIResult:
    """The outcome of one LMI design or certification, feasible or not.

    ``gains`` are K_i (state feedback, u = -sum alpha_i K_i x) or L_i (observer); ``lyapunov`` is
    P (= X^-1 for state feedback). ``decay_rate`` is the decay rate certified for the returned
    (P, gains) by an independent numpy check (None when infeasible). ``max_eigenvalue`` is the
    largest eigenvalue over all LMI blocks at the solution (must be < 0).
    """

    method: str
    relaxation: str
    status: str
    feasible: bool
    solver: str
    solve_time_s: float
    gains: list[np.ndarray] | None = None
    lyapunov: np.ndarray | None = None
    decay_rate: float | None = None
    requested_decay_rate: float = 0.0
    gain_bound: float | None = None
    margin: float = DEFAULT_MARGIN
    max_eigenvalue: float | None = None
    solves: int = 1
    message: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary (matrices as nested lists)."""

        def mat(a: np.ndarray | None) -> list | None:
            return None if a is None else np.asarray(a, dtype=float).tolist()

        return {
            "method": self.method,
            "relaxation": self.relaxation,
            "status": self.status,
            "feasible": self.feasible,
            "solver": self.solver,
            "solve_time_s": self.solve_time_s,
            "gains": None if self.gains is None else [mat(k) for k in self.gains],
            "lyapunov": mat(self.lyapunov),
            "decay_rate": self.decay_rate,
            "requested_decay_rate": self.requested_decay_rate,
            "gain_bound": self.gain_bound,
            "margin": self.margin,
            "max_eigenvalue": self.max_eigenvalue,
            "solves": self.solves,
            "message": self.message,
            **self.extra,
        }


# ----------------------------------------------------------------------------- LMI blocks


def _sym(S):
    """The symmetric part, written so it works for numpy arrays and cvxpy expressions."""
    return 0.5 * (S + S.T)


def _he(S):
    return S + S.T


def pdc_blocks(
    A: Sequence[np.ndarray],
    B: Sequence[np.ndarray],
    X,
    M: Sequence,
    decay_rate: float = 0.0,
    relaxation: str = "tanaka-wang",
) -> list[tuple[str, Any]]:
    """The PDC stability LMI blocks (each must be negative definite), named, explicitly symmetric.

    Works on numpy arrays (checking) and cvxpy expressions (solving) alike.
    """
    r = len(A)
    a = float(decay_rate)

    def gamma(i: int, j: int):
        return _he(A[i] @ X - B[i] @ M[j]) + 2.0 * a * X

    return _combined_blocks(r, gamma, "Gamma", relaxation)


def observer_blocks(
    A: Sequence[np.ndarray],
    C: Sequence[np.ndarray],
    P,
    N: Sequence,
    decay_rate: float = 0.0,
    relaxation: str = "tanaka-wang",
) -> list[tuple[str, Any]]:
    """The dual (observer) LMI blocks: ``He(P A_i - N_i C_j) + 2 a P`` combined as in pdc_blocks."""
    r = len(A)
    a = float(decay_rate)

    def gamma(i: int, j: int):
        return _he(P @ A[i] - N[i] @ C[j]) + 2.0 * a * P

    return _combined_blocks(r, gamma, "Omega", relaxation)


def _combined_blocks(r: int, gamma, label: str, relaxation: str) -> list[tuple[str, Any]]:
    """The i-i blocks and the pair blocks of a relaxation, each made explicitly symmetric."""
    blocks: list[tuple[str, Any]] = []
    for i in range(r):
        blocks.append((f"{label}_{i + 1}{i + 1}", _sym(gamma(i, i))))
    if relaxation == "tanaka-wang":
        for i in range(r):
            for j in range(i + 1, r):
                blocks.append((f"{label}_{i + 1}{j + 1}+{label}_{j + 1}{i + 1}",
                               _sym(gamma(i, j) + gamma(j, i))))
    elif relaxation == "tuan2001":
        if r > 1:
            c = 2.0 / (r - 1)
            for i in range(r):
                for j in range(r):
                    if i != j:
                        blocks.append((f"2/(r-1){label}_{i + 1}{i + 1}+{label}_{i + 1}{j + 1}"
                                       f"+{label}_{j + 1}{i + 1}",
                                       _sym(c * gamma(i, i) + gamma(i, j) + gamma(j, i))))
    else:
        raise _unknown_relaxation(relaxation)
    return blocks


# ----------------------------------------------------------------------------- validation


def _unknown_relaxation(relaxation: str) -> ModelgenError:
    return ModelgenError(
        f"unknown LMI relaxation {relaxation!r} (known: {', '.join(_RELAXATIONS)})"
    )


def _as_family(mats: Sequence, name: str, rows: int | None = None, cols: int | None = None):
    out = []
    for k, m in enumerate(mats):
        a = np.asarray(m, dtype=float)
        if a.ndim != 2:
            raise ModelgenError(f"{name}[{k + 1}] must be a matrix, got shape {a.shape}")
        if rows is not None and a.shape[0] != rows:
            raise ModelgenError(f"{name}[{k + 1}] has {a.shape[0]} rows, expected {rows}")
        if cols is not None and a.shape[1] != cols:
            raise ModelgenError(f"{name}[{k + 1}] has {a.shape[1]} columns, expected {cols}")
        if not np.all(np.isfinite(a)):
            raise ModelgenError(f"{name}[{k + 1}] has non-finite entries")
        out.append(a)
    if not out:
        raise ModelgenError(f"{name}: at least one local model is needed")
    return out


def _check_family(A, B):
    A = _as_family(A, "A")
    n = A[0].shape[0]
    A = _as_family(A, "A", n, n)
    if len(B) == 1 and len(A) > 1:
        B = list(B) * len(A)
    B = _as_family(B, "B", n)
    if len(B) != len(A):
        raise ModelgenError(f"{len(A)} A matrices but {len(B)} B matrices")
    m = B[0].shape[1]
    B = _as_family(B, "B", n, m)
    return A, B, n, m


def _max_eig(blocks) -> tuple[float, str]:
    worst, name = -np.inf, ""
    for nm, L in blocks:
        L = np.asarray(L, dtype=float)
        e = float(np.linalg.eigvalsh(0.5 * (L + L.T)).max())
        if e > worst:
            worst, name = e, nm
    return worst, name


# ----------------------------------------------------------------------------- solving


def _solve(problem, solver: str | None) -> tuple[str, str, float]:
    """Solve with Clarabel, falling back to SCS; returns (status, solver, seconds)."""
    import cvxpy as cp

    order = [solver] if solver else ["CLARABEL", "SCS"]
    last_err = ""
    t0 = time.perf_counter()
    for name in order:
        if name not in cp.installed_solvers():
            last_err = f"solver {name} not installed"
            continue
        try:
            problem.solve(solver=name)
        except cp.error.SolverError as err:
            last_err = f"{name}: {err}"
            continue
        status = problem.status
        if status in ("optimal", "optimal_inaccurate", "infeasible", "infeasible_inaccurate"):
            return status, name, time.perf_counter() - t0
        last_err = f"{name}: status {status}"
    return f"solver_error ({last_err})", order[-1], time.perf_counter() - t0


def _pdc_problem(A, B, decay_rate, relaxation, margin, gain_bound, fixed_gains=None):
    import cvxpy as cp

    n, m, r = A[0].shape[0], B[0].shape[1], len(A)
    X = cp.Variable((n, n), symmetric=True)
    cons = [X >> np.eye(n)]
    if fixed_gains is None:
        M = [cp.Variable((m, n)) for _ in range(r)]
    else:
        M = [K @ X for K in fixed_gains]
    for _, L in pdc_blocks(A, B, X, M, decay_rate, relaxation):
        cons.append(L << -margin * np.eye(n))
    t = None
    objective = cp.Minimize(0)
    if fixed_gains is None:
        t = cp.Variable()
        for Mi in M:
            # [[t I_n, M^T], [M, t I_m]] >= 0  <=>  ||M||_2 <= t   (explicitly symmetric block)
            cons.append(cp.bmat([[t * np.eye(n), Mi.T], [Mi, t * np.eye(m)]]) >> 0)
        if gain_bound is not None:
            cons.append(t <= gain_bound)
        objective = cp.Minimize(t)
    return cp.Problem(objective, cons), X, M


def _pdc_once(A, B, decay_rate, relaxation, margin, gain_bound, solver, fixed_gains=None):
    prob, X, M = _pdc_problem(A, B, decay_rate, relaxation, margin, gain_bound, fixed_gains)
    status, used, secs = _solve(prob, solver)
    if not status.startswith("optimal") or X.value is None:
        return status, used, secs, None, None
    Xv = 0.5 * (X.value + X.value.T)
    if fixed_gains is None:
        Kv = [Mi.value @ np.linalg.inv(Xv) for Mi in M]
    else:
        Kv = [np.array(K, dtype=float) for K in fixed_gains]
    return status, used, secs, Xv, Kv


def check_pdc_conditions(
    A: Sequence[np.ndarray],
    B: Sequence[np.ndarray],
    K: Sequence[np.ndarray],
    P: np.ndarray,
    decay_rate: float = 0.0,
    relaxation: str = "tanaka-wang",
) -> float:
    """Largest eigenvalue over all PDC LMI blocks for given gains K_i and Lyapunov matrix P (numpy).

    Negative means (P, K) satisfies the conditions with the given decay rate.
    """
    X = np.linalg.inv(P)
    X = 0.5 * (X + X.T)
    M = [np.asarray(k) @ X for k in K]
    return _max_eig(pdc_blocks(A, B, X, M, decay_rate, relaxation))[0]


def certified_decay_rate(
    A: Sequence[np.ndarray],
    B: Sequence[np.ndarray],
    K: Sequence[np.ndarray],
    P: np.ndarray,
    relaxation: str = "tanaka-wang",
) -> float:
    """The largest decay rate a for which (P, K) satisfies the PDC conditions (closed form).

    Each block is ``L0 + 2 a c X`` with c = 1 (i-i), 2 (Tanaka-Wang pair) or 2/(r-1) + 2 (Tuan
    pair). With the Cholesky factor X = Lx Lx^T, congruence by Lx^-1 turns the block into
    ``Lx^-1 L0 Lx^-T + 2 a c I``, so it is negative definite iff
    ``a < -lambda_max(Lx^-1 L0 Lx^-T) / (2 c)`` (the generalised eigenvalue of (L0, X)).
    Returns the minimum over blocks (negative when the conditions fail at a = 0).
    """
    A, B, _, _ = _check_family(A, B)
    X = np.linalg.inv(P)
    X = 0.5 * (X + X.T)
    M = [np.asarray(k, dtype=float) @ X for k in K]
    base = pdc_blocks(A, B, X, M, 0.0, relaxation)
    r = len(A)
    Lx = np.linalg.cholesky(X)
    Li = np.linalg.inv(Lx)
    best = np.inf
    for name, L0 in base:
        if name.startswith("Gamma_") and "+" not in name:
            c = 1.0
        elif relaxation == "tuan2001":
            c = 2.0 / (r - 1) + 2.0
        else:
            c = 2.0
        S = Li @ L0 @ Li.T
        lam = float(np.linalg.eigvalsh(0.5 * (S + S.T)).max())
        best = min(best, -lam / (2.0 * c))
    return best


def solve_pdc(
    A: Sequence[np.ndarray],
    B: Sequence[np.ndarray],
    decay_rate: float = 0.0,
    relaxation: str = "tanaka-wang",
    gain_bound: float | None = None,
    margin: float = DEFAULT_MARGIN,
    solver: str | None = None,
) -> LMIResult:
    """PDC gains K_i with a common Lyapunov matrix, minimising the gain bound max_i ||M_i||.

    ``decay_rate`` is the requested a (V' <= -2 a V); ``relaxation`` selects Tanaka-Wang or
    Tuan et al. (2001) conditions; ``gain_bound`` optionally caps ||K_i||_2. Infeasibility is a
    result. The returned decay rate is the one certified by :func:`certified_decay_rate`.
    """
    A, B, n, m = _check_family(A, B)
    if decay_rate < 0:
        raise ModelgenError(f"decay rate must be >= 0, got {decay_rate}")
    if relaxation not in _RELAXATIONS:
        raise _unknown_relaxation(relaxation)
    status, used, secs, X, K = _pdc_once(A, B, decay_rate, relaxation, margin, gain_bound, solver)
    return _finish("pdc", relaxation, status, used, secs, X, K, A, B, decay_rate, gain_bound,
                   margin, 1)


def _finish(method, relaxation, status, used, secs, X, K, A, B, decay_rate, gain_bound, margin,
            solves, extra=None) -> LMIResult:
    if X is None:
        infeasible = status.startswith("infeasible")
        return LMIResult(method, relaxation, "infeasible" if infeasible else status, False, used,
                         secs, requested_decay_rate=decay_rate, gain_bound=gain_bound,
                         margin=margin, solves=solves,
                         message="the LMIs are infeasible" if infeasible else status,
                         extra=extra or {})
    P = np.linalg.inv(X)
    P = 0.5 * (P + P.T)
    worst, name = _max_eig(pdc_blocks(A, B, X, [k @ X for k in K], decay_rate, relaxation))
    ok = worst < 0 and np.linalg.eigvalsh(P).min() > 0
    achieved = certified_decay_rate(A, B, K, P, relaxation)
    return LMIResult(
        method, relaxation, "feasible" if ok else "numerically_infeasible", bool(ok), used, secs,
        gains=K, lyapunov=P, decay_rate=achieved if ok else None, requested_decay_rate=decay_rate,
        gain_bound=gain_bound, margin=margin, max_eigenvalue=worst, solves=solves,
        message="" if ok else f"solver said {status} but block {name} has eigenvalue {worst:.3g}",
        extra=extra or {},
    )


def _bisect(feasible, lo: float, hi_start: float, hi_max: float, tol: float, max_iter: int = 40):
    """Largest a in [lo, hi_max] with feasible(a), assuming monotonicity. Returns (a, calls)."""
    calls = 0
    hi = hi_start
    while hi < hi_max:
        calls += 1
        if not feasible(hi):
            break
        lo, hi = hi, 2 * hi
    else:
        calls += 1
        if feasible(hi_max):
            return hi_max, calls
        hi = hi_max
    for _ in range(max_iter):
        if hi - lo <= tol * max(1.0, lo):
            break
        mid = 0.5 * (lo + hi)
        calls += 1
        if feasible(mid):
            lo = mid
        else:
            hi = mid
    return lo, calls


def max_decay_pdc(
    A: Sequence[np.ndarray],
    B: Sequence[np.ndarray],
    gain_bound: float,
    relaxation: str = "tanaka-wang",
    margin: float = DEFAULT_MARGIN,
    tol: float = DEFAULT_BISECTION_TOL,
    decay_max: float = 1e3,
    solver: str | None = None,
) -> LMIResult:
    """PDC gains with the largest decay rate (bisection) under ``||K_i||_2 <= gain_bound``."""
    A, B, n, m = _check_family(A, B)
    if not gain_bound or gain_bound <= 0:
        raise ModelgenError("max_decay_pdc needs a positive gain_bound (the decay is unbounded "
                            "without one)")
    t0 = time.perf_counter()
    base = _pdc_once(A, B, 0.0, relaxation, margin, gain_bound, solver)
    if base[3] is None:
        return _finish("pdc-max-decay", relaxation, base[0], base[1], time.perf_counter() - t0,
                       None, None, A, B, 0.0, gain_bound, margin, 1)

    def feas(a: float) -> bool:
        return _pdc_once(A, B, a, relaxation, margin, gain_bound, solver)[3] is not None

    a, calls = _bisect(feas, 0.0, 0.5, decay_max, tol)
    status, used, _, X, K = _pdc_once(A, B, a, relaxation, margin, gain_bound, solver)
    if X is None:  # the last bisection point is feasible by construction; be defensive anyway
        status, used, _, X, K = base
        a = 0.0
    return _finish("pdc-max-decay", relaxation, status, used, time.perf_counter() - t0, X, K, A, B,
                   a, gain_bound, margin, calls + 2)


def certify_gains(
    A: Sequence[np.ndarray],
    B: Sequence[np.ndarray],
    K: Sequence[np.ndarray],
    relaxation: str = "tanaka-wang",
    margin: float = DEFAULT_MARGIN,
    maximise_decay: bool = True,
    tol: float = DEFAULT_BISECTION_TOL,
    solver: str | None = None,
) -> LMIResult:
    """Is there a common P certifying given gains K_i (u = -sum alpha_i K_i x)?

    With ``maximise_decay`` the certified decay rate is maximised by bisection (a generalised
    eigenvalue problem); otherwise plain feasibility at decay 0.
    """
    A, B, n, m = _check_family(A, B)
    K = _as_family(K, "K", m, n)
    if len(K) != len(A):
        raise ModelgenError(f"{len(A)} local models but {len(K)} gains")
    t0 = time.perf_counter()
    base = _pdc_once(A, B, 0.0, relaxation, margin, None, solver, fixed_gains=K)
    if base[3] is None or not maximise_decay:
        return _finish("certify", relaxation, base[0], base[1], time.perf_counter() - t0, base[3],
                       base[4], A, B, 0.0, None, margin, 1)

    def feas(a: float) -> bool:
        return _pdc_once(A, B, a, relaxation, margin, None, solver, fixed_gains=K)[3] is not None

    a, calls = _bisect(feas, 0.0, 0.5, 1e3, tol)
    status, used, _, X, Kv = _pdc_once(A, B, a, relaxation, margin, None, solver, fixed_gains=K)
    if X is None:
        status, used, _, X, Kv = base
        a = 0.0
    return _finish("certify", relaxation, status, used, time.perf_counter() - t0, X, Kv, A, B, a,
                   None, margin, calls + 2)


def solve_observer(
    A: Sequence[np.ndarray],
    C: Sequence[np.ndarray],
    decay_rate: float = 0.0,
    relaxation: str = "tanaka-wang",
    gain_bound: float | None = None,
    margin: float = DEFAULT_MARGIN,
    solver: str | None = None,
    fixed_gains: Sequence[np.ndarray] | None = None,
) -> LMIResult:
    """Observer gains L_i = P^-1 N_i from the dual conditions (common P, decay rate a).

    The estimation error obeys e' = sum_ij alpha_i alpha_j (A_i - L_i C_j) e; V = e^T P e.
    ``||N_i||`` is minimised (and capped by ``gain_bound``, giving ||L_i|| <= gain_bound with
    P >= I). With ``fixed_gains`` the L_i are given (N_i = P L_i) and only a common P is
    sought: the certificate of printed observer gains.
    """
    import cvxpy as cp

    A = _as_family(A, "A")
    n = A[0].shape[0]
    A = _as_family(A, "A", n, n)
    if len(C) == 1 and len(A) > 1:
        C = list(C) * len(A)
    C = _as_family(C, "C", None, n)
    if len(C) != len(A):
        raise ModelgenError(f"{len(A)} A matrices but {len(C)} C matrices")
    p = C[0].shape[0]
    if relaxation not in _RELAXATIONS:
        raise _unknown_relaxation(relaxation)
    if decay_rate < 0:
        raise ModelgenError(f"decay rate must be >= 0, got {decay_rate}")
    P = cp.Variable((n, n), symmetric=True)
    cons = [P >> np.eye(n)]
    if fixed_gains is not None:
        fixed = _as_family(fixed_gains, "L", n, p)
        N = [P @ Li for Li in fixed]
        objective = cp.Minimize(0)
    else:
        N = [cp.Variable((n, p)) for _ in A]
        t = cp.Variable()
        for Ni in N:
            cons.append(cp.bmat([[t * np.eye(p), Ni.T], [Ni, t * np.eye(n)]]) >> 0)
        if gain_bound is not None:
            cons.append(t <= gain_bound)
        objective = cp.Minimize(t)
    for _, L in observer_blocks(A, C, P, N, decay_rate, relaxation):
        cons.append(L << -margin * np.eye(n))
    prob = cp.Problem(objective, cons)
    status, used, secs = _solve(prob, solver)
    if not status.startswith("optimal") or P.value is None:
        infeasible = status.startswith("infeasible")
        return LMIResult("observer", relaxation, "infeasible" if infeasible else status, False,
                         used, secs, requested_decay_rate=decay_rate, gain_bound=gain_bound,
                         margin=margin, message="the LMIs are infeasible" if infeasible else status)
    Pv = 0.5 * (P.value + P.value.T)
    Lg = (fixed if fixed_gains is not None else
          [np.linalg.solve(Pv, Ni.value) for Ni in N])
    worst, name = _max_eig(observer_blocks(A, C, Pv, [Pv @ L for L in Lg], decay_rate, relaxation))
    ok = worst < 0 and np.linalg.eigvalsh(Pv).min() > 0
    return LMIResult("observer", relaxation, "feasible" if ok else "numerically_infeasible",
                     bool(ok), used, secs, gains=Lg, lyapunov=Pv,
                     decay_rate=decay_rate if ok else None, requested_decay_rate=decay_rate,
                     gain_bound=gain_bound, margin=margin, max_eigenvalue=worst,
                     message="" if ok else f"block {name} has eigenvalue {worst:.3g}")


def max_decay_observer(
    A: Sequence[np.ndarray],
    C: Sequence[np.ndarray],
    gain_bound: float | None = None,
    relaxation: str = "tanaka-wang",
    tol: float = DEFAULT_BISECTION_TOL,
    decay_max: float = 1e3,
    fixed_gains: Sequence[np.ndarray] | None = None,
) -> LMIResult:
    """Observer gains (or a certificate of ``fixed_gains``) with the largest decay rate, by
    bisection on :func:`solve_observer`; ``gain_bound`` caps ||L_i|| of a design."""
    if fixed_gains is None and (not gain_bound or gain_bound <= 0):
        raise ModelgenError("max_decay_observer needs a positive gain_bound for a design")
    t0 = time.perf_counter()

    def once(a: float) -> LMIResult:
        return solve_observer(A, C, a, relaxation, gain_bound, fixed_gains=fixed_gains)

    base = once(0.0)
    if not base.feasible:
        return base
    a, calls = _bisect(lambda v: once(v).feasible, 0.0, 0.5, decay_max, tol)
    res = once(a) if a > 0 else base
    if not res.feasible:
        res, a = base, 0.0
    res.method = "observer-certify" if fixed_gains is not None else "observer-max-decay"
    res.solves, res.solve_time_s = calls + 2, time.perf_counter() - t0
    return res


# ----------------------------------------------------------------------------- the PDC law


@dataclass(frozen=True)
class GainFamily(Field):
    """``"lmi"`` (design the gains by LMIs) or a list of printed gain matrices K_i."""

    def parse(self, value: Any, where: str) -> str | list[np.ndarray]:
        if value in ("lmi", "place"):
            return value
        if not isinstance(value, list):
            raise SchemaError(where, f"expected 'lmi' or a list of gain matrices, got {value!r}")
        return Matrices().parse(value, where)


#: The fields of a ``pdc`` case.
CASE_FIELDS = {
    "gains": GainFamily(required=True,
                        doc="'lmi' (designed), 'place' (pole placement) or the printed K_i"),
    "poles": Vector(doc="gains = 'place': the closed-loop poles of every local model"),
    "relaxation": Choice(default="tanaka-wang", choices=_RELAXATIONS,
                         doc="LMI conditions for the design or the certificate"),
    "decay_rate": WordOrNumber(default="max", word="max",
                               doc="'max' (bisection) or a required decay rate"),
    "gain_bound": Number(positive=True, doc="||K_i||_2 bound of the design"),
    "gain_bound_from": Text(max_len=60, doc="a printed-gains case: bound = their largest norm"),
    "compare_relaxation": Flag(default=False, doc="also design with the other relaxation"),
    "printed_sign": Choice(default="-", choices=("+", "-"),
                           doc="the sign of the printed law tau = +/- K Delta"),
    "feedforward": Flag(default=False, doc="add v = B+ xrdot (eq. 3.11)"),
}


def _local_family(ts_model) -> tuple[list[np.ndarray], list[np.ndarray]]:
    loc = ts_model.numeric_locals()
    return ([np.asarray(a, dtype=float) for a in loc["A"]],
            [np.asarray(b, dtype=float) for b in loc["B"]])


@register_kind
class PDCController(Controller):
    """The PDC tracking law u = -sum_i alpha_i(x) K_i (x - x_ref) [+ v]; case kind ``pdc``.

    The gains are a run-time parameter of the generated functions: the ``gains`` argument
    stacks K_1..K_r (each m x n, u = -K x convention) into an (r m) x n row-major matrix, so K_i
    occupies the entries [i m n, (i + 1) m n). One generated PDC module therefore serves any
    gain family (LMI-designed or printed). ``gains`` given here are only the numbers
    :meth:`gain_values` returns for simulation; None is allowed when only the structure is
    needed.

    ``v = B+ xrdot`` (eq. 3.11, xrdot = s(x_ref) supplied by the caller) only when
    ``feedforward`` (the RDE controller's feed-forward); without it (the default)
    u = -K(x) Delta, the thesis' printed PDC form up to the sign convention.
    """

    kind = "pdc"
    fields = CASE_FIELDS
    structural = ("feedforward",)
    needs_fuzzy_model = True

    def __init__(self, ts_model, gains: Sequence[np.ndarray] | None = None,
                 reference_states=None, name: str = "pdc", feedforward: bool = False) -> None:
        import sympy as sp

        self.ts = ts_model
        self.model = ts_model.model
        self.name = name
        self.description = "PDC law" + (" with feed-forward" if feedforward else "")
        self.feedforward = feedforward
        self.design_result: dict[str, Any] = {}
        self._design_checks: list[CaseCheck] = []
        self.skip_reason: str | None = None
        n, m = self.model.n_states, self.model.n_inputs
        r = len(ts_model.local_models)
        self.gains = None
        if gains is not None:
            self.gains = [_as_family([k], "K", m, n)[0] for k in gains]
            if len(self.gains) != r:
                raise ModelgenError(f"{len(self.gains)} gains for {r} local models")
        self.x = sp.ImmutableMatrix(self.model.states)
        self.xr, self.xrdot = reference_symbols(self.model.states, reference_states)
        self.alpha_symbols = tuple(sp.Symbol(f"alpha_{lm.name}", real=True)
                                   for lm in ts_model.local_models)
        self.G = sp.ImmutableMatrix(r * m, n, lambda i, j: sp.Symbol(
            f"K{i // m + 1}_{i % m}_{j}", real=True))
        Kx = sp.zeros(m, n)
        for k, a in enumerate(self.alpha_symbols):
            Kx += a * sp.Matrix(self.G[k * m:(k + 1) * m, :])
        self.K = sp.ImmutableMatrix(Kx)
        delta = sp.Matrix(self.x) - tracking_target(self.model, self.xr, self.xrdot)
        self.partial_reference = len(self.xr) < n
        u = -sp.Matrix(self.K) * delta
        if feedforward:
            Bs = _local_family(ts_model)[1]
            if not all(np.array_equal(b, Bs[0]) for b in Bs):
                raise ModelgenError("PDC feed-forward needs a common B (the local B^i differ)")
            from modelgen.analysis.decomposition import orthogonal_decomposition

            B = sp.Matrix(Bs[0].tolist()).applyfunc(sp.nsimplify)
            self.B_plus = orthogonal_decomposition(B, "B").B_plus  # eq. 3.12
            u += sp.Matrix(self.B_plus) * sp.Matrix(self.xrdot)
        self.u = sp.ImmutableMatrix(u)

    # -- design -------------------------------------------------------------------------------
    @classmethod
    def from_case(cls, name: str, fields: dict[str, Any], context: DesignContext,
                  design: bool = True) -> PDCController:
        """The controller of a ``pdc`` case: printed gains (certified by a common P, a
        finding) or LMI-designed ones (certified and stabilising, a check)."""
        ts = context.ts_model
        ctrl = cls(ts, None, context.reference_states, name=name,
                   feedforward=fields["feedforward"])
        if not design:
            return ctrl
        if fields["gains"] == "place":
            ctrl._design_place(fields, context)
        elif isinstance(fields["gains"], str):
            ctrl._design_lmi(fields, context)
        else:
            ctrl._certify_printed(fields, context)
        return ctrl

    def _certify_printed(self, fields: dict[str, Any], context: DesignContext) -> None:
        # modelgen's convention is u = -K Delta. Printed numbers of a law tau = +K Delta that
        # stabilise only under the minus sign are used as K_i directly; K_i = -(printed) is
        # certified too, to record that the printed sign fails (docs/errata.md).
        A, B = _local_family(self.ts)
        K = [np.asarray(k, dtype=float) for k in fields["gains"]]
        self.gains = [_as_family([k], "K", self.model.n_inputs, self.model.n_states)[0]
                      for k in K]
        context.say(f"{self.name}: certify the printed gains")
        rel = fields["relaxation"]
        cert = certify_gains(A, B, K, rel)
        out = {"gains": [k.tolist() for k in K], "gain_norms": printed_gain_norms(K),
               "convention": "u = -sum alpha_i K_i Delta (+ v if feedforward) with K_i the "
                             "printed numbers", "certified": cert.to_dict()}
        detail = f"with u = -K Delta: {cert.status}" + (
            f", certified decay rate {cert.decay_rate:.4g}" if cert.feasible else "")
        answered = cert.status in ("feasible", "infeasible")
        if fields["printed_sign"] == "+":
            printed = certify_gains(A, B, [-k for k in K], rel, maximise_decay=False)
            out["as_printed_sign"] = printed.to_dict()
            detail += f"; with the printed tau = +K Delta: {printed.status}"
            answered = answered and printed.status in ("feasible", "infeasible")
        self.design_result = out
        self._design_checks = [CaseCheck("printed_gains_certified", answered, detail,
                                         "printed K_i certified by a common P (finding)")]

    def _design_place(self, fields: dict[str, Any], context: DesignContext) -> None:
        # pole placement per local model (scipy's place_poles), as section 5.7's PDC baseline
        from scipy.signal import place_poles

        poles = fields["poles"]
        A, B = _local_family(self.ts)
        if poles is None or len(poles) != A[0].shape[0]:
            raise ModelgenError(f"case {self.name}: gains = 'place' needs poles, one per state "
                                f"({A[0].shape[0]})")  # fmt: skip
        context.say(f"{self.name}: pole placement per local model")
        self.gains, placed = [], []
        for a, b in zip(A, B, strict=True):
            try:
                with warnings.catch_warnings():
                    # the robustness iteration's tolerance, not the placement: checked below
                    warnings.simplefilter("ignore", UserWarning)
                    res = place_poles(a, b, np.asarray(poles, dtype=float))
            except ValueError as err:
                raise ModelgenError(f"case {self.name}: pole placement failed: {err}") from None
            self.gains.append(np.asarray(res.gain_matrix, dtype=float))
            placed.append(np.sort_complex(np.linalg.eigvals(a - b @ self.gains[-1])))
        worst = max(float(np.abs(np.sort_complex(np.asarray(poles, dtype=complex)) - p).max())
                    for p in placed)  # fmt: skip
        self.design_result = {"method": "scipy.signal.place_poles per local model",
                              "poles": list(poles), "gains": [k.tolist() for k in self.gains],
                              "gain_norms": printed_gain_norms(self.gains),
                              "max_pole_error": worst}  # fmt: skip
        stab = max(float(p.real.max()) for p in placed)
        self._design_checks = [CaseCheck(
            "poles_placed", worst <= 1e-6 * max(1.0, float(np.abs(poles).max())) and stab < 0,
            f"eig(A_i - B_i K_i) at the requested poles to {worst:.2e}; max Re {stab:.4g}",
            "pole-placement gains place the poles of every local model")]

    def _design_lmi(self, fields: dict[str, Any], context: DesignContext) -> None:
        A, B = _local_family(self.ts)
        bound = case_gain_bound(self.name, fields, context)
        rel, rate = fields["relaxation"], fields["decay_rate"]
        context.say(f"{self.name}: LMI PDC design ({rel})")
        res = (max_decay_pdc(A, B, gain_bound=bound, relaxation=rel) if rate == "max" else
               solve_pdc(A, B, decay_rate=rate, relaxation=rel, gain_bound=bound))
        self.design_result = res.to_dict()
        stab = None
        if res.feasible:
            self.gains = res.gains
            stab = max(float(np.linalg.eigvals(a - b @ k).real.max())
                       for a, b, k in zip(A, B, res.gains, strict=True))
        else:
            self.skip_reason = f"LMIs {res.status}"
        self._design_checks = [CaseCheck(
            "lmi_certified", bool(res.feasible and stab < 0),
            f"{res.relaxation} conditions, {res.solver} {res.status} in {res.solve_time_s:.2f} s "
            f"({res.solves} solves); decay rate {_fmt(res.decay_rate)} under ||K_i|| <= "
            f"{_fmt(res.gain_bound)}; worst LMI eigenvalue {_fmt(res.max_eigenvalue)} (numpy); "
            f"max Re eig(A_i - B_i K_i) = {_fmt(stab)}",
            "LMI PDC gains certified and stabilising")]
        if fields["compare_relaxation"] and rate == "max":
            self._compare_relaxations(res, A, B, bound, context)

    def _compare_relaxations(self, res: LMIResult, A, B, bound, context: DesignContext) -> None:
        other_rel = "tuan2001" if res.relaxation == "tanaka-wang" else "tanaka-wang"
        context.say(f"{self.name}: LMI PDC design ({other_rel}, for comparison)")
        other = max_decay_pdc(A, B, gain_bound=bound, relaxation=other_rel)
        self.design_result["comparison"] = {
            "relaxation": other.relaxation, "status": other.status,
            "decay_rate": other.decay_rate, "solve_time_s": other.solve_time_s}
        tw, tu = (res, other) if res.relaxation == "tanaka-wang" else (other, res)
        # Certified rates lie in [a, a*] per relaxation, a* the true optimum, and the
        # bisection stops with a* < a + tol max(1, a); a*_TW <= a*_Tuan (Tanaka-Wang's
        # conditions imply Tuan's) so tu >= tw - tol max(1, a) is the allowance.
        slack = DEFAULT_BISECTION_TOL * max(1.0, tu.decay_rate or 0.0)
        ok = tw.feasible and tu.feasible and tu.decay_rate >= tw.decay_rate - slack
        self._design_checks.append(CaseCheck(
            "relaxations_ordered", ok,
            f"max decay rate under the same gain bound: Tuan {_fmt(tu.decay_rate, 4)}, "
            f"Tanaka-Wang {_fmt(tw.decay_rate, 4)} (Tanaka-Wang's conditions imply Tuan's, "
            f"so Tuan's optimum cannot be lower, up to the bisection bracket {slack:.1e})",
            "Tuan et al. (2001) relaxation at least as good as Tanaka-Wang"))

    def design_checks(self) -> list[CaseCheck]:
        return list(self._design_checks)

    def report(self) -> dict[str, Any]:
        return dict(self.design_result)

    def not_runnable(self) -> str | None:
        return self.skip_reason

    # -- the Controller protocol -------------------------------------------------------------
    @property
    def intermediates(self):
        """(alpha_i symbol, alpha_i(x)) pairs."""
        return tuple(zip(self.alpha_symbols, self.ts.alpha_exprs, strict=True))

    def gain_values(self) -> np.ndarray:
        """The gains given at construction stacked as the ``gains`` argument ((r m) x n)."""
        if self.gains is None:
            raise ModelgenError(f"controller {self.name}: no gains given")
        return np.vstack(self.gains)

    @property
    def signals(self) -> tuple[Signal, ...]:
        """x, xr and, with feed-forward, xrdot."""
        return tracking_signals(self.model.states, self.xr,
                                self.xrdot if self.feedforward or self.partial_reference
                                else None)

    @property
    def parameters(self) -> tuple[ArgSpec, ...]:
        """gains: K_1..K_r stacked."""
        m, n = self.K.shape
        r = len(self.alpha_symbols)
        return (ArgSpec("gains", self.G, "matrix", f"K_1..K_{r} stacked ({m} x {n} each, "
                        f"u = -K x convention): K_i at [(i-1)*{m * n}, i*{m * n})"),)

    @property
    def output(self) -> ArgSpec:
        return ArgSpec("u", self.u, "vector", "control input: "
                       + ", ".join(s.name for s in self.model.inputs))

    @property
    def output_doc(self) -> str:
        ff = "u = -K(x) (x - xr) + B+ xrdot" if self.feedforward else "u = -K(x) (x - xr)"
        return f"PDC tracking control {ff} (parallel distributed compensation)."

    def extra_functions(self) -> tuple[FunctionSpec, ...]:
        """``alpha(x)`` and ``gain(x, gains) -> K(x)`` (role ``gain``)."""

        x_arg, g_arg = self.signals[0].arg, self.parameters[0]
        m, n = self.K.shape
        return (
            weights_function(self.ts, x_arg),
            FunctionSpec("gain", (x_arg, g_arg), (ArgSpec(
                "K", self.K, "matrix", f"K(x) = sum_i alpha_i K_i, {m} x {n} row-major"),),
                "PDC gain K(x) = sum_i alpha_i(x) K_i (u = -K Delta convention).",
                self.intermediates, role=GAIN_ROLE),
        )

    def parameter_values(self) -> dict[str, np.ndarray]:
        return {"gains": self.gain_values().reshape(-1)}

    def example_inputs(self) -> dict[str, list[float]]:
        size = self.parameters[0].size
        return {**super().example_inputs(), "gains": [1.5 + 0.25 * k for k in range(size)]}

    def structure(self) -> dict[str, Any]:
        return {"feedforward": self.feedforward}

    lmi_design = True

    @classmethod
    def lmi_step(
        cls,
        scenario,
        spec,
        title: str,
        *,
        decay_rate: float | None = None,
        relaxation: str | None = None,
        gain_bound: float | None = None,
    ) -> LMIStep | None:
        """``modelgen lmi pdc``: the Tanaka-Wang / Tuan et al. gains of an LMI case, at the
        requested decay rate or the largest one (``decay_rate = "max"``)."""
        if spec.fields["gains"] != "lmi":
            return None
        context = scenario.design_context()
        loc = context.ts_model.numeric_locals()
        A, B = list(loc["A"]), list(loc["B"])
        rel = relaxation or spec.fields["relaxation"]
        if gain_bound is not None and gain_bound <= 0:
            raise ModelgenError(f"--gain-bound must be > 0, got {gain_bound}")
        bound = gain_bound
        if bound is None:
            bound = case_gain_bound(spec.name, spec.fields, context)
        if decay_rate is None and spec.fields["decay_rate"] == "max":
            res = max_decay_pdc(A, B, gain_bound=bound, relaxation=rel)
        else:
            a = decay_rate if decay_rate is not None else spec.fields["decay_rate"]
            if a < 0:
                raise ModelgenError(f"--decay-rate must be >= 0, got {a}")
            res = solve_pdc(A, B, decay_rate=a, relaxation=rel, gain_bound=bound)
        return LMIStep(res.to_dict(), res.feasible, lambda: _lmi_lines(title, res, bound))


def _lmi_lines(title: str, res: LMIResult, bound: float | None) -> tuple[str, ...]:
    """What ``modelgen lmi pdc`` prints of a PDC design (Rich markup)."""
    colour = "green" if res.feasible else "red"
    lines = [
        f"[bold]{title}[/]: {res.method} ({res.relaxation}) -> [{colour}]{res.status}[/] "
        f"with {res.solver} in {res.solve_time_s:.3f} s ({res.solves} solve(s))"
    ]
    if not res.feasible:
        return (*lines, res.message)
    lines.append(
        f"decay rate {res.decay_rate:.4g} (requested {res.requested_decay_rate:.4g}), "
        f"||K_i|| <= {bound:.4g}, worst LMI eigenvalue {res.max_eigenvalue:.3g}"
    )
    lines += [f"K_{i + 1} = {np.array2string(K, precision=4)}" for i, K in enumerate(res.gains)]
    lines.append(f"P = {np.array2string(res.lyapunov, precision=4)}")
    return tuple(lines)


def case_gain_bound(name: str, fields: dict[str, Any], context: DesignContext) -> float | None:
    """The ||K_i||_2 bound of a ``pdc`` case: ``gain_bound``, or the largest printed gain norm
    of the case ``gain_bound_from`` names."""
    if fields["gain_bound_from"] is None:
        return fields["gain_bound"]
    if fields["gain_bound"] is not None:
        raise ModelgenError(f"case {name}: give gain_bound or gain_bound_from, not both")
    other = context.case_fields(fields["gain_bound_from"])
    if isinstance(other.get("gains"), str) or "gains" not in other:
        raise ModelgenError(f"case {name}: gain_bound_from names "
                            f"{fields['gain_bound_from']!r}, which has no printed gains")
    return max(printed_gain_norms(other["gains"]))


def printed_gain_norms(gains: Sequence[np.ndarray]) -> list[float]:
    """||K_i||_2 of a gain family."""
    return [float(np.linalg.norm(np.asarray(k, dtype=float), 2)) for k in gains]


def _fmt(v: float | None, digits: int = 3) -> str:
    return "never" if v is None else f"{v:.{digits}g}"
