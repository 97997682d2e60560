"""Campaigns of thesis-6.6's sampled-data experiment (verify/sweep/experiment.py): rows on
the compiled C experiment, independent of the chunks, the same numbers as a single run, and
the sweep's backend choice."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from modelgen.errors import ModelgenError
from modelgen.verify.sweep import campaign as cp
from modelgen.verify.sweep.experiment import noise_seed

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


@pytest.fixture(scope="module")
def short(tmp_path_factory) -> str:
    """thesis-6.6 on a 4 s horizon (a path: campaign workers read the same file)."""
    from modelgen.resources import scenarios_dir

    text = (scenarios_dir() / "thesis-6.6.toml").read_text()
    path = tmp_path_factory.mktemp("sc") / "thesis-6.6.toml"
    path.write_text(text.replace("horizon = 60.0", "horizon = 4.0"))
    return str(path)


def _spec(path: str, samples: int = 6, **kw) -> cp.SweepSpec:
    return cp.SweepSpec(path, "pd_2d", samples, seed=3, vary=("X_u=+-20%",),
                        vary_x0=("x=+-0.1",), **kw)  # fmt: skip


def test_a_chunk_has_the_campaign_columns_and_the_experiments_metrics(short):
    rows = cp.run_chunk(_spec(short), 0, 3)
    assert [r["sample"] for r in rows] == [0, 1, 2]
    for r in rows:
        assert r["riccati"] == "ok" and r["skipped"] == "" and r["t_end"] == pytest.approx(4.0)
        for key in ("rms_error_x", "peak_error_z", "pwm_activity_vertical_us",
                    "saturated_commands", "sta_chattering_rms_z", "sta_t_converged_x"):  # fmt: skip
            assert isinstance(r[key], float), key
    assert len({r["rms_error_x"] for r in rows}) == 3


def test_rows_do_not_depend_on_the_chunks(short):
    whole = cp.run_chunk(_spec(short), 0, 6)
    parts = cp.run_chunk(_spec(short), 0, 4) + cp.run_chunk(_spec(short), 4, 6)
    assert whole == parts


def test_a_campaign_sample_is_the_single_run_with_its_draws_and_noise_seed(short, tmp_path):
    from modelgen.controllers.scenario import load_scenario
    from modelgen.verify import experiment as ex
    from modelgen.verify.experiment_compiled import ExperimentBuilds

    spec = _spec(short)
    campaign = cp.resolve(spec)
    (row,) = cp.run_chunk(spec, 2, 3)
    cols, x0, params, _ = cp._sample(campaign, cp._nominal_bad(campaign), 2)
    sc = load_scenario(short)
    rig = ex.rig(sc)
    law = ex.case_law(sc, sc.case("pd_2d"), rig)
    p = np.array([params[n] for n in campaign.param_order])
    run = ExperimentBuilds(sc, rig, tmp_path, ["gcc"]).run(
        sc.case("pd_2d"), law, x0, seed=noise_seed(3, 2), params=p
    )
    assert ex.case_metrics(run, rig, law)["rms_error_x"] == row["rms_error_x"]
    assert noise_seed(3, 2) != noise_seed(3, 1) != noise_seed(4, 1)


def test_the_sweep_runs_the_experiment_never_the_generic_loop(short):
    spec, chosen = cp.choose_backend(_spec(short))
    assert spec.backend == "c" and "sampled-data experiment" in chosen
    with pytest.raises(ModelgenError, match="runs only as its compiled sampled-data loop"):
        cp.choose_backend(_spec(short, backend="numpy"))
    with pytest.raises(ModelgenError, match="no trajectory envelope"):
        cp.chunk_trajectories(spec, 0, 2)


def test_a_campaign_summary_counts_the_experiments_runs(short):
    result = cp.run_campaign(_spec(short, samples=5, chunk=2))
    out = cp.summary(result)
    assert out["completed"] == 5 and out["riccati"] == {"ok": 5}
    assert "sampled-data experiment" in result.backend
    assert not math.isnan(out["metrics"]["rms_error_z"]["p50"])
