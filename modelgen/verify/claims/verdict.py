"""Claim verdicts: a scenario's ``[claims]`` parts judged by their registered types."""

from __future__ import annotations

from typing import Any

from modelgen.verify.claims.reading import fmt
from modelgen.verify.claims.registry import ClaimEvidence, ClaimType, claim_types
from modelgen.verify.claims.settling import settling_key
from modelgen.verify.simulate import NEVER_SETTLED

__all__ = ["campaign_parts", "claim_verdict", "judged_parts", "never_metrics"]


def never_metrics() -> frozenset[str]:
    """Metrics whose recorded None means "not within the horizon" (a settling or convergence
    time that never came), as their producers declare them: the verifier's settling times
    (:data:`~modelgen.verify.simulate.NEVER_SETTLED`) and every registered case kind's
    ``never_metrics``. A claim reads them as infinite instead of as missing."""
    from modelgen.controllers.registry import never_metrics as declared_by_kinds

    return frozenset((*NEVER_SETTLED, *declared_by_kinds()))


def judged_parts(claims: dict) -> list[tuple[ClaimType, dict]]:
    """The parts of ``claims`` judged on the cases' metrics, by type in registry order."""
    return [(kind, p) for kind in claim_types().values() if not kind.campaign
            for p in claims.get(kind.name) or ()]  # fmt: skip


def campaign_parts(claims: dict) -> list[tuple[ClaimType, dict]]:
    """The parts of ``claims`` whose type runs a campaign of its own (``robustness``)."""
    return [(kind, p) for kind in claim_types().values() if kind.campaign
            for p in claims.get(kind.name) or ()]  # fmt: skip


def claim_verdict(claims: dict, metrics: dict, skipped: dict | None = None) -> dict[str, Any]:
    """The verdict on a scenario's claims from the cases' metrics.

    Each part is judged by its registered type (:mod:`modelgen.verify.claims`): ``settling``,
    ``metric``, ``compare`` and any a plug-in registers. ``established`` is False, and the
    verdict says ``NOT CHECKED``, when a named case was not simulated: verification reports
    what it could not check instead of passing it. The prose names the states and the band
    (and the looser bands' settling times) only when there are settling parts.
    """
    key = settling_key(claims.get("states"))
    ev = ClaimEvidence(metrics, skipped or {}, never_metrics(), claims.get("states"))
    judged = judged_parts(claims)
    results = [(p, *kind.judge(p, ev)) for kind, p in judged]
    overall = _overall(results)
    parts, bands, finals = _evidence(claims, metrics, results)
    return {
        "verdict": f"{overall}: " + "; ".join(parts),
        "overall": overall,
        "parts": [
            {"text": p["text"], "cases": kind.cases(p), "holds": ok, "evidence": why}
            for (kind, _), (p, ok, why) in zip(judged, results, strict=True)
        ],
        "settling_s": {k: m.get(key) for k, m in metrics.items()},
        "states": claims.get("states"),
        "settling_by_band_s": bands,
        "final_error": finals,
        "established": not any(ok is None for _, ok, _ in results),
    }


def _overall(results: list[tuple[dict, bool | None, str]]) -> str:
    """CONFIRMED, NOT CONFIRMED (what holds, what does not), REFUTED or NOT CHECKED."""
    held = [p["text"] for p, ok, _ in results if ok]
    failed = [p["text"] for p, ok, _ in results if ok is False]
    unchecked = [p["text"] for p, ok, _ in results if ok is None]
    if unchecked:
        return "NOT CHECKED (" + "; ".join(unchecked) + ")"
    if not failed:
        return "CONFIRMED"
    if held:
        return f"NOT CONFIRMED (holds: {'; '.join(held)}; does not hold: {'; '.join(failed)})"
    return "REFUTED"


def _evidence(
    claims: dict, metrics: dict, results: list[tuple[dict, bool | None, str]]
) -> tuple[list[str], dict, dict]:
    """The verdict's prose parts, the cases' settling times by band and their final errors."""
    states = ", ".join(claims.get("states") or ["all states"])
    # the band and the states are those of the settling parts: say them only for those
    settles = bool(claims.get("settling"))
    parts = [f"on {states}, 2 % band"] * settles + [text for _, _, text in results]
    bands = {
        k: m.get("settling_claim_states_by_band_s")
        for k, m in metrics.items()
        if m.get("settling_claim_states_by_band_s")
    }
    if bands and settles:
        parts.append(
            "looser bands (settling time in s per band): "
            + "; ".join(
                f"{k} " + ", ".join(f"{b} {fmt(v)}" for b, v in bb.items())
                for k, bb in bands.items()
            )
        )
    finals = {k: m.get("final_error") for k, m in metrics.items() if "final_error" in m}
    if finals:
        parts.append("final ||Delta||: " + ", ".join(f"{k} {fmt(v)}" for k, v in finals.items()))
    return parts, bands, finals
