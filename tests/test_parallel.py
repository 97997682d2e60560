"""Jobs on worker processes: results in the jobs' order, a job's error raised in the caller."""

import signal
import subprocess
import sys
import time

import psutil
import pytest

from modelgen.errors import ModelgenError
from modelgen.parallel import run_in_processes


def _slow_square(x: int, delay: float) -> int:
    time.sleep(delay)
    return x * x


def _refuse(name: str) -> None:
    raise ModelgenError(f"model {name!r}: refused")


def test_results_come_back_in_the_jobs_order_whichever_finished_first():
    # the first job is the slowest (it normally finishes last): its result still comes first
    jobs = [(_slow_square, (3, 1.0)), (_slow_square, (4, 0.0)), (_slow_square, (5, 0.0))]
    heard = []
    assert run_in_processes(jobs, 2, ["a", "b", "c"], heard.append) == [9, 16, 25]
    assert heard[0] == "3 jobs on 2 processes: a, b, c"
    assert sorted(m.split()[0] for m in heard[1:]) == ["a", "b", "c"]  # each heard once
    assert heard[-1].split("; ")[0].endswith("(3/3)")


def test_an_error_in_a_job_is_raised_with_its_message():
    with pytest.raises(ModelgenError, match="model 'x': refused"):
        run_in_processes([(_refuse, ("x",)), (_slow_square, (2, 0.0))], 2, ["x", "y"])


def test_the_workers_die_with_the_process_that_started_them():
    # a caller killed with SIGKILL (a `modelgen verify --jobs 2` killed mid-run) must not leave
    # its workers running their jobs: each would sleep here for a minute
    code = ("import time; from modelgen.parallel import run_in_processes; "
            "run_in_processes([(time.sleep, (60,))] * 2, 2, ['a', 'b'])")  # fmt: skip
    caller = subprocess.Popen([sys.executable, "-c", code])
    try:
        me = psutil.Process(caller.pid)
        for _ in range(600):  # until both workers run (spawned: a fresh interpreter each)
            workers = [p for p in me.children() if "spawn_main" in " ".join(p.cmdline())]
            if len(workers) == 2:
                break
            time.sleep(0.05)
        assert len(workers) == 2
        helpers = me.children()  # the workers and multiprocessing's resource tracker
        caller.send_signal(signal.SIGKILL)
        caller.wait()
        _, alive = psutil.wait_procs(helpers, timeout=30)
        assert alive == []
    finally:
        caller.kill()
