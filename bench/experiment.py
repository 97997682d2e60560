"""Benchmark: thesis-6.6's sampled-data experiment on the compiled C loop.

    python bench/experiment.py [--json FILE] [--samples N] [--quick] [--only PART]

The case is ``pd_2d`` (section 6.6.2): 60 s at 50 Hz (3001 samples), two STA channels of two
RK4 sub-steps, one RK4 plant step per sample. Parts, each timed side by side in this run:

- ``single``: one run on the C loop (every row recorded, through ctypes) against today's
  Python reference loop (:func:`modelgen.verify.experiment.simulate`), best of REPS each;
- ``overhead``: the loop overhead ratio of the issue: a C run of N samples with nothing
  recorded, divided by N times the time of one firmware step plus the plant's sub-steps
  between samples (``*_replay`` on the run's own readings, signals and states: the same work
  with no instruments, delay line or noise; its per-sample rows are written);
- ``batch``: runs per second of one ``simulate_batch`` call (seeds, initial states and plant
  parameters per run, the rows a campaign's metrics read);
- ``campaign``: ``modelgen sweep thesis-6.6 --case pd_2d`` (``--samples`` runs, X_u +-20 %,
  x0 x +-0.1 m) on a LocalCluster of 2 single-threaded workers, cold (each worker renders and
  compiles once), and its runs per second per core against the single C run.

The machine is shared: the single, overhead and batch parts are CPU seconds of this process
(``time.process_time``, the best of REPS), the campaign's wall time is its own.
``--quick`` runs every part briefly (20 campaign samples in this process, no cluster): a smoke
run that judges nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from modelgen.codegen.loop.experiment_runtime import ExperimentRig  # noqa: E402
from modelgen.controllers.scenario import load_scenario  # noqa: E402
from modelgen.verify import experiment as ex  # noqa: E402
from modelgen.verify.experiment_compiled import ExperimentBuilds, loop_vector  # noqa: E402
from modelgen.verify.sweep import campaign as cp  # noqa: E402

CASE = "pd_2d"
REPS = 3


def _best(fn, reps: int = REPS) -> float:
    """The least CPU time of this process (s) over ``reps`` calls: the machine is shared, and
    a call's wall time includes the other processes' turns (the longer the call, the more)."""
    times = []
    for _ in range(reps):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return min(times)


class Setup:
    """The scenario, its rig and law, the compiled experiment and its inputs."""

    def __init__(self, work: Path) -> None:
        self.sc = load_scenario("thesis-6.6")
        self.rig = ex.rig(self.sc)
        self.spec = self.sc.case(CASE)
        self.law = ex.case_law(self.sc, self.spec, self.rig)
        self.builds = ExperimentBuilds(self.sc, self.rig, work, ["gcc"])
        self.lib, loop, ctrl = self.builds.compiled(self.spec, self.law)
        self.p = loop_vector(loop.layout, self.sc.parameter_vector(self.sc.model()), ctrl)
        self.fw = self.law.firmware_values()
        self.er = ExperimentRig.of(self.rig, self.law.measured)

    def c_run(self, record=("x", "meas", "ctrl", "cmd", "act", "thrust", "xdot", "sig")):
        return self.lib.simulate(self.er, self.p, self.fw, self.sc.x0, self.rig.seed, record)


def single(s: Setup, reps: int) -> dict:
    """One run, C (all rows, an ExperimentRun built) against the Python reference loop."""
    c = _best(lambda: s.builds.run(s.spec, s.law, s.sc.x0), reps)
    py = _best(lambda: ex.simulate(s.sc, s.rig, s.law, s.sc.x0), max(1, reps - 1))
    return {"samples": s.rig.n_samples, "c_s": c, "python_s": py, "speedup": py / c}


def overhead(s: Setup, reps: int) -> dict:
    """The loop overhead ratio (module docstring)."""
    rows = s.c_run().rows
    n = s.rig.n_samples
    loop_s = _best(lambda: s.c_run(record=()), reps)
    work_s = _best(
        lambda: s.lib.replay(s.er, s.p, s.fw, rows["meas"], rows["sig"], rows["x"]), reps
    )
    return {
        "samples": n,
        "loop_s": loop_s,
        "step_and_plant_s": work_s,
        "per_sample_us": 1e6 * work_s / n,
        "ratio": loop_s / work_s,
    }


def batch(s: Setup, runs: int, reps: int) -> dict:
    """Runs per second of one batched call with per-run seeds, x0 and plant parameters."""
    rng = np.random.default_rng(0)
    ps = np.repeat(s.p[None, :], runs, axis=0)
    ps[:, 3] *= rng.uniform(0.8, 1.2, runs)  # X_u
    x0 = np.zeros((runs, 4))
    x0[:, 0] = rng.uniform(-0.1, 0.1, runs)
    seeds = list(range(runs))
    sec = _best(lambda: s.lib.simulate_batch(s.er, ps, s.fw, x0, seeds, ("x", "cmd", "act")), reps)
    return {"runs": runs, "seconds": sec, "runs_per_second": runs / sec}


def _spec(samples: int, chunk: int) -> cp.SweepSpec:
    return cp.SweepSpec(
        "thesis-6.6", CASE, samples, seed=0, vary=("X_u=+-20%",), vary_x0=("x=+-0.1",), chunk=chunk
    )


def campaign(samples: int, quick: bool, single_c_s: float) -> dict:
    """The campaign, cold, on 2 workers (in this process with --quick)."""
    t0 = time.perf_counter()
    if quick:
        res = cp.run_campaign(_spec(samples, 10))
        workers = 1
    else:
        workers = 2
        with cp.dask_client(None, workers) as client:
            res = cp.run_campaign(_spec(samples, cp.DEFAULT_CHUNK), client=client)
    wall = time.perf_counter() - t0
    out = cp.summary(res)
    per_core = out["completed"] / wall / workers
    return {
        "samples": samples,
        "completed": out["completed"],
        "status": out["riccati"],
        "workers": workers,
        "wall_s": wall,
        "runs_per_second": out["completed"] / wall,
        "runs_per_second_per_core": per_core,
        "single_c_runs_per_second": 1.0 / single_c_s,
        "per_core_vs_single": per_core * single_c_s,
        "backend": res.backend,
    }


def run(parts: set[str], quick: bool, samples: int) -> dict:
    """The parts asked for (module docstring)."""
    reps = 1 if quick else REPS
    out: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench-experiment-") as tmp:
        s = Setup(Path(tmp))
        s.c_run()  # warm: loaded, first touch of the arrays
        out["single"] = single(s, reps)
        if "overhead" in parts:
            out["overhead"] = overhead(s, reps)
        if "batch" in parts:
            out["batch"] = batch(s, 8 if quick else 200, reps)
    if "campaign" in parts:
        out["campaign"] = campaign(20 if quick else samples, quick, out["single"]["c_s"])
    return out


def main() -> None:
    """Run the benchmark and print (and optionally write) its JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None)
    ap.add_argument("--samples", type=int, default=10_000, help="campaign runs")
    ap.add_argument("--quick", action="store_true", help="every part, briefly (a smoke run)")
    ap.add_argument(
        "--only",
        choices=("single", "overhead", "batch", "campaign"),
        default=None,
        help="run one part (and the single run the others are read against)",
    )
    args = ap.parse_args()
    parts = {"single", "overhead", "batch", "campaign"} if args.only is None else {args.only}
    result = run(parts, args.quick, args.samples)
    result["quick"] = args.quick
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")


if __name__ == "__main__":
    main()
