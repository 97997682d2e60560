"""The simulation phase: each case's reference closed loop, and the generated code's against it."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from modelgen.errors import ModelgenError
from modelgen.verify.checks import Check
from modelgen.verify.phases.base import ScenarioEnv

__all__ = ["Simulate", "DIVERGENCE_FACTOR"]

#: A closed loop whose state norm grows more than this factor over its run diverges: its
#: generated-code check then also accepts agreement of the right-hand side at every sample.
DIVERGENCE_FACTOR = 100.0


class Simulate:
    """Each case: the reference closed loop (solve_ivp) for its metrics and its own checks,
    and the generated code's closed loops against the reference on identical RK4 steps. Reads
    the backends phase's ``env.made["plants"]`` and ``["backends"]``; leaves the cases'
    signals in ``env.made["signals"]`` for the figures."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """The generated-code closed-loop checks and the controllers' checks of their runs."""
        signals: dict[str, Any] = {}
        checks: list[Check] = []
        for case in setup.cases:
            if case.name in setup.skipped:
                _add_entries(env.out, case, None)
                continue
            signals[case.name], more = _simulate_case(env, setup, case)
            checks += more
        env.made["signals"] = signals
        return checks


def _simulate_case(env: ScenarioEnv, setup, case) -> tuple[dict[str, Any], list[Check]]:
    """One case's runs: its signals and its checks; its metrics into the report."""
    from modelgen.controllers.base import CaseRun
    from modelgen.verify import closed_loop as cl

    plants, backends, out = env.made["plants"], env.made["backends"], env.out
    sc = setup.scenario
    env.say(f"{env.name}: simulating {case.name}")
    ref = backends["reference"][case.name]
    traj = cl.simulate(setup, case, plants["reference"], ref, "ivp")
    sig = cl.evaluate_signals(setup, case, traj, ref, plants["reference"])
    metrics = dict(
        sig["metrics"], status=traj.status, t_event=traj.t_event, integrator=traj.to_dict()
    )
    metrics.update(_eigenvalue_metrics(case, sig))
    devs, checks = _codegen_checks(env, setup, case)
    metrics["codegen_deviation"] = devs
    if not env.compilers:
        env.report.setdefault("not_checked", []).append(
            f"{env.name}/{case.name}: closed loop with generated C (no C compiler)"
        )
    x0 = setup.x0 if case.x0 is None else case.x0
    samples = {"t": sig["t"], "x": sig["x"], "xr": sig["xr"], "u": sig["u"], **sig["blocks"]}
    e0 = float(np.linalg.norm(sc.tracked_states(x0) - setup.xr0))
    run = CaseRun(metrics, traj.event, e0, samples)
    metrics.update(case.controller.run_metrics(run))
    out["cases"][case.name]["metrics"] = metrics
    if case.controller.tracks_reference:
        out.setdefault("controllers", {})[case.name] = metrics
    _add_entries(out, case, run)
    for c in case.controller.checks(run):
        checks.append(
            env.check(f"{case.name}/{c.id}", f"{case.name}: {c.title or c.id}", c.passed, c.detail)
        )
    return sig, checks


def _eigenvalue_metrics(case, sig: dict[str, Any]) -> dict[str, float | None]:
    """The least and largest eigenvalue over the run of every monitored state block."""
    metrics: dict[str, float | None] = {}
    for b in case.controller.state_blocks:
        if f"eig_{b.name}" in sig:
            e = sig[f"eig_{b.name}"]
            finite = np.isfinite(e[:, 0])
            metrics[f"min_eig_{b.name}"] = float(e[finite, 0].min()) if finite.any() else None
            metrics[f"max_eig_{b.name}"] = float(e[finite, -1].max()) if finite.any() else None
    return metrics


def _codegen_checks(env: ScenarioEnv, setup, case) -> tuple[dict[str, float], list[Check]]:
    """The generated numpy and C closed loops against the symbolic one on identical RK4
    steps: the deviation per form and its check."""
    from modelgen.verify import closed_loop as cl

    plants, backends = env.made["plants"], env.made["backends"]
    sc = setup.scenario
    tol = sc.section("checks")["codegen_deviation_tol"]
    rk_ref = cl.simulate(setup, case, plants["reference"], backends["reference"][case.name], "rk4")
    devs, checks = {}, []
    for label in ("numpy", "c"):
        if case.name not in backends[label]:
            continue
        rk = cl.simulate(
            setup,
            case,
            plants[label],
            backends[label][case.name],
            "rk4",
            plants["references"][label],
        )
        dev, how = _deviation(rk, rk_ref)
        devs[label] = dev
        ok, extra = dev <= tol, ""
        growth = _growth(setup, rk_ref)
        if not ok and growth > DIVERGENCE_FACTOR:
            local = _local_deviation(setup, case, plants, backends, label, rk_ref)
            ok = local <= tol
            extra = (
                f"; the closed loop diverges (||x|| grows {growth:.3g}-fold), so "
                f"rounding differences grow with it: at every sample of the symbolic "
                f"RK4 run the generated right-hand side agrees to {local:.2e}"
            )
        checks.append(
            env.check(
                f"{case.name}/codegen_{label}",
                f"{case.name} closed loop, generated {label} vs symbolic reference",
                ok,
                f"max relative state deviation {dev:.2e} (tolerance {tol:.0e}) over {how} of RK4 "
                f"dt={sc.section('simulation')['rk4_dt']:g}, status {rk.status}{extra}",
            )
        )
    return devs, checks


def _deviation(a, b) -> tuple[float, str]:
    """max over common samples of ||z_a - z_b||_inf / max(1, ||z_b||_inf)."""
    if a.status != b.status:
        return math.inf, f"statuses differ ({a.status} vs {b.status})"
    k = min(len(a.t), len(b.t))
    if k == 0 or not np.allclose(a.t[:k], b.t[:k]):
        return math.inf, "sample times differ"
    za, zb = a.z[:k], b.z[:k]
    # a run that breaks down ends in non-finite samples: compare the finite ones, and say so
    fin_a, fin_b = np.all(np.isfinite(za), axis=1), np.all(np.isfinite(zb), axis=1)
    if not np.array_equal(fin_a, fin_b):
        return math.inf, "non-finite at different samples"
    fin = fin_a
    za, zb = za[fin], zb[fin]
    scale = np.maximum(1.0, np.abs(zb).max(axis=1))
    dev = float(np.max(np.abs(za - zb).max(axis=1) / scale))
    dropped = int((~fin).sum())
    return dev, f"{len(za)} samples" + (
        f" ({dropped} non-finite on both sides, up to t = {a.t[k - 1]:.4g} s)" if dropped else ""
    )


def _growth(setup, traj) -> float:
    """max_k ||x_k|| / max(1, ||x_0||) over the finite samples of a run."""
    n = setup.model.n_states
    x = traj.z[:, :n]
    norms = np.linalg.norm(x[np.all(np.isfinite(x), axis=1)], axis=1)
    return float(norms.max() / max(1.0, norms[0])) if len(norms) else 0.0


def _local_deviation(setup, case, plants, backends, label: str, traj) -> float:
    """max over the finite samples of ``traj`` of the generated closed-loop right-hand side
    against the symbolic one at the same (t, z), relative to max(1, |f|)."""
    from modelgen.verify import closed_loop as cl

    f_gen = cl.closed_loop(
        setup, case, plants[label], backends[label][case.name], plants["references"][label]
    )[0]
    f_ref = cl.closed_loop(setup, case, plants["reference"], backends["reference"][case.name])[0]
    worst = 0.0
    for t, z in zip(traj.t, traj.z, strict=True):
        if not np.all(np.isfinite(z)):
            continue
        a, b = f_gen(t, z), f_ref(t, z)
        worst = max(worst, float(np.max(np.abs(a - b)) / max(1.0, float(np.abs(b).max()))))
    return worst


def _add_entries(out: dict, case, run) -> None:
    """A case's top-level entries of its scenario's report (a JSON contract)."""
    for key, value in case.controller.scenario_entries(run).items():
        if key in (
            "cases",
            "controllers",
            "claim",
            "claims",
            "notes",
            "seconds",
            "plots",
            "local_models",
        ):
            raise ModelgenError(f"case {case.name}: report entry {key!r} is reserved")
        if key in out:
            raise ModelgenError(f"case {case.name}: report entry {key!r} is already taken")
        out[key] = value
