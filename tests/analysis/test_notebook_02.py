"""notebooks/02_takagi_sugeno.py runs top to bottom as a plain script and writes its figures."""

import os
import subprocess
import sys
from pathlib import Path

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "02_takagi_sugeno.py"


def test_notebook_02_runs_and_writes_figures(tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "MPLBACKEND": "Agg", "MODELGEN_NOTEBOOK_OUT": str(out)}
    proc = subprocess.run(
        [sys.executable, str(NOTEBOOK)], capture_output=True, text=True, env=env, cwd=tmp_path,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "memberships.png").stat().st_size > 0
    assert (out / "alphas.png").stat().st_size > 0
    assert "rank at w = 0: 2" in proc.stdout and "rank at w = 0.9: 3" in proc.stdout
