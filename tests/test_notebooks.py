"""The derivation notebooks run top to bottom (as plain scripts: jupytext percent format)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


@pytest.mark.parametrize("name", ["01_fossen_reduction.py"])
def test_notebook_runs(name, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg", "MODELGEN_NOTEBOOK_OUT": str(tmp_path)}
    proc = subprocess.run(
        [sys.executable, str(NOTEBOOKS / name)], capture_output=True, text=True, env=env,
        cwd=tmp_path, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]


def test_notebooks_are_valid_jupytext():
    jupytext = pytest.importorskip("jupytext")
    for path in sorted(NOTEBOOKS.glob("*.py")):
        notebook = jupytext.read(path)
        assert any(cell.cell_type == "markdown" for cell in notebook.cells), path
