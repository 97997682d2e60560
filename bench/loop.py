"""Benchmark: the generated closed loop's C driver against the work it drives, a CasADi peer
and a Python-driven run.

    python bench/loop.py [--json FILE] [--quick] [--only PART]

Cases (:data:`CASES`): thesis-3.5 ``rde_stable`` (10 s, RK4 at 2 ms: 5000 steps, 12 loop
states) and thesis-5.7 ``neuro_fuzzy_corrected`` (40 s at 5 ms: 8000 steps, 180 loop states).
thesis-6.6's ratio (its firmware step plus the plant's sub-steps between samples) is
``bench/experiment.py``'s ``overhead`` part: its per-sample cost needs the experiment's replay.
Parts:

- ``overhead``, the issue's loop overhead ratio: one C-driven run of N steps of the loop
  driver's fixed-step RK4 over ``loop_rhs`` (``<loop>_simulate``, rows at t0 and tN only),
  divided by N times the work it replaces, timed in a C harness: the committed controller
  module's ``*_step`` (``generated/controllers/<module>``: its RK4 over the blocks, staged)
  plus four calls of the committed plant module's ``<model>_rhs``, replaying step by step the
  signals, plant state and disturbance of that same RK4 run (so the controller's state and the
  libm calls' arguments are the run's). Target <= 1.3. The same ratio for the sampled-data
  method (the sweep's: ``SAMPLED``, RK4 tableau, one plant sub-step), whose step does the same
  work as ``*_step`` and four plant calls: over the steps it runs when the run stops early
  (``sampled_steps``);
- ``peer``: the same fixed-step RK4 loop built in CasADi: ``loop_rhs`` exported through the
  CasADi backend (``to_casadi``), one RK4 step as an SX Function (``cse``) over ``[z; t]``,
  ``mapaccum`` over the N steps, CasADi's C code generator, ``-O2``, called from a C harness
  (the parameters given as the mapped input, one column per step, filled before timing).
  Both write the state at every step (``mapaccum``'s output; the driver's rows). Target:
  modelgen's time / CasADi's <= 1. The two final states are checked equal first;
- ``python``: thesis-5.7's 40 s closed loop in the driver (RK4, the verifier's sample times,
  through ctypes) against the same generated C driven from Python as the verifier ran it
  before (``integrate_rk4`` calling ``loop_rhs`` through ctypes at every stage, the verifier's
  monitor every step). Target: >= 25x. CPU seconds of this process, best of REPS.

The C parts run every executable (each linked in ``Timing.pads`` code layouts, as
``bench/codegen.py``) once per round, in turns, over ``Timing.reps`` rounds, each timing its
runs in CPU time of its process (``CLOCK_PROCESS_CPUTIME_ID``: the machine is shared, and a
40 ms run's wall time counts the other processes' turns); a ratio is the median of the
per-round ratios, and a target is judged by that median.
``--quick`` runs every part on 200 steps (the Python part on 1 s), briefly timed: a smoke run
that judges nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from codegen import (  # noqa: E402  (bench/codegen.py)
    CFLAGS,
    QUICK_TIMING,
    Timing,
    _median_ratio,
    _padding_object,
    _slower,
)

from modelgen.codegen.casadi import to_casadi  # noqa: E402
from modelgen.codegen.integrators import INTEGRATORS  # noqa: E402
from modelgen.codegen.loop.runtime import METHODS, CompiledLoop  # noqa: E402
from modelgen.controllers.base import initial_value_field  # noqa: E402
from modelgen.controllers.scenario import load_scenario  # noqa: E402
from modelgen.verify import closed_loop as cl  # noqa: E402
from modelgen.verify.simulate import integrate_rk4  # noqa: E402

CASES = (("thesis-3.5", "rde_stable"), ("thesis-5.7", "neuro_fuzzy_corrected"))
PYTHON_CASE = ("thesis-5.7", "neuro_fuzzy_corrected")
TARGETS = {"overhead_rk4": 1.3, "overhead_sampled": 1.3, "peer": 1.0}
PYTHON_TARGET = 25.0
QUICK_STEPS = 200
QUICK_PYTHON_S = 1.0
REPS = 3
GENERATED = ROOT / "generated"

#: The timing of this run (``main`` sets bench/codegen.py's QUICK_TIMING for ``--quick``).
TIMING = Timing()

COMMON = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
{includes}
/* CPU time of this process: on a shared machine a run's wall time also counts the other
 * processes' turns, the longer the run the more */
static double now_ns(void) {{
    struct timespec t;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}}
static int cmp(const void *a, const void *b) {{
    double d = *(const double *)a - *(const double *)b;
    return (d > 0) - (d < 0);
}}
int main(int argc, char **argv) {{
    long runs = argc > 1 ? atol(argv[1]) : 1, i;
    int reps = argc > 2 ? atoi(argv[2]) : 1, r;
    double times[64], sink = 0.0;
{setup}
    if (reps > 64) reps = 64;
    for (r = 0; r < reps; ++r) {{
        double t0 = now_ns();
        for (i = 0; i < runs; ++i) {{
{run}
        }}
        times[r] = (now_ns() - t0) / (double)runs;
    }}
{check}
    qsort(times, (size_t)reps, sizeof(double), cmp);
    printf("%.1f\n", times[reps / 2]);
    fprintf(stderr, "%g\n", sink);
    return 0;
}}
"""

# argv: runs reps method steps every; one run = <loop>_simulate over `steps` steps of DT,
# rows every `every` steps
DRIVER_SETUP = r"""
    int method = atoi(argv[3]);
    long steps = atol(argv[4]), every = atol(argv[5]), n_out = steps / every + 1, k;
    static const double p[] = {{ {p} }};
    static const double z0[] = {{ {z0} }};
    double *t_out = malloc(sizeof(double) * (size_t)n_out);
    double *work = malloc(sizeof(double) * {MOD}_SIM_WORK);
    double *z_out = malloc(sizeof(double) * (size_t)(n_out + 1) * {MOD}_SIM_N_Z);
    {mod}_sim_options_t opt;
    {mod}_sim_result_t res;
    memset(&opt, 0, sizeof(opt));
    memset(&res, 0, sizeof(res));
    opt.method = method;
    opt.tableau = {tableau};
    opt.substeps = 1;
    opt.dt = {dt};
    for (k = 0; k < n_out; ++k) t_out[k] = (double)(k * every) * {dt};
"""
DRIVER_RUN = r"""
            (void){mod}_simulate({p_arg}, z0, n_out, t_out, &opt, work, z_out, NULL, &res);
            sink += z_out[(res.n_written - 1) * {MOD}_SIM_N_Z];"""
DRIVER_CHECK = r"""
    if (res.steps != steps) {{
        fprintf(stderr, "the run stopped after %ld of %ld steps (status %d)\n", res.steps,
                steps, res.status);
        return 2;
    }}"""

# argv: runs reps steps replay-file; one run = init, then per step *_step and 4 plant rhs
STEP_SETUP = r"""
    long steps = atol(argv[3]), k;
    int q, status = 0;
    FILE *f = fopen(argv[4], "rb");
    double *data = malloc(sizeof(double) * (size_t)(steps * {row}));
    {ctrl}_params_t params;
    {ctrl}_state_t state;
    double u[{n_u}], xdot[{n_x}];
{plant_setup}
    if (f == NULL || fread(data, sizeof(double), (size_t)(steps * {row}), f)
                         != (size_t)(steps * {row})) {{
        fprintf(stderr, "cannot read the replay %s\n", argv[4]);
        return 2;
    }}
    fclose(f);
{fills}
"""
STEP_RUN = r"""
            {ctrl}_init(&state, &params);
            for (k = 0; k < steps; ++k) {{
                const double *row = data + k * {row};
                status |= {ctrl}_step(&state, &params, {signals}, {dt}, u);
                for (q = 0; q < 4; ++q) {{
                    status |= {model}_rhs(row + {x_at}, u, row + {d_at}{prm}, xdot);
                    sink += xdot[0];
                }}
            }}"""
STEP_CHECK = r"""
    if (status != 0) {
        fprintf(stderr, "a *_step or rhs call returned a non-zero status\n");
        return 2;
    }"""

# one field of the controller's params struct, its size checked against the committed header
FILL = r"""    {{
        static const double v[] = {{ {values} }};
        if (sizeof(params.{field}) != sizeof(v)) {{
            fprintf(stderr, "params.{field}: the committed module's size differs\n");
            return 2;
        }}
        memcpy(params.{field}, v, sizeof(v));
    }}"""
PLANT_PREPARED = r"""    static const double p_model[] = {{ {p} }};
    {model}_params_t prm;
    if ({model}_prepare(p_model, &prm) != 0) {{
        fprintf(stderr, "the plant's parameters are singular\n");
        return 2;
    }}"""

# argv: runs reps; one run = CasADi's mapaccum over its N steps
CASADI_SETUP = r"""
    static const double zt0[] = {{ {zt0} }};
    static const double p[] = {{ {p} }};
    double *prep = malloc(sizeof(double) * {n_p} * {steps} + 1);
    double *out = malloc(sizeof(double) * {n_zt} * {steps});
    double *w_ = malloc(sizeof(double) * {sz_w});
    long long int *iw_ = malloc(sizeof(long long int) * {sz_iw});
    const double *arg_[{sz_arg}] = {{ zt0, prep }};
    double *res_[{sz_res}] = {{ out }};
    long k;
    for (k = 0; k < {n_p} * {steps}; ++k) prep[k] = p[k % ({n_p} > 0 ? {n_p} : 1)];
"""
CASADI_RUN = r"""
            (void){fn}(arg_, res_, iw_, w_, 0);
            sink += out[({steps} - 1) * {n_zt}];"""


def _c_list(values) -> str:
    """C initialiser entries (a lone 0.0 for an empty vector: C has no empty initialiser)."""
    vals = [repr(float(v)) for v in np.asarray(values, dtype=float).reshape(-1)]
    return ", ".join(vals) or "0.0"


def _object(src: Path, obj: Path, includes: list[Path], extra: tuple[str, ...] = ()) -> Path:
    """``src`` compiled ``-O2`` into ``obj``."""
    inc = [f"-I{d}" for d in includes]
    subprocess.run(["gcc", *CFLAGS, *extra, *inc, "-c", str(src), "-o", str(obj)], check=True,
                   capture_output=True)  # fmt: skip
    return obj


def _compile(workdir: Path, tag: str, harness: str, sources: list[Path],
             includes: list[Path], objects: list[Path] = ()) -> list[Path]:  # fmt: skip
    """The harness and ``sources`` compiled ``-O2``, each its own translation unit, linked
    with ``objects`` (compiled already) once per layout of ``TIMING.pads``; the executables
    in that order."""
    hfile = workdir / f"harness_{tag}.c"
    hfile.write_text(harness)
    objs = [str(o) for o in objects]
    for src in [*sources, hfile]:
        objs.append(str(_object(src, workdir / f"{tag}_{src.stem}.o", includes)))
    exes = []
    for pad in TIMING.pads:
        exe = workdir / (f"bench_{tag}" + (f"_pad{pad}" if pad else ""))
        first = [str(_padding_object(workdir, pad))] if pad else []
        subprocess.run(["gcc", *first, *objs, "-o", str(exe), "-lm"], check=True,
                       capture_output=True)  # fmt: skip
        exes.append(exe)
    return exes


def _ns_per_run(exe: Path, runs: int, reps: int, args: tuple[str, ...]) -> float:
    proc = subprocess.run([str(exe), str(runs), str(reps), *args], capture_output=True,
                          text=True)  # fmt: skip
    if proc.returncode != 0:
        raise RuntimeError(f"{exe.name} {' '.join(args)}: {proc.stderr.strip()}")
    return float(proc.stdout)


@dataclass
class Timed:
    """One measured thing: its executables (one per code layout) and their arguments."""

    exes: list[Path]
    args: tuple[str, ...] = ()


def paired_rounds(cases: dict[str, Timed]) -> dict[str, list[float]]:
    """ns per run of every case in each of ``TIMING.reps`` rounds: every layout of every case
    once per round, in turns (the load that drifts between rounds falls on all alike); a
    round's time is the median over the layouts. Runs per repetition are calibrated to
    ``TIMING.repetition_ns``."""
    runs = {k: max(1, int(TIMING.repetition_ns / max(_ns_per_run(c.exes[0], 1, 1, c.args), 1.0)))
            for k, c in cases.items()}  # fmt: skip
    rounds: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(TIMING.reps):
        for k, c in cases.items():
            times = [_ns_per_run(exe, runs[k], 1, c.args) for exe in c.exes]
            rounds[k].append(float(np.median(times)))
    return rounds


def judged(a: list[float], b: list[float], target: float, quick: bool) -> dict:
    """The ratio a / b (median of the paired rounds) against ``target`` (at most), judged by
    that median (runs of milliseconds in CPU time: one disturbed round moves the median little
    but a signed-rank test much); ``p_above``, the one-sided Wilcoxon p of being above the
    target, for information. Not judged with --quick."""
    ratio = _median_ratio(a, b)
    p_above = _slower(a, [target * t for t in b])
    met = None if quick else bool(ratio <= target)
    return {"ratio": ratio, "target": f"<= {target}", "met": met, "p_above": round(p_above, 4),
            "modelgen_ms": round(float(np.median(a)) / 1e6, 4),
            "against_ms": round(float(np.median(b)) / 1e6, 4)}  # fmt: skip


class LoopCase:
    """One scenario case: its setup, generated loop (compiled for the Python side, its C files
    in ``workdir``), the committed controller and plant modules, and the runs' numbers."""

    def __init__(self, scenario: str, case: str, workdir: Path, quick: bool) -> None:
        self.label = f"{scenario}/{case}"
        self.setup = cl.build_setup(load_scenario(scenario), only=[case])
        self.case = self.setup.cases[0]
        self.loop = cl.case_loop(self.setup, self.case)
        self.name = cl.loop_module_name(self.case)
        self.work = workdir / self.name
        self.work.mkdir(parents=True)
        for rel, text in cl.loop_files(self.setup, self.case).items():
            (self.work / rel).write_text(text)
        # the loop's objects serve the harness and the shared library the Python side loads
        self.objects = [_object(self.work / f"{self.name}{s}.c",
                                self.work / f"{self.name}{s}.o", [self.work], ("-fPIC",))
                        for s in ("", "_driver")]  # fmt: skip
        lib = self.work / f"lib{self.name}.so"
        subprocess.run(["gcc", "-shared", *map(str, self.objects), "-o", str(lib), "-lm"],
                       check=True, capture_output=True)  # fmt: skip
        self.compiled = CompiledLoop(lib, self.name, self.loop, self.work / f"{self.name}.h")
        self.p = cl.loop_parameters(self.setup, self.case)
        self.z0 = cl.loop_initial_state(self.setup, self.case)
        sim = self.setup.scenario.section("simulation")
        self.dt = float(sim["rk4_dt"])
        horizon = min(self.setup.scenario.horizon, sim.get("rk4_horizon") or np.inf)
        steps = int(round(horizon / self.dt))
        self.steps = min(steps, QUICK_STEPS) if quick else steps
        self.sampled_steps = self._sampled_steps()

    def run(self, method: str, steps: int, every: int):
        """A driver run from z0 over ``steps`` steps, rows every ``every`` steps."""
        t_out = np.arange(0, steps + 1, every) * self.dt
        return self.compiled.simulate(self.p, self.z0, t_out, method=method, dt=self.dt,
                                      outputs=False)  # fmt: skip

    def _sampled_steps(self) -> int:
        """The steps of the sampled-data run that keep a finite state (all of them unless the
        run stops early)."""
        run = self.run("sampled", self.steps, self.steps)
        return self.steps if run.status == "ok" else max(1, run.stats["steps"] - 1)

    def driver_exes(self) -> list[Path]:
        """The harness around ``<loop>_simulate`` (DRIVER_SETUP's arguments)."""
        mod, L = self.name, self.loop.layout
        setup = DRIVER_SETUP.format(p=_c_list(self.p), z0=_c_list(self.z0), mod=mod,
                                    MOD=mod.upper(), tableau=list(INTEGRATORS).index("rk4"),
                                    dt=repr(self.dt))  # fmt: skip
        run = DRIVER_RUN.format(mod=mod, MOD=mod.upper(), p_arg="p" if L.n_p else "NULL")
        harness = COMMON.format(includes=f'#include "{mod}_driver.h"', setup=setup, run=run,
                                check=DRIVER_CHECK.format())  # fmt: skip
        return _compile(self.work, "driver", harness, [], [self.work], self.objects)

    def driver(self, method: str, steps: int, every: int, exes: list[Path]) -> Timed:
        """One driver run of ``steps`` steps as a timed case."""
        return Timed(exes, (str(METHODS[method]), str(steps), str(every)))

    def replay(self, path: Path, steps: int) -> dict:
        """Write the rows *_step and the plant replay (per step: the controller's signals in
        its order, the plant state, the disturbance) from the driver's RK4 run; their
        layout: row size and offsets."""
        run = self.run("rk4", steps, 1)
        if run.status != "ok":
            raise RuntimeError(f"{self.label}: the RK4 run stopped ({run.status} at {run.t_end})")
        n = self.setup.model.n_states
        names = [(s.arg.name, s.arg.size) for s in self.case.controller.signals]
        signals_at = cl.case_signals(self.setup, self.case)
        disturbance = self.setup.scenario.disturbance_function()
        rows = []
        for k in range(steps):
            t, z = k * self.dt, run.z[k]
            values = signals_at(t, z)
            parts = [np.asarray(values[nm], dtype=float).reshape(-1) for nm, _ in names]
            rows.append(np.concatenate([*parts, z[:n], disturbance(t)]))
        data = np.ascontiguousarray(rows, dtype=np.float64)
        data.tofile(path)
        offsets = np.cumsum([0, *(size for _, size in names)])
        return {"row": data.shape[1], "signals": [int(o) for o in offsets[:-1]],
                "x_at": int(offsets[-1]), "d_at": int(offsets[-1]) + n}  # fmt: skip

    def _fills(self) -> str:
        """C filling the controller's params struct: its run-time parameters and the blocks'
        initial values, each checked against the committed struct's field size."""
        ctrl = self.case.controller
        fields = [(a.name, np.asarray(self.case.params[a.name]).reshape(-1)[: a.size])
                  for a in ctrl.parameters]  # fmt: skip
        fields += [(initial_value_field(b.name), self.case.init[b.name])
                   for b in ctrl.state_blocks]  # fmt: skip
        return "\n".join(FILL.format(field=f, values=_c_list(v)) for f, v in fields)

    def step_exes(self, layout: dict) -> list[Path]:
        """The harness around the committed ``*_step`` and ``<model>_rhs`` (STEP_SETUP)."""
        ctrl, model = self.case.module, self.setup.model.name
        cdir, mdir = GENERATED / "controllers" / ctrl, GENERATED / model
        has_prm = f"int {model}_prepare(" in (mdir / f"{model}.h").read_text()
        plant_setup = PLANT_PREPARED.format(model=model, p=_c_list(self.setup.p)) if has_prm else ""
        m = self.setup.model
        setup = STEP_SETUP.format(row=layout["row"], ctrl=ctrl, n_u=m.n_inputs, n_x=m.n_states,
                                  plant_setup=plant_setup, fills=self._fills())  # fmt: skip
        run = STEP_RUN.format(ctrl=ctrl, model=model, row=layout["row"], dt=repr(self.dt),
                              signals=", ".join(f"row + {o}" for o in layout["signals"]),
                              x_at=layout["x_at"], d_at=layout["d_at"],
                              prm=", &prm" if has_prm else "")  # fmt: skip
        includes = f'#include "{ctrl}.h"\n#include "{model}.h"'
        harness = COMMON.format(includes=includes, setup=setup, run=run, check=STEP_CHECK)
        return _compile(self.work, "step", harness, [cdir / f"{ctrl}.c", mdir / f"{model}.c"],
                        [cdir, mdir])  # fmt: skip

    def casadi_exes(self, steps: int) -> list[Path]:
        """CasADi's RK4 loop over ``steps`` steps in a C harness (CASADI_SETUP), after checking
        that its final state is the driver's."""
        L, h = self.loop.layout, self.dt
        f = to_casadi(self.loop.rhs)
        zt, p = ca.SX.sym("zt", L.n_z + 1), ca.SX.sym("p", L.n_p)
        z, t = zt[: L.n_z], zt[L.n_z]

        def rhs(tt, zz):
            return f(tt, zz, p) if L.n_p else f(tt, zz)

        k1 = rhs(t, z)
        k2 = rhs(t + h / 2, z + h / 2 * k1)
        k3 = rhs(t + h / 2, z + h / 2 * k2)
        k4 = rhs(t + h, z + h * k3)
        znext = ca.vertcat(z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + h)
        step = ca.Function("cas_rk4_step", [zt, p] if L.n_p else [zt], [znext], {"cse": True})
        sim = step.mapaccum("cas_loop_sim", steps)
        zt0 = np.append(self.z0, 0.0)
        self._check_peer(sim, zt0, steps)
        cg = ca.CodeGenerator("cas_loop_sim.c", {"with_header": False})
        cg.add(sim)
        cg.generate(str(self.work) + os.sep)
        setup = CASADI_SETUP.format(zt0=_c_list(zt0), p=_c_list(self.p), n_p=L.n_p,
                                    steps=steps, n_zt=L.n_z + 1, sz_w=max(sim.sz_w(), 1),
                                    sz_iw=max(sim.sz_iw(), 1), sz_arg=max(sim.sz_arg(), 2),
                                    sz_res=max(sim.sz_res(), 1))  # fmt: skip
        run = CASADI_RUN.format(fn=sim.name(), steps=steps, n_zt=L.n_z + 1)
        decl = (f"int {sim.name()}(const double** arg, double** res, long long int* iw, "
                "double* w, int mem);")  # fmt: skip
        harness = COMMON.format(includes=decl, setup=setup, run=run, check="")
        return _compile(self.work, "casadi", harness, [self.work / "cas_loop_sim.c"], [])

    def _check_peer(self, sim: ca.Function, zt0: np.ndarray, steps: int) -> None:
        """CasADi's last state is the driver's RK4 state after ``steps`` steps (to rounding
        accumulated over the run: the two RK4s sum their stages in different orders)."""
        args = [zt0] + ([np.tile(self.p[:, None], (1, steps))] if self.loop.layout.n_p else [])
        got = np.array(sim(*args))[: self.loop.layout.n_z, -1]
        want = self.run("rk4", steps, steps).z[-1]
        scale = np.maximum(np.abs(want), 1.0)
        if not np.all(np.abs(got - want) <= 1e-8 * scale):
            raise AssertionError(f"{self.label}: CasADi's RK4 loop differs from the driver's "
                                 f"by {np.max(np.abs(got - want) / scale):.3g}")  # fmt: skip


def c_parts(lc: LoopCase, peer: bool, quick: bool) -> dict:
    """The overhead ratios and (``peer``) CasADi's loop, in one set of paired rounds."""
    n, ns = lc.steps, lc.sampled_steps
    replay = lc.work / "replay.bin"
    layout = lc.replay(replay, n)
    drv, step = lc.driver_exes(), lc.step_exes(layout)
    cases = {"rk4": lc.driver("rk4", n, n, drv), "step": Timed(step, (str(n), str(replay))),
             "sampled": lc.driver("sampled", ns, ns, drv)}  # fmt: skip
    if ns != n:
        cases["step_sampled"] = Timed(step, (str(ns), str(replay)))
    if peer:
        cases["rk4_rows"] = lc.driver("rk4", n, 1, drv)
        cases["casadi"] = Timed(lc.casadi_exes(n))
    r = paired_rounds(cases)
    out = {"steps": n, "sampled_steps": ns, "dt": lc.dt, "n_z": lc.loop.layout.n_z,
           "rounds_ns": {k: [round(v, 1) for v in vs] for k, vs in r.items()},
           "step_and_plant_us_per_step": round(float(np.median(r["step"])) / n / 1e3, 3),
           "overhead_rk4": judged(r["rk4"], r["step"], TARGETS["overhead_rk4"], quick),
           "overhead_sampled": judged(r["sampled"], r.get("step_sampled", r["step"]),
                                      TARGETS["overhead_sampled"], quick)}  # fmt: skip
    if peer:
        out["peer"] = judged(r["rk4_rows"], r["casadi"], TARGETS["peer"], quick)
        out["peer_rows_at_ends_only"] = _median_ratio(r["rk4"], r["casadi"])
    return out


def python_part(lc: LoopCase, horizon: float, quick: bool) -> dict:
    """The loop over ``horizon`` in the driver against integrate_rk4 calling ``loop_rhs``
    through ctypes per stage, the verifier's monitor every step (CPU s, best of REPS)."""
    backend = cl.CLoop(lc.loop, lc.p, lc.compiled)
    mon = cl.loop_monitor(lc.case, backend)
    samples = lc.setup.scenario.section("simulation")["samples"]
    steps = int(round(horizon / lc.dt))
    every = max(1, int(round(steps / (samples - 1))))
    t_out = np.array(sorted({0, *range(every, steps + 1, every), steps})) * lc.dt
    py, c = [], []
    for _ in range(1 if quick else REPS):
        t0 = time.process_time()
        traj = integrate_rk4(backend.rhs, lc.z0, horizon, lc.dt, monitor=mon, sample_every=every)
        py.append(time.process_time() - t0)
        t0 = time.process_time()
        run = lc.compiled.simulate(lc.p, lc.z0, t_out, method="rk4", dt=lc.dt, outputs=False)
        c.append(time.process_time() - t0)
    if (
        traj.status != "ok"
        or run.status != "ok"
        or not np.allclose(traj.z[-1], run.z[-1], rtol=1e-9, atol=1e-9 * np.max(np.abs(run.z[-1])))
    ):
        raise AssertionError(f"{lc.label}: the Python-driven and the driver's runs differ")
    speedup = min(py) / min(c)
    return {"case": lc.label, "horizon_s": horizon, "steps": steps, "python_s": round(min(py), 4),
            "c_s": round(min(c), 5), "speedup": round(speedup, 2), "target": f">= {PYTHON_TARGET}",
            "met": None if quick else bool(speedup >= PYTHON_TARGET)}  # fmt: skip


def _print(result: dict) -> None:
    """Each ratio with its target, then the verdicts."""
    print(f"machine load (1, 5, 15 min): {result['load_start']} -> {result['load_end']}")
    for label, row in result["cases"].items():
        print(f"{label}: {row['steps']} steps of {row['dt']} s, {row['n_z']} loop states; "
              f"*_step + 4 rhs {row['step_and_plant_us_per_step']} us a step")  # fmt: skip
        for key in ("overhead_rk4", "overhead_sampled", "peer"):
            if key in row:
                j = row[key]
                verdict = "info" if j["met"] is None else "met" if j["met"] else "NOT MET"
                note = (
                    f" (first {row['sampled_steps']} steps)"
                    if (key == "overhead_sampled" and row["sampled_steps"] != row["steps"])
                    else ""
                )
                print(
                    f"  {key:18s} {j['ratio']:7.3f}  target {j['target']:6s} {verdict:8s}"
                    f"{j['modelgen_ms']:10.3f} ms vs {j['against_ms']:.3f} ms{note}"
                )
    py = result.get("python")
    if py:
        verdict = "info" if py["met"] is None else "met" if py["met"] else "NOT MET"
        print(
            f"{py['case']} {py['horizon_s']} s Python-driven / driver: {py['speedup']}x  "
            f"target {py['target']} {verdict}  ({py['python_s']} s vs {py['c_s']} s)"
        )


def run(parts: set[str], quick: bool) -> dict:
    """The parts asked for (module docstring), every case."""
    out: dict = {"quick": quick, "load_start": [round(v, 2) for v in os.getloadavg()],
                 "cases": {}}  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="bench-loop-") as tmp:
        for scenario, case in CASES:
            print(f"{scenario}/{case} ...", file=sys.stderr)
            lc = LoopCase(scenario, case, Path(tmp), quick)
            if parts & {"overhead", "peer"}:
                out["cases"][lc.label] = c_parts(lc, "peer" in parts, quick)
            if "python" in parts and (scenario, case) == PYTHON_CASE:
                horizon = QUICK_PYTHON_S if quick else lc.steps * lc.dt
                out["python"] = python_part(lc, horizon, quick)
    out["load_end"] = [round(v, 2) for v in os.getloadavg()]
    return out


def main() -> int:
    """Run the benchmark, print each ratio with its target, optionally write --json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None, help="write the results as JSON here")
    ap.add_argument(
        "--quick",
        action="store_true",
        help=f"every part on {QUICK_STEPS} steps, briefly timed (a smoke run)",
    )
    ap.add_argument("--only", choices=("overhead", "peer", "python"), default=None,
                    help="one part (overhead and peer share their rounds)")  # fmt: skip
    args = ap.parse_args()
    if args.quick:
        global TIMING
        TIMING = QUICK_TIMING
    parts = {"overhead", "peer", "python"} if args.only is None else {args.only}
    result = run(parts, args.quick)
    _print(result)
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
