"""CLI commands for the build layer: `modelgen build`."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from modelgen.cli.app import FINITE, main, parse_jobs, require_spec_files
from modelgen.cli.progress import progress
from modelgen.codegen.integrators import DEFAULT_INTEGRATOR, INTEGRATORS
from modelgen.codegen.targets import DEFAULT_TARGET, TARGETS
from modelgen.errors import ModelgenError


@main.command("build")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="output folder (default: generated/ at the repository root; ./generated when installed)",
)
@click.option(
    "--model",
    "models",
    multiple=True,
    metavar="NAME",
    help="build only this model (a catalog name or a .toml spec); repeatable; default: all",
)
@click.option(
    "--controller",
    "controllers",
    multiple=True,
    metavar="NAME",
    help="build this controller module (e.g. thesis_3_5_pdc); repeatable; default: all "
    "in a whole build, none with --model",
)
@click.option(
    "--precision",
    type=click.Choice(["double", "float"]),
    default=None,
    help="the generated C real type (default: the target's: double on the host, float on "
    "atmega2560 and cortex-m4f)",
)
@click.option(
    "--target",
    type=click.Choice(list(TARGETS)),
    default=DEFAULT_TARGET,
    show_default=True,
    help="the machine the code is for: a cross target's build is compiled with its compiler "
    "(avr-gcc, arm-none-eabi-gcc) and the manifest records each function's flash and stack",
)
@click.option(
    "--templates",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="a folder of templates overriding the shipped ones (c/..., numpy/...)",
)
@click.option(
    "--integrator",
    type=click.Choice(sorted(INTEGRATORS)),
    default=DEFAULT_INTEGRATOR,
    show_default=True,
    help="the fixed-step method of every controller's *_step (explicit Euler, Heun, classic RK4)",
)
@click.option(
    "--plugin",
    "plugins",
    multiple=True,
    metavar="FILE.py",
    help="a Python file registering controller case kinds that the shipped scenarios use "
    "(trusted code, see docs/controllers.md); repeatable",
)
@click.option(
    "--fmu",
    is_flag=True,
    help="write FMI 2.0 FMUs (Model Exchange + Co-Simulation) of the models and the controllers "
    "in closed loop instead, into --out (default: build/fmu/; see docs/fmu.md)",
)
@click.option(
    "--fmi-version",
    "fmi_version",
    metavar="2|3",
    default=None,
    help="with --fmu: the FMI version of the FMUs, 2 (FMI 2.0, the default) or 3 (FMI 3.0)",
)
@click.option(
    "--bake-params",
    "bake_params",
    metavar="SET",
    default=None,
    help="fold this parameter set (a name such as thesis-5.7, or a TOML file) into each --model "
    "as constants, written as <model>_<set>/ beside the runtime-parameter models",
)
@click.option(
    "--allow-unphysical",
    is_flag=True,
    help="with --bake-params: accept a user parameter set that fails the physical sanity checks",
)
@click.option(
    "--combine-coefficients",
    is_flag=True,
    help="sum the parameter-only coefficients of each monomial of a model's functions into one "
    "prepared entry, computed in double inside *_prepare: a combination of large parameters "
    "that nearly cancels keeps its digits in a float build (see docs/codegen.md)",
)
@click.option(
    "--precision-tolerance",
    type=FINITE,
    default=None,
    metavar="BITS",
    help="a float build fails (writing nothing) when an output entry loses more than BITS of "
    "float's 24 significand bits over the sampled box (the manifest's accuracy section)",
)
@click.option(
    "--fast-math",
    "fast_math",
    metavar="BUDGET",
    default=None,
    help="a float build: at each tanh/exp/sin/cos/sqrt call of the models' functions, use the "
    "certified approximation (generated/modelgen_fastmath.c) where its error, propagated to "
    "first order, keeps every output entry within BUDGET (a relative error, e.g. 1e-5); "
    "each choice and its bound go into the manifest and the header (docs/codegen.md)",
)
@click.option(
    "--firmware",
    "firmware_scenario",
    metavar="SCENARIO",
    default=None,
    help="with --target atmega2560 and --case: write that case's complete firmware (C and ELF, "
    "docs/pil.md) into --out (default: build/firmware/<name>/) instead",
)
@click.option("--case", "firmware_case", default=None, help="the --firmware scenario's case")
@click.option(
    "--arch",
    "firmware_arch",
    type=click.Choice(["onboard", "split"]),
    default="onboard",
    show_default=True,
    help="the --firmware architecture (docs/pil.md): the MCU runs the step, or the host does",
)
@click.option(
    "--backend",
    "backends",
    multiple=True,
    metavar="NAME",
    help="write only this code backend's files (c, numpy, matlab, or a plug-in's; the names "
    "of modelgen sweep --backend); repeatable; default: every backend whose generation needs "
    "no external tool",
)
@click.option("--check", is_flag=True, help="regenerate in memory; exit 1 listing stale files")
@click.option("--no-cache", is_flag=True, help="derive and render everything from scratch")
@click.option(
    "--jobs",
    default="auto",
    metavar="N|auto",
    show_default=True,
    help="worker processes for the modules the cache does not hold ('auto': one per "
    "core; the files are the same whatever the number)",
)
def build(
    out_dir,
    models,
    controllers,
    precision,
    target,
    templates,
    integrator,
    plugins,
    fmu,
    fmi_version,
    bake_params,
    allow_unphysical,
    combine_coefficients,
    precision_tolerance,
    fast_math,
    firmware_scenario,
    firmware_case,
    firmware_arch,
    backends,
    check,
    no_cache,
    jobs,
) -> None:
    """Generate C, numpy and MATLAB code for the catalog models and controllers into generated/.

    \b
    Examples:
      modelgen build                      # whole catalog into generated/
      modelgen build --model auv_earth_4dof --precision float --out /tmp/gen
      modelgen build --model auv_body_3dof --controller thesis_3_5_pdc --out /tmp/gen
      modelgen build --integrator heun --out /tmp/gen
      modelgen build --check              # CI: fail if generated/ is stale
      modelgen build --backend matlab --model auv_body_3dof --out /tmp/m   # .m files only
      modelgen build --fmu                # FMUs into build/fmu/ (needs FMPy's headers)
      modelgen build --fmu --fmi-version 3 --model auv_body_3dof --out /tmp/fmu3  # FMI 3.0
      modelgen build --model auv_lateral_2dof --bake-params thesis-5.7  # -> M_thesis_5_7/
      modelgen build --target atmega2560 --out /tmp/avr   # float, sizes in the manifest
      modelgen build --model examples/remus100_scaled.toml --precision float \
          --combine-coefficients --precision-tolerance 12 --out /tmp/gen
    """
    from modelgen.codegen.accuracy import PrecisionToleranceError
    from modelgen.codegen.backends import resolve_backends
    from modelgen.codegen.build import BuildOptions, check_build, default_out_dir, run_build
    from modelgen.controllers.registry import load_plugin

    for plugin in plugins:
        load_plugin(plugin)
    resolve_backends(backends)  # an unknown name or a missing tool: one line, nothing written
    if backends and out_dir is None and firmware_scenario is None:
        # a module then holds only the named backends' files: into generated/ that would drop
        # the others' (and leave the committed tree stale)
        raise click.UsageError(
            "--backend writes only the named backends' files, which would drop the others' "
            "from generated/: give --out DIR"
        )
    if firmware_scenario is not None:
        _build_firmware(firmware_scenario, firmware_case, firmware_arch, target, out_dir)
        return

    require_spec_files(models)
    if bake_params is not None and not models:
        raise click.UsageError("--bake-params needs --model: the models to bake the set into")
    if bake_params is not None and (fmu or controllers):
        raise click.UsageError("--bake-params bakes models only (no --fmu, no --controller)")
    if precision is None:
        precision = TARGETS[target].precision
    if precision_tolerance is not None and (precision != "float" or fmu):
        raise click.UsageError("--precision-tolerance needs a float build (--precision float, "
                               "or a float target), whose accuracy the build measures")  # fmt: skip
    budget = None
    if fast_math is not None:
        from modelgen.codegen.fastmath.budget import parse_budget

        budget = parse_budget(fast_math)
        if precision != "float" or fmu:
            raise click.UsageError("--fast-math needs a float build (--precision float, or a "
                                   "float target such as --target atmega2560)")  # fmt: skip
    if precision_tolerance is not None and precision_tolerance < 0:
        raise click.UsageError("--precision-tolerance must be >= 0 bits")
    if fmi_version is not None and not fmu:
        raise click.UsageError("--fmi-version applies to --fmu builds")
    if fmu and combine_coefficients:
        raise click.UsageError("--combine-coefficients applies to C builds, not --fmu")
    if fmu:
        if target != DEFAULT_TARGET:
            raise click.UsageError("--fmu builds for the host only (no --target)")
        if precision != "double":
            raise ModelgenError("--fmu builds double precision only (fmi2Real is a double)")
        _build_fmus(out_dir, models, controllers, templates, integrator, check, fmi_version or "2")
        return
    options = BuildOptions(
        out_dir=out_dir or default_out_dir(),
        models=tuple(models),
        controllers=tuple(controllers) or None,
        precision=precision,
        templates=templates,
        use_cache=not no_cache,
        integrator=integrator,
        bake_params=bake_params,
        allow_unphysical=allow_unphysical,
        target=target,
        jobs=parse_jobs(jobs),
        plugins=tuple(plugins),
        combine_coefficients=combine_coefficients,
        precision_tolerance=precision_tolerance,
        backends=tuple(backends),
        fast_math=budget,
    )
    t0 = time.perf_counter()
    try:
        with progress("build --check" if check else "build") as step:

            def say(model: str, stage: str) -> None:
                step(f"{model}: {stage}")

            stale = check_build(options, say) if check else None
            result = None if check else run_build(options, say)
    except PrecisionToleranceError as err:  # the progress is closed: the report reads cleanly
        _report_accuracy(err.accuracy, precision_tolerance)
        raise
    elapsed = time.perf_counter() - t0
    if check:
        if stale:
            click.echo(f"modelgen: {len(stale)} stale file(s) in {options.out_dir}:", err=True)
            for rel in stale:
                click.echo(f"  {rel}", err=True)
            click.echo("run `modelgen build` to regenerate", err=True)
            sys.exit(1)
        click.echo(f"{options.out_dir} is up to date ({elapsed:.1f} s)", err=True)
        return
    click.echo(
        f"{options.out_dir}: {len(result.written)} written, {len(result.unchanged)} unchanged, "
        f"{len(result.removed)} removed, {len(result.cached)} model(s) from cache "
        f"({elapsed:.1f} s)",
        err=True,
    )
    _report_accuracy(result.accuracy, precision_tolerance)
    if budget is not None:
        _report_fast_math(options.out_dir)


def _report_fast_math(out_dir: Path) -> None:
    """One line per model function of the written manifest: its fast-math choices, and one
    per call site that keeps libm, naming it and why."""
    import json

    from modelgen.codegen.fastmath.budget import refusal_line

    manifest = json.loads((out_dir / "manifest.json").read_text())
    for module, entry in sorted(manifest.get("models", {}).items()):
        for fn_name, fn in entry.get("functions", {}).items():
            fm = fn.get("fast_math")
            if not (fm and fm["sites"]):
                continue
            fast = [s for s in fm["sites"] if s["choice"] != "libm"]
            bound = sum(s["propagated_bound"] for s in fast)  # a chosen site has a bound
            click.echo(f"modelgen: fast-math: {module}_{fn_name}: {len(fast)} of "
                       f"{len(fm['sites'])} call sites certified, first-order bound at most "
                       f"{bound:.3g} on any output entry (budget {fm['budget']:g})",
                       err=True)  # fmt: skip
            for site in fm["sites"]:
                if site["choice"] == "libm":
                    click.echo(refusal_line(module, fn_name, site), err=True)


def _report_accuracy(accuracy: dict[str, dict], tolerance: float | None) -> None:
    """A float build's precision: one line per module, then every entry that loses more than
    the documented number of bits (or than ``tolerance``, if lower) named on a line of its
    own."""
    from modelgen.codegen.accuracy import LOSS_BITS, entry_line, lossy_entries, summary_line

    bits = LOSS_BITS if tolerance is None else min(LOSS_BITS, tolerance)
    for module in sorted(accuracy):
        click.echo(f"modelgen: accuracy: {summary_line(module, accuracy[module])}", err=True)
    for module in sorted(accuracy):
        for entry in lossy_entries(accuracy[module], bits):
            click.echo(f"modelgen: precision: {entry_line(module, entry)}", err=True)


def _build_fmus(out_dir, models, controllers, templates, integrator, check: bool,
                fmi: str) -> None:  # fmt: skip
    """``modelgen build --fmu``: write (or ``--check``) the FMU folder (FMI version ``fmi``)."""
    import warnings

    from modelgen.codegen.fmu import (
        FmuOptions,
        FmuWarning,
        check_fmu_build,
        default_fmu_dir,
        fmi_version,
        run_fmu_build,
    )

    fmi_version(fmi)  # an unknown version: one line, before anything is derived or written

    options = FmuOptions(out_dir=out_dir or default_fmu_dir(), models=tuple(models),
                         controllers=tuple(controllers) or None, integrator=integrator,
                         templates=templates, fmi_version=fmi)  # fmt: skip

    def warn(message: str) -> None:
        warnings.warn(message, FmuWarning, stacklevel=2)

    t0 = time.perf_counter()
    with progress("build --fmu --check" if check else "build --fmu") as step:
        if check:
            stale = check_fmu_build(options, warn)
        else:
            result = run_fmu_build(options, warn, lambda name, stage: step(f"{name}: {stage}"))
    elapsed = time.perf_counter() - t0
    if check:
        if stale:
            click.echo(f"modelgen: {len(stale)} stale file(s) in {options.out_dir}:", err=True)
            for rel in stale:
                click.echo(f"  {rel}", err=True)
            sys.exit(1)
        click.echo(f"{options.out_dir} is up to date ({elapsed:.1f} s)", err=True)
        return
    fmus = sorted(r for r in result.written + result.unchanged if r.endswith(".fmu"))
    click.echo(f"{options.out_dir}: {len(fmus)} FMU(s), {len(result.written)} file(s) written, "
               f"{len(result.unchanged)} unchanged, {len(result.removed)} removed "
               f"({elapsed:.1f} s)", err=True)  # fmt: skip


def _build_firmware(scenario: str, case: str | None, arch: str, target: str, out_dir) -> None:
    """``build --firmware``: the case's PIL firmware (modelgen.rig.pil) into ``out_dir``."""
    from modelgen.cli.rig_commands import write_firmware

    if target != "atmega2560":
        raise click.UsageError("--firmware builds for --target atmega2560")
    if case is None:
        raise click.UsageError("--firmware needs --case")
    from modelgen.rig.pil import pil_case

    name = pil_case(scenario, case, arch).name
    elf = write_firmware(scenario, case, arch, out_dir or Path("build") / "firmware" / name)
    click.echo(f"wrote {elf.parent}/ ({elf.name} and its sources)")
