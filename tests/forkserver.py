"""A warm modelgen process that runs CLI commands in forked children and kills them on request.

Starting Python and importing modelgen takes about a second, most of what a short command
costs, and nothing is written meanwhile: a kill test that starts ``modelgen`` afresh for each of
fifty kills spends its time (and most of its kills) there. The server imports modelgen once,
runs warm-up commands in its own process (the lazy imports, the source hashes, the build cache),
then for each request forks a child that runs the real ``modelgen`` entry point (the click group
of :mod:`modelgen.cli`) on the request's arguments, its stdout and stderr going to a log file,
and sends the child SIGKILL a given number of seconds after the fork. The child is a process of
its own, killed by the kernel like any other: only the interpreter's start-up is skipped.

Run as a script it serves one JSON request per line of stdin and answers one JSON line each;
:class:`ForkServer` is the test side.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Outcome:
    """How a forked command ended: its exit code (None when a signal ended it), the signal,
    and the seconds from the fork to its end."""

    exit: int | None
    signal: int | None
    seconds: float

    @property
    def killed(self) -> bool:
        """Whether the kill came before the command ended on its own."""
        return self.signal == signal.SIGKILL


class ForkServer:
    """The server process (:func:`serve`), started with ``env`` and its stderr in ``log``."""

    def __init__(self, env: dict[str, str], log: Path) -> None:
        self.log = Path(log)
        with open(self.log, "w") as err:
            self.proc = subprocess.Popen(
                [sys.executable, __file__],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=err,
                text=True,
                env=env,
            )

    def _request(self, **request) -> dict:
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the fork server died: {self.log.read_text()[-2000:]}")
        return json.loads(line)

    def warm(self, *argvs: list[str]) -> list[int]:
        """Run each command in the server itself (not forked); their exit codes."""
        return self._request(warm=[list(a) for a in argvs])["exits"]

    def run(self, argv: list[str], log: Path, kill_after: float | None = None) -> Outcome:
        """Fork a child running ``modelgen ARGV`` (output in ``log``), SIGKILL it
        ``kill_after`` seconds after the fork (None: let it finish), and wait for it."""
        answer = self._request(argv=list(argv), log=str(log), kill_after=kill_after)
        return Outcome(answer["exit"], answer["signal"], answer["seconds"])

    def run_all(self, argvs: list[list[str]], logs: list[Path]) -> list[Outcome]:
        """Fork one child per command at once (each output in its log), wait for them all."""
        answer = self._request(argvs=[list(a) for a in argvs], logs=[str(p) for p in logs])
        return [Outcome(a["exit"], a["signal"], a["seconds"]) for a in answer["all"]]

    def close(self) -> None:
        """End the server (its stdin closed, it exits)."""
        self.proc.stdin.close()
        self.proc.wait(timeout=60)

    def __enter__(self) -> ForkServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _run_cli(main, argv: list[str]) -> int:
    """``modelgen ARGV`` in this process, as the console script runs it: its exit code."""
    try:
        main(argv, prog_name="modelgen")
    except SystemExit as end:
        code = end.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    return 0


def _start(main, argv: list[str], log: str) -> int:
    """Fork a child that runs ``modelgen ARGV`` with its output in ``log``; its pid."""
    # a fork copies only the calling thread: another thread's held lock would stay held
    assert threading.active_count() == 1, "the fork server must be single-threaded"
    pid = os.fork()
    if pid == 0:
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        code = _run_cli(main, argv)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return pid


def _wait(pid: int, start: float) -> dict:
    """Reap the child ``pid``: how it ended, and the seconds since ``start``."""
    _, status = os.waitpid(pid, 0)
    seconds = time.perf_counter() - start
    if os.WIFSIGNALED(status):
        return {"exit": None, "signal": os.WTERMSIG(status), "seconds": seconds}
    return {"exit": os.WEXITSTATUS(status), "signal": None, "seconds": seconds}


def _fork(main, argv: list[str], log: str, kill_after: float | None) -> dict:
    """One forked command, killed after ``kill_after`` seconds unless None."""
    start = time.perf_counter()
    pid = _start(main, argv, log)
    if kill_after is not None:
        time.sleep(max(0.0, kill_after - (time.perf_counter() - start)))
        os.kill(pid, signal.SIGKILL)  # a child that already ended is a zombie: no error
    return _wait(pid, start)


def serve() -> None:
    """Answer requests from stdin: ``{"warm": [argv, ...]}`` runs commands here,
    ``{"argv": [...], "log": PATH, "kill_after": S}`` forks one (see :func:`_fork`),
    ``{"argvs": [...], "logs": [...]}`` forks them all at once."""
    answers = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # what the commands print must not reach the answers
    from modelgen.cli import main

    for line in sys.stdin:
        request = json.loads(line)
        if "warm" in request:
            answer = {"exits": [_run_cli(main, argv) for argv in request["warm"]]}
        elif "argvs" in request:
            start = time.perf_counter()
            runs = zip(request["argvs"], request["logs"], strict=True)
            pids = [_start(main, argv, log) for argv, log in runs]
            answer = {"all": [_wait(pid, start) for pid in pids]}
        else:
            answer = _fork(main, request["argv"], request["log"], request["kill_after"])
        answers.write(json.dumps(answer) + "\n")


if __name__ == "__main__":
    serve()
