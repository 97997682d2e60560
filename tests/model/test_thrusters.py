"""The thruster chain: the T100 curve, strict curve files, dead-zone compensation, allocation."""

from __future__ import annotations

import numpy as np
import pytest

from modelgen.errors import ModelgenError
from modelgen.model.thrusters import (
    STOP_US,
    DeadZoneCompensation,
    allocate,
    body_forces,
    load_curve,
    t100_curve,
)

KGF = 9.80665


def test_t100_curve_matches_the_published_maxima_and_the_thesis_dead_zone():
    curve = t100_curve()
    assert curve.esc_range == (1100.0, 1900.0)
    assert curve.dead_zone == (1498.0, 1550.0)  # section 6.6.1, fig. 6.21
    assert curve.thrust(1900) == pytest.approx(2.36 * KGF, rel=1e-4)  # T100 spec table
    assert curve.thrust(1100) == pytest.approx(-1.85 * KGF, rel=1e-4)
    assert curve.thrust(STOP_US) == 0.0 and curve.thrust(1525) == 0.0
    # saturated beyond the ESC range
    assert curve.thrust(2500) == curve.thrust(1900)


def _write(tmp_path, rows: str):
    path = tmp_path / "my_thruster.csv"
    path.write_text("# comment\npulse_us,thrust_N\n" + rows)
    return path


def test_a_curve_not_monotonic_outside_the_dead_zone_is_refused_naming_file_and_row(tmp_path):
    path = _write(tmp_path, "1100,-10\n1300,-12\n1500,0\n1900,10\n")
    with pytest.raises(ModelgenError, match=r"my_thruster.csv:4: .*strictly increasing"):
        load_curve(path)


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        ("1100,-10\n1500,0\n1400,5\n", r"my_thruster.csv:5: pulse 1400"),
        ("1100,-10\n1500,x\n1900,10\n", r"my_thruster.csv:4: 'x' is not a number"),
        ("1100,-10\n1600,0\n1900,10\n", "must contain the stop pulse"),
        ("1100,0\n1500,0\n1900,10\n", "both sides"),
        ("1100,-10\n1500,0\n", "at least 3 rows"),
    ],
)
def test_malformed_curves_are_refused(tmp_path, rows, message):
    with pytest.raises(ModelgenError, match=message):
        load_curve(_write(tmp_path, rows))


def test_a_user_curve_replaces_the_t100(tmp_path):
    curve = load_curve(_write(tmp_path, "1000,-20\n1480,0\n1520,0\n2000,30\n"))
    assert curve.dead_zone == (1480.0, 1520.0)
    assert curve.slopes() == pytest.approx((30 / 480, -20 / -480))


def test_compensation_jumps_the_dead_zone_then_follows_the_secant_gain():
    curve = t100_curve()
    comp = DeadZoneCompensation.for_curve(curve, c1=51, c2=12)
    k_pos, k_neg = curve.slopes()
    assert comp.pulse(0.0) == 1500
    # a tiny positive force lands just past the upper edge, a tiny negative one 12 us below stop
    assert comp.pulse(1e-6) == 1551 and comp.pulse(-1e-6) == 1488
    assert comp.pulse_real(2.0) == pytest.approx(1551 + 2.0 / k_pos)
    assert comp.pulse_real(-2.0) == pytest.approx(1488 - 2.0 / k_neg)
    # the secant gain reaches the end of the range with the curve's maximum thrust
    assert comp.pulse_real(curve.thrust(1900)) == pytest.approx(1900 + 1)


def test_commands_beyond_the_esc_range_are_saturated_and_flagged():
    comp = DeadZoneCompensation.for_curve(t100_curve(), c1=55, c2=2)
    f = np.array([-1e3, -5.0, 0.0, 5.0, 1e3])
    assert comp.pulse(f).tolist()[0] == 1100 and comp.pulse(f).tolist()[-1] == 1900
    assert comp.saturated(f).tolist() == [True, False, False, False, True]


def test_rounding_is_half_up_on_the_integer_microsecond():
    comp = DeadZoneCompensation(c1=50.0, c2=0.0, k_pos=1.0, k_neg=1.0)
    assert comp.pulse(np.array([0.49, 0.5, 0.51])).tolist() == [1550, 1551, 1551]


def test_port_and_starboard_share_x_the_vertical_gives_z():
    t = allocate(np.array([2.0, -1.0]), np.array([0.5, 3.0]))
    assert t.tolist() == [[1.0, 1.0, 0.5], [-0.5, -0.5, 3.0]]
    assert body_forces(t).tolist() == [[2.0, 0.5], [-1.0, 3.0]]
