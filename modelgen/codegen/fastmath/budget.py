"""Which call sites of a function may use the certified functions within an error budget.

A *site* is one distinct call ``tanh(a)``, ``exp(a)``, ``sin(a)``, ``cos(a)`` or ``sqrt(a)`` in
a function's output expressions (the code generator gives each distinct call one temporary, so a
site is one call in the C). Replacing a site's libm result ``c`` by the certified approximation
adds an error ``|dc| <= A|c| + B|a||c|`` (relative metric: tanh, exp, sqrt) or ``<= A``
(absolute metric: sin, cos), ``A`` and ``B`` the table's total bound. To first order it moves
output entry ``y_i`` by ``|dy_i/dc| |dc|``; the site's *propagated bound* on ``y_i`` is the
largest of that over the sampled points, divided by the entry's magnitude (its largest ``|y_i|``
there, the precision report's definition of a relative error).

The rules (each one a choice the issue leaves open):

* **Range.** The points are the precision report's box (:func:`modelgen.codegen.accuracy.
  model_box`: a model file's ``[ranges]``, ``DEFAULT_RANGE`` elsewhere, the default parameter
  set), :data:`SAMPLES` of them with the report's seed. The bound is the sampled maximum of an
  exact derivative, not an interval enclosure.
* **Domain.** A site whose argument leaves the certified domain at a sampled point keeps libm.
* **Choice.** Sites are taken in order of the AVR cycles they save (the table's ``avr_cycles``:
  avr-libc's count minus the approximation's), and a site is accepted while, for every output
  entry, the sum of the accepted sites' propagated bounds stays within the budget: the sum of
  first-order terms bounds their joint first-order effect, so the budget holds for the
  function as a whole, not per site. A site refused is named with its bound and what was left.
* libm's own error is not counted: it is the float build's, with or without fast math.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import sympy as sp

from modelgen.codegen.fastmath import load_table, spec
from modelgen.errors import ModelgenError

__all__ = [
    "SAMPLES",
    "SITE_FUNCTIONS",
    "Site",
    "parse_budget",
    "site_function",
    "call_sites",
    "measure_sites",
    "choose_sites",
    "function_sites",
    "refusal_line",
]

#: Points of the box the derivatives are sampled at (the precision report's count).
SAMPLES = 256
#: sympy function -> name of the certified function.
SITE_FUNCTIONS = {sp.tanh: "tanh", sp.exp: "exp", sp.sin: "sin", sp.cos: "cos"}


@dataclass(frozen=True)
class Site:
    """One call site: its expression, the certified function it may use, its argument's
    sampled range, the propagated bound per output entry (relative to the entry's magnitude;
    ``inf`` where the entry is 0 over the box but depends on the call), whether it is in the
    domain, the cycles it saves and, after :func:`choose_sites`, the choice."""

    call: sp.Expr
    function: str
    arg_range: tuple[float, float]
    bounds: tuple[float, ...]
    in_domain: bool
    saved_cycles: int
    fast: bool = False
    reason: str = ""

    @property
    def bound(self) -> float:
        """The largest propagated bound over the output entries."""
        return max(self.bounds, default=0.0)

    def as_dict(self) -> dict:
        """The site as the manifest records it."""

        def finite(v: float) -> float | None:  # JSON has no NaN or infinity: null
            return v if math.isfinite(v) else None

        return {"call": str(self.call), "function": self.function,
                "choice": f"modelgen_fm_{self.function}f" if self.fast else "libm",
                "propagated_bound": finite(self.bound) if self.bounds else None,
                "argument_range": [finite(v) for v in self.arg_range],
                "saved_cycles": self.saved_cycles if self.fast else 0,
                "reason": self.reason}  # fmt: skip


def parse_budget(text: str) -> float:
    """The budget of ``--fast-math``: a positive finite number, else a one-line error."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ModelgenError(f"--fast-math {text}: the budget must be a positive finite number "
                            "(a relative error on each function's outputs, e.g. 1e-5)")  # fmt: skip
    return value


def site_function(call: sp.Expr) -> str | None:
    """The certified function a call may use (``tanh``, ..., ``sqrt``), None for others."""
    if isinstance(call, sp.Pow) and call.exp == sp.S.Half:
        return "sqrt"
    return SITE_FUNCTIONS.get(call.func)


def call_sites(exprs: Sequence[sp.Expr]) -> list[sp.Expr]:
    """The distinct certified-function calls of ``exprs``, in first-visit order."""
    seen: dict[sp.Expr, None] = {}
    for e in exprs:
        for node in sp.preorder_traversal(e):
            if site_function(node) is not None:
                seen.setdefault(node, None)
    return list(seen)


def _site_error(name: str, arg: np.ndarray, value: np.ndarray) -> np.ndarray:
    """The certified bound of the approximation's error at each sampled point."""
    bound = load_table()["functions"][name]["bound"]
    if spec(name).metric == "absolute":
        return np.full_like(value, bound["a"])
    return (bound["a"] + bound["b"] * np.abs(arg)) * np.abs(value)


def _saved(name: str) -> int:
    row = load_table()["avr_cycles"][name]
    return int(row["avr_libc"]) - int(row["cycles"])


def _evaluate(expr: sp.Expr, symbols: Sequence[sp.Symbol], points: np.ndarray) -> np.ndarray:
    values = sp.lambdify(symbols, expr, "numpy")(*points.T)
    return np.broadcast_to(np.asarray(values, dtype=float), (points.shape[0],))


def measure_sites(exprs: Sequence[sp.Expr], symbols: Sequence[sp.Symbol], points: np.ndarray
                  ) -> list[Site]:  # fmt: skip
    """Every site of ``exprs`` (output entries over ``symbols``) with its propagated bounds
    at ``points`` (``(n, len(symbols))``)."""
    mags = [float(np.max(np.abs(_evaluate(e, symbols, points)))) for e in exprs]
    hole = sp.Dummy("c")
    sites = []
    for call in call_sites(exprs):
        name = site_function(call)
        arg = _evaluate(call.args[0], symbols, points)
        err = _site_error(name, arg, _evaluate(call, symbols, points))
        bounds = []
        for e, mag in zip(exprs, mags, strict=True):
            d = sp.diff(e.xreplace({call: hole}), hole).xreplace({hole: call})
            prop = float(np.max(np.abs(_evaluate(d, symbols, points)) * err)) if d != 0 else 0.0
            bounds.append(prop / mag if mag > 0 else (math.inf if prop > 0 else 0.0))
        lo, hi = spec(name).domain
        # sqrt is certified at 0 too (its domain's normal floats start at 2**-126)
        inside = bool(np.all(((arg >= lo) & (arg <= hi)) | ((arg == 0) & (name == "sqrt"))))
        sites.append(Site(call, name, (float(arg.min()), float(arg.max())), tuple(bounds),
                          inside, _saved(name)))  # fmt: skip
    return sites


def choose_sites(sites: Sequence[Site], budget: float) -> list[Site]:
    """The sites with their choice (module docstring's rule), in their own order."""
    used = np.zeros(len(sites[0].bounds)) if sites else np.zeros(0)
    chosen: dict[int, Site] = {}
    for k in sorted(range(len(sites)), key=lambda k: -sites[k].saved_cycles):
        s = sites[k]
        total = used + np.array(s.bounds)
        if not s.in_domain:
            why = (f"its argument reaches [{s.arg_range[0]:.6g}, {s.arg_range[1]:.6g}], "
                   f"outside the certified domain")  # fmt: skip
        elif np.all(total <= budget):
            used = total
            chosen[k] = Site(**{**s.__dict__, "fast": True,
                                "reason": f"propagated bound {s.bound:.3g}"})  # fmt: skip
            continue
        else:
            over = total > budget
            left = float(np.min(budget - used[over]))
            why = (
                f"its propagated bound {s.bound:.3g} exceeds what the sites taken left of "
                f"the budget on an entry, {left:.3g}"
                if s.bound <= budget
                else f"its propagated bound {s.bound:.3g} alone exceeds the budget {budget:g}"
            )
        chosen[k] = Site(**{**s.__dict__, "reason": why})
    return [chosen[k] for k in range(len(sites))]


def _entries(fn) -> list[sp.Expr]:
    """Every output entry of ``fn`` over its inputs only (its intermediates substituted)."""
    exprs = [e for o in fn.outputs for e in o.exprs]
    for s, e in reversed(fn.intermediates):
        exprs = [x.xreplace({s: e}) for x in exprs]
    return exprs


def function_sites(fn, box, budget: float) -> list[Site]:
    """The sites of one SymbolicFunction with their choice, at :data:`SAMPLES` points of
    ``box`` (a :class:`modelgen.codegen.accuracy.Box`)."""
    names = [a.name for a in fn.inputs]
    points = box.sample(names, SAMPLES)
    symbols = [s for a in fn.inputs for s in a.flat]
    grid = np.hstack([points[n] for n in names])
    return choose_sites(measure_sites(_entries(fn), symbols, grid), budget)


def unmeasured_sites(fn, reason: str) -> list[Site]:
    """The sites of ``fn`` where no bound can be computed, each kept in libm for ``reason``."""
    return [Site(call, site_function(call), (math.nan, math.nan), (), False,
                 _saved(site_function(call)), reason=reason)
            for call in call_sites(_entries(fn))]  # fmt: skip


def refusal_line(module: str, function: str, site: dict) -> str:
    """The build's line for a site (as :meth:`Site.as_dict` records it) that keeps libm."""
    return (f"modelgen: fast-math: {module}_{function}: {site['call']} keeps libm: "
            f"{site['reason']}")  # fmt: skip
