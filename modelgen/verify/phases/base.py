"""The :class:`Phase` protocol and :class:`ScenarioEnv`, what one scenario's phases share."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from modelgen.verify.checks import Check
from modelgen.verify.options import Progress

__all__ = ["Phase", "ScenarioEnv"]


@dataclass
class ScenarioEnv:
    """What every phase of one scenario shares: where it works and what it checks with, the
    whole run's ``report`` (its run-wide lists: ``equivalence``, ``not_checked``), the
    scenario's own section of it (``out``) and what earlier phases made for later ones
    (``made``: the closed loops' backends, the simulated signals, the experiment's runs)."""

    name: str
    workdir: Path
    gen_dir: Path
    compilers: list[str]
    float_builds: bool
    report: dict
    say: Progress
    report_dir: Path | None
    robustness: bool = False
    out: dict[str, Any] = field(default_factory=dict)
    made: dict[str, Any] = field(default_factory=dict)
    started: float = field(default_factory=time.perf_counter)

    def check(self, suffix: str, title: str, passed: bool, detail: str) -> Check:
        """A scenario check ``<scenario>/<suffix>``."""
        return Check(f"{self.name}/{suffix}", f"{self.name}: {title}", bool(passed), detail)


class Phase(Protocol):
    """One step of a scenario's verification. ``setup`` is what the scenario's plan prepared
    for its phases (:mod:`modelgen.verify.phases`): the closed loop's
    :class:`~modelgen.verify.closed_loop.ScenarioSetup`, or the scenario itself for a
    sampled-data experiment. A phase writes its part of the report into ``env.out`` and
    returns its checks (none for a phase that only reports)."""

    def run(self, env: ScenarioEnv, setup: Any) -> list[Check]:
        """The phase's checks on this scenario."""
        ...
