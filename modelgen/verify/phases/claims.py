"""The claim phases: the ``[claims]`` verdict on the cases' metrics, the robustness claims."""

from __future__ import annotations

from modelgen.verify.checks import Check
from modelgen.verify.claims import campaign_parts, claim_verdict, judged_parts
from modelgen.verify.phases.base import ScenarioEnv

__all__ = ["Claims", "Robustness"]


class Claims:
    """The scenario's settling-time, metric and comparison claims, read on the cases' metrics."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """The claim verdict's check (none when the scenario makes no such claim)."""
        claims = setup.scenario.section("claims")
        if not judged_parts(claims):
            return []
        out = env.out
        metrics = {n: c["metrics"] for n, c in out["cases"].items() if "metrics" in c}
        out["claim"] = claim_verdict(claims, metrics, setup.skipped)
        out["claims"] = out["claim"]  # the name of the chapter 4+ report contracts
        return [
            env.check(
                "claim",
                "thesis claim verdict recorded",
                out["claim"]["established"],
                out["claim"]["verdict"],
            )
        ]


class Robustness:
    """The scenario's robustness claims: campaigns on the generated loop, run by default;
    with ``--no-robustness`` listed as not checked."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """The robustness verdicts' check (none when not run or when there are no such claims)."""
        parts = campaign_parts(setup.scenario.section("claims"))
        if not parts:
            return []
        out = env.out
        if not env.robustness:
            out["robustness"] = [{"text": p["text"], "case": ", ".join(kind.cases(p)),
                                  "holds": None,
                                  "evidence": "NOT CHECKED (modelgen verify --no-robustness)"}
                                 for kind, p in parts]  # fmt: skip
            env.report.setdefault("not_checked", []).extend(
                f"{env.name}: robustness claim '{p['text']}' (modelgen verify --no-robustness)"
                for _, p in parts
            )
            return []
        out["robustness"] = [kind.judge(p, setup.scenario, env.say, setup) for kind, p in parts]
        verdicts = "; ".join(f"'{r['text']}': {'holds' if r['holds'] else 'does not hold'} "
                             f"({r['evidence']})" for r in out["robustness"])  # fmt: skip
        return [
            env.check("robustness", "robustness claims checked (verdicts recorded)", True, verdicts)
        ]
