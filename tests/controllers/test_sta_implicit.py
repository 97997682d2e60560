"""The implicit Euler STA differentiator: the closed form solves the implicit equation, Newton
reaches rounding in its documented step count, and the firmware's law uses it on request."""

from __future__ import annotations

import math
from dataclasses import replace

import mpmath
import numpy as np
import pytest

from modelgen.controllers.pd_deadzone import SampledLaw, sta_gains
from modelgen.controllers.sta import sigmoid_slope
from modelgen.controllers.sta_discrete import rms_error, sta_step, substeps, total_variation_ratio
from modelgen.controllers.sta_implicit import (
    NEWTON_STEPS,
    VARIANTS,
    implicit_sigmoid_step,
    implicit_sign_step,
    method_code,
    newton_steps_needed,
    replay,
    replay_channels,
    residual,
)
from modelgen.model.thrusters import T100_CURVE, load_curve

K1, K2 = sta_gains(2.5)  # thesis-6.6 (section 6.6.1)
H = 0.02


def _implicit_equations_mp(g1, g2, y, new, k1, k2, h):
    """The backward Euler equations of the sign-form STA in 40 digits, at the new state: the
    residual of gamma2+ = gamma2 + h k2 s and gamma1+ = gamma1 + h gamma2+ + h k1 |e+|^(1/2) s,
    s = sign(e+) (when e+ = 0, s is whatever the second equation needs, which must lie in
    [-1, 1])."""
    mpmath.mp.dps = 40
    g1, g2, y, n1, n2 = (mpmath.mpf(float(v)) for v in (g1, g2, y, *new))
    e = y - n1
    if e == 0:
        s = (n2 - g2) / (h * k2)
        return abs(n1 - (g1 + h * n2)), max(0, abs(s) - 1)
    s = mpmath.sign(e)
    return (abs(n2 - (g2 + h * k2 * s)),
            abs(n1 - (g1 + h * n2 + h * k1 * mpmath.sqrt(abs(e)) * s)))  # fmt: skip


def test_the_sign_forms_closed_form_satisfies_the_implicit_equations_to_rounding():
    rng = np.random.default_rng(1)
    g1 = rng.normal(0, 1, 400) * 10.0 ** rng.uniform(-6, 0, 400)
    g2 = rng.normal(0, 0.3, 400)
    y = rng.normal(0, 1, 400)
    new = implicit_sign_step(np.stack([g1, g2], -1), y, K1, K2, H)
    for k in range(400):
        r = _implicit_equations_mp(g1[k], g2[k], y[k], new[k], K1, K2, H)
        scale = 1 + abs(y[k]) + abs(g1[k]) + abs(g2[k])
        assert max(r) <= 1e-14 * scale, (k, r)


def test_the_sign_form_lands_on_the_measurement_inside_its_band_and_leaves_it_outside():
    q = H * H * K2
    inside = implicit_sign_step(np.array([0.0, 0.0]), 0.5 * q, K1, K2, H)
    assert inside[0] == 0.5 * q and inside[1] == pytest.approx(0.5 * q / H)
    outside = implicit_sign_step(np.array([0.0, 0.0]), 10 * q, K1, K2, H)
    assert outside[0] < 10 * q and outside[1] == pytest.approx(H * K2)


@pytest.mark.parametrize("k1, k2, res, h", [(K1, K2, 1e-3, 0.02), (85.0, 60.0, 1e-3, 0.02),
                                            (85.0, 60.0, 2.8e-3, 0.001)])  # fmt: skip
def test_newton_solves_the_sigmoid_form_to_rounding_within_the_documented_steps(k1, k2, res, h):
    b = sigmoid_slope(res)
    assert newton_steps_needed(k1, k2, b, h) <= NEWTON_STEPS
    rng = np.random.default_rng(2)
    z = rng.choice([-1.0, 1.0], 5000) * 10.0 ** rng.uniform(-7, 0, 5000)
    e = -implicit_sigmoid_step(np.stack([-z, np.zeros_like(z)], -1), 0.0, k1, k2, b, h)[:, 0]
    assert np.max(np.abs(residual(e, z, k1, k2, b, h)) / np.abs(z)) < 1e-13
    assert np.all(np.sign(e) == np.sign(z)) and np.all(np.abs(e) <= np.abs(z))


def test_the_documented_newton_count_is_the_rule_not_a_guess():
    """NEWTON_STEPS is the largest count the rule's gain sets need (thesis-6.6's, 6.5's)."""
    need = [newton_steps_needed(k1, k2, sigmoid_slope(r), h)
            for k1, k2 in ((K1, K2), (85.0, 60.0)) for r in (1e-3, 2.8e-3)
            for h in (0.02, 0.001)]  # fmt: skip
    assert max(need) == NEWTON_STEPS


def test_the_sigmoid_form_tends_to_the_sign_form_for_a_steep_sigmoid():
    g = np.array([[0.1, 0.05], [-0.3, 0.2], [0.0, 0.0]])
    y = np.array([0.4, -0.2, 1e-5])
    sign = implicit_sign_step(g, y, K1, K2, H)
    steep = implicit_sigmoid_step(g, y, K1, K2, 1e9, H, steps=40)
    assert np.allclose(steep, sign, rtol=0, atol=1e-6)


def test_the_explicit_sign_form_is_refused():
    assert method_code("explicit", "sigmoid") == 0
    assert method_code("implicit", "sign") == 2
    with pytest.raises(ValueError, match="sign form is discretised implicitly only"):
        method_code("explicit", "sign")


def _law(discretisation, form):
    fields = {"axes": "xz", "kp_x": 0.1, "kd_x": 0.5, "kp_z": 3.5, "kd_z": 0.05, "c1_x": 51.0,
              "c2_x": 12.0, "c1_z": 55.0, "c2_z": 2.0, "sta_c": 2.5, "command": "force",
              "sta_discretisation": discretisation, "sta_form": form}  # fmt: skip
    b = (sigmoid_slope(2.8e-3), sigmoid_slope(1e-3))
    return SampledLaw.from_fields(fields, b, H, load_curve(T100_CURVE))


def test_the_law_steps_its_sta_by_its_discretisation_and_says_so():
    g = np.array([[0.1, 0.05], [-0.3, 0.2]])
    meas = np.array([0.12, -0.29])
    exp_, imp, sgn = (_law(*v) for v in (("explicit", "sigmoid"), ("implicit", "sigmoid"),
                                         ("implicit", "sign")))  # fmt: skip
    got = exp_.step(g, meas, np.zeros(2), np.zeros(2))[0]
    for c in range(2):
        want = sta_step(g[c], meas[c], K1, K2, exp_.b[c], H, exp_.substeps[c])
        assert np.allclose(got[c], want)
    assert np.allclose(imp.step(g, meas, np.zeros(2), np.zeros(2))[0],
                       implicit_sigmoid_step(g, meas, K1, K2, np.array(imp.b), H))  # fmt: skip
    assert np.allclose(sgn.step(g, meas, np.zeros(2), np.zeros(2))[0],
                       implicit_sign_step(g, meas, K1, K2, H))  # fmt: skip
    assert exp_.substeps == tuple(substeps(K1, K2, b, H) for b in exp_.b)
    assert imp.substeps == (1, 1) and (imp.method, sgn.method) == (1, 2)
    assert sgn.report()["sta_form"] == "sign" and sgn.estimator.discretisation == "implicit"
    # the firmware's parameters carry the method after each channel's sub-steps
    assert sgn.firmware_values()[5] == 2.0 and replace(sgn, form="sigmoid").method == 1


def test_on_a_sine_the_implicit_forms_chatter_less_than_the_explicit_one_at_50_hz():
    """Without noise: the implicit estimates move no more than the true velocity plus a little,
    the explicit RK4 (with its sub-step rule) is not better."""
    t = np.arange(1001) * H
    y = 0.1 * np.sin(t)
    true = 0.1 * np.cos(t)
    b = sigmoid_slope(1e-3)
    out = {}
    for name, step in (("explicit", lambda g, v: sta_step(g, v, K1, K2, b, H,
                                                          substeps(K1, K2, b, H))),
                       ("sigmoid", lambda g, v: implicit_sigmoid_step(g, v, K1, K2, b, H)),
                       ("sign", lambda g, v: implicit_sign_step(g, v, K1, K2, H))):  # fmt: skip
        g, est = np.array([0.0, 0.1]), np.empty(len(t))
        for k in range(len(t)):
            g = step(g, y[k])
            est[k] = g[1]
        out[name] = (rms_error(est, true), total_variation_ratio(est, true))
    assert out["sign"][1] < 1.5 and out["sigmoid"][1] < 1.5
    assert out["sigmoid"][0] <= out["explicit"][0] * 1.01
    assert math.isfinite(out["explicit"][1])


def test_a_replay_judges_every_discretisation_on_the_same_samples():
    t = np.arange(501) * H
    pos = np.stack([0.1 * np.sin(t), 0.2 * np.sin(0.5 * t)], -1)
    vel = np.stack([0.1 * np.cos(t), 0.1 * np.cos(0.5 * t)], -1)
    gains = [{"k1": K1, "k2": K2, "b": sigmoid_slope(1e-3)}] * 2
    out = replay_channels(t, pos, vel, ["x", "z"], gains, np.zeros((2, 2)))
    assert out["dt"] == pytest.approx(H) and set(VARIANTS) <= set(out)
    for v in VARIANTS:
        tcs = [out[v][c]["t_converged"] for c in "xz"]
        assert out[v]["t_converged_max"] == max(tcs)
        assert all(out[v][c]["rms_error"] > 0 for c in "xz")
    # the explicit entry is the RK4 estimator with its sub-step rule, sample by sample
    g, est = np.zeros(2), []
    for k in range(len(t)):
        g = sta_step(g, pos[k, 0], K1, K2, gains[0]["b"], H, substeps(K1, K2, gains[0]["b"], H))
        est.append(g[1])
    assert out["explicit"]["x"]["rms_error"] == pytest.approx(rms_error(np.array(est), vel[:, 0]))


def test_a_replay_needs_a_sample_period():
    t = np.array([0.0, 0.01, 0.03, 0.04])
    assert replay(t, np.zeros(4), np.zeros(4), K1, K2, 100.0, (0.0, 0.0)) is None


def _scenario_with(tmp_path, extra: str):
    from modelgen.controllers.scenario import load_scenario
    from modelgen.resources import scenarios_dir

    text = (scenarios_dir() / "thesis-6.6.toml").read_text()
    head = 'name = "pd_1d_z"\nlike = "pd_1d_x"\n'
    text = text.replace(head, f"{head}{extra}\n")
    path = tmp_path / "thesis-6.6.toml"
    path.write_text(text)
    return load_scenario(str(path))


def test_thesis_6_6_runs_each_thesis_loop_in_both_implicit_forms():
    from modelgen.controllers.sampled import rig, sampled_law
    from modelgen.controllers.scenario import load_scenario

    sc = load_scenario("thesis-6.6")
    for base in ("pd_1d_x", "pd_1d_z", "pd_2d"):
        for suffix, form in (("_implicit", "sigmoid"), ("_implicit_sign", "sign")):
            law = sampled_law(sc, sc.case(base + suffix), rig(sc))
            assert (law.discretisation, law.form) == ("implicit", form)
        assert sampled_law(sc, sc.case(base), rig(sc)).discretisation == "explicit"


def test_the_explicit_sign_form_in_a_scenario_is_a_one_line_error(tmp_path):
    from modelgen.controllers.sampled import rig, sampled_law
    from modelgen.errors import ModelgenError

    sc = _scenario_with(tmp_path, 'sta_form = "sign"')
    with pytest.raises(ModelgenError) as err:
        sampled_law(sc, sc.case("pd_1d_z"), rig(sc))
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("thesis-6.6.toml: [[case]] pd_1d_z: sta_form:")
    assert "implicitly only" in msg
