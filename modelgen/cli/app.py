"""The `modelgen` command group, shared options, and the one place errors become messages.

Every failure ends in one line on stderr and a non-zero exit, never a traceback:

- a user mistake (:class:`~modelgen.errors.ModelgenError`) is ``modelgen: error: ...``, exit 1;
- a bad command line (unknown option, a value of the wrong type) is one line, exit 2;
- a path the file system refuses (too long, permission denied) is one line, exit 1;
- anything else is an internal error: one line naming the exception and the hint to rerun with
  ``--debug`` (or ``MODELGEN_DEBUG=1``), which lets the traceback through; exit 70.
"""

from __future__ import annotations

import json
import math
import os
import sys
import warnings
from pathlib import Path

import click

from modelgen import __version__
from modelgen.cli.progress import quiet_option
from modelgen.errors import ModelgenError

#: Exit code of an internal error (BSD's EX_SOFTWARE).
INTERNAL_ERROR_EXIT = 70
_DEBUG = {"on": False}


def _debugging() -> bool:
    return _DEBUG["on"] or os.environ.get("MODELGEN_DEBUG", "") not in ("", "0")


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


class _Group(click.Group):
    """The top group: every error is one stderr line (see the module docstring); every command
    takes ``--quiet`` (as the group does)."""

    group_class = type  # a nested group (``lmi``) is one of these too

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.params.append(quiet_option())

    def add_command(self, cmd: click.Command, name: str | None = None) -> None:
        if not any(p.name == "quiet" for p in cmd.params):
            cmd.params.append(quiet_option())
        super().add_command(cmd, name)

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click.ClickException as err:
            ctx = getattr(err, "ctx", None)
            where = f" (see `{_command(ctx)} --help`)" if ctx is not None else ""
            click.echo(f"modelgen: error: {_one_line(err.format_message())}{where}", err=True)
            code = err.exit_code
        except click.Abort:
            click.echo("modelgen: aborted", err=True)
            code = 1
        if not standalone_mode:
            return code
        sys.exit(code if isinstance(code, int) else 0)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except ModelgenError as err:
            click.echo(f"modelgen: error: {_one_line(err)}", err=True)
            sys.exit(1)
        except (click.ClickException, click.Abort, click.exceptions.Exit):
            raise
        except OSError as err:  # the file system refused a path the user gave: not a bug
            click.echo(f"modelgen: error: {_os_error(err)}", err=True)
            sys.exit(1)
        except (KeyboardInterrupt, Exception) as err:
            _internal(err, _KNOWN_FAILURES.get(type(err)) or f"internal error: "
                      f"{type(err).__name__}: {err}")  # fmt: skip


#: Failures that are not bugs but limits of the machine: named plainly.
_KNOWN_FAILURES = {
    KeyboardInterrupt: "interrupted",
    MemoryError: "out of memory (see the work limits in docs/security.md)",
    RecursionError: "an expression is nested too deeply (see docs/security.md)",
}


def _os_error(err: OSError) -> str:
    name = str(err.filename or "")
    shown = name if len(name) <= 80 else name[:40] + "..." + name[-20:]
    return f"{shown!r}: {err.strerror or err}" if name else _one_line(err)


def _command(ctx: click.Context) -> str:
    """The command path as the user types it (``modelgen lmi pdc``), whatever the program name."""
    return " ".join(["modelgen", *ctx.command_path.split()[1:]])


def _internal(err: BaseException, message: str) -> None:
    if _debugging():
        raise err
    click.echo(f"modelgen: {_one_line(message)} (rerun with --debug for the traceback)", err=True)
    sys.exit(INTERNAL_ERROR_EXIT)


def _set_debug(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    _DEBUG["on"] = bool(value)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="modelgen")
@click.option("--debug", is_flag=True, expose_value=False, callback=_set_debug, is_eager=True,
              help="show the traceback of an internal error")  # fmt: skip
def main() -> None:
    """modelgen: from Fossen's AUV equations to verified C and numpy controller code."""
    warnings.showwarning = _one_line_warning


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    click.echo(f"modelgen: warning: {_one_line(message)}", err=True)


class FiniteFloat(click.ParamType):
    """A float option that refuses ``nan`` and ``inf`` (click's FLOAT accepts them)."""

    name = "number"

    def convert(self, value, param, ctx):
        try:
            out = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not math.isfinite(out):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return out


FINITE = FiniteFloat()


def strict_json(data: object, **kwargs) -> str:
    """``json.dumps`` with ``allow_nan=False``: a NaN or infinity in a result is a one-line error
    naming where it is, never the invalid JSON tokens ``NaN``/``Infinity``."""
    try:
        return json.dumps(data, allow_nan=False, **kwargs)
    except ValueError:
        where = _non_finite_path(data, "result") or "the result"
        raise ModelgenError(f"{where} is not a finite number (an overflow or a division by zero "
                            "at these values); no JSON written") from None  # fmt: skip


def _non_finite_path(data: object, path: str) -> str | None:
    if isinstance(data, float) and not math.isfinite(data):
        return f"{path} = {data}"
    items = data.items() if isinstance(data, dict) else enumerate(data) \
        if isinstance(data, list | tuple) else ()  # fmt: skip
    for key, value in items:
        found = _non_finite_path(value, f"{path}[{key!r}]" if isinstance(key, str)
                                 else f"{path}[{key}]")  # fmt: skip
        if found:
            return found
    return None


def format_matrix(label: str, rows: list[list]) -> str:
    """``label =`` and the rows right-aligned to one column width (floats in %g)."""
    if not rows or not rows[0]:
        return f"{label} = [] (empty)"
    cells = [[f"{v:g}" if isinstance(v, float) else str(v) for v in r] for r in rows]
    width = max(len(c) for r in cells for c in r)
    body = "\n".join("  [" + ", ".join(c.rjust(width) for c in r) + "]" for r in cells)
    return f"{label} =\n{body}"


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


def dask_options(workers_help: str, scheduler_help: str):
    """--workers, --scheduler and --connect-timeout: where a command's Dask tasks run (modelgen
    sweep's chunks, modelgen tune's candidates); the helps say what runs there."""

    def decorate(fn):
        fn = click.option(
            "--connect-timeout",
            "connect_timeout",
            type=FINITE,
            default=10.0,
            show_default=True,
            help="seconds to wait for --scheduler",
        )(fn)
        fn = click.option("--scheduler", metavar="ADDRESS", default=None, help=scheduler_help)(fn)
        return click.option("--workers", type=int, default=None, help=workers_help)(fn)

    return decorate


def current_option(fn):
    """--current SPEED,DIR: a current of SPEED m/s toward DIR degrees (needs a model in one)."""
    from modelgen.model.current import parse_current

    def parse(ctx, param, value):
        return None if value is None else parse_current(value)

    return click.option(
        "--current",
        "current",
        metavar="SPEED,DIR",
        default=None,
        callback=parse,
        help="an ocean current of SPEED m/s flowing toward DIR degrees (NED azimuth), for a "
        "model in a current (docs/vehicle.md, 'Currents'); default: the parameter set's",
    )(fn)


def apply_current_option(model, values: dict, current: tuple[float, float] | None) -> dict:
    """The parameter values with --current's V_c and beta_c, if given."""
    if current is None:
        return values
    from modelgen.model.current import apply_current

    return apply_current(values, model.parameters, current, f"--current: model {model.name!r}")


def current_report(model, values: dict) -> dict | None:
    """The current a run used, for its JSON: speed (m/s), direction (deg), vertical angle."""
    if values.get("V_c") is None:
        return None
    import math

    out = {"speed": values["V_c"], "direction_deg": math.degrees(values["beta_c"])}
    if "alpha_c" in values:
        out["vertical_deg"] = math.degrees(values["alpha_c"])
    return out


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except (OSError, ValueError):  # a name the OS refuses (too long, a NUL byte)
        return False


def _toml_path(name: str) -> Path | None:
    """The file a ``.toml`` argument names (``FILE.toml#MODEL`` picks a vehicle file's model)."""
    head = name.split("#", 1)[0]
    return Path(head) if head.endswith(".toml") else None


def parse_jobs(value: str) -> int:
    """--jobs: a positive number of worker processes, or 'auto' (one per core)."""
    from modelgen.parallel import cpu_jobs

    if value == "auto":
        return cpu_jobs()
    try:
        n = int(value)
    except ValueError:
        n = 0
    if n < 1:
        raise click.UsageError(f"--jobs must be a positive integer or 'auto', got {value!r}")
    return n


def require_spec_files(names, what: str = "spec file") -> None:
    """Refuse a ``.toml`` argument that is not a readable file, before any work is done."""
    for name in names:
        path = _toml_path(name)
        if path is not None and not _is_file(path):
            raise ModelgenError(f"{what} {str(path)!r} does not exist or is not a file")


def require_folder(path: Path, option: str) -> None:
    """Refuse a folder argument that names a file or a device (a missing one is the command's
    to report)."""
    if path.exists() and not path.is_dir():
        raise ModelgenError(f"{option} {str(path)!r} exists and is not a folder")


def require_writable(option: str, path: str | Path | None) -> None:
    """Refuse an output file that cannot be written (a folder, or in a folder that does not
    exist), before any work is done; None and ``-`` (stdout) pass."""
    if path is None or str(path) == "-":
        return
    path = Path(path)
    if path.is_dir():
        raise ModelgenError(f"{option} {str(path)!r} is a folder")
    if not path.parent.is_dir():
        raise ModelgenError(f"{option} {str(path)!r}: folder {str(path.parent)!r} does not exist")


def resolve_model(name_or_spec: str, allow_unphysical: bool = False):
    """Load a catalog model, a spec file or a vehicle file (``FILE.toml#MODEL`` picks one of its
    models), with a clear error for a missing file."""
    from modelgen.model.catalog import load_model, model_file

    path = model_file(name_or_spec)
    if path is not None and not _is_file(path):
        raise ModelgenError(f"spec file {str(path)!r} does not exist")
    return load_model(name_or_spec, allow_unphysical)
