"""Sampled-data experiments (thesis-6.6): instruments, link delay, the kind's sampled law, the
actuator chain; the Python reference loop, the metrics and the scenario's report.

A scenario with an ``[experiment]`` section is simulated as its sampled-data experiment, never
as the continuous closed loop. Every loop sample k (period dt = 1 / loop_hz):

1. the instruments read the true positions at t_k: depth every sample (the MS5803's conversion
   is shorter than the loop), x when a new camera frame has arrived since the last sample
   (its exposure taken at that loop sample), otherwise the last frame is held; both quantised,
   with seeded noise (:mod:`modelgen.model.instruments`, the generator of
   :mod:`modelgen.model.noise`);
2. the reading reaches the controller ``link_delay_samples`` samples later (the round trip of
   the Simulink-in-the-loop link, section 6.2);
3. the case's sampled-data law (its kind's, through :meth:`Controller.sampled_law
   <modelgen.controllers.base.Controller.sampled_law>`; thesis-6.6's: the STA stepped with
   the held reading, the PD, integer pulses) steps;
4. the actuators give the curve's thrust at those commands (:mod:`modelgen.model.thrusters`),
   the law's allocation the plant's inputs, held over the sample while RK4 integrates the
   plant (``plant_substeps`` steps; a disturbance is evaluated at the stage times).

Two paths run that loop. The compiled C loop (:mod:`modelgen.verify.experiment_compiled`:
the firmware step, the loop module's ``loop_plant_rhs``, the instruments in C) gives the
verdicts; :func:`simulate` here is its independent reference: the law's numpy step, the
model's right-hand side through SymPy's lambdify, numpy's interpolation of the curve, the same
noise generator in Python. ``<case>/c_loop`` compares them sample by sample.

Metrics per case: RMS and peak tracking error per active axis (true position against eq. 6.2),
the peak from ``near_zero_from_s`` on, PWM activity (mean |change| per sample, us), the time a
commanded thruster spends in the dead zone, the count of saturated commands; the STA's
t_converged and chattering RMS per channel against the true velocity
(:func:`modelgen.controllers.sta_discrete.judge`), with Levant's condition warning for L = the
run's peak |acceleration|.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from modelgen.controllers.base import Role
from modelgen.controllers.sampled import Rig, rig, sampled_law
from modelgen.controllers.signals import TIME
from modelgen.controllers.sta_discrete import (
    convergence_warning,
    judge,
    performance_table,
    rms_error,
    total_variation_ratio,
)
from modelgen.errors import ModelgenError
from modelgen.model.noise import NoiseStream

__all__ = ["Rig", "ExperimentRun", "rig", "case_law", "simulate", "finish_run", "case_metrics",
           "sta_report", "sta_table", "record_case", "rig_report", "plots", "allocate"]  # fmt: skip


def case_law(scenario, spec, rig_: Rig):
    """The sampled-data law of case ``spec`` on ``rig_`` (its kind's, through the protocol)."""
    return sampled_law(scenario, spec, rig_)


@lru_cache(maxsize=8)
def _plant_of(model):
    """f(x, u, d, p) of a model's right-hand side, as numpy (the reference path's plant)."""
    rhs = [sp.sympify(r) for r in model.rhs]
    args = (list(model.states), list(model.inputs), list(model.disturbances),
            list(model.parameters))  # fmt: skip
    return sp.lambdify(args, rhs, "numpy")


def _reference(scenario, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(r, r') on the grid ``t``: one column per tracked position."""
    sig = scenario.reference_t
    if sig is None:
        raise ModelgenError(f"{scenario.path.name}: an [experiment] needs [reference] x(t)")
    out = []
    for exprs in (sig.exprs, sig.first):
        f = sp.lambdify(TIME, list(exprs), "numpy")
        out.append(np.stack([np.broadcast_to(v, t.shape) for v in f(t)], axis=-1))
    return out[0], out[1]


@dataclass
class ExperimentRun:
    """One sampled-data run, one row per loop sample. ``x``'s columns are the plant's
    ``states``, ``r``/``rd``'s the reference's ``tracked`` states, ``meas``'s the law's
    ``measured`` ones; ``estimate`` holds the estimator's values of the ``estimated`` states
    (the STA's gamma2), one column each."""

    t: np.ndarray
    x: np.ndarray  # true plant state at t_k
    xdot: np.ndarray  # its derivative at t_k (the sample's thrust applied)
    r: np.ndarray  # reference positions
    rd: np.ndarray
    meas: np.ndarray  # what the controller used (delayed, held, quantised, noisy)
    ctrl: np.ndarray  # the law's recorded state after the step
    force: np.ndarray  # its command (X, Z)
    pulses: np.ndarray  # integer actuator commands (us)
    saturated: np.ndarray
    thrust: np.ndarray  # realised thrust per actuator
    status: str
    states: tuple[str, ...] = ()
    tracked: tuple[str, ...] = ()
    estimated: tuple[str, ...] = ()
    estimate: np.ndarray | None = None

    def column(self, state: str) -> np.ndarray:
        """The true plant state ``state`` per sample."""
        return self.x[:, self.states.index(state)]

    def error(self, state: str) -> np.ndarray:
        """Reference minus true value of the tracked state ``state``."""
        return self.r[:, self.tracked.index(state)] - self.column(state)


def finish_run(scenario, law, t, x, xdot, sig: dict, meas, ctrl, force, pulses, thrust,
               status: str) -> ExperimentRun:  # fmt: skip
    """An :class:`ExperimentRun` from either path's rows: saturation and the estimator's
    columns from the law, names from the scenario."""
    est = law.estimator
    names = tuple(s.name for s in scenario.model().states)
    tracked = names if scenario.tracked is None else tuple(names[i] for i in scenario.tracked)
    pulses = np.asarray(pulses).astype(np.int64)
    return ExperimentRun(
        t, x, xdot, sig[Role.REFERENCE], sig[Role.REFERENCE_DOT], meas, ctrl, force, pulses,
        law.saturated(force) if len(force) else np.zeros((0, len(law.actuators)), bool),
        thrust, status, names, tracked,
        tuple(est.estimates) if est is not None else (),
        ctrl[:, list(est.index)] if est is not None else None,
    )  # fmt: skip


def allocate(allocation, thrust: np.ndarray) -> np.ndarray:
    """The plant's inputs from the thrusts, term by term as the generated C adds them (a unit
    coefficient unwritten, zeros skipped, left to right)."""
    out = []
    for coeffs in allocation:
        acc = None
        for a, c in enumerate(coeffs):
            if c != 0.0:
                term = thrust[a] if c == 1.0 else float(c) * thrust[a]
                acc = term if acc is None else acc + term
        out.append(0.0 if acc is None else acc)
    return np.array(out, dtype=float)


class _Instruments:
    """The rig's channels for the law's measured states: a reading when the channel's sample
    count changes (every sample at rate 0), held otherwise; the link delay's line."""

    def __init__(self, rig_: Rig, law, states: tuple[str, ...], seed: int,
                 faults=()) -> None:  # fmt: skip
        chans = {s: (inst, rate) for s, inst, rate in rig_.sampling()}
        self.chans = [(states.index(s), *chans[s]) for s in law.measured]
        self.rng, self.dt, self.delay = NoiseStream(seed), rig_.dt, rig_.delay.samples
        self.frames: list = [None] * len(self.chans)
        self.held = np.zeros(len(self.chans))
        self.line: list[np.ndarray] = []
        # the sensor faults by channel (the generated loop's sensor_faults), and what each
        # channel sent last (a stuck sensor keeps it)
        self.faults = [(law.measured.index(w.signal), w) for w in faults if w.on_sensor]
        self.last = np.zeros(len(self.chans))

    def read(self, x: np.ndarray, k: int) -> np.ndarray:
        """The reading the controller gets at sample k (the one taken ``delay`` before)."""
        for c, (i, inst, rate) in enumerate(self.chans):
            frame = int(math.floor(k * self.dt * rate + 1e-9)) if rate > 0 else k
            if frame != self.frames[c]:
                self.frames[c] = frame
                self.held[c] = float(inst.measure(np.array([x[i]]), self.rng)[0])
        sent = self.held.copy()
        if self.faults:
            sent = self._faulty(sent, k * self.dt)
        self.line.append(sent)
        return self.line.pop(0) if len(self.line) > self.delay else self.line[0]

    def _faulty(self, sent: np.ndarray, t: float) -> np.ndarray:
        """The readings through the sensor windows active at t, in order."""
        for c, w in self.faults:
            if window_on(w, t, self.dt):
                sent[c] = {"nan": math.nan, "stuck": self.last[c],
                           "scale": w.factor * sent[c]}[w.kind]  # fmt: skip
        self.last = sent.copy()
        return sent


def window_on(w, t: float, dt: float) -> bool:
    """Whether fault window ``w`` covers the sample at t (the generated loops' rule:
    start - dt/2 <= t < start + duration - dt/2)."""
    return w.start - 0.5 * dt <= t < w.start + w.duration - 0.5 * dt


def _rk4(f, x, u, dist, p, t: float, h: float, n: int) -> np.ndarray:
    """``n`` classic RK4 steps of ``h`` from (t, x) with u held, d(t) at the stage times."""
    for m in range(n):
        ts = t + m * h
        k1 = np.asarray(f(x, u, dist(ts), p), dtype=float)
        k2 = np.asarray(f(x + h / 2 * k1, u, dist(ts + h / 2), p), dtype=float)
        k3 = np.asarray(f(x + h / 2 * k2, u, dist(ts + h / 2), p), dtype=float)
        k4 = np.asarray(f(x + h * k3, u, dist(ts + h), p), dtype=float)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def simulate(scenario, rig_: Rig, law, x0: np.ndarray, *, seed: int | None = None,
             params: np.ndarray | None = None, faults=()) -> ExperimentRun:  # fmt: skip
    """The Python reference loop of the module docstring for one law: noise seed ``seed``
    (default the rig's), plant parameters ``params`` (the model's order; default the
    scenario's), injected ``faults`` (:class:`~modelgen.controllers.faults.FaultWindow` s:
    the generated loop's rules, templates/c/experiment.h.jinja)."""
    model = scenario.model()
    f = _plant_of(model)
    p = scenario.parameter_vector(model) if params is None else np.asarray(params, float)
    t = np.arange(rig_.n_samples) * rig_.dt
    r, rd = _reference(scenario, t)
    feed = {Role.REFERENCE: r, Role.REFERENCE_DOT: rd}
    if any(role not in feed for role in law.signals):
        raise ModelgenError(f"the reference loop feeds {', '.join(feed)}, not {law.signals}")
    dist, names = scenario.disturbance_function(), tuple(s.name for s in model.states)
    inst = _Instruments(rig_, law, names, rig_.seed if seed is None else seed, faults)
    drops = [(law.actuators.index(w.signal), w) for w in faults if not w.on_sensor]
    x, state, status = np.array(x0, dtype=float), law.init(), "ok"
    rows: dict[str, list] = {k: [] for k in ("x", "xdot", "meas", "ctrl", "cmd", "act", "thr")}
    for k in range(len(t)):
        meas = inst.read(x, k)
        state, cmd, act = law.step(state, meas, *(feed[role][k] for role in law.signals))
        thrust = rig_.curve.thrust(np.asarray(act, dtype=float))
        for a, w in drops:  # a dropped actuator delivers no thrust
            if window_on(w, t[k], rig_.dt):
                thrust[a] = 0.0
        u = allocate(law.allocation, thrust)
        xdot = np.asarray(f(x, u, dist(t[k]), p), dtype=float)
        for key, v in zip(rows, (x, xdot, meas, law.record(state), cmd, act, thrust), strict=True):
            rows[key].append(np.array(v))
        x = _rk4(f, x, u, dist, p, t[k], rig_.dt / rig_.plant_substeps, rig_.plant_substeps)
        if not np.all(np.isfinite(x)):
            bad = names[int(np.flatnonzero(~np.isfinite(x))[0])]
            status = f"non-finite plant state {bad} at t = {t[k] + rig_.dt:.3g} s"
            break
    a = {key: np.array(v) for key, v in rows.items()}
    m = len(a["x"])
    return finish_run(scenario, law, t[:m], a["x"], a["xdot"],
                      {Role.REFERENCE: r[:m], Role.REFERENCE_DOT: rd[:m]}, a["meas"],
                      a["ctrl"], a["cmd"], a["act"], a["thr"], status)  # fmt: skip


def _lead_actuators(law) -> list[int]:
    """The first actuator of each command entry (port for X, vertical for Z): the ones the
    summary and the figures show."""
    out: dict[int, int] = {}
    for j, d in enumerate(law.drives):
        out.setdefault(d, j)
    return [out[d] for d in sorted(out)]


def case_metrics(run: ExperimentRun, rig_: Rig, law) -> dict[str, Any]:
    """The metrics of the module docstring, by name (per active axis and per actuator)."""
    out: dict[str, Any] = {"status": run.status, "samples": len(run.t)}
    late = run.t >= rig_.near_zero_from
    for axis in law.active:
        err = run.error(axis)
        out[f"rms_error_{axis}"] = float(np.sqrt(np.mean(err**2)))
        out[f"peak_error_{axis}"] = float(np.max(np.abs(err)))
        out[f"peak_error_{axis}_late"] = float(np.max(np.abs(err[late]))) if late.any() else None
    lo, hi = rig_.curve.dead_zone
    commanded = np.abs(run.force[:, list(law.drives)]) > 0
    for j, name in enumerate(law.actuators):
        p = run.pulses[:, j].astype(float)
        out[f"pwm_activity_{name}_us"] = float(np.mean(np.abs(np.diff(p)))) if len(p) > 1 else 0.0
        out[f"pwm_min_{name}_us"], out[f"pwm_max_{name}_us"] = int(p.min()), int(p.max())
        stuck = commanded[:, j] & (p >= lo) & (p <= hi)
        out[f"dead_zone_s_{name}"] = float(np.count_nonzero(stuck) * rig_.dt)
        out[f"saturated_{name}"] = int(np.count_nonzero(run.saturated[:, j]))
    out["saturated_commands"] = int(np.count_nonzero(run.saturated))
    return out


def sta_report(run: ExperimentRun, law) -> dict[str, Any]:
    """t_converged and chattering RMS per estimator channel (named by its measured state);
    the Levant (1998) check for L = the run's peak |acceleration| of that channel (a warning
    line, or None). Empty for a law without an estimator."""
    out: dict[str, Any] = {"t_converged": {}, "chattering_rms": {}, "warnings": [],
                           "lipschitz": {}, "substeps": {}, "b": {}, "rms_error": {},
                           "tv_ratio": {}}  # fmt: skip
    sta = law.estimator
    if sta is None:
        return out
    out["discretisation"], out["form"] = sta.discretisation, sta.form
    for c, (axis, vel) in enumerate(zip(law.measured, sta.estimates, strict=True)):
        i = run.states.index(vel)
        tc, rms = judge(run.t, run.estimate[:, c], run.x[:, i])
        L = float(np.max(np.abs(run.xdot[:, i])))
        out["t_converged"][axis], out["chattering_rms"][axis] = tc, rms
        out["rms_error"][axis] = rms_error(run.estimate[:, c], run.x[:, i])
        out["tv_ratio"][axis] = total_variation_ratio(run.estimate[:, c], run.x[:, i])
        out["lipschitz"][axis], out["b"][axis] = L, sta.b[c]
        out["substeps"][axis] = sta.substeps[c]
        if L > 0:
            w = convergence_warning(sta.k1, sta.k2, L, f"STA {axis}")
            if w:
                out["warnings"].append(w)
    return out


def _summary(name: str, m: dict[str, Any], sta: dict[str, Any], law) -> str:
    errs = ", ".join(f"{a} RMS {m[f'rms_error_{a}']:.3g} m, peak {m[f'peak_error_{a}']:.3g} m"
                     for a in law.measured if f"rms_error_{a}" in m)  # fmt: skip
    lead = [law.actuators[j] for j in _lead_actuators(law)]
    pwm = ", ".join(f"{th} {m[f'pwm_min_{th}_us']}-{m[f'pwm_max_{th}_us']} us" for th in lead)
    dz = ", ".join(f"{th} {m[f'dead_zone_s_{th}']:.3g} s" for th in lead)
    chat = ", ".join(f"{a} {v:.3g} m/s" for a, v in sta["chattering_rms"].items() if v is not None)
    return (f"{name}: {errs}; PWM {pwm}; dead zone {dz}; saturated commands "
            f"{m['saturated_commands']}; STA chattering RMS {chat}")  # fmt: skip


def record_case(env, out: dict, name: str, spec, law, run: ExperimentRun, rig_: Rig, say):
    """One case's metrics, STA report, notes and ``<case>/simulated`` check (into the
    scenario's JSON section ``out``)."""
    m = case_metrics(run, rig_, law)
    sta = sta_report(run, law)
    out["controllers"][name] = {"kind": spec.kind, **law.report(), "metrics": m}
    out["sta"][name] = sta
    for w in sta["warnings"]:
        out["warnings"].append(f"{name}: {w}")
        say(f"{env.name}: warning: {name}: {w}")
    out["notes"].append(_summary(name, m, sta, law))
    check = env.check(f"{name}/simulated", f"{name}: sampled-data run", run.status == "ok",
                      f"{run.status}, {len(run.t)} samples ({out['loop']})")  # fmt: skip
    return m, check


def rig_report(rig_: Rig) -> dict[str, Any]:
    """The rig's numbers for the report's ``experiment`` entry."""
    return {
        "dt": rig_.dt, "link_delay_s": rig_.delay.seconds(rig_.dt),
        "camera": rig_.camera.source, "depth": rig_.depth.source, "curve": rig_.curve.source,
        "dead_zone_us": list(rig_.curve.dead_zone), "b": dict(zip("xz", rig_.b, strict=True)),
        "seed": rig_.seed, "noise": "xoshiro256** (SplitMix64 seeding), polar-method normals",
    }  # fmt: skip


def sta_table(law, rig_: Rig) -> dict[str, Any]:
    """The discrete STA's convergence time and chattering against the sample period and b
    (:func:`performance_table`) with the law's gains, on the depth channel (its b and its
    quantum): the table of docs/thrusters.md."""
    sta = law.estimator
    rows = performance_table(sta.k1, sta.k2, rig_.b[1], rig_.depth.quantum)
    return {"signal": "y = 0.1 sin(t) m, 20 s, gamma(0) = 0", "channel": "z (depth)",
            "k1": sta.k1, "k2": sta.k2, "b_rule": rig_.b[1], "rows": rows}  # fmt: skip


def _table_plot(name: str, table: dict, out_dir: Path, plt) -> str:
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for f in sorted({r["b_factor"] for r in table["rows"]}):
        rows = [r for r in table["rows"] if r["b_factor"] == f]
        dts = [r["dt"] for r in rows]
        ax[0].plot(dts, [r["t_converged"] for r in rows], "o-", label=f"b = {f:g} x rule")
        ax[1].plot(dts, [r["chattering_rms"] for r in rows], "o-", label=f"b = {f:g} x rule")
    ax[0].set_ylabel("t_converged [s]")
    ax[1].set_ylabel("chattering RMS [m/s]")
    for a in ax:
        a.set_xlabel("sample period dt [s]")
        a.legend(fontsize=7)
    fig.suptitle(f"{name}: discrete STA ({table['channel']}, {table['signal']})")
    fig.tight_layout()
    p = f"{name}-sta-table.png"
    fig.savefig(out_dir / p, dpi=80)
    plt.close(fig)
    return p


def plots(name: str, runs: dict[str, ExperimentRun], out_dir: Path,
          table: dict | None = None) -> list[str]:  # fmt: skip
    """Figs. 6.22-6.29 alike per case: tracking, errors, PWM, STA estimates against the true
    velocities; the STA table's plot; returns relative PNG paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for cn, run in runs.items():
        fig, ax = plt.subplots(4, 2, figsize=(11, 10), sharex=True)
        for c, axis in enumerate(run.tracked[:2]):
            ax[0, c].plot(run.t, run.r[:, c], "k--", label="reference (eq. 6.2)")
            ax[0, c].plot(run.t, run.column(axis), label="true")
            ax[0, c].plot(run.t, run.meas[:, c], lw=0.5, alpha=0.6, label="measured")
            ax[0, c].set_ylabel(f"{axis} [m]")
            ax[1, c].plot(run.t, run.error(axis))
            ax[1, c].set_ylabel(f"Delta_{axis} [m]")
            if run.estimate is not None:
                ax[3, c].plot(run.t, run.column(run.estimated[c]), "k", label="true")
                ax[3, c].plot(run.t, run.estimate[:, c], lw=0.6, label="STA gamma2")
            ax[3, c].set_ylabel(f"d{axis}/dt [m/s]")
        ax[2, 0].step(run.t, run.pulses[:, 0], where="post")
        ax[2, 0].set_ylabel("horizontal PWM [us]")
        ax[2, 1].step(run.t, run.pulses[:, -1], where="post")
        ax[2, 1].set_ylabel("vertical PWM [us]")
        ax[0, 0].legend(fontsize=7)
        ax[3, 0].legend(fontsize=7)
        for a in ax[-1]:
            a.set_xlabel("t [s]")
        fig.suptitle(f"{name} {cn}: tracking, errors, PWM, STA (figs. 6.22-6.29)")
        fig.tight_layout()
        p = f"{name}-{cn}.png"
        fig.savefig(out_dir / p, dpi=80)
        plt.close(fig)
        paths.append(p)
    if table is not None:
        paths.append(_table_plot(name, table, out_dir, plt))
    return paths
