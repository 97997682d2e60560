"""CLI commands for the analysis layer: ``linearize`` and ``observability``."""

from __future__ import annotations

import click

from modelgen.cli.app import (
    FINITE,
    main,
    model_argument,
    params_options,
    progress,
    resolve_model,
    strict_json,
)
from modelgen.errors import ModelgenError

AT_HELP = "operating point as name=value,... (states, inputs, disturbances; others are 0)"


def _fmt_matrix(label: str, rows: list[list]) -> str:
    """``label =`` and the rows right-aligned to one column width (floats in %g)."""
    if not rows or not rows[0]:
        return f"{label} = [] (empty)"
    cells = [[f"{v:g}" if isinstance(v, float) else str(v) for v in r] for r in rows]
    width = max(len(c) for r in cells for c in r)
    body = "\n".join("  [" + ", ".join(c.rjust(width) for c in r) + "]" for r in cells)
    return f"{label} =\n{body}"


# The command functions carry a _command suffix so that they do not shadow the analysis functions
# of the same name they call.
@main.command("linearize")
@model_argument
@click.option("--at", "at", metavar="POINT", default=None, help=AT_HELP)
@params_options
@click.option("--json", "as_json", is_flag=True, help='print {"point", "A", "B", "E", "C"} as JSON')
def linearize_command(model, at, params, allow_unphysical, as_json) -> None:
    """Jacobians A, B, E (of the rhs) and C (of h) of MODEL at an operating point."""
    from modelgen.analysis.linearize import linearize, parse_assignments, resolve_parameter_values

    with progress(f"linearize {model}") as step:
        step("loading the model")
        m = resolve_model(model, allow_unphysical)
        point = parse_assignments(at)
        values = resolve_parameter_values(m, params, allow_unphysical)
        step("Jacobians")
        local = linearize(m, point, values)
    if not local.is_numeric:
        names = ", ".join(sorted(s.name for s in local.free_symbols))
        raise ModelgenError(
            f"model {m.name!r} has parameters without values ({names}): pass --params SET"
        )
    data = local.to_json()
    if as_json:
        click.echo(strict_json(data))
        return
    shown = ", ".join(f"{k}={v:g}" for k, v in data["point"].items())
    click.echo(f"{m.name} linearised at {shown}")
    for key in ("A", "B", "E", "C"):
        click.echo(_fmt_matrix(key, data[key]))


@main.command("observability")
@model_argument
@click.option("--order", type=int, default=None,
              help="highest Lie-derivative order K (rows h, L_f h, ..., L_f^K h); default n - 1")
@click.option("--at", "at", metavar="POINT", default=None,
              help=AT_HELP + "; without it the generic rank at random points")
@click.option("--tol", type=FINITE, default=None,
              help="singular-value threshold (default max(rows, cols) * eps * sigma_max)")
@click.option("--input-fields", is_flag=True,
              help="also differentiate along the input vector fields (columns of G)")
@params_options
@click.option("--json", "as_json", is_flag=True,
              help='print {"matrix", "rank", "n", "point", "singular_set"} as JSON')
def observability_command(
    model, order, at, tol, input_fields, params, allow_unphysical, as_json
) -> None:
    """Nonlinear (Hermann-Krener) observability matrix of MODEL, its rank and singular set."""
    from modelgen.analysis.linearize import parse_assignments, resolve_parameter_values
    from modelgen.analysis.observability import observability

    with progress(f"observability {model}") as step:
        step("loading the model")
        m = resolve_model(model, allow_unphysical)
        values = resolve_parameter_values(m, params, allow_unphysical)
        known = {k: v for k, v in values.items() if v is not None}
        point = parse_assignments(at) if at is not None else None
        step("Lie derivatives, singular set and rank")
        report = observability(m, order=order, at=point, parameters=known or None, tol=tol,
                               input_fields=input_fields)  # fmt: skip
    data = report.to_json()
    if as_json:
        click.echo(strict_json(data))
        return
    where = (
        "at " + ", ".join(f"{k}={v:g}" for k, v in data["point"].items())
        if data["point"] is not None
        else "generic (random points)"
    )
    click.echo(f"{m.name}: observability matrix of order {data['order']} ({where})")
    click.echo(_fmt_matrix("O", data["matrix"]))
    click.echo(f"rank {data['rank']} of n = {data['n']} (SVD tolerance {data['tol']:.3g})")
    sing = data["singular_set"]
    click.echo("rank drops on: " + ("; ".join(sing) if sing else "nowhere"))
