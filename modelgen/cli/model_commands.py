"""CLI commands for the model layer: list and show."""

from __future__ import annotations

import re

import click
import sympy as sp

from modelgen.cli.app import main, params_options, resolve_model, strict_json
from modelgen.errors import ModelgenError
from modelgen.model.model import Model


@main.command("list")
@click.option("--json", "as_json", is_flag=True, help="print details as one JSON array")
def list_models(as_json: bool) -> None:
    """List the catalog's models, one name per line."""
    from modelgen.model.catalog import get_model, model_names

    if not as_json:
        for name in model_names():
            click.echo(name)
        return
    rows = []
    for name in model_names():
        m = get_model(name)
        rows.append(
            {
                "name": m.name,
                "description": m.description,
                "reference": m.reference,
                "states": [s.name for s in m.states],
                "inputs": [s.name for s in m.inputs],
                "disturbances": [s.name for s in m.disturbances],
                "outputs": list(m.outputs),
                "parameters": [s.name for s in m.parameters],
                "default_parameter_set": m.default_parameter_set,
            }
        )
    click.echo(strict_json(rows, indent=2))


_GREEK = {"phi", "theta", "psi", "xi", "tau", "eta", "nu", "alpha", "beta", "zeta"}


def latex_name(name: str) -> str:
    """A symbol name in the field's notation: X_udot -> X_{\\dot{u}}, psidot -> \\dot{\\psi}."""

    def base(word: str) -> str:
        return f"\\{word}" if word in _GREEK else word

    if m := re.fullmatch(r"([A-Z])_([a-z])dot", name):
        return f"{m[1]}_{{\\dot{{{m[2]}}}}}"
    if m := re.fullmatch(r"([a-z]+)dot", name):
        return f"\\dot{{{base(m[1])}}}"
    if m := re.fullmatch(r"tau_E(\d)", name):
        return f"\\tau_{{E_{m[1]}}}"
    if m := re.fullmatch(r"([A-Za-z]+)_([A-Za-z0-9]+)", name):
        return f"{base(m[1])}_{{{base(m[2])}}}"
    if m := re.fullmatch(r"([A-Za-z])([a-z]{1,2})", name) and name not in _GREEK:
        if name in {"xg", "yg", "zg", "xb", "yb", "zb", "Ix", "Iy", "Iz"} or re.fullmatch(
            r"I[xyz]{2}", name
        ):
            return f"{name[0]}_{{{name[1:]}}}"
    return base(name)


def _latex(model: Model, values: dict[str, float | None]) -> str:
    from modelgen.codegen.templating import escape_latex as esc  # free text: escaped, one line

    names = {s: latex_name(s.name) for s in model.symbols_by_name.values()}
    head = f"% {esc(model.name)}: {esc(model.description)} ({esc(model.reference)})"
    lines = [head, "\\begin{aligned}"]
    for state, expr in zip(model.states, model.rhs, strict=True):
        lhs = f"\\frac{{d}}{{dt}} {names[state]}"
        lines.append(f"  {lhs} &= {sp.latex(expr, symbol_names=names)} \\\\")
    for out, expr in zip(model.outputs, model.h, strict=True):
        lines.append(f"  {latex_name(out)} &= {sp.latex(expr, symbol_names=names)} \\\\")
    lines.append("\\end{aligned}")
    if inertia_about(model):
        lines.append(f"% inertia: {esc(INERTIA_NOTE)}")
    if values:
        lines.append("% parameters:")
        units = model.unit_map
        for name, value in values.items():
            shown = "symbolic" if value is None else f"{value:g}"
            unit = esc(units.get(name, ""))
            lines.append(f"%   ${latex_name(name)}$ = {shown} {unit}".rstrip())
    return "\n".join(lines)


_INERTIA = ("Ix", "Iy", "Iz", "Ixy", "Ixz", "Iyz")
#: Which inertia `show` prints: Fossen's I_o, the one M_RB holds (modelgen/model/fossen.py).
INERTIA_NOTE = (
    "Ix, Iy, Iz, Ixy, Ixz, Iyz are about the body origin (I_o, the tensor in M_RB); a vehicle "
    'file\'s inertia given about = "cg" is moved there by I_o = I_g - m S(r_G)^2'
)


def inertia_about(model: Model) -> str | None:
    """``"origin"`` when the model has inertia parameters (always I_o, about the body origin),
    else None."""
    return "origin" if any(s.name in _INERTIA for s in model.parameters) else None


def _text(model: Model, values: dict[str, float | None]) -> str:
    units = model.unit_map

    def listing(symbols) -> str:
        return ", ".join(
            f"{s.name} [{units[s.name]}]" if s.name in units else s.name for s in symbols
        )

    lines = [f"{model.name}: {model.description}", f"  reference:    {model.reference or '-'}"]
    lines += [
        f"  states:       {listing(model.states)}",
        f"  inputs:       {listing(model.inputs) or '-'}",
        f"  disturbances: {listing(model.disturbances) or '-'}",
        f"  outputs:      {', '.join(model.outputs)}",
        "  parameters:   "
        + (
            ", ".join(
                f"{k} = {'?' if v is None else f'{v:g}'}" + (f" {units[k]}" if k in units else "")
                for k, v in values.items()
            )
            or "-"
        ),
    ]
    if inertia_about(model):
        lines.append(f"  inertia:      {INERTIA_NOTE}")
    lines.append("  equations:")
    for state, expr in zip(model.states, model.rhs, strict=True):
        lines.append(f"    d/dt {state.name} = {expr}")
    for out, expr in zip(model.outputs, model.h, strict=True):
        lines.append(f"    {out} = {expr}")
    return "\n".join(lines)


def model_json(model: Model, values: dict[str, float | None]) -> dict:
    """The `show --json` contract: one object with ordered names, values and SymPy strings."""
    return {
        "name": model.name,
        "states": [s.name for s in model.states],
        "inputs": [s.name for s in model.inputs],
        "disturbances": [s.name for s in model.disturbances],
        "outputs": list(model.outputs),
        "parameters": values,
        "rhs": [sp.sstr(e) for e in model.rhs],
        "output_map": [sp.sstr(e) for e in model.h],
        "inertia_about": inertia_about(model),
    }


@main.command()
@click.argument("model", metavar="MODEL", required=False)
@click.option("--spec", "spec", metavar="FILE", default=None, help="a user model spec (TOML)")
@params_options
@click.option(
    "--format", "fmt", type=click.Choice(["text", "latex", "json"]), default="text",
    show_default=True, help="output format",
)  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="shorthand for --format json")
def show(model, spec, params, allow_unphysical, fmt, as_json) -> None:
    """Show a model's symbols, parameter values and equations.

    MODEL is a catalog name (see `modelgen list`) or a spec file ending in .toml; --spec FILE
    names a spec explicitly.
    """
    from modelgen.model.params import parameters_for

    if (model is None) == (spec is None):
        raise ModelgenError("give exactly one of MODEL or --spec FILE")
    target = spec if spec is not None else model
    if spec is not None and not str(spec).endswith(".toml"):
        raise ModelgenError(f"spec file {spec!r} must end in .toml")
    m = resolve_model(target, allow_unphysical)
    values = parameters_for(m, params, allow_unphysical)
    fmt = "json" if as_json else fmt
    if fmt == "json":
        click.echo(strict_json(model_json(m, values), indent=2))
    elif fmt == "latex":
        click.echo(_latex(m, values))
    else:
        click.echo(_text(m, values))
