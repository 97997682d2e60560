"""The `modelgen` command group, shared options, and the one place user errors become messages."""

from __future__ import annotations

import sys
import warnings

import click

from modelgen import __version__
from modelgen.errors import ModelgenError


class _Group(click.Group):
    """A click group that prints a ModelgenError as one line on stderr and exits 1."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except ModelgenError as err:
            click.echo(f"modelgen: error: {err}", err=True)
            sys.exit(1)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="modelgen")
def main() -> None:
    """modelgen: from Fossen's AUV equations to verified C and numpy controller code."""
    warnings.showwarning = _one_line_warning


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    click.echo(f"modelgen: warning: {message}", err=True)


MODEL_HELP = (
    "a catalog model name (see `modelgen list`), a user spec file ending in .toml, or a vehicle "
    "file (FILE.toml#MODEL picks one of its models)"
)


def model_argument(fn):
    """The MODEL positional argument: a catalog name or a path to a TOML spec."""
    return click.argument("model", metavar="MODEL")(fn)


def params_options(fn):
    """--params SET and --allow-unphysical, shared by every command that needs values."""
    fn = click.option(
        "--allow-unphysical",
        is_flag=True,
        help="accept a user parameter set that fails the physical sanity checks",
    )(fn)
    return click.option(
        "--params",
        "params",
        metavar="SET",
        default=None,
        help="parameter set name (e.g. thesis-5.7) or a TOML file; default: the model's own",
    )(fn)


def resolve_model(name_or_spec: str, allow_unphysical: bool = False):
    """Load a catalog model, a spec file or a vehicle file (``FILE.toml#MODEL`` picks one of its
    models), with a clear error for a missing file."""
    from modelgen.model.catalog import load_model, model_file

    path = model_file(name_or_spec)
    if path is not None and not path.is_file():
        raise ModelgenError(f"spec file {str(path)!r} does not exist")
    return load_model(name_or_spec, allow_unphysical)
