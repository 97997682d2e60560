"""A batch of sampled-data closed loops on the case's generated loop module (C or numpy).

Each sample runs the case's loop (:func:`~modelgen.verify.closed_loop.case_loop`, wired once by
role) with the driver's sampled-data method at the scenario's fixed step dt (``rk4_dt``), the
controller's state blocks stepped with the build's tableau (:data:`~modelgen.codegen.
integrators.DEFAULT_INTEGRATOR`, as the generated ``*_step``), the plant and the reference by
one classic RK4 step with u held, the monitor after every step (``templates/c/
loop_driver.h.jinja``, ``SIM_SAMPLED``). The C runs it in the compiled driver, one call per
sample; without a compiler :class:`~modelgen.codegen.loop.vectorised.NumpySampledLoop` runs the same
arithmetic on the loop's numpy module, vectorised over the batch.

This differs from the verifier's code-level closed loop (one RK4 over plant and controller
together) by O(dt): the controller sees the plant state held over the step, as on the vehicle.
The metrics of a sample are :func:`~modelgen.verify.simulate.tracking_metrics` on its samples at
the verifier's sample times, the same for both backends.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from typing import Any

import numpy as np

from modelgen.codegen.integrators import DEFAULT_INTEGRATOR
from modelgen.errors import ModelgenError
from modelgen.verify.closed_loop import (
    ControllerCase,
    ScenarioSetup,
    case_loop,
    loop_files,
    loop_initial_state,
    loop_module_name,
    loop_parameters,
)
from modelgen.verify.simulate import tracking_metrics

__all__ = [
    "STATUSES",
    "DRIVER_COMPILERS",
    "LoopRunner",
    "Sampled",
    "find_driver_compiler",
    "load_runner",
    "metric_names",
    "sample_steps",
    "sampled_rows",
]

#: A sample's run status (the ``riccati`` column and summary): it ran to the horizon, or the
#: finding that stopped it (the verifier's names, :mod:`modelgen.verify.simulate`).
STATUSES = (
    "ok",
    "finite_escape",
    "lost_positive_definiteness",
    "left_domain",
    "integration_failed",
)

#: The driver's statuses (:data:`~modelgen.codegen.loop.runtime.STATUS_NAMES`) as a sample's:
#: a non-finite state, or a parameter set the loop cannot prepare, is a failed integration.
_STATUS_OF = {
    "ok": "ok",
    "finite_escape": "finite_escape",
    "lost_positive_definiteness": "lost_positive_definiteness",
    "left_domain": "left_domain",
    "non_finite": "integration_failed",
    "singular_parameters": "integration_failed",
}

#: The compilers tried, in order, for the driver.
DRIVER_COMPILERS = ("gcc", "clang")


def find_driver_compiler() -> str | None:
    """The first of :data:`DRIVER_COMPILERS` on this machine, or None."""
    from modelgen.codegen.compile import find_compiler

    return next((cc for cc in DRIVER_COMPILERS if find_compiler(cc) is not None), None)


def metric_names(setup: ScenarioSetup, case: ControllerCase) -> tuple[str, ...]:
    """The per-sample metrics of a case: the scalar ones of
    :func:`~modelgen.verify.simulate.tracking_metrics` the verifier reports for it."""
    if not case.controller.tracks_reference:
        names = ["control_energy", "max_gain_norm"]
    else:
        names = ["iae", "mse", "final_error", "settling_time_s", "control_energy", "max_gain_norm"]
        if setup.scenario.section("claims").get("states"):
            names.append("settling_time_claim_states_s")
    if case.gain_function is None:
        names.remove("max_gain_norm")
    return tuple(names)


def sample_steps(setup: ScenarioSetup) -> tuple[float, int, np.ndarray]:
    """dt, the number of steps and the steps k whose time k dt is a metric sample: the
    verifier's (every ``horizon / dt / (samples - 1)`` steps, and the last). The fixed-step
    horizon is ``[simulation] rk4_horizon`` when the scenario sets one, as in the verifier."""
    sim = setup.scenario.section("simulation")
    horizon, dt = setup.scenario.horizon, sim["rk4_dt"]
    horizon = min(horizon, sim.get("rk4_horizon") or horizon)
    steps = int(round(horizon / dt))
    every = max(1, int(round(horizon / dt / (sim["samples"] - 1))))
    ks = sorted({0, *range(every, steps + 1, every), steps})
    return dt, steps, np.array(ks)


@dataclass
class Sampled:
    """What a batch recorded at the metric samples: plant state ``x`` (S, B, n), reference
    ``xr`` (S, B, n_ref), control ``u`` (S, B, m) (the u held over the next step; at the
    horizon the law at the final state), gain ``K`` (S, B, size) or None, NaN from the sample a
    run did not reach; per sample its status index (:data:`STATUSES`), the time it stopped and
    what stopped it (``event``: the driver's block, domain margin or state entry; "" for ok)."""

    t: np.ndarray
    x: np.ndarray
    xr: np.ndarray
    u: np.ndarray
    K: np.ndarray | None
    status: np.ndarray
    t_end: np.ndarray
    event: tuple[str, ...] = ()


@dataclass
class LoopRunner:
    """One case's generated loop as a sweep runs it: ``engine`` is the compiled driver
    (:class:`~modelgen.codegen.loop.runtime.CompiledLoop`) or the numpy loop
    (:class:`~modelgen.codegen.loop.vectorised.NumpySampledLoop`); ``workdir`` keeps the compiled
    library's folder alive as long as the runner."""

    setup: ScenarioSetup
    case: ControllerCase
    backend: str
    engine: Any
    workdir: Any = None

    def run(
        self, x0: np.ndarray, p: np.ndarray | None = None, knobs: np.ndarray | None = None
    ) -> Sampled:
        """One sampled-data loop per row of ``x0`` (plant initial states, (B, n)), with the
        plant parameters ``p`` (B, n_p; None: the scenario's) and the disturbance knobs
        ``knobs`` (B, 2: amplitude, phase; None: the scenario's disturbance)."""
        setup, case = self.setup, self.case
        dt, _, ks = sample_steps(setup)
        P = np.array([loop_parameters(setup, case, None if p is None else p[b],
                                      (1.0, 0.0) if knobs is None else tuple(knobs[b]))
                      for b in range(len(x0))])  # fmt: skip
        Z0 = np.array([loop_initial_state(setup, case, x0[b]) for b in range(len(x0))])
        gain = case.gain_function
        run = self.engine.simulate_batch(
            P, Z0, ks * dt, method="sampled", dt=dt, substeps=1, tableau=DEFAULT_INTEGRATOR,
            entries=setup.model.n_states, outputs=["u", "xr", *([gain] if gain else [])],
        )  # fmt: skip
        names = run.status_names
        unknown = sorted({n for n in names if n not in _STATUS_OF})
        if unknown:
            raise ModelgenError(f"case {case.name}: the loop driver stopped with {unknown[0]}")
        status = np.array([STATUSES.index(_STATUS_OF[n]) for n in names], dtype=np.int8)
        event = tuple(w or ("" if n == "ok" else n) for w, n in zip(run.what, names, strict=True))
        K = run.outputs[gain] if gain else None
        return Sampled(run.t, run.z, run.outputs["xr"], run.outputs["u"], K, status, run.t_end,
                       event)  # fmt: skip


def _one_line(err: BaseException) -> str:
    """An error's first line, with the compiler's first diagnostic when it has one."""
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    first = lines[0] if lines else type(err).__name__
    diag = next((ln for ln in lines[1:] if "error" in ln), None)
    return f"{first.rstrip(':')}: {diag}" if diag else first


def load_runner(setup: ScenarioSetup, case: ControllerCase, backend: str) -> LoopRunner:
    """The case's loop, wired and rendered (build-cached), compiled with the first of
    :data:`DRIVER_COMPILERS` (``backend`` "c") or imported as numpy ("numpy"). A loop that
    cannot be built or compiled is one ModelgenError line naming the case and the reason."""
    from modelgen.codegen.loop.runtime import compile_loop
    from modelgen.codegen.loop.vectorised import load_numpy_loop

    where = f"{setup.scenario.name}: case {case.name}"
    try:
        loop, files = case_loop(setup, case), loop_files(setup, case)
    except ModelgenError as err:
        raise ModelgenError(f"{where}: its closed loop cannot be wired: {_one_line(err)}") from None
    name = loop_module_name(case)
    if backend == "numpy":
        return LoopRunner(setup, case, backend, load_numpy_loop(files, name, loop))
    cc = find_driver_compiler()
    if cc is None:
        raise ModelgenError(f"{where}: its loop cannot be compiled: no C compiler "
                            f"({', '.join(DRIVER_COMPILERS)}) on this machine")  # fmt: skip
    tmp = tempfile.TemporaryDirectory(prefix="modelgen-sweep-")
    try:
        engine = compile_loop(files, name, loop, tmp.name, compiler=cc)
    except ModelgenError as err:
        tmp.cleanup()
        raise ModelgenError(f"{where}: its loop cannot be compiled: {_one_line(err)}") from None
    return LoopRunner(setup, case, backend, engine, tmp)


def _dot(K: np.ndarray, i: int, j: int) -> np.ndarray:
    """Row i of each matrix K (..., r, c) times its row j (numpy's reductions over an axis of
    two or three entries cost more than the products themselves)."""
    out = K[..., i, 0] * K[..., j, 0]
    for k in range(1, K.shape[-1]):
        out = out + K[..., i, k] * K[..., j, k]
    return out


def _largest_gram_eigenvalue(K: np.ndarray) -> np.ndarray:
    """lambda_max of the smaller Gram matrix of each matrix K (..., r, c): ||K||_2 squared. A
    1 x 1 or 2 x 2 Gram matrix in closed form (eigvalsh of a hundred thousand 2 x 2 matrices
    cost a campaign more than its C runs); larger ones by eigvalsh (ten times faster than the
    SVD behind np.linalg.norm(K, 2))."""
    rows = K if K.shape[-2] <= K.shape[-1] else np.swapaxes(K, -1, -2)
    if rows.shape[-2] == 1:
        return _dot(rows, 0, 0)
    if rows.shape[-2] == 2:
        a, d, b = _dot(rows, 0, 0), _dot(rows, 1, 1), _dot(rows, 0, 1)
        return 0.5 * (a + d) + np.hypot(0.5 * (a - d), b)
    return np.linalg.eigvalsh(rows @ np.swapaxes(rows, -1, -2))[..., -1]


def _gain_norms(s: Sampled, m: int) -> np.ndarray:
    """||K||_2 per sample time and run (inf when not finite; zeros without a gain)."""
    if s.K is None:
        return np.zeros(s.x.shape[:2])
    Km = s.K.reshape(s.K.shape[:-1] + (m, -1)) if s.K.shape[-1] % m == 0 else s.K[..., None, :]
    fin = np.all(np.isfinite(s.K), axis=-1)
    if Km.shape[-2] > 2 and Km.shape[-1] > 2:  # eigvalsh refuses non-finite matrices
        Km = np.where(fin[..., None, None], Km, 0.0)
    with np.errstate(invalid="ignore", over="ignore"):
        kn = np.sqrt(np.maximum(_largest_gram_eigenvalue(Km), 0.0))
    kn[~fin] = np.inf
    return kn


def sampled_rows(setup: ScenarioSetup, case: ControllerCase, s: Sampled) -> list[dict[str, Any]]:
    """Per sample ``{"status", "t_end", "event", metric: value}`` from what a batch recorded:
    the tracking error on the tracked states, the spectral norm of the gain (inf when not
    finite), :func:`~modelgen.verify.simulate.tracking_metrics` (metrics NaN unless the run
    reached the horizon; a settling time that never comes is inf)."""
    sc = setup.scenario
    tracked = sc.tracked_states(s.x)
    err = tracked - s.xr if case.controller.tracks_reference else np.zeros_like(tracked)
    kn = _gain_norms(s, setup.model.n_inputs)
    names = metric_names(setup, case)
    claim_states = sc.section("claims").get("states") or []
    states = list(sc.tracked_states(np.array([st.name for st in setup.model.states])))
    idx = [states.index(st) for st in claim_states] or None
    band = sc.section("checks")["settling_band"]
    events = s.event or ("",) * s.x.shape[1]
    rows = []
    for b in range(s.x.shape[1]):
        row: dict[str, Any] = {"status": STATUSES[s.status[b]], "t_end": float(s.t_end[b]),
                               "event": events[b]}  # fmt: skip
        if s.status[b] == 0:
            met = tracking_metrics(s.t, err[:, b], s.u[:, b], kn[:, b], band, idx)
            for name in names:
                v = met.get(name)
                row[name] = math.inf if v is None else float(v)
        else:
            row.update({name: math.nan for name in names})
        rows.append(row)
    return rows
