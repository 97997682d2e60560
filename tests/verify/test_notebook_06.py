"""notebooks/06_lateral_vehicle.py runs top to bottom as a plain script and writes its figure."""

import os
import re
import subprocess
import sys
from pathlib import Path

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "06_lateral_vehicle.py"


def test_notebook_06_derives_the_lateral_g_and_shows_the_sta_finding(tmp_path):
    out = tmp_path / "out"
    env = {
        **os.environ,
        "MPLBACKEND": "Agg",
        "MODELGEN_NOTEBOOK_OUT": str(out),
        "MODELGEN_NB06_HORIZON": "0.5",
    }
    proc = subprocess.run(
        [sys.executable, str(NOTEBOOK)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "06_sta.png").stat().st_size > 0
    assert "d gamma2/dt near e = 0: b*e*k2/2" in proc.stdout
    # the printed tracking gain asks for hundreds of times the acceleration k2 = 60 allows
    ratio = float(re.search(r"ratio to k2: \[(\S+),", proc.stdout).group(1))
    assert ratio > 100
    assert "neuro_fuzzy: status ok" in proc.stdout
