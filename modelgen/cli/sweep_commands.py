"""CLI command `modelgen sweep`: Monte-Carlo closed-loop campaigns (modelgen.verify.sweep)."""

from __future__ import annotations

import sys
from pathlib import Path

import click
from rich.console import Console

from modelgen.cli.app import (
    dask_options,
    main,
    require_folder,
    require_spec_files,
    require_writable,
    strict_json,
)
from modelgen.cli.progress import progress
from modelgen.verify.sweep.campaign import BACKENDS as SWEEP_BACKENDS


@main.command("sweep")
@click.argument("scenario")
@click.option("--case", "case", required=True, metavar="NAME", help="the [[case]] to sweep")
@click.option(
    "--samples", type=int, required=True, help="number of samples (1 .. 100000; more with --force)"
)
@click.option(
    "--vary",
    multiple=True,
    metavar="NAME=SPREAD",
    help="vary a plant parameter: NAME=+-20%, NAME=+-0.5, NAME=uniform(a,b) or "
    "NAME=normal(mu,sigma); repeatable",
)
@click.option(
    "--vary-x0",
    "vary_x0",
    multiple=True,
    metavar="STATE=SPREAD",
    help="vary a plant initial state, same spreads; repeatable",
)
@click.option(
    "--vary-current",
    "vary_current",
    multiple=True,
    metavar="speed=SPREAD|direction=SPREAD",
    help="vary the plant's ocean current ([environment] current): its speed in m/s or its "
    "direction in degrees, same spreads (--vary on V_c, beta_c); repeatable",
)
@click.option(
    "--vary-disturbance",
    "vary_disturbance",
    multiple=True,
    metavar="KNOB=SPREAD",
    help="vary the scenario's disturbance: amplitude=SPREAD scales it, phase=SPREAD shifts it "
    "in time by that many seconds",
)
@click.option("--seed", type=int, default=0, show_default=True, help="campaign seed")
@click.option(
    "--json",
    "json_file",
    metavar="FILE",
    default=None,
    help="write the summary JSON to FILE ('-' for stdout)",
)
@click.option(
    "--table",
    "table_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="write the per-sample table to FILE",
)
@click.option(
    "--report",
    "report_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="write envelope, histogram, sensitivity and failure-map plots and sweep.md here",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["parquet", "csv"]),
    default="parquet",
    show_default=True,
    help="format of --table",
)
@click.option(
    "--chunk", type=int, default=None, help="samples per chunk (one Dask task; default 250)"
)
@dask_options(
    "worker processes of the local Dask cluster (default: this machine's "
    "cores); 0 runs the chunks in this process without Dask",
    "run the chunks on an existing Dask cluster (tcp://host:8786)",
)
@click.option(
    "--store",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path(".modelgen-sweep"),
    show_default=True,
    help="folder of finished chunks; a rerun of the same campaign skips them",
)
@click.option(
    "--backend",
    type=click.Choice(list(SWEEP_BACKENDS)),
    default="auto",
    show_default=True,
    help="the case's generated loop on its compiled C driver, on its numpy module "
    "(vectorised), or C when a compiler is found (numpy otherwise)",
)
@click.option(
    "--plugin",
    "plugins",
    multiple=True,
    metavar="FILE.py",
    help="load a plug-in file defining case kinds (as modelgen verify --plugin); repeatable",
)
@click.option("--force", is_flag=True, help="allow more than 100000 samples")
def sweep(
    scenario,
    case,
    samples,
    vary,
    vary_x0,
    vary_current,
    vary_disturbance,
    seed,
    json_file,
    table_file,
    report_dir,
    fmt,
    chunk,
    workers,
    scheduler,
    connect_timeout,
    store,
    backend,
    plugins,
    force,
) -> None:
    """Monte-Carlo closed loops of one scenario case on the generated code.

    Each sample is the case's generated sampled-data closed loop (the controller's blocks
    stepped every rk4_dt with the build's tableau, plant and reference by one RK4 step with u
    held), its plant parameters, initial state and disturbance drawn from the spreads given; on
    the loop's compiled C driver, or its numpy module without a compiler. Samples with an
    unphysical parameter set are skipped and counted by reason. A scenario with an
    [experiment] section is refused (its cases need the experiment loop).

    \b
    Examples:
      modelgen sweep thesis-3.5 --case rde_stable --samples 2000 --vary-x0 p=+-0.5 \\
          --json sweep.json
      modelgen sweep thesis-appD-corrected --case backstepping_true_velocity --samples 500 \\
          --vary X_udot=+-20% --vary-x0 x=+-1 \\
          --table samples.parquet --scheduler tcp://cluster:8786
    """
    from modelgen.errors import ModelgenError
    from modelgen.verify.report import json_safe
    from modelgen.verify.sweep.campaign import (
        DEFAULT_CHUNK,
        RULES,
        SweepSpec,
        choose_backend,
        dask_client,
        run_campaign,
        summary,
        write_table,
    )
    from modelgen.verify.sweep.sampling import current_variations

    require_spec_files([scenario], "scenario file")
    if not 0 < connect_timeout <= 600:
        raise ModelgenError(f"--connect-timeout must be in (0, 600] s, got {connect_timeout}")
    if workers is not None and workers < 0:
        raise ModelgenError(f"--workers must be >= 0, got {workers}")
    if workers == 0 and scheduler is not None:
        raise ModelgenError("--workers 0 runs without Dask: it cannot be combined with --scheduler")
    if scenario.endswith(".toml"):  # workers (other processes, other machines) read it too
        scenario = str(Path(scenario).resolve())
    spec = SweepSpec(
        scenario,
        case,
        samples,
        seed,
        (*vary, *current_variations(tuple(vary_current))),
        tuple(vary_x0),
        chunk if chunk is not None else DEFAULT_CHUNK,
        force,
        backend,
        tuple(vary_disturbance),
        tuple(str(Path(f).resolve()) for f in plugins),
    )
    spec, chosen = choose_backend(spec)  # bad input fails before a cluster starts
    for option, path in (("--table", table_file), ("--json", json_file)):
        require_writable(option, path)
    if report_dir is not None and report_dir.exists() and not report_dir.is_dir():
        raise ModelgenError(f"--report {str(report_dir)!r} is a file")
    require_folder(store, "--store")  # before the samples run, not when the first is stored
    console = Console(stderr=True)
    with progress("sweep") as bar:
        bar.step("preparing the loop")

        def samples(done: int, total: int) -> None:
            bar.step("samples")
            bar.count(done, total)

        if workers == 0:
            result = run_campaign(spec, store=store, progress=samples)
        else:
            with dask_client(scheduler, workers, connect_timeout) as client:
                result = run_campaign(spec, client=client, store=store, progress=samples)
    out = summary(result)
    click.echo(f"modelgen: sweep: loop: {out['loop']}; backend: {chosen}", err=True)
    for rule in RULES:  # after the run: a campaign that cannot start prints its error only
        click.echo(f"modelgen: sweep: rule: {rule}", err=True)
    if out["chunks_retried"]:
        click.echo(
            f"modelgen: sweep: {out['chunks_retried']} chunk(s) retried ({out['retries']} extra "
            "attempt(s): a worker died or a task raised)",
            err=True,
        )
    if result.chunks_loaded:  # a rerun: what it took from the store, and what it computed
        click.echo(
            f"modelgen: sweep: {result.chunks_loaded} chunk(s) loaded from {store}, "
            f"{result.chunks_run} run",
            err=True,
        )
    if table_file is not None:
        write_table(result, table_file, fmt)
    if report_dir is not None:
        from modelgen.verify.sweep.report import write_report

        write_report(result, report_dir)
    text = strict_json(json_safe(out), indent=2) + "\n"
    if json_file == "-":
        click.echo(text, nl=False)
    elif json_file:
        from modelgen.atomic import replace_text

        replace_text(json_file, text)  # a run killed while writing leaves the previous file
    skipped = sum(out["skipped"].values())
    console.print(
        f"modelgen sweep: {out['scenario']}/{out['case']}: {out['completed']} of "
        f"{out['samples']} samples simulated ({skipped} skipped) in "
        f"{out['seconds']:.1f} s; status: {out['riccati']}"
    )
    sys.exit(0)
