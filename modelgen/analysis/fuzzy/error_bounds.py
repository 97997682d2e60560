"""Modelling-error bounds ||e||^2 <= f0 + f1 ||x||^2 over a box (eqs. 3.3, 3.15, 4.9, 4.13, 5.9)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import sympy as sp

from modelgen.analysis.fuzzy.box import Box, Region, check_region
from modelgen.analysis.fuzzy.ts_model import TSModel
from modelgen.analysis.linearize import point_symbols
from modelgen.errors import ModelgenError
from modelgen.model.model import Model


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
            "label": self.label,
            "f0": self.f0,
            "f1": self.f1,
            "method": self.method,
            "samples": self.samples,
            "worst_point": self.worst_point,
            "worst_excess": self.worst_excess,
            "safety_margin": self.safety_margin,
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
    if samples < 1:
        raise ModelgenError(f"error bound needs samples >= 1, got {samples}")
    if safety_margin < 0:
        raise ModelgenError(f"safety_margin must be >= 0, got {safety_margin}")
    problem = _ErrorProblem.of(model, error, region, label)
    space = Box.over(problem.free, problem.box)
    pts = space.samples(samples, seed)
    e, r = problem.err_sq(pts), problem.x_sq(pts)
    method = f"uniform sampling ({samples} points + {pts.shape[0] - samples} corners)"
    if f1 is None:
        f1_val = _lp_f1(e, r, label)
        method += ", f1 by LP on the samples"
    elif f1 < 0:
        raise ModelgenError(f"f1 must be >= 0, got {f1}")
    else:
        f1_val = float(f1)
    excess = e - f1_val * r
    order = np.argsort(excess)[::-1][: max(0, polish)]
    best_val, best_pt = float(excess.max()), pts[int(np.argmax(excess))]
    polished = space.polish_max(lambda v: problem.excess(v, f1_val), pts[order])
    if polished is not None and polished[0] > best_val:
        best_val, best_pt = polished
    if len(order):
        method += f", f0 polished by L-BFGS-B from the {len(order)} worst samples"
    worst = {**{nm: float(v) for nm, v in zip(problem.free, best_pt, strict=True)}, **problem.fixed}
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


@dataclass(frozen=True, eq=False)
class _ErrorProblem:
    """||error||^2 and ||x||^2 as vectorised functions of the free coordinates of a region."""

    box: dict[str, tuple[float, float]]
    free: tuple[str, ...]
    fixed: dict[str, float]
    squares: Callable[..., list]
    state_idx: tuple[int, ...]
    state_fixed: np.ndarray

    @classmethod
    def of(cls, model: Model, error: sp.MatrixBase, region: Region, label: str) -> _ErrorProblem:
        """Fix the degenerate intervals and the unbounded inputs and disturbances (at 0)."""
        state_names = [s.name for s in model.states]
        box = check_region(model, region, state_names)
        syms = point_symbols(model)
        free = [nm for nm in box if box[nm][0] < box[nm][1]]
        fixed = {nm: box[nm][0] for nm in box if nm not in free}
        expr = (
            sp.Matrix(error)
            .xreplace({s: 0 for s in model.disturbances if s.name not in box})
            .xreplace({s: 0 for s in model.inputs if s.name not in box})
        )
        expr = expr.xreplace({syms[nm]: v for nm, v in fixed.items()})
        leftover = expr.free_symbols - {syms[nm] for nm in free}
        if leftover:
            raise ModelgenError(
                f"error bound {label}: expression depends on {sorted(s.name for s in leftover)}"
            )
        return cls(
            box=box,
            free=tuple(free),
            fixed=fixed,
            squares=sp.lambdify([syms[nm] for nm in free], list(expr), "numpy"),
            state_idx=tuple(free.index(nm) for nm in state_names if nm in free),
            state_fixed=np.array([fixed[nm] for nm in state_names if nm in fixed], dtype=float),
        )

    def err_sq(self, pts: np.ndarray) -> np.ndarray:
        """||error||^2 at each row of ``pts``."""
        cols = self.squares(*pts.T)
        return sum(np.broadcast_to(np.asarray(c, dtype=float), (pts.shape[0],)) ** 2 for c in cols)

    def x_sq(self, pts: np.ndarray) -> np.ndarray:
        """||x||^2 (states only, fixed ones included) at each row of ``pts``."""
        return (pts[:, list(self.state_idx)] ** 2).sum(axis=1) + float((self.state_fixed**2).sum())

    def excess(self, point: np.ndarray, f1: float) -> float:
        """||error||^2 - f1 ||x||^2 at one point."""
        v = point[None, :]
        return float(self.err_sq(v)[0] - f1 * self.x_sq(v)[0])


def _lp_f1(e: np.ndarray, r: np.ndarray, label: str) -> float:
    """f1 of the linear programme min f0 + f1 mean(r) s.t. f0 + f1 r >= e, f0, f1 >= 0."""
    from scipy.optimize import linprog

    res = linprog(
        c=[1.0, float(r.mean())],
        A_ub=-np.column_stack([np.ones_like(r), r]),
        b_ub=-e,
        bounds=[(0, None), (0, None)],
        method="highs",
    )
    if not res.success:
        raise ModelgenError(f"error bound {label}: linear programme failed ({res.message})")
    return float(res.x[1])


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
            out.update(
                {
                    "output_local": [b.to_json() for b in self.output_local],
                    "delta0": self.delta0,
                    "delta1": self.delta1,
                    "output_integrated": self.output_integrated.to_json(),
                }
            )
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
            error_bound(
                m, sp.Matrix(m.h) - sp.Matrix(lm.C) * m.x, region, label=f"h~^{lm.name}", **kw
            )
            for lm in ts.local_models
        )
        out_int = error_bound(
            m, sp.Matrix(m.h) - sp.Matrix(ts.C) * m.x, region, label="delta", **kw
        )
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
