"""Instrument models: sampled, quantised, seeded-noise readings; the MS5803 and camera numbers."""

from __future__ import annotations

import numpy as np
import pytest

from modelgen.model.instruments import MBAR_DEPTH_M, LinkDelay, camera_x, pressure_depth


def test_pressure_sensor_resolution_in_metres_of_fresh_water():
    depth = pressure_depth()
    assert MBAR_DEPTH_M == pytest.approx(100 / 9810)
    assert depth.quantum == pytest.approx(0.1 * 100 / 9810)  # 0.1 mbar output step
    assert depth.noise_std == pytest.approx(0.2 * 100 / 9810)  # 0.2 mbar RMS at OSR 4096
    assert depth.resolution == depth.noise_std


def test_camera_quantises_to_pixels_of_the_tank_span():
    cam = camera_x(frame_rate=30, span_m=1.8, pixels=640, jitter_px=0.0)
    assert cam.quantum == pytest.approx(1.8 / 640)
    readings = cam.measure(np.array([0.0, 0.0013, 0.0015, 1.0]), np.random.default_rng(0))
    assert np.allclose(readings / cam.quantum, np.round(readings / cam.quantum))
    assert np.all(np.abs(readings - [0.0, 0.0013, 0.0015, 1.0]) <= cam.quantum / 2 + 1e-12)
    assert cam.sample_times(1.0)[-1] == pytest.approx(1.0) and len(cam.sample_times(1.0)) == 31


def test_noise_is_reproducible_from_the_seed_and_has_the_stated_spread():
    depth = pressure_depth()
    z = np.full(20000, 0.3)
    a = depth.measure(z, np.random.default_rng(7))
    b = depth.measure(z, np.random.default_rng(7))
    assert np.array_equal(a, b)
    assert np.std(a - z) == pytest.approx(
        np.hypot(depth.noise_std, depth.quantum / 12**0.5), rel=0.05
    )


def test_link_delay_in_seconds():
    assert LinkDelay(2).seconds(0.02) == pytest.approx(0.04)
