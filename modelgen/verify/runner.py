"""`modelgen verify`: function equivalence of everything generated, then the scenarios.

Every result is a *check* ``{"name", "passed", "detail"}``; the run passes only if every check
passes. Findings the thesis' method produces (the as-printed RDE leaving the positive definite
cone, a claim that does not hold) are checks whose expected outcome is to be *reported*: they
pass when the finding is established and documented, and fail when the machinery could not
establish it (integration failure, solver error, missing compiler...).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

from modelgen.errors import ModelgenError
from modelgen.verify.checks import Check
from modelgen.verify.claims import ABOUT_FACTOR, claim_verdict
from modelgen.verify.equivalence_phase import (
    DEFAULT_COMPILERS,
    available_compilers,
    verify_controllers,
    verify_generated,
)
from modelgen.verify.options import Progress, VerifyOptions
from modelgen.verify.phases import run_scenario

__all__ = ["Check", "VerifyOptions", "run_verify", "claim_verdict", "DEFAULT_COMPILERS",
           "ABOUT_FACTOR"]


# ----------------------------------------------------------------------------- entry point


def _label(name: str) -> str:
    """A scenario's check prefix: its name, or a .toml file's stem."""
    return Path(name).stem if name.endswith(".toml") else name


def _crash(err: Exception) -> str:
    """``Type: message (file:line)`` of an unexpected exception, for a failed check."""
    import traceback

    where = traceback.extract_tb(err.__traceback__)[-1]
    return f"{type(err).__name__}: {err} ({Path(where.filename).name}:{where.lineno})"


def _preflight(names: Sequence[str], say: Progress) -> None:
    """Load every scenario and form every case's structure before anything is run or
    written: a bad file, kind, field, parameter set, reference expression or state block is a
    ModelgenError naming the file and the case."""
    from modelgen.codegen.controllers import ControllerRecipe, controller_functions
    from modelgen.controllers.scenario import load_scenario
    from modelgen.verify.closed_loop import recipe_source

    for n in names:
        sc = load_scenario(n)
        for spec in sc.cases:
            say(f"{sc.name}: structure of {spec.name}")
            try:
                controller_functions(ControllerRecipe(recipe_source(sc), spec.name))
            except ModelgenError as err:
                text = str(err)
                raise ModelgenError(text if text.startswith(sc.path.name) else
                                    f"{sc.path.name}: [[case]] {spec.name}: {text}") from None


def _run_job(kind: str, name: str | None, options: VerifyOptions, gen_dir: Path, work: Path,
             compilers: list[str], say: Progress) -> tuple[list[Check], dict, dict]:
    """One independent job of a verify run, the equivalence phase or one scenario: its checks,
    its part of the report and its timing. A crash is a failed check, reported."""
    checks: list[Check] = []
    report: dict[str, Any] = {"scenarios": {}, "equivalence": []}
    t = time.perf_counter()
    if kind == "equivalence":
        generated = partial(verify_generated, references=options.references)
        for label, phase in (("verify_generated", generated),
                             ("verify_controllers", verify_controllers)):
            try:
                phase(gen_dir, work, compilers, options.float_builds, checks, report, say)
            except Exception as err:  # noqa: BLE001 - a crash is a failed check, reported
                checks.append(Check(label, label, False, f"could not run: {_crash(err)}"))
        return checks, report, {"equivalence_s": time.perf_counter() - t}
    try:
        run_scenario(name, options, work, gen_dir, compilers, checks, report, say)
    except ModelgenError as err:
        checks.append(Check(f"{_label(name)}/scenario", f"{name}: scenario", False, str(err)))
    except Exception as err:  # noqa: BLE001 - a crash is a failed check, reported
        checks.append(Check(f"{_label(name)}/scenario", f"{name}: scenario", False,
                            f"could not run: {_crash(err)}"))
    return checks, report, {f"scenario {name}_s": time.perf_counter() - t}


def _worker_job(kind: str, name: str | None, options: VerifyOptions, gen_dir: Path, work: Path,
                compilers: list[str]) -> tuple[list[Check], dict, dict]:
    """:func:`_run_job` in a worker process: its own work folder, the plug-ins loaded again
    (a spawned process starts with the built-in kinds only), no progress display."""
    from modelgen.controllers.registry import load_plugin

    for plugin in options.plugins:
        load_plugin(plugin)
    work.mkdir(parents=True, exist_ok=True)
    return _run_job(kind, name, options, gen_dir, work, compilers, lambda _m: None)


def _run_jobs_in_parallel(jobs: list[tuple[str, str | None]], options: VerifyOptions,
                          gen_dir: Path, work: Path, compilers: list[str], say: Progress):
    """The jobs on ``options.jobs`` worker processes (:func:`modelgen.parallel.run_in_processes`:
    spawned, results in the jobs' order, so the report and the check list do not depend on
    which finished first)."""
    from modelgen.parallel import run_in_processes

    calls = [(_worker_job, (kind, arg, options, gen_dir, work / f"job-{k}", compilers))
             for k, (kind, arg) in enumerate(jobs)]  # fmt: skip
    return run_in_processes(calls, options.jobs, [arg or kind for kind, arg in jobs], say)


def _merge_report(report: dict[str, Any], part: dict[str, Any]) -> None:
    """One job's part of the report into the whole (scenarios by name, lists extended)."""
    for key, value in part.items():
        if key == "scenarios":
            report["scenarios"].update(value)
        elif isinstance(value, list):
            have = report.setdefault(key, [])
            have += [v for v in value if key != "not_checked" or v not in have]
        else:
            report[key] = value


def run_verify(options: VerifyOptions, progress: Progress | None = None) -> dict[str, Any]:
    """Run the verification and return the JSON report (also written when report_dir is set)."""
    from modelgen.codegen.build import default_out_dir
    from modelgen.controllers.scenario import scenario_names
    from modelgen.verify.parts import merge_parts, with_parts

    say = progress or (lambda _m: None)
    t0 = time.perf_counter()
    checks: list[Check] = []
    report: dict[str, Any] = {"passed": False, "checks": [], "scenarios": {}, "equivalence": []}
    gen_dir = Path(options.generated_dir) if options.generated_dir else default_out_dir()
    names = options.scenarios if options.scenarios is not None else scenario_names()
    names = with_parts(names)  # a scenario's parts run with it (modelgen.verify.parts)
    known = scenario_names()
    for n in names:
        if not n.endswith(".toml") and n not in known:
            raise ModelgenError(f"unknown scenario {n!r} (known: {', '.join(known) or 'none'})")
    if not options.skip_scenarios:
        _preflight(names, say)
    if options.report_dir is not None:
        options.report_dir.mkdir(parents=True, exist_ok=True)
    timing: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="modelgen-verify-") as tmp:
        work = Path(tmp)
        not_checked: list[str] = report.setdefault("not_checked", [])
        compilers = available_compilers(options.compilers, checks, not_checked)
        jobs = ([("equivalence", None)] if not options.skip_equivalence else []) + \
            ([("scenario", n) for n in names] if not options.skip_scenarios else [])
        if options.jobs > 1 and len(jobs) > 1:
            results = _run_jobs_in_parallel(jobs, options, gen_dir, work, compilers, say)
        else:
            results = (_run_job(kind, arg, options, gen_dir, work, compilers, say)
                       for kind, arg in jobs)
        for more_checks, part, seconds in results:
            checks += more_checks
            _merge_report(report, part)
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
