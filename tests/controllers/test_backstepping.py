"""Appendix D's backstepping kind: derived from the model, exact V1', the singular set, errata."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from modelgen.controllers.backstepping import MONITOR_FUNCTION, Backstepping, decompose
from modelgen.controllers.base import DesignContext
from modelgen.controllers.sta import (
    SIGMOID_LEVEL,
    levant_gains,
    sigmoid,
    sigmoid_slope,
    sta_rhs,
)
from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model
from modelgen.model.params import load_parameter_set

GAINS = {"kp_xy": 15.0, "kd_xy": 16.0, "k_v1": 1000.0, "kp_z": 20.0, "kd_z": 16.0}


@pytest.fixture(scope="module")
def model():
    return get_model("auv_earth_4dof")


@pytest.fixture(scope="module")
def values():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return dict(load_parameter_set("thesis-appD").values)


@pytest.fixture(scope="module")
def parts(model, values):
    return decompose(model, values)


@pytest.fixture(scope="module")
def true_velocity(model, values):
    ctx = DesignContext(model=model, parameter_values=values)
    fields = {"velocities": "true", **GAINS, "regularisation": 0.0}
    return Backstepping.from_case("bs", fields, ctx, design=False)


def _sequential(fn):
    """A numpy function of the inputs that evaluates the intermediates in order."""
    args = [s for a in fn.inputs for s in a.matrix]
    steps, known = [], list(args)
    for sym, e in fn.intermediates:
        steps.append(sp.lambdify(known, e, modules="numpy"))
        known.append(sym)
    out = sp.lambdify(known, list(fn.outputs[0].matrix), modules="numpy")

    def call(*inputs):
        vals = [float(v) for a in inputs for v in np.atleast_1d(a)]
        for step in steps:
            vals.append(float(step(*vals)))
        return np.array(out(*vals), dtype=float)

    return call


def _numeric(ctrl, model, values):
    """control and monitor as numpy functions of (x, r, rd, rdd, rddd, k, p)."""
    out = {
        fn.name: _sequential(fn)
        for fn in ctrl.functions()
        if fn.name in ("control", MONITOR_FUNCTION)
    }
    p = np.array([values[s.name] for s in model.parameters])
    return out, p


def test_the_pieces_of_eq_8_56_rebuild_the_models_accelerations(model, parts):
    x, y, z, psi = parts.pos
    xd, yd, zd, psid = parts.vel
    X = parts.inputs["X"]
    zero_d = {d: 0 for d in model.disturbances}
    rhs = dict(zip(model.states, model.rhs, strict=True))
    for k, v in enumerate((xd, yd)):
        rebuilt = parts.f[k] + parts.G[k, 0] * psid + parts.G[k, 1] * X
        assert sp.simplify(rebuilt - rhs[v].subs(zero_d)) == 0
    assert sp.simplify(parts.f[3] + parts.g4N * parts.inputs["N"] - rhs[psid].subs(zero_d)) == 0


def test_erratum_e17_g_is_singular_whenever_the_surge_velocity_vanishes(model, parts):
    """The thesis: G 'cannot be inverted only in the case when both velocities x', y' are
    simultaneously zero'. Derived: det G ~ (X_udot - Y_vdot)(x' cos psi + y' sin psi)."""
    x, y, z, psi = parts.pos
    xd, yd, _, _ = parts.vel
    S = model.symbols_by_name
    det = parts.det_G
    expected = -(S["X_udot"] - S["Y_vdot"]) * (xd * sp.cos(psi) + yd * sp.sin(psi))
    expected /= (S["m"] - S["X_udot"]) * (S["m"] - S["Y_vdot"])
    assert sp.simplify(det - expected) == 0
    # a vehicle moving sideways (sway 1 m/s, surge 0) is singular although x', y' != 0
    assert det.subs({psi: 0, xd: 0, yd: 1}) == 0
    # the printed initial state: heading pi/2, the circular reference moving along +x
    assert sp.simplify(det.subs({psi: sp.pi / 2, xd: 5, yd: 0})) == 0


def test_an_equal_added_mass_in_surge_and_sway_makes_g_singular_everywhere(model, values):
    with pytest.raises(ModelgenError, match=r"^model auv_earth_4dof: .*det G = 0"):
        decompose(model, {**values, "Y_vdot": values["X_udot"]})


def test_a_model_without_a_yaw_state_is_refused_in_one_line():
    with pytest.raises(ModelgenError, match=r"needs a yaw state 'psi'$"):
        decompose(get_model("auv_body_3dof"))


def test_a_yaw_input_through_a_state_dependent_gain_is_refused(model, parts):
    G = sp.Matrix(model.G)
    row = list(model.states).index(parts.vel[3])
    col = list(model.inputs).index(parts.inputs["N"])
    G[row, col] = G[row, col] * parts.vel[3]
    with pytest.raises(ModelgenError, match=r"input N entering through a constant gain"):
        decompose(model.replace(G=sp.ImmutableMatrix(G)))


def _moving_state():
    return np.array([1.0, 2.0, 0.3, 0.4, 2.0, 1.5, 0.2, 0.1])


def _reference(t):
    w = 0.1
    r = np.array([50 * np.sin(w * t), 50 * np.cos(w * t), 2.5])
    rd = np.array([5 * np.cos(w * t), -5 * np.sin(w * t), 0.0])
    rdd = np.array([-0.5 * np.sin(w * t), -0.5 * np.cos(w * t), 0.0])
    rddd = np.array([-0.05 * np.cos(w * t), 0.05 * np.sin(w * t), 0.0])
    return r, rd, rdd, rddd


def test_erratum_e18_e20_the_xy_and_z_errors_obey_the_designed_linear_dynamics(
    model, values, true_velocity
):
    """Exact inverse (eps = 0), no disturbance: e'' = -K_p e - K_d e' per axis: e_y with e_y'
    (E20: the text after eq. 8.58 prints e_x' in the e_y equation), and e_z with e_z' (E18)."""
    fns, p = _numeric(true_velocity, model, values)
    rhs = sp.lambdify(
        [list(model.states), list(model.inputs), list(model.parameters)],
        list(model.rhs.subs({d: 0 for d in model.disturbances})),
        "numpy",
    )
    x = _moving_state()
    r, rd, rdd, rddd = _reference(3.0)
    k = np.array([15.0, 16.0, 1000.0, 20.0, 16.0, 0.0])
    x[7] = fns[MONITOR_FUNCTION](x, r, rd, rdd, rddd, k, p)[0]  # psi' = V1 (e_V1 = 0)
    u = np.array(fns["control"](x, r, rd, rdd, rddd, k, p), dtype=float)
    acc = np.array(rhs(x, u, p), dtype=float)[4:7]
    e, ed = x[:3] - r, x[4:7] - rd
    kp = np.array([15.0, 15.0, 20.0])
    kd = np.array([16.0, 16.0, 16.0])
    np.testing.assert_allclose(acc - rdd, -kp * e - kd * ed, rtol=1e-9, atol=1e-9)


def test_v1_dot_matches_a_finite_difference_derivative_along_a_simulated_run(
    model, values, true_velocity
):
    """V1' (exact, through the model and the reference's third derivative) against a central
    difference of V1 along a closed-loop trajectory without disturbance."""
    fns, p = _numeric(true_velocity, model, values)
    rhs = sp.lambdify(
        [list(model.states), list(model.inputs), list(model.parameters)],
        list(model.rhs.subs({d: 0 for d in model.disturbances})),
        "numpy",
    )
    k = np.array([15.0, 16.0, 1000.0, 20.0, 16.0, 0.01])

    def f(t, x):
        u = np.array(fns["control"](x, *_reference(t), k, p), dtype=float)
        return np.array(rhs(x, u, p), dtype=float)

    # start near the reference, moving along the heading (away from the singular set)
    x0 = np.array([0.5, 50.5, 2.0, 0.0, 5.0, 0.0, 0.0, 0.0])
    sol = solve_ivp(f, (0, 0.25), x0, method="LSODA", rtol=1e-11, atol=1e-12, dense_output=True)
    assert sol.success
    h = 1e-5
    worst = 0.0
    for t in np.linspace(0.03, 0.22, 6):
        v1 = [fns[MONITOR_FUNCTION](sol.sol(s), *_reference(s), k, p)[0] for s in (t - h, t + h)]
        fd = (v1[1] - v1[0]) / (2 * h)
        exact = fns[MONITOR_FUNCTION](sol.sol(t), *_reference(t), k, p)[1]
        worst = max(worst, abs(fd - exact) / max(1.0, abs(exact)))
    assert worst < 1e-4


def test_the_sta_variant_reads_no_plant_velocity(model, values):
    ctx = DesignContext(model=model, parameter_values=values)
    ctrl = Backstepping.from_case("bs", {"velocities": "sta", **GAINS}, ctx, design=False)
    S = model.symbols_by_name
    fns = {f.name: f for f in ctrl.functions()}
    used = set()
    for fn in (fns["control"], fns["rhs_sta"]):
        for e in fn.outputs[0].matrix:
            used |= e.free_symbols
        for _, e in fn.intermediates:
            used |= e.free_symbols
    assert not used & {S["xdot"], S["ydot"], S["zdot"]}
    assert S["psidot"] in used  # measured by the gyroscope


def test_the_sigmoid_is_the_printed_one_and_reaches_its_level_at_the_resolution():
    e, b = sp.symbols("e b", real=True)
    printed = 2 / (1 + sp.exp(-b * e)) - 1
    for ev, bv in ((0.3, 2.0), (-1.2, 0.7), (0.0, 5.0)):
        assert float(sigmoid(e, b).subs({e: ev, b: bv})) == pytest.approx(
            float(printed.subs({e: ev, b: bv})), abs=1e-15
        )
    bv = sigmoid_slope(1e-3)
    assert float(printed.subs({e: 1e-3, b: bv})) == pytest.approx(SIGMOID_LEVEL, abs=1e-12)


def test_the_sta_channel_differentiates_a_sine():
    """Levant's gains for |y''| <= 1 and b for a 1e-4 resolution: after 3 s, gamma2 follows
    cos t to within a few percent."""
    y_, g1, g2, k1, k2, b = sp.symbols("y g1 g2 k1 k2 b", real=True)
    f = sp.lambdify([y_, g1, g2, k1, k2, b], list(sta_rhs(y_, g1, g2, k1, k2, b)), "numpy")
    K1, K2 = levant_gains(1.0)
    B = sigmoid_slope(1e-4)
    sol = solve_ivp(
        lambda t, g: f(math.sin(t), g[0], g[1], K1, K2, B),
        (0, 6),
        [0.5, 0.0],
        method="LSODA",
        rtol=1e-8,
        atol=1e-10,
        dense_output=True,
    )
    ts = np.linspace(3, 6, 31)
    err = np.abs(sol.sol(ts)[1] - np.cos(ts))
    assert sol.success and err.max() < 0.05


def test_the_sta_rule_takes_l_from_the_acceleration_the_design_demands_at_t0(model, values):
    from modelgen.controllers.scenario import load_scenario

    sc = load_scenario("thesis-appD")
    ctx = sc.design_context()
    ctrl = Backstepping.from_case("sta", sc.case("backstepping_sta").fields, ctx)
    gains = ctrl.sta_gains()
    # y: e_y(0) = 1.2 - 50, e_y'(0) = 0 - 0, y_d''(0) = -0.5
    assert gains[1]["L"] == pytest.approx(abs(-0.5 - 15.0 * (1.2 - 50.0)))
    assert gains[1]["k1"] == pytest.approx(1.5 * math.sqrt(gains[1]["L"]))


def test_erratum_e19_psi0_is_read_as_pi_over_2():
    from modelgen.controllers.scenario import load_scenario

    sc = load_scenario("thesis-appD")
    assert sc.x0[3] == pytest.approx(math.pi / 2)


def test_finding_the_sta_closed_loop_diverges_from_the_printed_estimator_states(tmp_path):
    """thesis-appD's STA case is not simulated by the verifier: this is why. From x_p(0) = 2,
    y_p(0) = 3, z_p(0) = 4 (gamma2(0) = 0) the closed loop is non-finite within 1 ms at RK4
    dt = 1e-5, while the true-velocity case runs (its first 20 ms are in the scenario)."""
    from modelgen.controllers.scenario import load_scenario
    from modelgen.resources import scenarios_dir
    from modelgen.verify import closed_loop as cl
    from modelgen.verify.simulate import integrate_rk4

    text = (scenarios_dir() / "thesis-appD.toml").read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith("not_simulated")]
    (tmp_path / "thesis-appD.toml").write_text("\n".join(lines) + "\n")
    setup = cl.build_setup(load_scenario(tmp_path / "thesis-appD.toml"))
    runs = {}
    for case in setup.cases:
        loop = cl.ReferenceLoop(cl.case_loop(setup, case), cl.loop_parameters(setup, case))
        runs[case.name] = integrate_rk4(loop.rhs, cl.loop_initial_state(setup, case), 1e-3, 1e-5)
    assert runs["backstepping_true_velocity"].status == "ok"
    sta = runs["backstepping_sta_as_printed"]
    assert sta.status == "integration_failed" and sta.t_event <= 1e-3


def test_finding_the_start_from_rest_demands_a_huge_yaw_torque(model, values):
    """At the printed start (at rest, on the singular set of G) the damped inverse keeps V1
    finite (0) but V1' and hence N are enormous (docs/verification.md, appendix D)."""
    ctx = DesignContext(model=model, parameter_values=values)
    ctrl = Backstepping.from_case("bs", {"velocities": "true", **GAINS}, ctx, design=False)
    fns, p = _numeric(ctrl, model, values)
    x0 = np.array([1.5, 1.2, 0.0, math.pi / 2, 0.0, 0.0, 0.0, 0.0])
    k = np.array([15.0, 16.0, 1000.0, 20.0, 16.0, 0.01])
    u = fns["control"](x0, *_reference(0.0), k, p)
    v1, v1dot, _, det = fns[MONITOR_FUNCTION](x0, *_reference(0.0), k, p)
    assert det == pytest.approx(0.0, abs=1e-15) and v1 == pytest.approx(0.0, abs=1e-12)
    assert abs(v1dot) > 1e7 and abs(u[2]) > 1e7


LATERAL = """
[scenario]
name = "lateral-bs"
description = "backstepping on a model without yaw"
model = "auv_lateral_2dof"
params = "thesis-5.7"
horizon = 1.0
[plant]
x0 = [0.0, 0.0, 0.0, 0.0]
[reference]
states = ["x", "z"]
x = ["sin(t)", 1.0]
[[case]]
name = "bs"
kind = "backstepping"
kp_xy = 1.0
kd_xy = 1.0
k_v1 = 1.0
kp_z = 1.0
kd_z = 1.0
"""


def test_a_scenario_putting_the_kind_on_a_model_without_yaw_is_one_line(tmp_path):
    from click.testing import CliRunner

    from modelgen.cli import main

    path = tmp_path / "lateral-bs.toml"
    path.write_text(LATERAL)
    result = CliRunner().invoke(main, ["verify", "--scenario", str(path), "--scenarios-only"])
    assert result.exit_code == 1
    lines = [ln for ln in result.stderr.splitlines() if not ln.startswith("modelgen: warning")]
    assert len(lines) == 1 and "needs a yaw state 'psi'" in lines[0], lines
    assert "Traceback" not in result.output


def _sta_channel():
    y_, g1, g2, k1, k2, b = sp.symbols("y g1 g2 k1 k2 b", real=True)
    return sp.lambdify([y_, g1, g2, k1, k2, b], list(sta_rhs(y_, g1, g2, k1, k2, b)), "math")


def test_finding_the_sta_alone_converges_from_the_printed_offsets_after_a_large_peak():
    """Why the printed STA start breaks the loop (docs/verification.md, appendix D): the
    differentiator itself is sound. Each channel, with the scenario's gains (Levant's rule on
    the design's L, b from 1 mm), measuring the plant at rest from the printed x_p(0), y_p(0),
    z_p(0): its velocity estimate converges to 0 within 0.5 s, but on the way it peaks at
    tens of m/s (y: gamma1(0) - y(0) = 1.8 m), far longer than the 1 ms the closed loop
    survives."""
    from modelgen.controllers.scenario import load_scenario

    sc = load_scenario("thesis-appD")
    ctrl = Backstepping.from_case("sta", sc.case("backstepping_sta_as_printed").fields,
                                  sc.design_context())
    f = _sta_channel()
    ts = np.linspace(0.0, 1.0, 4001)
    for i, gain in enumerate(ctrl.sta_gains()):
        y0, g0 = sc.x0[i], sc.case("backstepping_sta_as_printed").fields["sta_x0"][i]
        sol = solve_ivp(
            lambda t, g, y0=y0, c=gain: f(y0, g[0], g[1], c["k1"], c["k2"], c["b"]),
            (0, 1.0), [g0, 0.0], method="LSODA", rtol=1e-9, atol=1e-11, dense_output=True,
            max_step=1e-3,
        )  # fmt: skip
        err = np.abs(sol.sol(ts)[1])  # the true velocity is 0
        assert sol.success and err[ts >= 0.5].max() < 0.05, "xyz"[i]
        assert err.max() > 2.0 * abs(g0 - y0), "xyz"[i]  # peaks above 2 |offset| m/s
        if i == 1:
            assert err.max() > 20.0 and ts[err.argmax()] > 1e-3


def test_finding_the_sta_closed_loop_runs_when_the_estimator_starts_at_the_first_measurement(
    tmp_path,
):
    """The documented start-up rule (gamma1(0) = the measured position, gamma2(0) = 0): the
    same STA closed loop that is non-finite within 1 ms from the printed x_p(0) runs, and its
    estimates follow the true velocities (within 2 % of the speed after 50 ms)."""
    from modelgen.controllers.scenario import load_scenario
    from modelgen.verify import closed_loop as cl
    from modelgen.verify.simulate import integrate_rk4

    setup = cl.build_setup(load_scenario("thesis-appD"), only=["backstepping_sta"])
    case = setup.cases[0]
    assert list(case.init["sta"][::2]) == list(setup.x0[:3])
    loop = cl.ReferenceLoop(cl.case_loop(setup, case), cl.loop_parameters(setup, case))
    run = integrate_rk4(loop.rhs, cl.loop_initial_state(setup, case), 5e-2, 1e-5)
    assert run.status == "ok"
    z = run.z[-1]
    o = loop.loop.layout.block("sta").offset
    v, vhat = z[4:7], z[o : o + 6][1::2]
    assert np.linalg.norm(vhat - v) < 0.02 * np.linalg.norm(v)


def test_finding_e41_the_closed_loop_reaches_the_singular_set_it_calls_unreachable():
    """Appendix D: a singular G 'only occurs when the AUV stops completely which is not a
    reachable situation'. From the printed start (corrected parameters, true velocities), the
    accurately integrated loop first leaves the singular set, then is back near it within
    0.5 s: |det G| falls below 1e-4 of its peak, with the vehicle moving at > 10 m/s."""
    from modelgen.controllers.scenario import load_scenario
    from modelgen.verify import closed_loop as cl

    setup = cl.build_setup(load_scenario("thesis-appD-corrected"))
    case = setup.cases[0]
    loop = cl.ReferenceLoop(cl.case_loop(setup, case), cl.loop_parameters(setup, case))
    z0 = cl.loop_initial_state(setup, case)
    sol = solve_ivp(loop.rhs, (0, 0.5), z0, method="Radau", rtol=1e-6, atol=1e-9,
                    dense_output=True)  # fmt: skip
    assert sol.success
    dets, speeds = [], []
    for t in np.linspace(0.0, 0.5, 101):
        z = sol.sol(t)
        dets.append(abs(loop.outputs_at(t, z)[MONITOR_FUNCTION][3]))
        speeds.append(float(np.hypot(z[4], z[5])))
    assert max(dets) > 0.5  # away from it first (|det G| ~ 0.73 near t = 0.2 s)
    assert dets[-1] < 1e-4 * max(dets) and speeds[-1] > 10.0


SINGULAR = """
[scenario]
name = "singular-bs"
description = "backstepping with X_udot = Y_vdot: G singular for every state"
model = "auv_earth_4dof"
params = { base = "thesis-appD", Y_vdot = 0.5 }
horizon = 1.0
[plant]
x0 = [1.5, 1.2, 0.0, 1.5707963267948966, 0.0, 0.0, 0.0, 0.0]
[reference]
states = ["x", "y", "z"]
x = ["50*sin(0.1*t)", "50*cos(0.1*t)", 2.5]
[[case]]
name = "bs"
kind = "backstepping"
kp_xy = 1.0
kd_xy = 1.0
k_v1 = 1.0
kp_z = 1.0
kd_z = 1.0
"""


def test_a_scenario_whose_parameters_make_g_singular_everywhere_is_one_line(tmp_path):
    from click.testing import CliRunner

    from modelgen.cli import main

    path = tmp_path / "singular-bs.toml"
    path.write_text(SINGULAR)
    result = CliRunner().invoke(main, ["verify", "--scenario", str(path), "--scenarios-only"])
    assert result.exit_code == 1
    lines = [ln for ln in result.stderr.splitlines() if not ln.startswith("modelgen: warning")]
    assert len(lines) == 1 and "not singular everywhere (det G = 0)" in lines[0], lines
    assert "singular-bs.toml" in lines[0] and "Traceback" not in result.output


def test_the_report_draws_figures_8_1_to_8_5_from_the_kinds_description(model, values, tmp_path):
    """figures(samples) describes figs. 8.1 (STA case only), 8.2/8.5, 8.3 and 8.4 as data; the
    verifier's report draws one PNG per figure and case."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from modelgen.verify.report import _kind_figures, kind_figures

    ctx = DesignContext(model=model, parameter_values=values)
    cases = {
        v: Backstepping.from_case(f"bs_{v}", {"velocities": v, **GAINS}, ctx, design=False)
        for v in ("true", "sta")
    }
    t = np.linspace(0.0, 1.0, 11)
    x = np.tile(np.arange(8.0), (11, 1)) * t[:, None]
    sig = {"t": t, "x": x, "xr": x + 1.0, "u": np.ones((11, 3)),
           "blocks": {"sta": np.zeros((11, 6))}, "monitor": {MONITOR_FUNCTION: np.ones((11, 4))}}
    figs = {v: c.figures(sig) for v, c in cases.items()}
    assert [f["file"] for f in figs["sta"]] == ["sta", "path", "errors", "controls"]
    assert [f["file"] for f in figs["true"]] == ["path", "errors", "controls"]
    errors = figs["true"][1]["panels"]
    np.testing.assert_allclose(errors[1]["series"][0][2], -1.0)  # e_y = y - y_d
    path = figs["true"][0]["panels"][0]["series"]
    np.testing.assert_allclose(path[1][1], x[:, 0])  # the vehicle's x against ...
    np.testing.assert_allclose(path[1][2], x[:, 1])  # ... its y

    from types import SimpleNamespace

    setup = SimpleNamespace(
        cases=[SimpleNamespace(name=c.name, controller=c) for c in cases.values()]
    )
    signals = {c.name: sig for c in cases.values()}
    paths = _kind_figures("appD", kind_figures(setup, signals), tmp_path, plt)
    assert len(paths) == 7 and all((tmp_path / p).stat().st_size > 0 for p in paths)
