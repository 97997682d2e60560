"""notebooks/07_backstepping.py runs top to bottom as a plain script and writes its figure."""

import os
import re
import subprocess
import sys
from pathlib import Path

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "07_backstepping.py"


def test_notebook_07_derives_the_singular_set_and_checks_v1_dot(tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "MPLBACKEND": "Agg", "MODELGEN_NOTEBOOK_OUT": str(out)}
    proc = subprocess.run(
        [sys.executable, str(NOTEBOOK)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "07_sta.png").stat().st_size > 0
    assert "det G moving sideways at 1 m/s: 0" in proc.stdout
    assert re.search(r"singular set: .*cos\(psi\)", proc.stdout)
    gap = float(re.search(r"worst relative gap (\S+)", proc.stdout).group(1))
    assert gap < 1e-4
    assert "backstepping_true_velocity: status ok" in proc.stdout
    assert "backstepping_sta: status ok" in proc.stdout
