"""notebooks/04_output_feedback.py runs top to bottom as a plain script and writes its figure."""

import os
import re
import subprocess
import sys
from pathlib import Path

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "04_output_feedback.py"


def test_notebook_04_runs_and_derives_the_fixed_point(tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "MPLBACKEND": "Agg", "MODELGEN_NOTEBOOK_OUT": str(out)}
    proc = subprocess.run(
        [sys.executable, str(NOTEBOOK)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "04_observer.png").stat().st_size > 0
    residual = float(
        re.search(r"residual of eq. 4.22 at the fixed point: (\S+)", proc.stdout).group(1)
    )
    assert residual < 1e-10
    assert "observer_alone: status ok" in proc.stdout
    assert "observer_as_printed: status ok" not in proc.stdout  # the printed P1 breaks down
