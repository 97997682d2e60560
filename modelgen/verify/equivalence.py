"""Function equivalence: generated C and numpy against the symbolic reference at high precision.

For every function of a generated module the reference outputs are evaluated with mpmath at
:data:`REFERENCE_DPS` significant digits, from the *model* wherever possible (``rhs`` from
``model.rhs``, ``rhs_jac_x`` by central differences of it at that precision (no symbolic
differentiation involved), ``rhs_jac_u`` from ``model.G``,
``output`` from ``model.h``), otherwise from the SymbolicFunction's definition with its
intermediates substituted back. The C source is compiled with the system compiler(s) at the
strict flags (``modelgen.codegen.compile``), loaded with ctypes and called; the numpy module is
imported from its file.

Inputs: random points (uniform, or +-10 % around the model's default parameter set for ``p``;
an ocean current's V_c, beta_c, alpha_c over :data:`CURRENT_RANGES` whatever the set says)
and edge cases: all zeros, large magnitudes (1e3), tiny magnitudes (1e-8), angles (unit ``rad``)
at +-(pi - 1e-9) and near the Euler-angle singularity +-(pi/2 - 1e-6).

Error measure, per output and point: ``e = ||impl - ref||_inf / max(1, ||ref||_inf)`` (relative
for large outputs, absolute near zero), divided by ``max(1, kappa)`` where ``kappa`` is the exact
function's own sensitivity at that input (the reference's response to one-ulp relative input
perturbations, in ulps): near a singularity (cos(theta) ~ 1e-6) a correct implementation's error
grows with kappa, and only the excess over it is the implementation's fault. Tolerances on the
scaled error: 1e-12 (double), 1e-5 (float). The worst case is reported with its input, the raw
error and kappa.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from modelgen.codegen.names import OUTPUT, RHS, RHS_JAC_U, RHS_JAC_X
from modelgen.codegen.standard import STANDARD_FUNCTIONS

__all__ = [
    "REFERENCE_DPS",
    "TOLERANCE",
    "FunctionResult",
    "reference_evaluator",
    "test_points",
    "parameter_ranges",
    "check_module",
]

REFERENCE_DPS = 40
TOLERANCE = {"double": 1e-12, "float": 1e-5}


@dataclass
class FunctionResult:
    """The worst deviation of one generated function in one implementation."""

    module: str
    function: str
    implementation: str  # "c:gcc", "c:clang", "numpy"
    precision: str
    points: int
    worst_error: float
    tolerance: float
    worst_input: dict[str, list[float]] = field(default_factory=dict)
    worst_output: str = ""
    message: str = ""
    singular_points: int = 0
    worst_raw_error: float = 0.0
    worst_condition: float = 0.0

    @property
    def passed(self) -> bool:
        """No failure message, at least one point compared, worst scaled error within tolerance."""
        return not self.message and self.points > 0 and self.worst_error <= self.tolerance

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (``passed`` included)."""
        return {
            "module": self.module, "function": self.function,
            "implementation": self.implementation, "precision": self.precision,
            "points": self.points, "worst_error": self.worst_error, "tolerance": self.tolerance,
            "worst_input": self.worst_input, "worst_output": self.worst_output,
            "message": self.message, "passed": self.passed,
            "singular_points_skipped": self.singular_points,
            "worst_raw_error": self.worst_raw_error, "worst_condition": self.worst_condition,
        }


def _storage(out, matrix) -> list[sp.Expr]:
    from modelgen.codegen.function import storage_positions

    return [matrix[i, j] for i, j in storage_positions(out.shape, out.layout)]


def _lambdified(args, exprs: dict[str, list], intermediates) -> Callable[[list], dict[str, list]]:
    """``ins -> {output: [mpf]}`` of every output's entries, one mpmath lambdify for all.
    A function's ``intermediates`` are evaluated first, in their order (substituted back, a
    closed loop's chain of signals, controller definitions and inputs would be rebuilt and
    grow: appendix D's and the T-S memberships' Min/Max simplify on every rebuild); then the
    outputs' own common subexpressions."""
    import mpmath

    names = list(exprs)
    flat = [e for name in names for e in exprs[name]]
    sizes = [len(exprs[name]) for name in names]
    inter = list(intermediates)

    def in_order(outputs):
        rep, red = sp.cse(outputs)
        return inter + rep, red

    lam = sp.lambdify(args, flat, modules="mpmath", cse=in_order if inter else True)

    def raw(ins) -> dict[str, list]:
        try:
            vals = [_real_or_nan(v) for v in lam(*ins)]
        except ZeroDivisionError:  # a singular point: the reference is undefined
            vals = [mpmath.nan] * len(flat)
        out, k = {}, 0
        for name, size in zip(names, sizes, strict=True):
            out[name] = vals[k : k + size]
            k += size
        return out

    return raw


def reference_evaluator(fn, model=None):
    """A callable ``ref(values) -> {output: [mpf]}`` evaluating at REFERENCE_DPS digits.

    ``values`` maps input names to stored entries. For the standard model functions the
    expressions come from ``model`` (independently of the code generator's derivatives).
    """
    import mpmath

    exprs: dict[str, list[sp.Expr]] = {}
    jac_of_rhs = False
    if model is not None and fn.name in STANDARD_FUNCTIONS:
        (out,) = fn.outputs
        if fn.name == RHS_JAC_X:
            # central differences of model.rhs at REFERENCE_DPS digits: independent of any
            # symbolic differentiation (truncation ~h^2 = 1e-24, rounding ~1e-40 / h)
            jac_of_rhs = True
            source = sp.Matrix(model.rhs)
        else:
            source = {RHS: model.rhs, RHS_JAC_U: model.G, OUTPUT: model.h}[fn.name]
            source = sp.Matrix(source)
        exprs[out.name] = list(source) if jac_of_rhs else _storage(out, source)
    elif fn.intermediates:
        for out in fn.outputs:
            exprs[out.name] = _storage(out, out.exprs)
    else:
        for out, full in zip(fn.outputs, fn.expanded_outputs(), strict=True):
            exprs[out.name] = _storage(out, full)
    args = [list(a.flat) for a in fn.inputs]
    # the model's own expressions (and central differences of them) have no intermediates
    raw = _lambdified(args, exprs, () if model is not None and fn.name in STANDARD_FUNCTIONS
                      else fn.intermediates)  # fmt: skip

    def ref(values: dict[str, Sequence[float]]) -> dict[str, list]:
        with mpmath.workdps(REFERENCE_DPS):
            ins = [[mpmath.mpf(float(v)) for v in values[a.name]] for a in fn.inputs]
            if not jac_of_rhs:
                return raw(ins)
            (name,) = exprs
            xi = [a.name for a in fn.inputs].index("x")
            n = len(ins[xi])
            # At 40 digits a step of 1e-20 leaves a rounding error of 1e-20 and, for a smooth
            # rhs, a truncation error of 1e-40.  Where the rhs has a kink in its derivative
            # (u|u| of quadratic damping at u = 0) central differences are only first order,
            # off by h times the coefficient: with 1e-12 that was 1.8e-11 on a vehicle file's
            # model (REMUS 100, Y_v|v| = -1310), with 1e-20 it is below 1e-16.
            h = mpmath.mpf("1e-20")
            cols = []
            for j in range(n):
                plus = [list(v) for v in ins]
                minus = [list(v) for v in ins]
                plus[xi][j] += h
                minus[xi][j] -= h
                fp, fm = raw(plus)[name], raw(minus)[name]
                cols.append([(a - b) / (2 * h) for a, b in zip(fp, fm, strict=True)])
            return {fn.outputs[0].name: [cols[j][i] for i in range(n) for j in range(n)]}

    def condition(values: dict[str, Sequence[float]], base: dict[str, list]) -> float:
        """Relative sensitivity of the outputs to relative input perturbations of one ulp."""
        rng = np.random.default_rng(1)
        worst = 0.0
        for _ in range(2):
            pert = {k: [float(v) * (1 + float(rng.choice([-1, 1])) * 2.0 ** -52) for v in vs]
                    for k, vs in values.items()}
            other = ref(pert)
            for name, vals in base.items():
                b = [float(v) for v in vals]
                o = [float(v) for v in other[name]]
                if not (all(map(math.isfinite, b)) and all(map(math.isfinite, o))):
                    continue
                scale = max(1.0, max((abs(v) for v in b), default=0.0))
                d = max((abs(x - y) for x, y in zip(o, b, strict=True)), default=0.0)
                worst = max(worst, d / scale / 2.0 ** -52)
        return worst

    ref.condition = condition  # type: ignore[attr-defined]
    return ref


def _real_or_nan(v):
    """A reference value off the real domain (sqrt of a negative number) is undefined there,
    like a singular point: NaN, which the comparison skips as it does for the generated code's
    NaN."""
    import mpmath

    if isinstance(v, mpmath.mpc):
        return v.real if v.imag == 0 else mpmath.nan
    return v


def _angle_flags(arg, units: dict[str, str]) -> list[bool]:
    return [units.get(s.name) == "rad" for s in arg.flat]


#: An ocean current's parameters are sampled over these ranges (m/s, rad) whatever the
#: parameter set says: a set's still water (V_c = 0) would leave every current term untested.
CURRENT_RANGES = {"V_c": (0.0, 2.0), "beta_c": (-math.pi, math.pi), "alpha_c": (-0.5, 0.5)}


def parameter_ranges(model) -> dict[str, tuple[float, float]]:
    """Sampling ranges for parameters without a parameter set (Fossen/SNAME naming).

    Random parameters must describe a vehicle, or the mass matrix is singular or indefinite and
    the "reference" is meaningless: added-mass derivatives (``*_*dot``) and linear damping
    derivatives (``X_u``...) are negative in SNAME notation, products of inertia and the centres
    of gravity/buoyancy are small, everything else (mass, inertias, weight, buoyancy) is in
    [0.5, 2].
    """
    import re

    out = {}
    for s in model.parameters:
        nm = s.name
        if nm in CURRENT_RANGES:
            out[nm] = CURRENT_RANGES[nm]
        elif nm.endswith("dot") or re.fullmatch(r"[XYZKMN]_[a-z]", nm):
            out[nm] = (-2.0, -0.5)
        elif nm in ("Ixy", "Ixz", "Iyz", "xg", "yg", "zg", "xb", "yb", "zb"):
            out[nm] = (-0.1, 0.1)
        else:
            out[nm] = (0.5, 2.0)
    return out


def test_points(fn, model=None, *, n_random: int = 6, seed: int = 0,
                parameter_values: dict[str, float] | None = None) -> list[dict[str, list[float]]]:
    """Random and edge-case input points for ``fn`` (see the module docstring)."""
    ranges = parameter_ranges(model) if model is not None else {}
    rng = np.random.default_rng(seed)
    units = model.unit_map if model is not None else {}
    points: list[dict[str, list[float]]] = []

    def base(kind: str) -> dict[str, list[float]]:
        pt = {}
        for a in fn.inputs:
            if a.name == "p":  # parameters stay physical-ish: edge cases are for the signals
                if parameter_values:
                    nominal = np.array([parameter_values.get(s.name, 1.0) for s in a.flat])
                    pt[a.name] = list(nominal * rng.uniform(0.9, 1.1, a.size))
                    for k, s in enumerate(a.flat):
                        if s.name in CURRENT_RANGES:
                            pt[a.name][k] = float(rng.uniform(*CURRENT_RANGES[s.name]))
                else:
                    pt[a.name] = [float(rng.uniform(*ranges.get(s.name, (0.5, 2.0))))
                                  for s in a.flat]
                continue
            angles = _angle_flags(a, units)
            if kind == "random":
                vals = rng.uniform(-2.0, 2.0, a.size)
                if a.name == "P":  # a symmetric matrix argument: make it positive definite
                    vals = _random_spd_packed(a.shape[0], rng)
                pt[a.name] = list(vals)
            elif kind == "zeros":
                pt[a.name] = [0.0] * a.size
            elif kind == "large":
                pt[a.name] = [(1.0 if k % 2 == 0 else -1.0) * 1e3 for k in range(a.size)]
            elif kind == "tiny":
                pt[a.name] = [(1.0 if k % 2 == 0 else -1.0) * 1e-8 for k in range(a.size)]
            elif kind in ("angle_pi", "angle_half_pi"):
                vals = list(rng.uniform(-1.0, 1.0, a.size))
                target = math.pi - 1e-9 if kind == "angle_pi" else math.pi / 2 - 1e-6
                for k, is_angle in enumerate(angles):
                    if is_angle:
                        vals[k] = target if k % 2 == 0 else -target
                pt[a.name] = vals
        return pt

    for _ in range(n_random):
        points.append(base("random"))
    for kind in ("zeros", "large", "tiny"):
        points.append(base(kind))
    if any(any(_angle_flags(a, units)) for a in fn.inputs):
        points.append(base("angle_pi"))
        points.append(base("angle_half_pi"))
    return points


def _random_spd_packed(n: int, rng) -> np.ndarray:
    G = rng.uniform(-1, 1, (n, n))
    P = G @ G.T + n * np.eye(n)
    return np.array([P[i, j] for i in range(n) for j in range(i, n)])


def _finite(v) -> bool:
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError, OverflowError):
        return False


def _deviation(impl: np.ndarray, ref: list) -> tuple[float, bool]:
    ref_f = np.array([float(v) for v in ref])
    if not np.all(np.isfinite(ref_f)):
        return 0.0, False  # the reference itself is undefined here: skip the point
    impl = np.asarray(impl, dtype=float).reshape(-1)
    if impl.shape != ref_f.shape:
        return math.inf, True
    if not np.all(np.isfinite(impl)):
        return math.inf, True
    diff = max(abs(float(i) - float(r)) for i, r in zip(impl, ref, strict=True))
    return diff / max(1.0, float(np.max(np.abs(ref_f)))), True


def check_module(
    source_dir: Path,
    module: str,
    functions: Sequence,
    workdir: Path,
    *,
    model=None,
    precision: str = "double",
    compilers: Sequence[str] = ("gcc",),
    parameter_values: dict[str, float] | None = None,
    n_random: int = 6,
    seed: int = 0,
    backends: Sequence[str] = ("c",),
    points: Sequence[dict[str, Sequence[float]]] | None = None,
) -> list[FunctionResult]:
    """Compare every function of one generated module in ``source_dir`` in each of
    ``backends`` (names of :data:`~modelgen.codegen.backends.BACKENDS`; C with each of
    ``compilers``), every backend's calls made in one batch
    (:class:`~modelgen.codegen.backends.Evaluator`).

    ``points`` (input values by argument name; an argument a function lacks is ignored) are
    compared instead of :func:`test_points` (a closed loop is defined where its runs go,
    not at random states: an implicit gain needs a positive definite block). Compile or
    import failures become failed results naming the implementation (never a silent pass);
    a missing compiler or tool is a failed result saying so.
    """
    from modelgen.codegen.backends import Evaluator, get_backend

    tol = TOLERANCE[precision]
    impls: dict[str, Evaluator] = {}
    results: list[FunctionResult] = []
    for name in backends:
        loaded = get_backend(name).load(source_dir, module, functions, workdir,
                                        precision=precision, compilers=compilers)  # fmt: skip
        for label, impl in loaded.items():
            if isinstance(impl, str):
                results.append(FunctionResult(module, "*", label, precision, 0, math.inf, tol,
                                              message=impl))  # fmt: skip
            else:
                impls[label] = impl
    dtype = np.float64 if precision == "double" else np.float32
    cases = {fn.name: _cases(fn, model, points, dtype, n_random, seed, parameter_values)
             for fn in functions}  # fmt: skip
    calls = {fn.name: [[np.asarray(pt[a.name], dtype=dtype) for a in fn.inputs]
                       for pt in cases[fn.name][0]] for fn in functions}  # fmt: skip
    got = {}
    for label, impl in impls.items():
        try:
            got[label] = impl.run(calls)
        except Exception as err:  # noqa: BLE001 - reported, not raised
            got[label] = {fn.name: [err] * len(calls[fn.name]) for fn in functions}
    for fn in functions:
        for label in impls:
            results.append(_compare(fn, module, label, precision, tol, cases[fn.name],
                                    got[label][fn.name]))  # fmt: skip
    return results


def _cases(fn, model, points, dtype, n_random: int, seed: int, parameter_values):
    """The points of one function (rounded to the implementation's precision), the reference
    there and its sensitivity at each, and how many points are singular."""
    ref = reference_evaluator(fn, model)
    if points is None:
        pts = test_points(fn, model, n_random=n_random, seed=seed,
                          parameter_values=parameter_values)  # fmt: skip
    else:
        pts = [{a.name: list(pt[a.name]) for a in fn.inputs} for pt in points]
    # round inputs to the implementation's precision, then evaluate the reference there
    pts = [{k: [float(dtype(v)) for v in vals] for k, vals in pt.items()} for pt in pts]
    refs = [ref(pt) for pt in pts]
    conds = [ref.condition(pt, rv) for pt, rv in zip(pts, refs, strict=True)]
    singular = sum(1 for rv in refs if any(not _finite(v) for vs in rv.values() for v in vs))
    return pts, refs, conds, singular


def _compare(fn, module: str, label: str, precision: str, tol: float, case, got: list
             ) -> FunctionResult:  # fmt: skip
    """One function's result in one implementation, from its calls' ``(status, outputs)``
    (or exception) at the case's points."""
    pts, refs, conds, singular = case
    res = FunctionResult(module, fn.name, label, precision, 0, 0.0, tol)
    res.singular_points = singular
    for pt, rv, kappa, call in zip(pts, refs, conds, got, strict=True):
        if isinstance(call, Exception):
            res.message = f"call failed: {type(call).__name__}: {call}"
            break
        status, outs = call
        if status != 0 and all(_finite(v) for vs in rv.values() for v in vs):
            res.message = f"returned status {status} at a regular point"
        if len(outs) != len(fn.outputs):
            res.message = (f"returned {len(outs)} output(s), expected "
                           f"{len(fn.outputs)}: the missing ones cannot be checked")
            break
        for out, got_o in zip(fn.outputs, outs, strict=True):
            dev, counted = _deviation(np.asarray(got_o), rv[out.name])
            if counted:
                res.points += 1
            # forward error allowed: tol * max(1, kappa) (kappa: the exact function's
            # sensitivity to one-ulp input perturbations, from the reference)
            scaled = dev / max(1.0, kappa)
            if scaled > res.worst_error:
                res.worst_error = scaled
                res.worst_raw_error = dev
                res.worst_condition = kappa
                res.worst_input = {k: list(v) for k, v in pt.items()}
                res.worst_output = out.name
    if not res.message and res.points == 0:
        res.message = (f"the reference is undefined at all {len(pts)} test points: "
                       "nothing was compared")
    return res
