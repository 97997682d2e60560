"""`modelgen verify`: function equivalence of everything generated, then the scenarios.

Every result is a *check* ``{"name", "passed", "detail"}``; the run passes only if every check
passes. Findings the thesis' method produces (the as-printed RDE leaving the positive definite
cone, a claim that does not hold) are checks whose expected outcome is to be *reported*: they
pass when the finding is established and documented, and fail when the machinery could not
establish it (integration failure, solver error, missing compiler...).

The parts live in their own modules: :mod:`~modelgen.verify.equivalence_phase` (generated code
against its symbolic reference), :mod:`~modelgen.verify.phases` (the scenario phases and their
order), :mod:`~modelgen.verify.claims` (claim verdicts) and :mod:`~modelgen.verify.jobs` (the
fan-out over worker processes and the report merge). This module is the entry point.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from modelgen.errors import ModelgenError
from modelgen.verify.checks import Check
from modelgen.verify.claims import ABOUT_FACTOR, claim_verdict
from modelgen.verify.equivalence_phase import DEFAULT_COMPILERS, available_compilers
from modelgen.verify.jobs import merge_report, preflight, run_job, run_jobs_in_parallel
from modelgen.verify.options import Progress, VerifyOptions
from modelgen.verify.workdir import work_folder

__all__ = [
    "Check",
    "VerifyOptions",
    "run_verify",
    "claim_verdict",
    "DEFAULT_COMPILERS",
    "ABOUT_FACTOR",
]


def _scenario_names(options: VerifyOptions) -> list[str]:
    """The scenarios to run (every shipped one by default) with their parts; an unknown name
    is a ModelgenError listing the known ones."""
    from modelgen.controllers.scenario import scenario_names
    from modelgen.verify.parts import with_parts

    names = options.scenarios if options.scenarios is not None else scenario_names()
    names = with_parts(names)  # a scenario's parts run with it (modelgen.verify.parts)
    known = scenario_names()
    for n in names:
        if not n.endswith(".toml") and n not in known:
            raise ModelgenError(f"unknown scenario {n!r} (known: {', '.join(known) or 'none'})")
    return names


def run_verify(options: VerifyOptions, progress: Progress | None = None) -> dict[str, Any]:
    """Run the verification and return the JSON report (also written when report_dir is set)."""
    from modelgen.codegen.build import default_out_dir
    from modelgen.verify.parts import merge_parts

    say = progress or (lambda _m: None)
    t0 = time.perf_counter()
    checks: list[Check] = []
    report: dict[str, Any] = {"passed": False, "checks": [], "scenarios": {}, "equivalence": []}
    gen_dir = Path(options.generated_dir) if options.generated_dir else default_out_dir()
    names = _scenario_names(options)
    if not options.skip_scenarios:
        preflight(names, say)
    if options.report_dir is not None:
        options.report_dir.mkdir(parents=True, exist_ok=True)
    timing: dict[str, float] = {}
    with work_folder() as work:  # a killed run's folder goes with the next run
        not_checked: list[str] = report.setdefault("not_checked", [])
        compilers = available_compilers(options.compilers, checks, not_checked)
        jobs = ([("equivalence", None)] if not options.skip_equivalence else []) + (
            [("scenario", n) for n in names] if not options.skip_scenarios else []
        )
        if options.jobs > 1 and len(jobs) > 1:
            results = run_jobs_in_parallel(jobs, options, gen_dir, work, compilers, say)
        else:
            results = (
                run_job(kind, arg, options, gen_dir, work, compilers, say) for kind, arg in jobs
            )
        for more_checks, part, seconds in results:
            checks += more_checks
            merge_report(report, part)
            timing.update(seconds)
    merge_parts(report)
    timing["total_s"] = time.perf_counter() - t0
    report["checks"] = [c.to_dict() for c in checks]
    report["passed"] = bool(checks) and all(c.passed for c in checks)
    report["timing"] = timing
    report["generated_dir"] = str(gen_dir)
    if options.report_dir is not None:
        from modelgen.verify.report import write_report

        write_report(report, options.report_dir)
    return report
