"""CLI command `modelgen tune`: CMA-ES over a case's fields on its compiled loop (modelgen.tune)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from modelgen.cli.app import (
    dask_options,
    main,
    require_folder,
    require_spec_files,
    require_writable,
)
from modelgen.cli.progress import progress

_VARY_HELP = "as in modelgen sweep: the robust set's uncertainty; repeatable"


def _parsed(parse, values):
    """Parse option values; a malformed one is a usage error (exit 2)."""
    from modelgen.errors import ModelgenError

    try:
        return parse(values)
    except ModelgenError as err:
        raise click.UsageError(str(err)) from None


@main.command("tune")
@click.argument("scenario")
@click.option("--case", "case", required=True, metavar="NAME", help="the [[case]] to tune")
@click.option(
    "--range",
    "ranges",
    multiple=True,
    required=True,
    metavar="FIELD=LO:HI[,log]",
    help="a decision variable: a numeric case field, a vector or matrix entry by "
    "0-based index (lambda[0], W0[0,0]); repeatable",
)
@click.option(
    "--objective",
    required=True,
    metavar="EXPR",
    help="a weighted sum of run metrics (iae + 0.01*control_energy)",
)
@click.option(
    "--constraint",
    "constraints",
    multiple=True,
    metavar="EXPR<=VALUE",
    help="a bound on the robust quantile of an expression; repeatable",
)
@click.option(
    "--robust",
    default=None,
    metavar="samples=N,quantile=Q",
    help="judge each candidate by the Q-quantile over N closed loops (default: one nominal loop)",
)
@click.option("--vary", multiple=True, metavar="NAME=SPREAD", help=_VARY_HELP)
@click.option("--vary-x0", "vary_x0", multiple=True, metavar="STATE=SPREAD", help=_VARY_HELP)
@click.option(
    "--vary-disturbance", "vary_disturbance", multiple=True, metavar="KNOB=SPREAD", help=_VARY_HELP
)
@click.option(
    "--budget",
    type=int,
    default=200,
    show_default=True,
    help="candidates evaluated (each costs the robust samples' closed loops)",
)
@click.option("--seed", type=int, default=0, show_default=True, help="run seed (>= 0)")
@dask_options(
    "worker processes of the local Dask cluster (default: the cores); 0 runs "
    "in this process without Dask",
    "evaluate on an existing Dask cluster (tcp://host:8786)",
)
@click.option(
    "--json",
    "json_file",
    metavar="FILE",
    default=None,
    help="write the result JSON to FILE ('-' for stdout)",
)
@click.option(
    "--report",
    "report_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="write convergence and trajectory plots and tune.md here",
)
@click.option(
    "--write-scenario",
    "scenario_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="write the scenario with a case <case>_tuned to FILE",
)
@click.option(
    "--store",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path(".modelgen-tune"),
    show_default=True,
    help="folder of the run's checkpoint; the same run again resumes from it",
)
@click.option(
    "--plugin",
    "plugins",
    multiple=True,
    metavar="FILE.py",
    help="load a plug-in file defining case kinds; repeatable",
)
def tune(
    scenario,
    case,
    ranges,
    objective,
    constraints,
    robust,
    vary,
    vary_x0,
    vary_disturbance,
    budget,
    seed,
    workers,
    scheduler,
    connect_timeout,
    json_file,
    report_dir,
    scenario_file,
    store,
    plugins,
) -> None:
    """Tune a case's numeric fields by CMA-ES against its closed loops' metrics.

    Each candidate is the case with the --range entries replaced, designed again, and run on
    the sweep's compiled C loop for the --robust samples (plant, initial state, disturbance
    and instrument noise drawn as modelgen sweep draws them); it is judged by the quantile of
    its objective, under its constraints. A generation's candidates run as Dask tasks. The
    best point and the case's own values are judged again on a held-out set of samples whose
    seeds the training never saw. A checkpoint after every generation lets the same command
    resume an interrupted run.

    \b
    Examples:
      modelgen tune thesis-6.6 --case pd_2d --range kp_x=0.01:5,log --range kd_x=0.01:5,log \\
          --range kp_z=0.01:10,log --range kd_z=0.01:5,log \\
          --objective "rms_error_x + rms_error_z" --robust samples=64,quantile=0.9 \\
          --vary-x0 x=+-0.1 --budget 240 --json tune.json --report tune/
    """
    from modelgen.tune.problem import (
        TuneSpec,
        parse_constraint,
        parse_expression,
        parse_range,
        parse_robust,
    )

    require_spec_files([scenario], "scenario file")
    ranges_ = _parsed(lambda v: tuple(parse_range(r) for r in v), ranges)
    objective_ = _parsed(parse_expression, objective)
    constraints_ = _parsed(lambda v: tuple(parse_constraint(c) for c in v), constraints)
    samples, quantile = _parsed(parse_robust, robust)
    if budget < 1:
        raise click.UsageError(f"--budget must be >= 1, got {budget}")
    if seed < 0:
        raise click.UsageError(f"--seed must be >= 0, got {seed}")
    if workers is not None and workers < 0:
        raise click.UsageError(f"--workers must be >= 0, got {workers}")
    if workers == 0 and scheduler is not None:
        raise click.UsageError(
            "--workers 0 runs without Dask: it cannot be combined with --scheduler"
        )
    if not 0 < connect_timeout <= 600:
        raise click.UsageError(f"--connect-timeout must be in (0, 600] s, got {connect_timeout}")
    if scenario.endswith(".toml"):  # workers read it too
        scenario = str(Path(scenario).resolve())
    spec = TuneSpec(
        scenario,
        case,
        ranges_,
        objective_,
        constraints_,
        samples,
        quantile,
        tuple(vary),
        tuple(vary_x0),
        tuple(vary_disturbance),
        seed,
        budget,
        tuple(str(Path(f).resolve()) for f in plugins),
    )
    _run(spec, workers, scheduler, connect_timeout, json_file, report_dir, scenario_file, store)


def _check_outputs(spec, json_file, report_dir, scenario_file, store) -> None:
    """Refuse unwritable outputs before anything runs."""
    from modelgen.errors import ModelgenError
    from modelgen.tune.evaluate import context
    from modelgen.tune.report import check_scenario_target

    for option, path in (("--json", json_file), ("--write-scenario", scenario_file)):
        require_writable(option, path)
    if report_dir is not None and report_dir.exists() and not report_dir.is_dir():
        raise ModelgenError(f"--report {str(report_dir)!r} is a file")
    if scenario_file is not None:
        check_scenario_target(scenario_file, context(spec).campaign.scenario, spec.case)
    require_folder(store, "--store")


def _run(spec, workers, scheduler, timeout, json_file, report_dir, scenario_file, store) -> None:
    from modelgen.cli.app import strict_json
    from modelgen.tune.evaluate import RULES as EVAL_RULES
    from modelgen.tune.optimise import RULES, prepare, run_tune, summary
    from modelgen.verify.sweep.campaign import dask_client

    with progress("tune") as bar:
        bar.step("checking the case and running its own values")
        prepared = prepare(spec)  # every bad input fails here, before anything is written
        _check_outputs(spec, json_file, report_dir, scenario_file, store)

        def generations(done: int, total: int) -> None:
            bar.step("generations")
            bar.count(done, total)

        if workers == 0:
            result = run_tune(spec, store=store, progress=generations, prepared=prepared)
        else:
            with dask_client(scheduler, workers, timeout) as client:
                result = run_tune(
                    spec, client=client, store=store, progress=generations, prepared=prepared
                )
        out = summary(result)
        if report_dir is not None:
            bar.step("report")
            from modelgen.tune.report import write_report

            write_report(result, report_dir)
    for rule in (*EVAL_RULES, *RULES):
        click.echo(f"modelgen: tune: rule: {rule}", err=True)
    if result.resumed_from:
        click.echo(
            f"modelgen: tune: resumed after generation {result.resumed_from} from {store}", err=True
        )
    for note in result.notes:
        click.echo(f"modelgen: tune: {note}", err=True)
    if scenario_file is not None:
        from modelgen.atomic import replace_text
        from modelgen.tune.report import scenario_text

        replace_text(scenario_file, scenario_text(result, scenario_file))
    text = strict_json(out, indent=2) + "\n"
    if json_file == "-":
        click.echo(text, nl=False)
    elif json_file:
        from modelgen.atomic import replace_text

        replace_text(json_file, text)
    b, i = out["best"], out["initial"]
    click.echo(
        f"modelgen tune: {out['scenario']}/{out['case']}: {out['evaluations']} candidates, "
        f"{out['runs']} closed loops in {out['wall_s']:.1f} s; held-out objective "
        f"{b['heldout']['objective']} (own values: {i['heldout']['objective']}); "
        f"{out['verdict']}",
        err=True,
    )
    sys.exit(0)
