"""The scenario phases in order (:data:`PHASES`), the plans choosing them, :func:`run_scenario`."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from modelgen.verify.checks import Check
from modelgen.verify.options import Progress, VerifyOptions
from modelgen.verify.phases.backends import Backends
from modelgen.verify.phases.base import Phase, ScenarioEnv
from modelgen.verify.phases.claims import Claims, Robustness
from modelgen.verify.phases.design import Designs, LocalModels
from modelgen.verify.phases.experiment import ExperimentFigures, SampledData
from modelgen.verify.phases.faults import ExperimentFaults, LoopFaults
from modelgen.verify.phases.record import Figures, Notes, Seconds
from modelgen.verify.phases.simulation import Simulate

__all__ = [
    "Phase",
    "ScenarioEnv",
    "PHASES",
    "EXPERIMENT_PHASES",
    "EXPERIMENT_FAULT_PHASES",
    "LOOP_FAULT_PHASES",
    "Plan",
    "CLOSED_LOOP",
    "SAMPLED_DATA",
    "EXPERIMENT_FAULTS",
    "LOOP_FAULTS",
    "plan_for",
    "run_scenario",
]

# A scenario is verified by a plan: the setup its phases share, then its phases in order, each
# a Phase (run(env, setup) -> list[Check]). A new phase is one class with a run method and one
# entry in its list.

#: The phases of a scenario's continuous closed loop, in order.
PHASES: list[Phase] = [
    LocalModels(),
    Designs(),
    Backends(),
    Simulate(),
    Claims(),
    Robustness(),
    Notes(),
    Seconds(),
    Figures(),
]

#: The phases of a sampled-data experiment (a scenario with an ``[experiment]`` section).
EXPERIMENT_PHASES: list[Phase] = [SampledData(), Seconds(), ExperimentFigures()]

#: The phases of a scenario that injects faults (``[faults] inject``): the faults on its
#: generated loop (modelgen.verify.faults), an experiment's or a closed loop's.
EXPERIMENT_FAULT_PHASES: list[Phase] = [ExperimentFaults(), Seconds()]
LOOP_FAULT_PHASES: list[Phase] = [LoopFaults(), Seconds()]


@dataclass(frozen=True)
class Plan:
    """How one sort of scenario is verified: what its phases share (``setup(env, scenario)``)
    and the phases, in order."""

    setup: Callable[[ScenarioEnv, Any], Any]
    phases: Sequence[Phase]


def _closed_loop_setup(env: ScenarioEnv, scenario) -> Any:
    """The cases designed and the closed loop's setup formed (the design step)."""
    from modelgen.verify import closed_loop as cl

    env.say(f"{scenario.name}: design")
    return cl.build_setup(scenario, progress=lambda m: env.say(f"{scenario.name}: {m}"))


def _experiment_setup(env: ScenarioEnv, scenario) -> Any:
    """A sampled-data experiment's phases read the scenario itself."""
    return scenario


def _fault_setup(env: ScenarioEnv, scenario) -> Any:
    """The cases the faults run on, designed (the others are not)."""
    from modelgen.verify import closed_loop as cl
    from modelgen.verify.faults import fault_cases

    env.say(f"{scenario.name}: design")
    return cl.build_setup(scenario, progress=lambda m: env.say(f"{scenario.name}: {m}"),
                          only=fault_cases(scenario))  # fmt: skip


CLOSED_LOOP = Plan(_closed_loop_setup, PHASES)
SAMPLED_DATA = Plan(_experiment_setup, EXPERIMENT_PHASES)
EXPERIMENT_FAULTS = Plan(_experiment_setup, EXPERIMENT_FAULT_PHASES)
LOOP_FAULTS = Plan(_fault_setup, LOOP_FAULT_PHASES)


def plan_for(scenario) -> Plan:
    """The plan of a scenario: with injected faults (``[faults] inject``) the fault phases on
    its loop; else the sampled-data experiment's with an ``[experiment]`` section, else the
    continuous closed loop's."""
    experiment = bool(scenario.section("experiment"))
    if scenario.faults is not None and scenario.faults.inject:
        return EXPERIMENT_FAULTS if experiment else LOOP_FAULTS
    return SAMPLED_DATA if experiment else CLOSED_LOOP


def run_scenario(
    name: str,
    options: VerifyOptions,
    workdir: Path,
    gen_dir: Path,
    compilers: list[str],
    checks: list[Check],
    report: dict[str, Any],
    say: Progress,
) -> None:
    """Verify one scenario: its section of ``report["scenarios"]`` and its checks, appended
    to ``checks`` phase by phase (a phase that raises leaves the earlier phases' checks)."""
    from modelgen.controllers.scenario import load_scenario

    started = time.perf_counter()
    sc = load_scenario(name)
    env = ScenarioEnv(
        sc.name,
        workdir,
        gen_dir,
        compilers,
        options.float_builds,
        report,
        say,
        options.report_dir,
        options.robustness,
        started=started,
    )
    plan = plan_for(sc)
    setup = plan.setup(env, sc)
    env.out = report["scenarios"][sc.name] = {"cases": {}}
    for phase in plan.phases:
        checks += phase.run(env, setup)
