"""Independent jobs on worker processes, their results in the jobs' order (build and verify).

The workers end with the process that started them: killed with SIGKILL, a ``modelgen verify
--jobs 2`` leaves no worker behind still running its scenario (writing plots into the report
folder and compiled objects into a work folder nobody removes). On Linux the kernel kills a
worker when its parent dies (``prctl(PR_SET_PDEATHSIG, SIGKILL)``, set as the worker starts);
elsewhere a thread in the worker watches for its parent to change.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["cpu_jobs", "run_in_processes", "die_with_parent"]

#: Seconds between two looks at the parent where the kernel cannot be asked to signal.
PARENT_POLL_S = 0.5


def cpu_jobs() -> int:
    """One worker per core (``--jobs auto``)."""
    return max(1, os.cpu_count() or 1)


def _kernel_kills_on_parent_death() -> bool:
    """Ask Linux to SIGKILL this process when its parent thread ends; False elsewhere."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return False
    pr_set_pdeathsig = 1
    return prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0) == 0


def die_with_parent(parent: int) -> None:
    """A worker's initializer: end this process when the process ``parent`` (its parent,
    which passed its pid) dies, whatever kills it."""
    kernel = _kernel_kills_on_parent_death()
    if os.getppid() != parent:  # the parent died before the kernel was asked
        os._exit(1)
    if kernel:
        return

    def watch() -> None:
        while os.getppid() == parent:
            threading.Event().wait(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="modelgen-parent-watch", daemon=True).start()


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
    A worker dies with this process (:func:`die_with_parent`).
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    say = say or (lambda _m: None)
    workers = max(1, min(workers, len(jobs)))
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        workers, mp_context=context, initializer=die_with_parent, initargs=(os.getpid(),)
    )
    with pool:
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
