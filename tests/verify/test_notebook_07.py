"""notebooks/07_backstepping.py runs top to bottom as a plain script and writes its figure."""

import re


def test_notebook_07_derives_the_singular_set_and_checks_v1_dot(run_notebook):
    nb = run_notebook("07_backstepping.py", timeout=900)
    assert (nb.out / "07_sta.png").stat().st_size > 0
    assert "det G moving sideways at 1 m/s: 0" in nb.stdout
    assert re.search(r"singular set: .*cos\(psi\)", nb.stdout)
    gap = float(re.search(r"worst relative gap (\S+)", nb.stdout).group(1))
    assert gap < 1e-4
    assert "backstepping_true_velocity: status ok" in nb.stdout
    assert "backstepping_sta: status ok" in nb.stdout
