"""``modelgen pil``: a case's firmware on a simulated ATmega2560 in closed loop (docs/pil.md)."""

from __future__ import annotations

import contextlib
import shutil
import sys
import tempfile
from pathlib import Path

import click

from modelgen.cli.app import main, strict_json
from modelgen.errors import ModelgenError

#: --arch's choices: the issue's two (docs/pil.md, "Architectures").
ARCH_CHOICES = ("onboard", "split")


def write_firmware(scenario: str, case_name: str, arch: str, out: Path) -> Path:
    """Render and compile the case's firmware into ``out`` (swapped in whole); the ELF's path."""
    from modelgen.rig.pil import build_elf, pil_case, pil_missing

    case = pil_case(scenario, case_name, arch)
    why = pil_missing()
    if why is not None:
        raise ModelgenError(f"--firmware needs avr-gcc: {why}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=f".{out.name}.") as tmp:
        elf = build_elf(case, Path(tmp) / "fw")
        if out.exists():
            shutil.rmtree(out)
        (Path(tmp) / "fw").rename(out)
    return out / elf.name


def _sample_log(result) -> str:
    """The per-sample log as CSV: what the firmware did, sample by sample."""
    from modelgen.rig.pil import LOG_COLUMNS

    n_act = result.log.shape[1] - len(LOG_COLUMNS)
    head = ["k", *LOG_COLUMNS, *(f"pulse_{j}" for j in range(n_act))]
    lines = [",".join(head)]
    for k, row in enumerate(result.log):
        lines.append(",".join([str(k), *(f"{v:.17g}" for v in row)]))
    return "\n".join(lines) + "\n"


@main.command("pil")
@click.argument("scenario")
@click.option("--case", "case_name", required=True, help="the scenario case whose firmware runs")
@click.option(
    "--arch",
    type=click.Choice(ARCH_CHOICES),
    default="onboard",
    show_default=True,
    help="onboard: the MCU runs the case's step; split: the host does (the thesis')",
)
@click.option(
    "--seconds",
    type=click.FloatRange(min=0.0, min_open=True),
    default=None,
    help="simulated seconds (default: the scenario's horizon)",
)
@click.option(
    "--faults",
    "faults_spec",
    default=None,
    metavar="SPEC",
    help="drop=RATE,corrupt=RATE,stuck=SENSOR@T,dead=SENSOR@T,late=DELAY_S@T,"
    "brownout=T (docs/pil.md)",
)
@click.option(
    "--elf",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="run this firmware ELF instead of the one built from the case",
)
@click.option(
    "--json",
    "json_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="write the report (strict JSON) here",
)
@click.option(
    "--report",
    "report_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="write pil.json, samples.csv and the firmware's sources here",
)
@click.option(
    "--pty",
    is_flag=True,
    help="split: bridge the MCU's USART0 to a pseudo-terminal (its path printed first), in real "
    "time; the host is the program that opens it (modelgen rt)",
)
def pil(scenario, case_name, arch, seconds, faults_spec, elf, json_file, report_dir, pty):
    """Run SCENARIO's case --case as firmware on libsimavr's ATmega2560, in lockstep with the
    vehicle (the case's sampled-data experiment), and report cycles, deadline misses, frames,
    watchdog trips and the deviation from the host's own run.

    \b
    Examples:
      modelgen pil thesis-6.6 --case pd_2d --seconds 10
      modelgen pil thesis-6.6 --case pd_2d --faults drop=0.05,stuck=depth@20,brownout=40
    """
    from modelgen.rig.faults import parse_faults
    from modelgen.rig.pil import build_elf, check_elf, pil_case, pil_missing, run_pil

    faults = parse_faults(faults_spec)
    case = pil_case(scenario, case_name, arch)
    if pty and arch != "split":
        raise ModelgenError("--pty needs --arch split: onboard's host is the harness itself")
    if elf is not None:
        check_elf(elf)
    why = pil_missing()
    if why is not None:
        raise ModelgenError(f"modelgen pil needs the AVR tools: {why}")
    with tempfile.TemporaryDirectory(prefix="modelgen-pil-") as tmp:
        fw_dir = Path(tmp) / "firmware"
        built = build_elf(case, fw_dir)
        with _pty_link(pty) as (fd, ready):
            result = run_pil(case, elf or built, Path(tmp), seconds=seconds, faults=faults,
                             link_fd=fd, on_ready=ready)  # fmt: skip
        text = strict_json(result.report, indent=2) + "\n"
        if report_dir is not None:
            _write_report(report_dir, text, _sample_log(result), fw_dir)
    if json_file is not None:
        from modelgen.atomic import replace_text

        replace_text(json_file, text)
    r = result.report
    click.echo(
        f"{r['scenario']} {r['case']} {r['arch']}: {r['samples']} samples "
        f"({r['simulated_s']:g} s) in {r['wall_s']:.2f} s wall; cycles max "
        f"{r['cycles']['max']} of {r['period_cycles']} (load {r['cpu_load']:.3f}); "
        f"{r['deadline_misses']} deadline misses; frames applied "
        f"{r['frames']['applied']}/{r['frames']['sent']}, applied corrupt "
        f"{r['frames']['applied_corrupt']}; watchdog trips {r['watchdog_trips']}; "
        f"log {r['log_sha256'][:16]}"
    )


def _write_report(folder: Path, text: str, samples: str, fw_dir: Path) -> None:
    from modelgen.atomic import replace_text

    folder = Path(folder)
    (folder / "firmware").mkdir(parents=True, exist_ok=True)
    replace_text(folder / "pil.json", text)
    replace_text(folder / "samples.csv", samples)
    for f in sorted(fw_dir.glob("*.[ch]")):
        replace_text(folder / "firmware" / f.name, f.read_text())


@contextlib.contextmanager
def _pty_link(wanted: bool):
    """A pseudo-terminal in raw mode: its master's descriptor (non-blocking; -1 when not
    ``wanted``) and the call that prints its path (flushed) once the MCU is about to start;
    both ends closed at the end."""
    if not wanted:
        yield -1, None
        return
    import os
    import tty

    master, slave = os.openpty()
    try:
        tty.setraw(slave)
        os.set_blocking(master, False)
        path = os.ttyname(slave)

        def ready() -> None:
            click.echo(f"pty: {path}")
            sys.stdout.flush()

        yield master, ready
    finally:
        os.close(master)
        os.close(slave)


@main.command("rt")
@click.argument("scenario")
@click.option("--case", "case_name", required=True, help="the scenario case whose step runs")
@click.option("--port", required=True, help="the MCU's serial port (a device or a pseudo-terminal)")
@click.option(
    "--seconds",
    type=click.FloatRange(min=0.0, min_open=True),
    default=10.0,
    show_default=True,
    help="wall-clock seconds to serve",
)
@click.option(
    "--log",
    "log_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=Path("rt.parquet"),
    show_default=True,
    help="the per-frame log with its timing jitter (Parquet; .csv: CSV)",
)
@click.option(
    "--json",
    "json_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="write the summary (strict JSON) here",
)
def rt(scenario, case_name, port, seconds, log_file, json_file):
    """The split architecture's host side in real time: answer the MCU's sensor frames on
    --port with SCENARIO's case step (its generated C, a shared library) and log each frame's
    timing jitter (docs/pil.md).

    \b
    Examples:
      modelgen rt thesis-6.6 --case pd_2d --port /dev/ttyACM0 --seconds 60
      modelgen pil thesis-6.6 --case pd_2d --arch split --pty   # prints the port for rt
    """
    from modelgen.rig.pil import pil_case
    from modelgen.rig.rt import run_rt
    from modelgen.verify.sweep.campaign import write_columns

    case = pil_case(scenario, case_name, "split")
    with tempfile.TemporaryDirectory(prefix="modelgen-rt-") as tmp:
        result = run_rt(case, port, seconds, Path(tmp))
    r = result.report
    text = strict_json(r, indent=2) + "\n"
    meta = {"scenario": r["scenario"], "case": r["case"], "port": port, "summary": text}
    write_columns(result.log, meta, log_file, "csv" if log_file.suffix == ".csv" else "parquet")
    if json_file is not None:
        from modelgen.atomic import replace_text

        replace_text(json_file, text)
    j = r["jitter_s"]
    click.echo(
        f"{r['scenario']} {r['case']} split on {port}: {r['samples']} frames answered in "
        f"{r['periods']} periods ({r['periods_without_frame']} without a frame); jitter p99 "
        f"{_ms(j['p99'])}, max |{_ms(j['max_abs'])}|; reply latency p99 "
        f"{_ms(r['latency_s']['p99'])}; log {log_file}"
    )


def _ms(value: float | None) -> str:
    return "n/a" if value is None else f"{value * 1e3:.3f} ms"
