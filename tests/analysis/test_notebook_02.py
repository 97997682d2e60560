"""notebooks/02_takagi_sugeno.py runs top to bottom as a plain script and writes its figures."""


def test_notebook_02_runs_and_writes_figures(run_notebook):
    nb = run_notebook("02_takagi_sugeno.py", timeout=300)
    assert (nb.out / "memberships.png").stat().st_size > 0
    assert (nb.out / "alphas.png").stat().st_size > 0
    assert "rank at w = 0: 2" in nb.stdout and "rank at w = 0.9: 3" in nb.stdout
