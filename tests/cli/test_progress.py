"""Progress on stderr: stage lines and a heartbeat without a terminal, rich on one, `--quiet`
silences it, and stdout keeps only the result."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from modelgen.cli.progress import EVERY_ENV, progress

ROOT = Path(__file__).resolve().parents[2]
MODEL = "auv_lateral_2dof"


def modelgen(*args: str, every: float = 0.05) -> subprocess.CompletedProcess:
    """The CLI in its own process, stderr a pipe (no terminal), heartbeats every ``every`` s."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), EVERY_ENV: str(every)}
    env.pop("TTY_COMPATIBLE", None)
    return subprocess.run([sys.executable, "-m", "modelgen", *args], capture_output=True,
                          text=True, env=env, cwd=ROOT, timeout=300)  # fmt: skip


def progress_lines(stderr: str, task: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith(f"modelgen: {task}")]


def test_without_a_terminal_each_stage_is_a_line_on_stderr_and_stdout_stays_json():
    run = modelgen("linearize", MODEL, "--json")
    assert run.returncode == 0, run.stderr
    assert "A" in json.loads(run.stdout)  # nothing but the JSON on stdout
    lines = progress_lines(run.stderr, f"linearize {MODEL}")
    # loading (a few tenths of a second) outlasts the period: the heartbeat names it, and the
    # next stage is said when it starts
    assert any(ln.startswith(f"modelgen: linearize {MODEL}: loading the model, ") for ln in lines)
    assert f"modelgen: linearize {MODEL}: Jacobians" in lines


def test_show_tells_its_stages():
    run = modelgen("show", MODEL, "--json")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["name"] == MODEL
    assert "modelgen: show: printing the equations (json)" in progress_lines(run.stderr, "show")


@pytest.mark.parametrize("where", ["group", "command"])
def test_quiet_silences_the_progress_on_the_group_or_the_command(where):
    args = ["--quiet", "show", MODEL, "--json"] if where == "group" else \
        ["show", MODEL, "--json", "--quiet"]  # fmt: skip
    run = modelgen(*args)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["name"] == MODEL
    assert progress_lines(run.stderr, "show") == []
    assert "modelgen: warning" in run.stderr  # warnings are not progress: they stay


def test_a_run_shorter_than_the_period_says_nothing(capsys, monkeypatch):
    monkeypatch.setenv(EVERY_ENV, "60")
    with progress("task") as step:
        step("quick")
    assert capsys.readouterr().err == ""


def test_the_heartbeat_repeats_the_stage_and_the_elapsed_time(capsys, monkeypatch):
    monkeypatch.setenv(EVERY_ENV, "0.05")
    seen = ""
    with progress("task") as step:
        step("waiting")
        deadline = time.monotonic() + 30
        while seen.count("modelgen: task: waiting, ") < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
            seen += capsys.readouterr().err
    seen += capsys.readouterr().err
    assert seen.count("modelgen: task: waiting, ") >= 2
    assert all(ln.endswith(" s") for ln in seen.splitlines())


def test_counted_work_says_done_of_total(capsys, monkeypatch):
    monkeypatch.setenv(EVERY_ENV, "0.01")
    with progress("sweep") as bar:
        time.sleep(0.05)  # past the period: lines are said as they come
        bar.step("samples")
        bar.count(0, 4)
        bar.count(4, 4)
    err = capsys.readouterr().err
    assert "modelgen: sweep: samples\n" in err
    assert "modelgen: sweep: samples: 4/4, " in err


def test_on_a_terminal_the_counted_work_is_a_bar(capsys, monkeypatch):
    monkeypatch.setenv("TTY_COMPATIBLE", "1")  # rich then treats stderr as a terminal
    with progress("sweep") as bar:
        bar.step("samples")
        bar.count(3, 7)
    err = capsys.readouterr().err
    assert "sweep: samples" in err and "3/7" in err
