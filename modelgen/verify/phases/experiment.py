"""The sampled-data phases (a scenario's ``[experiment]``, thesis-6.6): runs and figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from modelgen.verify.checks import Check
from modelgen.verify.phases.base import ScenarioEnv

__all__ = ["SampledData", "ExperimentFigures", "run_scenario"]


class SampledData:
    """Every case's sampled-data run, its metrics, the firmware replay and the claim verdict
    (:func:`run_scenario`); ``setup`` is the scenario. Leaves the
    runs in ``env.made["runs"]`` for the figures."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """The experiment's checks."""
        env.out["notes"] = []
        checks, env.made["runs"] = run_scenario(setup, env, env.say)
        return checks


class ExperimentFigures:
    """The experiment's figures (with a report folder), into the section's ``plots``."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """No checks: the figures only."""
        if env.report_dir is not None:
            from modelgen.verify import experiment

            env.out["plots"] = experiment.plots(
                env.name, env.made["runs"], env.report_dir, env.out.get("sta_table")
            )
        return []


def run_scenario(scenario, env, say) -> tuple[list, dict]:
    """Simulate every case on the compiled C loop (the reference loop where no compiler is
    found), check it against the Python reference loop, fill the scenario's JSON section
    (``controllers``, ``sta``, ``c_loop``, ``firmware``, ``claims``), return the checks and the
    runs (for the plots)."""
    from modelgen.controllers.sampled import rig
    from modelgen.verify import experiment_compiled as ec
    from modelgen.verify.claims import claim_verdict
    from modelgen.verify.experiment import case_law, record_case, rig_report, simulate, sta_table

    out = env.report["scenarios"][scenario.name]
    rig_ = rig(scenario)
    out["experiment"] = rig_report(rig_)
    checks, runs, metrics, laws = [], {}, {}, {}
    out["controllers"], out["sta"], out["warnings"], out["c_loop"] = {}, {}, [], {}
    loops = ec.ExperimentBuilds(scenario, rig_, Path(env.workdir) / "experiment", env.compilers)
    out["loop"] = loops.describe()
    for spec in scenario.cases:
        say(f"{scenario.name}: sampled-data run of {spec.name} ({loops.describe()})")
        law = laws[spec.name] = case_law(scenario, spec, rig_)
        x0 = np.array(spec.x0) if spec.x0 is not None else scenario.x0
        ref = simulate(scenario, rig_, law, x0)
        run = loops.run(spec, law, x0) if loops.available else ref
        runs[spec.name] = run
        metrics[spec.name], check = record_case(env, out, spec.name, spec, law, run, rig_, say)
        checks.append(check)
        checks += ec.compare_check(env, out, spec.name, run, ref, loops)
    checks += ec.firmware_checks(scenario, env, rig_, runs, laws, out, loops)
    out["sta_table"] = sta_table(laws[scenario.cases[0].name], rig_)
    out["notes"] += [
        f"discrete STA, {out['sta_table']['channel']}, dt = {r['dt']:.4g} s, b = "
        f"{r['b_factor']:g} x rule ({r['substeps']} sub-steps): t_converged "
        f"{r['t_converged'] if r['t_converged'] is None else round(r['t_converged'], 3)} s, "
        f"chattering RMS {r['chattering_rms']:.3g} m/s"
        for r in out["sta_table"]["rows"]
    ]
    out["claim"] = claim_verdict(scenario.section("claims"), metrics, {})
    out["claims"] = out["claim"]
    checks.append(env.check("claim", "thesis claim verdict recorded",
                            out["claim"]["established"], out["claim"]["verdict"]))  # fmt: skip
    return checks, runs
