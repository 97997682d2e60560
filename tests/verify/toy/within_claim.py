"""A toy claim type from a plug-in file: every named case's metric lies in [low, high].

Loaded with ``modelgen verify --plugin within_claim.py``; no library file knows it.
"""

from modelgen.controllers.schema import Names, Number, SchemaError, Text
from modelgen.verify.claims import ClaimEvidence, register_claim
from modelgen.verify.claims.reading import fmt, metric_values

SCHEMA = {
    "text": Text(required=True),
    "cases": Names(required=True),
    "metric": Text(required=True, max_len=60),
    "low": Number(required=True),
    "high": Number(required=True),
}


def _check(part: dict, where: str) -> None:
    if part["low"] > part["high"]:
        raise SchemaError(f"{where} low", "must not exceed high")


def judge_within(part: dict, ev: ClaimEvidence) -> tuple[bool | None, str]:
    """Every named case's metric is in [low, high]; None when one cannot be read."""
    vals, unchecked = metric_values(part, part["cases"], ev)
    if unchecked:
        return None, unchecked
    ok = all(part["low"] <= v <= part["high"] for v in vals.values())
    said = "; ".join(f"{c} {part['metric']} = {fmt(v, 4)}" for c, v in vals.items())
    return ok, f"{said}: in [{part['low']:g}, {part['high']:g}]: {'yes' if ok else 'no'}"


register_claim("within", SCHEMA, judge_within, check=_check)
