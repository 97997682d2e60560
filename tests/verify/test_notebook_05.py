"""notebooks/05_neuro_fuzzy.py runs top to bottom as a plain script and writes its figure."""

import os
import re
import subprocess
import sys
from pathlib import Path

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "05_neuro_fuzzy.py"


def test_notebook_05_derives_g_plus_and_shows_the_riccati_finding(tmp_path):
    out = tmp_path / "out"
    env = {
        **os.environ,
        "MPLBACKEND": "Agg",
        "MODELGEN_NOTEBOOK_OUT": str(out),
        "MODELGEN_NB05_HORIZON": "2.0",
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
    assert (out / "05_identification.png").stat().st_size > 0
    assert "g^+ - g^T (g g^T)^-1 simplifies to zero: True" in proc.stdout
    assert re.search(r"Lambda_i = I\s+lambda_1 = 1: .* equilibrium none", proc.stdout)
    assert re.search(r"well-posed\s+lambda_1 = \S+: .* equilibrium eig in", proc.stdout)
    assert "neuro_fuzzy: status ok" in proc.stdout
    assert "neuro_fuzzy_as_printed: status ok" not in proc.stdout  # P1 leaves the cone
