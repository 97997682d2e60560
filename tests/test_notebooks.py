"""The derivation notebooks run top to bottom (as plain scripts: jupytext percent format)."""

from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


@pytest.mark.parametrize("name", ["01_fossen_reduction.py"])
def test_notebook_runs(name, run_notebook):
    run_notebook(name, timeout=600)


def test_notebooks_are_valid_jupytext():
    jupytext = pytest.importorskip("jupytext")
    for path in sorted(NOTEBOOKS.glob("*.py")):
        notebook = jupytext.read(path)
        assert any(cell.cell_type == "markdown" for cell in notebook.cells), path
