"""The split architecture's host side in real time (``modelgen rt``, docs/pil.md "rt").

:func:`compile_host` renders ``templates/pil/host_lib.c.jinja`` (the same C the PIL harness's
simulated host runs: the receiver, the case's float firmware step, the command frame) with the
law's float firmware module into a shared library; :func:`run_rt` opens the serial port with
pyserial and answers the MCU's sensor frames for a number of sample periods paced by the wall
clock, logging every frame with its timing jitter.
"""

from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.codegen.firmware import render_firmware_module
from modelgen.codegen.templating import render
from modelgen.errors import ModelgenError
from modelgen.rig.pil import COUNTS, PilCase, _context

__all__ = ["HOST_TEMPLATE", "LOG_COLUMNS", "HostLibrary", "compile_host", "open_port",
           "run_rt", "RtResult"]  # fmt: skip

HOST_TEMPLATE = "pil/host_lib.c.jinja"
#: The per-frame log: the MCU's sequence number, when its frame's last byte was read (s after
#: the first), the jitter (that minus the first frame's time plus dt per sequence step), the
#: reply's latency (write done minus read), the step's status, then the pulses.
LOG_COLUMNS = ("seq", "arrival_s", "jitter_s", "latency_s", "status")
#: Without a byte from the MCU for this long the run stops (a dead or absent MCU, never a hang).
SILENCE_S = 2.0


class HostLibrary:
    """The compiled host side: ``byte(b)`` feeds one byte from the MCU and returns the command
    frame's bytes (empty when the byte completed no valid sensor frame)."""

    def __init__(self, path: Path, name: str, cmd_length: int) -> None:
        self.lib = ctypes.CDLL(str(path))
        for fn, res in (("size", ctypes.c_uint32), ("byte", ctypes.c_uint32)):
            getattr(self.lib, f"{name}_{fn}").restype = res
        self._byte = getattr(self.lib, f"{name}_byte")
        self._byte.argtypes = [ctypes.c_void_p, ctypes.c_uint8, ctypes.c_void_p]
        self._counts = getattr(self.lib, f"{name}_counts")
        self._command = getattr(self.lib, f"{name}_command")
        self._sequence = getattr(self.lib, f"{name}_sequence")
        self._sequence.restype = ctypes.c_uint16
        self.state = ctypes.create_string_buffer(getattr(self.lib, f"{name}_size")())
        self.out = ctypes.create_string_buffer(2 * (cmd_length + 6))
        self.cmd = ctypes.create_string_buffer(cmd_length)
        getattr(self.lib, f"{name}_init")(self.state)

    def byte(self, b: int) -> bytes:
        """One byte from the MCU; the stuffed command frame it completes, if any."""
        n = self._byte(self.state, b, self.out)
        return self.out.raw[:n]

    def counts(self) -> dict[str, int]:
        """The receiver's counts of the MCU's sensor frames (docs/pil.md's rules)."""
        c = (ctypes.c_uint16 * len(COUNTS))()
        self._counts(self.state, c)
        return dict(zip(COUNTS, (int(v) for v in c), strict=True))

    def sequence(self) -> int:
        """The last valid sensor frame's sequence number (the MCU's sample count)."""
        return int(self._sequence(self.state))

    def command(self) -> bytes:
        """The last command's payload: the pulses (uint16, little-endian), the status byte."""
        self._command(self.state, self.cmd)
        return self.cmd.raw


def compile_host(case: PilCase, workdir: Path) -> HostLibrary:
    """Render and compile the host side of ``case`` (split) into ``workdir``."""
    from modelgen.codegen.compile import compile_shared

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    files = render_firmware_module(case.build, "float")
    files = {n: t for n, t in files.items() if n.startswith(case.build.module + ".")}
    name = f"{case.build.module}_rt_host"
    ctx = {**_context(case), "name": name, "template": HOST_TEMPLATE}
    files[f"{name}.c"] = render(HOST_TEMPLATE, ctx)
    for fname, text in files.items():
        (workdir / fname).write_text(text)
    sources = [workdir / f"{name}.c", workdir / f"{case.build.module}.c"]
    lib = compile_shared(sources, workdir / f"lib{name}.so", include_dirs=[workdir],
                         precision="float", extra_flags=("-O2",))  # fmt: skip
    return HostLibrary(lib, name, case.schedule.cmd_length)


def open_port(port: str, baud: int):
    """The serial port, opened exclusively (a port another program holds is busy); a port that
    does not exist or is busy is a one-line ModelgenError."""
    import serial

    try:
        return serial.Serial(port, baudrate=baud, timeout=0, write_timeout=1.0, exclusive=True)
    except (serial.SerialException, OSError, ValueError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ModelgenError(f"--port {port}: cannot open it: {reason}") from None


@dataclass(frozen=True)
class RtResult:
    """A run: the JSON summary and the per-frame log's columns."""

    report: dict
    log: dict[str, list]


def _stats(values: np.ndarray) -> dict:
    if not values.size:
        return {"mean": None, "std": None, "p50": None, "p99": None, "max_abs": None}
    return {"mean": float(values.mean()), "std": float(values.std()),
            "p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99)),
            "max_abs": float(np.abs(values).max())}  # fmt: skip


def _log_frame(log: dict, host: HostLibrary, t_read: float, t_out: float, first, dt, n_act):
    """One answered frame into the log; ``first``: the first frame's (time, sequence)."""
    seq, cmd = host.sequence(), host.command()
    log["seq"].append(seq)
    log["arrival_s"].append(t_read - first[0])
    log["jitter_s"].append((t_read - first[0]) - (seq - first[1]) * dt)
    log["latency_s"].append(t_out - t_read)
    log["status"].append(cmd[2 * n_act])
    for a in range(n_act):
        log[f"pulse_{a}"].append(int.from_bytes(cmd[2 * a : 2 * a + 2], "little"))


def _read(ser, wait: float) -> bytes:
    """The bytes waiting after at most ``wait`` s for the first. The port stays non-blocking
    (timeout 0: setting pyserial's timeout reconfigures the port each time); ``select`` waits."""
    import select

    ready, _, _ = select.select([ser.fileno()], [], [], max(0.0, wait))
    n = ser.in_waiting if ready else 0
    return ser.read(n) if n else b""


def _serve(ser, host: HostLibrary, dt: float, periods: int, n_act: int) -> tuple[dict, int]:
    """Answer the MCU for ``periods`` sample periods paced by the wall clock: in period j
    (from t0 + j dt) every byte read goes to the host, every command frame it completes is
    written at once. Returns the log's columns and the periods in which no frame came."""
    log = {c: [] for c in (*LOG_COLUMNS, *(f"pulse_{j}" for j in range(n_act)))}
    ser.reset_input_buffer()
    t0 = time.perf_counter()
    last_byte, missed, first = t0, 0, None
    for j in range(periods):
        end, got = t0 + (j + 1) * dt, False
        while (now := time.perf_counter()) < end:
            data = _read(ser, end - now)
            t_read = time.perf_counter()
            if data:
                last_byte = t_read
            elif t_read - last_byte > SILENCE_S:
                raise ModelgenError(f"--port {ser.port}: no byte from the MCU in "
                                    f"{SILENCE_S:g} s (is the case's split firmware "
                                    "running?)")  # fmt: skip
            for b in data:
                reply = host.byte(b)
                if reply:
                    ser.write(reply)
                    first = first or (t_read, host.sequence())
                    _log_frame(log, host, t_read, time.perf_counter(), first, dt, n_act)
                    got = True
        missed += 0 if got else 1
    return log, missed


def run_rt(case: PilCase, port: str, seconds: float, workdir: Path) -> RtResult:
    """Answer the MCU on ``port`` for ``seconds`` of wall time (module docstring); the JSON
    summary: the frames, the periods without one, the jitter and the reply latency."""
    import serial

    dt = case.rig.dt
    periods = max(1, int(round(seconds / dt)))
    n_act = case.law.firmware().n_actuators
    ser = open_port(port, case.baud)  # first: a bad port is one line before any compiling
    try:
        host = compile_host(case, Path(workdir) / "host")
        start = time.perf_counter()
        log, missed = _serve(ser, host, dt, periods, n_act)
    except (serial.SerialException, OSError) as exc:
        # the MCU's end went away (a pseudo-terminal's simulation ended: EIO)
        raise ModelgenError(f"--port {port}: {str(exc).splitlines()[0]}") from None
    finally:
        ser.close()
    wall_s = time.perf_counter() - start
    jitter = np.asarray(log["jitter_s"][1:])  # the first frame is the origin
    report = {
        "scenario": case.scenario.name, "case": case.spec.name, "arch": "split", "port": port,
        "baud": case.baud, "rate_hz": 1.0 / dt, "periods": periods, "wall_s": wall_s,
        "samples": len(log["seq"]), "periods_without_frame": missed,
        "telemetry_frames": host.counts(), "commands_sent": len(log["seq"]),
        "jitter_s": _stats(jitter),
        "latency_s": _stats(np.asarray(log["latency_s"])),
    }  # fmt: skip
    return RtResult(report, log)
