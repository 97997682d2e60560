"""The claim phases: the ``[claims]`` verdict on the cases' metrics, the robustness claims."""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from modelgen.errors import ModelgenError
from modelgen.verify.checks import Check
from modelgen.verify.claims import claim_verdict
from modelgen.verify.options import Progress
from modelgen.verify.phases.base import ScenarioEnv

__all__ = ["Claims", "Robustness", "robustness_part"]


class Claims:
    """The scenario's settling-time, metric and comparison claims, read on the cases' metrics."""

    def run(self, env: ScenarioEnv, setup) -> list[Check]:
        """The claim verdict's check (none when the scenario makes no such claim)."""
        from modelgen.controllers.scenario import CLAIM_TYPES

        claims = setup.scenario.section("claims")
        if not any(claims.get(kind) for kind in CLAIM_TYPES):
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
        from modelgen.controllers.scenario import ROBUSTNESS_CLAIMS

        parts = setup.scenario.section("claims").get(ROBUSTNESS_CLAIMS) or []
        if not parts:
            return []
        out = env.out
        if not env.robustness:
            out["robustness"] = [{"text": p["text"], "case": p["case"], "holds": None,
                                  "evidence": "NOT CHECKED (modelgen verify --no-robustness)"}
                                 for p in parts]  # fmt: skip
            env.report.setdefault("not_checked", []).extend(
                f"{env.name}: robustness claim '{p['text']}' (modelgen verify --no-robustness)"
                for p in parts
            )
            return []
        out["robustness"] = [robustness_part(p, setup.scenario, env.say, setup) for p in parts]
        verdicts = "; ".join(f"'{r['text']}': {'holds' if r['holds'] else 'does not hold'} "
                             f"({r['evidence']})" for r in out["robustness"])  # fmt: skip
        return [
            env.check("robustness", "robustness claims checked (verdicts recorded)", True, verdicts)
        ]


def robustness_part(part: dict, scenario, say: Progress, designed=None) -> dict[str, Any]:
    """Run one robustness claim's campaign (in this process) and judge it: the fraction of
    the samples that ran whose metric is within the bound (a NaN metric, e.g. a run that broke
    down, is outside) against the claim's ``fraction``; unphysical samples are left out and
    counted. ``designed``: the scenario's setup, whose designed case the campaign reuses."""
    from modelgen.verify.sweep.campaign import SweepSpec, run_campaign, summary

    spec = SweepSpec(str(scenario.path), part["case"], part["samples"], part["seed"],
                     tuple(part["vary"] or ()), tuple(part["vary_x0"] or ()),
                     vary_disturbance=tuple(part["vary_disturbance"] or ()))  # fmt: skip
    say(f"{scenario.name}: robustness campaign for {part['case']} ({part['samples']} samples)")
    res = run_campaign(spec, designed=designed)
    ran = [r for r in res.rows if not r["skipped"]]
    metric = part["metric"]
    if ran and metric not in ran[0]:
        raise ModelgenError(
            f"[claims] robustness: case {part['case']} has no metric {metric!r} "
            f"(known: {', '.join(k for k in ran[0] if k not in ('sample',))})"
        )
    below = part["below"] is not None
    lim = part["below"] if below else part["above"]
    vals = np.array([float(r[metric]) for r in ran], dtype=float)
    with np.errstate(invalid="ignore"):
        inside = (vals <= lim) if below else (vals >= lim)
    share = float(inside.mean()) if len(vals) else 0.0
    holds = bool(len(vals)) and share >= part["fraction"]
    reading = f"{metric} {'<=' if below else '>='} {lim:g} for >= {part['fraction']:.0%}"
    status = Counter(r["riccati"] for r in ran)
    ends = [float(r["t_end"]) for r in ran if r["riccati"] != "ok" and "t_end" in r]
    evidence = (
        f"{int(inside.sum())} of {len(vals)} samples ({share:.1%}) have {metric} "
        f"{'<=' if below else '>='} {lim:g}; status {dict(sorted(status.items()))}"
        + (f" (runs end at t = {min(ends):.3g} .. {max(ends):.3g} s)" if ends else "")
        + f"; {len(res.rows) - len(ran)} unphysical skipped; varied: "
        + ", ".join([*spec.vary, *spec.vary_x0, *spec.vary_disturbance])
    )
    return {
        "text": part["text"],
        "case": part["case"],
        "holds": holds,
        "reading": reading,
        "evidence": evidence,
        "summary": summary(res),
        "backend": res.backend,
    }
