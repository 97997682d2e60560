"""The ``compare`` claim: one case's metric is lower than each of the others' (lower is better)."""

from __future__ import annotations

from modelgen.controllers.schema import Names, Text
from modelgen.verify.claims.reading import fmt, metric_values
from modelgen.verify.claims.registry import ClaimEvidence, register_claim

__all__ = ["judge_compare"]

SCHEMA = {
    "text": Text(required=True),
    "better": Text(required=True, max_len=60),
    "than": Names(required=True),
    "metric": Text(required=True, max_len=60),
}


def _named(part: dict) -> list[str]:
    return [part["better"], *part["than"]]


def judge_compare(part: dict, ev: ClaimEvidence) -> tuple[bool | None, str]:
    """``better``'s metric is lower than each of ``than``'s; None when a case was not simulated
    or lacks the metric."""
    vals, unchecked = metric_values(part, _named(part), ev)
    if unchecked:
        return None, unchecked
    best = vals[part["better"]]
    ok = all(best < vals[c] for c in part["than"])
    said = "; ".join(f"{c} {part['metric']} = {fmt(v, 4)}" for c, v in vals.items())
    return ok, f"{said}: " + (
        "consistent with" if ok else "does not support"
    ) + f" '{part['text']}' (read as {part['better']} lower than " + ", ".join(part["than"]) + ")"


register_claim("compare", SCHEMA, judge_compare, cases=_named, cases_key="better/than")
