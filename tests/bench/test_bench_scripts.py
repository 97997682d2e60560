"""Every benchmark script has a --quick mode and a test that runs it (so none breaks unseen)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"
SCRIPTS = sorted(p for p in BENCH.glob("*.py") if 'if __name__ == "__main__":' in p.read_text())


def test_the_benchmark_scripts_are_found():
    assert {"codegen.py", "avr.py"} <= {p.name for p in SCRIPTS}


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_every_benchmark_has_a_quick_mode_and_its_own_test(script: Path):
    """A script's --help names --quick, and tests/bench/test_bench_<script>.py runs it."""
    proc = subprocess.run([sys.executable, str(script), "--help"], capture_output=True,
                          text=True, check=True)  # fmt: skip
    assert "--quick" in proc.stdout, f"bench/{script.name} has no --quick mode"
    test = Path(__file__).with_name(f"test_bench_{script.stem}.py")
    assert test.is_file(), f"no {test.name} runs bench/{script.name} --quick"
    assert f'"{script.name}"' in test.read_text(), f"{test.name} does not run {script.name}"
