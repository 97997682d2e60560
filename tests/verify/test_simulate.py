"""Integrators, the P monitor and the tracking metrics on problems with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from modelgen.verify.simulate import (
    ESCAPE_NORM,
    PMonitor,
    integrate_ivp,
    integrate_rk4,
    settling_time,
    tracking_metrics,
)


def test_rk4_matches_the_exponential():
    tr = integrate_rk4(lambda t, z: -2.0 * z, np.array([1.0]), 1.0, 1e-2)
    assert tr.status == "ok" and tr.z[-1, 0] == pytest.approx(np.exp(-2.0), rel=1e-8)


@pytest.mark.parametrize("kind", ["ivp", "rk4"])
def test_finite_escape_is_a_finding_with_its_time(kind):
    # scalar Riccati P' = P^2 from P(0) = 1 escapes at t = 1; the monitor stops at 1e6
    mon = PMonitor(0, 1)
    f = lambda t, z: z ** 2  # noqa: E731
    tr = (integrate_ivp(f, np.array([1.0]), 2.0, monitor=mon, method="LSODA") if kind == "ivp"
          else integrate_rk4(f, np.array([1.0]), 2.0, 1e-5, monitor=mon))
    assert tr.status == "finite_escape"
    assert tr.t_event == pytest.approx(1.0 - 1.0 / ESCAPE_NORM, abs=1e-3)
    assert tr.event["eig_P"][0] >= ESCAPE_NORM * 0.99


@pytest.mark.parametrize("kind", ["ivp", "rk4"])
def test_loss_of_positive_definiteness_is_a_finding(kind):
    mon = PMonitor(1, 2)  # z = [x, P00, P01, P11]
    f = lambda t, z: np.array([0.0, -1.0, 0.0, 0.0])  # noqa: E731
    z0 = np.array([5.0, 0.5, 0.0, 1.0])
    tr = (integrate_ivp(f, z0, 2.0, monitor=mon) if kind == "ivp"
          else integrate_rk4(f, z0, 2.0, 1e-3, monitor=mon))
    assert tr.status == "lost_positive_definiteness"
    assert tr.t_event == pytest.approx(0.5, abs=2e-3)


def test_settling_and_metrics():
    t = np.linspace(0, 10, 10001)
    err = np.stack([np.exp(-t), 0 * t], axis=1)
    assert settling_time(t, np.abs(err[:, 0]), 0.02) == pytest.approx(np.log(50), abs=1e-3)
    assert settling_time(t, np.ones_like(t), 0.5) is None
    u = np.ones((len(t), 2))
    m = tracking_metrics(t, err, u, np.full(len(t), 3.0), 0.02, [0])
    assert m["settling_time_s"] == pytest.approx(np.log(50), abs=1e-3)
    assert m["iae"] == pytest.approx(1 - np.exp(-10), rel=1e-6)
    assert m["control_energy"] == pytest.approx(20.0, rel=1e-9)
    assert m["max_gain_norm"] == 3.0 and m["final_error"] == pytest.approx(np.exp(-10))
