"""A batch of closed loops in one vectorised RK4 run on the generated numpy code.

The closed loop is :func:`modelgen.verify.closed_loop.closed_loop` itself, evaluated on a
state with a leading batch axis (``z`` of shape ``(B, nz)``) through backends that keep that
axis. The integration is the verifier's fixed-step RK4 (:func:`~modelgen.verify.simulate.
integrate_rk4`: same steps, same monitor after every step, same sampling for the metrics),
with one difference a batch needs: a sample that leaves the positive definite cone, escapes,
leaves the controller's domain or turns non-finite stops *alone* (its state is kept at the
event, as the verifier's trajectory ends there) while the others go on.

The metrics of a sample are :func:`~modelgen.verify.simulate.tracking_metrics` on its samples,
exactly as the verifier computes them for one closed loop.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.controllers.base import CONTROL_FUNCTION, Role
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
    "load_case_code",
    "metric_names",
    "run_batch",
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
    from modelgen.codegen.build import render_controller_module, render_functions, render_model
    from modelgen.codegen.numpy import load_numpy_module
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
    name = roles.domain
    if name is not None:
        _, values = case_values(setup, case, t, z, code.reference, code.plant)
        margin = np.min(call(code.controller, case, name, values), axis=-1)
        out[(out == 0) & ~(margin > 0.0)] = STATUSES.index("left_domain")
    bad = ~np.all(np.isfinite(z), axis=-1)
    out[(out == 0) & bad] = STATUSES.index("integration_failed")
    return out


def _observe(setup, case, roles: _Roles, code: CaseCode, t: float, z: np.ndarray):
    """Tracking error, control and gain norm of each row at (t, z), as the verifier's
    :func:`~modelgen.verify.closed_loop.evaluate_signals` takes them."""
    by_role, values = case_values(setup, case, t, z, code.reference, code.plant)
    u = call(code.controller, case, CONTROL_FUNCTION, values)
    m = setup.model.n_inputs
    if roles.gain is not None:
        K = call(code.controller, case, roles.gain, values)
        K = K.reshape(K.shape[:-1] + (m, -1)) if K.shape[-1] % m == 0 else K[..., None, :]
        fin = np.all(np.isfinite(K), axis=(-2, -1))
        kn = np.full(len(z), np.inf)
        if fin.any():
            kn[fin] = np.linalg.norm(K[fin], 2, axis=(-2, -1))
    else:
        kn = np.zeros(len(z))
    tracked = setup.scenario.tracked_states(z[..., : setup.model.n_states])
    err = tracked - by_role[Role.REFERENCE] if roles.tracks else tracked * 0
    return err, np.broadcast_to(u, (len(z), u.shape[-1])), kn


def run_batch(
    setup: ScenarioSetup,
    case: ControllerCase,
    code: CaseCode,
    x0: np.ndarray,
    p: np.ndarray | None,
) -> list[dict[str, Any]]:
    """Simulate one closed loop per row of ``x0`` (plant initial states, ``(B, n)``) and
    ``p`` (plant parameter vectors ``(B, n_p)``, or None for the scenario's), and return per
    sample ``{"status", "t_end", metric: value}`` (metrics NaN unless the run reached the
    horizon; a settling time that never comes is inf)."""
    batch = len(x0)
    sim = setup.scenario.section("simulation")
    horizon, dt = setup.scenario.horizon, sim["rk4_dt"]
    every = max(1, int(round(horizon / dt / (sim["samples"] - 1))))
    run_setup = replace(setup, p=p) if p is not None else setup
    f, z_nominal, _ = closed_loop(run_setup, case, code.plant, code.controller, code.reference)
    z = np.tile(z_nominal, (batch, 1))
    z[:, : setup.model.n_states] = x0
    steps = int(round(horizon / dt))
    status = np.zeros(batch, dtype=np.int8)
    t_end = np.full(batch, horizon)
    roles = _Roles.of(case)
    ts, obs = [0.0], [_observe(run_setup, case, roles, code, 0.0, z)]
    sub = {}
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for k in range(steps):
            act = np.nonzero(status == 0)[0]
            if not len(act):
                break
            full = len(act) == batch
            # a stopped sample drops out of the evaluations: the others' numbers do not depend
            # on it, and its parameters must follow its rows
            if full:
                fa, za = f, z
            else:
                key = len(act)
                if key not in sub:
                    sub.clear()
                    sub[key] = _sub_loop(run_setup, case, code, act, p)
                fa, za = sub[key], z[act]
            t = k * dt
            k1 = fa(t, za)
            k2 = fa(t + dt / 2, za + dt / 2 * k1)
            k3 = fa(t + dt / 2, za + dt / 2 * k2)
            k4 = fa(t + dt, za + dt * k3)
            zn = za + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            tn = (k + 1) * dt
            found = _classify(
                run_setup if full else _rows(run_setup, act, p), case, roles, code, tn, zn
            )
            z[act] = zn
            stopped = act[found != 0]
            status[stopped] = found[found != 0]
            t_end[stopped] = tn
            if (k + 1) % every == 0 or k + 1 == steps:
                ts.append(tn)
                obs.append(_observe(run_setup, case, roles, code, tn, z))
    return _rows_metrics(setup, case, np.array(ts), obs, status, t_end)


def _rows(setup: ScenarioSetup, act: np.ndarray, p: np.ndarray | None) -> ScenarioSetup:
    return replace(setup, p=p[act]) if p is not None else setup


def _sub_loop(setup, case, code, act, p):
    f, _, _ = closed_loop(_rows(setup, act, p), case, code.plant, code.controller, code.reference)
    return f


def _rows_metrics(setup, case, t, obs, status, t_end) -> list[dict[str, Any]]:
    err = np.stack([o[0] for o in obs])  # (S, B, n_tracked)
    u = np.stack([o[1] for o in obs])
    kn = np.stack([o[2] for o in obs])
    names = metric_names(setup, case)
    sc = setup.scenario
    claim_states = sc.section("claims").get("states") or []
    states = list(sc.tracked_states(np.array([s.name for s in setup.model.states])))
    idx = [states.index(s) for s in claim_states] or None
    band = sc.section("checks")["settling_band"]
    rows = []
    for b in range(err.shape[1]):
        row: dict[str, Any] = {"status": STATUSES[status[b]], "t_end": float(t_end[b])}
        if status[b] == 0:
            m = tracking_metrics(t, err[:, b], u[:, b], kn[:, b], band, idx)
            for name in names:
                v = m.get(name)
                row[name] = math.inf if v is None else float(v)
        else:
            row.update({name: math.nan for name in names})
        rows.append(row)
    return rows
