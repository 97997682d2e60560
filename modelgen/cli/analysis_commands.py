"""CLI commands for the analysis layer: ``linearize`` and ``observability``."""

from __future__ import annotations

from typing import TYPE_CHECKING

import click

from modelgen.cli.app import (
    FINITE,
    apply_current_option,
    current_option,
    current_report,
    format_matrix,
    main,
    model_argument,
    params_options,
    resolve_model,
    strict_json,
)
from modelgen.cli.progress import progress
from modelgen.errors import ModelgenError

if TYPE_CHECKING:
    from modelgen.analysis.modes import ModalAnalysis

AT_HELP = "operating point as name=value,... (states, inputs, disturbances; others are 0)"


# The command functions carry a _command suffix so that they do not shadow the analysis functions
# of the same name they call.
@main.command("linearize")
@model_argument
@click.option("--at", "at", metavar="POINT", default=None, help=AT_HELP)
@params_options
@current_option
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["text", "json", "python-control"]),
    default=None,
    help="text (default); json; python-control: the Python that builds the control.StateSpace",
)
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help='the same as --format json: {"point", "A", "B", "E", "C", "modes", "stable", "stability"}',
)
def linearize_command(model, at, params, allow_unphysical, current, fmt, as_json) -> None:
    """Jacobians A, B, E (of the rhs) and C (of h) of MODEL at an operating point, and the modes
    of A: eigenvalues, damping ratio, natural frequency, time constant, dominant states, and
    the stability verdict (docs/analysis.md, "Modes"). ``--format python-control`` prints the
    Python that builds it as a python-control StateSpace (``pip install 'modelgen[control]'``)."""
    from modelgen.analysis.linearize import linearize, parse_assignments, resolve_parameter_values
    from modelgen.analysis.modes import modes

    if as_json and fmt not in (None, "json"):
        raise ModelgenError(f"--json and --format {fmt} contradict each other: give one")
    fmt = "json" if as_json else (fmt or "text")
    with progress(f"linearize {model}") as step:
        step("loading the model")
        m = resolve_model(model, allow_unphysical)
        point = parse_assignments(at)
        values = apply_current_option(
            m, resolve_parameter_values(m, params, allow_unphysical), current
        )
        step("Jacobians")
        local = linearize(m, point, values)
    if not local.is_numeric:
        names = ", ".join(sorted(s.name for s in local.free_symbols))
        raise ModelgenError(
            f"model {m.name!r} has parameters without values ({names}): pass --params SET"
        )
    data = local.to_json()
    strict_json(data)  # a non-finite Jacobian entry is an error naming it, before the modes
    if fmt == "python-control":
        from modelgen.analysis.control_interop import statespace_source

        shown = ",".join(f"{k}={v!r}" for k, v in data["point"].items())
        click.echo(statespace_source(local, f"modelgen linearize {model} at {shown}"))
        return
    analysis = modes(local.numeric()["A"], [s.name for s in m.states])
    data.update(analysis.to_json())
    if (used := current_report(m, values)) is not None:
        data["current"] = used
    if fmt == "json":
        click.echo(strict_json(data))
        return
    shown = ", ".join(f"{k}={v:g}" for k, v in data["point"].items())
    click.echo(f"{m.name} linearised at {shown}")
    for key in ("A", "B", "E", "C"):
        click.echo(format_matrix(key, data[key]))
    click.echo(_fmt_modes(analysis))


def _fmt_modes(analysis: ModalAnalysis) -> str:
    """The modes as a table and the verdict, one line each (``-`` for an undefined value)."""

    def num(value: float | None) -> str:
        return "-" if value is None else f"{value:.4g}"

    def eig(lam: complex) -> str:
        return f"{lam.real:.4g}" if lam.imag == 0 else f"{lam.real:.4g} +/- {lam.imag:.4g}j"

    rows = [("eigenvalue", "damping", "wn [rad/s]", "tau [s]", "dominant states")]
    rows += [
        (eig(md.eigenvalue), num(md.damping_ratio), num(md.natural_frequency),
         num(md.time_constant), ", ".join(md.dominant_states))
        for md in analysis.modes
    ]  # fmt: skip
    widths = [max(len(r[k]) for r in rows) for k in range(4)]
    lines = ["modes of A (tau = -1/Re, damping = -Re/|lambda|; slowest first):"]
    lines += ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=False)) + "  " + r[4]
              for r in rows]  # fmt: skip
    on_axis = sum(md.eigenvalue.real == 0 for md in analysis.modes)
    verdict = {
        "stable": "stable: every mode decays",
        "unstable": "unstable: "
        + f"{sum(md.eigenvalue.real > 0 for md in analysis.modes)} mode(s) grow",
        "marginal": f"marginal: {on_axis} mode(s) on the imaginary axis, none growing "
        "(the linearisation does not decide)",
    }[analysis.stability]
    return "\n".join([*(line.rstrip() for line in lines), verdict])


@main.command("observability")
@model_argument
@click.option(
    "--order",
    type=int,
    default=None,
    help="highest Lie-derivative order K (rows h, L_f h, ..., L_f^K h); default n - 1",
)
@click.option(
    "--at",
    "at",
    metavar="POINT",
    default=None,
    help=AT_HELP + "; without it the generic rank at random points",
)
@click.option(
    "--tol",
    type=FINITE,
    default=None,
    help="singular-value threshold (default max(rows, cols) * eps * sigma_max)",
)
@click.option(
    "--input-fields",
    is_flag=True,
    help="also differentiate along the input vector fields (columns of G)",
)
@params_options
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help='print {"matrix", "rank", "n", "point", "singular_set"} as JSON',
)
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
    click.echo(format_matrix("O", data["matrix"]))
    click.echo(f"rank {data['rank']} of n = {data['n']} (SVD tolerance {data['tol']:.3g})")
    sing = data["singular_set"]
    click.echo("rank drops on: " + ("; ".join(sing) if sing else "nowhere"))
