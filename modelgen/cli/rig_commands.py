"""``modelgen pil``: a case's firmware on a simulated ATmega2560 in closed loop (docs/pil.md)."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import click

from modelgen.cli.app import main, strict_json
from modelgen.errors import ModelgenError

#: --arch's choices: the issue's two; `split` is named, and refused until it is built.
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
    help="onboard: the MCU runs the case's step; split: the host does (not built)",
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
def pil(scenario, case_name, arch, seconds, faults_spec, elf, json_file, report_dir):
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
    if arch == "split":
        raise ModelgenError(
            "--arch split is not built yet: the host side (modelgen rt) is missing (docs/pil.md)"
        )
    case = pil_case(scenario, case_name, arch)
    if elf is not None:
        check_elf(elf)
    why = pil_missing()
    if why is not None:
        raise ModelgenError(f"modelgen pil needs the AVR tools: {why}")
    with tempfile.TemporaryDirectory(prefix="modelgen-pil-") as tmp:
        fw_dir = Path(tmp) / "firmware"
        built = build_elf(case, fw_dir)
        result = run_pil(case, elf or built, Path(tmp), seconds=seconds, faults=faults)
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
