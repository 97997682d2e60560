"""Benchmark: `modelgen tune` of thesis-6.6's 2-D PD (case pd_2d) over its four gains.

    python bench/tune.py [--json FILE] [--report DIR] [--store DIR] [--generations N]
                         [--samples N] [--quick]

The issue's target: 30 generations of CMA-ES (population 8 for four gains: 240 candidates) at
a 64-sample robust objective, on a LocalCluster of 2 single-threaded workers, in at most
TARGET_S on this 2-core machine; wall time from starting the cluster to the held-out judgement
(the workers' design and compile included).

- the problem (the issue's objective for thesis-6.6): ``rms_error_x + rms_error_z``, judged by
  its 0.9-quantile over the samples; each gain on a log scale from a tenth to ten times its
  printed value (modelgen rule: a decade each way); the robust set: the damping X_u, Z_w
  +-50 % (section 5.7 prints them without a tolerance), the initial x +-0.1 m and z +-0.05 m,
  and every sample its own instrument noise seed (camera jitter, pressure noise);
- evaluations (candidates) per second and closed loops per second, against the single-run C
  time (one nominal run of the compiled experiment alone, the C call without the design, the
  render or the metrics, CPU time, best of REPS, in this process):
  ``ratio`` = loops per second x single-run time / 2 workers (1: the tuner costs nothing
  beyond the C runs; the rest is the metrics, the redesign per candidate and Dask);
- whether the held-out objective of the best point beats the printed gains', and if not,
  why: a gain at its bound, or a flat objective (the history's best within 1 % of the start);
- the load average (the machine is shared) before and after.

``--quick``: 2 generations at 4 samples (a smoke run).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from modelgen.tune import optimise as op  # noqa: E402
from modelgen.tune.problem import TuneSpec, parse_expression, parse_range  # noqa: E402

TARGET_S = 600.0
REPS = 3
WORKERS = 2
PRINTED = {"kp_x": 0.1, "kd_x": 0.5, "kp_z": 3.5, "kd_z": 0.05}  # section 6.6.2
QUANTILE = 0.9


def spec(generations: int, samples: int, seed: int = 0) -> TuneSpec:
    """The benchmark's tuning problem (module docstring)."""
    ranges = tuple(parse_range(f"{k}={v / 10:g}:{v * 10:g},log") for k, v in PRINTED.items())
    return TuneSpec("thesis-6.6", "pd_2d", ranges, parse_expression("rms_error_x + rms_error_z"),
                    samples=samples, quantile=QUANTILE, vary=("X_u=+-50%", "Z_w=+-50%"),
                    vary_x0=("x=+-0.1", "z=+-0.05"), seed=seed,
                    budget=generations * op.population(len(ranges)))  # fmt: skip


def single_run_s(s: TuneSpec) -> float:
    """CPU time of the compiled experiment alone for one nominal run at the printed gains
    (the C call, without the design, the render and the metrics; best of REPS after a
    warm-up)."""
    from modelgen.codegen.loop.experiment_runtime import ExperimentRig
    from modelgen.tune import evaluate as ev
    from modelgen.tune.problem import with_fields
    from modelgen.verify.experiment_compiled import loop_vector

    ctx = ev.context(s)
    sc = with_fields(ctx.campaign.scenario, s.case, s.ranges, tuple(PRINTED.values()))
    rig_, law, ctrl, loop, lib = ev._experiment_setup(ctx, sc, s.case)
    c = ctx.campaign
    p = loop_vector(loop.layout, [c.params[n] for n in c.param_order], ctrl)
    er = ExperimentRig.of(rig_, law.measured)
    best = float("inf")
    for _ in range(REPS + 1):
        t0 = time.process_time()
        ev._single_run(lib, er, p, law, c.x0, rig_)
        best = min(best, time.process_time() - t0)
    return best


def why_not(out: dict, s: TuneSpec) -> str:
    """Why the best point does not beat the printed gains on the held-out set."""
    unit = {r.name: r.to_unit(out["best"]["fields"][r.name]) for r in s.ranges}
    at = [name for name, u in unit.items() if min(u, 1 - u) < 1e-3]
    if at:
        return f"a bound: {', '.join(at)} at its range's end"
    start, best = out["initial"]["train"]["objective"], out["best"]["train"]["objective"]
    if best > 0.99 * start:
        return "a flat objective: no candidate is 1 % better than the printed gains on training"
    return "the win on the training set does not carry to the held-out set"


def run(generations: int, samples: int, store: Path | None) -> tuple[dict, object]:
    """The target run on a fresh 2-worker cluster, then the single-run time here; with
    ``store``, checkpointed there (a rerun after a crash resumes: ``resumed_from`` says so, and
    its wall time is not the target's)."""
    from modelgen.verify.sweep.campaign import dask_client

    s = spec(generations, samples)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    with dask_client(None, WORKERS) as client:
        started = time.perf_counter() - t0
        result = op.run_tune(s, client=client, store=store)
    wall = time.perf_counter() - t0
    out = op.summary(result)
    single = single_run_s(s)
    loops = out["runs"] / wall
    held_best, held_printed = (out[p]["heldout"]["objective"] for p in ("best", "initial"))
    beats = (
        isinstance(held_best, float)
        and isinstance(held_printed, float)
        and (held_best < held_printed)
    )
    return {
        "scenario": "thesis-6.6", "case": "pd_2d", "generations": out["generations"],
        "population": out["population"], "samples": samples, "quantile": QUANTILE,
        "evaluations": out["evaluations"], "runs": out["runs"], "cluster_start_s": started,
        "wall_s": wall, "target_s": TARGET_S, "met": wall <= TARGET_S,
        "evaluations_per_s": out["evaluations"] / wall, "loops_per_s": loops,
        "single_run_c_s": single, "single_run_c_runs_per_s": 1.0 / single,
        "ratio": loops * single / WORKERS,
        "printed": out["initial"], "best": out["best"], "beats_printed_heldout": beats,
        "why_not": None if beats else why_not(out, s), "verdict": out["verdict"],
        "history": out["history"], "load_before": list(load0), "load_after": list(os.getloadavg()),
        "cpus": os.cpu_count(), "resumed_from": out["resumed_from"],
    }, result  # fmt: skip


def main() -> None:
    """Run the benchmark and print (and optionally write) its JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None)
    ap.add_argument("--report", type=Path, default=None, help="write the tune report here")
    ap.add_argument("--store", type=Path, default=None, help="checkpoint folder (resumable)")
    ap.add_argument("--generations", type=int, default=30)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--quick", action="store_true", help="2 generations at 4 samples")
    args = ap.parse_args()
    gens, samples = (2, 4) if args.quick else (args.generations, args.samples)
    result, tuned = run(gens, samples, args.store)
    result["quick"] = args.quick
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    if args.report is not None:  # after the JSON: a plot that fails loses no number
        from modelgen.tune.report import write_report

        write_report(tuned, args.report)
    r = result
    print(
        f"target: {r['generations']} generations x {r['population']} candidates x "
        f"{r['samples']} samples ({r['runs']} closed loops) in {r['wall_s']:.1f} s (cluster start "
        f"{r['cluster_start_s']:.1f} s) <= {TARGET_S:.0f} s: {'met' if r['met'] else 'NOT MET'}; "
        f"load {r['load_before'][0]:.1f} -> {r['load_after'][0]:.1f} on {r['cpus']} cores",
        file=sys.stderr,
    )
    print(
        f"{r['evaluations_per_s']:.2f} candidates/s, {r['loops_per_s']:.0f} loops/s against "
        f"{r['single_run_c_runs_per_s']:.0f} for one C run alone ({1e3 * r['single_run_c_s']:.2f}"
        f" ms): ratio per worker {r['ratio']:.2f}",
        file=sys.stderr,
    )
    print(
        f"held-out {QUANTILE}-quantile objective: best {r['best']['heldout']['objective']} "
        f"against the printed gains' {r['printed']['heldout']['objective']}: "
        f"{'beats them' if r['beats_printed_heldout'] else 'does not beat them: ' + r['why_not']}",
        file=sys.stderr,
    )


if __name__ == "__main__":
    main()
