"""notebooks/04_output_feedback.py runs top to bottom as a plain script and writes its figure."""

import re


def test_notebook_04_runs_and_derives_the_fixed_point(run_notebook):
    nb = run_notebook("04_output_feedback.py", timeout=600)
    assert (nb.out / "04_observer.png").stat().st_size > 0
    residual = float(
        re.search(r"residual of eq. 4.22 at the fixed point: (\S+)", nb.stdout).group(1)
    )
    assert residual < 1e-10
    assert "observer_alone: status ok" in nb.stdout
    assert "observer_as_printed: status ok" not in nb.stdout  # the printed P1 breaks down
