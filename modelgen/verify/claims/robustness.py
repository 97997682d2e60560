"""The ``robustness`` claim: a case's metric within a bound for a fraction of a small campaign
(``modelgen sweep``'s variations), run by ``modelgen verify`` unless ``--no-robustness``."""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from modelgen.controllers.schema import Integer, Names, Number, SchemaError, Text
from modelgen.errors import ModelgenError
from modelgen.verify.claims.registry import exactly_one, register_claim
from modelgen.verify.options import Progress

__all__ = ["MAX_ROBUSTNESS_SAMPLES", "robustness_part"]

#: The largest campaign a robustness claim may ask for (verify runs it in-process).
MAX_ROBUSTNESS_SAMPLES = 2000

SCHEMA = {
    "text": Text(required=True),
    "case": Text(required=True, max_len=60),
    "samples": Integer(required=True, minimum=1),
    "seed": Integer(default=0),
    "vary": Names(),
    "vary_x0": Names(),
    "vary_disturbance": Names(),
    "metric": Text(required=True, max_len=60),
    "fraction": Number(default=0.95, positive=True),
    "below": Number(),
    "above": Number(),
}


def _check(claim: dict[str, Any], where: str) -> None:
    if claim["samples"] > MAX_ROBUSTNESS_SAMPLES:
        raise SchemaError(f"{where} samples", f"at most {MAX_ROBUSTNESS_SAMPLES} (a campaign "
                          "that verify runs; larger ones belong to modelgen sweep)")  # fmt: skip
    if claim["fraction"] > 1:
        raise SchemaError(f"{where} fraction", "a fraction of the samples: at most 1")
    if not (claim["vary"] or claim["vary_x0"] or claim["vary_disturbance"]):
        raise SchemaError(where, "nothing varies: give vary, vary_x0 or vary_disturbance")
    exactly_one(claim, where, "below", "above")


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


register_claim(
    "robustness",
    SCHEMA,
    robustness_part,
    check=_check,
    cases=lambda part: [part["case"]],
    cases_key="case",
    campaign=True,
)
