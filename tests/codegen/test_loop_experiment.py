"""The sampled-data experiment in generated C (codegen/loop/experiment*): strict builds in
double and float with gcc and clang, the noise generator bit for bit, batches equal to single
runs, the replay entry, status codes."""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from modelgen.codegen.loop.experiment import render_experiment
from modelgen.codegen.loop.experiment_runtime import ExperimentRig, compile_experiment
from modelgen.controllers.sampled import case_controller, rig
from modelgen.controllers.scenario import load_scenario
from modelgen.model.noise import NoiseStream
from modelgen.verify.experiment_compiled import loop_vector

COMPILERS = [c for c in ("gcc", "clang") if shutil.which(c)]
pytestmark = pytest.mark.skipif(not COMPILERS, reason="no C compiler")
TEMPLATES = Path(__file__).resolve().parents[2] / "templates" / "c"


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """thesis-6.6's pd_2d on a 6 s horizon: scenario, rig, controller, law, loop vector."""
    from modelgen.resources import scenarios_dir

    text = (scenarios_dir() / "thesis-6.6.toml").read_text()
    path = tmp_path_factory.mktemp("sc") / "thesis-6.6.toml"
    path.write_text(text.replace("horizon = 60.0", "horizon = 6.0"))
    sc = load_scenario(path)
    r = rig(sc)
    ctrl = case_controller(sc, sc.case("pd_2d"))
    law = ctrl.sampled_law(r)
    return sc, r, ctrl, law


@pytest.fixture(scope="module")
def lib(case, tmp_path_factory):
    sc, r, ctrl, law = case
    source = render_experiment(sc, ctrl, law, r.curve)
    return compile_experiment(source, tmp_path_factory.mktemp("exp"), compiler=COMPILERS[0])


def _p(lib, case) -> np.ndarray:
    from modelgen.codegen.loop.experiment import experiment_loop

    sc, _, ctrl, law = case
    layout = experiment_loop(sc, ctrl, law).layout
    return loop_vector(layout, sc.parameter_vector(sc.model()), ctrl)


@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("compiler", COMPILERS)
def test_the_experiment_builds_warning_free(case, tmp_path, real, compiler):
    """-std=c99 -Wall -Wextra -Wpedantic -Werror (and -Wdouble-promotion -Wconversion with
    the float firmware): compile_experiment fails on any warning."""
    sc, r, ctrl, law = case
    source = render_experiment(sc, ctrl, law, r.curve, real=real)
    compiled = compile_experiment(source, tmp_path, compiler=compiler)
    out = compiled.simulate(ExperimentRig.of(r, law.measured), _p(compiled, case),
                            law.firmware_values(), sc.x0, 6)  # fmt: skip
    assert out.status == "ok" and out.n_written == r.n_samples


def test_the_generation_is_deterministic_and_the_driver_names_no_kind(case):
    sc, r, ctrl, law = case
    a, b = (render_experiment(sc, ctrl, law, r.curve).files for _ in range(2))
    assert a == b
    for name in ("experiment.h.jinja", "experiment.c.jinja"):
        text = (TEMPLATES / name).read_text()
        assert not any(w in text for w in ("gamma", "esc", "kp", "thesis", "sta_")), name


def test_the_c_noise_is_the_python_generator_bit_for_bit(lib, case):
    """With a step of 2^-1000 the quantiser is exact, so each reading is x + (0 + sigma z)
    with z the C generator's normal: it must be NoiseStream's, draw for draw (the camera's
    only when a frame arrives, then the depth's)."""
    sc, r, _, law = case
    q = 2.0**-1000
    er = dataclasses.replace(ExperimentRig.of(r, law.measured), delay=0, quantum=(q, q),
                             noise=(1e-3, 2e-3))  # fmt: skip
    out = lib.simulate(er, _p(lib, case), law.firmware_values(), sc.x0, 12345)
    x, meas = out.rows["x"], out.rows["meas"]
    rng, frame, held = NoiseStream(12345), None, 0.0
    for k in range(out.n_written):
        f = math.floor(k * er.dt * er.rate[0] + 1e-9)
        if f != frame:
            frame, held = f, x[k, 0] + (0.0 + 1e-3 * rng.standard_normal())
        assert meas[k, 0] == held
        assert meas[k, 1] == x[k, 1] + (0.0 + 2e-3 * rng.standard_normal())


def test_a_batch_is_its_single_runs(lib, case):
    sc, r, _, law = case
    er = ExperimentRig.of(r, law.measured)
    p = _p(lib, case)
    ps = np.array([p, p * np.r_[1.1, np.ones(p.size - 1)], p])
    x0s = np.array([[0.0, 0.0, 0.0, 0.0], [0.1, -0.05, 0.0, 0.0], [0.0, 0.2, 0.0, 0.01]])
    seeds = [1, 2, 2**64 - 1]
    rows, res = lib.simulate_batch(er, ps, law.firmware_values(), x0s, seeds,
                                   record=("x", "act", "meas"))  # fmt: skip
    assert [s for s, *_ in res] == ["ok"] * 3
    for i in range(3):
        one = lib.simulate(er, ps[i], law.firmware_values(), x0s[i], seeds[i])
        for name in ("x", "act", "meas"):
            assert np.array_equal(rows[name][i], one.rows[name]), (i, name)
    assert not np.array_equal(rows["meas"][1], rows["meas"][2])


def test_replay_is_the_runs_firmware_step_and_plant(lib, case):
    sc, r, _, law = case
    er = ExperimentRig.of(r, law.measured)
    p = _p(lib, case)
    out = lib.simulate(er, p, law.firmware_values(), sc.x0, 6)
    rows = out.rows
    got = lib.replay(er, p, law.firmware_values(), rows["meas"], rows["sig"], rows["x"])
    for name in ("ctrl", "cmd", "act"):
        assert np.array_equal(got[name], rows[name]), name
    assert np.array_equal(got["x_next"][:-1], rows["x"][1:])


def test_statuses_name_the_state_the_parameters_or_the_rig(lib, case):
    sc, r, _, law = case
    er = ExperimentRig.of(r, law.measured)
    p, fw = _p(lib, case), law.firmware_values()
    out = lib.simulate(er, p, fw, [math.nan, 0.0, 0.0, 0.0], 6)
    assert (out.status, out.index, out.n_written) == ("non_finite", 0, 1)
    assert out.t_end == pytest.approx(er.dt)
    singular = p.copy()
    singular[1] = singular[0]  # X_udot = m: the plant's mass matrix is singular
    assert lib.simulate(er, singular, fw, sc.x0, 6).status == "singular_parameters"
    bad = dataclasses.replace(er, quantum=(0.0, 1.0))
    assert lib.simulate(bad, p, fw, sc.x0, 6).status == "bad_options"
