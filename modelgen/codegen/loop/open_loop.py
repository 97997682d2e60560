"""The open loop of a model: u given as functions of t, wired, rendered and run as a closed loop.

An open loop is a closed loop without a controller. :func:`open_loop_functions` hands the one
wiring (:func:`~modelgen.codegen.loop.wiring.closed_loop_functions`) a plant with no reference
and no disturbance, and an *input law* whose output is the given u(t): it reads the time only,
has no state blocks and no run-time parameters. So the loop state ``z`` is the model's state
``x``, ``p`` its parameter vector, and ``loop_outputs`` gives ``u`` (and ``y``). The module
renders like any loop (:func:`~modelgen.codegen.loop.module.render_loop`) and runs in its C
driver (:func:`run_c`) or, without a C compiler, on its numpy module (:func:`run_numpy`: the
driver's fixed-step tableaus, and SciPy's Dormand-Prince 5(4) for ``dopri5``).

:func:`summary` gives what a run shows in numbers: the final state, each state's extremes and
the envelope check (:data:`ENVELOPE_RULE`).
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from modelgen.codegen.integrators import INTEGRATORS
from modelgen.codegen.loop.module import cached_loop_files
from modelgen.codegen.loop.wiring import LoopFunctions, closed_loop_functions
from modelgen.controllers.base import ArgSpec, Role, signal_vector
from modelgen.controllers.signals import TIME, TimeSignal
from modelgen.errors import ModelgenError

__all__ = ["METHODS", "DOPRI5_RTOL", "DOPRI5_ATOL", "ENVELOPE_RULE", "OpenLoop", "OpenLoopRun",
           "input_signal", "initial_state", "time_grid", "check_finite", "open_loop_functions",
           "build_open_loop", "run_c", "run_numpy", "summary"]  # fmt: skip

#: The integrators of an open-loop run: the driver's fixed-step tableaus and its adaptive
#: Dormand-Prince 5(4).
METHODS = (*INTEGRATORS, "dopri5")
#: The tolerances of a ``dopri5`` run (the driver's defaults, the same for SciPy's RK45).
DOPRI5_RTOL, DOPRI5_ATOL = 1e-6, 1e-9
#: The most samples one run records (a row of the state per sample is kept in memory).
MAX_SAMPLES = 1_000_000
#: When a run leaves its envelope (the summary's ``envelope``), as the JSON states it.
ENVELOPE_RULE = (
    "a state leaves its envelope when a sample is outside the [low, high] its model declares "
    "in [ranges] (the operating box of the float accuracy report), or is not finite; a state "
    "without a declared range has no envelope (listed in 'unbounded', only a non-finite "
    "value counts)"
)


@dataclass(frozen=True)
class _Plant:
    """What the wiring reads of a scenario, for an open loop: the model, no reference (an
    empty function of t), no disturbance."""

    plant: Any
    path: Path = Path("<open loop>")
    reference_t: TimeSignal = TimeSignal(())
    reference_states: tuple = ()
    reference_rhs: tuple | None = None
    disturbance: TimeSignal | None = None

    def model(self):
        """The plant model."""
        return self.plant


@dataclass(frozen=True)
class _InputLaw:
    """The controller of an open loop (the part of the Controller protocol the wiring reads):
    u = the given functions of t."""

    name: str
    output: ArgSpec
    signals: tuple = (signal_vector("t", [TIME], Role.TIME, "time"),)
    parameters: tuple = ()
    state_blocks: tuple = ()
    intermediates: tuple = ()

    def extra_functions(self) -> tuple:
        """None: an open loop has no gains, domains or monitors."""
        return ()


#: What :func:`~modelgen.model.spec.parse_expression` puts before its message (no file here).
_NO_FILE = "<expression>: expression: "


def _why(err: ModelgenError) -> str:
    return str(err).removeprefix(_NO_FILE)


def input_signal(model, given: Mapping[str, str]) -> TimeSignal:
    """u(t) from ``{input name: expression in t}`` (the spec grammar; an input not given is 0).
    A ModelgenError names an unknown input, an expression outside the grammar or naming
    another symbol, and one that is not finite (a division by zero, log(0))."""
    from modelgen.model.spec import parse_expression

    names = [s.name for s in model.inputs]
    exprs = {}
    for name, text in given.items():
        if name not in names:
            raise ModelgenError(f"{name!r} is not an input of {model.name} (inputs: "
                                f"{', '.join(names) or 'none'})")  # fmt: skip
        try:
            expr = parse_expression(text, {"t": TIME})
        except ModelgenError as err:
            raise ModelgenError(f"{name}={text}: {_why(err)}") from None
        if expr.has(sp.zoo, sp.oo, -sp.oo, sp.nan):
            raise ModelgenError(f"{name}={text}: not finite ({expr})")
        exprs[name] = expr
    return TimeSignal(tuple(exprs.get(n, sp.S.Zero) for n in names))


def initial_state(model, given: Mapping[str, str]) -> np.ndarray:
    """x0 from ``{state name: number}`` (a constant expression of the spec grammar, such as
    ``pi/4``; a state not given is 0), a ModelgenError naming an unknown state or a value
    that is not a finite number."""
    from modelgen.model.spec import parse_expression

    names = [s.name for s in model.states]
    x0 = np.zeros(len(names))
    for name, text in given.items():
        if name not in names:
            raise ModelgenError(f"{name!r} is not a state of {model.name} (states: "
                                f"{', '.join(names)})")  # fmt: skip
        try:
            value = complex(parse_expression(text, {}).evalf())
        except (ModelgenError, TypeError) as err:
            why = f": {_why(err)}" if isinstance(err, ModelgenError) else ""
            raise ModelgenError(f"{name}={text}: not a number{why}") from None
        if value.imag != 0 or not np.isfinite(value.real):
            raise ModelgenError(f"{name}={text}: not a finite real number")
        x0[names.index(name)] = value.real
    return x0


def time_grid(seconds: float, dt: float) -> np.ndarray:
    """The sample times 0, dt, ..., seconds; a ModelgenError when they are not a whole number
    of steps or more than :data:`MAX_SAMPLES`."""
    if not (seconds > 0 and dt > 0):
        raise ModelgenError(f"--seconds and --dt must be positive (got {seconds:g}, {dt:g})")
    steps = int(round(seconds / dt))
    if steps < 1 or abs(steps * dt - seconds) > 1e-9 * seconds:
        raise ModelgenError(f"--seconds {seconds:g} is not a whole number of --dt {dt:g} steps")
    if steps + 1 > MAX_SAMPLES:
        raise ModelgenError(f"{steps + 1} samples: more than {MAX_SAMPLES} (a larger --dt or a "
                            "shorter --seconds)")  # fmt: skip
    return np.arange(steps + 1) * dt


def check_finite(model, signal: TimeSignal, t: np.ndarray) -> None:
    """Refuse an input that is not finite at a sample time (``1/t`` at t = 0), naming it."""
    for sym, expr in zip(model.inputs, signal.exprs, strict=True):
        if not expr.free_symbols:
            continue
        with np.errstate(all="ignore"):
            values = np.broadcast_to(sp.lambdify(TIME, expr, "numpy")(t), t.shape)
        bad = ~np.isfinite(np.asarray(values, dtype=float))
        if bad.any():
            raise ModelgenError(f"{sym.name}={expr}: not finite at t = {t[bad][0]:g} s")


def open_loop_functions(model, signal: TimeSignal) -> LoopFunctions:
    """The open loop of ``model`` driven by ``signal`` (u(t), one entry per input) through the
    closed loop's wiring (the module docstring)."""
    if len(signal) != model.n_inputs:
        raise ModelgenError(f"{model.name}: u(t) has {len(signal)} entries, the model "
                            f"{model.n_inputs} inputs")  # fmt: skip
    u = ArgSpec("u", sp.ImmutableMatrix(list(signal.exprs) or sp.zeros(0, 1)), "vector",
                "the open-loop input u(t)")  # fmt: skip
    return closed_loop_functions(_Plant(model), _InputLaw(f"the open loop of {model.name}", u))


@dataclass
class OpenLoop:
    """An open loop, wired and rendered: its functions, module name and files."""

    model: Any
    loop: LoopFunctions
    module: str
    files: dict[str, str]


def build_open_loop(model, signal: TimeSignal) -> OpenLoop:
    """Wire and render the open loop (the rendered files from the build cache when unchanged)."""
    if not model.n_inputs:
        raise ModelgenError(f"model {model.name!r} has no inputs: nothing to drive")
    loop = open_loop_functions(model, signal)
    module = f"{model.name}_open_loop"
    files = cached_loop_files(loop, module, f"the open loop of {model.name}")
    return OpenLoop(model, loop, module, files)


@dataclass
class OpenLoopRun:
    """One run: the samples (``t``; the state ``x`` and the input ``u``, a row per sample), its
    status (the driver's names: ``ok``, ``non_finite``, ...), where it stopped and the entry
    that stopped it, the path that ran it and its counters."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    status: str
    t_end: float
    what: str
    backend: str
    stats: dict[str, int] = field(default_factory=dict)


def _method_options(method: str, dt: float) -> dict[str, Any]:
    if method not in METHODS:
        raise ModelgenError(f"unknown integrator {method!r} (known: {', '.join(METHODS)})")
    if method == "dopri5":
        return {"method": "dopri5", "rtol": DOPRI5_RTOL, "atol": DOPRI5_ATOL}
    return {"method": method, "dt": dt}


def run_c(ol: OpenLoop, p: np.ndarray, x0: np.ndarray, t_out: np.ndarray, method: str,
          compiler: str = "gcc") -> OpenLoopRun:  # fmt: skip
    """The run in the loop's C driver (compiled strictly into a temporary folder)."""
    from modelgen.codegen.loop.runtime import compile_loop

    options = _method_options(method, float(t_out[1] - t_out[0]))
    with tempfile.TemporaryDirectory(prefix="modelgen-simulate-") as tmp:
        compiled = compile_loop(ol.files, ol.module, ol.loop, tmp, compiler=compiler)
        run = compiled.simulate(p, x0, t_out, **options)
    if run.status in ("singular_parameters", "bad_options"):
        raise ModelgenError(f"{ol.module}: the driver refused the run ({run.status})")
    return OpenLoopRun(run.t, run.z, run.outputs["u"], run.status, run.t_end, run.what,
                       f"c ({compiler})", run.stats)  # fmt: skip


def run_numpy(ol: OpenLoop, p: np.ndarray, x0: np.ndarray, t_out: np.ndarray,
              method: str) -> OpenLoopRun:  # fmt: skip
    """The run on the loop's numpy module: the driver's tableau at fixed steps, or SciPy's RK45
    (Dormand-Prince 5(4), the driver's tolerances) for ``dopri5``; it stops at the first
    non-finite state, as the driver does."""
    from modelgen.codegen.loop.vectorised import load_numpy_loop

    options = _method_options(method, float(t_out[1] - t_out[0]))
    module = load_numpy_loop(ol.files, ol.module, ol.loop).module
    args = (p,) if p.size else ()

    def rhs(t: float, z: np.ndarray) -> np.ndarray:
        return np.asarray(module.loop_rhs(np.array([t]), z, *args), dtype=float).reshape(-1)

    with np.errstate(all="ignore"):
        if method == "dopri5":
            z, stats = _scipy_dopri5(rhs, x0, t_out)
        else:
            z, stats = _fixed_steps(rhs, x0, t_out, INTEGRATORS[method], options["dt"])
    status, what, n = "ok", "", len(z)
    bad = ~np.all(np.isfinite(z), axis=1)
    if bad.any():
        n = int(np.argmax(bad)) + 1
        status, what = "non_finite", ol.loop.layout.z_names[int(np.argmax(~np.isfinite(z[n - 1])))]
    t, z = t_out[:n], z[:n]
    u = np.asarray(module.loop_outputs(t[:, None], z, *args)[0], dtype=float).reshape(n, -1)
    return OpenLoopRun(t, z, u, status, float(t[-1]), what, "numpy", stats)


def _fixed_steps(rhs, x0: np.ndarray, t_out: np.ndarray, tab, dt: float):
    """One explicit Runge-Kutta step of ``tab`` per sample interval (the driver's grid)."""
    c = [sum(row) for row in tab.a]
    z = np.empty((len(t_out), len(x0)))
    z[0] = x0
    for k in range(1, len(t_out)):
        t, y, ks = float(t_out[k - 1]), z[k - 1], []
        for row, cs in zip(tab.a, c, strict=True):
            stage = y + dt * sum((a * ks[j] for j, a in enumerate(row) if a), np.zeros_like(y))
            ks.append(rhs(t + cs * dt, stage))
        z[k] = y + dt * sum((b * kk for b, kk in zip(tab.b, ks, strict=True) if b),
                            np.zeros_like(y))  # fmt: skip
        if not np.all(np.isfinite(z[k])):
            return z[: k + 1], {"steps": k, "rhs_evals": k * tab.stages}
    steps = len(t_out) - 1
    return z, {"steps": steps, "rhs_evals": steps * tab.stages}


def _scipy_dopri5(rhs, x0: np.ndarray, t_out: np.ndarray):
    from scipy.integrate import solve_ivp

    sol = solve_ivp(rhs, (float(t_out[0]), float(t_out[-1])), x0, method="RK45", t_eval=t_out,
                    rtol=DOPRI5_RTOL, atol=DOPRI5_ATOL)  # fmt: skip
    z = sol.y.T
    if len(z) < len(t_out):  # stopped early: the next row is what it could not pass
        z = np.vstack([z, np.full((1, len(x0)), np.nan)])
    return z, {"rhs_evals": int(sol.nfev)}


def summary(model, run: OpenLoopRun) -> dict[str, Any]:
    """The final state, each state's extremes (finite samples) and the envelope check
    (:data:`ENVELOPE_RULE`), by state name."""
    names = [s.name for s in model.states]
    t, x = run.t, run.x
    extremes = {}
    for k, name in enumerate(names):
        col = x[:, k]
        fin = np.isfinite(col)
        if not fin.any():
            extremes[name] = {"min": None, "max": None, "t_min": None, "t_max": None}
            continue
        lo, hi = np.where(fin, col, np.inf).argmin(), np.where(fin, col, -np.inf).argmax()
        extremes[name] = {"min": float(col[lo]), "max": float(col[hi]),
                          "t_min": float(t[lo]), "t_max": float(t[hi])}  # fmt: skip
    final = {n: (float(v) if np.isfinite(v) else None) for n, v in zip(names, x[-1], strict=True)}
    return {"final": {"t": float(t[-1]), "state": final}, "extremes": extremes,
            "envelope": _envelope(model, names, t, x)}  # fmt: skip


def _envelope(model, names: Sequence[str], t: np.ndarray, x: np.ndarray) -> dict[str, Any]:
    ranges = {name: (lo, hi) for name, lo, hi in model.ranges if name in names}
    states, left = {}, False
    for k, name in enumerate(names):
        col = x[:, k]
        lo, hi = ranges.get(name, (-np.inf, np.inf))
        with np.errstate(invalid="ignore"):
            out = ~np.isfinite(col) | (col < lo) | (col > hi)
        first = float(t[int(np.argmax(out))]) if out.any() else None
        left = left or bool(out.any())
        if name in ranges:
            states[name] = {"low": lo, "high": hi, "left": bool(out.any()), "first_exit_t": first}
        elif out.any():
            states[name] = {"low": None, "high": None, "left": True, "first_exit_t": first}
    return {"rule": ENVELOPE_RULE, "left": left, "states": states,
            "unbounded": [n for n in names if n not in ranges]}  # fmt: skip
