"""notebooks/03_riccati_vs_lmi.py runs top to bottom as a plain script and writes its figures."""


def test_notebook_03_runs_and_writes_figures(run_notebook):
    nb = run_notebook("03_riccati_vs_lmi.py", timeout=300)
    for name in ("gain_norm.png", "tracking_p.png", "tracking_q.png", "eig_P.png"):
        assert (nb.out / name).stat().st_size > 0
    assert "local models reproduce the printed A^i: True" in nb.stdout
    assert "printed K_i with tau = +K Delta (as printed): infeasible" in nb.stdout
    # the verdict recorded in docs/verification.md section 6 and errata E16: if the simulation
    # changes it, the docs are stale and this must fail
    assert ("verdict: NOT CONFIRMED (holds: the LMI based method needs more than 7 seconds; "
            "does not hold: our RDE based method needs 2 seconds to converge)") in nb.stdout
    assert "rde_as_printed  lost_positive_definiteness" in nb.stdout
