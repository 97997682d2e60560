"""Independent jobs on worker processes, their results in the jobs' order (build and verify)."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["cpu_jobs", "run_in_processes"]


def cpu_jobs() -> int:
    """One worker per core (``--jobs auto``)."""
    return max(1, os.cpu_count() or 1)


def run_in_processes(
    jobs: Sequence[tuple[Callable[..., Any], tuple]],
    workers: int,
    labels: Sequence[str],
    say: Callable[[str], None] | None = None,
) -> list[Any]:
    """``[f(*args) for f, args in jobs]`` on up to ``workers`` spawned processes.

    Spawned, not forked: no state is shared, so a job must carry what it needs (its functions
    picklable, defined at module level). Results come back in the jobs' order whichever
    finished first, so what a caller assembles from them does not depend on scheduling; ``say``
    hears each job finish, with those still running. An exception in a job is raised here.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    say = say or (lambda _m: None)
    workers = max(1, min(workers, len(jobs)))
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=context) as pool:
        futures = {pool.submit(f, *args): k for k, (f, args) in enumerate(jobs)}
        done: dict[int, Any] = {}
        say(f"{len(jobs)} jobs on {workers} processes: " + ", ".join(labels))
        for fut in as_completed(futures):
            k = futures[fut]
            done[k] = fut.result()
            running = [labels[j] for j in range(len(jobs)) if j not in done]
            say(f"{labels[k]} done ({len(done)}/{len(jobs)})"
                + (f"; running: {', '.join(running)}" if running else ""))  # fmt: skip
    return [done[k] for k in range(len(jobs))]
