"""Soak runs of a controller's generated C: millions of steps on bounded random measurements.

A controller module's float build (its files rendered with ``CConfig(precision="float")``) is
driven by a harness rendered from ``templates/soak/soak.c.jinja`` (the banner documents it):
``*_init``, then ``*_step`` once per sample (a law without state: ``*_control``) on
measurements drawn anew at every step, each entry uniformly in ``[-bound, bound)`` (default
:data:`BOUND`: 1 in SI units, the default box of the precision report), from a seeded
generator whose stream is the same on every machine. It reports the largest Euclidean norm the
state reached (all blocks together, and each block), the largest output norm, the steps that
returned status 1, and the first step with a non-finite output or state entry (the run stops
there).

* :func:`run_host` compiles the harness with the host compiler at the strict flags (a warning
  is an error) and ``-O2``, and runs it for any number of steps.
* :func:`run_avr` builds the same harness for the ATmega2560 (``avr-gcc -Os``, the module
  rendered for that target) and runs it on libsimavr (``templates/soak/simavr.c.jinja``) with
  the stack painted, reporting the deepest the stack went during the steps, set against the
  stack figures ``modelgen build --target atmega2560`` writes into the manifest
  (:func:`modelgen.codegen.targets.measure_module`: each function's own frame).

The parameters and initial states are the example ``main.c``'s illustrative values, or with
``design`` the case's designed ones and its scenario's step (slow: it solves the design).
"""

from __future__ import annotations

import math
import shutil
import struct
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from modelgen.codegen.compile import FLOAT_FLAGS, STRICT_FLAGS
from modelgen.codegen.templating import render
from modelgen.errors import ModelgenError

__all__ = ["SOAK_TEMPLATE", "SIMAVR_TEMPLATE", "BOUND", "SEED", "AVR_MCU", "SoakTarget",
           "SoakResult", "soak_target", "render_soak", "run_host", "avr_missing", "run_avr",
           "avr_stack_figures"]  # fmt: skip

SOAK_TEMPLATE = "soak/soak.c.jinja"
SIMAVR_TEMPLATE = "soak/simavr.c.jinja"
#: Every measurement entry is drawn from [-BOUND, BOUND) (SI units: m, m/s, rad, rad/s).
BOUND = 1.0
#: The generator's default seed.
SEED = 35
#: The host build: optimised, and no FMA contraction, so x86-64 and aarch64 run the same code.
HOST_FLAGS = ("-O2", "-ffp-contract=off")
AVR_MCU = "atmega2560"
#: The byte the simulator paints the free RAM with.
PAINT = 0xA5
#: Simulated cycles allowed per step before a run counts as hung.
AVR_CYCLES_PER_STEP = 20_000_000


@dataclass(frozen=True)
class SoakTarget:
    """One controller module as the soak harness drives it: its signals (name, size, whether
    it is the time), state blocks (name, size), the parameter fields it fills (name, values:
    with state blocks the ``*_params_t`` fields, initial states included), its output, the
    argument order of ``*_control`` for a law without state, and dt."""

    module: str
    recipe: object
    integrator: str
    origin: str
    input_hash: str
    signals: tuple[tuple[str, int, bool], ...]
    blocks: tuple[tuple[str, int], ...]
    params: tuple[tuple[str, tuple[float, ...]], ...]
    output: tuple[str, int]
    control_args: tuple[tuple[str, str], ...]
    dt: float
    values_source: str

    @property
    def stateful(self) -> bool:
        """Whether the module has state blocks (a ``*_step``)."""
        return bool(self.blocks)


def soak_target(recipe, integrator: str = "rk4", design: bool = False) -> SoakTarget:
    """The soak target of a controller module (a ``ControllerRecipe``) whose ``*_step`` uses
    ``integrator``: the example values, or with ``design`` its design (slow)."""
    from modelgen.codegen.controllers import controller_structure
    from modelgen.codegen.fuzz import DEFAULT_DT, controller_design, controller_target
    from modelgen.controllers.base import CONTROL_FUNCTION, Role, initial_value_field

    ctrl = controller_structure(recipe)
    fuzz = controller_target(recipe, integrator)
    values, dt = dict(fuzz.defaults), DEFAULT_DT
    source = "the example main.c's illustrative values"
    if design:
        designed, dt = controller_design(recipe)
        values.update(designed)
        source = f"the design of {recipe.origin}"
    fields = [(a.name, a.size) for a in ctrl.parameters]
    fields += [(initial_value_field(b.name), b.size) for b in ctrl.state_blocks]
    kinds = {s.arg.name: "signal" for s in ctrl.signals}
    kinds.update({b.name: "state" for b in ctrl.state_blocks})
    kinds.update({a.name: "param" for a in ctrl.parameters})
    control = next(f for f in fuzz.functions if f.name == CONTROL_FUNCTION)
    return SoakTarget(
        module=recipe.module,
        recipe=recipe,
        integrator=integrator,
        origin=recipe.origin,
        input_hash=fuzz.input_hash,
        signals=tuple((s.arg.name, s.arg.size, s.role == Role.TIME) for s in ctrl.signals),
        blocks=tuple((b.name, b.size) for b in ctrl.state_blocks),
        params=tuple((n, tuple(float(v) for v in values[n])) for n, _ in fields),
        output=(ctrl.output.name, ctrl.output.size),
        control_args=tuple((a.name, kinds[a.name]) for a in control.inputs),
        dt=float(dt),
        values_source=source,
    )


def _literal(value: float, precision: str) -> str:
    """A C literal of the real type; a value outside float's range is refused."""
    if precision == "float":
        import numpy as np

        with np.errstate(over="ignore"):
            rounded = np.float32(value)
        if math.isfinite(value) and not math.isfinite(rounded):
            raise ModelgenError(f"{value!r} is outside the range of float")
        text = str(rounded)  # the shortest decimal that gives this float back
    else:
        text = repr(float(value))
    text = text if ("e" in text or "." in text) else f"{text}.0"
    return text + ("f" if precision == "float" else "")


def render_soak(target: SoakTarget, precision: str = "float", bound: float = BOUND) -> str:
    """The C source of ``target``'s soak harness (``<module>_soak.c``)."""
    lit = lambda v: _literal(v, precision)  # noqa: E731
    return render(
        SOAK_TEMPLATE,
        {
            "module": target.module,
            "template": SOAK_TEMPLATE,
            "banner": {"origin": target.origin, "input_hash": target.input_hash},
            "real": f"{target.module}_real",
            "real_type": precision,
            "stateful": target.stateful,
            "signals": [{"name": n, "size": s, "time": t} for n, s, t in target.signals],
            "time_signals": [n for n, _, t in target.signals if t],
            "blocks": [{"name": n, "size": s} for n, s in target.blocks],
            "params": [
                {"name": n, "size": len(vs), "literals": [lit(v) for v in vs]}
                for n, vs in target.params
            ],
            "output": {"name": target.output[0], "size": target.output[1]},
            "control_args": [{"name": n, "kind": k} for n, k in target.control_args],
            "dt": lit(target.dt),
            "bound": lit(bound),
            "values_source": target.values_source,
        },
    )


@dataclass
class SoakResult:
    """What a soak run gave: steps run, steps that returned 1, the first step with a
    non-finite value (None: none), the largest norms (the state's with its step, the
    output's, each block's), the wall seconds; on the AVR the stack figures too."""

    module: str
    steps: int
    status_1: int
    first_nonfinite: int | None
    max_state_norm: float
    max_state_step: int | None
    max_output_norm: float
    block_norms: dict[str, float]
    seconds: float
    avr: dict = field(default_factory=dict)

    @property
    def finite(self) -> bool:
        """Whether every output and state value of every step was finite."""
        return self.first_nonfinite is None

    def as_dict(self) -> dict:
        """The result as JSON-ready data."""
        return {"module": self.module, "steps": self.steps, "status_1": self.status_1,
                "finite": self.finite, "first_nonfinite": self.first_nonfinite,
                "max_state_norm": self.max_state_norm, "max_state_step": self.max_state_step,
                "max_output_norm": self.max_output_norm, "block_norms": self.block_norms,
                "seconds": self.seconds, **({"avr": self.avr} if self.avr else {})}  # fmt: skip


def _decode(target: SoakTarget, hex_record: str, acc: str, avr: bool) -> tuple[SoakResult, int]:
    """The record of the harness (see its banner); with ``avr`` also the stack pointer."""
    raw = bytes.fromhex(hex_record.strip())
    layout = "<4i" + acc * (2 + len(target.blocks)) + ("H" if avr else "")
    if len(raw) != struct.calcsize(layout):
        raise ModelgenError(f"{target.module}: the soak harness sent {len(raw)} bytes, "
                            f"not the {struct.calcsize(layout)} of its record")  # fmt: skip
    run, ones, bad, step, state2, out2, *rest = struct.unpack(layout, raw)
    blocks = {n: math.sqrt(v) for (n, _), v in zip(target.blocks, rest, strict=False)}
    result = SoakResult(target.module, run, ones, None if bad < 0 else bad, math.sqrt(state2),
                        None if step < 0 else step, math.sqrt(out2), blocks, 0.0)  # fmt: skip
    return result, (rest[-1] if avr else 0)


def _module_files(target: SoakTarget, folder: Path, config) -> None:
    """The module's header, source and numpy module, rendered with ``config``, into
    ``folder``."""
    from modelgen.codegen.render import render_controller

    folder.mkdir(parents=True, exist_ok=True)
    names = tuple(f"{target.module}.{ext}" for ext in ("c", "h", "py"))
    for rel, text in render_controller(target.recipe, config).files.items():
        if Path(rel).name in names:
            (folder / Path(rel).name).write_text(text)


def _run(cmd: list[str], what: str, cwd: Path | None = None) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if proc.returncode != 0:
        raise ModelgenError(
            f"{what} failed: {' '.join((proc.stderr or proc.stdout).split())[:2000]}"
        )
    return proc.stdout


def run_host(target: SoakTarget, workdir: Path, steps: int, seed: int = SEED,
             bound: float = BOUND, compiler: str = "cc", precision: str = "float"
             ) -> SoakResult:  # fmt: skip
    """``steps`` steps of the float build (or of the ``precision`` one) on this machine (see
    the module docstring)."""
    from modelgen.codegen.backends.c import CConfig

    cc = shutil.which(compiler)
    if cc is None:
        raise ModelgenError(f"C compiler {compiler!r} not found")
    folder = Path(workdir) / target.module / f"host-{precision}"
    _module_files(target, folder, CConfig(precision=precision, integrator=target.integrator))
    (folder / f"{target.module}_soak.c").write_text(render_soak(target, precision, bound))
    exe = folder / "soak"
    extra = FLOAT_FLAGS if precision == "float" else ()
    _run([cc, *STRICT_FLAGS, *extra, *HOST_FLAGS, f"-I{folder}",
          str(folder / f"{target.module}_soak.c"), str(folder / f"{target.module}.c"), "-o",
          str(exe), "-lm"], f"{compiler} on {target.module}'s soak harness")  # fmt: skip
    start = time.perf_counter()
    out = _run([str(exe), str(steps), str(seed)], f"{target.module}'s soak run")
    result, _ = _decode(target, out, "d", avr=False)
    result.seconds = time.perf_counter() - start
    return result


def avr_missing() -> str | None:
    """Why the AVR soak cannot run here (None: it can): avr-gcc, avr-nm, a host compiler and
    libsimavr's headers are needed."""
    for tool in ("avr-gcc", "avr-nm", "cc"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (Debian: gcc-avr avr-libc simavr libsimavr-dev)"
    if not _simavr_flags():
        return "libsimavr is not installed (Debian: simavr libsimavr-dev libelf-dev pkg-config)"
    return None


def _simavr_flags() -> list[str]:
    """The compiler flags of libsimavr (pkg-config's, else its Debian paths); empty when its
    headers are missing."""
    if shutil.which("pkg-config"):
        proc = subprocess.run(["pkg-config", "--cflags", "--libs", "simavr"],
                              capture_output=True, text=True)  # fmt: skip
        if proc.returncode == 0 and proc.stdout.split():
            return [*proc.stdout.split(), "-lelf"]
    if Path("/usr/include/simavr/sim_avr.h").is_file():
        return ["-I/usr/include/simavr", "-lsimavr", "-lelf"]
    return []


def _simavr_runner(workdir: Path) -> Path:
    """The libsimavr runner (a host executable), built once per work folder."""
    exe = Path(workdir) / "soak_simavr"
    if not exe.is_file():
        src = Path(workdir) / "modelgen_soak_simavr.c"
        src.write_text(render(SIMAVR_TEMPLATE, {"template": SIMAVR_TEMPLATE, "mcu": AVR_MCU,
                                                "paint": f"0x{PAINT:02X}"}))  # fmt: skip
        _run(["cc", *STRICT_FLAGS, "-Wno-pedantic", "-O2", str(src), "-o", str(exe),
              *_simavr_flags()], "cc on the simavr runner")  # fmt: skip
    return exe


def _bss_end(elf: Path) -> int:
    """The data address just past .bss (``__bss_end``): the bottom of the free RAM."""
    for line in _run(["avr-nm", str(elf)], "avr-nm").splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == "__bss_end":
            return int(parts[0], 16) & 0xFFFF  # avr-nm shows data at 0x800000 + address
    raise ModelgenError(f"{elf}: no __bss_end symbol")


def run_avr(target: SoakTarget, workdir: Path, steps: int, seed: int = SEED,
            bound: float = BOUND) -> SoakResult:  # fmt: skip
    """``steps`` steps of the ATmega2560 float build on libsimavr, the stack painted; the
    result's ``avr`` holds the stack the steps took (below the stack pointer before the first
    step), the whole program's stack peak, ``.data`` + ``.bss``, the RAM, the cycles per step
    and the manifest's stack figures (:func:`avr_stack_figures`)."""
    from modelgen.codegen.backends.c import CConfig
    from modelgen.codegen.targets import TARGETS, WARNING_FLAGS

    why = avr_missing()
    if why is not None:
        raise ModelgenError(f"the AVR soak needs the simulator: {why}")
    avr = TARGETS[AVR_MCU]
    folder = Path(workdir) / target.module / "avr"
    config = CConfig(precision="float", target=AVR_MCU, integrator=target.integrator)
    _module_files(target, folder, config)
    (folder / f"{target.module}_soak.c").write_text(render_soak(target, "float", bound))
    elf = folder / "soak.elf"
    _run(["avr-gcc", *WARNING_FLAGS, "-Wpedantic", *avr.flags, "-DMODELGEN_SOAK_AVR",
          f"-DSOAK_STEPS={int(steps)}L", f"-DSOAK_SEED={int(seed)}u", f"-I{folder}",
          str(folder / f"{target.module}_soak.c"), str(folder / f"{target.module}.c"), "-o",
          str(elf), "-lm"], f"avr-gcc on {target.module}'s soak firmware")  # fmt: skip
    bottom = _bss_end(elf)
    start = time.perf_counter()
    limit = AVR_CYCLES_PER_STEP * max(1, steps)
    out = _run([str(_simavr_runner(workdir)), str(elf), str(bottom), str(limit)],
               f"{target.module} on simavr")  # fmt: skip
    lines = dict(line.split(" ", 1) for line in out.strip().splitlines() if " " in line)
    if lines.get("state") != "done":
        raise ModelgenError(f"{target.module}: the soak firmware did not finish on simavr "
                            f"({lines.get('state', 'no state')})")  # fmt: skip
    result, sp = _decode(target, lines["bytes"], "f", avr=True)
    result.seconds = time.perf_counter() - start
    lowest, ramend = int(lines["lowest"]), int(lines["ramend"])
    result.avr = {
        "mcu": AVR_MCU,
        "ram_bytes": avr.ram_bytes,
        "data_bss_bytes": bottom - 0x200,  # the ATmega2560's RAM starts at 0x200
        "stack_peak_bytes": ramend + 1 - lowest,  # the whole program: start-up, main, steps
        "step_stack_bytes": sp + 1 - lowest,  # below the stack pointer of the first call
        "cycles_per_step": int(lines["cycles"]) / max(1, result.steps),
        "manifest_stack": avr_stack_figures(target, folder),
    }
    return result


def avr_stack_figures(target: SoakTarget, folder: Path) -> dict[str, int]:
    """The stack figures of the module's manifest entry for the ATmega2560 (each function's
    own frame, ``-fstack-usage``): the frame of the function the soak calls (``step``, or
    ``control`` without state), and that frame plus the largest frame of the module's other
    functions (what it calls one at a time; libm's and libgcc's frames are not counted)."""
    from modelgen.codegen.targets import TARGETS, measure_module

    sizes = measure_module(TARGETS[AVR_MCU], folder, target.module, "float")
    called = "step" if target.stateful else "control"
    others = [v.get("stack", 0) for k, v in sizes.items() if k not in (called, "init")]
    own = sizes[called]["stack"]
    deepest = max(others) if target.stateful and others else 0
    return {"function": called, "frame": own, "frame_plus_deepest_callee": own + deepest}
