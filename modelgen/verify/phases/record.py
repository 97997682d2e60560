"""The closing phases of a scenario's section: its notes, its time and its figures."""

from __future__ import annotations

import time

from modelgen.verify.checks import Check
from modelgen.verify.phases.base import ScenarioEnv

__all__ = ["Notes", "Seconds", "Figures"]


class Notes:
    """The setup's notes and the cases' design notes, into the section's ``notes``."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """No checks: the notes only."""
        env.out["notes"] = setup.notes + [
            n for c in env.out["cases"].values() for n in c.get("design", {}).get("notes", [])
        ]
        return []


class Seconds:
    """The scenario's time so far, from its loading on, into the section's ``seconds`` (the
    figures drawn after it are not counted)."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """No checks: the time only."""
        env.out["seconds"] = time.perf_counter() - env.started
        return []


class Figures:
    """The closed loops' figures (with a report folder), from the simulation phase's
    ``env.made["signals"]``, into the section's ``plots``."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """No checks: the figures only."""
        if env.report_dir is not None:
            from modelgen.verify.report import scenario_plots

            env.out["plots"] = scenario_plots(env.name, setup, env.made["signals"], env.report_dir)
        return []
