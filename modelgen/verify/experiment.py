"""Sampled-data experiments (thesis-6.6): instruments, link delay, STA, PD and thruster chain.

A scenario with an ``[experiment]`` section is simulated here instead of the continuous closed
loop. Every loop sample k (period dt = 1 / loop_hz):

1. the instruments read the true positions at t_k: depth every sample (the MS5803's conversion
   is shorter than the loop), x when a new camera frame has arrived since the last sample
   (its exposure taken at that loop sample), otherwise the last frame is held; both quantised,
   with seeded noise (:mod:`modelgen.model.instruments`);
2. the reading reaches the controller ``link_delay_samples`` samples later (the round trip of
   the Simulink-in-the-loop link, section 6.2);
3. the controller (:class:`modelgen.controllers.pd_deadzone.SampledLaw`, the numpy reference of
   the generated firmware) steps the STA with the held reading and commands integer pulses;
4. the thrusters give the curve's thrust at those pulses (:mod:`modelgen.model.thrusters`),
   held over the sample while RK4 integrates the plant (``plant_substeps`` steps).

Metrics per case: RMS and peak tracking error per active axis (true position against eq. 6.2),
the peak from ``near_zero_from_s`` on, PWM activity (mean |change| per sample, us), the time a
commanded thruster spends in the dead zone, the count of saturated commands; the STA's
t_converged and chattering RMS per channel against the true velocity
(:func:`modelgen.controllers.sta_discrete.judge`), with Levant's condition warning for L = the
run's peak |acceleration|.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from modelgen.controllers.pd_deadzone import SampledLaw, sta_gains
from modelgen.controllers.signals import TIME
from modelgen.controllers.sta import sigmoid_slope
from modelgen.controllers.sta_discrete import convergence_warning, judge, performance_table
from modelgen.model.instruments import Instrument, LinkDelay, camera_x, pressure_depth
from modelgen.model.thrusters import (
    T100_CURVE,
    ThrusterCurve,
    body_forces,
    load_curve,
)

__all__ = ["Rig", "ExperimentRun", "rig", "simulate", "case_metrics", "sta_report"]

THRUSTERS = ("port", "starboard", "vertical")
AXIS = {"x": 0, "z": 1}


@dataclass(frozen=True)
class Rig:
    """The experiment's fixed parts: loop, instruments, link, thruster curve."""

    dt: float
    horizon: float
    plant_substeps: int
    delay: LinkDelay
    seed: int
    camera: Instrument
    depth: Instrument
    curve: ThrusterCurve
    near_zero_from: float

    @property
    def b(self) -> tuple[float, float]:
        """The STA's sigmoid slope per channel (x, z): s(resolution) = 0.99."""
        return sigmoid_slope(self.camera.resolution), sigmoid_slope(self.depth.resolution)


def _curve(name: str, scenario_dir: Path) -> ThrusterCurve:
    if name == "t100":
        return load_curve(T100_CURVE)
    path = Path(name)
    return load_curve(path if path.is_absolute() else scenario_dir / path)


def rig(scenario) -> Rig:
    """The rig of a scenario's ``[experiment]`` section."""
    e = scenario.section("experiment")
    cam = camera_x(e["camera_fps"], e["camera_span_m"], e["camera_pixels"], e["camera_jitter_px"])
    depth = pressure_depth(e["pressure_rms_mbar"], e["pressure_step_mbar"])
    return Rig(
        1.0 / e["loop_hz"], scenario.horizon, e["plant_substeps"],
        LinkDelay(e["link_delay_samples"]), e["seed"], cam, depth,
        _curve(e["thruster_curve"], scenario.path.parent), e["near_zero_from_s"],
    )  # fmt: skip


def law(rig_: Rig, fields: dict) -> SampledLaw:
    """The case's sampled law on this rig (compensation on the rig's curve)."""
    return SampledLaw.from_fields(fields, rig_.b, rig_.dt, rig_.curve)


def _plant(scenario):
    """f(x, u, d) of the scenario's model with its parameter values, as numpy."""
    m = scenario.model()
    values = {s: scenario.parameter_values[s.name] for s in m.parameters}
    rhs = [sp.sympify(r).xreplace(values) for r in m.rhs]
    return sp.lambdify((list(m.states), list(m.inputs), list(m.disturbances)), rhs, "numpy")


def _reference(scenario, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(r, r') on the grid ``t``: one column per tracked position."""
    sig = scenario.reference_t
    out = []
    for exprs in (sig.exprs, sig.first):
        f = sp.lambdify(TIME, list(exprs), "numpy")
        out.append(np.stack([np.broadcast_to(v, t.shape) for v in f(t)], axis=-1))
    return out[0], out[1]


@dataclass
class ExperimentRun:
    """One sampled-data run, one row per loop sample."""

    t: np.ndarray
    x: np.ndarray  # true plant state at t_k
    r: np.ndarray  # reference positions
    rd: np.ndarray
    meas: np.ndarray  # what the controller used (delayed, held, quantised, noisy)
    gamma: np.ndarray  # STA states after the step, [channel, (gamma1, gamma2)]
    force: np.ndarray  # commanded X, Z
    pulses: np.ndarray  # integer us per thruster
    saturated: np.ndarray
    thrust: np.ndarray  # realised thrust per thruster
    accel: np.ndarray  # true accelerations x'', z'' over each sample (its start)
    status: str


def _readings(rig_: Rig, x_true: np.ndarray, k: int, last: dict, rng) -> np.ndarray:
    """The instruments' readings at loop sample k (camera held between frames)."""
    frame = int(np.floor(k * rig_.dt * rig_.camera.rate_hz + 1e-9))
    if frame != last.get("frame"):
        last["frame"] = frame
        last["x"] = float(rig_.camera.measure(np.array([x_true[0]]), rng)[0])
    z = float(rig_.depth.measure(np.array([x_true[1]]), rng)[0])
    return np.array([last["x"], z])


def _rk4(f, x, u, d, h: float, n: int) -> np.ndarray:
    for _ in range(n):
        k1 = np.asarray(f(x, u, d))
        k2 = np.asarray(f(x + h / 2 * k1, u, d))
        k3 = np.asarray(f(x + h / 2 * k2, u, d))
        k4 = np.asarray(f(x + h * k3, u, d))
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def simulate(scenario, rig_: Rig, fields: dict, x0: np.ndarray) -> ExperimentRun:
    """The sampled-data loop of the module docstring for one case."""
    f, law_ = _plant(scenario), law(rig_, fields)
    n = int(round(rig_.horizon / rig_.dt)) + 1
    t = np.arange(n) * rig_.dt
    r, rd = _reference(scenario, t)
    rng = np.random.default_rng(rig_.seed)
    dist = sp.lambdify(TIME, list(scenario.disturbance.exprs), "numpy")
    rows = {k: [] for k in ("x", "meas", "gamma", "force", "pulses", "thrust", "accel", "sat")}
    x, gamma, last, queue = np.array(x0, dtype=float), np.zeros((2, 2)), {}, []
    status = "ok"
    for k in range(n):
        queue.append(_readings(rig_, x, k, last, rng))
        meas = queue.pop(0) if len(queue) > rig_.delay.samples else queue[0]
        gamma, force, pulses = law_.step(gamma, meas, r[k], rd[k])
        sat = np.array([law_.comp_x.saturated(law_.share_x * force[0])] * 2
                       + [law_.comp_z.saturated(force[1])])  # fmt: skip
        thrust = rig_.curve.thrust(pulses.astype(float))
        u = body_forces(thrust)
        d = np.asarray(dist(t[k]), dtype=float) * np.ones(len(scenario.model().disturbances))
        accel = np.asarray(f(x, u, d))[2:]
        for key, v in zip(rows, (x, meas, gamma, force, pulses, thrust, accel, sat), strict=True):
            rows[key].append(np.array(v))
        x = _rk4(f, x, u, d, rig_.dt / rig_.plant_substeps, rig_.plant_substeps)
        if not np.all(np.isfinite(x)):
            status = f"non-finite plant state at t = {t[k]:.3g} s"
            break
    a = {key: np.array(v) for key, v in rows.items()}
    m = len(a["x"])
    return ExperimentRun(t[:m], a["x"], r[:m], rd[:m], a["meas"], a["gamma"], a["force"],
                         a["pulses"], a["sat"], a["thrust"], a["accel"], status)  # fmt: skip


def case_metrics(run: ExperimentRun, rig_: Rig, axes: str) -> dict[str, Any]:
    """The metrics of the module docstring, by name (per active axis and per thruster)."""
    out: dict[str, Any] = {"status": run.status, "samples": len(run.t)}
    late = run.t >= rig_.near_zero_from
    for axis in axes:
        c = AXIS[axis]
        err = run.r[:, c] - run.x[:, c]
        out[f"rms_error_{axis}"] = float(np.sqrt(np.mean(err**2)))
        out[f"peak_error_{axis}"] = float(np.max(np.abs(err)))
        out[f"peak_error_{axis}_late"] = float(np.max(np.abs(err[late]))) if late.any() else None
    lo, hi = rig_.curve.dead_zone
    commanded = np.abs(run.force[:, [0, 0, 1]]) > 0
    for j, name in enumerate(THRUSTERS):
        p = run.pulses[:, j].astype(float)
        out[f"pwm_activity_{name}_us"] = float(np.mean(np.abs(np.diff(p)))) if len(p) > 1 else 0.0
        out[f"pwm_min_{name}_us"], out[f"pwm_max_{name}_us"] = int(p.min()), int(p.max())
        stuck = commanded[:, j] & (p >= lo) & (p <= hi)
        out[f"dead_zone_s_{name}"] = float(np.count_nonzero(stuck) * rig_.dt)
        out[f"saturated_{name}"] = int(np.count_nonzero(run.saturated[:, j]))
    out["saturated_commands"] = int(np.count_nonzero(run.saturated))
    return out


def sta_report(run: ExperimentRun, law_: SampledLaw) -> dict[str, Any]:
    """t_converged and chattering RMS per channel; the Levant (1998) check for L = the run's
    peak |acceleration| of that channel (a warning line, or None)."""
    out: dict[str, Any] = {"t_converged": {}, "chattering_rms": {}, "warnings": [],
                           "lipschitz": {}, "substeps": {}, "b": {}}  # fmt: skip
    for axis, c in AXIS.items():
        tc, rms = judge(run.t, run.gamma[:, c, 1], run.x[:, 2 + c])
        L = float(np.max(np.abs(run.accel[:, c])))
        out["t_converged"][axis], out["chattering_rms"][axis] = tc, rms
        out["lipschitz"][axis], out["b"][axis] = L, law_.b[c]
        out["substeps"][axis] = law_.substeps[c]
        if L > 0:
            w = convergence_warning(law_.k1, law_.k2, L, f"STA {axis}")
            if w:
                out["warnings"].append(w)
    return out


def _summary(name: str, m: dict[str, Any], sta: dict[str, Any]) -> str:
    errs = ", ".join(f"{a} RMS {m[f'rms_error_{a}']:.3g} m, peak {m[f'peak_error_{a}']:.3g} m"
                     for a in "xz" if f"rms_error_{a}" in m)  # fmt: skip
    pwm = ", ".join(f"{th} {m[f'pwm_min_{th}_us']}-{m[f'pwm_max_{th}_us']} us"
                    for th in ("port", "vertical"))  # fmt: skip
    dz = ", ".join(f"{th} {m[f'dead_zone_s_{th}']:.3g} s" for th in ("port", "vertical"))
    chat = ", ".join(f"{a} {v:.3g} m/s" for a, v in sta["chattering_rms"].items() if v is not None)
    return (f"{name}: {errs}; PWM {pwm}; dead zone {dz}; saturated commands "
            f"{m['saturated_commands']}; STA chattering RMS {chat}")  # fmt: skip


def run_scenario(scenario, env, say) -> tuple[list, dict[str, ExperimentRun]]:
    """Simulate every case, fill the scenario's JSON section (``controllers``, ``sta``,
    ``claims``), return the checks and the runs (for the plots)."""
    from modelgen.verify.runner import claim_verdict

    out = env.report["scenarios"][scenario.name]
    rig_ = rig(scenario)
    out["experiment"] = {
        "dt": rig_.dt, "link_delay_s": rig_.delay.seconds(rig_.dt),
        "camera": rig_.camera.source, "depth": rig_.depth.source, "curve": rig_.curve.source,
        "dead_zone_us": list(rig_.curve.dead_zone), "b": dict(zip("xz", rig_.b, strict=True)),
    }  # fmt: skip
    checks, runs, metrics = [], {}, {}
    out["controllers"], out["sta"], out["warnings"] = {}, {}, []
    for spec in scenario.cases:
        say(f"{scenario.name}: sampled-data run of {spec.name}")
        x0 = np.array(spec.x0) if spec.x0 is not None else scenario.x0
        run = simulate(scenario, rig_, spec.fields, x0)
        runs[spec.name] = run
        m = case_metrics(run, rig_, spec.fields["axes"])
        sta = sta_report(run, law(rig_, spec.fields))
        metrics[spec.name] = m
        out["controllers"][spec.name] = {
            "kind": spec.kind,
            "axes": spec.fields["axes"],
            "command": spec.fields["command"],
            "metrics": m,
        }
        out["sta"][spec.name] = sta
        for w in sta["warnings"]:
            out["warnings"].append(f"{spec.name}: {w}")
            say(f"{scenario.name}: warning: {spec.name}: {w}")
        out["notes"].append(_summary(spec.name, m, sta))
        checks.append(
            env.check(
                f"{spec.name}/simulated",
                f"{spec.name}: sampled-data run",
                run.status == "ok",
                f"{run.status}, {len(run.t)} samples",
            )
        )
    checks += firmware_checks(scenario, env, rig_, runs, out)
    out["sta_table"] = sta_table(scenario, rig_)
    out["notes"] += [
        f"discrete STA, {out['sta_table']['channel']}, dt = {r['dt']:.4g} s, b = "
        f"{r['b_factor']:g} x rule ({r['substeps']} sub-steps): t_converged "
        f"{r['t_converged'] if r['t_converged'] is None else round(r['t_converged'], 3)} s, "
        f"chattering RMS {r['chattering_rms']:.3g} m/s"
        for r in out["sta_table"]["rows"]
    ]
    out["claim"] = claim_verdict(scenario.section("claims"), metrics, {})
    out["claims"] = out["claim"]
    checks.append(
        env.check(
            "claim",
            "thesis claim verdict recorded",
            out["claim"]["established"],
            out["claim"]["verdict"],
        )
    )
    return checks, runs


def sta_table(scenario, rig_: Rig) -> dict[str, Any]:
    """The discrete STA's convergence time and chattering against the sample period and b
    (:func:`performance_table`) with the scenario's gains, on the depth channel (its b and its
    quantum): the table of docs/thrusters.md."""
    k1, k2 = sta_gains(scenario.cases[0].fields["sta_c"])
    rows = performance_table(k1, k2, rig_.b[1], rig_.depth.quantum)
    return {"signal": "y = 0.1 sin(t) m, 20 s, gamma(0) = 0", "channel": "z (depth)",
            "k1": k1, "k2": k2, "b_rule": rig_.b[1], "rows": rows}  # fmt: skip


#: The float firmware's forces against the double reference along a replayed run (relative to
#: max(1, |F|)): the contract of issue 14 ("to 1e-5 in float").
FIRMWARE_TOL = 1e-5


def _replay(lib, scenario, rig_: Rig, run: ExperimentRun, fields: dict) -> tuple[bool, str]:
    """One case's run replayed through the compiled ``*_step``: (passed, detail)."""
    law_ = law(rig_, fields)
    forces, pulses = lib.replay(law_, run.meas, run.r, run.rd)
    dev = float(np.max(np.abs(forces - run.force) / np.maximum(1.0, np.abs(run.force))))
    share = np.float32(law_.share_x) * forces[:, 0].astype(np.float32)
    own = np.stack(
        [law_.comp_x.pulse(share, np.float32)] * 2
        + [law_.comp_z.pulse(forces[:, 1].astype(np.float32), np.float32)],
        axis=1,
    )
    on = np.array(["x" in law_.axes] * 2 + ["z" in law_.axes])
    own = np.where(on, own, 1500)
    exact = bool(np.array_equal(pulses, own))
    diff = np.abs(pulses - run.pulses)
    ok = dev <= FIRMWARE_TOL and exact and int(diff.max()) <= 1
    return ok, (
        f"max force deviation {dev:.2e} (tol {FIRMWARE_TOL:g}); pulses "
        f"{'equal' if exact else 'NOT equal'} to the integer map of the firmware's "
        f"forces; {int(np.count_nonzero(diff))} of {diff.size} differ from the double "
        f"reference's (by at most {int(diff.max())} us: a half-microsecond tie)"
    )


def firmware_checks(scenario, env, rig_: Rig, runs: dict, out: dict) -> list:
    """Every case's run replayed through the generated firmware (``generated/firmware/``),
    compiled with gcc: forces to :data:`FIRMWARE_TOL`, pulses exactly."""
    from modelgen.codegen.firmware import (
        FIRMWARE_DIR,
        FIRMWARE_MODULE,
        compile_firmware,
        render_firmware,
    )

    src = Path(env.gen_dir) / FIRMWARE_DIR / FIRMWARE_MODULE
    if "gcc" not in env.compilers or not (src / f"{FIRMWARE_MODULE}.c").is_file():
        why = "gcc not found" if "gcc" not in env.compilers else f"{src} missing"
        env.report.setdefault("not_checked", []).append(f"{scenario.name} firmware replay ({why})")
        return []
    stale = [rel for rel, text in render_firmware().items()
             if not (Path(env.gen_dir) / rel).is_file()
             or (Path(env.gen_dir) / rel).read_text() != text]  # fmt: skip
    checks = [
        env.check(
            "firmware/up_to_date",
            "generated firmware up to date",
            not stale,
            f"stale: {', '.join(stale)} (run modelgen build)"
            if stale
            else f"{FIRMWARE_DIR}/{FIRMWARE_MODULE} matches what modelgen build renders",
        )
    ]
    lib = compile_firmware(src, Path(env.workdir) / "firmware")
    out["firmware"] = {}
    for spec in scenario.cases:
        ok, detail = _replay(lib, scenario, rig_, runs[spec.name], spec.fields)
        out["firmware"][spec.name] = {"passed": ok, "detail": detail}
        checks.append(env.check(f"{spec.name}/firmware", f"{spec.name}: generated firmware "
                                "replay", ok, detail))  # fmt: skip
    return checks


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
        for c, axis in enumerate("xz"):
            ax[0, c].plot(run.t, run.r[:, c], "k--", label="reference (eq. 6.2)")
            ax[0, c].plot(run.t, run.x[:, c], label="true")
            ax[0, c].plot(run.t, run.meas[:, c], lw=0.5, alpha=0.6, label="measured")
            ax[0, c].set_ylabel(f"{axis} [m]")
            ax[1, c].plot(run.t, run.r[:, c] - run.x[:, c])
            ax[1, c].set_ylabel(f"Delta_{axis} [m]")
            ax[3, c].plot(run.t, run.x[:, 2 + c], "k", label="true")
            ax[3, c].plot(run.t, run.gamma[:, c, 1], lw=0.6, label="STA gamma2")
            ax[3, c].set_ylabel(f"d{axis}/dt [m/s]")
        ax[2, 0].step(run.t, run.pulses[:, 0], where="post")
        ax[2, 0].set_ylabel("horizontal PWM [us]")
        ax[2, 1].step(run.t, run.pulses[:, 2], where="post")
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
