"""notebooks/05_neuro_fuzzy.py runs top to bottom as a plain script and writes its figure."""

import re


def test_notebook_05_derives_g_plus_and_shows_the_riccati_finding(run_notebook):
    nb = run_notebook("05_neuro_fuzzy.py", timeout=900, MODELGEN_NB05_HORIZON="2.0")
    assert (nb.out / "05_identification.png").stat().st_size > 0
    assert "g^+ - g^T (g g^T)^-1 simplifies to zero: True" in nb.stdout
    assert re.search(r"Lambda_i = I\s+lambda_1 = 1: .* equilibrium none", nb.stdout)
    assert re.search(r"well-posed\s+lambda_1 = \S+: .* equilibrium eig in", nb.stdout)
    assert "neuro_fuzzy: status ok" in nb.stdout
    assert "neuro_fuzzy_as_printed: status ok" not in nb.stdout  # P1 leaves the cone
