"""CLI commands for the model layer: list and show."""

from __future__ import annotations

import re

import click
import sympy as sp

from modelgen.cli.app import main, params_options, resolve_model, strict_json
from modelgen.cli.progress import progress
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
@click.option(
    "--matrices",
    is_flag=True,
    help="print Fossen's M, C(nu), D(nu), g(eta), J(eta) and the allocation T instead",
)
@click.option("--at", "at", metavar="POINT", default=None,
              help="with --matrices: evaluate them at positions and velocities name=value,... "
              "(others 0) with the parameter values")  # fmt: skip
def show(model, spec, params, allow_unphysical, fmt, as_json, matrices, at) -> None:
    """Show a model's symbols, parameter values and equations (or, with --matrices, the
    matrices of Fossen's equations it is derived from).

    MODEL is a catalog name (see `modelgen list`), a spec file ending in .toml or a vehicle
    file (FILE.toml#MODEL); --spec FILE names a spec explicitly.
    """
    from modelgen.model.params import parameters_for

    if (model is None) == (spec is None):
        raise ModelgenError("give exactly one of MODEL or --spec FILE")
    target = spec if spec is not None else model
    if spec is not None and not str(spec).endswith(".toml"):
        raise ModelgenError(f"spec file {spec!r} must end in .toml")
    fmt = "json" if as_json else fmt
    if at is not None and not matrices:
        raise ModelgenError("--at evaluates the matrices: give --matrices too")
    with progress("show") as step:
        step(f"deriving {target}")
        if matrices:
            text = _matrices_output(target, params, allow_unphysical, at, fmt)
        else:
            m = resolve_model(target, allow_unphysical)
            values = parameters_for(m, params, allow_unphysical)
            step(f"printing the equations ({fmt})")
            text = _equations(m, values, fmt)
    click.echo(text)  # after the progress is closed: stdout carries only the result


def _equations(model: Model, values: dict[str, float | None], fmt: str) -> str:
    """`show`'s output in ``fmt`` (json, latex or text)."""
    if fmt == "json":
        return strict_json(model_json(model, values), indent=2)
    return _latex(model, values) if fmt == "latex" else _text(model, values)


def _matrices_output(target: str, params, allow_unphysical: bool, at, fmt: str) -> str:
    """`show --matrices`: the matrices of ``target``, symbolic, or numeric with ``at``."""
    from modelgen.analysis.linearize import parse_assignments
    from modelgen.cli.app import require_spec_files
    from modelgen.model.catalog import model_matrices
    from modelgen.model.params import load_parameter_set

    require_spec_files([target])
    fm = model_matrices(target, allow_unphysical)
    point = None
    if at is not None:
        point = parse_assignments(at)
        fm.check_point(point)  # before a parameter set is read (and warns)
        source = params if params is not None else fm.parameter_set
        values = {} if source is None else load_parameter_set(source, allow_unphysical).values
        fm = fm.at(point, values)
        fm.numeric()  # the error naming parameters without values, before anything is printed
        point = {n: point.get(n, 0.0) for n in (*fm.positions, *fm.velocities)}
    if fmt == "json":
        return strict_json(_matrices_json(fm, point), indent=2)
    if fmt == "latex":
        return _matrices_latex(fm)
    return _matrices_text(fm, point)


def _entries(mat: sp.MatrixBase, numeric: bool) -> list[list]:
    return [[float(mat[i, j]) if numeric else sp.sstr(mat[i, j]) for j in range(mat.cols)]
            for i in range(mat.rows)]  # fmt: skip


def _matrices_json(fm, point: dict[str, float] | None) -> dict:
    """``{"name", "velocities", "positions", "inputs", "assumptions", "point", "matrices"}``:
    each matrix a list of rows, SymPy strings or (with a point) numbers."""
    from modelgen.model.matrices import MATRICES

    return {
        "name": fm.model,
        "velocities": list(fm.velocities),
        "positions": list(fm.positions),
        "inputs": list(fm.inputs),
        "assumptions": list(fm.assumptions),
        "frame": fm.frame,
        "point": point,
        "matrices": {k: _entries(fm.get(k), point is not None) for k, _ in MATRICES},
    }


def _matrices_head(fm) -> list[str]:
    return [
        f"{fm.model}: Fossen's matrices, M nu_dot + C(nu) nu + D(nu) nu + g(eta) = T u + tau_E",
        f"  DOFs (rows): {', '.join(fm.velocities)}; positions: {', '.join(fm.positions)}; "
        f"inputs (columns of T): {', '.join(fm.inputs) or '-'}",
        f"  reduced by: {'; '.join(fm.assumptions) or 'nothing (all six DOFs)'}",
        f"  frame: {fm.frame}: {_FRAMES[fm.frame]}",
    ]


#: How each frame's model uses the matrices (which of them its equations hold).
_FRAMES = {
    "position-velocity": "states [eta, nu], eta_dot = J(eta) nu; all six matrices are in it",
    "body": "states nu only: M, C, D, g and T are in it, J(eta) is not",
    "earth": "states eta and eta_dot: nu = J^-1 eta_dot, eta_ddot = J nu_dot + J_dot nu",
}


def _matrices_text(fm, point: dict[str, float] | None) -> str:
    from modelgen.cli.app import format_matrix
    from modelgen.model.matrices import MATRICES

    lines = _matrices_head(fm)
    if point is not None:
        lines.append("  at " + ", ".join(f"{k}={v:g}" for k, v in point.items()))
    for key, what in MATRICES:
        mat = fm.get(key)
        label = f"{key}: {what}" + (" (zero)" if mat.is_zero_matrix else "")
        lines.append(format_matrix(label, _entries(mat, point is not None)))
    return "\n".join(lines)


def _matrices_latex(fm) -> str:
    from modelgen.codegen.templating import escape_latex as esc
    from modelgen.model.matrices import MATRICES

    names = {s: latex_name(s.name) for s in fm.symbols.values()}
    lines = [f"% {line.strip()}" for line in map(esc, _matrices_head(fm))]
    for key, what in MATRICES:
        body = sp.latex(fm.get(key), symbol_names=names, mat_delim="[")
        lines.append(f"% {esc(what)}\n{key} = {body}")
    return "\n".join(lines)
