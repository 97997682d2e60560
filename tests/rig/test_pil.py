"""modelgen.rig.pil: the schedule, the firmware text and the ELF check (runs: tests/cli)."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from modelgen.errors import ModelgenError
from modelgen.rig.pil import F_CPU, PRESCALER, check_elf, pil_case, render_firmware

AVR = shutil.which("avr-gcc") is not None


def test_the_schedule_fits_the_frame_the_computation_and_the_pulse_in_the_period():
    case = pil_case("thesis-6.6", "pd_2d")
    s = case.schedule
    assert s.period_cycles == F_CPU // 50 and s.period_counts * PRESCALER == s.period_cycles
    # the frame arrives before the tick, the pulse starts at the deadline and ends in the window
    assert s.lead_s >= (s.rx_length + 6) * s.byte_s
    assert s.lead_s + s.latch_s + 1.9e-3 < case.rig.dt
    assert s.ubrr == 16  # 115200 baud with U2X at 16 MHz (the datasheet's table: 2.1 % error)


def test_the_firmware_fills_every_parameter_of_the_law_and_uses_no_arduino_core():
    case = pil_case("thesis-6.6", "pd_2d")
    files = render_firmware(case)
    main = files[f"{case.name}.c"]
    assert "Arduino.h" not in main and "#include <avr/io.h>" in main
    for path, _ in case.law.firmware().fields:
        assert f"prm->{path} = " in main, path
    assert "ISR(TIMER1_COMPA_vect)" in main and "GPIOR0 = 1u;" in main and "GPIOR0 = 2u;" in main
    assert render_firmware(case) == files  # deterministic


def test_a_case_without_a_sample_period_is_one_line():
    with pytest.raises(ModelgenError, match="no sample period"):
        pil_case("thesis-3.5", "rde_stable")


def test_a_file_that_is_no_avr_elf_is_refused(tmp_path):
    bad = tmp_path / "x.elf"
    bad.write_bytes(b"\x7fELF" + bytes(60))
    with pytest.raises(ModelgenError, match="another machine"):
        check_elf(bad)
    bad.write_text("hello")
    with pytest.raises(ModelgenError, match="not an ELF"):
        check_elf(bad)


@pytest.mark.skipif(not AVR, reason="needs gcc-avr (.ci/run installs it)")
def test_an_elf_for_another_avr_is_refused(tmp_path):
    src = tmp_path / "m.c"
    src.write_text("int main(void) { return 0; }\n")
    elf = tmp_path / "m.elf"
    subprocess.run(["avr-gcc", "-mmcu=atmega328p", str(src), "-o", str(elf)], check=True)
    with pytest.raises(ModelgenError, match="another machine"):
        check_elf(elf)
