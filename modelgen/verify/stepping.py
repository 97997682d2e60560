"""The generated ``*_init`` / ``*_step`` (C through ctypes, and numpy) against the symbolic step.

The reference step is the build's Butcher tableau (:func:`modelgen.codegen.integrators.
reference_step`) applied to the controller's symbolic right-hand sides (lambdified, no code
generator involved), at seeded random points: signals and parameters uniform in [-1, 1] and
[0.5, 1.5], symmetric blocks random positive definite. The check compares the output and every
state block after one step. Each backend that runs closed loops is checked by its
:data:`STEPPERS` entry.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.codegen.integrators import reference_step, tableau
from modelgen.controllers.base import (
    CONTROL_FUNCTION,
    derivative_function,
    initial_value_field,
)
from modelgen.errors import ModelgenError

__all__ = ["check_steps", "step_points", "STEP_TOLERANCE", "STEPPERS"]

#: Largest scaled difference |impl - ref| / max(1, |ref|) accepted, per precision.
STEP_TOLERANCE = {"double": 1e-10, "float": 1e-4}
_DT = 1e-3
_POINTS = 4


def _spd_packed(n: int, rng, scale: float = 1.0) -> np.ndarray:
    M = rng.uniform(-1.0, 1.0, (n, n))
    S = scale * (M @ M.T + n * np.eye(n))
    return np.array([S[i, j] for i in range(n) for j in range(i, n)])


def step_points(ctrl, seed: int = 0) -> list[dict[str, Any]]:
    """Seeded test points: ``{"signals", "params", "state"}`` dicts of arrays by name."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(_POINTS):
        state = {}
        for b in ctrl.state_blocks:
            state[b.name] = (
                _spd_packed(b.arg.matrix.rows, rng, ctrl.step_point_scale)
                if b.arg.layout == "symmetric"
                else rng.uniform(-1.0, 1.0, b.size)
            )
        out.append(
            {
                "signals": {s.arg.name: rng.uniform(-1.0, 1.0, s.arg.size) for s in ctrl.signals},
                "params": {a.name: rng.uniform(0.5, 1.5, a.size) for a in ctrl.parameters},
                "state": state,
            }
        )
    return out


def _reference(ref, ctrl, fns, method, point) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    by_name = {f.name: f for f in fns}

    def values(state):
        return {**point["signals"], **point["params"], **state}

    def call(name, state):
        v = values(state)
        return ref(name, *[v[a.name] for a in by_name[name].inputs])

    u = call(CONTROL_FUNCTION, point["state"])
    new = reference_step(
        method,
        lambda st: {b.name: call(derivative_function(b.name), st) for b in ctrl.state_blocks},
        point["state"],
        _DT,
    )
    return u, new


def _scaled(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(a, dtype=float) - b) / np.maximum(1.0, np.abs(b))))


def _numpy_step(path: Path, ctrl, point) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    from modelgen.codegen.backends.numpy import load_numpy_module

    mod = load_numpy_module(path)
    params = {**point["params"], **{initial_value_field(k): v for k, v in point["state"].items()}}
    state = mod.init(params)
    u = mod.step(state, params, *[point["signals"][s.arg.name] for s in ctrl.signals], _DT)
    return np.asarray(u, dtype=float), {k: np.asarray(v, dtype=float) for k, v in state.items()}


def _struct(name: str, fields: list[tuple[str, int]], real) -> type:
    return type(name, (ctypes.Structure,), {"_fields_": [(f, real * n) for f, n in fields]})


def _c_step(
    lib_path: Path, module: str, ctrl, point, precision: str
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    real = ctypes.c_double if precision == "double" else ctypes.c_float
    dtype = np.float64 if precision == "double" else np.float32
    from modelgen.codegen.faults import state_struct

    blocks = [(b.name, b.size) for b in ctrl.state_blocks]
    State = state_struct(ctrl, real)  # the blocks, then the fault policy's memory
    Params = _struct(
        "Params",
        [(a.name, a.size) for a in ctrl.parameters]
        + [(initial_value_field(n), k) for n, k in blocks],
        real,
    )
    lib = ctypes.CDLL(str(lib_path))
    params = Params()
    for a in ctrl.parameters:
        getattr(params, a.name)[:] = [float(v) for v in point["params"][a.name]]
    for n, _ in blocks:
        getattr(params, initial_value_field(n))[:] = [float(v) for v in point["state"][n]]
    state = State()
    lib[f"{module}_init"](ctypes.byref(state), ctypes.byref(params))
    ptr = ctypes.POINTER(real)
    sig = [np.ascontiguousarray(point["signals"][s.arg.name], dtype=dtype) for s in ctrl.signals]
    u = np.zeros(ctrl.output.size, dtype=dtype)
    step = lib[f"{module}_step"]
    step.restype = ctypes.c_int
    status = step(
        ctypes.byref(state),
        ctypes.byref(params),
        *[a.ctypes.data_as(ptr) for a in sig],
        real(_DT),
        u.ctypes.data_as(ptr),
    )
    if status != 0:
        raise ModelgenError(f"{module}_step returned status {status}")
    return u.astype(float), {n: np.array(getattr(state, n)[:], dtype=float) for n, _ in blocks}


def _numpy_steps(src: Path, module: str, ctrl, compilers, workdir, precision: str) -> list:
    """The numpy module's step (in its inputs' dtype: double)."""
    return [("numpy", lambda p: _numpy_step(src / f"{module}.py", ctrl, p))]


def _c_steps(src: Path, module: str, ctrl, compilers, workdir, precision: str) -> list:
    """The C step compiled by each compiler, labelled ``c-<compiler>``."""
    from modelgen.codegen.compile import compile_shared

    impls = []
    for cc in compilers:
        # the library check_module builds from the same source and flags (equivalence.py:
        # ``workdir / cc``), reused when it is there: one compile of a module per compiler
        lib = Path(workdir) / cc / f"lib{module}_{cc}_{precision}.so"
        lib.parent.mkdir(parents=True, exist_ok=True)

        def run(p, lib=lib, cc=cc):
            if not lib.is_file():
                compile_shared(
                    [src / f"{module}.c"],
                    lib,
                    compiler=cc,
                    include_dirs=[src],
                    precision=precision,
                    extra_flags=("-O2",),
                )
            return _c_step(lib, module, ctrl, p, precision)

        impls.append((f"c-{cc}", run))
    return impls


#: Each backend's implementations of a stateful step, by backend name: ``(src, module, ctrl,
#: compilers, workdir, precision) -> [(label, run(point) -> (u, state))]``; every backend that
#: runs closed loops has one (:func:`check_steps` refuses one without).
STEPPERS: dict[str, Callable[..., list[tuple[str, Any]]]] = {"c": _c_steps, "numpy": _numpy_steps}


def check_steps(
    src: Path,
    module: str,
    ctrl,
    fns,
    integrator: str,
    compilers: list[str],
    workdir: Path,
    cid: str,
    precision: str = "double",
) -> list:
    """One check per implementation of the module's step: each registered backend that runs
    closed loops (:func:`modelgen.codegen.backends.loop_backends`; the one whose generated
    code has a stateful init/step) by its :data:`STEPPERS` entry (numpy; C per compiler);
    ``workdir`` is the one :func:`modelgen.verify.equivalence.check_module` compiled the
    module's functions in (its libraries are reused)."""
    from modelgen.codegen.backends import loop_backends
    from modelgen.verify.checks import Check

    method = tableau(integrator)
    points = step_points(ctrl)
    from modelgen.verify.closed_loop import ReferenceBackend

    ref = ReferenceBackend(fns)  # once for every point
    refs = [_reference(ref, ctrl, fns, method, p) for p in points]
    impls: list[tuple[str, Any]] = []
    for name in loop_backends():
        if name not in STEPPERS:
            raise ModelgenError(f"backend {name!r} runs closed loops but has no step check "
                                "(modelgen.verify.stepping.STEPPERS)")  # fmt: skip
        impls += STEPPERS[name](src, module, ctrl, compilers, workdir, precision)
    tol = STEP_TOLERANCE[precision]
    out = []
    for label, run in impls:
        title = f"{module}_step [{label}, {method.name}] vs the symbolic step"
        try:
            worst = 0.0
            for p, (u_ref, s_ref) in zip(points, refs, strict=True):
                u, st = run(p)
                worst = max(
                    worst, _scaled(u, u_ref), *(_scaled(st[k], v) for k, v in s_ref.items())
                )
        except (ModelgenError, OSError, AttributeError, KeyError) as err:
            out.append(Check(f"{cid}/{label}", title, False, f"could not run: {err}"))
            continue
        out.append(
            Check(
                f"{cid}/{label}",
                title,
                worst <= tol,
                f"worst scaled difference {worst:.2e} (tolerance {tol:.0e}) over "
                f"{len(points)} random points, dt = {_DT:g}: output and "
                f"{', '.join(b.name for b in ctrl.state_blocks)} after one step",
            )
        )
    return out
