"""The fault phases: a scenario's injected faults on its generated loop (:mod:`modelgen.verify.
faults`), for a sampled-data experiment (:class:`ExperimentFaults`) or a closed loop
(:class:`LoopFaults`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from modelgen.errors import ModelgenError
from modelgen.verify.checks import Check
from modelgen.verify.faults import Trace, fault_cases, record_faults
from modelgen.verify.phases.base import ScenarioEnv

__all__ = ["ExperimentFaults", "LoopFaults"]


def _header(env: ScenarioEnv, table, loop: str) -> None:
    """The faults section's shared entries: the loop they ran on, the faults, the rule."""
    env.out.setdefault("notes", [])
    env.out["faults"] = {
        "loop": loop,
        "inject": [
            {
                "name": w.name,
                "kind": w.kind,
                "signal": w.signal,
                "start_s": w.start,
                "duration_s": w.duration,
                "factor": w.factor if w.kind == "scale" else None,
            }
            for w in table.inject
        ],  # fmt: skip
        "recovery": {"band_m": table.recovery_band, "within_s": table.recovery_s},
        "policies": {},
        "cases": {},
    }


def _no_compiler(env: ScenarioEnv) -> list[Check]:
    env.report.setdefault("not_checked", []).append(
        f"{env.name}: the injected faults (they run on the generated loop: no C compiler)"
    )
    return []


# -- the sampled-data experiment (thesis-6.6-faults) --------------------------------------------


def _experiment_trace(run, law) -> Trace:
    """A fault trace of an experiment run: the tracked positions, the law's recorded state
    without the fault memory, the policy's counts from its ``fault.missed`` columns."""
    fields = list(law.firmware().state_fields)
    missed = [j for j, f in enumerate(fields) if f.startswith("fault.missed")]
    inner = [j for j, f in enumerate(fields) if not f.startswith("fault.")]
    cols = [run.states.index(s) for s in run.tracked]
    pos = run.x[:, cols]
    counts = {}
    if missed and law.fault_policy is not None:
        m = run.ctrl[:, missed]
        counts = {"bad": int(np.count_nonzero(np.any(m > 0, axis=1))),
                  "at_fault": int(np.count_nonzero(np.any(m > law.fault_policy.hold_samples,
                                                          axis=1))),
                  "longest": int(m.max()) if m.size else 0}  # fmt: skip
    return Trace(run.t, pos, run.r - pos, run.ctrl[:, inner], run.status, counts)


class ExperimentFaults:
    """Each fault on each case of a sampled-data experiment: the generated experiment in C
    with the fault windows (the firmware's own policy), checked against the Python reference
    loop with the same faults; ``setup`` is the scenario."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """The fault-free check, then per fault its finite, recovered and c_loop checks."""
        from modelgen.verify import experiment as ex
        from modelgen.verify import experiment_compiled as ec

        sc, table = setup, setup.faults
        rig_ = ex.rig(sc)
        builds = ec.ExperimentBuilds(sc, rig_, Path(env.workdir) / "faults", env.compilers)
        _header(env, table, builds.describe())
        if not builds.available:
            return _no_compiler(env)
        checks: list[Check] = []
        for name in fault_cases(sc):
            spec = sc.case(name)
            law = ex.case_law(sc, spec, rig_)
            x0 = np.array(spec.x0) if spec.x0 is not None else sc.x0
            env.say(f"{env.name}: {name}: the fault-free run and {len(table.inject)} faults")
            env.out["faults"]["policies"][name] = law.fault_policy.to_dict()
            free = _experiment_trace(builds.run(spec, law, x0), law)
            checks.append(_clean_check(env, name, free, ""))
            runs = {}
            for w in table.inject:
                run = builds.run(spec, law, x0, faults=[w])
                ref = ex.simulate(sc, rig_, law, x0, faults=[w])
                ok, detail, _ = ec.compare_runs(run, ref, rig_.dt)
                checks.append(env.check(f"{name}/faults/{w.name}/c_loop",
                                        f"{name}: {w.name}: C loop against the reference loop",
                                        ok, detail))  # fmt: skip
                runs[w.name] = _experiment_trace(run, law)
            checks += record_faults(env, name, free, runs, table)
        return checks


def _clean_check(env: ScenarioEnv, case: str, free: Trace, extra: str,
                 also: bool = True) -> Check:  # fmt: skip
    """``<case>/faults/fault_free``: the policy flags no sample of the fault-free run (and
    ``also``: what ``extra`` says holds)."""
    bad = free.counts.get("bad", 0)
    return env.check(
        f"{case}/faults/fault_free", f"{case}: the fault policy passes the fault-free run",
        free.status == "ok" and bad == 0 and also,
        f"status {free.status}; {bad} of {len(free.t)} recorded samples flagged bad by the "
        f"fault policy (ranges, rate bounds, finiteness){extra}",
    )  # fmt: skip


# -- the closed loop's sampled-data method (thesis-5.7-faults) -----------------------------------


class LoopFaults:
    """Each fault on each case's loop driver, its sampled-data method with the scenario's
    fault policy over the plant states (and once without it); ``setup`` is the closed loop's
    setup (the fault cases designed)."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """The fault-free check, then per fault its finite and recovered checks."""
        sc, table = setup.scenario, setup.scenario.faults
        compiler = env.compilers[0] if env.compilers else None
        _header(env, table, f"the loop driver's sampled-data method ({compiler or 'none'})")
        if compiler is None:
            return _no_compiler(env)
        checks: list[Check] = []
        for case in setup.cases:
            if case.name in setup.skipped:
                raise ModelgenError(f"{sc.path.name}: [faults] case {case.name} is not "
                                    f"runnable: {setup.skipped[case.name]}")  # fmt: skip
            env.say(f"{env.name}: {case.name}: the fault-free run and {len(table.inject)} faults")
            checks += _loop_case(env, setup, case, compiler)
        return checks


def _loop_case(env: ScenarioEnv, setup, case, compiler: str) -> list[Check]:
    """One case's runs on its compiled loop and their checks."""
    from modelgen.controllers.faults import policy_for
    from modelgen.verify import closed_loop as cl

    sc, table = setup.scenario, setup.scenario.faults
    compiled = cl.compiled_loop(setup, case, Path(env.workdir) / "loops", compiler)
    L = compiled.loop.layout
    states = list(L.z_names[: L.n_states])
    policy = policy_for([("x", states)], L.n_inputs, table, f"case {case.name}")
    env.out["faults"]["policies"][case.name] = policy.to_dict()
    sim = sc.section("simulation")
    dt = sim["rk4_dt"]
    every = max(1, int(round(sc.horizon / dt / (sim["samples"] - 1))))
    t_out = np.arange(0, int(round(sc.horizon / dt)) + 1, every) * dt
    p, z0 = cl.loop_parameters(setup, case), cl.loop_initial_state(setup, case)
    inputs = [s.name for s in setup.model.inputs]

    def run(windows=(), pol=policy):
        return compiled.simulate_faults(p, z0, t_out, windows=windows, policy=pol,
                                        input_names=inputs, dt=dt)  # fmt: skip

    plain = compiled.simulate(p, z0, t_out, method="sampled", dt=dt, outputs=True)
    free_run = run()
    same = np.array_equal(free_run.z, plain.z, equal_nan=True)
    free = _loop_trace(sc, free_run, L)
    checks = [_clean_check(env, case.name, free, "; equal bit for bit to the run without the "
                           f"policy: {same}", same)]  # fmt: skip
    runs, bare = {}, {}
    for w in table.inject:
        runs[w.name] = _loop_trace(sc, run([w]), L)
        bare[w.name] = _loop_trace(sc, run([w], None), L)  # what the law does with it alone
    return checks + record_faults(env, case.name, free, runs, table, bare)


def _loop_trace(sc, run, layout) -> Trace:
    """A fault trace of a driver run: the tracked positions against the loop's ``xr`` output,
    the controller's blocks (z after the plant and the reference model)."""
    x = run.z[:, : layout.n_states]
    pos = sc.tracked_states(x)
    xr = run.outputs["xr"][:, : pos.shape[1]]
    n_plant = layout.n_states + layout.n_reference
    counts = {k: run.faults[k] for k in ("bad", "at_fault", "longest")} if run.faults else {}
    return Trace(run.t, pos, xr - pos, run.z[:, n_plant:], run.status, counts)
