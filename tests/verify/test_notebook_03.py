"""notebooks/03_riccati_vs_lmi.py runs top to bottom as a plain script and writes its figures."""

import os
import subprocess
import sys
from pathlib import Path

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "03_riccati_vs_lmi.py"


def test_notebook_03_runs_and_writes_figures(tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "MPLBACKEND": "Agg", "MODELGEN_NOTEBOOK_OUT": str(out)}
    proc = subprocess.run([sys.executable, str(NOTEBOOK)], capture_output=True, text=True,
                          env=env, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("gain_norm.png", "tracking_p.png", "tracking_q.png", "eig_P.png"):
        assert (out / name).stat().st_size > 0
    assert "local models reproduce the printed A^i: True" in proc.stdout
    assert "printed K_i with tau = +K Delta (as printed): infeasible" in proc.stdout
    # the verdict recorded in docs/verification.md section 6 and errata E16: if the simulation
    # changes it, the docs are stale and this must fail
    assert ("verdict: NOT CONFIRMED (holds: the LMI based method needs more than 7 seconds; "
            "does not hold: our RDE based method needs 2 seconds to converge)") in proc.stdout
    assert "rde_as_printed  lost_positive_definiteness" in proc.stdout
