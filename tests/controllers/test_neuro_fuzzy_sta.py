"""The neuro-fuzzy controller fed super-twisting velocity estimates (section 6.5, eq. 6.3)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from modelgen.codegen.controllers import symbolic_functions
from modelgen.controllers.neuro_fuzzy import NEVER_CONVERGED, NeuroFuzzyController
from modelgen.controllers.scenario import load_scenario
from modelgen.errors import ModelgenError
from modelgen.verify.closed_loop import ReferenceBackend


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("thesis-6.5")


@pytest.fixture(scope="module")
def controllers(scenario):
    ctx = scenario.design_context()
    return {
        name: NeuroFuzzyController.from_case(name, scenario.case(name).fields, ctx)
        for name in ("neuro_fuzzy", "neuro_fuzzy_true_velocity")
    }


def _args(ctrl, x, gamma, rng):
    """Arguments of every function, by the case's own argument list."""
    pv = ctrl.parameter_values()
    init = ctrl.initial_state()
    M = rng.normal(size=(4, 4))
    P = M @ M.T + 4 * np.eye(4)
    values = {
        "x": x,
        "r": np.array([-1.0, 0.2]),
        "rd": np.array([0.05, 0.01]),
        "xhat": rng.normal(size=4) * 0.3,
        "W": init["W"] + rng.normal(size=init["W"].shape),
        "P1": np.array([P[i, j] for i in range(4) for j in range(i, 4)]),
        "sta": gamma,
        **pv,
    }
    return values


def _call(fns, ctrl, name, values):
    spec = next(f for f in ctrl.functions() if f.name == name)
    return fns(name, *[values[a.name] for a in spec.inputs])


def test_sta_variant_reads_positions_and_the_estimates_only(controllers):
    # u of eq. 5.29 with x_b replaced by the STA's gamma2: equal to the measured-velocity law
    # evaluated at x = [x_a; gamma2], and blind to the plant's own velocities
    sta, true = controllers["neuro_fuzzy"], controllers["neuro_fuzzy_true_velocity"]
    fs = ReferenceBackend(symbolic_functions(sta.functions()))
    ft = ReferenceBackend(symbolic_functions(true.functions()))
    rng = np.random.default_rng(3)
    x = np.array([-0.4, 0.2, 0.3, -0.1])
    gamma = np.array([-0.39, 0.7, 0.21, -0.6])  # (gamma1, gamma2) for x, then for z
    v = _args(sta, x, gamma, rng)
    u_sta = _call(fs, sta, "control", v)
    v_true = dict(v, x=np.array([x[0], x[1], gamma[1], gamma[3]]))
    assert np.allclose(u_sta, _call(ft, true, "control", v_true), rtol=1e-12)
    v_other = dict(v, x=np.array([x[0], x[1], 5.0, -7.0]))  # other plant velocities
    assert np.allclose(u_sta, _call(fs, sta, "control", v_other), rtol=1e-12)


def test_sta_block_is_eq_6_3_with_the_printed_sigmoid(controllers):
    ctrl = controllers["neuro_fuzzy"]
    fns = ReferenceBackend(symbolic_functions(ctrl.functions()))
    rng = np.random.default_rng(4)
    x = np.array([-0.4, 0.2, 0.3, -0.1])
    gamma = np.array([-0.3996, 0.7, 0.2012, -0.6])
    v = _args(ctrl, x, gamma, rng)
    k1, k2, b = 85.0, 60.0, 2 * math.atanh(0.99) / 1e-3  # section 6.5; the b rule
    out = []
    for i in range(2):
        e = x[i] - gamma[2 * i]
        s = 2 / (1 + math.exp(-b * e)) - 1  # as printed in section 6.4
        out += [gamma[2 * i + 1] + k1 * math.sqrt(abs(e)) * s, k2 * s]
    assert np.allclose(_call(fns, ctrl, "rhs_sta", v), out, rtol=1e-10)


def test_initial_weights_and_estimates_are_the_printed_ones(controllers):
    ctrl = controllers["neuro_fuzzy"]
    init = ctrl.initial_state()
    assert np.array_equal(init["W"].reshape(4, 2, 2), np.array([np.diag([300.0, 300.0])] * 4))
    assert np.array_equal(init["sta"], np.zeros(4))  # x(0) = z(0) = 0, velocities 0
    assert np.array_equal(ctrl.parameter_values()["sta_k"][:2], [85.0, 60.0])


def test_sta_metrics_read_convergence_and_chattering(controllers):
    # the chapter 6 rule: the band is max(10 % of the peak velocity, 4 x the error's RMS over
    # the second half of the run); converged once the error stays inside it
    ctrl = controllers["neuro_fuzzy"]
    t = np.linspace(0.0, 1.0, 1001)
    v = np.sin(t)
    err = np.where(t < 0.25, 0.5, 1e-3 * np.cos(400 * t))
    x = np.column_stack([np.zeros_like(t), np.zeros_like(t), v, v])
    gamma = np.column_stack([np.zeros_like(t), v + err, np.zeros_like(t), v])
    m = ctrl.sta_metrics(t, x, gamma)
    band = max(0.1 * math.sin(1.0), 4 * math.sqrt(np.mean(err[500:] ** 2)))
    assert m["band"]["x"] == pytest.approx(band)
    assert 1e-3 < band < 0.5
    assert m["t_converged"] == {"x": 0.25, "z": 0.0}
    after = err[t >= 0.25]
    assert m["chattering_rms"]["x"] == pytest.approx(math.sqrt(np.mean(after**2)))
    assert m["t_converged_max"] == 0.25
    assert set(m) & set(NEVER_CONVERGED) == {"t_converged", "t_converged_max"}  # declared
    assert m["max_acceleration"]["x"] == pytest.approx(1.0, abs=1e-3)  # max |cos t| on [0, 1]


def test_sta_needs_its_gains(scenario):
    ctx = scenario.design_context()
    fields = copy.deepcopy(scenario.case("neuro_fuzzy").fields)
    fields["sta_k1"] = None
    ctrl = NeuroFuzzyController.from_case("neuro_fuzzy", fields, ctx)
    with pytest.raises(ModelgenError, match="sta_k1 and sta_k2"):
        ctrl.parameter_values()


def test_the_printed_sta_cannot_follow_the_printed_start_erratum_e42(scenario, controllers):
    # |gamma2'| = k2 |s(e)| <= k2 for every error, while eq. 5.29 asks for K_p,tr |Delta_tr(0)|
    # at t = 0 (x_ref(0) from eq. 6.2, xhat(0) = 0)
    ctrl = controllers["neuro_fuzzy"]
    fns = ReferenceBackend(symbolic_functions(ctrl.functions()))
    rng = np.random.default_rng(6)
    k2 = ctrl.sta_gains()[0]["k2"]
    for e in (1e-6, 1e-2, 1.0, 1e3):
        v = _args(ctrl, np.zeros(4), np.array([-e, 0.0, e, 0.0]), rng)  # e = y - gamma1
        d = _call(fns, ctrl, "rhs_sta", v)
        assert np.all(np.abs(d[1::2]) <= k2 * (1 + 1e-12))
    x_ref0 = 1.2 * (1 / (1 + math.exp(3.0)) - 1)
    demand = scenario.case("neuro_fuzzy").fields["Kp_tr"][0] * abs(x_ref0)
    assert demand > 300 * k2


def test_printed_initial_weights_push_a_vehicle_at_rest_erratum_e43(controllers):
    # at rest, on the reference, with xhat = x: u = -g^-1 W_o sigma(0), sigma(0) = 1/2
    ctrl = controllers["neuro_fuzzy"]
    fns = ReferenceBackend(symbolic_functions(ctrl.functions()))
    v = _args(ctrl, np.zeros(4), np.zeros(4), np.random.default_rng(7))
    v.update(r=np.zeros(2), rd=np.zeros(2), xhat=np.zeros(4), W=ctrl.initial_state()["W"])
    p = dict(zip((s.name for s in ctrl.p), v["p"], strict=True))
    g = np.array([1 / (p["m"] - p["X_udot"]), 1 / (p["m"] - p["Z_wdot"])])
    assert np.allclose(_call(fns, ctrl, "control", v), -300 * 0.5 / g, rtol=1e-12)


def test_sta_metrics_replay_the_run_through_each_discretisation(controllers):
    """The positions of the run through the discrete STA (docs/thrusters.md, "Implicit STA"),
    each variant judged by the same rule, from the run's first estimator state."""
    from modelgen.controllers.sta_implicit import VARIANTS, replay_channels

    ctrl = controllers["neuro_fuzzy"]
    t = np.arange(401) * 5e-3
    pos, vel = 0.1 * np.sin(t), 0.1 * np.cos(t)
    x = np.column_stack([pos, 2 * pos, vel, 2 * vel])
    gamma = np.column_stack([np.zeros_like(t), vel, np.zeros_like(t), 2 * vel])
    got = ctrl.sta_metrics(t, x, gamma)["discretisations"]
    want = replay_channels(t, x[:, :2], x[:, 2:], ["x", "z"], ctrl.sta_gains(),
                           np.array([[0.0, vel[0]], [0.0, 2 * vel[0]]]))  # fmt: skip
    assert set(VARIANTS) <= set(got) and got == want
    assert got["implicit_sign"]["z"]["rms_error"] > 0
    # a non-uniform output grid has no sample period: no replay
    t2 = t.copy()
    t2[7] += 1e-4
    assert ctrl.sta_metrics(t2, x, gamma)["discretisations"] is None
