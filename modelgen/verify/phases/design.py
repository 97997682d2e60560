"""The design phases: the T-S local models against the printed ones, the design checks."""

from __future__ import annotations

import numpy as np

from modelgen.verify.checks import Check
from modelgen.verify.phases.base import ScenarioEnv

__all__ = ["LocalModels", "Designs"]


class LocalModels:
    """The T-S model against the printed local matrices of ``[local_models]``."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """The local models' check (none when the scenario prints no local matrices)."""
        sc, out = setup.scenario, env.out
        if not sc.local_A:
            return []
        ts = setup.ts
        loc = ts.numeric_locals()
        out["local_models"] = {
            "A": loc["A"].tolist(),
            "B": loc["B"].tolist(),
            "rules": ts.rule_base.n_rules,
            "mapping": [int(i) + 1 for i in ts.rule_base.mapping],
        }
        dA = max(float(np.abs(a - p).max()) for a, p in zip(loc["A"], sc.local_A, strict=False))
        dB = max(float(np.abs(b - p).max()) for b, p in zip(loc["B"], sc.local_B, strict=False))
        same = len(loc["A"]) == len(sc.local_A) and dA < 1e-12 and dB < 1e-12
        return [
            env.check(
                "local_models",
                "local models reproduce the printed A^i, B^i",
                same,
                f"{len(loc['A'])} local models from the analysis layer's T-S model "
                f"({ts.rule_base.n_rules} rules); max |dA| = {dA:.1e}, "
                f"max |dB| = {dB:.1e}",
            )
        ]


class Designs:
    """Each case's design facts (report) and the verdicts on its design."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """The cases' design checks; their design, structure and skip reason into the report."""
        checks = []
        for case in setup.cases:
            entry = env.out["cases"].setdefault(case.name, {"kind": case.kind})
            entry["design"] = case.controller.report()
            entry["structure"] = case.controller.structure()
            if case.name in setup.skipped:
                entry["skipped"] = setup.skipped[case.name]
            for c in case.controller.design_checks():
                checks.append(
                    env.check(
                        f"{case.name}/{c.id}", f"{case.name}: {c.title or c.id}", c.passed, c.detail
                    )
                )
        return checks
