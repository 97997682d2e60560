"""The ``settling`` claim: the named cases settle within about T s, or need more than T s."""

from __future__ import annotations

from modelgen.controllers.schema import Names, Number, Text
from modelgen.verify.claims.reading import not_simulated
from modelgen.verify.claims.registry import ClaimEvidence, exactly_one, register_claim

__all__ = ["ABOUT_FACTOR", "judge_settling", "settling_key"]

#: "about T s" in a settling-time claim is read as "within ABOUT_FACTOR * T". A modelgen reading
#: of the word, not derived from the thesis; on thesis-3.5 the verdict does not depend on it (the
#: well-posed RDE never enters the 2 % band within the horizon).
ABOUT_FACTOR = 1.25

SCHEMA = {
    "text": Text(required=True),
    "cases": Names(required=True),
    "about_s": Number(positive=True),
    "more_than_s": Number(positive=True),
}


def settling_key(states) -> str:
    """The metric a settling claim reads: the settling time on the claim's states, or on all."""
    return "settling_time_claim_states_s" if states else "settling_time_s"


def _settles(v: float | None) -> str:
    return "never settles within the horizon" if v is None else f"settles at {v:.3g} s"


def judge_settling(part: dict, ev: ClaimEvidence) -> tuple[bool | None, str]:
    """Every named case settles (2 % band) within :data:`ABOUT_FACTOR` x ``about_s``, or needs
    more than ``more_than_s`` (or never settles); None when a case was not simulated."""
    key = settling_key(ev.states)
    missing = not_simulated(part, part["cases"], ev)
    if missing:
        return None, missing
    times = {c: ev.metrics[c].get(key) for c in part["cases"]}
    if part["about_s"] is not None:
        lim = part["about_s"]
        ok = all(v is not None and v <= lim * ABOUT_FACTOR for v in times.values())
        reading = f"'about {lim:g} s' (read as <= {ABOUT_FACTOR:g} x {lim:g} s)"
    else:
        lim = part["more_than_s"]
        ok = all(v is None or v > lim for v in times.values())
        reading = f"'more than {lim:g} s'"
    said = "; ".join(f"{c} {_settles(v)}" for c, v in times.items())
    return ok, f"{said}: " + ("consistent with" if ok else "does not support") + f" {reading}"


register_claim(
    "settling",
    SCHEMA,
    judge_settling,
    check=lambda claim, where: exactly_one(claim, where, "about_s", "more_than_s"),
)
