"""The sampled-data capability of the Controller protocol: the rig of [experiment], a kind's
law through Controller.sampled_law, and the PD law's firmware ABI."""

from __future__ import annotations

import numpy as np
import pytest

from modelgen.controllers.base import Role
from modelgen.controllers.sampled import rig, sampled_law
from modelgen.controllers.scenario import load_scenario
from modelgen.errors import ModelgenError


@pytest.fixture(scope="module")
def sc():
    return load_scenario("thesis-6.6")


def test_the_rig_samples_the_camera_at_its_frame_rate_and_depth_every_sample(sc):
    r = rig(sc)
    (sx, cam, rate_x), (sz, depth, rate_z) = r.sampling()
    assert (sx, sz) == ("x", "z") and rate_x == 30.0 and rate_z == 0.0
    assert cam is r.camera and depth is r.depth and r.instrument("z") is r.depth
    assert r.dt == pytest.approx(0.02) and r.n_samples == 3001 and r.delay.samples == 2


def test_a_scenario_without_an_experiment_has_no_rig():
    with pytest.raises(ModelgenError, match=r"thesis-3.5.toml: no \[experiment\] section"):
        rig(load_scenario("thesis-3.5"))


def test_a_kind_without_a_sampled_law_is_refused_in_one_line(sc):
    other = load_scenario("thesis-3.5")
    with pytest.raises(ModelgenError, match="has no sampled-data law") as err:
        sampled_law(other, other.cases[0], rig(sc))
    assert "\n" not in str(err.value) and other.cases[0].name in str(err.value)


def test_the_pd_law_comes_through_the_protocol_with_its_signals_and_actuators(sc):
    law = sampled_law(sc, sc.case("pd_1d_z"), rig(sc))
    assert law.measured == ("x", "z") and law.active == ("z",)
    assert law.signals == (Role.REFERENCE, Role.REFERENCE_DOT)
    assert law.actuators == ("port", "starboard", "vertical") and law.drives == (0, 0, 1)
    assert law.allocation == ((1.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    assert law.report() == {"axes": "z", "command": "force", "sta_discretisation": "explicit",
                            "sta_form": "sigmoid"}  # fmt: skip
    assert law.estimator.estimates == ("xdot", "zdot") and law.estimator.substeps == (2, 2)


def test_the_firmware_abi_matches_the_header_and_the_reference_state(sc):
    from modelgen.codegen.firmware import firmware_builds, render_firmware_module

    law = sampled_law(sc, sc.case("pd_2d_us"), rig(sc))
    spec = law.firmware()
    assert len(law.firmware_values()) == len(spec.fields)
    assert len(law.record(law.init())) == len(spec.state_fields)
    header = render_firmware_module(firmware_builds()[0])["thesis_6_6_pd.h"]
    for path, _ in spec.fields:
        member = path.split(".")[-1].split("[")[0]
        assert f" {member};" in header or f" {member}[2];" in header, path
    assert dict(zip((p for p, _ in spec.fields), law.firmware_values(), strict=True))[
        "sta[1].substeps"
    ] == float(law.substeps[1])


def test_actuator_commands_are_the_steps_own_pulses(sc):
    law = sampled_law(sc, sc.case("pd_2d"), rig(sc))
    rng = np.random.default_rng(1)
    state = law.init()
    for _ in range(50):
        meas, r, rd = rng.normal(0, 0.3, 2), rng.normal(0, 0.3, 2), rng.normal(0, 0.1, 2)
        state, force, pulses = law.step(state, meas, r, rd)
        assert np.array_equal(law.actuator_commands(force), pulses)
    off = sampled_law(sc, sc.case("pd_1d_x"), rig(sc))
    assert off.actuator_commands(np.array([[0.3, 2.0]]))[0, 2] == 1500
