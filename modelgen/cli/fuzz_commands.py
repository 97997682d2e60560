"""``modelgen fuzz``: the generated C of a build under libFuzzer and the sanitizers.

The harnesses, their input format and what counts as a failure are in
:mod:`modelgen.codegen.fuzz`; this command picks the modules, runs one campaign each and
prints one line per module. Failing inputs stay in a work folder whose path is printed.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

import click

from modelgen.cli.app import (
    FINITE,
    main,
    require_folder,
    require_spec_files,
    resolve_model,
    strict_json,
)
from modelgen.errors import ModelgenError

#: Executions per module when neither --runs nor --seconds is given.
DEFAULT_RUNS = 100_000


@main.command("fuzz")
@click.option(
    "--generated",
    "build_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="the build to fuzz (default: generated/ at the repository root; "
    "./generated when installed)",
)
@click.option(
    "--model",
    "models",
    multiple=True,
    metavar="NAME|FILE",
    help="fuzz this model's module (a catalog name, a spec or vehicle file); "
    "repeatable; default: every model of the build (none with --controller)",
)
@click.option(
    "--controller",
    "controllers",
    multiple=True,
    metavar="MODULE",
    help="fuzz this controller module; repeatable; default: every one of the build "
    "(none with --model)",
)
@click.option(
    "--runs",
    type=click.IntRange(min=1),
    default=None,
    help=f"executions per module (default: {DEFAULT_RUNS:,})",
)
@click.option("--seconds", type=FINITE, default=None, help="fuzz each module this long instead")
@click.option(
    "--corpus",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="a folder of corpora, one sub-folder per module (the repository's: "
    "tests/fuzz/corpus); read, and grown with --merge",
)
@click.option(
    "--merge", is_flag=True, help="add to --corpus the inputs that reached new code or values"
)
@click.option(
    "--design", is_flag=True, help="also seed each controller at its design (slow: solves its LMIs)"
)
@click.option(
    "--replay-only",
    is_flag=True,
    help="no libFuzzer: replay edge values, seeded random inputs and the corpus under "
    "the sanitizers (gcc or clang)",
)
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=1,
    show_default=True,
    help="libFuzzer's random seed (the same seed repeats a run)",
)
@click.option(
    "--json",
    "json_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="write each module's result to this JSON file",
)
def fuzz(
    build_dir,
    models,
    controllers,
    runs,
    seconds,
    corpus,
    merge,
    design,
    replay_only,
    seed,
    json_file,
) -> None:
    """Fuzz every generated function and controller step of a build (docs/security.md).

    A failure is a crash, an AddressSanitizer or UBSan report, or a function that returns a
    status other than 0 or 1, or 0 with a non-finite output (for *_step: output or state).

    \b
    Examples:
      modelgen fuzz                                   # every module of generated/, 100,000 runs
      modelgen fuzz --controller thesis_6_5_neuro_fuzzy --seconds 600
      modelgen fuzz --corpus tests/fuzz/corpus --merge --design --seconds 300
      modelgen fuzz --generated /tmp/gen --model remus100.toml --replay-only
    """
    from modelgen.codegen.build import default_out_dir
    from modelgen.codegen.fuzz import libfuzzer_missing, targets_in_build

    if runs is not None and seconds is not None:
        raise click.UsageError("give at most one of --runs and --seconds")
    if seconds is not None and seconds <= 0:
        raise click.UsageError("--seconds must be positive")
    if merge and corpus is None:
        raise click.UsageError("--merge needs --corpus")
    build_dir = Path(build_dir) if build_dir is not None else default_out_dir()
    require_folder(build_dir, "--generated")
    if corpus is not None:
        require_folder(corpus, "--corpus")
    require_spec_files(models)
    if not replay_only and (why := libfuzzer_missing()):
        raise ModelgenError(f"{why}; or pass --replay-only")
    # naming modules of one kind fuzzes only those: the other kind is then empty, not all
    named = bool(models or controllers)
    chosen = [resolve_model(m) for m in models] if named else None
    targets = targets_in_build(build_dir, chosen, list(controllers) if named else None)
    if not targets:
        raise ModelgenError(f"{build_dir}: no module to fuzz")
    if runs is None and seconds is None:
        runs = DEFAULT_RUNS
    work = Path(tempfile.mkdtemp(prefix="modelgen-fuzz-"))
    results = [
        _one(
            t,
            precision,
            build_dir,
            work / t.module,
            corpus,
            runs,
            seconds,
            merge,
            design,
            replay_only,
            seed,
        )
        for t, precision in targets
    ]
    if json_file is not None:
        json_file.write_text(strict_json({"results": results}, indent=2) + "\n")
    failed = [r for r in results if r["failure"]]
    if not failed:
        shutil.rmtree(work, ignore_errors=True)
        return
    first = failed[0]
    raise ModelgenError(
        f"{len(failed)} of {len(results)} module(s) failed; {first['module']}: "
        f"{first['failure']} (work folder: {work})"
    )


def _one(
    target, precision, build_dir, work, corpus, runs, seconds, merge, design, replay_only, seed
) -> dict:
    """One module: build its harness, run it, print one line; the result as JSON data."""
    from modelgen.codegen.fuzz import build_harness, fuzz_module, replay_module, write_seeds

    own = corpus / target.module if corpus is not None else None
    build = build_harness(
        target,
        build_dir,
        work,
        precision=precision,
        compiler="clang" if not replay_only or shutil.which("clang") else "gcc",
        fuzzer=not replay_only,
    )
    seeds = _seeds(target, precision, design)
    if replay_only:
        seeds_dir = write_seeds(work / "seeds", seeds)
        failure = replay_module(build, [seeds_dir, *([own] if own and own.is_dir() else [])])
        result = {"module": target.module, "mode": "replay", "failure": failure}
        click.echo(f"{target.module}: replay {'ok' if failure is None else 'FAILED: ' + failure}")
        return result
    if own is not None and merge:
        own.mkdir(parents=True, exist_ok=True)
    run = fuzz_module(
        build,
        work,
        seeds,
        corpus=own if own is not None and own.is_dir() else None,
        runs=runs,
        seconds=seconds,
        merge=merge,
        seed=seed,
    )
    line = (
        f"{target.module}: {run.executions:,} executions in {run.seconds:.1f} s, "
        f"{run.new_inputs} new input(s)" + (f", {run.merged} merged" if merge else "")
    )
    click.echo(line + (f"; FAILED: {run.failure} (input: {run.artifact})" if run.failure else ""))
    sys.stdout.flush()
    return {
        "module": target.module,
        "mode": "fuzz",
        "executions": run.executions,
        "seconds": round(run.seconds, 3),
        "new_inputs": run.new_inputs,
        "merged": run.merged,
        "failure": run.failure,
        "artifact": str(run.artifact) if run.artifact else None,
    }


def _seeds(target, precision: str, design: bool) -> dict[str, bytes]:
    from modelgen.codegen.controllers import recipe_for
    from modelgen.codegen.fuzz import DEFAULT_DT, controller_design, seed_inputs

    if not design or target.kind != "controller":
        return seed_inputs(target, precision)
    scenario, case = target.recipe
    values, dt = controller_design(recipe_for(scenario, case))
    return seed_inputs(target, precision, values, dt if dt > 0 else DEFAULT_DT)
