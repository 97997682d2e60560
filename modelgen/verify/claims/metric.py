"""The ``metric`` claim: every named case's metric below (or above) the scenario's reading."""

from __future__ import annotations

from modelgen.controllers.schema import Names, Number, Text
from modelgen.verify.claims.reading import fmt, metric_values
from modelgen.verify.claims.registry import ClaimEvidence, exactly_one, register_claim

__all__ = ["judge_metric"]

SCHEMA = {
    "text": Text(required=True),
    "cases": Names(required=True),
    "metric": Text(required=True, max_len=60),
    "below": Number(),
    "above": Number(),
}


def judge_metric(part: dict, ev: ClaimEvidence) -> tuple[bool | None, str]:
    """Every named case's metric is ``below`` (or ``above``) the bound; None when a case was
    not simulated or lacks the metric."""
    vals, unchecked = metric_values(part, part["cases"], ev)
    if unchecked:
        return None, unchecked
    below = part["below"] is not None
    lim = part["below"] if below else part["above"]
    ok = all((v <= lim) if below else (v >= lim) for v in vals.values())
    said = "; ".join(f"{c} {part['metric']} = {fmt(v, 4)}" for c, v in vals.items())
    reading = f"{part['metric']} {'<=' if below else '>='} {lim:g}"
    return ok, f"{said}: " + (
        "consistent with" if ok else "does not support"
    ) + f" '{part['text']}' (read as {reading})"


register_claim(
    "metric",
    SCHEMA,
    judge_metric,
    check=lambda claim, where: exactly_one(claim, where, "below", "above"),
)
