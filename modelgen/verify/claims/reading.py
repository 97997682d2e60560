"""How claims read the cases' metrics: a case not simulated, a metric by dotted name, a number."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from modelgen.verify.claims.registry import ClaimEvidence

__all__ = ["fmt", "metric_value", "metric_values", "not_simulated"]


def fmt(v: float | None, digits: int = 3) -> str:
    """A number for the verdict's prose; ``never`` for None or infinity (it never came)."""
    if v is None or v == math.inf:
        return "never"
    return f"{v:.{digits}g}"


def not_simulated(part: dict, named: Sequence[str], ev: ClaimEvidence) -> str | None:
    """The NOT CHECKED prose of a claim naming a case that was not simulated, else None."""
    missing = [c for c in named if c not in ev.metrics]
    if not missing:
        return None
    why = "; ".join(f"{c}: {ev.skipped.get(c, 'not simulated')}" for c in missing)
    return f"'{part['text']}': NOT CHECKED ({why})"


def metric_value(metrics: dict, case: str, metric: str, never: frozenset[str]) -> float | None:
    """A case's metric by name; a dotted name reads nested entries (``by_state.z.iae``). A
    recorded None of a ``never`` time (or of an entry of a table of them, such as
    ``sta.t_converged.x``) is infinite (it never came)."""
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


def metric_values(
    part: dict, named: Sequence[str], ev: ClaimEvidence
) -> tuple[dict[str, float | None], str | None]:
    """The part's ``metric`` of every named case, and the NOT CHECKED prose when a case was
    not simulated or lacks the metric (else None)."""
    missing = not_simulated(part, named, ev)
    if missing:
        return {}, missing
    vals = {c: metric_value(ev.metrics, c, part["metric"], ev.never) for c in named}
    if any(v is None for v in vals.values()):
        lacking = ", ".join(c for c, v in vals.items() if v is None)
        return vals, f"'{part['text']}': NOT CHECKED (no {part['metric']} for {lacking})"
    return vals, None
