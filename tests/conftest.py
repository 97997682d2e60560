"""Fixtures every test package shares: a derivation notebook run as a plain script."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


@dataclass(frozen=True)
class NotebookRun:
    """What a notebook printed, and the folder it wrote its figures to."""

    stdout: str
    out: Path


@pytest.fixture
def run_notebook(tmp_path: Path) -> Callable[..., NotebookRun]:
    """``run_notebook(name, timeout=600, **env)`` runs ``notebooks/<name>`` top to bottom as a
    plain script (jupytext percent format) in ``tmp_path``: the Agg backend, figures to
    ``tmp_path/out`` (``MODELGEN_NOTEBOOK_OUT``), ``env`` added to the environment. The test
    fails with the tail of the notebook's stderr unless it exits 0."""

    def run(name: str, timeout: float = 600, **env: str) -> NotebookRun:
        out = tmp_path / "out"
        proc = subprocess.run(
            [sys.executable, str(NOTEBOOKS / name)],
            capture_output=True,
            text=True,
            env={**os.environ, "MPLBACKEND": "Agg", "MODELGEN_NOTEBOOK_OUT": str(out), **env},
            cwd=tmp_path,
            timeout=timeout,
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        return NotebookRun(proc.stdout, out)

    return run
