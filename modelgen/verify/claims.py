"""Claim verdicts: a scenario's ``[claims]`` parts read on its cases' metrics."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from modelgen.verify.simulate import NEVER_SETTLED

__all__ = ["ABOUT_FACTOR", "claim_verdict", "never_metrics"]

#: "about T s" in a settling-time claim is read as "within ABOUT_FACTOR * T". A modelgen reading
#: of the word, not derived from the thesis; on thesis-3.5 the verdict does not depend on it (the
#: well-posed RDE never enters the 2 % band within the horizon).
ABOUT_FACTOR = 1.25


def never_metrics() -> frozenset[str]:
    """Metrics whose recorded None means "not within the horizon" (a settling or convergence
    time that never came), as their producers declare them: the verifier's settling times
    (:data:`~modelgen.verify.simulate.NEVER_SETTLED`) and every registered case kind's
    ``never_metrics``. A claim reads them as infinite instead of as missing."""
    from modelgen.controllers.registry import never_metrics as declared_by_kinds

    return frozenset((*NEVER_SETTLED, *declared_by_kinds()))


def _settles(v: float | None) -> str:
    return "never settles within the horizon" if v is None else f"settles at {v:.3g} s"


def _fmt(v: float | None, digits: int = 3) -> str:
    if v is None or v == math.inf:
        return "never"
    return f"{v:.{digits}g}"


def _not_simulated(part: dict, named: Sequence[str], metrics: dict, skipped: dict) -> str | None:
    """The NOT CHECKED prose of a claim naming a case that was not simulated, else None."""
    missing = [c for c in named if c not in metrics]
    if not missing:
        return None
    why = "; ".join(f"{c}: {skipped.get(c, 'not simulated')}" for c in missing)
    return f"'{part['text']}': NOT CHECKED ({why})"


def _claim_part(part: dict, metrics: dict, key: str, skipped: dict) -> tuple[bool | None, str]:
    """One settling claim: (holds, prose); None when a named case was not simulated."""
    times = {c: metrics[c].get(key) for c in part["cases"] if c in metrics}
    missing = _not_simulated(part, part["cases"], metrics, skipped)
    if missing:
        return None, missing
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


def _metric_value(metrics: dict, case: str, metric: str, never: frozenset[str]) -> float | None:
    """A case's metric by name; a dotted name reads nested entries (``by_state.z.iae``). A
    recorded None of a ``never`` time (:func:`never_metrics`; or of an entry of a table of
    them, such as ``sta.t_converged.x``) is infinite (it never came)."""
    v: Any = metrics[case]
    keys = metric.split(".")
    for key in keys[:-1]:
        v = v.get(key) if isinstance(v, dict) else None
    if (
        isinstance(v, dict)
        and keys[-1] in v
        and v[keys[-1]] is None
        and never.intersection(keys[-2:])
    ):
        return math.inf
    v = v.get(keys[-1]) if isinstance(v, dict) else None
    return float(v) if isinstance(v, (int, float)) and v is not None else None


def _metric_part(
    part: dict, metrics: dict, skipped: dict, never: frozenset[str]
) -> tuple[bool | None, str]:
    """A metric claim: every named case's metric below (or above) the scenario's reading of
    the claim; None when a case was not simulated or lacks the metric."""
    missing = _not_simulated(part, part["cases"], metrics, skipped)
    if missing:
        return None, missing
    vals = {c: _metric_value(metrics, c, part["metric"], never) for c in part["cases"]}
    if any(v is None for v in vals.values()):
        return None, f"'{part['text']}': NOT CHECKED (no {part['metric']} for " + ", ".join(
            c for c, v in vals.items() if v is None
        ) + ")"
    below = part["below"] is not None
    lim = part["below"] if below else part["above"]
    ok = all((v <= lim) if below else (v >= lim) for v in vals.values())
    said = "; ".join(f"{c} {part['metric']} = {_fmt(v, 4)}" for c, v in vals.items())
    reading = f"{part['metric']} {'<=' if below else '>='} {lim:g}"
    return ok, f"{said}: " + (
        "consistent with" if ok else "does not support"
    ) + f" '{part['text']}' (read as {reading})"


def _compare_part(
    part: dict, metrics: dict, skipped: dict, never: frozenset[str]
) -> tuple[bool | None, str]:
    """A comparison claim: ``better``'s metric is lower than each of ``than``'s."""
    named = [part["better"], *part["than"]]
    missing = _not_simulated(part, named, metrics, skipped)
    if missing:
        return None, missing
    vals = {c: _metric_value(metrics, c, part["metric"], never) for c in named}
    if any(v is None for v in vals.values()):
        return None, f"'{part['text']}': NOT CHECKED (no {part['metric']} for " + ", ".join(
            c for c, v in vals.items() if v is None
        ) + ")"
    best = vals[part["better"]]
    ok = all(best < vals[c] for c in part["than"])
    said = "; ".join(f"{c} {part['metric']} = {_fmt(v, 4)}" for c, v in vals.items())
    return ok, f"{said}: " + (
        "consistent with" if ok else "does not support"
    ) + f" '{part['text']}' (read as {part['better']} lower than " + ", ".join(part["than"]) + ")"


def claim_verdict(claims: dict, metrics: dict, skipped: dict | None = None) -> dict[str, Any]:
    """The verdict on a scenario's claims from the cases' metrics.

    Each ``[claims] settling`` part holds when every case it names settles (2 % band, on the
    claim's states) within :data:`ABOUT_FACTOR` x ``about_s`` (modelgen's reading of
    "about"), or needs more than ``more_than_s`` (or never settles). A ``metric`` part holds
    when every named case's metric is ``below`` (or ``above``) the scenario's documented
    reading of the claim; a ``compare`` part when ``better``'s metric is lower than each of
    ``than``'s. ``established`` is False,
    and the verdict says ``NOT CHECKED``, when a named case was not simulated: verification
    reports what it could not check instead of passing it. The prose names the states and the
    band (and the looser bands' settling times) only when there are settling parts.
    """
    key = "settling_time_claim_states_s" if claims.get("states") else "settling_time_s"
    skipped = skipped or {}
    never = never_metrics()
    results = [
        (part, *_claim_part(part, metrics, key, skipped)) for part in claims.get("settling", [])
    ]
    results += [
        (part, *_metric_part(part, metrics, skipped, never)) for part in claims.get("metric", [])
    ]
    results += [
        (part, *_compare_part(part, metrics, skipped, never)) for part in claims.get("compare", [])
    ]
    overall = _overall(results)
    parts, bands, finals = _evidence(claims, metrics, results)
    return {
        "verdict": f"{overall}: " + "; ".join(parts),
        "overall": overall,
        "parts": [
            {
                "text": p["text"],
                "cases": p.get("cases") or [p["better"], *p["than"]],
                "holds": ok,
                "evidence": why,
            }
            for p, ok, why in results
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
                f"{k} " + ", ".join(f"{b} {_fmt(v)}" for b, v in bb.items())
                for k, bb in bands.items()
            )
        )
    finals = {k: m.get("final_error") for k, m in metrics.items() if "final_error" in m}
    if finals:
        parts.append("final ||Delta||: " + ", ".join(f"{k} {_fmt(v)}" for k, v in finals.items()))
    return parts, bands, finals
