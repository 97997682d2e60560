"""notebooks/06_lateral_vehicle.py runs top to bottom as a plain script and writes its figure."""

import re


def test_notebook_06_derives_the_lateral_g_and_shows_the_sta_finding(run_notebook):
    nb = run_notebook("06_lateral_vehicle.py", timeout=900, MODELGEN_NB06_HORIZON="0.5")
    assert (nb.out / "06_sta.png").stat().st_size > 0
    assert "d gamma2/dt near e = 0: b*e*k2/2" in nb.stdout
    # the printed tracking gain asks for hundreds of times the acceleration k2 = 60 allows
    ratio = float(re.search(r"ratio to k2: \[(\S+),", nb.stdout).group(1))
    assert ratio > 100
    assert "neuro_fuzzy: status ok" in nb.stdout
