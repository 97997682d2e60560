"""The sampled-data phases (a scenario's ``[experiment]``, thesis-6.6): runs and figures."""

from __future__ import annotations

from modelgen.verify.checks import Check
from modelgen.verify.phases.base import ScenarioEnv

__all__ = ["SampledData", "ExperimentFigures"]


class SampledData:
    """Every case's sampled-data run, its metrics, the firmware replay and the claim verdict
    (:func:`modelgen.verify.experiment.run_scenario`); ``setup`` is the scenario. Leaves the
    runs in ``env.made["runs"]`` for the figures."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """The experiment's checks."""
        from modelgen.verify import experiment

        env.out["notes"] = []
        checks, env.made["runs"] = experiment.run_scenario(setup, env, env.say)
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
