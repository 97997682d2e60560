"""The scenario phases: one protocol, plans choosing their lists, a job's checks phase by phase."""

from __future__ import annotations

from pathlib import Path

from modelgen.controllers.scenario import load_scenario
from modelgen.verify import phases
from modelgen.verify.checks import Check
from modelgen.verify.jobs import run_job
from modelgen.verify.options import VerifyOptions


def test_every_phase_has_the_one_signature():
    for phase in (*phases.PHASES, *phases.EXPERIMENT_PHASES):
        assert callable(phase.run) and phase.run.__doc__


def test_a_scenario_with_an_experiment_section_runs_the_sampled_data_phases():
    assert phases.plan_for(load_scenario("thesis-6.6")).phases is phases.EXPERIMENT_PHASES
    assert phases.plan_for(load_scenario("thesis-3.5")).phases is phases.PHASES


class _Emit:
    def run(self, env, setup) -> list[Check]:
        """One passing check, and an entry in the scenario's section."""
        env.out["emitted"] = setup
        return [env.check("emit", "emitted", True, "ok")]


class _Boom:
    def run(self, env, setup) -> list[Check]:
        """A crash."""
        raise RuntimeError("boom")


def test_a_phase_that_crashes_keeps_the_earlier_phases_checks(monkeypatch, tmp_path):
    plan = phases.Plan(lambda env, sc: "the setup", [_Emit(), _Boom(), _Emit()])
    monkeypatch.setattr(phases, "plan_for", lambda sc: plan)
    checks, report, timing = run_job("scenario", "thesis-3.5", VerifyOptions(), Path("."),
                                     tmp_path, [], lambda _m: None)  # fmt: skip
    assert [c.id for c in checks] == ["thesis-3.5/emit", "thesis-3.5/scenario"]
    assert not checks[1].passed and "RuntimeError: boom" in checks[1].detail
    assert report["scenarios"]["thesis-3.5"] == {"cases": {}, "emitted": "the setup"}
    assert set(timing) == {"scenario thesis-3.5_s"}
