"""No command prints a traceback: every bad argument ends in one stderr line and exit 1 or 2.

The table runs every command over non-finite numbers, empty and huge values, and paths that are
files, folders, devices, the root or missing. An internal error (exit 70) fails it too: bad
input must be caught as such, not by the last-resort handler.
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from click.testing import CliRunner

from modelgen.cli import main

HUGE = "x" * 100_000


def table(tmp: str) -> list[list[str]]:
    """The bad command lines; ``tmp`` holds ``file.txt``, ``folder/`` and ``dir.toml/``."""
    file, folder, dir_toml, out = f"{tmp}/file.txt", f"{tmp}/folder", f"{tmp}/dir.toml", f"{tmp}/o"
    m = "auv_body_3dof"
    lmi = ["lmi", "pdc", "--scenario", "thesis-3.5"]
    sw = ["sweep", "thesis-3.5", "--case", "rde_stable", "--samples", "3", "--vary-x0", "p=+-1"]
    tu = [
        "tune",
        "thesis-6.6",
        "--case",
        "pd_2d",
        "--objective",
        "rms_error_x",
        "--range",
        "kp_x=0.01:1,log",
    ]
    return [
        ["nope"], ["list", "--bogus"], ["list", "extra"],
        ["show"], ["show", "no_such"], ["show", ""], ["show", HUGE], ["show", HUGE + ".toml"],
        ["show", "missing.toml"], ["show", "/"], ["show", "/dev/null"], ["show", dir_toml],
        ["show", "--spec", file], ["show", "--spec", "/dev/null"],
        ["show", m, "--params", "nan"], ["show", m, "--params", ""],
        ["show", m, "--params", HUGE], ["show", m, "--params", "/dev/null"],
        ["show", m, "--params", "/"], ["show", m, "--params", folder],
        ["show", m, "--params", dir_toml], ["show", m, "--format", "pdf"],
        ["linearize", "/"], ["linearize", ""], ["linearize", m, "--at", "p=nan"],
        ["linearize", m, "--at", "p=inf"], ["linearize", m, "--at", "p=" + "9" * 5000],
        ["linearize", m, "--at", "="], ["linearize", m, "--at", "nope=1"],
        ["linearize", m, "--at", HUGE],
        ["observability", m, "--order", "100000"], ["observability", m, "--order", "-1"],
        ["observability", m, "--order", "nan"], ["observability", m, "--order", ""],
        ["observability", m, "--tol", "nan"], ["observability", m, "--tol", "inf"],
        ["observability", m, "--tol", "-1"], ["observability", m, "--at", "p=nan"],
        ["build", "--out", "/"], ["build", "--check", "--out", "/"],
        ["build", "--out", "/dev/null"], ["build", "--out", file],
        ["build", "--out", out, "--model", ""], ["build", "--out", out, "--model", "/"],
        ["build", "--out", out, "--model", dir_toml],
        ["build", "--out", out, "--model", "/dev/null"],
        ["build", "--out", out, "--model", HUGE + ".toml"],
        ["build", "--out", out, "--precision", "x"],
        ["build", "--out", out, "--model", m, "--templates", "/dev/null"],
        ["build", "--out", out, "--model", m, "--templates", f"{tmp}/missing"],
        ["build", "--out", out, "--model", m, "--controller", "nope"],
        ["verify", "--scenario", "nope"], ["verify", "--scenario", HUGE],
        ["verify", "--scenario", dir_toml, "--scenarios-only"],
        ["verify", "--generated", "/dev/null", "--equivalence-only"],
        ["verify", "--generated", file, "--equivalence-only"],
        [*lmi, "--decay-rate", "nan"], [*lmi, "--decay-rate", "inf"], [*lmi, "--decay-rate", "-1"],
        [*lmi, "--decay-rate", ""], [*lmi, "--gain-bound", "nan"], [*lmi, "--gain-bound", "-1"],
        ["lmi", "pdc"], ["lmi", "nope"], ["lmi", "pdc", "--scenario", ""],
        ["lmi", "pdc", "--scenario", "/"], ["lmi", "pdc", "--scenario", "/dev/null"],
        ["lmi", "pdc", "--scenario", dir_toml], ["lmi", "pdc", "--scenario", HUGE],
        ["sweep"], ["sweep", "thesis-3.5"], ["sweep", "thesis-3.5", "--case", "rde_stable"],
        ["sweep", "nope", "--case", "x", "--samples", "1"], ["sweep", "/", "--case", "x",
        "--samples", "1"], ["sweep", dir_toml, "--case", "x", "--samples", "1"],
        ["sweep", HUGE, "--case", "x", "--samples", "1"],
        ["sweep", "thesis-3.5", "--case", "nope", "--samples", "1", "--vary-x0", "p=+-1"],
        ["sweep", "thesis-3.5", "--case", "rde_stable", "--samples", "3"],
        [*sw, "--samples", "0"], [*sw, "--samples", "-1"], [*sw, "--samples", "nan"],
        [*sw, "--samples", "100001"], [*sw, "--samples", "9" * 5000],
        [*sw, "--vary", "X_udot=+-20%"], [*sw, "--vary-x0", "nope=+-1"],
        [*sw, "--vary-x0", "="], [*sw, "--vary-x0", HUGE], [*sw, "--vary-x0", "p=+-nan"],
        [*sw, "--vary-x0", "p=+-inf"], [*sw, "--vary-x0", "p=normal(1,-1)"],
        [*sw, "--vary-x0", "p=+-2"], [*sw, "--chunk", "0"], [*sw, "--workers", "-1"],
        [*sw, "--seed", "-1"], [*sw, "--workers", "0", "--scheduler", "tcp://x:1"],
        [*sw, "--table", "/"], [*sw, "--table", f"{tmp}/missing/t.parquet"],
        [*sw, "--json", folder], [*sw, "--store", "/dev/null"], [*sw, "--store", file],
        [*sw, "--format", "xlsx"], [*sw, "--connect-timeout", "nan"], [*sw, "--report", file],
        [*sw, "--backend", "fortran"], [*sw, "--vary-disturbance", "amplitude=+-10%"],
        [*sw, "--vary-disturbance", "nope=+-1"], [*sw, "--vary-disturbance", "phase"],
        [*sw, "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "0.2"],
        ["tune"], ["tune", "thesis-6.6"], ["tune", "thesis-6.6", "--case", "pd_2d"],
        [*tu, "--range", "kp_x=1:0"], [*tu, "--range", "kp_x=0:1,log"], [*tu, "--range", HUGE],
        [*tu, "--objective", "iae**2"], [*tu, "--objective", ""], [*tu, "--budget", "0"],
        [*tu, "--robust", "samples=1"], [*tu, "--constraint", "iae<2"], [*tu, "--seed", "-1"],
        [*tu, "--workers", "0", "--scheduler", "tcp://x:1"],
        ["tune", "nope", "--case", "x", "--range", "k=0:1", "--objective", "iae"],
        ["tune", dir_toml, "--case", "x", "--range", "k=0:1", "--objective", "iae"],
        ["fuzz", "--runs", "0"], ["fuzz", "--runs", "-1"], ["fuzz", "--runs", "nan"],
        ["fuzz", "--seconds", "nan"], ["fuzz", "--seconds", "-1"], ["fuzz", "--seconds", "inf"],
        ["fuzz", "--runs", "1", "--seconds", "1"], ["fuzz", "--merge"],
        ["fuzz", "--generated", file], ["fuzz", "--generated", "/dev/null"],
        ["fuzz", "--generated", f"{tmp}/missing", "--replay-only"],
        ["fuzz", "--corpus", file, "--replay-only"],
        ["fuzz", "--controller", "nope", "--replay-only"],
        ["fuzz", "--model", HUGE + ".toml", "--replay-only"], ["fuzz", "--model", "nope"],
        ["fuzz", "--json", folder, "--model", "nope"],
    ]  # fmt: skip


@pytest.fixture(scope="module")
def tmp(tmp_path_factory) -> str:
    root = tmp_path_factory.mktemp("bad")
    (root / "file.txt").write_text("not a folder")
    (root / "folder").mkdir()
    (root / "dir.toml").mkdir()
    return str(root)


@pytest.fixture(autouse=True)
def _no_heartbeat(monkeypatch):
    # on a loaded machine a slow refusal outlives the 5 s progress heartbeat, whose line is
    # not an error: these specs are about the error line alone
    monkeypatch.setenv("MODELGEN_PROGRESS_EVERY", "1e9")


def _errors(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if not line.startswith("modelgen: warning:")]


@pytest.mark.parametrize("index", range(len(table("t"))))
def test_a_bad_command_line_is_one_stderr_line_and_a_user_error_exit(index, tmp):
    args = table(tmp)[index]
    result = CliRunner().invoke(main, args)
    assert result.exit_code in (1, 2), (args[:4], result.stderr[-500:])
    errors = _errors(result.stderr)
    assert len(errors) == 1 and errors[0].startswith("modelgen: error: "), errors[:3]
    assert "Traceback" not in result.output


def test_a_usage_error_names_the_command_to_ask_for_help():
    result = CliRunner().invoke(main, ["lmi", "pdc", "--bogus"])
    assert result.stderr.endswith("(see `modelgen lmi pdc --help`)\n")


def test_an_internal_error_is_one_line_with_the_debug_hint_and_debug_shows_it(monkeypatch):
    def boom():
        raise RuntimeError("boom")

    monkeypatch.setattr("modelgen.model.catalog.model_names", boom)
    result = CliRunner().invoke(main, ["list"])
    assert result.exit_code == 70
    assert result.stderr == (
        "modelgen: internal error: RuntimeError: boom (rerun with --debug for the traceback)\n"
    )
    result = CliRunner().invoke(main, ["--debug", "list"])
    assert isinstance(result.exception, RuntimeError)  # let through: python prints it


def test_the_real_process_prints_one_line_for_the_reported_cases(tmp_path):
    for args in (["build", "--out", "/"], ["lmi", "pdc", "--scenario", "thesis-3.5",
                                            "--decay-rate", "nan"]):  # fmt: skip
        proc = subprocess.run([sys.executable, "-m", "modelgen", *args], capture_output=True,
                              text=True, cwd=tmp_path)  # fmt: skip
        assert proc.returncode in (1, 2) and len(proc.stderr.splitlines()) == 1, proc.stderr
