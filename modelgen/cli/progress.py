"""Progress on stderr for every long command: rich on a terminal, plain lines otherwise.

On a terminal a spinner names the current stage, and a bar with ETA takes over once the work
is counted (a sweep's samples). Without one (CI, a pipe), once a run is
``MODELGEN_PROGRESS_EVERY`` seconds old (default 5; a quicker run says nothing, so a mistake
stays one line), each stage is one line when it starts, and a heartbeat line repeats the stage
and the elapsed time whenever nothing was said for that long, so no run is silent for longer.
``--quiet`` (on ``modelgen`` or on any command) turns it all off. Progress never goes to
stdout, which carries ``--json -`` output.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Iterator

import click

#: The environment variable giving the heartbeat period in seconds (tests set it small).
EVERY_ENV = "MODELGEN_PROGRESS_EVERY"
DEFAULT_EVERY = 5.0
_QUIET_KEY = "modelgen.quiet"


def set_quiet(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    """The ``--quiet`` callback: marks the whole invocation quiet (the group's flag and a
    command's flag are one setting, kept in the root context so no run leaks into the next)."""
    if value:
        ctx.find_root().meta[_QUIET_KEY] = True


def quiet_option() -> click.Option:
    """The ``--quiet`` option, as the group and every command carry it."""
    return click.Option(
        ["-q", "--quiet"],
        is_flag=True,
        expose_value=False,
        callback=set_quiet,
        help="no progress on stderr (results, warnings and errors stay)",
    )


def _quiet() -> bool:
    ctx = click.get_current_context(silent=True)
    return bool(ctx is not None and ctx.find_root().meta.get(_QUIET_KEY))


def heartbeat_every() -> float:
    """The heartbeat period: ``MODELGEN_PROGRESS_EVERY`` seconds if it is a positive number."""
    try:
        every = float(os.environ.get(EVERY_ENV, DEFAULT_EVERY))
    except ValueError:
        return DEFAULT_EVERY
    return every if every > 0 else DEFAULT_EVERY


class Reporter:
    """Where a command tells its progress: ``step(name)`` for a stage, ``count(done, total)``
    for counted work. Quiet, it says nothing."""

    def __init__(self, task: str) -> None:
        self.task, self.stage = task, ""
        self.done: int | None = None
        self.total: int | None = None
        self.t0 = time.perf_counter()

    def __call__(self, name: str) -> None:
        self.step(name)

    def step(self, name: str) -> None:
        """Move on to stage ``name``."""
        self.stage = name

    def count(self, done: int, total: int) -> None:
        """``done`` of ``total`` units of the current stage are finished."""
        self.done, self.total = done, total

    def close(self) -> None:
        """Stop reporting (the context manager calls it)."""


class _Lines(Reporter):
    """Plain lines: one per stage, one per heartbeat (from a daemon thread)."""

    def __init__(self, task: str, every: float) -> None:
        super().__init__(task)
        self.every, self.lock, self.stopped = every, threading.Lock(), threading.Event()
        self.said = self.t0
        self.thread = threading.Thread(target=self._beat, daemon=True)
        self.thread.start()

    def _started(self) -> bool:
        # a run shorter than one period says nothing: a quick command, or a mistake's one line
        return time.perf_counter() - self.t0 >= self.every

    def step(self, name: str) -> None:
        with self.lock:
            if name != self.stage:
                self.stage, self.done, self.total = name, None, None
                if self._started():
                    self._say(self._line())

    def count(self, done: int, total: int) -> None:
        with self.lock:
            first = self.total is None
            self.done, self.total = done, total
            if (first or done == total) and self._started():
                self._say(self._line())

    def _line(self, beat: bool = False) -> str:
        head = f"modelgen: {self.task}" + (f": {self.stage}" if self.stage else "")
        elapsed = time.perf_counter() - self.t0
        if self.total is not None and self.done is not None:
            rate = self.done / elapsed if elapsed > 0 else 0.0
            eta = f", ETA {(self.total - self.done) / rate:.0f} s" \
                if rate > 0 and self.done < self.total else ""  # fmt: skip
            return f"{head}: {self.done}/{self.total}, {elapsed:.0f} s{eta}"
        return f"{head}, {elapsed:.0f} s" if beat else head

    def _say(self, line: str) -> None:
        self.said = time.perf_counter()
        click.echo(line, err=True)

    def _beat(self) -> None:
        while not self.stopped.wait(self.every / 4):
            with self.lock:
                if time.perf_counter() - self.said >= self.every and not self.stopped.is_set():
                    self._say(self._line(beat=True))

    def close(self) -> None:
        self.stopped.set()
        self.thread.join()


class _Rich(Reporter):
    """A rich spinner naming the stage; a bar with ETA once the work is counted."""

    def __init__(self, task: str, console) -> None:
        super().__init__(task)
        self.console, self.bar, self.bar_task = console, None, None
        self.status = console.status(f"modelgen {task}", spinner="dots")
        self.status.start()

    def step(self, name: str) -> None:
        self.stage = name
        if self.bar is not None:
            self.bar.update(self.bar_task, description=self._label())
        else:
            self.status.update(f"modelgen {self._label()}")

    def _label(self) -> str:
        return self.task + (f": {self.stage}" if self.stage else "")

    def count(self, done: int, total: int) -> None:
        if self.bar is None:
            self._start_bar()
        self.bar.update(self.bar_task, completed=done, total=total)

    def _start_bar(self) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.status.stop()
        self.bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                            TimeElapsedColumn(), "ETA", TimeRemainingColumn(),
                            console=self.console)  # fmt: skip
        self.bar.start()
        self.bar_task = self.bar.add_task(self._label(), total=None)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
        else:
            self.status.stop()


@contextlib.contextmanager
def progress(task: str) -> Iterator[Reporter]:
    """Report the progress of ``task`` on stderr (see the module docstring); yields the
    :class:`Reporter`, which is also ``step(name)`` as a callable."""
    from rich.console import Console

    console = Console(stderr=True)
    if _quiet():
        reporter = Reporter(task)
    elif console.is_terminal:
        reporter = _Rich(task, console)
    else:
        reporter = _Lines(task, heartbeat_every())
    try:
        yield reporter
    finally:
        reporter.close()
