"""Processor-in-the-loop: a case's firmware ELF on libsimavr in lockstep with the plant.

* :func:`pil_case` reads what a run needs from a scenario case with a sampled-data law (its
  ``[experiment]``: loop rate, link delay, instruments, curve, ``baud``, ``watchdog_samples``)
  and derives the schedule (:class:`Schedule`, docs/pil.md "Schedule").
* :func:`render_firmware` renders the firmware (``templates/pil/firmware.c.jinja`` around the
  law's float firmware module); :func:`build_elf` compiles it with avr-gcc.
* :func:`run_pil` compiles the harness (``templates/pil/harness.c.jinja`` with the experiment's
  C in float: the instruments, delay, curve and plant of the host's sampled-data run) into one
  shared library, runs the ELF unmodified in it, runs the host's own sampled-data run of the
  same case (the float firmware step on the host, the same faults on the sensors) and reports
  the JSON contract of issue 29.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.codegen.firmware import FirmwareBuild, render_firmware_module
from modelgen.codegen.templating import Code, render
from modelgen.errors import ModelgenError
from modelgen.rig.faults import LinkFaults

__all__ = ["MCU", "F_CPU", "ARCHS", "Schedule", "PilCase", "pil_case", "render_firmware",
           "build_elf", "check_elf", "run_pil", "pil_missing", "PilResult"]  # fmt: skip

MCU = "atmega2560"
#: The Arduino Mega 2560's crystal (section 6.1's board).
F_CPU = 16_000_000
#: Timer1 and Timer4 prescaler: 0.5 us per count, so a 20 ms period is 40,000 counts.
PRESCALER = 8
#: The architectures (docs/pil.md): the MCU runs the step, or the host does (the thesis').
ARCHS = ("onboard", "split")
#: Margin after a frame's last byte before the tick, and after a pulse before the window ends.
MARGIN_S = 500e-6
#: split: the command must be in this long before the pulse starts (the OCR4x writes after it).
WAIT_MARGIN_S = 200e-6
#: Simulated cycles allowed per sample beyond the period (a run that needs more has hung).
WALL_S_PER_SIM_S = 2.0
#: Bit times simavr 1.6 charges per UART byte (8N1 is 10 on the hardware).
SIMAVR_BITS = 11
FIRMWARE_TEMPLATE = "pil/firmware.c.jinja"
HARNESS_TEMPLATE = "pil/harness.c.jinja"
#: The per-sample log's columns (the harness's LOG_WIDTH = 6 + actuators).
LOG_COLUMNS = ("begin", "end", "seq", "status", "rise", "missed")
#: pil_counts_t's fields, in order.
COUNTS = ("received", "crc_errors", "length_errors", "stale", "applied", "dropped")


@dataclass(frozen=True)
class Schedule:
    """The sample's schedule on the MCU (docs/pil.md): the period in Timer counts, the
    measurement frame's lead before the tick, the pulse's start after the tick (the deadline
    of the sample's computation), Timer4's start count, UBRR0 and the line's byte time."""

    rate_hz: float
    period_counts: int
    lead_s: float
    latch_s: float
    timer4_start: int
    ubrr: int
    byte_s: float
    rx_length: int
    tx_length: int
    cmd_length: int = 0
    wait_counts: int = 0

    @property
    def period_cycles(self) -> int:
        """The sample period in CPU cycles."""
        return self.period_counts * PRESCALER

    @property
    def deadline_cycles(self) -> int:
        """The cycles after the tick by which the computation must end (the pulse's start)."""
        return int(round(self.latch_s * F_CPU))


@dataclass(frozen=True)
class PilCase:
    """One case ready for a run: the scenario, its case, the rig, the law, the architecture,
    the schedule and the firmware module's build."""

    scenario: object
    spec: object
    rig: object
    law: object
    arch: str
    baud: int
    watchdog: int
    schedule: Schedule
    build: FirmwareBuild

    @property
    def name(self) -> str:
        """The firmware's main file's stem."""
        return f"{self.build.module}_pil_{self.arch}"


def pil_missing() -> str | None:
    """Why a PIL run cannot happen here (None: it can): avr-gcc, avr-nm, cc and libsimavr."""
    from modelgen.codegen.soak import avr_missing

    return avr_missing()


def _schedule(scenario, law, rig_, baud: int, arch: str = "onboard") -> Schedule:
    spec = law.firmware()
    rate = 1.0 / rig_.dt
    counts = F_CPU / PRESCALER / rate
    where = f"{scenario.path.name}: [experiment] loop_hz"
    if abs(counts - round(counts)) > 1e-9 or not 2 <= round(counts) <= 65536:
        raise ModelgenError(f"{where} = {rate:g}: the period must be a whole number of Timer1 "
                            f"counts from 2 to 65536 at {F_CPU} Hz / {PRESCALER}")  # fmt: skip
    counts = int(round(counts))
    rx = 4 * (spec.n_meas + sum(spec.signal_sizes))
    # onboard: the telemetry (docs/pil.md); split: the sensor frame repeats the readings
    tx = rx if arch == "split" else 3 + 2 * spec.n_actuators + 2 * len(COUNTS) + 2
    cmd = 2 * spec.n_actuators + 1 if arch == "split" else 0
    ubrr = int(round(F_CPU / (8.0 * baud))) - 1
    # simavr 1.6 moves a byte in 11 bit times (it counts a parity bit for 8N1): the line runs
    # at the simulator's pace, 10 % slower than the hardware's (docs/pil.md)
    byte_s = SIMAVR_BITS * 8.0 * (ubrr + 1) / F_CPU
    # the frame's bytes stuffed at worst (every byte after the start escaped), and one more:
    # the simulated USART raises RXC a byte time after a byte enters it
    lead = (1 + 2 * (rx + 5) + 1) * byte_s + MARGIN_S
    pulse_max = float(np.max(rig_.curve.pulse_us)) * 1e-6
    latch = rig_.dt - lead - pulse_max - MARGIN_S
    if latch <= 0.0:
        raise ModelgenError(f"{where} = {rate:g}: the frame ({lead * 1e3:.2f} ms at {baud} "
                            f"baud) and a {pulse_max * 1e3:.2f} ms pulse do not fit the "
                            "period")  # fmt: skip
    latch_counts = int(math.floor(latch * F_CPU / PRESCALER))
    wait = 0
    if arch == "split":
        # the sensor frame out and the command back, both stuffed at worst, before the wait ends
        trip = (2 + 2 * (tx + 5) + 1 + 2 * (cmd + 5)) * byte_s
        wait = latch_counts - int(math.ceil(WAIT_MARGIN_S * F_CPU / PRESCALER))
        if trip >= wait * PRESCALER / F_CPU:
            raise ModelgenError(f"{where} = {rate:g}: split's round trip ({trip * 1e3:.2f} ms at "
                                f"{baud} baud) does not fit before the pulse")  # fmt: skip
    return Schedule(rate, counts, lead, latch_counts * PRESCALER / F_CPU,
                    (counts - latch_counts) % counts, ubrr, byte_s, rx, tx, cmd,
                    wait)  # fmt: skip


def pil_case(scenario_name: str, case_name: str, arch: str = "onboard") -> PilCase:
    """The run's case (module docstring); one-line errors for a case without a sample period,
    an unknown architecture, a law whose firmware this harness cannot drive."""
    from modelgen.controllers.sampled import rig, sampled_law
    from modelgen.controllers.scenario import load_scenario, module_name

    if arch not in ARCHS:
        raise ModelgenError(f"--arch {arch!r}: built are {', '.join(ARCHS)} (docs/pil.md)")
    scenario = load_scenario(scenario_name)
    e = scenario.section("experiment")
    if not e:
        raise ModelgenError(f"{scenario.path.name}: case {case_name!r} has no sample period: no "
                            "[experiment] loop_hz (the generic mode for rk4_dt or --rate is "
                            "not built, docs/pil.md)")  # fmt: skip
    spec = scenario.case(case_name)
    rig_ = rig(scenario)
    law = sampled_law(scenario, spec, rig_)
    fw = law.firmware()
    if fw.actuator_type != "uint16_t" or fw.n_actuators > 3:
        raise ModelgenError(f"{scenario.path.name}: case {case_name}: PIL drives up to 3 "
                            "uint16_t pulse outputs (OC4A..OC4C)")  # fmt: skip
    build = FirmwareBuild(module_name(scenario.name, fw.name), scenario.name, case_name, law, "")
    sched = _schedule(scenario, law, rig_, int(e["baud"]), arch)
    return PilCase(scenario, spec, rig_, law, arch, int(e["baud"]), int(e["watchdog_samples"]),
                   sched, build)  # fmt: skip


def _stop_us(case: PilCase) -> int:
    for key, value, _ in case.build.spec.constants:
        if key == "stop":
            return int(value)
    raise ModelgenError(f"{case.build.module}: its firmware spec has no 'stop' (neutral) pulse")


def _fields(case: PilCase) -> list[dict]:
    out = []
    for (path, kind), value in zip(case.law.firmware().fields, case.law.firmware_values(),
                                   strict=True):  # fmt: skip
        if kind == "real":
            text = repr(float(np.float32(value)))
            literal = Code(text + ("f" if ("." in text or "e" in text) else ".0f"))
        else:
            literal = Code(f"{int(value)}u")
        out.append({"path": Code(path), "literal": literal})
    return out


def _context(case: PilCase) -> dict:
    s, fw = case.schedule, case.law.firmware()
    offsets, k = [], 0
    for size in fw.signal_sizes:
        offsets.append({"offset": k})
        k += size
    return {
        "name": case.name, "origin": f"scenario {case.scenario.name} case {case.spec.name}",
        "arch": case.arch, "fw": case.build.module, "step": fw.step, "init": fw.init,
        "f_cpu": F_CPU, "rate_hz": f"{s.rate_hz:g}", "period_counts": s.period_counts,
        "baud": case.baud, "ubrr": s.ubrr, "actual_baud": f"{F_CPU / (8 * (s.ubrr + 1)):.0f}",
        "rx_length": s.rx_length, "tx_length": s.tx_length, "cmd_length": s.cmd_length,
        "wait_counts": s.wait_counts, "latch_counts": (s.period_counts - s.timer4_start)
        % s.period_counts,
        "watchdog": case.watchdog, "stop": _stop_us(case),
        "latch_us": f"{s.latch_s * 1e6:.1f}", "timer4_start": s.timer4_start,
        "n_meas": fw.n_meas, "n_sig": k, "n_cmd": fw.n_command, "n_act": fw.n_actuators,
        "signals": offsets, "fields": _fields(case),
        "pulse_registers": ["OCR4A", "OCR4B", "OCR4C"][: fw.n_actuators],
        "pulse_min": int(np.ceil(np.min(case.rig.curve.pulse_us))),
        "pulse_max": int(np.floor(np.max(case.rig.curve.pulse_us))),
    }  # fmt: skip


def render_firmware(case: PilCase, templates: Path | None = None) -> dict[str, str]:
    """``{file name: text}``: the firmware's main file and the law's float firmware module."""
    files = render_firmware_module(case.build, "float", templates=templates)
    files = {n: t for n, t in files.items() if n.startswith(case.build.module + ".")}
    ctx = _context(case)
    digest = hashlib.sha256(repr(sorted((k, str(v)) for k, v in ctx.items())).encode())
    ctx.update(template=FIRMWARE_TEMPLATE, input_hash=digest.hexdigest()[:16])
    files[f"{case.name}.c"] = render(FIRMWARE_TEMPLATE, ctx, templates)
    return files


def _run(cmd: list[str], what: str) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ModelgenError(f"{what} failed: {proc.stderr.strip() or proc.stdout.strip()}")
    return proc


def build_elf(case: PilCase, folder: Path) -> Path:
    """Render the firmware into ``folder`` and compile it (avr-gcc -Os, warnings are errors)."""
    from modelgen.codegen.targets import WARNING_FLAGS

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files = render_firmware(case)
    for name, text in files.items():
        (folder / name).write_text(text)
    elf = folder / f"{case.name}.elf"
    _run(["avr-gcc", *WARNING_FLAGS, "-Os", f"-mmcu={MCU}", f"-DF_CPU={F_CPU}UL", f"-I{folder}",
          str(folder / f"{case.name}.c"), str(folder / f"{case.build.module}.c"), "-o", str(elf),
          "-lm"], f"avr-gcc on {case.name}.c")  # fmt: skip
    return elf


#: ELF e_machine of AVR, and the e_flags architecture of the ATmega2560 (avr6).
EM_AVR, AVR6 = 83, 6


def check_elf(path: Path) -> None:
    """A one-line error unless ``path`` is an ELF for the ATmega2560: an AVR ELF of the avr6
    architecture whose device note (avr-libc's ``.note.gnu.avr.deviceinfo``), when present,
    names it."""
    path = Path(path)
    try:
        head = path.read_bytes()
    except OSError as exc:
        raise ModelgenError(f"{path}: cannot read the firmware: {exc.strerror}") from None
    if head[:4] != b"\x7fELF" or len(head) < 52:
        raise ModelgenError(f"{path}: not an ELF file")
    machine = int.from_bytes(head[18:20], "little")
    flags = int.from_bytes(head[36:40], "little")
    if machine != EM_AVR or flags & 0x7F != AVR6:
        raise ModelgenError(f"{path}: an ELF for another machine (e_machine {machine}, AVR "
                            f"architecture {flags & 0x7F}), not the {MCU} (AVR, avr6)")  # fmt: skip
    if b"atmega" in head and MCU.encode() not in head:
        raise ModelgenError(f"{path}: its device note names another MCU, not the {MCU}")


def _symbol(elf: Path, name: str) -> tuple[int, int]:
    """A data symbol's address (data space) and size, from avr-nm."""
    out = _run(["avr-nm", "-S", str(elf)], "avr-nm").stdout
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[3] == name:
            return int(parts[0], 16) & 0xFFFF, int(parts[1], 16)
    raise ModelgenError(f"{elf}: no symbol {name} (not a modelgen PIL firmware)")


class _Options(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in ("f_cpu", "dt", "lead_s", "byte_s", "drop",
                "corrupt", "late_s", "late_from_s", "brownout_s", "wall_limit_s")] + [
                ("link_seed", ctypes.c_uint64), ("cycle_limit", ctypes.c_uint64),
                ("record_addr", ctypes.c_uint32), ("record_size", ctypes.c_uint32),
                ("link_fd", ctypes.c_int)]  # fmt: skip


class _Stats(ctypes.Structure):
    _fields_ = [(n, ctypes.c_uint32) for n in ("sent", "tel_sent", "tel_received", "tel_crc",
                "tel_length", "tel_stale", "tel_applied", "tel_dropped", "tel_corrupt",
                "applied_corrupt", "brownouts")] + [
                ("counts", ctypes.c_uint16 * len(COUNTS)), ("watchdog_trips", ctypes.c_uint16),
                ("overruns", ctypes.c_uint16), ("state", ctypes.c_int),
                ("cycle", ctypes.c_uint64), ("pc", ctypes.c_uint32)]  # fmt: skip


#: The harness's end states.
STATES = {0: "done", 1: "crashed", 2: "cycle limit", 3: "wall-time limit", 4: "bad ELF"}


def _simavr_flags() -> list[str]:
    from modelgen.codegen.soak import _simavr_flags as flags

    return flags()


def compile_harness(case: PilCase, workdir: Path):
    """The harness and the experiment's C (float) in one shared library: the loaded
    :class:`~modelgen.codegen.loop.experiment_runtime.CompiledExperiment` and its run entry."""
    from modelgen.codegen.compile import compile_shared
    from modelgen.codegen.loop.experiment import experiment_loop, render_experiment
    from modelgen.codegen.loop.experiment_runtime import CompiledExperiment
    from modelgen.controllers.sampled import case_controller

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    ctrl = case_controller(case.scenario, case.spec)
    loop = experiment_loop(case.scenario, ctrl, case.law)
    source = render_experiment(case.scenario, ctrl, case.law, case.rig.curve, real="float",
                               loop=loop)  # fmt: skip
    name = f"{case.name}_harness"
    s = case.schedule
    ctx = {**_context(case), "name": name, "template": HARNESS_TEMPLATE, "mcu": MCU,
           "experiment": source.module, "max_payload": max(s.rx_length, s.tx_length),
           "log_width": len(LOG_COLUMNS) + source.n_act}  # fmt: skip
    source.files[f"{name}.c"] = render(HARNESS_TEMPLATE, ctx)
    for fname, text in source.files.items():
        (workdir / fname).write_text(text)
    lib_path = compile_shared(
        [workdir / n for n in (*source.sources, f"{name}.c")], workdir / f"lib{name}.so",
        include_dirs=[workdir], precision="float", extra_flags=("-O2",),
        libraries=_simavr_flags(),
    )  # fmt: skip
    lib = CompiledExperiment(lib_path, source)
    entry = getattr(lib.lib, f"{name}_run")
    entry.restype = ctypes.c_int
    return lib, loop, ctrl, entry


def _sensor_windows(case: PilCase, faults: LinkFaults, horizon: float) -> list:
    """The sensor faults as the experiment's windows: ``stuck`` keeps the reading, ``dead``
    sends NaN (no reading), from T to the end; a sensor is named by its plant state (x, z)
    or by its instrument's first word (x, depth)."""
    from modelgen.codegen.loop.experiment_runtime import fault_windows
    from modelgen.controllers.faults import FaultWindow

    names = {state: state for state, _ in case.rig.channels}
    names.update({inst.name.split()[0]: state for state, inst in case.rig.channels})
    out = []
    for kind, sensor, t in faults.sensors:
        if sensor not in names:
            raise ModelgenError(f"--faults: {kind}={sensor}@{t:g}: no sensor {sensor!r} "
                                f"({', '.join(sorted(names))})")  # fmt: skip
        out.append(FaultWindow(f"{kind}_{sensor}", "stuck" if kind == "stuck" else "nan",
                               names[sensor], t, horizon + 1.0))  # fmt: skip
    return fault_windows(out, case.law.measured, case.law.actuators)


def _frames(sent: int, counts, applied_corrupt: int) -> dict:
    out = {"sent": int(sent)}
    out.update({k: int(v) for k, v in zip(COUNTS, counts, strict=True)})
    out["applied_corrupt"] = int(applied_corrupt)
    return out


def _cycles(log: np.ndarray, s: Schedule) -> dict:
    ran = (log[:, 0] >= 0) & (log[:, 1] >= 0)
    work = log[ran, 1] - log[ran, 0]
    if not work.size:
        return {"cycles": {"max": None, "p50": None, "p99": None}, "cpu_load": None}
    return {
        "cycles": {"max": int(work.max()), "p50": float(np.percentile(work, 50)),
                   "p99": float(np.percentile(work, 99))},
        "cpu_load": float(work.max() / s.period_cycles),
    }  # fmt: skip


def _deviation(case: PilCase, pil_x: np.ndarray, host_x: np.ndarray) -> dict:
    n = min(len(pil_x), len(host_x))
    names = [s.name for s in case.scenario.model().states]
    diff = np.abs(pil_x[:n, : len(names)] - host_x[:n, : len(names)])
    return {name: float(diff[:, j].max()) if n else None for j, name in enumerate(names)}


@dataclass(frozen=True)
class PilResult:
    """A run: the JSON report, the PIL run's experiment rows, the per-sample log
    (:data:`LOG_COLUMNS` then the measured pulses, -1 where none) and the host run's rows."""

    report: dict
    rows: dict
    log: np.ndarray
    host: dict


def run_pil(
    case: PilCase,
    elf: Path,
    workdir: Path,
    *,
    seconds: float | None = None,
    faults: LinkFaults | None = None,
    wall_limit_s: float | None = None,
    link_fd: int = -1,
    on_ready=None,
) -> PilResult:
    """One PIL run of ``elf`` and the host's sampled-data run of the same case; the JSON
    contract (docs/pil.md) in its ``report``. ``link_fd`` (split only): USART0 bridged to this
    pseudo-terminal's master, in real time, the host being whatever opened its other end;
    ``on_ready()`` is called once everything is compiled, just before the MCU starts. A
    crash or a limit is a one-line ModelgenError with the cycle and the program counter."""
    from modelgen.codegen.loop.experiment_runtime import ROWS, ExperimentRig, _ptr
    from modelgen.verify.experiment_compiled import loop_vector

    faults = faults or LinkFaults()
    check_elf(elf)
    addr, size = _symbol(Path(elf), "pil_record")
    lib, loop, ctrl, entry = compile_harness(case, Path(workdir) / "harness")
    dt, s = case.rig.dt, case.schedule
    n = case.rig.n_samples if seconds is None else int(round(seconds / dt)) + 1
    rig_ = ExperimentRig.of(case.rig, case.law.measured, n)
    model = case.scenario.model()
    p = lib._vec(loop_vector(loop.layout, case.scenario.parameter_vector(model), ctrl),
                 lib.source.n_p, "p")  # fmt: skip
    fw = lib._vec(case.law.firmware_values(), lib.source.n_fw, "fw")
    x0 = np.array(case.spec.x0) if case.spec.x0 is not None else case.scenario.x0
    z0 = lib._z0(x0)
    windows = _sensor_windows(case, faults, n * dt)
    src = lib.source
    rows = {k: np.full((n, getattr(src, w)), np.nan) for k, w in ROWS}
    log = np.full((n, len(LOG_COLUMNS) + src.n_act), np.nan)
    work = np.zeros(max(1, (rig_.delay + 1) * src.n_meas))
    res, stats = lib._Result(), _Stats()
    sim_s = n * dt
    wall = wall_limit_s if wall_limit_s is not None else 10.0 + WALL_S_PER_SIM_S * sim_s
    opt = _Options(F_CPU, dt, s.lead_s, s.byte_s, faults.drop, faults.corrupt, faults.late_s,
                   -1.0 if faults.late_from_s is None else faults.late_from_s,
                   -1.0 if faults.brownout_s is None else faults.brownout_s, wall,
                   (case.rig.seed * 0x9E3779B97F4A7C15 + 29) & ((1 << 64) - 1),
                   int((n + 10) * s.period_cycles), addr, size, link_fd)  # fmt: skip
    from modelgen.codegen.loop.experiment_runtime import _Window

    wins = (_Window * max(1, len(windows)))(*(_Window(*w) for w in windows))
    if on_ready is not None:
        on_ready()
    start = time.perf_counter()
    cpu0 = time.process_time()  # the wall time of a loaded machine says little alone
    status = entry(str(elf).encode(), ctypes.byref(lib._rig(rig_)), _ptr(p), _ptr(fw),
                   _ptr(z0), ctypes.c_uint64(case.rig.seed), _ptr(work),
                   ctypes.byref(lib._Rows(*(_ptr(rows[k]) for k, _ in ROWS))),
                   ctypes.byref(res), wins, len(windows), ctypes.byref(opt),
                   ctypes.byref(stats), _ptr(log))  # fmt: skip
    wall_s = time.perf_counter() - start
    cpu_s = time.process_time() - cpu0
    if stats.state != 0:
        raise ModelgenError(f"{Path(elf).name}: the simulated {MCU} stopped ({STATES[stats.state]}"
                            f") at cycle {stats.cycle}, PC 0x{stats.pc:05x}")  # fmt: skip
    if status != 0:
        raise ModelgenError(f"{case.name}: the plant run ended with status {status}")
    host = lib.simulate(rig_, p, fw, x0, case.rig.seed, faults=windows)
    report = _report(case, n, wall_s, stats, log, rows, host.rows["x"], faults)
    m = min(len(rows["act"]), len(host.rows["act"]))
    report["pulse_mismatches"] = int(np.any(rows["act"][:m] != host.rows["act"][:m], axis=1).sum())
    report["cpu_s"] = float(cpu_s)
    if link_fd >= 0:
        # the host is outside (a pseudo-terminal): what it sent is its own report's (modelgen rt)
        report["frames"].update(sent=None, applied_corrupt=None)
        report["link"] = "pty"
    return PilResult(report, rows, log, host.rows)


def _report(case, n, wall_s, stats, log, rows, host_x, faults) -> dict:
    s = case.schedule
    ran = log[:, 1] >= 0
    late = ran & (log[:, 1] > s.deadline_cycles)
    misses = int(late.sum()) + int(stats.overruns)
    digest = hashlib.sha256()
    for a in (rows["x"], rows["meas"], rows["act"], rows["thrust"], log):
        digest.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    tel = (stats.tel_received, stats.tel_crc, stats.tel_length, stats.tel_stale,
           stats.tel_applied, stats.tel_dropped)  # fmt: skip
    return {
        "scenario": case.scenario.name, "case": case.spec.name, "arch": case.arch,
        "samples": int(n), "simulated_s": float(n * case.rig.dt), "wall_s": float(wall_s),
        "period_cycles": s.period_cycles, "deadline_cycles": s.deadline_cycles,
        **_cycles(log, s), "deadline_misses": misses, "overruns": int(stats.overruns),
        "frames": _frames(stats.sent, stats.counts, stats.applied_corrupt),
        "telemetry_frames": _frames(stats.tel_sent, tel, stats.tel_corrupt),
        "watchdog_trips": int(stats.watchdog_trips), "brownouts": int(stats.brownouts),
        "samples_without_markers": int((~ran).sum()),
        "samples_without_frame": int((log[:, LOG_COLUMNS.index("missed")] > 0).sum()),
        "deviation": _deviation(case, rows["x"], host_x),
        "log_sha256": digest.hexdigest(), "faults": faults.as_dict(),
        "schedule": {"rate_hz": s.rate_hz, "baud": case.baud, "ubrr": s.ubrr,
                     "lead_s": s.lead_s, "latch_s": s.latch_s, "byte_s": s.byte_s,
                     "watchdog_samples": case.watchdog},
    }  # fmt: skip
