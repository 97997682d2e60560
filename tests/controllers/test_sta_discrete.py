"""The discrete STA estimator: the sub-step rule, stability at sensor rates, convergence and
chattering against the sample period and b, the Levant (1998) warning."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from modelgen.controllers import sta_discrete as sd
from modelgen.controllers.sta import sigmoid_slope, sta_rhs

K1, K2 = 2.5, 1.5 * 2.5**0.5  # section 6.6.1: k1 = c, k2 = 1.5 c^(1/2), c = 2.5
B = sigmoid_slope(0.2 * 100 / 9810)  # the pressure sensor's 0.2 mbar


def test_slope_constant_is_the_steepest_slope_of_sqrt_u_tanh_u_over_2():
    u = np.linspace(1e-6, 20, 400001)
    slope = 0.5 * u**-0.5 * np.tanh(u / 2) + 0.5 * u**0.5 / np.cosh(u / 2) ** 2
    assert slope.max() == pytest.approx(sd.SLOPE_CONSTANT, rel=1e-6)


def test_linear_part_is_an_oscillator_of_frequency_sqrt_k2_b_over_2():
    # the Jacobian of eq. 6.3 at e = 0 (gamma1 = y), from the symbolic right-hand side
    y, g1, g2 = sp.symbols("y g1 g2", real=True)
    f = sp.Matrix(sta_rhs(y, g1, g2, K1, K2, B))
    jac = np.array(f.jacobian([g1, g2]).subs({g1: y + 1e-12, g2: 0}).subs(y, 0), dtype=float)
    eig = np.linalg.eigvals(jac)
    assert np.abs(eig.imag).max() == pytest.approx(sd.linear_frequency(K2, B), rel=1e-4)


def test_substep_rule_keeps_h_rate_at_most_one():
    for dt in (0.001, 0.02, 1 / 30, 0.1):
        n = sd.substeps(K1, K2, B, dt)
        rate = max(sd.linear_frequency(K2, B), sd.damping_rate(K1, B))
        assert dt / n * rate <= 1.0 < dt / max(n - 1, 1e-9) * rate or n == 1


def _zoh_flow(dt: float, samples: int) -> np.ndarray:
    """Eq. 6.3 integrated exactly (DOP853, tight tolerances) with y = 0.1 sin(t) held."""
    from scipy.integrate import solve_ivp

    g = np.array([0.0, 0.0])
    for k in range(samples):
        y = 0.1 * math.sin(k * dt)
        sol = solve_ivp(lambda _t, v, y=y: sd.sta_rhs_numpy(y, v[0], v[1], K1, K2, B), (0, dt),
                        g, method="DOP853", rtol=1e-10, atol=1e-12)  # fmt: skip
        g = sol.y[:, -1]
    return g


def _stepped(dt: float, n: int, samples: int) -> np.ndarray:
    g = np.array([0.0, 0.0])
    for k in range(samples):
        g = sd.sta_step(g, 0.1 * math.sin(k * dt), K1, K2, B, dt, n)
    return g


def test_the_rule_follows_the_held_measurement_flow_and_one_step_per_sample_does_not():
    dt, samples = 0.05, 40  # a 20 Hz sensor: dt * rate = 4.0, beyond RK4's stability edge
    exact = _zoh_flow(dt, samples)
    rule = _stepped(dt, sd.substeps(K1, K2, B, dt), samples)
    one = _stepped(dt, 1, samples)
    assert np.abs(rule - exact).max() < 1e-3
    assert np.abs(one - exact).max() > 10 * np.abs(rule - exact).max()


def test_step_matches_a_fine_reference_integration_of_eq_6_3():
    from scipy.integrate import solve_ivp

    dt, y = 0.02, 0.05

    def f(_t, g):
        return sd.sta_rhs_numpy(y, g[0], g[1], K1, K2, B)

    ref = solve_ivp(f, (0, dt), [0.04, 0.1], rtol=1e-11, atol=1e-13, method="DOP853").y[:, -1]
    got = sd.sta_step(np.array([0.04, 0.1]), y, K1, K2, B, dt, sd.substeps(K1, K2, B, dt))
    assert np.allclose(got, ref, rtol=1e-3, atol=1e-6)


def test_larger_b_converges_faster_and_chatters_more_on_a_quantised_signal():
    q = 0.1 * 100 / 9810
    slow = sd.performance(K1, K2, B / 10, 0.02, quantum=q)
    fast = sd.performance(K1, K2, B, 0.02, quantum=q)
    assert fast.t_converged < slow.t_converged
    assert fast.chattering_rms > slow.chattering_rms


def test_converged_at_and_chattering_read_the_error_tail():
    t = np.arange(6.0)
    err = np.array([1.0, 0.5, 0.05, 0.2, 0.01, -0.01])
    assert sd.converged_at(t, err, 0.1) == 4.0
    assert sd.chattering(t, err, 4.0) == pytest.approx(0.01)
    assert sd.converged_at(t, np.ones(6), 0.1) is None


def test_levant_condition_warns_by_name():
    assert sd.convergence_warning(K1, K2, 0.04, "z") is None
    assert "k2 = " in sd.convergence_warning(K1, K2, 3.0, "z")
    msg = sd.convergence_warning(0.5, K2, 1.0, "x")
    assert msg.startswith("x: k1^2") and "Levant" in msg
    assert "positive" in sd.convergence_warning(-1.0, K2, 0.1)


def test_performance_table_rows_follow_the_sub_step_rule():
    rows = sd.performance_table(K1, K2, B, 0.001, dts=(0.02, 0.05), factors=(1.0, 10.0))
    assert [(r["dt"], r["b_factor"]) for r in rows] == [(0.02, 1.0), (0.02, 10.0), (0.05, 1.0),
                                                        (0.05, 10.0)]  # fmt: skip
    for r in rows:
        assert r["substeps"] == sd.substeps(K1, K2, r["b"], r["dt"])
        assert r["chattering_rms"] is not None and r["chattering_rms"] > 0
