"""`modelgen sweep`: seeded samples, batched closed loops equal to the verifier's, Dask chunks.

The campaigns run thesis-3.5's well-posed RDE case over a short horizon (the conftest variant),
so each test takes seconds; the full horizon is the benchmark's (bench/sweep.py).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from distributed.diagnostics.plugin import WorkerPlugin

from modelgen.cli import main
from modelgen.errors import ModelgenError
from modelgen.verify import closed_loop as cl
from modelgen.verify.sweep import campaign as cp
from modelgen.verify.sweep.batch import STATUSES, load_runner, sampled_rows
from modelgen.verify.sweep.sampling import draw, parse_variation
from tests.codegen.conftest import require_compiler
from tests.verify.conftest import scenario_variant

CASE = "rde_stable"
HORIZON = 0.2  # 100 RK4 steps of 2 ms


@pytest.fixture(scope="module")
def short(tmp_path_factory) -> str:
    """thesis-3.5 with the RDE cases over 0.2 s."""
    return str(scenario_variant(tmp_path_factory.mktemp("sweep"), [CASE], HORIZON))


def spec(short: str, **kw) -> cp.SweepSpec:
    base = {"samples": 6, "seed": 7, "vary_x0": ("p=+-0.5", "w=normal(4,0.3)"), "chunk": 4}
    return cp.SweepSpec(short, CASE, **{**base, **kw})


# ----------------------------------------------------------------------------- sampling


def test_a_relative_spread_stays_within_its_band_around_the_nominal():
    v = parse_variation("m=+-20%", "param", {"m": 4.0}, "parameter")
    draws = [v.sample(np.random.default_rng(k)) for k in range(500)]
    assert 3.2 <= min(draws) < 3.3 and 4.7 < max(draws) <= 4.8


def test_each_spread_form_parses_to_its_distribution():
    nominal = {"a": 2.0}
    assert parse_variation("a=+-0.5", "x0", nominal, "s").distribution == "absolute"
    u = parse_variation("a=uniform(1, 3)", "x0", nominal, "s")
    assert (u.distribution, u.a, u.b) == ("uniform", 1.0, 3.0)
    n = parse_variation("a=normal(2,0.1)", "x0", nominal, "s")
    assert (n.distribution, n.a, n.b) == ("normal", 2.0, 0.1)


@pytest.mark.parametrize(
    "text, message",
    [
        ("nope=+-1", "unknown parameter 'nope'"),
        ("a", "expected NAME=SPREAD"),
        ("a=+-0%", "must be > 0"),
        ("a=uniform(3,1)", "a < b"),
        ("a=normal(1,0)", "sigma > 0"),
        ("a=gamma(1,2)", "unknown spread"),
        ("z=+-10%", "nominal 0 varies nothing"),
    ],
)
def test_a_bad_variation_is_one_clear_error(text, message):
    with pytest.raises(ModelgenError, match=message.replace("(", r"\(")):
        parse_variation(text, "param", {"a": 1.0, "z": 0.0}, "parameter")


def test_a_samples_values_depend_on_the_seed_and_its_index_only():
    vs = (parse_variation("a=normal(0,1)", "x0", {"a": 0.0}, "s"),)
    assert draw(vs, 3, 10) == draw(vs, 3, 10)
    assert draw(vs, 3, 10) != draw(vs, 3, 11)
    assert draw(vs, 3, 10) != draw(vs, 4, 10)


def test_unphysical_samples_are_counted_by_reason_and_never_clamped():
    # thesis-appD-corrected's nominal set is physical; a mass below 0, or below an added mass
    # (m - X_udot <= 0: no effective inertia), is not
    s = cp.SweepSpec(
        "thesis-appD-corrected",
        "backstepping_true_velocity",
        400,
        seed=1,
        vary=("m=uniform(-1,40)",),
    )
    c = cp.resolve(s)
    reasons = cp.skip_reasons(c)
    floor = max(0.0, *(c.params[k] for k in ("X_udot", "Y_vdot", "Z_wdot")))
    masses = [draw(c.variations, 1, i)[0] for i in range(400)]
    assert [r is not None for r in reasons] == [m <= floor for m in masses]
    assert all(r.startswith("unphysical m") for r in reasons if r)
    assert 0 < sum(r is not None for r in reasons) < 400
    assert c.params["m"] == 4.28  # the nominal set is not touched


def test_a_spread_that_makes_every_sample_unphysical_is_refused_before_running():
    s = cp.SweepSpec(
        "thesis-appD-corrected", "backstepping_true_velocity", 50, vary=("m=uniform(-2,-1)",)
    )
    with pytest.raises(ModelgenError, match="every one of the 50 samples is unphysical"):
        cp.run_campaign(s)


def test_thesis_3_5_has_no_parameters_to_vary():
    with pytest.raises(
        ModelgenError,
        match="unknown parameter of model auv_body_3dof "
        r"\(it has none\) 'X_udot'",
    ):
        cp.resolve(cp.SweepSpec("thesis-3.5", CASE, 10, vary=("X_udot=+-20%",)))


@pytest.mark.parametrize(
    "samples, force, ok",
    [
        (0, False, False),
        (cp.MAX_SAMPLES, False, True),
        (cp.MAX_SAMPLES + 1, False, False),
        (cp.MAX_SAMPLES + 1, True, True),
    ],
)
def test_the_sample_count_is_bounded_unless_forced(samples, force, ok):
    s = cp.SweepSpec("thesis-3.5", CASE, samples, vary_x0=("p=+-0.5",), force=force)
    if ok:
        assert cp.resolve(s).spec.samples == samples
    else:
        with pytest.raises(ModelgenError, match="--samples"):
            cp.resolve(s)


# ----------------------------------------------------------------------------- the batch


@pytest.fixture(scope="module")
def designed(short):
    """The short variant's two RDE cases with their numpy loop runners (and C ones, lazily)."""
    from modelgen.controllers.scenario import load_scenario

    setup = cl.build_setup(load_scenario(short), only=["rde_as_printed", CASE])
    cases = {c.name: c for c in setup.cases}
    return setup, cases, {name: load_runner(setup, c, "numpy") for name, c in cases.items()}


X0_OFFSETS = np.array([[0.0, 0.0, 0.0], [0.4, -0.3, 0.2], [-0.5, 0.1, -0.4]])


def _rows(setup, case, runner, x0, p=None, knobs=None):
    return sampled_rows(setup, case, runner.run(x0, p, knobs))


def test_a_sample_gives_the_same_numbers_in_a_batch_as_alone(designed):
    setup, cases, run = designed
    x0 = setup.x0 + X0_OFFSETS
    together = _rows(setup, cases[CASE], run[CASE], x0)
    alone = [_rows(setup, cases[CASE], run[CASE], x0[i : i + 1])[0] for i in range(3)]
    assert _numbers(together) == _numbers(alone)


def _verifier(setup, case, start):
    """The verifier's own closed loop (one RK4 over the continuous loop) from ``start``, on
    the symbolic loop evaluated by CasADi (no generated code shared with the sweep)."""
    one = cl.ScenarioSetup(**{**setup.__dict__, "x0": start})
    loop = cl.ReferenceLoop(cl.case_loop(one, case), cl.loop_parameters(one, case))
    traj = cl.simulate_loop(one, case, loop, "rk4")
    return traj, cl.loop_signals(one, case, traj, loop)["metrics"]


def test_the_sampled_data_loop_agrees_with_the_verifiers_closed_loop_to_order_dt(designed):
    setup, cases, run = designed
    x0 = setup.x0 + X0_OFFSETS
    rows = _rows(setup, cases[CASE], run[CASE], x0)
    dt = setup.scenario.section("simulation")["rk4_dt"]
    for row, start in zip(rows, x0, strict=True):
        traj, ref = _verifier(setup, cases[CASE], start)
        assert row["status"] == traj.status == "ok"
        # u held over a step instead of moving with the state: an O(dt) difference, scaled by
        # the gain (||K|| ~ 20 here) -- a loose but failing bound, 50 dt relative
        for name in ("iae", "mse", "final_error", "control_energy", "max_gain_norm"):
            assert row[name] == pytest.approx(ref[name], rel=50 * dt), name
            assert row[name] != ref[name]  # it is not the same loop


def test_a_sample_stops_alone_at_the_verifiers_finding(designed):
    setup, cases, run = designed
    case = cases["rde_as_printed"]
    x0 = setup.x0 + X0_OFFSETS
    rows = _rows(setup, case, run["rde_as_printed"], x0)
    dt = setup.scenario.section("simulation")["rk4_dt"]
    for row, start in zip(rows, x0, strict=True):
        traj, _ = _verifier(setup, case, start)
        assert row["status"] == traj.status
        assert traj.status == "lost_positive_definiteness"
        assert row["event"] == "P"  # the block that left the cone
        assert abs(row["t_end"] - traj.t_event) <= dt
        assert math.isnan(row["iae"])


def _same(c_rows, np_rows, rel=1e-12):
    for a, b in zip(c_rows, np_rows, strict=True):
        assert (a["status"], a["t_end"], a["event"]) == (b["status"], b["t_end"], b["event"])
        for k in a:
            if k not in ("status", "t_end", "event") and not (
                math.isnan(a[k]) and math.isnan(b[k])
            ):
                assert a[k] == pytest.approx(b[k], rel=rel, abs=0), k


@pytest.mark.parametrize("shape", [(1, 4), (2, 3), (3, 1), (3, 2), (2, 2), (3, 4)])
def test_the_gain_norm_is_the_spectral_norm_and_inf_when_not_finite(shape):
    from modelgen.verify.sweep.batch import Sampled, _gain_norms

    m = shape[0]
    K = np.random.default_rng(1).normal(size=(5, 4, *shape))
    K[2, 1, 0, 0] = np.nan
    K[3, 3, -1, -1] = np.inf
    flat = K.reshape(5, 4, -1)
    s = Sampled(np.zeros(5), np.zeros((5, 4, 1)), np.zeros((5, 4, 1)), np.zeros((5, 4, m)),
                flat, np.zeros(4, dtype=np.int8), np.zeros(4))  # fmt: skip
    kn = _gain_norms(s, m)
    want = np.array([[np.linalg.norm(k, 2) if np.all(np.isfinite(k)) else np.inf for k in row]
                     for row in K])  # fmt: skip
    assert kn[2, 1] == kn[3, 3] == np.inf
    np.testing.assert_allclose(kn, want, rtol=1e-13)


@pytest.mark.parametrize("name", [CASE, "rde_as_printed"])
def test_the_c_driver_gives_the_numpy_loops_numbers(designed, name):
    require_compiler("gcc")
    setup, cases, run = designed
    x0 = setup.x0 + X0_OFFSETS
    c_rows = _rows(setup, cases[name], load_runner(setup, cases[name], "c"), x0)
    _same(c_rows, _rows(setup, cases[name], run[name], x0))


def test_a_non_finite_state_stops_the_run_at_that_sample_with_the_states_name(designed):
    # a start at 1e154: w^2 overflows in the first step (p' = u1 + q w); the run stops there,
    # on C and numpy alike, naming the first state entry that is not finite
    require_compiler("gcc")
    setup, cases, run = designed
    x0 = np.array([setup.x0, [0.0, 1e154, 1e154]])
    for runner in (run[CASE], load_runner(setup, cases[CASE], "c")):
        s = runner.run(x0)
        dt = setup.scenario.section("simulation")["rk4_dt"]
        assert [STATUSES[k] for k in s.status] == ["ok", "integration_failed"]
        assert s.t_end[1] == pytest.approx(dt) and s.event[1] in ("p", "q", "w")
        assert np.all(np.isnan(s.x[1:, 1])) and np.all(np.isfinite(s.x[0, 1]))


# ----------------------------------------------------------------------------- campaigns


def _numbers(rows):
    return json.dumps(rows, sort_keys=True)


def test_a_campaign_on_a_two_worker_local_cluster_equals_the_plain_loop_whatever_the_chunks(short):
    from distributed import Client, LocalCluster

    plain = cp.run_campaign(spec(short, chunk=6))
    with (
        LocalCluster(n_workers=2, processes=False, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):
        dask = cp.run_campaign(spec(short, chunk=2), client=client)
        assert len(dask.campaign.key) == 16 and dask.chunks_run == 3
    assert [r["sample"] for r in dask.rows] == list(range(6))
    assert _numbers(dask.rows) == _numbers(plain.rows)
    assert {r["riccati"] for r in plain.rows} == {"ok"}


def test_a_rerun_loads_the_finished_chunks_and_runs_only_the_missing_one(short, tmp_path):
    first = cp.run_campaign(spec(short), store=tmp_path)
    assert (first.chunks_run, first.chunks_loaded) == (2, 0)
    stored = sorted((tmp_path / first.campaign.key).glob("chunk-*.json"))
    assert len(stored) == 2
    stored[1].unlink()
    again = cp.run_campaign(spec(short), store=tmp_path)
    assert (again.chunks_run, again.chunks_loaded) == (1, 1)
    assert _numbers(again.rows) == _numbers(first.rows)
    other = cp.run_campaign(spec(short, seed=8), store=tmp_path)
    assert other.chunks_loaded == 0 and _numbers(other.rows) != _numbers(first.rows)


def test_the_summary_has_the_issues_fields_computed_from_the_rows(short):
    res = cp.run_campaign(spec(short))
    out = cp.summary(res)
    assert list(out) == [
        "scenario",
        "case",
        "samples",
        "completed",
        "skipped",
        "metrics",
        "riccati",
        "seconds",
        "samples_per_second",
        "loop",
        "backend",
        "events",
        "chunks_retried",
        "retries",
    ]
    assert (out["loop"], out["events"], out["chunks_retried"], out["retries"]) == (
        cp.LOOP,
        {},
        0,
        0,
    )
    assert (out["scenario"], out["case"], out["samples"], out["completed"]) == (
        "thesis-3.5",
        CASE,
        6,
        6,
    )
    iae = sorted(r["iae"] for r in res.rows)
    # inverted_cdf: the smallest sample value with at least q of the samples at or below it
    assert out["metrics"]["iae"] == {"p5": iae[0], "p50": iae[2], "p95": iae[5], "max": iae[5]}
    assert out["riccati"] == {"ok": 6} and out["skipped"] == {}


# ----------------------------------------------------------------------------- the CLI


def test_the_cli_writes_the_summary_and_the_per_sample_table(short, tmp_path):
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    args = [
        "sweep",
        short,
        "--case",
        CASE,
        "--samples",
        "5",
        "--vary-x0",
        "p=+-0.5",
        "--seed",
        "3",
        "--workers",
        "0",
        "--store",
        str(tmp_path / "store"),
    ]
    r = CliRunner().invoke(
        main, [*args, "--json", str(tmp_path / "s.json"), "--table", str(tmp_path / "t.parquet")]
    )
    assert r.exit_code == 0, r.output
    out = json.loads((tmp_path / "s.json").read_text())
    assert (out["loop"], out["chunks_retried"]) == ("sampled-data (generic)", 0)
    assert f"loop: {cp.LOOP}; backend: " in r.stderr
    table = pq.read_table(tmp_path / "t.parquet")
    assert table.num_rows == out["samples"] == 5
    assert table.column("iae").to_pylist() == [
        row["iae"]
        for row in cp.run_campaign(
            spec(short, samples=5, seed=3, chunk=250, vary_x0=("p=+-0.5",))
        ).rows
    ]
    assert table.schema.metadata[b"seed"] == b"3"
    r = CliRunner().invoke(main, [*args, "--table", str(tmp_path / "t.csv"), "--format", "csv"])
    assert r.exit_code == 0 and "loaded from" in r.output
    assert pcsv.read_csv(tmp_path / "t.csv").column("sample").to_pylist() == list(range(5))


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--vary", "X_udot=+-20%"], "unknown parameter"),
        (["--vary-x0", "nope=+-1"], "unknown state of model auv_body_3dof 'nope'"),
        (["--samples", "0"], "--samples must be >= 1"),
        (["--samples", "100001"], "give --force"),
        (["--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "0.5"], "cannot reach"),
    ],
)
def test_bad_campaign_input_is_one_line_and_exit_1(extra, message):
    args = ["sweep", "thesis-3.5", "--case", CASE, "--samples", "3", "--vary-x0", "p=+-0.5"]
    r = CliRunner().invoke(main, [*args, *extra])
    lines = [ln for ln in r.output.splitlines() if ln.startswith("modelgen: error")]
    assert r.exit_code == 1 and len(lines) == 1 and message in lines[0], r.output


def test_the_report_draws_its_four_plots_and_tabulates_the_summary(short, tmp_path):
    from modelgen.verify.sweep.report import write_report

    res = cp.run_campaign(spec(short, samples=8))
    files = write_report(res, tmp_path)
    assert files == [
        "envelope.png",
        "histograms.png",
        "sensitivity.png",
        "failure_map.png",
        "sweep.md",
    ]
    for f in files[:-1]:
        assert (tmp_path / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (tmp_path / "sweep.md").read_text()
    p50 = cp.summary(res)["metrics"]["iae"]["p50"]
    assert "| iae | " in md and f"{p50:.4g}" in md.split("| iae |")[1].split("\n")[0]


def test_a_scenario_with_an_experiment_is_swept_as_its_experiment_and_says_so(tmp_path):
    # thesis-6.6's cases are a sampled-data experiment (instruments, link delay, T100 chain):
    # swept as the generic loop they would silently lose all of it; the summary names the loop
    args = ["sweep", "thesis-6.6", "--case", "pd_2d", "--samples", "2", "--vary-x0", "x=+-0.1",
            "--workers", "0", "--store", str(tmp_path / "store"),
            "--json", str(tmp_path / "s.json")]  # fmt: skip
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["loop"] == cp.EXPERIMENT_LOOP != cp.LOOP
    assert summary["completed"] == 2


def test_a_plugin_case_sweeps_on_the_c_driver_reading_the_plant_output_too(tmp_path):
    # the plug-in recipe's toy: a model with parameters, d(t) and r(t) functions of t, a state
    # block; its second case reads the measured output y = h(x) (= x here): the same numbers
    toy = Path(__file__).parent / "toy"
    out = {}
    for case in ("pd", "pd_output"):
        args = ["sweep", str(toy / "toy-pd.toml"), "--plugin", str(toy / "filtered_pd.py"),
                "--case", case, "--samples", "3", "--vary-disturbance", "amplitude=+-50%",
                "--vary-x0", "x=+-0.1", "--workers", "0", "--backend", "c", "--store",
                str(tmp_path / "store"), "--json", str(tmp_path / f"{case}.json")]  # fmt: skip
        r = CliRunner().invoke(main, args)
        assert r.exit_code == 0, r.output
        out[case] = json.loads((tmp_path / f"{case}.json").read_text())
        assert out[case]["riccati"] == {"ok": 3} and out[case]["backend"].startswith("c (")
    assert out["pd"]["metrics"] == out["pd_output"]["metrics"]


# A controller kind reading the reference's third derivative: thesis-3.5's reference is an ODE,
# which gives two, so no signal feeds that role.
JERK_PLUGIN = """
import sympy as sp
from modelgen.controllers import ArgSpec, Controller, Role, Signal, register_kind


@register_kind
class JerkFeedForward(Controller):
    kind = "test_jerk_feedforward"
    fields = {}

    def __init__(self, name, model):
        self.name = name
        self.x = sp.ImmutableMatrix(model.states)
        self.j = sp.ImmutableMatrix(sp.symbols("j0:3", real=True))

    @classmethod
    def from_case(cls, name, fields, context, design=True):
        return cls(name, context.model)

    @property
    def signals(self):
        return (Signal(ArgSpec("x", self.x, "vector", "plant state"), Role.PLANT_STATE),
                Signal(ArgSpec("j", self.j, "vector", "reference jerk"), Role.REFERENCE_DDDOT))

    @property
    def output(self):
        u = [self.j[0] - self.x[0], self.j[2] - self.x[2]]
        return ArgSpec("u", sp.ImmutableMatrix(u), "vector", "control input")
"""


def test_a_case_whose_loop_cannot_be_wired_is_one_line_naming_it_and_stores_nothing(tmp_path):
    from modelgen.controllers.registry import load_plugin

    plugin = tmp_path / "jerk_plugin.py"
    plugin.write_text(JERK_PLUGIN)
    load_plugin(plugin)
    path = scenario_variant(tmp_path, [CASE], HORIZON)
    path.write_text(
        path.read_text() + '\n[[case]]\nname = "jerk"\nkind = "test_jerk_feedforward"\n'
    )
    s = cp.SweepSpec(str(path), "jerk", 3, vary_x0=("p=+-0.5",), backend="numpy")
    with pytest.raises(ModelgenError) as err:
        cp.run_campaign(s, store=tmp_path / "store")
    msg = str(err.value)
    assert "\n" not in msg and "case jerk: its closed loop cannot be wired" in msg
    assert "reference_dddot" in msg or "third" in msg
    assert not (tmp_path / "store").exists()


def test_a_loop_that_does_not_compile_is_one_line_naming_the_case_and_stores_nothing(
    short, tmp_path, monkeypatch
):
    import modelgen.codegen.loop.runtime as runtime

    def broken(files, module, *args, **kwargs):
        raise ModelgenError(f"gcc failed on {module}.c:\n{module}.c:1:2: error: boom\nnote: x")

    monkeypatch.setattr(runtime, "compile_loop", broken)
    monkeypatch.setattr(cp, "_CONTEXT", {})  # a failure is remembered per process
    with pytest.raises(ModelgenError) as err:
        cp.run_campaign(spec(short, backend="c"), store=tmp_path / "store")
    msg = str(err.value)
    assert msg.startswith(f"thesis-3.5: case {CASE}: its loop cannot be compiled: gcc failed")
    assert "\n" not in msg and msg.endswith("error: boom")
    assert not (tmp_path / "store").exists()
    monkeypatch.setattr("modelgen.verify.sweep.batch.find_driver_compiler", lambda: None)
    with pytest.raises(
        ModelgenError, match=f"case {CASE}: --backend c: its loop cannot be compiled"
    ):
        cp.run_campaign(spec(short, backend="c"), store=tmp_path / "store")
    assert cp.choose_backend(spec(short))[1] == "numpy (no C compiler found)"


class _KillOnce(WorkerPlugin):
    """A Dask worker plugin that kills its own worker process (SIGKILL) as the sweep chunk
    number ``at`` (from 1) starts executing on any worker, once per campaign: chunk starts are
    counted in the file ``count``, the kill marked by the file ``marker``."""

    def __init__(self, marker: str, count: str, at: int = 1) -> None:
        self.marker, self.count, self.at = marker, count, at

    def transition(self, key, start, finish, **kwargs) -> None:
        import os
        import signal

        if finish != "executing" or not str(key).startswith("modelgen-sweep-"):
            return
        fd = os.open(self.count, os.O_CREAT | os.O_APPEND | os.O_WRONLY)
        try:
            os.write(fd, b".")
            started = os.fstat(fd).st_size
        finally:
            os.close(fd)
        if started < self.at:
            return
        try:
            os.close(os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return
        os.kill(os.getpid(), signal.SIGKILL)


def _toy_spec(**kw) -> cp.SweepSpec:
    """The plug-in recipe's toy campaign (a filtered PD: no design to solve in each worker)."""
    toy = Path(__file__).parent / "toy"
    base = {"samples": 8, "seed": 7, "vary_x0": ("x=+-0.1",), "chunk": 2,
            "plugins": (str(toy / "filtered_pd.py"),)}  # fmt: skip
    return cp.SweepSpec(str(toy / "toy-pd.toml"), "pd", **{**base, **kw})


def test_a_chunk_whose_worker_is_killed_is_retried_counted_and_gives_the_same_rows(tmp_path):
    import logging
    import sys

    import cloudpickle
    from distributed import Client, LocalCluster

    plain = cp.run_campaign(_toy_spec(chunk=8))
    marker = tmp_path / "killed"
    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers import no tests
    try:
        with (
            LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                         dashboard_address=None, silence_logs=logging.ERROR) as cluster,
            Client(cluster) as client,
        ):  # fmt: skip
            # mid-campaign: the worker dies as the third of the four chunks starts
            kill = _KillOnce(str(marker), str(tmp_path / "started"), at=3)
            client.register_plugin(kill, name="kill-once")
            res = cp.run_campaign(_toy_spec(), client=client, store=tmp_path / "store")
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert marker.exists()  # a worker died running a chunk
    assert res.chunks_run == 4 and len(res.retried) >= 1
    out = cp.summary(res)
    assert out["chunks_retried"] == len(res.retried) and out["retries"] >= 1
    assert _numbers(res.rows) == _numbers(plain.rows)
    assert len(list((tmp_path / "store" / res.campaign.key).glob("chunk-*.json"))) == 4
    # the summary of an uninterrupted run, bit for bit, but for the wall time and the retries
    same = ("seconds", "samples_per_second", "chunks_retried", "retries")
    plain_out = cp.summary(plain)
    assert {k: v for k, v in out.items() if k not in same} == {
        k: v for k, v in plain_out.items() if k not in same
    }
    # and a rerun takes every chunk from the store
    again = cp.run_campaign(_toy_spec(), store=tmp_path / "store")
    assert (again.chunks_run, again.chunks_loaded) == (0, 4)
    assert _numbers(again.rows) == _numbers(plain.rows)


@pytest.fixture(scope="module")
def disturbed(tmp_path_factory):
    """The short variant with a disturbance xi(t) = 0.5 sin(4 t), and the same with xi = 0."""
    out = {}
    for label, text in (("sin", '"0.5*sin(4*t)"'), ("zero", "0.0")):
        path = scenario_variant(tmp_path_factory.mktemp(label), [CASE], HORIZON)
        path.write_text(path.read_text().replace("disturbance = [0.0]", f"disturbance = [{text}]"))
        out[label] = str(path)
    return out


def test_a_disturbance_knob_scales_and_shifts_the_scenarios_disturbance(disturbed):
    from modelgen.controllers.scenario import load_scenario

    setup = cl.build_setup(load_scenario(disturbed["sin"]), only=[CASE])
    case = setup.cases[0]
    runner = load_runner(setup, case, "numpy")
    z, u = cl.loop_initial_state(setup, case), np.array([0.3, -0.2])

    def rhs(t, knobs):  # the loop's plant half, where d(t) enters
        p = cl.loop_parameters(setup, case, knobs=knobs)
        return runner.engine.module.loop_plant_rhs(np.array([t]), z, u, p)

    # d enters linearly: amplitude 2 and phase 0.3 at t = 1.5 is twice the scenario's d at 1.8
    effect = rhs(1.5, (2.0, 0.3)) - rhs(1.5, (0.0, 0.0))
    assert np.any(effect != 0)
    assert effect == pytest.approx(2 * (rhs(1.8, (1.0, 0.0)) - rhs(1.8, (0.0, 0.0))), rel=1e-12)
    x0 = np.tile(setup.x0, (3, 1))
    knobs = np.array([[1.0, 0.0], [2.0, 0.3], [0.0, 0.0]])
    knobbed = _rows(setup, case, runner, x0, None, knobs)
    nominal = _rows(setup, case, runner, x0[:1])
    zero = cl.build_setup(load_scenario(disturbed["zero"]), only=[CASE])
    undisturbed = _rows(zero, zero.cases[0], load_runner(zero, zero.cases[0], "numpy"), x0[:1])
    assert _numbers(knobbed[0]) == _numbers(nominal[0])  # amplitude 1, phase 0: the scenario's
    assert _numbers(knobbed[2]) == _numbers(undisturbed[0])  # amplitude 0: no disturbance
    assert knobbed[1]["iae"] != nominal[0]["iae"]


def _same_campaign(a_rows, b_rows, rel=1e-12):
    for a, b in zip(a_rows, b_rows, strict=True):
        assert {k: v for k, v in a.items() if isinstance(v, str)} == {
            k: v for k, v in b.items() if isinstance(v, str)
        }
        for k, v in a.items():
            if not isinstance(v, str) and not (math.isnan(v) and math.isnan(b[k])):
                assert v == pytest.approx(b[k], rel=rel, abs=0), k


def test_a_disturbance_campaign_runs_on_the_c_driver_as_on_numpy(disturbed, short):
    # a time-varying disturbance, varied in amplitude and phase, is loop parameters: C runs it
    require_compiler("gcc")
    s = spec(disturbed["sin"], vary_x0=(), vary_disturbance=("amplitude=+-50%", "phase=+-0.2"))
    chosen, why = cp.choose_backend(s)
    assert chosen.backend == "c" and why.startswith("c (")
    on_c = cp.run_campaign(chosen)
    assert [set(r) >= {"d:amplitude", "d:phase"} for r in on_c.rows] == [True] * 6
    assert {r["riccati"] for r in on_c.rows} == {"ok"}
    _same_campaign(on_c.rows, cp.run_campaign(replace(s, backend="numpy")).rows)
    with pytest.raises(ModelgenError, match="is zero: nothing to vary"):
        cp.resolve(spec(short, vary_disturbance=("amplitude=+-50%",)))


def test_c_driver_prepares_a_models_parameters_and_agrees_with_numpy(tmp_path):
    # a model with parameters (the generated plant takes them prepared, <model>_prepare) and a
    # case without a gain function, under a varied parameter: C driver and numpy agree
    import csv
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    text = (root / "verify" / "scenarios" / "thesis-appD-corrected.toml").read_text()
    lines = [("disturbance = [0.0, 0.0, 0.0, 0.0]" if ln.startswith("disturbance =") else ln)
             for ln in text.splitlines()]  # fmt: skip
    path = tmp_path / "thesis-appD-corrected.toml"
    path.write_text("\n".join(lines) + "\n")
    rows = {}
    for backend in ("c", "numpy"):
        table = tmp_path / f"{backend}.csv"
        subprocess.run([sys.executable, "-m", "modelgen", "sweep", str(path), "--case",
                        "backstepping_true_velocity", "--samples", "3", "--vary", "X_udot=+-10%",
                        "--workers", "0", "--backend", backend, "--store",
                        str(tmp_path / f"store-{backend}"), "--table", str(table), "--format",
                        "csv"], check=True, capture_output=True)  # fmt: skip
        rows[backend] = list(csv.DictReader(table.open()))
    assert len(rows["c"]) == 3
    for a, b in zip(rows["c"], rows["numpy"], strict=True):
        assert a["param:X_udot"] == b["param:X_udot"]
        assert float(a["iae"]) == pytest.approx(float(b["iae"]), rel=1e-9)
