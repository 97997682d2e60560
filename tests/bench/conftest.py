"""Fixtures of the benchmark tests: a script under bench/ run in its --quick mode."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.fixture
def run_quick(tmp_path: Path) -> Callable[..., dict]:
    """``run_quick(script, *args)`` runs ``bench/<script> --quick --json FILE *args`` in
    ``tmp_path`` and returns the JSON it wrote; the test fails with the tail of its stderr
    unless it exits 0. Nothing about speed is checked: the machines are shared."""

    def run(script: str, *args: str, timeout: float = 900) -> dict:
        out = tmp_path / f"{Path(script).stem}.json"
        proc = subprocess.run(
            [sys.executable, str(BENCH / script), "--quick", "--json", str(out), *args],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            env={**os.environ, "MPLBACKEND": "Agg"},
            timeout=timeout,
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        return json.loads(out.read_text())

    return run
