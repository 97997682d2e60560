"""thesis-6.6 on the compiled C loop: sample by sample against the Python reference loop over
the whole horizon, the verifier's checks (c_loop, firmware replay) and their JSON."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from modelgen.controllers.scenario import load_scenario
from modelgen.verify import experiment as ex
from modelgen.verify import experiment_compiled as ec
from modelgen.verify.phases.experiment import run_scenario

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    from modelgen.resources import scenarios_dir

    text = (scenarios_dir() / "thesis-6.6.toml").read_text()
    path = tmp_path_factory.mktemp("sc") / "thesis-6.6.toml"
    path.write_text(text.replace("horizon = 60.0", "horizon = 4.0"))
    return load_scenario(path)


@pytest.mark.parametrize("case", ["pd_2d", "pd_1d_z_us"])
def test_the_c_loop_is_the_reference_loop_over_the_whole_horizon(tmp_path, case):
    sc = load_scenario("thesis-6.6")
    rig = ex.rig(sc)
    spec = sc.case(case)
    law = ex.case_law(sc, spec, rig)
    run = ec.ExperimentBuilds(sc, rig, tmp_path, ["gcc"]).run(spec, law, sc.x0)
    ref = ex.simulate(sc, rig, law, sc.x0)
    assert run.status == ref.status == "ok" and len(run.t) == len(ref.t) == 3001
    assert np.array_equal(run.meas, ref.meas) and np.array_equal(run.pulses, ref.pulses)
    for name in ("x", "ctrl", "force", "thrust", "xdot"):
        assert ec._rel(getattr(run, name), getattr(ref, name)) < 1e-12, name


def test_campaign_knobs_seed_and_plant_parameters_reach_both_paths(tmp_path, short):
    rig = ex.rig(short)
    spec = short.case("pd_2d")
    law = ex.case_law(short, spec, rig)
    p = short.parameter_vector(short.model()) * np.r_[1.2, np.ones(6)]
    x0 = np.array([0.05, -0.1, 0.0, 0.0])
    run = ec.ExperimentBuilds(short, rig, tmp_path, ["gcc"]).run(spec, law, x0, seed=99,
                                                                   params=p)  # fmt: skip
    ref = ex.simulate(short, rig, law, x0, seed=99, params=p)
    assert np.array_equal(run.pulses, ref.pulses) and ec._rel(run.x, ref.x) < 1e-12
    nominal = ex.simulate(short, rig, law, x0, seed=99)
    assert not np.array_equal(nominal.x, ref.x)


def _env(sc, tmp_path, compilers, gen_dir=None):
    from modelgen.verify.phases import ScenarioEnv

    report = {"scenarios": {sc.name: {"cases": {}, "notes": []}}}
    env = ScenarioEnv(sc.name, tmp_path, gen_dir or tmp_path, compilers, False, report,
                      lambda _m: None, None)  # fmt: skip
    env.out = report["scenarios"][sc.name]
    return env, report


def test_verify_runs_the_c_loop_and_checks_it_and_the_shipped_firmware(short, tmp_path):
    from modelgen.codegen.firmware import render_firmware

    gen = tmp_path / "gen"
    for rel, text in render_firmware().items():
        (gen / rel).parent.mkdir(parents=True, exist_ok=True)
        (gen / rel).write_text(text)
    env, report = _env(short, tmp_path, ["gcc"], gen)
    checks, runs = run_scenario(short, env, lambda _m: None)
    out = report["scenarios"][short.name]
    assert "compiled C loop" in out["loop"]
    ids = {c.id.split("/", 1)[1]: c for c in checks}
    for case in (c.name for c in short.cases):
        assert ids[f"{case}/c_loop"].passed and ids[f"{case}/firmware"].passed
        assert ids[f"{case}/simulated"].passed
        assert (
            "compiled C loop vs the Python reference loop over 201 samples"
            in ids[f"{case}/c_loop"].detail
        )
        assert out["c_loop"][case]["commands_differing"] == 0
        assert out["firmware"][case]["in_loop"]["samples_with_other_pulses"] >= 0
    assert ids["firmware/up_to_date"].passed and "claim" in ids


def test_a_stale_firmware_fails_its_check(short, tmp_path):
    from modelgen.codegen.firmware import render_firmware

    gen = tmp_path / "gen"
    for rel, text in render_firmware().items():
        (gen / rel).parent.mkdir(parents=True, exist_ok=True)
        (gen / rel).write_text(text.replace("Input hash", "Input  hash"))
    env, _ = _env(short, tmp_path, ["gcc"], gen)
    builds = ec.ExperimentBuilds(short, ex.rig(short), tmp_path, ["gcc"])
    (up,) = ec.firmware_checks(short, env, ex.rig(short), {}, {}, {}, builds)
    assert not up.passed and "stale" in up.detail


def test_without_a_compiler_the_reference_loop_runs_and_the_comparison_is_not_checked(
    short, tmp_path
):
    env, report = _env(short, tmp_path, [])
    checks, _ = run_scenario(short, env, lambda _m: None)
    out = report["scenarios"][short.name]
    assert "Python reference loop" in out["loop"]
    assert not any(c.id.endswith("/c_loop") for c in checks)
    assert any("C loop against the reference loop" in n for n in report["not_checked"])
