"""A batch of sampled-data closed loops, vectorised on the generated numpy code.

Each sample runs the loop the firmware runs, at the scenario's fixed step dt (``rk4_dt``):

1. at t_k the controller's signals are taken by role (plant state, reference and its
   derivatives, :func:`~modelgen.verify.closed_loop.case_values`);
2. the controller's generated ``step`` returns u_k and advances its state by dt (a stateless
   controller: its ``control`` law);
3. the plant moves from t_k to t_k + dt by one classical RK4 step with u_k held (zero-order
   hold), the reference ODE by one RK4 step;
4. the verifier's monitor runs on the new state: a block leaving the positive definite cone or
   escaping (||P|| > :data:`~modelgen.verify.simulate.ESCAPE_NORM`), the controller's domain,
   non-finite values. A sample that stops there stops *alone*, the others go on.

This differs from the verifier's code-level closed loop (one RK4 over plant and controller
together) by O(dt): the controller state sees the plant state held over the step, as on the
vehicle. The C driver (:mod:`modelgen.verify.sweep.cdriver`) runs the same loop; the metrics
of a sample are :func:`~modelgen.verify.simulate.tracking_metrics` on its samples (at the
verifier's sample times), the same for both.
"""

from __future__ import annotations

import functools
import math
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.controllers.base import CONTROL_FUNCTION, Role, initial_value_field
from modelgen.verify.closed_loop import (
    ControllerCase,
    ScenarioSetup,
    call,
    case_values,
    closed_loop,
)
from modelgen.verify.simulate import ESCAPE_NORM, tracking_metrics

__all__ = [
    "STATUSES",
    "BatchBackend",
    "CaseCode",
    "Sampled",
    "load_case_code",
    "metric_names",
    "sample_steps",
    "run_batch",
    "sampled_rows",
    "simulate_numpy",
    "batched_disturbance",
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


class BatchBackend:
    """Calls a generated numpy module's functions, keeping the leading batch axes of the
    result and flattening each sample's output in storage order (dense matrices come back
    as ``batch + (r, c)``, vectors and packed symmetric matrices as ``batch + (size,)``)."""

    def __init__(self, module, functions) -> None:
        from modelgen.codegen.function import Layout

        self.module = module
        self._core = {f.name: 2 if f.outputs[0].layout is Layout.MATRIX else 1 for f in functions}

    def __call__(self, name: str, *args) -> np.ndarray:
        out = np.asarray(getattr(self.module, name)(*args), dtype=float)
        return out.reshape(out.shape[: out.ndim - self._core[name]] + (-1,))


@dataclass
class CaseCode:
    """The generated numpy code one case's closed loop runs: plant, reference, controller."""

    plant: BatchBackend
    reference: BatchBackend
    controller: BatchBackend


def load_case_code(setup: ScenarioSetup, case: ControllerCase) -> CaseCode:
    """Render the plant's, the reference generator's and the case's numpy modules with the
    build's templates (what ``modelgen build`` writes for them) and import them."""
    from modelgen.codegen.backends.numpy import load_numpy_module
    from modelgen.codegen.build import render_controller_module, render_functions, render_model
    from modelgen.codegen.standard import model_functions
    from modelgen.controllers.scenario import module_name

    model = setup.model
    plant_fns = model_functions(model, ("rhs", "output") if model.outputs else ("rhs",))
    ref_fns = setup.reference.functions
    ref_name = module_name(setup.scenario.name, "reference")
    with tempfile.TemporaryDirectory(prefix="modelgen-sweep-") as tmp:
        root = Path(tmp)
        files = {
            model.name: render_model(model).files,
            ref_name: render_functions(
                ref_name, ref_fns, f"the reference of scenario {setup.scenario.name}"
            ),
            case.module: render_controller_module(
                case.module, case.controller, case.functions, case.recipe.origin
            ).files,
        }
        mods = {}
        for name, rendered in files.items():
            text = next(t for rel, t in rendered.items() if Path(rel).name == f"{name}.py")
            path = root / f"{name}.py"
            path.write_text(text)
            mods[name] = load_numpy_module(path)
    return CaseCode(
        BatchBackend(mods[model.name], plant_fns),
        BatchBackend(mods[ref_name], ref_fns),
        BatchBackend(mods[case.module], case.functions),
    )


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


@dataclass(frozen=True)
class _Roles:
    """What the loop reads of a case on every step, taken once (a controller builds its
    extra functions anew on each access)."""

    gain: str | None
    domain: str | None
    tracks: bool

    @classmethod
    def of(cls, case: ControllerCase) -> _Roles:
        return cls(case.gain_function, case.domain_function, case.controller.tracks_reference)


def _classify(setup, case, roles: _Roles, code: CaseCode, t: float, z: np.ndarray) -> np.ndarray:
    """The status index (into :data:`STATUSES`) of each row of z, in the verifier's order:
    each monitored block (escape, then lost definiteness), the domain, non-finite states."""
    out = np.zeros(len(z), dtype=np.int8)
    blocks = case.monitor.blocks if case.monitor is not None else ()
    for _, mon in blocks:
        P = mon.matrix(z)
        fin = np.all(np.isfinite(P), axis=(-2, -1))
        e = np.full(P.shape[:-1], np.nan)
        if fin.any():
            e[fin] = np.linalg.eigvalsh(P[fin])
        escape = ~fin | (e[:, -1] > ESCAPE_NORM)
        lost = ~escape & (e[:, 0] <= 0.0)
        out[(out == 0) & escape] = STATUSES.index("finite_escape")
        out[(out == 0) & lost] = STATUSES.index("lost_positive_definiteness")
    if roles.domain is not None:
        _, values = case_values(setup, case, t, z, code.reference, code.plant)
        margin = np.min(call(code.controller, case, roles.domain, values), axis=-1)
        out[(out == 0) & ~(margin > 0.0)] = STATUSES.index("left_domain")
    bad = ~np.all(np.isfinite(z), axis=-1)
    out[(out == 0) & bad] = STATUSES.index("integration_failed")
    return out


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
    """What a driver records for a batch at the metric samples: plant state ``x`` (S, B, n),
    reference ``xr`` (S, B, n_ref), control ``u`` (S, B, m) (the u held over the next step;
    at the horizon the law at the final state), gain ``K`` (S, B, size) or None; and per
    sample its status index and the time it stopped."""

    t: np.ndarray
    x: np.ndarray
    xr: np.ndarray
    u: np.ndarray
    K: np.ndarray | None
    status: np.ndarray
    t_end: np.ndarray


@functools.lru_cache(maxsize=16)
def _lambdified(exprs: tuple, t):
    import sympy as sp

    return sp.lambdify([t], list(exprs), modules="numpy")


def batched_disturbance(setup: ScenarioSetup, knobs: np.ndarray):
    """d(t) per sample, ``amplitude * d_scenario(t + phase)`` (``knobs`` = (amplitude,
    phase) rows of shape (2, B)): a function of t returning (B, n_d)."""
    import sympy as sp

    from modelgen.controllers.signals import TIME

    amplitude, phase = knobs
    f = _lambdified(tuple(sp.sympify(e) for e in setup.scenario.disturbance.exprs), TIME)

    def d(t: float) -> np.ndarray:
        vals = f(t + phase)
        return amplitude[:, None] * np.stack(
            [np.broadcast_to(v, phase.shape) for v in vals], axis=-1
        )

    return d


def _rk4(f, y: np.ndarray, t: float, dt: float) -> np.ndarray:
    k1 = f(t, y)
    k2 = f(t + dt / 2, y + dt / 2 * k1)
    k3 = f(t + dt / 2, y + dt / 2 * k2)
    k4 = f(t + dt, y + dt * k3)
    return y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _plant_step(setup, code: CaseCode, x, u, t: float, dt: float, p) -> np.ndarray:
    """The one place the sweep calls the generated plant: x' = rhs(x, u, d(t)[, p]) over one
    step with u held."""
    extra = () if p is None else (p,)
    return _rk4(lambda tt, xx: code.plant("rhs", xx, u, setup.disturbance(tt), *extra), x, t, dt)


def run_batch(
    setup: ScenarioSetup,
    case: ControllerCase,
    code: CaseCode,
    x0: np.ndarray,
    p: np.ndarray | None,
) -> list[dict[str, Any]]:
    """Simulate one sampled-data closed loop per row of ``x0`` (plant initial states,
    ``(B, n)``) and ``p`` (plant parameter vectors ``(B, n_p)``, or None for the scenario's)
    on the generated numpy code; per sample ``{"status", "t_end", metric: value}``."""
    return sampled_rows(setup, case, simulate_numpy(setup, case, code, x0, p))


def simulate_numpy(
    setup,
    case,
    code: CaseCode,
    x0: np.ndarray,
    p: np.ndarray | None,
    knobs: np.ndarray | None = None,
) -> Sampled:
    """The batch on the generated numpy code (see the module docstring); ``knobs`` (2, B):
    per sample the disturbance's amplitude and phase (:data:`~modelgen.verify.sweep.sampling.
    DISTURBANCE_KNOBS`), or None for the scenario's disturbance."""
    batch, n = len(x0), setup.model.n_states
    if p is None and setup.p is not None:
        p = np.tile(setup.p, (batch, 1))
    dt, steps, ks = sample_steps(setup)
    record = {int(k): j for j, k in enumerate(ks)}
    _, z_nominal, _ = closed_loop(setup, case, code.plant, code.controller, code.reference)
    z = np.tile(z_nominal, (batch, 1))
    z[:, :n] = x0
    roles = _Roles.of(case)
    ode, nr = setup.reference.is_ode, setup.reference.n
    names = [name for name, _ in case.signal_roles]
    params = {**case.params, **{initial_value_field(b): v for b, v in case.init.items()}}
    step = getattr(code.controller.module, "step", None) if case.block_slices else None
    S, m = len(ks), setup.model.n_inputs
    X, U = np.full((S, batch, n), np.nan), np.full((S, batch, m), np.nan)
    XR = np.full((S, batch, len(setup.xr0)), np.nan)
    K = None
    status = np.zeros(batch, dtype=np.int8)
    t_end = np.full(batch, steps * dt)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for k in range(steps + 1):
            act = np.nonzero(status == 0)[0]
            if not len(act):
                break
            t = k * dt
            # a stopped sample drops out: the others' numbers never depend on it
            rows = replace(setup, p=p[act]) if p is not None else setup
            if knobs is not None:
                rows = replace(rows, disturbance=batched_disturbance(setup, knobs[:, act]))
            za = z[act]
            by_role, values = case_values(rows, case, t, za, code.reference, code.plant)
            last = k == steps
            if step is not None and not last:
                state = {b: za[:, o : o + size].copy() for b, o, size in case.block_slices}
                u = step(state, params, *[values[nm] for nm in names], dt)
            else:
                u = call(code.controller, case, CONTROL_FUNCTION, values)
            u = np.broadcast_to(u, (len(act), m))
            if k in record:
                j = record[k]
                X[j, act], U[j, act] = za[:, :n], u
                XR[j, act] = np.broadcast_to(by_role[Role.REFERENCE], (len(act), XR.shape[-1]))
                if roles.gain is not None:
                    g = call(code.controller, case, roles.gain, values)
                    if K is None:
                        K = np.full((S, batch, g.shape[-1]), np.nan)
                    K[j, act] = g
            if last:
                break
            zn = za.copy()
            zn[:, :n] = _plant_step(
                rows, code, za[:, :n], u, t, dt, p[act] if p is not None else None
            )
            if ode:
                zn[:, n : n + nr] = _rk4(
                    lambda _t, xr: code.reference("reference_rhs", xr), za[:, n : n + nr], t, dt
                )
            for b, o, size in case.block_slices:
                zn[:, o : o + size] = state[b]
            found = _classify(rows, case, roles, code, t + dt, zn)
            z[act] = zn
            stopped = act[found != 0]
            status[stopped] = found[found != 0]
            t_end[stopped] = t + dt
    return Sampled(ks * dt, X, XR, U, K, status, t_end)


def sampled_rows(setup: ScenarioSetup, case: ControllerCase, s: Sampled) -> list[dict[str, Any]]:
    """Per sample ``{"status", "t_end", metric: value}`` from what a driver recorded: the
    tracking error on the tracked states, the spectral norm of the gain (inf when not
    finite), :func:`~modelgen.verify.simulate.tracking_metrics` (metrics NaN unless the run
    reached the horizon; a settling time that never comes is inf)."""
    roles = _Roles.of(case)
    sc = setup.scenario
    m = setup.model.n_inputs
    tracked = sc.tracked_states(s.x)
    err = tracked - s.xr if roles.tracks else np.zeros_like(tracked)
    if s.K is not None:
        Km = s.K.reshape(s.K.shape[:-1] + (m, -1)) if s.K.shape[-1] % m == 0 else s.K[..., None, :]
        fin = np.all(np.isfinite(Km), axis=(-2, -1))
        kn = np.full(fin.shape, np.inf)
        if fin.any():
            # ||K||_2 = sqrt(lambda_max) of the smaller Gram matrix: eigvalsh of m x m
            # matrices is ten times faster than the SVD behind np.linalg.norm(K, 2)
            G = Km[fin]
            G = (
                G @ np.swapaxes(G, -1, -2)
                if G.shape[-2] <= G.shape[-1]
                else (np.swapaxes(G, -1, -2) @ G)
            )
            kn[fin] = np.sqrt(np.maximum(np.linalg.eigvalsh(G)[..., -1], 0.0))
    else:
        kn = np.zeros(s.x.shape[:2])
    names = metric_names(setup, case)
    claim_states = sc.section("claims").get("states") or []
    states = list(sc.tracked_states(np.array([st.name for st in setup.model.states])))
    idx = [states.index(st) for st in claim_states] or None
    band = sc.section("checks")["settling_band"]
    rows = []
    for b in range(s.x.shape[1]):
        row: dict[str, Any] = {"status": STATUSES[s.status[b]], "t_end": float(s.t_end[b])}
        if s.status[b] == 0:
            met = tracking_metrics(s.t, err[:, b], s.u[:, b], kn[:, b], band, idx)
            for name in names:
                v = met.get(name)
                row[name] = math.inf if v is None else float(v)
        else:
            row.update({name: math.nan for name in names})
        rows.append(row)
    return rows
