"""The jobs of a verify run: preflight, one job per phase or scenario, worker fan-out, merge."""

from __future__ import annotations

import time
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

from modelgen.errors import ModelgenError
from modelgen.verify.checks import Check
from modelgen.verify.equivalence_phase import build_missing, verify_controllers, verify_generated
from modelgen.verify.options import Progress, VerifyOptions
from modelgen.verify.phases import run_scenario

__all__ = ["Job", "JobResult", "preflight", "run_job", "run_jobs_in_parallel", "merge_report"]

#: A job: ``("equivalence", None)`` or ``("scenario", name)``.
Job = tuple[str, str | None]
#: What a job returns: its checks, its part of the report, its timing.
JobResult = tuple[list[Check], dict, dict]


def _label(name: str) -> str:
    """A scenario's check prefix: its name, or a .toml file's stem."""
    return Path(name).stem if name.endswith(".toml") else name


def _crash(err: Exception) -> str:
    """``Type: message (file:line)`` of an unexpected exception, for a failed check."""
    import traceback

    where = traceback.extract_tb(err.__traceback__)[-1]
    return f"{type(err).__name__}: {err} ({Path(where.filename).name}:{where.lineno})"


def preflight(names: Sequence[str], say: Progress) -> None:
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
                raise ModelgenError(
                    text
                    if text.startswith(sc.path.name)
                    else f"{sc.path.name}: [[case]] {spec.name}: {text}"
                ) from None


def _equivalence_job(
    options: VerifyOptions,
    gen_dir: Path,
    work: Path,
    compilers: list[str],
    checks: list[Check],
    report: dict,
    say: Progress,
) -> None:
    """The equivalence phase's parts: the generated models of ``gen_dir`` (only the named ones
    with ``options.named_only``), its controllers (not with ``named_only``), and the named
    models ``gen_dir`` does not hold, built into the work folder first
    (:func:`~modelgen.verify.equivalence_phase.build_missing`); a crash of any is a failed
    check, reported."""
    refs, named = options.references, {r.name for r in options.references}
    built, missing = None, set()
    try:
        built, missing = build_missing(options.model_specs, refs, gen_dir, work, say)
    except ModelgenError as err:
        checks.append(Check("generated/build", "build the named models", False, str(err)))
    report["built"] = sorted(missing)
    here = named - missing if options.named_only else None
    refs_here = tuple(r for r in refs if r.name not in missing)
    parts = []
    if here is None or here:
        parts.append(("verify_generated", gen_dir,
                      partial(verify_generated, references=refs_here, only=here)))  # fmt: skip
    if not options.named_only:
        parts.append(("verify_controllers", gen_dir, verify_controllers))
    if built is not None:
        parts.append(("verify_built", built,
                      partial(verify_generated, references=refs, only=missing)))  # fmt: skip
    for label, folder, part in parts:
        try:
            part(folder, work, compilers, options.float_builds, checks, report, say)
        except Exception as err:  # noqa: BLE001 - a crash is a failed check, reported
            checks.append(Check(label, label, False, f"could not run: {_crash(err)}"))


def _scenario_job(
    name: str,
    options: VerifyOptions,
    gen_dir: Path,
    work: Path,
    compilers: list[str],
    checks: list[Check],
    report: dict,
    say: Progress,
) -> None:
    """One scenario's phases; an error or a crash is a failed ``<scenario>/scenario`` check
    after the checks of the phases that ran."""
    try:
        run_scenario(name, options, work, gen_dir, compilers, checks, report, say)
    except ModelgenError as err:
        checks.append(Check(f"{_label(name)}/scenario", f"{name}: scenario", False, str(err)))
    except Exception as err:  # noqa: BLE001 - a crash is a failed check, reported
        checks.append(
            Check(
                f"{_label(name)}/scenario",
                f"{name}: scenario",
                False,
                f"could not run: {_crash(err)}",
            )
        )


def run_job(
    kind: str,
    name: str | None,
    options: VerifyOptions,
    gen_dir: Path,
    work: Path,
    compilers: list[str],
    say: Progress,
) -> JobResult:
    """One independent job of a verify run, the equivalence phase or one scenario: its checks,
    its part of the report and its timing. A crash is a failed check, reported."""
    checks: list[Check] = []
    report: dict[str, Any] = {"scenarios": {}, "equivalence": []}
    t = time.perf_counter()
    if kind == "equivalence":
        _equivalence_job(options, gen_dir, work, compilers, checks, report, say)
        return checks, report, {"equivalence_s": time.perf_counter() - t}
    _scenario_job(name, options, gen_dir, work, compilers, checks, report, say)
    return checks, report, {f"scenario {name}_s": time.perf_counter() - t}


def _worker_job(
    kind: str,
    name: str | None,
    options: VerifyOptions,
    gen_dir: Path,
    work: Path,
    compilers: list[str],
) -> JobResult:
    """:func:`run_job` in a worker process: its own work folder, the plug-ins loaded again
    (a spawned process starts with the built-in kinds only), no progress display."""
    from modelgen.controllers.registry import load_plugin

    for plugin in options.plugins:
        load_plugin(plugin)
    work.mkdir(parents=True, exist_ok=True)
    return run_job(kind, name, options, gen_dir, work, compilers, lambda _m: None)


def run_jobs_in_parallel(
    jobs: list[Job],
    options: VerifyOptions,
    gen_dir: Path,
    work: Path,
    compilers: list[str],
    say: Progress,
) -> list[JobResult]:
    """The jobs on ``options.jobs`` worker processes (:func:`modelgen.parallel.run_in_processes`:
    spawned, results in the jobs' order, so the report and the check list do not depend on
    which finished first)."""
    from modelgen.parallel import run_in_processes

    calls = [(_worker_job, (kind, arg, options, gen_dir, work / f"job-{k}", compilers))
             for k, (kind, arg) in enumerate(jobs)]  # fmt: skip
    return run_in_processes(calls, options.jobs, [arg or kind for kind, arg in jobs], say)


def merge_report(report: dict[str, Any], part: dict[str, Any]) -> None:
    """One job's part of the report into the whole (scenarios by name, lists extended)."""
    for key, value in part.items():
        if key == "scenarios":
            report["scenarios"].update(value)
        elif isinstance(value, list):
            have = report.setdefault(key, [])
            have += [v for v in value if key != "not_checked" or v not in have]
        else:
            report[key] = value
