"""A run is the same however it is run: interrupted and resumed from its checkpoint, in this
process or on one or two Dask workers."""

from __future__ import annotations

import pytest


def _same(a, b) -> None:
    assert a.history == b.history
    assert a.best == b.best and a.initial == b.initial
    assert (a.evaluations, a.runs, a.generations) == (b.evaluations, b.runs, b.generations)


def test_an_interrupted_run_resumes_from_its_checkpoint_with_nothing_lost(toy_spec, tmp_path):
    from modelgen.tune.optimise import run_tune

    spec = toy_spec(budget=24, samples=2, vary_x0=("x=+-0.5",))
    whole = run_tune(spec)

    def interrupt(generation: int) -> None:
        if generation == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_tune(spec, store=tmp_path, after_generation=interrupt)
    seen = []
    resumed = run_tune(spec, store=tmp_path, after_generation=seen.append)
    assert resumed.resumed_from == 2 and seen == [3, 4]  # only the generations not saved
    _same(resumed, whole)
    # a finished run's checkpoint answers the same run again without evaluating a generation
    seen.clear()
    again = run_tune(spec, store=tmp_path, after_generation=seen.append)
    assert seen == [] and again.resumed_from == 4
    _same(again, whole)


def test_the_same_seed_gives_the_same_result_in_one_process_or_on_two_workers(toy_spec):
    # one process is the one-worker case without Dask's start-up (the same evaluate per
    # candidate); two workers split each generation between them
    from modelgen.tune.optimise import run_tune
    from modelgen.verify.sweep.campaign import dask_client

    spec = toy_spec(budget=12, samples=2, vary_x0=("x=+-0.5",), seed=3)
    here = run_tune(spec)
    with dask_client(None, 2) as client:
        _same(run_tune(spec, client=client), here)
    assert run_tune(toy_spec(budget=12, samples=2, vary_x0=("x=+-0.5",), seed=4)).history != (
        here.history
    )
