"""modelgen pil: thesis-6.6 pd_2d as firmware on the simulated ATmega2560, 10 s with and
without faults (the JSON contract of issue 29, the frame rules, the watchdog)."""

from __future__ import annotations

import csv
import json
import shutil

import pytest
from click.testing import CliRunner

from modelgen.cli.app import main

pytestmark = pytest.mark.skipif(
    not all(shutil.which(t) for t in ("avr-gcc", "avr-nm", "pkg-config", "simavr")),
    reason="needs gcc-avr, simavr, libsimavr-dev (.ci/run installs them)",
)

KEYS = {
    "scenario",
    "case",
    "arch",
    "samples",
    "simulated_s",
    "wall_s",
    "period_cycles",
    "cycles",
    "cpu_load",
    "deadline_misses",
    "frames",
    "telemetry_frames",
    "watchdog_trips",
    "deviation",
    "log_sha256",
    "faults",
}
FRAME_KEYS = {"sent", "received", "crc_errors", "dropped", "stale", "applied", "applied_corrupt"}
FAULTS = "drop=0.05,corrupt=0.01,stuck=depth@6,late=0.1@8,brownout=4"
WATCHDOG = 5  # thesis-6.6's [experiment] watchdog_samples
STOP = 1500  # the neutral pulse


def _pil(tmp_path, name, *args):
    out = tmp_path / f"{name}.json"
    report = tmp_path / name
    result = CliRunner().invoke(
        main,
        [
            "pil",
            "thesis-6.6",
            "--case",
            "pd_2d",
            "--seconds",
            "10",
            "--json",
            str(out),
            "--report",
            str(report),
            *args,
        ],
    )
    assert result.exit_code == 0, result.output
    with open(report / "samples.csv") as f:
        rows = list(csv.DictReader(f))
    return json.loads(out.read_text()), rows, result.output


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pil")
    return {
        name: _pil(tmp, name, *args)
        for name, args in (
            ("clean", ()),
            ("again", ()),
            ("faults", ("--faults", FAULTS)),
            ("drop", ("--faults", "drop=0.05")),
            ("split", ("--arch", "split")),
            ("split_faults", ("--arch", "split", "--faults", FAULTS)),
        )
    }


def test_the_report_has_the_contract_keys_and_is_strict_json(runs):
    report, _, output = runs["clean"]
    assert KEYS <= set(report)
    assert FRAME_KEYS <= set(report["frames"]) and FRAME_KEYS <= set(report["telemetry_frames"])
    assert report["samples"] == 501 and report["period_cycles"] == 320_000
    assert "Loaded" not in output  # simavr's own messages stay out of the output


def test_the_onboard_run_fits_its_period_and_matches_the_host_run(runs):
    report, _, _ = runs["clean"]
    assert report["deadline_misses"] == 0 and 0 < report["cpu_load"] < 1
    assert report["cycles"]["max"] <= report["deadline_cycles"]
    f = report["frames"]
    assert f["applied"] == f["sent"] == 501 and f["crc_errors"] == f["applied_corrupt"] == 0
    # the same integer pulses as the host's float run give the same plant (docs/pil.md)
    assert report["pulse_mismatches"] == 0
    assert set(report["deviation"].values()) == {0.0}


def test_the_split_run_fits_its_period_and_matches_the_host_run(runs):
    # the host computes the same float step on the readings the MCU forwards: the same pulses
    report, rows, _ = runs["split"]
    assert KEYS <= set(report) and report["arch"] == "split"
    assert report["deadline_misses"] == 0 and report["cycles"]["max"] <= report["deadline_cycles"]
    f, tel = report["frames"], report["telemetry_frames"]
    assert tel["applied"] == tel["sent"] and f["applied"] == f["sent"] == tel["applied"]
    assert f["applied_corrupt"] == tel["applied_corrupt"] == 0
    assert report["pulse_mismatches"] == 0 and set(report["deviation"].values()) == {0.0}
    assert all(float(r["missed"]) == 0 for r in rows)


def test_split_under_faults_applies_no_corrupt_command_and_the_watchdog_holds(runs):
    report, rows, _ = runs["split_faults"]
    assert report["brownouts"] == 1
    for key in ("frames", "telemetry_frames"):
        assert report[key]["applied_corrupt"] == 0, key
        assert report[key]["crc_errors"] > 0, key
    tripped = [r for r in rows if float(r["missed"]) >= WATCHDOG]
    assert tripped and report["watchdog_trips"] > 0
    for r in tripped:
        assert {float(r[f"pulse_{j}"]) for j in range(3)} <= {STOP, -1.0}, r["k"]


def _first_line(proc, timeout: float) -> str:
    """The process's first stdout line, or a failure after ``timeout`` s (never a hang)."""
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    if not sel.select(timeout):
        proc.kill()
        pytest.fail(f"no line from {proc.args} in {timeout} s")
    return proc.stdout.readline().decode()


def test_rt_runs_the_split_loop_with_the_simulated_mcu_on_a_pseudo_terminal(tmp_path):
    import subprocess
    import sys

    import pyarrow.parquet as pq

    mcu = subprocess.Popen(
        [sys.executable, "-m", "modelgen", "pil", "thesis-6.6", "--case", "pd_2d", "--arch",
         "split", "--pty", "--seconds", "10", "--json", str(tmp_path / "mcu.json")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        line = _first_line(mcu, 60.0)
        assert line.startswith("pty: "), line
        port = line.split()[1]
        log = tmp_path / "rt.parquet"
        args = ["rt", "thesis-6.6", "--case", "pd_2d", "--port", port, "--seconds", "2"]
        result = CliRunner().invoke(
            main, [*args, "--log", str(log), "--json", str(tmp_path / "rt.json")]
        )
        assert result.exit_code == 0, result.output
        _, err = mcu.communicate(timeout=60)
    finally:
        mcu.kill()
    assert mcu.returncode == 0, err.decode()
    rt = json.loads((tmp_path / "rt.json").read_text())
    sim = json.loads((tmp_path / "mcu.json").read_text())
    # 2 s at 50 Hz: the host answered most of the MCU's frames, every one intact
    tel = rt["telemetry_frames"]
    assert rt["samples"] >= 50 and tel["crc_errors"] == tel["length_errors"] == 0
    assert rt["commands_sent"] == tel["applied"] == rt["samples"]
    assert rt["jitter_s"]["max_abs"] is not None and rt["latency_s"]["p99"] < 0.02
    # the MCU applied commands, none of them broken
    f = sim["frames"]
    assert f["applied"] > 0 and f["crc_errors"] == f["length_errors"] == 0
    table = pq.read_table(log)
    assert table.num_rows == rt["samples"] and "jitter_s" in table.column_names


def test_rt_on_a_port_that_does_not_exist_is_one_line(tmp_path):
    port = str(tmp_path / "ttyNONE")
    result = CliRunner().invoke(main, ["rt", "thesis-6.6", "--case", "pd_2d", "--port", port])
    assert result.exit_code != 0 and "cannot open it" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not (tmp_path / "rt.parquet").exists()


def test_two_runs_give_the_same_log(runs):
    assert runs["clean"][0]["log_sha256"] == runs["again"][0]["log_sha256"]


def test_under_faults_no_corrupt_frame_is_applied_and_the_watchdog_holds(runs):
    report, rows, _ = runs["faults"]
    assert report["faults"]["spec"] == FAULTS and report["brownouts"] == 1
    for key in ("frames", "telemetry_frames"):
        f = report[key]
        assert f["applied_corrupt"] == 0, key
        assert f["crc_errors"] > 0 and f["applied"] < f["sent"], key
    assert report["watchdog_trips"] > 0
    # a sample N or more samples after the last valid frame has every thruster neutral
    tripped = [r for r in rows if float(r["missed"]) >= WATCHDOG]
    assert tripped
    for r in tripped:
        assert {float(r[f"pulse_{j}"]) for j in range(3)} <= {STOP, -1.0}, r["k"]


@pytest.mark.parametrize(
    "args, words",
    [
        (["--faults", "drop=2"], "at most 1"),
        (["--pty"], "needs --arch split"),
    ],
)
def test_bad_input_is_one_line(args, words):
    result = CliRunner().invoke(main, ["pil", "thesis-6.6", "--case", "pd_2d", *args])
    assert result.exit_code != 0 and words in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_a_case_without_a_sample_period_is_one_line():
    result = CliRunner().invoke(main, ["pil", "thesis-3.5", "--case", "rde_stable"])
    assert result.exit_code != 0 and "no sample period" in result.output


def _elf(tmp_path, mcu, body):
    import subprocess

    src = tmp_path / f"{mcu}.c"
    src.write_text(
        "#include <avr/interrupt.h>\n#include <avr/sleep.h>\n"
        f"volatile unsigned char pil_record[64];\nint main(void) {{ {body} }}\n"
    )
    elf = tmp_path / f"{mcu}.elf"
    subprocess.run(["avr-gcc", "-Os", f"-mmcu={mcu}", str(src), "-o", str(elf)], check=True)
    return elf


def test_an_elf_for_another_mcu_is_one_line(tmp_path):
    elf = _elf(tmp_path, "atmega328p", "return 0;")
    result = CliRunner().invoke(main, ["pil", "thesis-6.6", "--case", "pd_2d", "--elf", str(elf)])
    assert result.exit_code != 0 and "another machine" in result.output


def test_a_firmware_that_stops_is_reported_with_its_cycle_and_pc(tmp_path):
    # sleeping with interrupts off: the core never wakes (simavr ends the run)
    elf = _elf(tmp_path, "atmega2560", "cli(); sleep_enable(); sleep_cpu(); return 0;")
    result = CliRunner().invoke(
        main, ["pil", "thesis-6.6", "--case", "pd_2d", "--seconds", "1", "--elf", str(elf)]
    )
    assert result.exit_code != 0
    assert "stopped (crashed) at cycle" in result.output and "PC 0x" in result.output


def test_build_firmware_writes_the_sources_and_an_atmega2560_elf(tmp_path):
    from modelgen.rig.pil import check_elf, pil_case, render_firmware

    out = tmp_path / "fw"
    args = ["build", "--target", "atmega2560", "--firmware", "thesis-6.6", "--case", "pd_2d"]
    result = CliRunner().invoke(main, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    case = pil_case("thesis-6.6", "pd_2d")
    for name, text in render_firmware(case).items():
        assert (out / name).read_text() == text, name
    check_elf(out / f"{case.name}.elf")
    wrong = CliRunner().invoke(main, ["build", "--firmware", "thesis-6.6", "--case", "pd_2d"])
    assert wrong.exit_code != 0 and "--target atmega2560" in wrong.output


def test_byte_loss_costs_frames_and_neutral_samples_as_docs_pil_derives(runs):
    # docs/pil.md, section 5: a 30-byte frame survives with q = (1 - p)^30; the watchdog holds
    # the thrusters neutral with probability (1 - q)^N
    report, rows, _ = runs["drop"]
    q = (1 - 0.05) ** 30
    f = report["frames"]
    assert f["applied_corrupt"] == 0
    assert abs(f["applied"] / f["sent"] - q) < 0.05
    neutral = sum(float(r["missed"]) >= WATCHDOG for r in rows) / len(rows)
    assert abs(neutral - (1 - q) ** WATCHDOG) < 0.1


def _command(seq: int, pulses: tuple[int, ...]) -> bytes:
    """A command frame built here from docs/pil.md (CRC-16/CCITT-FALSE is crc_hqx from 0xFFFF)."""
    import binascii
    import struct

    body = struct.pack("<BH", 2 * len(pulses) + 1, seq) + struct.pack(
        f"<{len(pulses)}HB", *pulses, 0
    )
    body += struct.pack("<H", binascii.crc_hqx(body, 0xFFFF))
    out = bytearray([0x7E])
    for b in body:
        out += bytes([0x7D, b ^ 0x20]) if b in (0x7E, 0x7D) else bytes([b])
    return bytes(out)


def test_split_firmware_keeps_a_hosts_pulses_within_the_curves_range(tmp_path):
    # a host of our own on the pseudo-terminal asks for 0 us and 5000 us: valid frames, bad values
    import os
    import subprocess
    import sys
    import time

    report = tmp_path / "rep"
    mcu = subprocess.Popen(
        [sys.executable, "-m", "modelgen", "pil", "thesis-6.6", "--case", "pd_2d", "--arch",
         "split", "--pty", "--seconds", "3", "--report", str(report)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        port = _first_line(mcu, 60.0).split()[1]
        fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            for seq in range(1, 101):  # 2 s at 50 Hz
                os.write(fd, _command(seq, (0, 5000, 1500)))
                time.sleep(0.02)
        finally:
            os.close(fd)
        _, err = mcu.communicate(timeout=60)
    finally:
        mcu.kill()
    assert mcu.returncode == 0, err.decode()
    with open(report / "samples.csv") as f:
        applied = [r for r in csv.DictReader(f) if float(r["missed"]) == 0 and float(r["seq"]) > 0]
    pulses = [[float(r[f"pulse_{j}"]) for j in range(3)] for r in applied]
    assert len(applied) >= 50 and pulses.count([1100, 1900, 1500]) >= 50
    assert all(p in ([1100, 1900, 1500], [-1] * 3) for p in pulses)
