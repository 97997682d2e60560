"""The simulation phase: each case's closed loop run, and the evidence on the generated loop.

Per case (its loops from the backends phase): the metrics run (solve_ivp with the scenario's
method on the symbolic loop, or, for a driver method, the generated driver checked against
CVODES on the symbolic loop over the whole run); the loop module checked pointwise at states of
that run; the generated C on identical RK4 steps in its driver against the symbolic loop
stepped alike; the generated numpy at every sample of that symbolic run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from modelgen.errors import ModelgenError
from modelgen.verify import closed_loop as cl
from modelgen.verify.checks import Check
from modelgen.verify.phases.base import ScenarioEnv

__all__ = ["Simulate", "DIVERGENCE_FACTOR", "POINTWISE_SAMPLES"]

#: A closed loop whose state norm grows more than this factor over its run diverges: its
#: generated-code check then also accepts agreement of the right-hand side at every sample.
DIVERGENCE_FACTOR = 100.0

#: The symbolic loop's key among a case's loops (the backends phase's ``env.made["loops"]``).
REFERENCE = cl.ReferenceLoop.label


class Simulate:
    """Each case: its metrics run and its own checks on it, and the generated loops against
    the symbolic one. Reads the backends phase's ``env.made["loops"]``; leaves the cases'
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

    out, bk, sc = env.out, env.made["loops"][case.name], setup.scenario
    env.say(f"{env.name}: simulating {case.name}")
    traj, checks = _metrics_run(env, setup, case, bk)
    checks += _loop_equivalence(env, setup, case, bk, traj)
    sig = cl.loop_signals(setup, case, traj, bk[REFERENCE])
    metrics = dict(
        sig["metrics"], status=traj.status, t_event=traj.t_event, integrator=traj.to_dict()
    )
    metrics.update(_eigenvalue_metrics(case, sig))
    devs, more = _codegen_checks(env, setup, case, bk)
    checks += more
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


def _codegen_checks(
    env: ScenarioEnv, setup, case, bk: dict
) -> tuple[dict[str, float], list[Check]]:
    """Every generated loop (each registered loop backend loaded, :func:`~modelgen.verify.
    closed_loop.loop_backends`) against the symbolic one (:func:`_codegen_check`): the
    deviation per backend and its check."""
    rk_ref = cl.simulate_loop(setup, case, bk[REFERENCE], "rk4")
    devs, checks = {}, []
    for label in bk:
        if label != REFERENCE:
            check, devs[label] = _codegen_check(env, setup, case, label, bk, rk_ref)
            checks.append(check)
    return devs, checks


#: How many samples of a case's metrics run the loop module is checked at, pointwise.
POINTWISE_SAMPLES = 8


def _loop_equivalence(env, setup, case, bk: dict, traj) -> list[Check]:
    """The case's loop module (every function, C with the first compiler and numpy) against
    the symbolic loop at 40 digits, pointwise at evenly spaced finite states of ``traj`` (the
    states the loop visits: where it is defined)."""
    from modelgen.codegen.backends import loop_backends
    from modelgen.verify.equivalence import check_module
    from modelgen.verify.equivalence_phase import summarise

    name = cl.loop_module_name(case)
    src = Path(env.workdir) / "loops" / name
    loop = cl.case_loop(setup, case)
    fin = np.nonzero(np.all(np.isfinite(traj.z), axis=1))[0]
    picks = fin[np.unique(np.linspace(0, len(fin) - 1, POINTWISE_SAMPLES).round().astype(int))]
    ref = bk[REFERENCE]
    points = []
    for k in picks:
        u = ref.outputs_at(traj.t[k], traj.z[k])["u"]
        points.append({"t": [traj.t[k]], "z": list(traj.z[k]), "p": list(ref.p), "u": list(u)})
    # the first compiler only: the loop is the verifier's own simulation (the committed
    # modules, which ship, are checked with every compiler)
    res = check_module(src, name, loop.functions, Path(env.workdir) / "check" / name,
                       compilers=env.compilers[:1], backends=loop_backends(),
                       points=points)  # fmt: skip
    checks: list[Check] = []
    summarise(res, f"loop {case.name}", checks)  # cases sharing a module: one loop each
    env.report.setdefault("equivalence", []).extend(r.to_dict() for r in res)
    return checks


def _deviation(a, b) -> tuple[float, str]:
    """max over common samples of ||z_a - z_b||_inf / max(1, ||z_b||_inf)."""
    if a.status != b.status:
        return np.inf, f"statuses differ ({a.status} vs {b.status})"
    k = min(len(a.t), len(b.t))
    if k == 0 or not np.allclose(a.t[:k], b.t[:k]):
        return np.inf, "sample times differ"
    za, zb = a.z[:k], b.z[:k]
    # a run that breaks down ends in non-finite samples: compare the finite ones, and say so
    fin_a, fin_b = np.all(np.isfinite(za), axis=1), np.all(np.isfinite(zb), axis=1)
    if not np.array_equal(fin_a, fin_b):
        return np.inf, "non-finite at different samples"
    za, zb = za[fin_a], zb[fin_a]
    scale = np.maximum(1.0, np.abs(zb).max(axis=1))
    dev = float(np.max(np.abs(za - zb).max(axis=1) / scale))
    dropped = int((~fin_a).sum())
    return dev, f"{len(za)} samples" + (f" ({dropped} non-finite on both sides, up to "
                                        f"t = {a.t[k - 1]:.4g} s)" if dropped else "")  # fmt: skip


def _growth(setup, traj) -> float:
    """max_k ||x_k|| / max(1, ||x_0||) over the finite samples of a run."""
    x = traj.z[:, : setup.model.n_states]
    norms = np.linalg.norm(x[np.all(np.isfinite(x), axis=1)], axis=1)
    return float(norms.max() / max(1.0, norms[0])) if len(norms) else 0.0


def _pointwise(gen: cl.LoopBackend, ref: cl.LoopBackend, traj) -> float:
    """The largest deviation of the generated loop's right-hand side and outputs from the
    symbolic loop's over the finite samples of ``traj`` (all at once), each relative to
    max(1, |value|)."""
    fin = np.all(np.isfinite(traj.z), axis=1)
    t, z = traj.t[fin], traj.z[fin]
    if not len(t):
        return 0.0
    with np.errstate(all="ignore"):
        pairs = [(gen.rhs_many(t, z), ref.rhs_many(t, z))]
        go, ro = gen.outputs(t, z), ref.outputs(t, z)
        pairs += [(go[k], ro[k]) for k in ro]
    worst = 0.0
    for a, b in pairs:
        ok = np.all(np.isfinite(b), axis=1)
        if ok.any():
            scale = np.maximum(1.0, np.abs(b[ok]).max(axis=1))
            worst = max(worst, float(np.max(np.abs(a[ok] - b[ok]).max(axis=1) / scale)))
    return worst


def _codegen_check(env, setup, case, label: str, bk: dict, rk_ref) -> tuple[Check, float]:
    """The generated ``label`` loop against the symbolic one: a backend with a generated
    driver (C) on identical RK4 steps in its driver; another (numpy) by its right-hand side
    and outputs at every sample of the symbolic run (vectorised; a numpy RK4 stepped from
    Python would cost more than the rest of the scenario)."""
    sc = setup.scenario
    tol = sc.section("checks")["codegen_deviation_tol"]
    dt = sc.section("simulation")["rk4_dt"]
    if not bk[label].driver:
        dev = _pointwise(bk[label], bk[REFERENCE], rk_ref)
        return env.check(
            f"{case.name}/codegen_{label}",
            f"{case.name} closed loop, generated {label} vs symbolic reference", dev <= tol,
            f"max relative deviation {dev:.2e} (tolerance {tol:.0e}) of the generated {label} "
            f"loop_rhs and loop_outputs from the symbolic loop (CasADi) at every one of the "
            f"{len(rk_ref.t)} samples of the symbolic RK4 run (dt={dt:g}, status "
            f"{rk_ref.status})",
        ), dev  # fmt: skip
    rk = cl.simulate_loop(setup, case, bk[label], "rk4")
    dev, how = _deviation(rk, rk_ref)
    ok, extra = dev <= tol, ""
    growth = _growth(setup, rk_ref)
    if not ok and growth > DIVERGENCE_FACTOR:
        local = _pointwise(bk[label], bk[REFERENCE], rk_ref)
        ok = local <= tol
        extra = (f"; the closed loop diverges (||x|| grows {growth:.3g}-fold), so rounding "
                 f"differences grow with it: at every sample of the symbolic RK4 run the "
                 f"generated right-hand side and outputs agree to {local:.2e}")  # fmt: skip
    check = env.check(
        f"{case.name}/codegen_{label}",
        f"{case.name} closed loop, generated {label} vs symbolic reference", ok,
        f"max relative state deviation {dev:.2e} (tolerance {tol:.0e}) over {how} of RK4 "
        f"dt={dt:g} in the generated driver against the symbolic loop (CasADi) stepped "
        f"alike, status {rk.status}{extra}",
    )  # fmt: skip
    return check, dev


def _reference_check(env, setup, case, bk: dict, traj) -> Check:
    """A driver method's run against CVODES on the symbolic loop, over the run (from a later
    sample where CVODES cannot start: :data:`~modelgen.verify.closed_loop.CVODES_STARTS`)."""
    sc = setup.scenario
    tol = sc.section("checks")["reference_deviation_tol"]
    sim = sc.section("simulation")
    ends = traj.t[-1] if traj.status != "ok" else sc.horizon
    cid = f"{case.name}/codegen_driver_vs_cvodes"
    title = f"{case.name} closed loop, generated driver vs CVODES on the symbolic loop"
    if len(traj.t) < 2:  # an early stop's last row is the event's time: CVODES goes there too
        return env.check(cid, title, traj.status != "ok",
                         f"the run stopped at t = {ends:.4g} s ({traj.status}) before a second "
                         "sample: nothing to integrate")  # fmt: skip
    rtol, atol = sim["rtol"] * 1e-4, sim["atol"] * 1e-2
    ref, start = cl.cvodes_reference(bk[REFERENCE], traj, rtol, atol)
    if ref.status != "ok":
        return env.check(cid, title, False, f"CVODES (rtol {rtol:g}) could not integrate the "
                         f"symbolic loop from any of samples {cl.CVODES_STARTS}: {ref.message}")
    za, zb = traj.z[start : start + len(ref.t)], ref.z
    scale = np.maximum(1.0, np.abs(zb).max(axis=1))
    dev = float(np.max(np.abs(za - zb).max(axis=1) / scale))
    ok, extra = dev <= tol, ""
    growth = _growth(setup, ref)
    if not ok and growth > DIVERGENCE_FACTOR:
        local = _pointwise(_driver(bk), bk[REFERENCE], ref)
        ok = local <= sc.section("checks")["codegen_deviation_tol"]
        extra = (f"; the closed loop diverges (||x|| grows {growth:.3g}-fold): at every sample "
                 f"of the CVODES run the generated right-hand side agrees to {local:.2e}")
    began = ("from the initial state" if start == 0 else
             f"from the run's state at t = {traj.t[start]:.4g} s (sample {start}: CVODES "
             "cannot start before, its Jacobian is not finite there)")  # fmt: skip
    return env.check(
        cid, title, ok,
        f"max relative state deviation {dev:.2e} (tolerance {tol:.0e}) over {len(ref.t)} "
        f"samples {began} to t = {ref.t[-1]:.4g} s of {ends:.4g} s; the generated "
        f"{sim['method']} at rtol {sim['rtol']:g} against CVODES at rtol {rtol:g}{extra}",
    )  # fmt: skip


def _metrics_run(env, setup, case, bk: dict) -> tuple[Any, list[Check]]:
    """The run the metrics are read on: solve_ivp on the symbolic loop, or the generated
    driver for a driver method (then checked against CVODES)."""
    method = setup.scenario.section("simulation")["method"]
    if method not in cl.DRIVER_METHODS:
        return cl.simulate_loop(setup, case, bk[REFERENCE], "ivp"), []
    driver = _driver(bk)
    if driver is None:
        raise ModelgenError(f"case {case.name}: [simulation] method {method!r} runs in the "
                               "generated driver, which needs a C compiler")  # fmt: skip
    traj = cl.simulate_driver(setup, case, driver)
    return traj, [_reference_check(env, setup, case, bk, traj)]


def _driver(bk: dict) -> cl.LoopBackend | None:
    """The first loaded generated loop with its own driver (the C one), or None."""
    return next((b for b in bk.values() if b.driver), None)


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
