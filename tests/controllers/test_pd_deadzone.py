"""The chapter 6 PD law (eqs. 6.4-6.5, K_d in the derivative term: E33) and its sampled step."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from modelgen.controllers.pd_deadzone import PULSE_US_PER_M, PDDeadZone, SampledLaw, sta_gains
from modelgen.controllers.scenario import load_scenario
from modelgen.model.catalog import get_model
from modelgen.model.thrusters import t100_curve

FIELDS = {"axes": "xz", "kp_x": 0.7, "kd_x": 0.1, "kp_z": 2.7, "kd_z": 0.05, "c1_x": 51.0,
          "c2_x": 12.0, "c1_z": 55.0, "c2_z": 2.0, "sta_c": 2.5, "command": "force"}  # fmt: skip


def test_sta_gains_of_section_6_6_1():
    assert sta_gains(2.5) == (2.5, pytest.approx(1.5 * math.sqrt(2.5)))


def test_derivative_term_uses_kd_not_the_printed_kp_erratum_e33():
    ctrl = PDDeadZone("pd", get_model("auv_lateral_2dof"), FIELDS, None)
    X, Z = ctrl.output.matrix
    kp_x, kd_x, kp_z, kd_z = ctrl.k
    g2x, g2z = ctrl.gamma[1], ctrl.gamma[3]
    assert sp.diff(X, g2x) == -kd_x and sp.diff(Z, g2z) == -kd_z
    assert sp.diff(X, ctrl.r[0]) == kp_x and sp.diff(X, ctrl.rd[0]) == kd_x


def test_thesis_6_6_cases_carry_the_printed_gains():
    sc = load_scenario("thesis-6.6")
    one, two = sc.case("pd_1d_x").fields, sc.case("pd_2d").fields
    assert (one["kp_x"], one["kd_x"], one["kp_z"], one["kd_z"]) == (0.7, 0.1, 2.7, 0.05)
    assert (two["kp_x"], two["kd_x"], two["kp_z"], two["kd_z"]) == (0.1, 0.5, 3.5, 0.05)
    assert (one["c1_x"], one["c2_x"], one["c1_z"], one["c2_z"]) == (51, 12, 55, 2)
    assert (
        sc.case("pd_1d_z").fields["axes"] == "z"
        and sc.case("pd_2d_us").fields["command"] == "pulse"
    )


def _law(**over) -> SampledLaw:
    return SampledLaw.from_fields({**FIELDS, **over}, (1000.0, 1000.0), 0.02, t100_curve())


def test_force_reading_shares_x_between_port_and_starboard():
    law = _law()
    meas, r, rd = np.array([0.1, 0.2]), np.array([0.5, 0.0]), np.array([0.0, 0.0])
    gamma, force, pulses = law.step(np.zeros((2, 2)), meas, r, rd)
    expect_x = 0.7 * 0.4 + 0.1 * (0.0 - gamma[0, 1])
    assert force[0] == pytest.approx(expect_x)
    assert pulses[0] == pulses[1] == law.comp_x.pulse(expect_x / 2)
    assert pulses[2] == law.comp_z.pulse(force[1])


def test_pulse_reading_is_one_us_per_cm_on_both_horizontal_thrusters():
    law = _law(command="pulse")
    _, force, pulses = law.step(np.zeros((2, 2)), np.zeros(2), np.array([0.3, -0.2]), np.zeros(2))
    assert pulses[0] == pulses[1] == math.floor(1500 + 51 + PULSE_US_PER_M * force[0] + 0.5)
    assert pulses[2] == math.floor(1500 - 2 + PULSE_US_PER_M * force[1] + 0.5)


def test_an_axis_that_is_off_commands_stop():
    _, force, pulses = _law(axes="z").step(np.zeros((2, 2)), np.zeros(2), np.ones(2), np.ones(2))
    assert force[0] == 0.0 and pulses[0] == pulses[1] == 1500 and pulses[2] != 1500
