"""Benchmark: `modelgen sweep` campaigns on the generated loop, C and numpy, plain and Dask.

    python bench/sweep.py [--json FILE] [--samples N] [--quick] [--only PART]

Every sample runs the case's generated loop (the driver's sampled-data method, compiled once
per worker; numpy: the loop's numpy module, vectorised). The case of the first three parts is
thesis-3.5's well-posed RDE controller (``rde_stable``: 10 s horizon, RK4 at 2 ms, 5000 steps
per sample), x0 varied by ``p=+-0.5``, no chunk store (nothing is loaded).

- target: ``--samples`` (default 10,000) runs on the C driver over a LocalCluster of 2
  single-threaded worker processes, wall time from starting the cluster to the last chunk
  (workers design the controller and compile the driver once each: included); the issue's
  target is < 60 s on this 2-core machine;
- samples per second for 1 and 2 workers (C), measured on a warm cluster (the design and the
  compile done; the 2-worker rate on the target's cluster once it has run), and for the numpy
  path on 1 worker;
- the Dask overhead: the same campaign as a plain in-process loop and as Dask tasks on one
  warm worker, for several chunk sizes; the extra time of Dask is fitted as a fixed cost per
  campaign plus ``overhead_per_task_ms`` per task, and the chunk size at which it stops
  mattering is the one whose per-task overhead is OVERHEAD_TOLERANCE of its compute time
  (``per_task / (OVERHEAD_TOLERANCE * plain time per sample)``);
- per_core: for each campaign of PER_CORE, the runs per second per core of a campaign on one
  warm worker (completed runs over its wall time) against the single-run C time (one nominal
  run of the driver alone, CPU time, best of REPS, on that worker): ``ratio`` is the campaign's
  rate over the bare driver's (1: the campaign costs nothing beyond the driver; the rest is
  the metrics, the Python around each run and Dask); the same by the worker's CPU time
  (``runs_per_cpu_s``, ``ratio_cpu``: what a free core would do). thesis-6.6 joins the list
  (its 60 s sampled-data experiment, 10,000 runs) once the experiment loop runs sweeps.

The machine is shared: each number is one run (the best of REPS for the overhead table).
``--quick`` runs every part on small campaigns (20 runs, numpy 4, two chunk sizes, per_core 4
runs each): a smoke run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from modelgen.verify.sweep import campaign as cp  # noqa: E402

TARGET_S = 60.0
OVERHEAD_TOLERANCE = 0.05
REPS = 2
CHUNKS = (5, 10, 25, 50, 125)
#: The per-core campaigns: scenario, case and what varies (SweepSpec fields).
PER_CORE = (
    ("thesis-3.5", "rde_stable", {"vary_x0": ("p=+-0.5",)}),
    ("thesis-5.7", "pdc", {"vary_disturbance": ("amplitude=+-50%",)}),
)


def _spec(samples: int, chunk: int, backend: str = "c") -> cp.SweepSpec:
    return cp.SweepSpec(
        "thesis-3.5",
        "rde_stable",
        samples,
        seed=0,
        vary_x0=("p=+-0.5",),
        chunk=chunk,
        backend=backend,
    )


def _timed(spec: cp.SweepSpec, client=None) -> tuple[float, cp.CampaignResult]:
    t0 = time.perf_counter()
    res = cp.run_campaign(spec, client=client)
    return time.perf_counter() - t0, res


def _cluster(workers: int):
    import logging

    from distributed import Client, LocalCluster

    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    return cluster, Client(cluster)


def target(client, samples: int, started: float, t0: float) -> dict:
    """The issue's campaign, cold: the cluster's start (``started`` s, from ``t0``) and the
    per-worker design and compile included."""
    seconds, res = _timed(_spec(samples, cp.DEFAULT_CHUNK), client)
    total = time.perf_counter() - t0
    out = cp.summary(res)
    return {
        "samples": samples,
        "completed": out["completed"],
        "riccati": out["riccati"],
        "cluster_start_s": started,
        "campaign_s": seconds,
        "wall_s": total,
        "target_s": TARGET_S,
        "met": total < TARGET_S,
    }


def rate(client, workers: int, samples: int, backend: str = "c") -> dict:
    """Samples per second of ``backend`` on a warm cluster of ``workers`` (every worker has
    designed the controller and compiled once); numpy runs one batch of ``samples`` (its speed
    comes from the batch axis)."""
    _timed(_spec(2 * workers, 1, backend), client)  # warm: every worker designs and compiles
    chunk = max(1, samples // (4 * workers)) if backend == "c" else samples
    s, _ = _timed(_spec(samples, chunk, backend), client)
    return {"samples": samples, "seconds": s, "samples_per_second": samples / s}


def overhead(client, samples: int, chunk_sizes: tuple[int, ...] = CHUNKS) -> dict:
    """Plain loop against Dask on one warm worker, per chunk size; the extra time is fitted as
    ``fixed + per_task * tasks`` (least squares over the chunk sizes)."""
    import numpy as np

    rows = {}
    _timed(_spec(2, 1), client)
    _timed(_spec(2, 1))  # this process designs and compiles once too
    for chunk in chunk_sizes:
        plain = min(_timed(_spec(samples, chunk))[0] for _ in range(REPS))
        dask = min(_timed(_spec(samples, chunk), client)[0] for _ in range(REPS))
        tasks = len(cp.chunks(samples, chunk))
        rows[str(chunk)] = {
            "tasks": tasks,
            "plain_s": plain,
            "dask_s": dask,
            "ratio": dask / plain,
        }
    tasks = np.array([r["tasks"] for r in rows.values()], dtype=float)
    extra = np.array([r["dask_s"] - r["plain_s"] for r in rows.values()])
    per_task, fixed = np.polyfit(tasks, extra, 1)
    per_sample = min(r["plain_s"] for r in rows.values()) / samples
    # the chunk whose task overhead is OVERHEAD_TOLERANCE of its own compute time
    stops = max(per_task, 0.0) / (OVERHEAD_TOLERANCE * per_sample)
    return {
        "samples": samples,
        "chunks": rows,
        "overhead_per_task_ms": 1e3 * per_task,
        "overhead_per_campaign_ms": 1e3 * fixed,
        "plain_ms_per_sample": 1e3 * per_sample,
        "chunk_where_overhead_stops_mattering": int(np.ceil(stops)),
        "tolerance": OVERHEAD_TOLERANCE,
    }


def _single_run_s(spec: cp.SweepSpec) -> float:
    """On a worker: the driver's CPU time for one nominal run of the spec's case (best of
    REPS; the worker's compiled loop, as its chunks use it)."""
    from modelgen.codegen.integrators import DEFAULT_INTEGRATOR
    from modelgen.verify.closed_loop import loop_initial_state, loop_parameters
    from modelgen.verify.sweep.batch import sample_steps

    runner = cp._context(cp.resolve(spec))
    setup, case = runner.setup, runner.case
    dt, _, ks = sample_steps(setup)
    p, z0 = loop_parameters(setup, case), loop_initial_state(setup, case)
    best = float("inf")
    for _ in range(REPS + 1):  # the first one warms the caches
        t0 = time.process_time()
        runner.engine.simulate(p, z0, ks * dt, method="sampled", dt=dt,
                               tableau=DEFAULT_INTEGRATOR)  # fmt: skip
        best = min(best, time.process_time() - t0)
    return best


def _cpu_s() -> float:
    """On a worker: its process's CPU time so far."""
    return time.process_time()


def per_core(client, samples: int) -> dict:
    """Runs per second per core of each PER_CORE campaign on one warm worker, against the
    single-run C time on that worker: by wall time (what a user waits for; on a shared machine
    the worker gets less than a core) and by the worker process's CPU time (``per_cpu_s``)."""
    out = {}
    for scenario, case, vary in PER_CORE:
        spec = cp.SweepSpec(scenario, case, samples, chunk=max(1, samples // 4), backend="c",
                            **vary)  # fmt: skip
        _timed(cp.SweepSpec(scenario, case, 2, chunk=1, backend="c", **vary), client)  # warm
        single = client.submit(_single_run_s, spec, pure=False).result()
        before = sum(client.run(_cpu_s).values())
        seconds, res = _timed(spec, client)
        cpu = sum(client.run(_cpu_s).values()) - before
        done = cp.summary(res)["completed"]
        rate = done / seconds
        out[f"{scenario}/{case}"] = {
            "samples": samples,
            "status": cp.summary(res)["riccati"],
            "single_run_c_s": single,
            "single_run_c_runs_per_s": 1.0 / single,
            "runs_per_s_per_core": rate,
            "ratio": rate * single,
            "runs_per_cpu_s": done / cpu,
            "ratio_cpu": done / cpu * single,
        }
    return out


def run(parts: set[str], quick: bool, samples: int) -> dict:
    """The parts asked for, on two clusters: 2 workers (the cold target, then its warm rate)
    and 1 worker (the warm rates of C and numpy, the overhead table)."""
    result: dict = {}
    if parts & {"target", "rates"}:
        t0 = time.perf_counter()
        cluster, client = _cluster(2)
        try:
            started = time.perf_counter() - t0
            if "target" in parts:
                result["target"] = target(client, 20 if quick else samples, started, t0)
            if "rates" in parts:
                result["rates"] = {"c_2_worker": rate(client, 2, 20 if quick else 1000)}
        finally:
            client.close()
            cluster.close()
    if parts & {"rates", "overhead", "per_core"}:
        cluster, client = _cluster(1)
        try:
            if "rates" in parts:
                result["rates"]["c_1_worker"] = rate(client, 1, 20 if quick else 1000)
                result["rates"]["numpy_1_worker"] = rate(client, 1, 4 if quick else 200, "numpy")
            if "overhead" in parts:
                result["overhead"] = (
                    overhead(client, 10, CHUNKS[:2]) if quick else overhead(client, 250)
                )
            if "per_core" in parts:
                result["per_core"] = per_core(client, 4 if quick else 200)
        finally:
            client.close()
            cluster.close()
    return result


def main() -> None:
    """Run the benchmark and print (and optionally write) its JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None)
    ap.add_argument("--samples", type=int, default=10_000)
    ap.add_argument("--quick", action="store_true", help="small campaigns (a smoke run)")
    ap.add_argument(
        "--only",
        choices=("target", "rates", "overhead", "per_core"),
        default=None,
        help="run one part",
    )
    args = ap.parse_args()
    parts = {"target", "rates", "overhead", "per_core"} if args.only is None else {args.only}
    result = run(parts, args.quick, args.samples)
    result["quick"] = args.quick
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    t = result.get("target")
    if t is not None:
        print(
            f"target: {t['samples']} runs in {t['wall_s']:.1f} s (cluster start "
            f"{t['cluster_start_s']:.1f} s) < {TARGET_S:.0f} s: "
            f"{'met' if t['met'] else 'NOT MET'}",
            file=sys.stderr,
        )
    for name, r in result.get("per_core", {}).items():
        print(
            f"{name}: {r['runs_per_s_per_core']:.0f} runs/s/core in a campaign against "
            f"{r['single_run_c_runs_per_s']:.0f} for the driver alone (one run on C: "
            f"{1e3 * r['single_run_c_s']:.2f} ms): ratio {r['ratio']:.2f} "
            f"({r['runs_per_cpu_s']:.0f} runs per CPU second of the worker: "
            f"{r['ratio_cpu']:.2f})",
            file=sys.stderr,
        )


if __name__ == "__main__":
    main()
