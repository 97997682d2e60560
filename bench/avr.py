"""Benchmark: exact ATmega2560 cycle counts of the generated C, on simavr.

    python bench/avr.py [--json FILE] [--models NAME ...] [--controllers NAME ...]
                        [--functions NAME ...] [--no-firmware] [--fast-math BUDGET] [--quick]

``--quick`` counts a few rows (:data:`QUICK_ROWS` and the firmware step), a smoke run for CI.
``--fastmath-only`` counts only the certified fast-math functions of
``generated/modelgen_fastmath.c`` against avr-libc's (:func:`fastmath_cycles`; with
``--quick`` at one argument each), ``--record-fastmath`` writes their counts into the committed
table, which the generated header quotes. ``--fast-math BUDGET`` also counts every model
function built as ``modelgen build --fast-math BUDGET`` builds it, printed beside its libm row
(with ``--quick``, only :data:`QUICK_FAST_MATH_ROWS`).

Every model function (float build for ``--target atmega2560``, ``avr-gcc -Os``, parameters
prepared before the measured call) and every shipped controller's ``step`` with RK4 and with
Euler, plus the chapter 3 controller's Riccati right-hand side (``rhs_P``) and section 6.6's
firmware step (``thesis_6_6_pd_step``: both STA channels, the PD, the pulses), each in a
firmware of its own: the firmware writes 1 to GPIOR0, calls the function once, writes 2, then sends
its outputs' bytes through GPIOR1 and sleeps with interrupts off. A small C harness on
libsimavr runs it and reports the cycle counter at both marker writes; the simulator is
deterministic, so the count (between the two marker writes: the call with its argument set-up
and return) is exact and repeatable. The outputs are compared with the double-precision
numpy module on the same inputs (relative to the output's size, target 1e-5) and with the same
function compiled for the host in float (``-O2 -ffp-contract=off``): the number of entries
that differ and the largest difference in units in the last place (avr-libc's sin and cos are
not glibc's, so entries computed through them may differ by a few ulp).

Then the cycles of each float operation in the same harness (:func:`op_costs`) and, per
controller step, the operations it executes and the cycles they alone imply
(:func:`step_floors`).

Budgets (issue 20, float, -Os, 16 MHz): every controller's RK4 ``step`` <= 160,000 cycles
(a 100 Hz loop); the chapter 6 lateral vehicle's step <= 80,000, checked for section 6.6's
firmware (the PD the thesis ran), section 6.5's neuro-fuzzy RK4 step and appendix D's
backstepping RK4 step; the chapter 3 Riccati right-hand side <= 26,107 (the hand-written
figure).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from modelgen.codegen.backends.c import CConfig  # noqa: E402
from modelgen.codegen.backends.numpy import load_numpy_module  # noqa: E402
from modelgen.codegen.controllers import (  # noqa: E402
    build_targets,
    controller_functions,
    controller_structure,
)
from modelgen.codegen.integrators import tableau  # noqa: E402
from modelgen.codegen.render import (  # noqa: E402
    _default_parameters,
    _stateful_context,
    render_controller,
    render_model,
)
from modelgen.codegen.standard import STANDARD_FUNCTIONS, model_inputs  # noqa: E402
from modelgen.model.catalog import get_model, model_names  # noqa: E402

MCU = "atmega2560"
AVR_FLAGS = ("-std=c99", "-Os", f"-mmcu={MCU}", "-Wall", "-Wextra", "-Werror")
CYCLE_LIMIT = 50_000_000
BUDGETS = {"step_rk4": 160_000, "lateral_step": 80_000, "riccati_rhs": 26_107}
#: The chapter 6 lateral-vehicle steps held to the 80,000-cycle budget: section 6.6's firmware
#: (the PD the thesis ran on the vehicle), section 6.5's neuro-fuzzy controller (simulation
#: only in the thesis) and the appendix D backstepping controller (a stand-in).
LATERAL = (
    "thesis_6_6_pd_step",
    "thesis_6_5_neuro_fuzzy_step_rk4",
    "thesis_appD_backstepping_sta_step_rk4",
)
FIRMWARE_MODULE = "thesis_6_6_pd"
FIRMWARE_CASE = ("thesis-6.6", "pd_2d")
RICCATI = ("thesis_3_5_rde_stable", "rhs_P")
#: ``--quick``: these models, functions and controllers (and the firmware step), each counted
#: exactly as in a full run.
QUICK_ROWS = (["auv_lateral_2dof"], ["rhs"], ["thesis_3_5_rde_stable"])
#: ``--quick --fast-math BUDGET``: a model function with sin and cos calls, and no controller.
QUICK_FAST_MATH_ROWS = (["auv_earth_4dof"], ["rhs_jac_u"], [])

HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>

static avr_cycle_count_t marks[2];
static int n_marks = 0;

static void on_mark(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
    (void)addr; (void)param;
    if (n_marks < 2 && v == n_marks + 1) marks[n_marks++] = avr->cycle;
}

static void on_byte(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
    (void)avr; (void)addr; (void)param;
    printf("%02x", v);
}

int main(int argc, char **argv)
{
    elf_firmware_t fw = {0};
    avr_t *avr;
    int state;
    if (argc != 2 || elf_read_firmware(argv[1], &fw) != 0) return 2;
    avr = avr_make_mcu_by_name("atmega2560");
    if (!avr) return 2;
    avr_init(avr);
    avr->log = 0;
    avr_load_firmware(avr, &fw);
    avr_register_io_write(avr, 0x3E, on_mark, NULL);   /* GPIOR0 */
    avr_register_io_write(avr, 0x4A, on_byte, NULL);   /* GPIOR1 */
    printf("bytes ");
    do {
        state = avr_run(avr);
    } while (state != cpu_Done && state != cpu_Crashed && avr->cycle < CYCLE_LIMIT);
    printf("\n");
    if (state == cpu_Crashed || n_marks != 2) return 3;
    printf("cycles %llu\n", (unsigned long long)(marks[1] - marks[0]));
    return 0;
}
"""

FIRMWARE = r"""
#include <string.h>
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>
#include "{module}.h"

{decls}

static void send(const void *data, unsigned n)
{{
    const unsigned char *b = (const unsigned char *)data;
    unsigned i;
    for (i = 0; i < n; ++i) GPIOR1 = b[i];
}}

int main(void)
{{
    int status;
{setup}
    GPIOR0 = 1;
    status = {call};
    GPIOR0 = 2;
{send}
    send(&status, sizeof status);
    cli();
    sleep_enable();
    sleep_cpu();
    return 0;
}}
"""

HOST_MAIN = r"""
#include <stdio.h>
#include <string.h>
#include "{module}.h"

{decls}

static void send(const void *data, unsigned n)
{{
    const unsigned char *b = (const unsigned char *)data;
    unsigned i;
    for (i = 0; i < n; ++i) printf("%02x", b[i]);
}}

int main(void)
{{
    int status;
{setup}
    status = {call};
    printf("bytes ");
{send}
    send(&status, sizeof status);
    printf("\n");
    return 0;
}}
"""


def _floats(values) -> str:
    return ", ".join(f"{float(np.float32(v))!r}f" for v in values) or "0.0f"


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def build_harness(work: Path) -> Path:
    """The libsimavr harness (host executable)."""
    src = work / "harness.c"
    src.write_text(HARNESS.replace("CYCLE_LIMIT", str(CYCLE_LIMIT)))
    exe = work / "harness"
    flags = _run(["pkg-config", "--cflags", "--libs", "simavr"]).stdout.split() or ["-lsimavr"]
    proc = _run(["cc", "-O2", str(src), "-o", str(exe), *flags, "-lelf"])
    if proc.returncode != 0:
        raise SystemExit(f"bench/avr.py: cannot build the simavr harness: {proc.stderr.strip()}")
    return exe


class Case:
    """One measured call: the module's files, C declarations, set-up, the call and its
    outputs (name, size), and the double-precision reference of the outputs."""

    def __init__(
        self, name: str, module: str, files: dict[str, str], decls: str, setup: str, call: str,
        outputs: list[tuple[str, int]], reference: np.ndarray,
    ) -> None:  # fmt: skip
        self.name, self.module, self.files = name, module, files
        self.decls, self.setup, self.call = decls, setup, call
        self.outputs, self.reference = outputs, reference
        self.post = ""  # C run after the second marker, before the outputs are sent
        self.per_output = False  # the error relative to each output's size, not the whole's

    def write(self, folder: Path, template: str) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        for rel, text in self.files.items():
            if rel.endswith((".c", ".h")) and not rel.endswith("main.c"):
                (folder / Path(rel).name).write_text(text)
        send = self.post + "\n".join(f"    send({o}, sizeof {o});" for o, _ in self.outputs)
        main = folder / "bench_main.c"
        main.write_text(template.format(module=self.module, decls=self.decls, setup=self.setup,
                                        call=self.call, send=send))  # fmt: skip
        return main


def _decode(hex_bytes: str, outputs: list[tuple[str, int]]) -> tuple[np.ndarray, int]:
    raw = bytes.fromhex(hex_bytes)
    n = sum(size for _, size in outputs)
    vals = np.frombuffer(raw[: 4 * n], dtype="<f4").astype(np.float64)
    status = int.from_bytes(raw[4 * n :], "little", signed=True)
    return vals, status


def _ulps(a: np.ndarray, b: np.ndarray) -> int:
    ia = np.frombuffer(a.astype("<f4").tobytes(), dtype="<i4").astype(np.int64)
    ib = np.frombuffer(b.astype("<f4").tobytes(), dtype="<i4").astype(np.int64)
    return int(np.max(np.abs(ia - ib))) if ia.size else 0


def measure(case: Case, work: Path, harness: Path) -> dict:
    """Cycles on the simulated ATmega2560, and the outputs against the references."""
    folder = work / case.name
    main = case.write(folder / "avr", FIRMWARE)
    elf = folder / "fw.elf"
    # a fast-math build's module calls modelgen_fastmath.c, which Case.write put beside it
    extra = [str(p) for p in [main.parent / "modelgen_fastmath.c"] if p.is_file()]
    proc = _run(["avr-gcc", *AVR_FLAGS, f"-I{main.parent}", str(main),
                 str(main.parent / f"{case.module}.c"), *extra, "-o", str(elf),
                 "-lm"])  # fmt: skip
    if proc.returncode != 0:
        raise SystemExit(f"bench/avr.py: avr-gcc failed on {case.name}:\n{proc.stderr}")
    run = _run([str(harness), str(elf)])
    if run.returncode != 0:
        raise SystemExit(f"bench/avr.py: {case.name}: simulation failed ({run.returncode})")
    lines = dict(line.split(" ", 1) for line in run.stdout.strip().splitlines())
    avr_out, avr_status = _decode(lines["bytes"].strip(), case.outputs)
    host_main = case.write(folder / "host", HOST_MAIN)
    exe = folder / "host_exe"
    extra = [str(p) for p in [host_main.parent / "modelgen_fastmath.c"] if p.is_file()]
    proc = _run(["cc", "-std=c99", "-O2", "-ffp-contract=off", f"-I{host_main.parent}",
                 str(host_main), str(host_main.parent / f"{case.module}.c"), *extra, "-o",
                 str(exe), "-lm"])  # fmt: skip
    if proc.returncode != 0:
        raise SystemExit(f"bench/avr.py: host build failed on {case.name}:\n{proc.stderr}")
    host = _run([str(exe)], check=True).stdout.split(" ", 1)[1].strip()
    host_out, _ = _decode(host, case.outputs)
    err = 0.0
    start = 0
    for _, size in case.outputs if case.per_output else [("all", case.reference.size)]:
        ref, got = case.reference[start : start + size], avr_out[start : start + size]
        start += size
        if size:
            scale = max(1.0, float(np.max(np.abs(ref))))
            err = max(err, float(np.max(np.abs(got - ref))) / scale)
    return {
        "cycles": int(lines["cycles"]),
        "status": avr_status,
        "rel_err_vs_double": err,
        "host_float_entries_differing": int(np.sum(avr_out != host_out)),
        "host_float_max_ulp": _ulps(avr_out, host_out),
    }


def model_cases(name: str, functions, fast_math: float | None = None) -> list[Case]:
    """The model's functions, parameters prepared before the measured call; with
    ``fast_math`` (a budget) built as ``modelgen build --fast-math`` builds them, each row's
    name suffixed with :func:`fast_suffix`."""
    from modelgen.codegen.fastmath.render import render_fastmath

    model = get_model(name)
    out = render_model(model, CConfig(precision="float", target=MCU, fast_math=fast_math))
    if fast_math is not None:
        out.files.update(render_fastmath())
    mod = _numpy(out.files, name)
    _, p_values = _default_parameters(model)
    args = {}
    for a in model_inputs(model):
        start, step = {"x": (0.1, 0.05), "u": (1.0, 0.5), "d": (0.0, 0.0)}.get(a.name, (1.5, 0.25))
        vals = [start + step * k for k in range(a.size)]
        if a.name == "p" and p_values is not None:
            vals = [float(v) for v in p_values]
        args[a.name] = np.array(vals, dtype=np.float32).astype(np.float64)
    cases = []
    real = f"{name}_real"
    for fn in STANDARD_FUNCTIONS:
        if (fn == "rhs_jac_u" and not model.inputs) or (functions and fn not in functions):
            continue
        ref = np.asarray(getattr(mod, fn)(*args.values()), dtype=float).reshape(-1)
        decls = "\n".join(f"static {real} {k}[{len(v)}] = {{{_floats(v)}}};"
                          for k, v in args.items())  # fmt: skip
        decls += f"\nstatic {real} out[{ref.size}];"
        setup, call_args = "", [k for k in args]
        if "p" in args:
            decls += f"\nstatic {name}_params_t prm;"
            setup = f"    if ({name}_prepare(p, &prm) != 0) return 1;"
            call_args = ["&prm" if k == "p" else k for k in call_args]
        call = f"{name}_{fn}({', '.join([*call_args, 'out'])})"
        row = f"{name}_{fn}" + ("" if fast_math is None else fast_suffix(fast_math))
        cases.append(Case(row, name, out.files, decls, setup, call,
                          [("out", ref.size)], ref))  # fmt: skip
    return cases


def fast_suffix(budget: float) -> str:
    """The suffix of a row built with ``--fast-math budget``."""
    return f"_fast_math_{budget:g}"


def print_fast_math(rows: dict[str, dict], budget: float) -> None:
    """Each model function's cycles with libm and with ``--fast-math budget``, side by side."""
    suffix = fast_suffix(budget)
    print(f"{'function (--fast-math ' + format(budget, 'g') + ')':48s} {'libm':>9s} "
          f"{'fast':>9s} {'ratio':>6s} {'rel.err':>8s}")  # fmt: skip
    for name, r in rows.items():
        base = rows.get(name[: -len(suffix)]) if name.endswith(suffix) else None
        if base is not None:
            print(
                f"{name[: -len(suffix)]:48s} {base['cycles']:9d} {r['cycles']:9d} "
                f"{r['cycles'] / base['cycles']:6.2f} {r['rel_err_vs_double']:8.1e}"
            )


def _numpy(files: dict[str, str], module: str):
    tmp = Path(tempfile.mkdtemp(prefix="mg-avr-np-"))
    path = tmp / f"{module}.py"
    path.write_text(next(t for r, t in files.items() if r.endswith(f"{module}.py")))
    return load_numpy_module(path)


def controller_cases(module: str, integrators=("rk4", "euler"), with_riccati=True) -> list[Case]:
    """The controller's ``step`` per integrator (and the chapter 3 ``rhs_P``)."""
    recipe = build_targets()[module]
    ctrl = controller_structure(recipe)
    examples = {k: np.array(v, dtype=np.float32).astype(np.float64)
                for k, v in ctrl.example_inputs().items()}  # fmt: skip
    cases = []
    real = f"{module}_real"
    for integ in integrators:
        out = render_controller(recipe, CConfig(precision="float", target=MCU, integrator=integ))
        st = _stateful_context(ctrl, tableau(integ), "f")
        if st is None:
            continue
        mod = _numpy(out.files, module)
        params = {p["name"]: examples[p["name"]] for p in st["params"]}
        params.update({b["initial"]: examples[b["name"]] for b in st["blocks"]})
        signals = {s["name"]: examples[s["name"]] for s in st["signals"]}
        dt = 0.01
        state = mod.init(params)
        u = np.asarray(mod.step(state, params, *signals.values(), dt), dtype=float).reshape(-1)
        ref = np.concatenate([u] + [np.asarray(state[b["name"]], dtype=float).reshape(-1)
                                    for b in st["blocks"]])  # fmt: skip
        decls = "\n".join(f"static const {real} {k}[{len(v)}] = {{{_floats(v)}}};"
                          for k, v in signals.items())  # fmt: skip
        decls += f"\nstatic {module}_state_t state;\nstatic {module}_params_t params;"
        decls += f"\nstatic {real} u[{st['output']['size']}];"
        setup = "\n".join(
            f"    {{ static const {real} v[] = {{{_floats(v)}}}; "
            f"memcpy(params.{k}, v, sizeof v); }}"
            for k, v in params.items()
        )
        setup += f"\n    {module}_init(&state, &params);"
        call = (f"{module}_step(&state, &params, {', '.join(signals)}, "
                f"{float(np.float32(dt))!r}f, u)")  # fmt: skip
        outs = [("u", st["output"]["size"])] + [(f"state.{b['name']}", b["size"])
                                                for b in st["blocks"]]  # fmt: skip
        cases.append(Case(f"{module}_step_{integ}", module, out.files, decls, setup, call,
                          outs, ref))  # fmt: skip
        if with_riccati and (module, "rhs_P") == RICCATI and integ == integrators[0]:
            fn = next(f for f in controller_functions(recipe) if f.name == "rhs_P")
            vals = {a.name: examples[a.name] for a in fn.inputs}
            r = np.asarray(mod.rhs_P(*vals.values()), dtype=float).reshape(-1)
            d2 = "\n".join(f"static const {real} {k}[{len(v)}] = {{{_floats(v)}}};"
                           for k, v in vals.items())  # fmt: skip
            d2 += f"\nstatic {real} out[{r.size}];"
            cases.append(Case(f"{module}_rhs_P", module, out.files, d2, "",
                              f"{module}_rhs_P({', '.join([*vals, 'out'])})", [("out", r.size)],
                              r))  # fmt: skip
    return cases


def _f32_law(law):
    """The sampled law with every number rounded to float, as the firmware holds them."""
    f = lambda v: float(np.float32(v))  # noqa: E731
    comp = lambda c: replace(c, c1=f(c.c1), c2=f(c.c2), k_pos=f(c.k_pos), k_neg=f(c.k_neg))  # noqa: E731
    return replace(law, kp=tuple(map(f, law.kp)), kd=tuple(map(f, law.kd)), k1=f(law.k1),
                   k2=f(law.k2), b=tuple(map(f, law.b)), dt=f(law.dt), comp_x=comp(law.comp_x),
                   comp_z=comp(law.comp_z), share_x=f(law.share_x))  # fmt: skip


def firmware_cases(sta: tuple[str, str] = ("explicit", "sigmoid")) -> list[Case]:
    """Section 6.6's firmware ``*_step`` (the law the thesis ran on the vehicle): both STA
    channels over one sample (RK4 sub-steps by the documented rule), the PD forces and the
    integer pulses, with the numbers of thesis-6.6 case ``pd_2d`` on its rig (loop rate,
    instruments' sigmoid slopes, thruster curve). The STA state is mid-run (gamma1 near the
    measurement, gamma2 a velocity), not the zeros of ``*_init``; the reference is
    :class:`~modelgen.controllers.pd_deadzone.SampledLaw` in double on the float numbers.
    ``sta`` is the STA's (sta_discretisation, sta_form); a case other than the explicit
    default is named ``*_step_<discretisation>_<form>``."""
    from modelgen.codegen.firmware import FIRMWARE_DIR, render_firmware
    from modelgen.controllers.scenario import load_scenario
    from modelgen.verify.experiment import case_law, rig

    sc = load_scenario(FIRMWARE_CASE[0])
    lw = _f32_law(case_law(sc, sc.case(FIRMWARE_CASE[1]), rig(sc)))
    lw = replace(lw, discretisation=sta[0], form=sta[1])
    m = FIRMWARE_MODULE
    meas, r, rd = (np.float32(v).astype(float) for v in ([-0.42, 0.31], [-1.14, 0.5], [0.0, 0.0]))
    gamma = np.float32([[-0.415, 0.06], [0.305, -0.04]]).astype(float)
    g, force, pwm = lw.step(gamma.copy(), meas, r, rd)
    ref = np.concatenate([force, pwm.astype(float), g.reshape(-1)])
    files = {k: v for k, v in render_firmware().items() if k.startswith(f"{FIRMWARE_DIR}/{m}/")}
    real = f"{m}_real"
    decls = (f"static const {real} meas[2] = {{{_floats(meas)}}};\n"
             f"static const {real} r[2] = {{{_floats(r)}}};\n"
             f"static const {real} rd[2] = {{{_floats(rd)}}};\n"
             f"static {m}_state_t state;\nstatic {m}_params_t params;\n"
             f"static {real} force[2];\nstatic uint16_t pwm[3];\n"
             f"static {real} pwmf[3];")  # fmt: skip
    lines = []
    comps = (lw.comp_x, lw.comp_z)
    for c in range(2):
        sp_ = f"params.sta[{c}]"
        lines += [f"{sp_}.k1 = {_floats([lw.k1])}; {sp_}.k2 = {_floats([lw.k2])};",
                  f"{sp_}.b = {_floats([lw.b[c]])}; {sp_}.dt = {_floats([lw.dt])};",
                  f"{sp_}.substeps = {m}_sta_substeps({sp_}.k1, {sp_}.k2, {sp_}.b, {sp_}.dt);",
                  # the implicit update has no sub-steps: the rule's count is not its own
                  f"if ({sp_}.substeps != {lw.substeps[c]}u) return 1;" if lw.method == 0 else "",
                  f"{sp_}.method = {lw.method}u;",
                  f"params.esc[{c}].c1 = {_floats([comps[c].c1])}; "
                  f"params.esc[{c}].c2 = {_floats([comps[c].c2])};",
                  f"params.esc[{c}].k_pos = {_floats([comps[c].k_pos])}; "
                  f"params.esc[{c}].k_neg = {_floats([comps[c].k_neg])};",
                  f"params.esc[{c}].lo = {int(comps[c].esc_range[0])}u; "
                  f"params.esc[{c}].hi = {int(comps[c].esc_range[1])}u;",
                  f"params.kp[{c}] = {_floats([lw.kp[c]])}; "
                  f"params.kd[{c}] = {_floats([lw.kd[c]])};",
                  f"params.on[{c}] = {int('xz'[c] in lw.axes)}u;",
                  f"{m}_sta_init(&state.sta[{c}], {_floats(gamma[c])});"]  # fmt: skip
    lines.append(f"params.share_x = {_floats([lw.share_x])};")
    setup = "\n".join(f"    {line}" for line in lines)
    call = f"({m}_step(&state, &params, meas, r, rd, force, pwm), 0)"
    tail = "" if sta == ("explicit", "sigmoid") else f"_{sta[0]}_{sta[1]}"
    case = Case(f"{m}_step{tail}", m, files, decls, setup, call,
                [("force", 2), ("pwmf", 3), ("state.sta", 4)], ref)  # fmt: skip
    case.post = "    { int i; for (i = 0; i < 3; ++i) pwmf[i] = (" + real + ")pwm[i]; }\n"
    case.per_output = True  # pulses of ~1500 us would hide a force error
    return [case]


OP_FIRMWARE = r"""
#include <math.h>
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>

volatile float a = {a}f, b = {b}f, r;

int main(void)
{{
    float x = a, y = b, z;
    GPIOR0 = 1;
    __asm__ __volatile__("" : "+r"(x), "+r"(y));
    z = {expr};
    __asm__ __volatile__("" : "+r"(z));
    GPIOR0 = 2;
    r = z;
    cli();
    sleep_enable();
    sleep_cpu();
    return 0;
}}
"""

#: One soft-float operation each, on operands of a typical size (a = 0.7391, b = 1.2345):
#: the floor arguments of docs/codegen.md. "copy" is the markers' own cost, subtracted.
OPS = {"copy": "x", "fadd": "x + y", "fmul": "x * y", "fdiv": "x / y", "sqrtf": "sqrtf(x)",
       "expf": "expf(x)", "tanhf": "tanhf(x)", "sinf": "sinf(x)", "cosf": "cosf(x)",
       "fabsf": "fabsf(x)", "fminf": "fminf(x, y)", "fmaxf": "fmaxf(x, y)"}  # fmt: skip


def op_costs(work: Path, harness: Path) -> dict[str, int]:
    """Cycles of each float operation of :data:`OPS` on the simulated ATmega2560 (avr-gcc -Os,
    avr-libc), the markers' cost subtracted."""
    raw = {}
    for name, expr in OPS.items():
        src = work / f"op_{name}.c"
        src.write_text(OP_FIRMWARE.format(a="0.7391", b="1.2345", expr=expr))
        elf = work / f"op_{name}.elf"
        proc = _run(["avr-gcc", *AVR_FLAGS, str(src), "-o", str(elf), "-lm"])
        if proc.returncode != 0:
            raise SystemExit(f"bench/avr.py: avr-gcc failed on the {name} probe:\n{proc.stderr}")
        run = _run([str(harness), str(elf)])
        lines = dict(line.split(" ", 1) for line in run.stdout.strip().splitlines())
        raw[name] = int(lines["cycles"])
    return {k: v - raw["copy"] for k, v in raw.items() if k != "copy"}


FASTMATH_FIRMWARE = r"""
#include <math.h>
#include <stdint.h>
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>
#include "modelgen_fastmath.h"

volatile float a = {a}f, r;
volatile uint8_t st;

int main(void)
{{
    float x = a, z;
    uint8_t status = 0;
    GPIOR0 = 1;
    __asm__ __volatile__("" : "+r"(x));
    z = {expr};
    __asm__ __volatile__("" : "+r"(z));
    GPIOR0 = 2;
    r = z;
    st = status;
    {{
        const unsigned char *b = (const unsigned char *)&z;
        unsigned i;
        for (i = 0; i < sizeof z; ++i) GPIOR1 = b[i];
        GPIOR1 = status;
    }}
    cli();
    sleep_enable();
    sleep_cpu();
    return 0;
}}
"""

#: Each generated fast-math function (generated/modelgen_fastmath.c) against avr-libc's at the
#: same arguments (the reciprocal against a division 1.0f / x), and the issue's target:
#: tanh <= 1,150 and exp <= 1,000 cycles, sqrt and the reciprocal no slower than avr-libc.
FASTMATH = {
    "tanh": ("tanhf(x)", (0.7391, 2.5, -0.05, 6.0), 1150),
    "exp": ("expf(x)", (0.7391, -3.2, 10.5, 50.0), 1000),
    "sin": ("sinf(x)", (0.7391, 2.5, -3.0), None),
    "cos": ("cosf(x)", (0.7391, 2.5, -3.0), None),
    "sqrt": ("sqrtf(x)", (0.7391, 2.5, 1234.5), "libm"),
    "recip": ("1.0f / x", (0.7391, -2.5, 1234.5), "libm"),
}


def _probe_cycles(work: Path, harness: Path, name: str, source: str, extra=()) -> int:
    """The cycles between the probe's markers."""
    return _probe(work, harness, name, source, extra)[0]


def _probe(work: Path, harness: Path, name: str, source: str, extra=()) -> tuple[int, str]:
    """The cycles between the probe's markers and the bytes it sent (hex)."""
    src = work / f"{name}.c"
    src.write_text(source)
    elf = work / f"{name}.elf"
    proc = _run(["avr-gcc", *AVR_FLAGS, f"-I{work}", str(src), *map(str, extra), "-o", str(elf),
                 "-lm"])  # fmt: skip
    if proc.returncode != 0:
        raise SystemExit(f"bench/avr.py: avr-gcc failed on {name}:\n{proc.stderr}")
    run = _run([str(harness), str(elf)])
    if run.returncode != 0:
        raise SystemExit(f"bench/avr.py: {name}: simulation failed ({run.returncode})")
    lines = dict(line.split(" ", 1) for line in run.stdout.strip().splitlines())
    return int(lines["cycles"]), lines["bytes"].strip()


def _host_fastmath(folder: Path):
    """The same generated functions compiled for the host (a ctypes library)."""
    import ctypes

    from modelgen.codegen.compile import compile_shared

    so = compile_shared([folder / "modelgen_fastmath.c"], folder / "libfm_host.so",
                        precision="float", extra_flags=("-O2", "-ffp-contract=off"))  # fmt: skip
    return ctypes.CDLL(str(so))


def _host_bytes(lib, name: str, x: float) -> str:
    import ctypes

    fn = getattr(lib, f"modelgen_fm_{name}f")
    fn.restype, fn.argtypes = ctypes.c_float, [ctypes.c_float, ctypes.POINTER(ctypes.c_uint8)]
    st = ctypes.c_uint8(0)
    y = fn(x, ctypes.byref(st))
    return (np.float32(y).tobytes() + bytes([st.value])).hex()


def fastmath_cycles(work: Path, harness: Path, names=None, quick: bool = False) -> dict[str, dict]:
    """Per fast-math function: its cycles and avr-libc's at each argument of :data:`FASTMATH`
    (the markers' cost subtracted), the largest of each, the target met or not, and whether
    the simulated ATmega2560 returned the very bits (and status) of the host build. ``quick``:
    the first argument of each only."""
    from modelgen.codegen.fastmath.render import render_fastmath

    fm = work / "fastmath"
    fm.mkdir(exist_ok=True)
    for rel, text in render_fastmath().items():
        (fm / rel).write_text(text)
    obj = fm / "modelgen_fastmath.o"
    proc = _run(["avr-gcc", *AVR_FLAGS, "-c", str(fm / "modelgen_fastmath.c"), "-o", str(obj)])
    if proc.returncode != 0:
        raise SystemExit(f"bench/avr.py: avr-gcc failed on modelgen_fastmath.c:\n{proc.stderr}")
    copy = _probe_cycles(fm, harness, "fm_copy", FASTMATH_FIRMWARE.format(a="0.7391", expr="x"))
    host = _host_fastmath(fm)
    out = {}
    for name, (libm, args, target) in FASTMATH.items():
        if names and name not in names:
            continue
        fast, lib, same = [], [], True
        args = args[:1] if quick else args
        for i, x in enumerate(args):
            lit = repr(float(np.float32(x)))
            call = f"modelgen_fm_{name}f(x, &status)"
            cycles, sent = _probe(
                fm, harness, f"fm_{name}_{i}", FASTMATH_FIRMWARE.format(a=lit, expr=call), [obj]
            )
            fast.append(cycles - copy)
            same = same and sent == _host_bytes(host, name, float(np.float32(x)))
            lib.append(
                _probe_cycles(
                    fm, harness, f"lm_{name}_{i}", FASTMATH_FIRMWARE.format(a=lit, expr=libm)
                )
                - copy
            )
        limit = max(lib) if target == "libm" else target
        out[name] = {"args": list(args), "cycles": fast, "avr_libc": lib, "max": max(fast),
                     "avr_libc_max": max(lib), "target": limit, "avr_equals_host": same,
                     "met": None if limit is None else max(fast) <= limit}  # fmt: skip
    return out


def record_fastmath(rows: dict[str, dict]) -> None:
    """Each function's largest cycle count (and its argument) into ``table.json``'s
    ``avr_cycles``, with the compiler's version and flags."""
    from modelgen.codegen.fastmath import TABLE_PATH
    from modelgen.codegen.fastmath.derive import dump_table

    table = json.loads(TABLE_PATH.read_text())
    version = _run(["avr-gcc", "-dumpversion"]).stdout.strip()
    table["avr_cycles"] = {
        name: {"cycles": r["max"], "x": r["args"][r["cycles"].index(r["max"])],
               "avr_libc": r["avr_libc_max"],
               "compiler": f"avr-gcc {version} -Os"}
        for name, r in rows.items()
    }  # fmt: skip
    TABLE_PATH.write_text(dump_table(table))


def print_fastmath(rows: dict[str, dict]) -> None:
    """The fast-math functions against avr-libc, side by side."""
    print(f"{'fast-math':10s} {'cycles':>7s} {'avr-libc':>8s} {'ratio':>6s} {'target':>7s}  "
          "per argument (fast/avr-libc)")  # fmt: skip
    for name, r in rows.items():
        per = ", ".join(
            f"{x:g}: {c}/{lc}"
            for x, c, lc in zip(r["args"], r["cycles"], r["avr_libc"], strict=True)
        )
        verdict = "" if r["met"] is None else ("met" if r["met"] else "NOT MET")
        verdict += "" if r["avr_equals_host"] else " (AVR result differs from the host's)"
        target = "-" if r["target"] is None else str(r["target"])
        print(
            f"{name:10s} {r['max']:7d} {r['avr_libc_max']:8d} "
            f"{r['max'] / r['avr_libc_max']:6.2f} {target:>7s}  {per}  {verdict}"
        )


_CALLS = {sp_name: probe for sp_name, probe in (("sqrt", "sqrtf"), ("exp", "expf"),
          ("tanh", "tanhf"), ("sin", "sinf"), ("cos", "cosf"), ("Abs", "fabsf"),
          ("Min", "fminf"), ("Max", "fmaxf"))}  # fmt: skip


def _kinds(programs) -> dict[str, int]:
    """Additions, multiplications, divisions and each elementary call of ``programs``, as
    the op counts of :mod:`modelgen.codegen.program` count them (``x**k`` as k-1 products);
    a sqrt printed as ``sqrtf`` and its division as ``1/sqrtf``."""
    import sympy as sp

    from modelgen.codegen.program import count_ops

    out = {"fadd": 0, "fmul": 0, "fdiv": 0}
    for prog in programs:
        exprs = [a.expr for a in prog.assignments] + [st.expr for st in prog.stores]
        for e in exprs:
            c = count_ops(e)
            out["fadd"] += c.add
            out["fmul"] += c.mul
            out["fdiv"] += c.div
            for node in sp.preorder_traversal(e):
                name = type(node).__name__
                if isinstance(node, sp.Pow) and abs(node.exp) == sp.S.Half:
                    name = "sqrt"
                if name in _CALLS:
                    out[_CALLS[name]] = out.get(_CALLS[name], 0) + 1
    return out


def step_floors(modules, ops: dict[str, int], integrator: str = "rk4") -> dict[str, dict]:
    """Per controller ``step``: the operations it executes (the staged programs once or once
    per stage, or the functions it calls), and the floor they imply at this harness' cost of
    each float operation (no loads, stores, calls or stage updates counted)."""
    from modelgen.codegen.render import _programs, _staged

    out = {}
    method = tableau(integrator)
    for module in modules:
        recipe = build_targets()[module]
        ctrl = controller_structure(recipe)
        st = _stateful_context(ctrl, method, "f")
        if st is None:
            continue
        fns = controller_functions(recipe)
        progs = {p.name: p for p in _programs(module, fns)}
        staged, _ = _staged(
            fns,
            list(progs.values()),
            st,
            method,
            CConfig(precision="float", target=MCU, integrator=integrator),
        )
        if staged is not None:
            runs = [staged.invariants, staged.first] + [staged.stage] * (method.stages - 1)
        else:
            runs = [progs[st["control"]]] + [progs[r["function"]] for r in st["rhs"]] * (
                method.stages
            )
        kinds = _kinds(runs)
        floor = sum(n * ops.get(k, 0) for k, n in kinds.items())
        out[f"{module}_step_{integrator}"] = {"staged": staged is not None, "ops": kinds,
                                              "floor_cycles": floor}  # fmt: skip
    return out


def budgets(rows: dict[str, dict]) -> dict[str, dict]:
    """Each budget of the issue, met or not, from this run's counts."""
    out = {}
    rk4 = {k: v["cycles"] for k, v in rows.items() if k.endswith("_step_rk4")}
    if rk4:
        over = sorted(f"{k} {c}" for k, c in rk4.items() if c > BUDGETS["step_rk4"])
        out["every_rk4_step<=160000"] = {
            "met": not over,
            "detail": "over: " + (", ".join(over) or "none"),
        }
    for name in LATERAL:
        if name in rows:
            c = rows[name]["cycles"]
            out[f"{name}<=80000"] = {"met": c <= BUDGETS["lateral_step"], "detail": f"{c} cycles"}
    ric = rows.get(f"{RICCATI[0]}_rhs_P")
    if ric:
        out["ch3_riccati_rhs<=26107"] = {"met": ric["cycles"] <= BUDGETS["riccati_rhs"],
                                         "detail": f"{ric['cycles']} cycles"}  # fmt: skip
    return out


#: The implicit STA rows (docs/thrusters.md, "Implicit STA"): (sta_discretisation, sta_form).
STA_VARIANTS = (("implicit", "sigmoid"), ("implicit", "sign"))
#: Issue 30's target for section 6.6's firmware step (with fast math and the implicit STA).
FIRMWARE_TARGET = 40_000


def implicit_sta_cases() -> list[Case]:
    """Section 6.6's firmware step with each implicit STA of :data:`STA_VARIANTS`."""
    return [c for v in STA_VARIANTS for c in firmware_cases(v)]


def implicit_sta_budgets(rows: dict[str, dict]) -> dict[str, dict]:
    """Each implicit firmware row against :data:`FIRMWARE_TARGET`, with its ratio to the
    explicit row of the same run."""
    base = rows.get(f"{FIRMWARE_MODULE}_step")
    out = {}
    for d, f in STA_VARIANTS:
        r = rows.get(f"{FIRMWARE_MODULE}_step_{d}_{f}")
        if r is None:
            continue
        ratio = f", {r['cycles'] / base['cycles']:.3f} x explicit" if base else ""
        out[f"{FIRMWARE_MODULE}_step_{d}_{f}<={FIRMWARE_TARGET}"] = {
            "met": r["cycles"] <= FIRMWARE_TARGET,
            "detail": f"{r['cycles']} cycles{ratio}",
        }
    return out


def main() -> int:
    """Measure, print the table and the budgets, optionally write --json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--models", nargs="*", default=None, help="default: the catalog")
    ap.add_argument("--controllers", nargs="*", default=None, help="default: every shipped one")
    ap.add_argument("--functions", nargs="*", default=None, help="model functions (default all)")
    ap.add_argument("--no-firmware", action="store_true", help="skip section 6.6's firmware step")
    ap.add_argument("--no-fastmath", action="store_true",
                    help="skip the fast-math functions against avr-libc")  # fmt: skip
    ap.add_argument("--fastmath-only", action="store_true",
                    help="only the fast-math functions against avr-libc")  # fmt: skip
    ap.add_argument("--record-fastmath", action="store_true",
                    help="write the fast-math cycles into the committed table (the generated "
                    "header quotes them; run `modelgen build` after)")  # fmt: skip
    ap.add_argument("--fast-math", type=float, default=None, metavar="BUDGET",
                    help="also count each model function built with `modelgen build "
                    "--fast-math BUDGET`, beside its libm build")  # fmt: skip
    ap.add_argument(
        "--quick",
        action="store_true",
        help="a few rows (QUICK_ROWS) and the firmware step: a smoke run",
    )
    args = ap.parse_args()
    if args.quick:
        args.models, args.functions, args.controllers = QUICK_ROWS
    if args.quick and args.fast_math is not None:  # one function with certified calls, both ways
        args.models, args.functions, args.controllers = QUICK_FAST_MATH_ROWS
        args.no_firmware = args.no_fastmath = True
    if args.fastmath_only:
        args.models, args.controllers, args.no_firmware = [], [], True
    for tool in ("avr-gcc", "pkg-config", "cc"):
        if shutil.which(tool) is None:
            raise SystemExit(f"bench/avr.py needs {tool} (Debian: gcc-avr avr-libc simavr "
                             "libsimavr-dev libelf-dev pkg-config)")  # fmt: skip
    models = model_names() if args.models is None else args.models
    ctrls = list(build_targets()) if args.controllers is None else args.controllers
    rows: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="mg-avr-") as tmp:
        work = Path(tmp)
        harness = build_harness(work)
        cases = [c for m in models for c in model_cases(m, args.functions)]
        if args.fast_math is not None:
            cases += [c for m in models for c in model_cases(m, args.functions, args.fast_math)]
        cases += [c for m in ctrls for c in controller_cases(m)]
        if not args.no_firmware:
            cases += firmware_cases() + implicit_sta_cases()
        for case in cases:
            rows[case.name] = measure(case, work, harness)
            print(f"  {case.name}: {rows[case.name]['cycles']} cycles", file=sys.stderr)
        ops = op_costs(work, harness)
        fastmath = {} if args.no_fastmath else fastmath_cycles(work, harness, quick=args.quick)
    floors = step_floors(ctrls, ops)
    result = {"mcu": MCU, "flags": list(AVR_FLAGS), "rows": rows,
              "budgets": {**budgets(rows), **implicit_sta_budgets(rows)},
              "op_cycles": ops, "step_floors": floors, "fastmath": fastmath}  # fmt: skip
    print("float operation cycles: " + ", ".join(f"{k} {v}" for k, v in ops.items()))
    for name, f in floors.items():
        kinds = ", ".join(f"{n} {k}" for k, n in f["ops"].items() if n)
        print(f"floor {name}: {f['floor_cycles']} cycles from {kinds}"
              f"{' (staged)' if f['staged'] else ''}")  # fmt: skip
    print(f"{'function':48s} {'cycles':>9s} {'ms@16MHz':>8s} {'rel.err':>8s} "
          f"{'!=host':>6s} {'ulp':>5s}")  # fmt: skip
    for name, r in rows.items():
        print(f"{name:48s} {r['cycles']:9d} {r['cycles'] / 16e3:8.3f} "
              f"{r['rel_err_vs_double']:8.1e} {r['host_float_entries_differing']:6d} "
              f"{r['host_float_max_ulp']:5d}")  # fmt: skip
    for key, b in result["budgets"].items():
        print(f"budget {key:34s} {'met' if b['met'] else 'NOT MET':8s} {b['detail']}")
    if args.fast_math is not None:
        print_fast_math(rows, args.fast_math)
    if fastmath:
        print_fastmath(fastmath)
    if args.record_fastmath and fastmath:
        record_fastmath(fastmath)
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
