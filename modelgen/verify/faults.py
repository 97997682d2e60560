"""Injected faults: each fault of a scenario's ``[faults] inject`` list on the generated loop.

A scenario with injected faults (``thesis-6.6-faults``, ``thesis-5.7-faults``) runs, for each
case of ``[faults] cases`` (default: all), its fault-free run and one run per fault on the
generated loop's sampled-data path, the fault windows passed to it as data
(:mod:`modelgen.controllers.faults`):

* a scenario with an ``[experiment]`` (6.6): the generated experiment in C
  (``*_simulate_faults``: the instruments, the link delay, the firmware step with its fault
  policy, the thruster chain); each faulted run is also run by the Python reference loop
  (:func:`modelgen.verify.experiment.simulate`, the law's numpy step: no generated code) and
  compared sample by sample;
* a closed loop (5.7): the loop driver's sampled-data method (``*_simulate_faults``) with the
  scenario's fault policy over the plant states, and once without the policy (what the law
  does with the fault itself: reported, not judged).

Per fault (:func:`fault_metrics`): the peak tracking error (the largest |reference - position|
over the tracked positions) during the fault and over the recovery span after it, faulted and
fault-free; the largest deviation of the tracked positions from the fault-free run; the
recovery time; the policy's counts (bad samples, samples at the fault status, the longest run).

**Recovery rule** (``[faults] recovery_band``, ``recovery_s``): the run recovered when, from
some time within ``recovery_s`` after the fault clears to the end of the run, every tracked
position stays within ``recovery_band`` of the fault-free run's, and the run finished. A fault
is expected to recover unless its ``does_not_recover`` names the case: a finding the scenario
documents, whose check passes while the loop does not recover (and fails if it starts to).

Checks: ``<case>/faults/fault_free`` (no sample of the fault-free run is flagged bad: the
bounds let the healthy loop through; on the driver, the run equals the one without the policy
bit for bit), ``<case>/faults/<fault>/finite`` (the run finished and every controller state
stayed finite), ``<case>/faults/<fault>/recovered`` and, on the experiment,
``<case>/faults/<fault>/c_loop``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from modelgen.errors import ModelgenError

__all__ = [
    "Trace",
    "fault_metrics",
    "recovery_time",
    "record_faults",
    "fault_cases",
    "faults_markdown",
]


@dataclass
class Trace:
    """One run as the fault report reads it: sample times, the tracked positions and their
    tracking error (rows), the controller's internal states (rows), how it ended and the fault
    policy's counts (``bad``, ``at_fault``, ``longest``)."""

    t: np.ndarray
    pos: np.ndarray
    err: np.ndarray
    ctrl: np.ndarray
    status: str
    counts: dict[str, Any] = field(default_factory=dict)


def _peak(values: np.ndarray, mask: np.ndarray) -> float | None:
    """max over the masked rows of max |entry|, None when no row is selected."""
    return float(np.max(np.abs(values[mask]))) if np.any(mask) else None


def recovery_time(run: Trace, free: Trace, end: float, band: float) -> float | None:
    """Seconds after ``end`` from which every tracked position stays within ``band`` of the
    fault-free run to the run's last sample (0: it never left); None when it is still out at
    the end, or the runs' samples differ."""
    k = min(len(run.t), len(free.t))
    if k == 0 or not np.allclose(run.t[:k], free.t[:k]):
        return None
    dev = np.max(np.abs(run.pos[:k] - free.pos[:k]), axis=1)
    after = run.t[:k] >= end - 1e-9
    out = np.nonzero(after & ~(dev <= band))[0]  # a NaN position is out
    if len(out) == 0:
        return 0.0
    last = out[-1]
    return None if last + 1 >= k else float(run.t[last + 1] - end)


def fault_metrics(run: Trace, free: Trace, window, band: float, span: float) -> dict[str, Any]:
    """The fault's effect on one case (module docstring), JSON-ready."""
    k = min(len(run.t), len(free.t))
    t = run.t[:k]
    during = (t >= window.start - 1e-9) & (t < window.end - 1e-9)
    after = (t >= window.end - 1e-9) & (t <= window.end + span + 1e-9)
    late = t >= window.start - 1e-9
    rec = recovery_time(run, free, window.end, band)
    return {
        "kind": window.kind, "signal": window.signal, "start_s": window.start,
        "duration_s": window.duration, "factor": window.factor if window.kind == "scale" else None,
        "status": run.status,
        "peak_error_during": _peak(run.err[:k], during),
        "peak_error_during_fault_free": _peak(free.err[:k], during),
        "peak_error_after": _peak(run.err[:k], after),
        "peak_error_after_fault_free": _peak(free.err[:k], after),
        "peak_deviation": _peak(run.pos[:k] - free.pos[:k], late),
        "recovery_s": rec,
        "recovered": rec is not None and rec <= span and run.status == "ok",
        "states_finite": bool(np.all(np.isfinite(run.ctrl))),
        **{f"policy_{key}": value for key, value in run.counts.items()},
    }  # fmt: skip


def _fmt(v: float | None, unit: str = " m") -> str:
    """A number for the notes and the table: "-" for none, "non-finite" for NaN (a run that
    went non-finite has no deviation to give)."""
    if v is None:
        return "-"
    return "non-finite" if not np.isfinite(v) else f"{v:.3g}{unit}"


def _summary(case: str, name: str, m: dict[str, Any], band: float, span: float) -> str:
    """One line of a fault's effect (the report's notes, docs/verification.md's table)."""
    rec = (f"recovered {m['recovery_s']:.3g} s after it cleared" if m["recovered"]
           else f"DID NOT RECOVER within {span:g} s")  # fmt: skip
    policy = ", ".join(f"{k.removeprefix('policy_').replace('_', ' ')} {v}" for k, v in m.items()
                       if k.startswith("policy_") and k != "policy_flags")  # fmt: skip
    bare = m.get("without_policy")
    without = ""
    if bare is not None:
        back = "recovered" if bare["recovered"] else "not recovered"
        without = (f"; without the policy: status {bare['status']}, largest deviation "
                   f"{_fmt(bare['peak_deviation'])}, {back}")  # fmt: skip
    return (f"{case}, {name} ({m['kind']} on {m['signal']} at {m['start_s']:g} s for "
            f"{m['duration_s']:g} s): peak error during {_fmt(m['peak_error_during'])} "
            f"(fault-free {_fmt(m['peak_error_during_fault_free'])}), after "
            f"{_fmt(m['peak_error_after'])} (fault-free {_fmt(m['peak_error_after_fault_free'])}"
            f"), largest deviation {_fmt(m['peak_deviation'])}; {rec} (band {band:g} m); "
            f"policy: {policy or 'none'}{without}")  # fmt: skip


def record_faults(env, case: str, free: Trace, runs: dict[str, Trace], table,
                  bare: dict[str, Trace] | None = None) -> list:  # fmt: skip
    """The faults' metrics of one case into ``env.out["faults"]``, their notes and their
    ``finite`` and ``recovered`` checks (the fault-free run's check is the loop's own).
    ``bare``: the same faults run without the fault policy (reported, not judged).

    The ``recovered`` check compares the measured verdict with the scenario's: a fault
    recovers unless its ``does_not_recover`` names the case (a documented finding); either
    way the verdict is stated plainly, and a change of it fails the check."""
    band, span = table.recovery_band, table.recovery_s
    section = env.out.setdefault("faults", {}).setdefault("cases", {})
    entry = section.setdefault(case, {"fault_free": {"status": free.status, **free.counts},
                                      "faults": {}})  # fmt: skip
    checks = []
    for name, run in runs.items():
        window = table.window(name)
        m = fault_metrics(run, free, window, band, span)
        expected = case not in window.does_not_recover
        m["recovery_expected"] = expected
        if bare is not None and name in bare:
            b = fault_metrics(bare[name], free, window, band, span)
            m["without_policy"] = {k: b[k] for k in ("status", "peak_deviation", "recovery_s",
                                                     "recovered", "states_finite")}  # fmt: skip
        entry["faults"][name] = m
        env.out.setdefault("notes", []).append(_summary(case, name, m, band, span))
        checks.append(env.check(
            f"{case}/faults/{name}/finite", f"{case}: {name}: the run finishes, states finite",
            run.status == "ok" and m["states_finite"],
            f"status {run.status}; every controller state finite: {m['states_finite']}",
        ))  # fmt: skip
        verdict = "recovers" if m["recovered"] else "DOES NOT RECOVER"
        title = (f"back within {band:g} m of the fault-free run within {span:g} s" if expected
                 else f"does not recover within {span:g} s (a documented finding)")  # fmt: skip
        checks.append(env.check(
            f"{case}/faults/{name}/recovered", f"{case}: {name}: {title}",
            m["recovered"] == expected,
            f"{verdict}: recovery {_fmt(m['recovery_s'], ' s')} after the fault cleared at "
            f"{window.end:g} s (rule: within {span:g} s, then within {band:g} m of the "
            f"fault-free positions to the end); largest deviation "
            f"{_fmt(m['peak_deviation'])}; the scenario expects it to "
            f"{'recover' if expected else 'not recover'}",
        ))  # fmt: skip
    return checks


def fault_cases(scenario) -> list[str]:
    """The cases the scenario's faults run on (``[faults] cases``, default every case)."""
    table = scenario.faults
    if table is None or not table.inject:
        raise ModelgenError(f"{scenario.path.name}: no [faults] inject list")
    cases = list(table.cases or scenario.controllers)
    for w in table.inject:
        unknown = sorted(set(w.does_not_recover) - set(cases))
        if unknown:
            raise ModelgenError(f"{scenario.path.name}: [faults] inject {w.name!r}: "
                                f"does_not_recover names {', '.join(unknown)}, not a case the "
                                f"faults run on ({', '.join(cases)})")  # fmt: skip
    return cases


def faults_markdown(section: dict[str, Any]) -> list[str]:
    """The report's faults section (``env.out["faults"]``) as a Markdown table, one row per
    case and fault (report.md; docs/verification.md pastes it)."""
    rec = section.get("recovery", {})
    lines = [f"Faults on {section.get('loop', 'the generated loop')}; recovery: back within "
             f"{rec.get('band_m', '-')} m of the fault-free run within {rec.get('within_s', '-')}"
             " s after the fault clears, and staying there.", "",
             "| case | fault | injected | peak error during (fault-free) | largest deviation "
             "from the fault-free run | verdict | policy: bad samples, at fault status | "
             "without the policy |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for case, entry in section.get("cases", {}).items():
        for name, m in entry.get("faults", {}).items():
            what = (
                f"{m['kind']}{' x' + format(m['factor'], 'g') if m.get('factor') else ''}"
                f" on {m['signal']}, {m['start_s']:g} s for {m['duration_s']:g} s"
            )
            if not m["recovered"]:
                verdict = "**does not recover**"
            elif m["recovery_s"] == 0:
                verdict = "recovered (in the band as it cleared)"
            else:
                verdict = f"recovered ({m['recovery_s']:.3g} s after it cleared)"
            if m["recovered"] != m.get("recovery_expected", True):
                verdict += " (unexpected)"
            bare = m.get("without_policy")
            without = (
                "-"
                if bare is None
                else (
                    f"{bare['status']}, {_fmt(bare['peak_deviation'])}, "
                    f"{'recovered' if bare['recovered'] else 'does not recover'}"
                )
            )
            lines.append(
                f"| {case} | {name} | {what} | {_fmt(m['peak_error_during'])} "
                f"({_fmt(m['peak_error_during_fault_free'])}) | {_fmt(m['peak_deviation'])} | "
                f"{verdict} | {m.get('policy_bad', '-')}, {m.get('policy_at_fault', '-')} | "
                f"{without} |")  # fmt: skip
    return lines + [""]
