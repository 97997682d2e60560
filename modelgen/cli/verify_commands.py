"""CLI commands for the verify layer: `modelgen verify` and `modelgen lmi pdc`."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from modelgen.cli.app import (
    FINITE,
    main,
    parse_jobs,
    require_folder,
    require_spec_files,
    resolve_model,
    strict_json,
)
from modelgen.cli.progress import progress


def _write_json(data, path: str) -> None:
    from modelgen.verify.report import json_safe

    text = strict_json(json_safe(data), indent=2) + "\n"
    if path == "-":
        click.echo(text, nl=False)
    else:
        from modelgen.atomic import replace_text

        replace_text(path, text)  # a run killed while writing leaves the previous file


@main.command("verify")
@click.option("--scenario", "scenarios", multiple=True, metavar="NAME",
              help="run only this scenario (name in verify/scenarios/ or a .toml); repeatable")
@click.option("--json", "json_file", metavar="FILE", default=None,
              help="write the JSON report to FILE ('-' for stdout)")
@click.option("--report", "report_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="write report.json, report.md and PNG plots into this folder")
@click.option("--generated", "generated_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="the generated code to verify (default: generated/)")
@click.option("--compiler", "compilers", multiple=True, metavar="CC",
              help="C compiler(s) to check with; a named one that is missing fails the run "
                   "(default: gcc and clang, each if found; a missing one is listed as not "
                   "checked)")
@click.option("--no-float", is_flag=True, help="skip the float-precision builds")
@click.option("--equivalence-only", is_flag=True, help="skip the scenarios")
@click.option("--scenarios-only", is_flag=True, help="skip the generated/ equivalence")
@click.option("--plugin", "plugins", multiple=True, metavar="FILE.py",
              help="a Python file registering controller case kinds or claim types (trusted "
                   "code, see docs/controllers.md); repeatable")
@click.option("--robustness/--no-robustness", default=True,
              help="run the scenarios' robustness claims (small modelgen sweep campaigns on the "
                   "generated loop; the default: --robustness is kept for scripts) or list "
                   "them as not checked")
@click.option("--model", "models", multiple=True, metavar="FILE.toml[#MODEL]",
              help="check this spec or vehicle file model alone: its generated code (same "
                   "name) in --generated, or built into a temporary folder when it is not "
                   "there, against its symbolic reference; repeatable")
@click.option("--all", "check_all", is_flag=True,
              help="with --model: check everything as well (every generated model and "
                   "controller, every scenario)")
@click.option("--jobs", default="1", metavar="N|auto", show_default=True,
              help="worker processes: the equivalence phase and each scenario run as separate "
                   "jobs ('auto': one per core); the progress line then reports finished jobs")
def verify(scenarios, json_file, report_dir, generated_dir, compilers, no_float,
           equivalence_only, scenarios_only, plugins, robustness, models, check_all,
           jobs) -> None:
    """Verify generated code against the symbolic reference, then run the scenarios.

    Exits 0 only if every check passes. A documented finding (e.g. the as-printed Riccati
    equation leaving the positive definite cone) is the expected outcome of its check.

    With --model, only the models named are checked (and the scenarios named with
    --scenario), unless --all is given. A model from a spec or vehicle file finds its
    symbolic reference in the file the manifest records.

    \b
    Examples:
      modelgen verify
      modelgen verify --scenario thesis-3.5 --report out/ --json out/report.json
      modelgen verify --generated /tmp/gen --equivalence-only
      modelgen verify --plugin my_controller.py --scenario my-scenario.toml
      modelgen verify --scenario thesis-5.7 --no-robustness
      modelgen verify --jobs auto --report report
      modelgen verify --model examples/remus100.toml#remus100_6dof
      modelgen verify --generated /tmp/gen
    """
    from modelgen.controllers.registry import load_plugin
    from modelgen.verify.runner import VerifyOptions, run_verify

    for plugin in plugins:
        load_plugin(plugin)

    require_spec_files(scenarios, "scenario file")
    if generated_dir is not None:
        require_folder(generated_dir, "--generated")
    if check_all and not models:
        raise click.UsageError("--all widens --model: give the models to check as well")
    references = tuple(resolve_model(m) for m in models)
    named_only = bool(models) and not check_all
    workers = parse_jobs(jobs)
    console = Console(stderr=True)
    options = VerifyOptions(
        scenarios=tuple(scenarios) if scenarios else None,
        generated_dir=generated_dir,
        report_dir=report_dir,
        compilers=tuple(compilers) if compilers else None,
        float_builds=not no_float,
        skip_equivalence=scenarios_only,
        skip_scenarios=equivalence_only or (named_only and not scenarios),
        robustness=robustness,
        references=references,
        model_specs=tuple(_absolute(m) for m in models),
        named_only=named_only,
        jobs=workers,
        plugins=tuple(plugins),
    )
    t0 = time.perf_counter()
    with progress("verify") as step:
        report = run_verify(options, progress=step)
    elapsed = time.perf_counter() - t0
    checks = report["checks"]
    failed = [c for c in checks if not c["passed"]]
    table = Table(title="modelgen verify", show_lines=False)
    table.add_column("check")
    table.add_column("result")
    shown = [c for c in checks if not c["name"].startswith("equivalence")] + failed
    seen = set()
    for c in shown:
        if c["name"] in seen:
            continue
        seen.add(c["name"])
        table.add_row(escape(c["name"]), ("[green]pass[/]" if c["passed"] else "[red]FAIL[/]")
                      + " " + escape(c["detail"][:160]))
    eq = [c for c in checks if c["name"].startswith("equivalence")]
    table.add_row(f"function equivalence ({len(eq)} function x implementation checks)",
                  f"{sum(c['passed'] for c in eq)} passed, {sum(not c['passed'] for c in eq)} "
                  "failed")
    console.print(table)
    for name, sc in report.get("scenarios", {}).items():
        if "claim" in sc:
            console.print(f"[bold]{name} claim:[/] {escape(sc['claim']['verdict'])}")
    if json_file:
        _write_json(report, json_file)
    if report.get("built"):
        click.echo(f"modelgen: verify: built {', '.join(report['built'])} into a temporary "
                   f"folder (not in {report['generated_dir']})", err=True)  # fmt: skip
    verdict = "PASSED" if report["passed"] else "FAILED"
    console.print(f"modelgen verify: {verdict}: {len(checks) - len(failed)}/{len(checks)} checks "
                  f"in {elapsed:.1f} s" + (f"; report in {report_dir}" if report_dir else ""))
    for what in report.get("not_checked", []):
        click.echo(f"modelgen: verify: not checked: {what}", err=True)
    for c in failed:
        click.echo(f"modelgen: verify: FAILED: {c['name']}: {c['detail']}", err=True)
    sys.exit(0 if report["passed"] else 1)


def _absolute(spec: str) -> str:
    """A ``FILE.toml[#MODEL]`` argument with the file made absolute (worker processes and the
    build of a missing model read it from elsewhere)."""
    head, sep, tail = spec.partition("#")
    return str(Path(head).resolve()) + sep + tail


@main.group("lmi")
def lmi() -> None:
    """LMI designs (the baselines of the verification scenarios)."""


@lmi.command("pdc")
@click.option("--scenario", "scenario", metavar="NAME", required=True,
              help="the scenario whose local models to use (e.g. thesis-3.5)")
@click.option("--decay-rate", "decay_rate", type=FINITE, default=None,
              help="required decay rate a (V' <= -2 a V); default: the scenario's LMI case")
@click.option("--relaxation", type=click.Choice(["tanaka-wang", "tuan2001"]), default=None,
              help="LMI conditions (default: the scenario's)")
@click.option("--gain-bound", type=FINITE, default=None,
              help="||K_i||_2 bound (default: the scenario's)")
@click.option("--json", "as_json", is_flag=True, help="print the result as JSON on stdout")
def pdc_gains(scenario, decay_rate, relaxation, gain_bound, as_json) -> None:
    """PDC state-feedback gains from the Tanaka-Wang / Tuan et al. LMIs (u = -sum alpha_i K_i x).

    An infeasible problem or a solver failure is a reported result (status and message, also in
    the JSON) with exit code 1; a bad scenario or option is a one-line error.

    \b
    Examples:
      modelgen lmi pdc --scenario thesis-3.5
      modelgen lmi pdc --scenario thesis-3.5 --decay-rate 0.5 --json
    """
    from modelgen.controllers.scenario import load_scenario

    step = _lmi_step(load_scenario(scenario), scenario, decay_rate, relaxation, gain_bound)
    if as_json:
        _write_json(step.data, "-")
    else:
        console = Console()
        for line in step.describe():
            console.print(line)
    sys.exit(0 if step.feasible else 1)


def _lmi_step(sc, title: str, decay_rate, relaxation, gain_bound):
    """The LMI design step of the scenario's first case with LMI gains, asked of the kinds
    that have one (:meth:`~modelgen.controllers.base.Controller.lmi_step`; the kinds in name
    order, each kind's cases in file order)."""
    from modelgen.controllers.registry import case_kinds
    from modelgen.errors import ModelgenError

    kinds = [cls for cls in case_kinds().values() if cls.lmi_design]
    for cls in kinds:
        for spec in (c for c in sc.cases if c.kind == cls.kind):
            step = cls.lmi_step(sc, spec, title, decay_rate=decay_rate, relaxation=relaxation,
                                gain_bound=gain_bound)  # fmt: skip
            if step is not None:
                return step
    raise ModelgenError(
        f"{sc.path.name}: no [[case]] of kind "
        + " or ".join(repr(cls.kind) for cls in kinds)
        + " with gains = 'lmi'"
    )
