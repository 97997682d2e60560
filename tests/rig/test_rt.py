"""modelgen.rig.rt: the split host's compiled C answers a sensor frame with a command frame
under the frame rules of docs/pil.md; a port that does not exist or is busy is one line."""

from __future__ import annotations

import binascii
import os
import shutil
import struct

import pytest

from modelgen.errors import ModelgenError
from modelgen.rig.pil import pil_case
from modelgen.rig.rt import compile_host, open_port

CC = shutil.which("gcc") is not None


def _frame(seq: int, payload: bytes) -> bytes:
    """A frame built here from the spec (docs/pil.md): CRC-16/CCITT-FALSE is crc_hqx from
    0xFFFF, over the length, the sequence and the payload; 0x7E and 0x7D escaped."""
    body = bytes([len(payload)]) + struct.pack("<H", seq) + payload
    body += struct.pack("<H", binascii.crc_hqx(body, 0xFFFF))
    out = bytearray([0x7E])
    for b in body:
        out += bytes([0x7D, b ^ 0x20]) if b in (0x7E, 0x7D) else bytes([b])
    return bytes(out)


def _unstuff(line: bytes) -> bytes:
    assert line[0] == 0x7E
    out, esc = bytearray(), False
    for b in line[1:]:
        if b == 0x7D:
            esc = True
            continue
        out.append(b ^ 0x20 if esc else b)
        esc = False
    return bytes(out)


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    if not CC:
        pytest.fail("needs gcc")
    case = pil_case("thesis-6.6", "pd_2d", "split")
    return case, compile_host(case, tmp_path_factory.mktemp("rt"))


def _feed(host, line: bytes) -> bytes:
    replies = [host.byte(b) for b in line]
    assert all(not r for r in replies[:-1])
    return replies[-1]


def test_a_sensor_frame_gets_a_command_frame_with_a_valid_crc_and_neutral_at_rest(host):
    case, lib = host
    n_act = case.law.firmware().n_actuators
    # at the reference with zero error and zero reference rate: no thrust asked, neutral pulses
    payload = struct.pack("<6f", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    reply = _unstuff(_feed(lib, _frame(1, payload)))
    length, seq = reply[0], struct.unpack("<H", reply[1:3])[0]
    assert length == case.schedule.cmd_length == 2 * n_act + 1 and seq == 1
    assert struct.unpack("<H", reply[-2:])[0] == binascii.crc_hqx(reply[:-2], 0xFFFF)
    pulses = struct.unpack(f"<{n_act}H", reply[3 : 3 + 2 * n_act])
    assert pulses == (1500,) * n_act and lib.sequence() == 1


def test_a_bad_crc_or_an_old_sequence_gets_no_answer_and_is_counted(host):
    _, lib = host
    payload = struct.pack("<6f", 0.1, 0.2, 0.0, 0.0, 0.0, 0.0)
    before = lib.counts()
    bad = bytearray(_frame(7, payload))
    bad[6] ^= 0x01
    assert not _feed(lib, bytes(bad))
    assert _feed(lib, _frame(7, payload))  # the same frame intact: applied
    assert not _feed(lib, _frame(6, payload))  # older than 7: stale
    after = lib.counts()
    assert after["crc_errors"] == before["crc_errors"] + 1
    assert after["stale"] == before["stale"] + 1
    # a sender's first frame after its reset (sequence 1) is new again
    assert _feed(lib, _frame(1, payload)) and lib.sequence() == 1


def test_a_port_that_does_not_exist_is_one_line(tmp_path):
    with pytest.raises(ModelgenError, match="cannot open it") as err:
        open_port(str(tmp_path / "no-such-tty"), 115200)
    assert "\n" not in str(err.value)


def test_a_busy_port_is_one_line():
    master, slave = os.openpty()
    try:
        held = open_port(os.ttyname(slave), 115200)
        try:
            with pytest.raises(ModelgenError, match="cannot open it") as err:
                open_port(os.ttyname(slave), 115200)
            assert "lock" in str(err.value) and "\n" not in str(err.value)
        finally:
            held.close()
    finally:
        os.close(master)
        os.close(slave)
