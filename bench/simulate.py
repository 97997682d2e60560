"""Benchmark: `modelgen simulate` of a 6-DOF vehicle against the C step it is made of.

    python bench/simulate.py [--json FILE] [--quick]

The vehicle is ``examples/remus100.toml``'s ``remus100_6dof`` (REMUS 100: 12 states, 6 inputs,
47 parameters), driven open loop for 20 s at dt = 0.02 s (1000 classic RK4 steps) by X = 10 N
and N = 0.5 sin(t) N m from u = 1.5 m/s, as ``modelgen simulate`` runs it. Figures:

- ``build_s``: the open loop wired, rendered (no cache) and compiled (strict flags, -O2): what a
  first ``modelgen simulate`` of the vehicle pays before its run;
- ``run_s``: the run alone in the compiled C driver (``CompiledLoop.simulate`` through ctypes:
  the state and u written at every step, as the command does), the median of REPS runs. The
  issue's target: under 1 s;
- ``step_ns``: the C step's benchmark, the vehicle's generated ``<model>_rhs`` (as ``modelgen
  build`` renders it, prepared parameters) timed in ``bench/codegen.py``'s C harness (ns per
  call, the median over its rounds and code layouts), and ``ratio`` = run_s / (steps x 4 x
  step_ns): what the driver, its rows and the ctypes call cost above the bare RK4 work (the
  driver calls ``loop_rhs``, the same expressions with u(t) wired in, four times a step);
- ``command_s``: the whole ``modelgen simulate ... --table`` in a fresh process with a warm
  cache (start-up, loading the vehicle file, wiring, the cached render, compilation, the run,
  the table), wall time, for the user's view.

``--quick`` runs 100 steps (dt = 0.2 s), timed briefly: a smoke run that judges nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import codegen as cg  # noqa: E402  (bench/codegen.py: the C timing harness)

from modelgen.codegen.loop import open_loop as ol  # noqa: E402
from modelgen.codegen.loop.runtime import compile_loop  # noqa: E402
from modelgen.codegen.render import render_model  # noqa: E402
from modelgen.model.catalog import load_model  # noqa: E402
from modelgen.model.params import parameters_for  # noqa: E402

VEHICLE = ROOT / "examples" / "remus100.toml"
INPUTS = {"X": "10", "N": "0.5*sin(t)"}
X0 = {"u": "1.5"}
SECONDS, DT, QUICK_DT = 20.0, 0.02, 0.2
REPS, QUICK_REPS = 21, 3
TARGET_RUN_S = 1.0


def _build(model, signal, workdir: Path) -> tuple[ol.OpenLoop, object, float]:
    """The open loop rendered without the cache and compiled, and the seconds it took."""
    from modelgen.codegen.loop.module import render_loop

    t0 = time.perf_counter()
    loop = ol.open_loop_functions(model, signal)
    module = f"{model.name}_open_loop"
    files = render_loop(loop, module, "bench").files
    compiled = compile_loop(files, module, loop, workdir / "loop")
    return ol.OpenLoop(model, loop, module, files), compiled, time.perf_counter() - t0


def _step_ns(model, p: np.ndarray, workdir: Path) -> float:
    """``<model>_rhs`` in the C harness of bench/codegen.py: ns per call (median)."""
    work = workdir / "rhs"
    work.mkdir()
    for rel, text in render_model(model).files.items():
        if rel.endswith((".c", ".h")) and not rel.endswith("main.c"):
            (work / Path(rel).name).write_text(text)
    inputs = [("x", [0.1 + 0.01 * k for k in range(model.n_states)]),
              ("u", [10.0, 0, 0, 0, 0, 0.2]), ("d", [0.0] * model.n_disturbances),
              ("p", p.tolist())]  # fmt: skip
    exe = cg._modelgen_exe(work, model.name, "rhs", inputs, model.n_states)
    ((rounds, _),) = cg._measure(work, [exe], use_callgrind=False)
    return float(statistics.median(rounds))


def _command_s(dt: float, workdir: Path) -> float:
    """The whole command in a fresh process (warm cache: run once before), wall seconds."""
    cmd = [sys.executable, "-m", "modelgen", "simulate", str(VEHICLE), "--seconds",
           str(SECONDS), "--dt", str(dt), "--table", str(workdir / "run.parquet")]  # fmt: skip
    for name, expr in INPUTS.items():
        cmd += ["--input", f"{name}={expr}"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    return time.perf_counter() - t0


def run(quick: bool) -> dict:
    """Every figure of the module docstring."""
    model = load_model(str(VEHICLE))
    values = parameters_for(model, None)
    p = np.array([values[s.name] for s in model.parameters])
    signal = ol.input_signal(model, INPUTS)
    x0 = ol.initial_state(model, X0)
    dt = QUICK_DT if quick else DT
    t_out = ol.time_grid(SECONDS, dt)
    steps = len(t_out) - 1
    out: dict = {"quick": quick, "model": model.name, "steps": steps, "dt": dt,
                 "load_start": [round(v, 2) for v in os.getloadavg()]}  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="bench-simulate-") as tmp:
        work = Path(tmp)
        _, compiled, out["build_s"] = _build(model, signal, work)
        times = []
        for _ in range(QUICK_REPS if quick else REPS):
            t0 = time.perf_counter()
            res = compiled.simulate(p, x0, t_out, method="rk4", dt=dt)
            times.append(time.perf_counter() - t0)
        assert res.status == "ok", res.status
        out["run_s"] = statistics.median(times)
        out["step_ns"] = _step_ns(model, p, work)
        out["ratio"] = out["run_s"] / (steps * 4 * out["step_ns"] * 1e-9)
        out["command_s"] = _command_s(dt, work)
    out["target_run_s"] = f"< {TARGET_RUN_S:g}"
    out["met"] = None if quick else out["run_s"] < TARGET_RUN_S
    out["load_end"] = [round(v, 2) for v in os.getloadavg()]
    return out


def _print(r: dict) -> None:
    print(f"{r['model']}: {r['steps']} RK4 steps of dt = {r['dt']:g} s")
    print(f"  build (wire, render without cache, compile): {r['build_s']:.2f} s")
    print(
        f"  run in the C driver:   {r['run_s'] * 1e3:.3f} ms  (target < 1 s: "
        f"{'not judged' if r['met'] is None else 'met' if r['met'] else 'NOT MET'})"
    )
    print(f"  C step benchmark:      {r['step_ns']:.1f} ns per <model>_rhs call")
    print(f"  run / (steps x 4 x rhs): {r['ratio']:.2f}")
    print(f"  whole command (warm cache, fresh process): {r['command_s']:.2f} s")
    print(f"  machine load (1, 5, 15 min): {r['load_start']} -> {r['load_end']}")


def main() -> int:
    """Run the benchmark, print the figures and the ratio, optionally write --json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None, help="write the results as JSON here")
    ap.add_argument("--quick", action="store_true",
                    help="100 steps, briefly timed (a smoke run that judges nothing)")  # fmt: skip
    args = ap.parse_args()
    if args.quick:
        cg.TIMING = cg.QUICK_TIMING
    result = run(args.quick)
    _print(result)
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
