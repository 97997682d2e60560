"""CLI command `modelgen simulate`: a model's open loop on its generated code, plotted."""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path

import click

from modelgen.cli.app import (
    FINITE,
    apply_current_option,
    current_option,
    current_report,
    main,
    model_argument,
    params_options,
    require_spec_files,
    require_writable,
    resolve_model,
    strict_json,
)
from modelgen.cli.progress import progress
from modelgen.codegen.integrators import INTEGRATORS
from modelgen.errors import ModelgenError

#: The plot formats (matplotlib's, by the file's extension).
PLOT_SUFFIXES = (".png", ".svg")
#: The table formats by the file's extension (``--format`` overrides).
TABLE_SUFFIXES = {".csv": "csv", ".parquet": "parquet", ".pq": "parquet"}


def _assignments(items: Sequence[str], option: str, form: str) -> dict[str, str]:
    """``NAME=TEXT`` items as a dict; a malformed or repeated one is a one-line error."""
    out: dict[str, str] = {}
    for item in items:
        name, eq, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not eq or not name or not text:
            raise ModelgenError(f"{option}: expected {form}, got {item!r}")
        if name in out:
            raise ModelgenError(f"{option}: {name!r} is given twice")
        out[name] = text
    return out


def _table_format(path: Path | None, fmt: str | None) -> str | None:
    """The table's format: ``--format``, else the file's extension."""
    if path is None:
        return None
    if fmt is not None:
        return fmt
    if path.suffix.lower() not in TABLE_SUFFIXES:
        raise ModelgenError(f"--table {str(path)!r}: the extension says neither CSV nor Parquet "
                            f"({', '.join(TABLE_SUFFIXES)}): give --format")  # fmt: skip
    return TABLE_SUFFIXES[path.suffix.lower()]


def _check_outputs(plot: Path | None, table: Path | None, json_file: str | None) -> None:
    """Refuse an output that cannot be written, before anything runs."""
    if plot is not None and plot.suffix.lower() not in PLOT_SUFFIXES:
        raise ModelgenError(f"--plot {str(plot)!r}: give a {' or '.join(PLOT_SUFFIXES)} file")
    for option, path in (("--plot", plot), ("--table", table), ("--json", json_file)):
        require_writable(option, path)


def _backend(choice: str) -> str | None:
    """The C compiler to run on, or None for numpy (``auto``: C when a compiler is found)."""
    from modelgen.verify.sweep.batch import DRIVER_COMPILERS, find_driver_compiler

    if choice == "numpy":
        return None
    cc = find_driver_compiler()
    if cc is None and choice == "c":
        raise ModelgenError(f"--backend c: no C compiler ({', '.join(DRIVER_COMPILERS)}) found")
    return cc


@main.command("simulate")
@model_argument
@click.option(
    "--input",
    "inputs",
    multiple=True,
    metavar="NAME=EXPR",
    help="an input as a number or a function of t in the spec grammar "
    "(X=10, N='0.5*sin(t)'); repeatable; inputs not given are 0",
)
@click.option(
    "--x0",
    "x0",
    multiple=True,
    metavar="NAME=VALUE",
    help="an initial state (a number or a constant such as pi/4); repeatable; "
    "states not given start at 0",
)
@params_options
@current_option
@click.option("--seconds", type=FINITE, default=10.0, show_default=True, help="the simulated time")
@click.option(
    "--dt",
    type=FINITE,
    default=0.02,
    show_default=True,
    help="the sample interval (and the step of the fixed-step integrators)",
)
@click.option(
    "--integrator",
    type=click.Choice([*INTEGRATORS, "dopri5"]),
    default="rk4",
    show_default=True,
    help="fixed-step explicit Euler, Heun, classic RK4, or the adaptive "
    "Dormand-Prince 5(4) (rtol 1e-6, atol 1e-9) sampled every --dt",
)
@click.option(
    "--backend",
    type=click.Choice(["auto", "c", "numpy"]),
    default="auto",
    show_default=True,
    help="the loop's generated C driver, its numpy module, or C when a compiler is "
    "found (numpy otherwise)",
)
@click.option(
    "--plot",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="write the states against time and the path to FILE.png or FILE.svg",
)
@click.option(
    "--table",
    "table_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="write the samples (t, states, inputs) to FILE",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["parquet", "csv"]),
    default=None,
    help="format of --table (default: by its extension, .csv or .parquet)",
)
@click.option(
    "--json",
    "json_file",
    metavar="FILE",
    default=None,
    help="write the summary JSON to FILE ('-' for stdout)",
)
def simulate(model, inputs, x0, params, allow_unphysical, current, seconds, dt, integrator,
             backend, plot, table_file, fmt, json_file) -> None:  # fmt: skip
    """Simulate MODEL open loop: u(t) given, from x0, on the generated C (or numpy).

    The model's loop is wired as a closed loop without a controller (u = the --input
    functions of t), rendered as the closed loop is, and run in its C driver, or on its numpy
    module when no C compiler is found. The summary (--json) holds the final state, each
    state's extremes and whether the state left its envelope: the [ranges] the model's file
    declares (see docs/vehicle.md). Exits 1 when the run stopped early (a non-finite state).

    \b
    Examples:
      modelgen simulate examples/remus100.toml --input X=10 --x0 u=1 --seconds 20 \\
          --plot remus.png --table remus.parquet --json -
      modelgen simulate auv_earth_4dof --params thesis-5.7 --input X=1 --input "N=0.1*sin(0.5*t)" \\
          --integrator dopri5 --json summary.json
    """
    from modelgen.analysis.linearize import resolve_parameter_values
    from modelgen.codegen.loop import open_loop as ol

    require_spec_files([model])
    table_format = _table_format(table_file, fmt)
    _check_outputs(plot, table_file, json_file)
    t0 = time.perf_counter()
    with progress("simulate") as step:
        step(f"loading {model}")
        m = resolve_model(model, allow_unphysical)
        signal = _prefixed(
            "--input", lambda: ol.input_signal(m, _assignments(inputs, "--input", "NAME=EXPR"))
        )
        start = _prefixed(
            "--x0", lambda: ol.initial_state(m, _assignments(x0, "--x0", "NAME=VALUE"))
        )
        t_out = ol.time_grid(seconds, dt)
        _prefixed("--input", lambda: ol.check_finite(m, signal, t_out))
        values = resolve_parameter_values(m, params, allow_unphysical)
        values = apply_current_option(m, values, current)
        p = _parameter_vector(m, values)
        compiler = _backend(backend)
        step("wiring and rendering the open loop")
        loop = ol.build_open_loop(m, signal)
        if compiler is not None:
            step(f"compiling and running the loop's C driver ({compiler})")
            run = ol.run_c(loop, p, start, t_out, integrator, compiler)
        else:
            step("running the loop's numpy module")
            run = ol.run_numpy(loop, p, start, t_out, integrator)
    if compiler is None and backend == "auto":
        run.backend = "numpy (no C compiler found)"
    out = _summary(m, run, signal, start, integrator, dt, seconds, time.perf_counter() - t0)
    if (used := current_report(m, values)) is not None:
        out["current"] = used
    _write_outputs(m, run, out, plot, table_file, table_format, json_file)
    _report(m, run, out)
    sys.exit(0 if run.status == "ok" else 1)


def _prefixed(option: str, fn):
    """``fn()``, its ModelgenError prefixed with the option it is about."""
    try:
        return fn()
    except ModelgenError as err:
        text = str(err)
        raise ModelgenError(text if text.startswith(option) else f"{option} {text}") from None


def _parameter_vector(model, values: dict):
    """The model's parameter vector in order; a parameter without a value is an error."""
    import numpy as np

    missing = [k for k, v in values.items() if v is None]
    if missing:
        raise ModelgenError(f"model {model.name!r} has parameters without values "
                            f"({', '.join(missing)}): pass --params SET")  # fmt: skip
    return np.array([values[s.name] for s in model.parameters], dtype=float)


def _summary(model, run, signal, x0, integrator: str, dt: float, seconds: float,
             elapsed: float) -> dict:  # fmt: skip
    """The summary JSON (:func:`~modelgen.codegen.loop.open_loop.summary` and the run's
    settings)."""
    from modelgen.codegen.loop import open_loop as ol

    out = {
        "model": model.name,
        "backend": run.backend,
        "integrator": integrator,
        "dt": dt,
        "seconds": seconds,
        "samples": int(len(run.t)),
        "status": run.status,
        "t_end": run.t_end,
        "stopped_by": run.what or None,
        "inputs": {s.name: str(e) for s, e in zip(model.inputs, signal.exprs, strict=True)},
        "x0": {s.name: float(v) for s, v in zip(model.states, x0, strict=True)},
        "path": _path_kind(model),
        "stats": run.stats,
        "elapsed_s": elapsed,
    }
    if integrator == "dopri5":
        out["tolerances"] = {"rtol": ol.DOPRI5_RTOL, "atol": ol.DOPRI5_ATOL}
    return {**out, **ol.summary(model, run)}


def _write_outputs(model, run, out: dict, plot, table_file, table_format, json_file) -> None:
    if table_file is not None:
        from modelgen.verify.sweep.campaign import write_columns

        cols = {"t": run.t.tolist()}
        cols.update({s.name: run.x[:, k].tolist() for k, s in enumerate(model.states)})
        cols.update({s.name: run.u[:, j].tolist() for j, s in enumerate(model.inputs)})
        meta = {k: strict_json(out[k]) for k in ("model", "backend", "integrator", "inputs",
                                                 "x0", "status")}  # fmt: skip
        write_columns(cols, meta, table_file, table_format)
    if plot is not None:
        _plot(model, run, plot)
    if json_file is not None:
        text = strict_json(out, indent=2) + "\n"
        if json_file == "-":
            click.echo(text, nl=False)
        else:
            from modelgen.atomic import replace_text

            replace_text(json_file, text)


def _report(model, run, out: dict) -> None:
    env = out["envelope"]
    left = sorted(n for n, s in env["states"].items() if s["left"])
    click.echo(f"modelgen simulate: {model.name}: {out['samples']} samples to t = "
               f"{run.t_end:g} s, {out['integrator']} on {run.backend} "
               f"({out['elapsed_s']:.1f} s); envelope: "
               + (f"left ({', '.join(left)})" if left else "kept")
               + (f"; no range declared for {len(env['unbounded'])} state(s)"
                  if env["unbounded"] else ""), err=True)  # fmt: skip
    if run.status != "ok":
        click.echo(f"modelgen: simulate: the run stopped at t = {run.t_end:g} s: {run.status}"
                   + (f" ({run.what})" if run.what else ""), err=True)  # fmt: skip


#: The position states a path is drawn from, by kind (the names of the catalog and vehicle
#: files' earth-frame states; z points down).
_PATHS = (("3-D", ("x", "y", "z")), ("planar x-y", ("x", "y")), ("planar x-z", ("x", "z")))


def _path_kind(model) -> str | None:
    """Which path the plot draws: 3-D, planar (x-y or x-z) or none (no position states)."""
    names = {s.name for s in model.states}
    return next((kind for kind, axes in _PATHS if set(axes) <= names), None)


def _plot(model, run, path: Path) -> None:
    """States against time (one panel each) and the path, saved whole (PNG or SVG)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from modelgen.atomic import replace_bytes

    names = [s.name for s in model.states]
    kind = _path_kind(model)
    cols = 3
    rows = -(-len(names) // cols)
    fig = plt.figure(figsize=(4 * cols + (5 if kind else 0), 2.2 * rows + 0.6))
    grid = fig.add_gridspec(rows, cols + (2 if kind else 0))
    units = dict(model.units)
    for k, name in enumerate(names):
        ax = fig.add_subplot(grid[k // cols, k % cols])
        ax.plot(run.t, run.x[:, k], lw=1.2)
        unit = units.get(name, "")
        ax.set_title(f"{name}" + (f" [{unit}]" if unit else ""), fontsize=9)
        ax.grid(alpha=0.3)
        if k // cols == rows - 1 or k + cols >= len(names):
            ax.set_xlabel("t [s]", fontsize=8)
    if kind:
        _draw_path(fig, grid[:, cols:], kind, names, run.x)
    fig.suptitle(f"{model.name}: open loop, {run.backend}", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lower()[1:], dpi=110)
    plt.close(fig)
    replace_bytes(path, buf.getvalue())


def _draw_path(fig, cell, kind: str, names: list[str], x) -> None:
    """The path in earth coordinates: 3-D (z down), north-east (x north up, y east right) or
    x-z (z down)."""
    col = {n: x[:, names.index(n)] for n in ("x", "y", "z") if n in names}
    if kind == "3-D":
        ax = fig.add_subplot(cell, projection="3d")
        ax.plot(col["y"], col["x"], col["z"], lw=1.2)
        ax.plot([col["y"][0]], [col["x"][0]], [col["z"][0]], "o", ms=4)
        ax.set_xlabel("y (east) [m]")
        ax.set_ylabel("x (north) [m]")
        ax.set_zlabel("z (down) [m]")
        ax.invert_zaxis()
        ax.set_box_aspect(None, zoom=0.85)  # room for the z label
    else:
        ax = fig.add_subplot(cell)
        h, v = (col["y"], col["x"]) if kind == "planar x-y" else (col["x"], col["z"])
        ax.plot(h, v, lw=1.2)
        ax.plot([h[0]], [v[0]], "o", ms=4)
        if kind == "planar x-y":
            ax.set_xlabel("y (east) [m]")
            ax.set_ylabel("x (north) [m]")
        else:
            ax.set_xlabel("x [m]")
            ax.set_ylabel("z (down) [m]")
            ax.invert_yaxis()
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    ax.set_title(f"path ({kind})", fontsize=9)
