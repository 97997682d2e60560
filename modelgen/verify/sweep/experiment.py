"""Campaigns of a sampled-data experiment: a chunk of samples on the compiled C experiment.

A scenario with an ``[experiment]`` (thesis-6.6) is swept as its sampled-data loop
(:mod:`modelgen.codegen.loop.experiment`: instruments, link delay, the firmware step, the
thruster chain), never as the generic continuous loop. Sample i of a campaign draws its
varied plant parameters and initial state as every campaign's samples do
(``modelgen.verify.sweep.campaign``, ``SeedSequence(seed, spawn_key=(i,))``, handed in drawn) and
its instrument noise from :func:`noise_seed` (``SeedSequence(seed, spawn_key=(i, 1))``): both
depend on the campaign seed and the sample index alone, not on chunks or workers.

:func:`run_experiment_chunk` is the entry point :func:`~modelgen.verify.sweep.campaign.
run_chunk` hands such a scenario to: its rows have the campaign's columns (``sample``, the
varied values, ``skipped``, ``riccati`` as the run's status, ``t_end``) and the experiment's
metrics (:func:`modelgen.verify.experiment.case_metrics` and the STA's convergence and
chattering per channel), every one a float (NaN for "never").
"""

from __future__ import annotations

import tempfile
import threading
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.errors import ModelgenError

__all__ = [
    "BACKEND",
    "BATCH",
    "noise_seed",
    "is_experiment",
    "run_experiment_chunk",
    "runnable_samples",
    "experiment_run_metrics",
]

#: What ``modelgen sweep`` reports as the loop that ran.
BACKEND = ("c (the sampled-data experiment of [experiment]: instruments, link delay, the "
           "firmware step, the thruster chain)")  # fmt: skip
#: Runs per call of the batched C entry: their rows (26 doubles a sample) stay ~10 MB.
BATCH = 16
_CONTEXT: dict[tuple, Any] = {}
_LOCK = threading.Lock()


def noise_seed(seed: int, index: int) -> int:
    """The instrument noise seed of campaign sample ``index``: the first 64-bit word of
    ``SeedSequence(seed, spawn_key=(index, 1))``."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(int(index), 1))
    return int(ss.generate_state(1, np.uint64)[0])


def is_experiment(scenario) -> bool:
    """Whether a scenario runs as its sampled-data experiment."""
    return bool(scenario.section("experiment"))


def experiment_backend(spec):
    """The spec with the backend an ``[experiment]`` campaign runs on (the compiled C
    experiment), and what the summary says ran; a one-line error for ``--backend numpy`` or
    without a compiler."""
    from dataclasses import replace

    from modelgen.codegen.compile import find_compiler

    if spec.backend == "numpy":
        raise ModelgenError("--backend numpy: an [experiment] scenario runs only as its "
                            "compiled sampled-data loop (--backend c or auto)")  # fmt: skip
    cc = next((c for c in ("gcc", "clang") if find_compiler(c)), None)
    if cc is None:
        raise ModelgenError("an [experiment] campaign needs a C compiler (gcc, clang)")
    return replace(spec, backend="c"), f"{BACKEND}, {cc}"


def _context(campaign):
    """The case's rig, law, compiled experiment and loop layout, once per process and
    scenario file content (the library is compiled in a folder that is removed once loaded)."""
    key = (str(campaign.scenario.path), campaign.spec.case, campaign.scenario_hash)
    with _LOCK:
        if key not in _CONTEXT:
            _CONTEXT[key] = _build(campaign)
        return _CONTEXT[key]


def _build(campaign):
    from modelgen.codegen.compile import find_compiler
    from modelgen.codegen.loop.experiment import experiment_loop, render_experiment
    from modelgen.codegen.loop.experiment_runtime import ExperimentRig, compile_experiment
    from modelgen.controllers.sampled import case_controller, rig, sampled_law

    sc = campaign.scenario
    spec = sc.case(campaign.spec.case)
    rig_ = rig(sc)
    law = sampled_law(sc, spec, rig_)
    ctrl = case_controller(sc, spec)
    loop = experiment_loop(sc, ctrl, law)
    cc = next((c for c in ("gcc", "clang") if find_compiler(c)), None)
    if cc is None:
        raise ModelgenError("an [experiment] campaign needs a C compiler (gcc, clang)")
    with tempfile.TemporaryDirectory(prefix="modelgen-sweep-exp-") as tmp:
        lib = compile_experiment(render_experiment(sc, ctrl, law, rig_.curve, loop=loop),
                                 Path(tmp), compiler=cc)  # fmt: skip
    return rig_, law, ctrl, loop, lib, ExperimentRig.of(rig_, law.measured)


def _number(value, never: float = float("nan")) -> float:
    """A metric as a float: None (never, or not defined) as ``never``."""
    return never if value is None else float(value)


def experiment_run_metrics(run, rig_, law) -> dict[str, float]:
    """The experiment's metrics of one run, flat: the case metrics, then the STA's
    ``sta_t_converged_<axis>`` (inf: never) and ``sta_chattering_rms_<axis>``."""
    from modelgen.verify.experiment import case_metrics, sta_report

    m = case_metrics(run, rig_, law)
    out = {k: _number(v) for k, v in m.items() if k not in ("status", "samples")}
    sta = sta_report(run, law)
    for axis, v in sta["t_converged"].items():
        out[f"sta_t_converged_{axis}"] = _number(v, float("inf"))
    for axis, v in sta["chattering_rms"].items():
        out[f"sta_chattering_rms_{axis}"] = _number(v)
    return out


def runnable_samples(campaign, drawn, loop, ctrl):
    """The chunk's rows before simulation, and (row, loop vector, x0, noise seed) of each
    sample that runs."""
    from modelgen.verify.experiment_compiled import loop_vector

    rows, todo = [], []
    for i, cols, x0, params, reason in drawn:
        rows.append({"sample": i, **cols, "skipped": reason or "", "riccati": ""})
        if reason is None:
            plant = [params[n] for n in campaign.param_order]
            knobs = (params["d:amplitude"], params["d:phase"])
            p = loop_vector(loop.layout, plant, ctrl, knobs)
            todo.append((len(rows) - 1, p, x0, noise_seed(campaign.spec.seed, i)))
    return rows, todo


def run_experiment_chunk(campaign, drawn) -> list[dict[str, Any]]:
    """The samples ``drawn`` of an ``[experiment]`` campaign (a resolved
    :class:`~modelgen.verify.sweep.campaign.Campaign`; ``(index, columns, x0, parameters, skip
    reason)`` each, as :func:`~modelgen.verify.sweep.campaign.run_chunk` draws them) on the
    compiled C experiment, in batches of :data:`BATCH` runs: a row each (module docstring)."""
    from modelgen.codegen.loop.experiment_runtime import ROWS, ExperimentRows
    from modelgen.verify.experiment_compiled import run_of

    if not is_experiment(campaign.scenario):
        raise ModelgenError(f"{campaign.scenario.path.name}: no [experiment] section")
    rig_, law, ctrl, loop, lib, er = _context(campaign)
    rows, todo = runnable_samples(campaign, drawn, loop, ctrl)
    fw = law.firmware_values()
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
            run = run_of(campaign.scenario, law, lib.source, out, rig_.dt)
            rows[k].update(riccati=status, t_end=t_end, **experiment_run_metrics(run, rig_, law))
    return rows
