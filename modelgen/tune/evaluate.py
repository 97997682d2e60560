"""One candidate's closed loops: the case redesigned with the candidate's fields, run on the
sweep's compiled C loop (the generic sampled-data loop, or an ``[experiment]``'s), one row per
sample.

Rules (``modelgen tune`` prints them):

- A candidate is the case with its range entries replaced, designed again through its kind
  (a field that feeds a design, such as poles or lambda, changes the gains it yields).
- The loop is compiled once per rendered source: a candidate whose fields only change the
  loop's run-time parameters (gains) reuses the compiled library; one that changes the
  generated C (a structural field) gets its own, compiled once per process.
- Sample i of a candidate is sample i of a ``modelgen sweep`` campaign with the same seed and
  variations (``SeedSequence(seed, spawn_key=(i,))``; instrument noise ``(i, 1)``): every
  candidate meets the same vehicles and the same noise.
- A candidate that cannot be designed has every sample infeasible, its reason counted.
"""

from __future__ import annotations

import hashlib
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.errors import ModelgenError
from modelgen.tune.problem import TuneSpec, with_fields

__all__ = ["RULES", "Context", "context", "evaluate", "trajectory"]

RULES = (
    "a candidate is the case with its range entries replaced, designed again through its kind",
    "the compiled C loop is reused while the rendered C is unchanged, else compiled once more",
    "sample i is sample i of modelgen sweep with the same seed and variations: the training "
    "set is samples 0..N-1, the held-out set samples N..2N-1 (disjoint seeds)",
)


@dataclass
class Context:
    """Per process and scenario content: the sweep campaign that draws the samples, whether
    the scenario is an experiment, and the compiled loops by source digest."""

    campaign: Any
    experiment: bool
    libraries: dict[str, Any] = field(default_factory=dict)
    workdirs: list[Any] = field(default_factory=list)


_CONTEXTS: dict[tuple, Context] = {}
_LOCK = threading.Lock()


def context(spec: TuneSpec) -> Context:
    """The run's context in this process (built once; Dask workers keep theirs)."""
    from modelgen.verify.sweep.campaign import SweepSpec, resolve
    from modelgen.verify.sweep.experiment import is_experiment

    sweep = SweepSpec(spec.scenario, spec.case, 2 * spec.samples, spec.seed, spec.vary,
                      spec.vary_x0, backend="c", vary_disturbance=spec.vary_disturbance,
                      plugins=spec.plugins)  # fmt: skip
    path = Path(spec.scenario)
    # the file's state in the key: an edited scenario is resolved again, an unchanged one is
    # not resolved once per candidate
    stamp = path.stat().st_mtime_ns if path.suffix == ".toml" and path.is_file() else None
    key = (sweep, stamp)
    with _LOCK:
        if key not in _CONTEXTS:
            campaign = resolve(sweep, nominal_ok=True)
            _CONTEXTS[key] = Context(campaign, is_experiment(campaign.scenario))
        return _CONTEXTS[key]


def _library(ctx: Context, digest: str, build):
    """The compiled loop of a source digest, compiling it with ``build(workdir)`` once."""
    with _LOCK:
        if digest not in ctx.libraries:
            tmp = tempfile.TemporaryDirectory(prefix="modelgen-tune-")
            ctx.workdirs.append(tmp)
            ctx.libraries[digest] = build(tmp.name)
        return ctx.libraries[digest]


def _infeasible(start: int, stop: int, reason: str) -> list[dict[str, Any]]:
    return [{"sample": i, "skipped": "", "status": "not_designed", "event": reason}
            for i in range(start, stop)]  # fmt: skip


def evaluate(spec: TuneSpec, values, start: int, stop: int) -> list[dict[str, Any]]:
    """Samples start..stop-1 of the candidate ``values`` (one per range): a row each with
    ``sample``, ``skipped`` (an unphysical draw's reason, or ""), ``status`` ("ok": ran to
    the horizon), ``event`` and the run's metrics."""
    ctx = context(spec)
    sc = with_fields(ctx.campaign.scenario, spec.case, spec.ranges, values)
    try:
        if ctx.experiment:
            return _experiment_rows(ctx, sc, spec.case, start, stop)
        return _generic_rows(ctx, sc, spec.case, start, stop)
    except ModelgenError as err:
        return _infeasible(start, stop, " ".join(str(err).split()))


def _generic_setup(ctx: Context, sc, case: str):
    """The designed candidate and its compiled loop runner."""
    from modelgen.codegen.loop.runtime import compile_loop
    from modelgen.verify.closed_loop import build_setup, case_loop, loop_files, loop_module_name
    from modelgen.verify.sweep.batch import LoopRunner, find_driver_compiler

    setup = build_setup(sc, only=[case])
    if case in setup.skipped:
        raise ModelgenError(f"case {case} cannot be simulated: {setup.skipped[case]}")
    cc = next(c for c in setup.cases if c.name == case)
    loop, files = case_loop(setup, cc), loop_files(setup, cc)
    digest = hashlib.sha256(repr(sorted(files.items())).encode()).hexdigest()
    name = loop_module_name(cc)
    compiler = find_driver_compiler()
    if compiler is None:
        raise ModelgenError("modelgen tune runs the compiled C loop: no C compiler (gcc, clang)")
    engine = _library(ctx, digest, lambda d: compile_loop(files, name, loop, d, compiler=compiler))
    return LoopRunner(setup, cc, "c", engine)


def _generic_rows(ctx: Context, sc, case: str, start: int, stop: int):
    from modelgen.verify.sweep.batch import sampled_rows
    from modelgen.verify.sweep.campaign import draw_samples
    from modelgen.verify.sweep.sampling import DISTURBANCE_KNOBS

    runner = _generic_setup(ctx, sc, case)
    c = ctx.campaign
    rows, runnable, x0s, ps, knobs = [], [], [], [], []
    for i, _, x0, params, reason in draw_samples(c, start, stop):
        rows.append({"sample": i, "skipped": reason or "", "status": "", "event": ""})
        if reason is None:
            runnable.append(len(rows) - 1)
            x0s.append(x0)
            ps.append([params[n] for n in c.param_order])
            knobs.append([params[f"d:{k}"] for k in DISTURBANCE_KNOBS])
    if runnable:
        p = np.array(ps, dtype=float) if c.param_order else None
        sampled = runner.run(np.array(x0s), p, np.array(knobs, dtype=float))
        for k, res in zip(runnable, sampled_rows(runner.setup, runner.case, sampled), strict=True):
            rows[k].update(**res)
    return rows


def _experiment_setup(ctx: Context, sc, case: str):
    """The candidate's rig, law, controller, loop and compiled experiment."""
    from modelgen.codegen.compile import find_compiler
    from modelgen.codegen.loop.experiment import experiment_loop, render_experiment
    from modelgen.codegen.loop.experiment_runtime import compile_experiment
    from modelgen.controllers.sampled import case_controller, rig, sampled_law

    spec = sc.case(case)
    rig_ = rig(sc)
    law = sampled_law(sc, spec, rig_)
    ctrl = case_controller(sc, spec)
    loop = experiment_loop(sc, ctrl, law)
    source = render_experiment(sc, ctrl, law, rig_.curve, loop=loop)
    digest = hashlib.sha256(repr(sorted(source.files.items())).encode()).hexdigest()
    cc = next((c for c in ("gcc", "clang") if find_compiler(c)), None)
    if cc is None:
        raise ModelgenError("modelgen tune runs the compiled C loop: no C compiler (gcc, clang)")
    lib = _library(ctx, digest, lambda d: compile_experiment(source, Path(d), compiler=cc))
    return rig_, law, ctrl, loop, lib


def _experiment_runs(ctx: Context, sc, case: str, start: int, stop: int):
    """The rows before their metrics, and (row index, ExperimentRun) of each sample that ran."""
    from modelgen.codegen.loop.experiment_runtime import ROWS, ExperimentRig, ExperimentRows
    from modelgen.verify.experiment_compiled import run_of
    from modelgen.verify.sweep.campaign import draw_samples
    from modelgen.verify.sweep.experiment import BATCH, runnable_samples

    rig_, law, ctrl, loop, lib = _experiment_setup(ctx, sc, case)
    rows, todo = runnable_samples(ctx.campaign, draw_samples(ctx.campaign, start, stop), loop, ctrl)
    er, fw, runs = ExperimentRig.of(rig_, law.measured), law.firmware_values(), []
    for a in range(0, len(todo), BATCH):
        part = todo[a : a + BATCH]
        recorded, results = lib.simulate_batch(
            er, np.array([t[1] for t in part]), fw, np.array([t[2] for t in part]),
            [t[3] for t in part], record=tuple(n for n, _ in ROWS),
        )  # fmt: skip
        for j, (k, *_) in enumerate(part):
            status, index, n, t_end = results[j]
            out = ExperimentRows({name: v[j, :n] for name, v in recorded.items()}, status,
                                 index, n, t_end)  # fmt: skip
            runs.append((k, run_of(sc, law, lib.source, out, rig_.dt), status, t_end))
    return rows, runs, rig_, law


def _experiment_rows(ctx: Context, sc, case: str, start: int, stop: int):
    from modelgen.verify.sweep.experiment import experiment_run_metrics

    rows, runs, rig_, law = _experiment_runs(ctx, sc, case, start, stop)
    for row in rows:
        row.pop("riccati", None)
        row.setdefault("status", "")
        row.setdefault("event", "")
    for k, run, status, t_end in runs:
        rows[k].update(status=status, t_end=t_end, **experiment_run_metrics(run, rig_, law))
    return rows


def trajectory(spec: TuneSpec, values) -> dict[str, Any]:
    """The nominal closed loop of a candidate (no variation drawn; an experiment's noise from
    its own seed) for the report's overlay: ``t``, the plant ``states`` and ``x``, the
    controls ``u`` (the law's command) and their names, the ``reference`` of each tracked
    state."""
    ctx = context(spec)
    sc = with_fields(ctx.campaign.scenario, spec.case, spec.ranges, values)
    if ctx.experiment:
        return _experiment_trajectory(ctx, sc, spec.case)
    runner = _generic_setup(ctx, sc, spec.case)
    s = runner.run(np.array([ctx.campaign.x0]))
    model = runner.setup.model
    names = [st.name for st in model.states]
    tracked = list(sc.tracked_states(np.array(names)))
    ref = {str(n): s.xr[:, 0, k] for k, n in enumerate(tracked) if k < s.xr.shape[-1]}
    return {"t": s.t, "x": s.x[:, 0], "u": s.u[:, 0], "states": names,
            "inputs": [u.name for u in model.inputs], "reference": ref}  # fmt: skip


def _experiment_trajectory(ctx: Context, sc, case: str) -> dict[str, Any]:
    from modelgen.codegen.loop.experiment_runtime import ExperimentRig
    from modelgen.verify.experiment_compiled import loop_vector

    rig_, law, ctrl, loop, lib = _experiment_setup(ctx, sc, case)
    c = ctx.campaign
    plant = [c.params[n] for n in c.param_order]
    p = loop_vector(loop.layout, plant, ctrl)
    runs = _single_run(lib, ExperimentRig.of(rig_, law.measured), p, law, c.x0, rig_)
    run = _as_run(sc, law, lib, runs, rig_)
    model = sc.model()
    ref = {n: run.r[:, k] for k, n in enumerate(run.tracked)}
    return {"t": run.t, "x": run.x, "u": run.force,
            "states": [st.name for st in model.states],
            "inputs": [u.name for u in model.inputs], "reference": ref}  # fmt: skip


def _single_run(lib, er, p, law, x0, rig_):
    from modelgen.codegen.loop.experiment_runtime import ROWS

    return lib.simulate_batch(er, np.array([p]), law.firmware_values(), np.array([x0]),
                              [int(rig_.seed)], record=tuple(n for n, _ in ROWS))  # fmt: skip


def _as_run(sc, law, lib, runs, rig_):
    from modelgen.codegen.loop.experiment_runtime import ExperimentRows
    from modelgen.verify.experiment_compiled import run_of

    recorded, results = runs
    status, index, n, t_end = results[0]
    out = ExperimentRows({k: v[0, :n] for k, v in recorded.items()}, status, index, n, t_end)
    return run_of(sc, law, lib.source, out, rig_.dt)
