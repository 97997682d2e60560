"""The sampled-data experiment loop of thesis-6.6: instruments, delay, determinism, the JSON
contract and an independent continuous-time check of the loop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from modelgen.controllers.scenario import load_scenario
from modelgen.model.instruments import LinkDelay
from modelgen.verify import experiment as ex
from modelgen.verify.phases.experiment import run_scenario


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    """thesis-6.6 cut to 6 s (the loop is the same; the claims are not the point here)."""
    from modelgen.resources import scenarios_dir

    text = (scenarios_dir() / "thesis-6.6.toml").read_text()
    path = tmp_path_factory.mktemp("sc") / "thesis-6.6.toml"
    path.write_text(text.replace("horizon = 60.0", "horizon = 6.0"))
    return load_scenario(path)


def _law(sc, case: str, rig=None):
    return ex.case_law(sc, sc.case(case), rig or ex.rig(sc))


def test_camera_is_held_between_frames_and_depth_read_every_sample(short):
    rig = dataclasses.replace(ex.rig(short), delay=LinkDelay(0))
    run = ex.simulate(short, rig, _law(short, "pd_2d"), short.x0)
    changes_x = np.count_nonzero(np.diff(run.meas[:, 0]))
    assert changes_x <= 6 * 30  # at most one new x per camera frame (30 frames/s)
    assert np.count_nonzero(np.diff(run.meas[:, 1])) > 6 * 30  # depth: every 20 ms sample
    q = rig.depth.quantum
    assert np.allclose(run.meas[:, 1] / q, np.round(run.meas[:, 1] / q))


def test_link_delay_shifts_what_the_controller_sees(short):
    base = ex.rig(short)
    law = _law(short, "pd_1d_z")
    a = ex.simulate(short, dataclasses.replace(base, delay=LinkDelay(0)), law, short.x0)
    b = ex.simulate(short, dataclasses.replace(base, delay=LinkDelay(3)), law, short.x0)
    # the same seed and, until the delayed command acts, the same trajectory: the delayed
    # controller reads at k what the undelayed one read at k - 3
    assert np.array_equal(b.meas[3:10, 1], a.meas[0:7, 1])


def test_runs_are_reproducible_from_the_seed(short):
    rig, law = ex.rig(short), _law(short, "pd_2d")
    a, b = (ex.simulate(short, rig, law, short.x0) for _ in range(2))
    assert np.array_equal(a.pulses, b.pulses) and np.array_equal(a.x, b.x)
    c = ex.simulate(short, dataclasses.replace(rig, seed=rig.seed + 1), law, short.x0)
    assert not np.array_equal(a.meas, c.meas)
    assert np.array_equal(ex.simulate(short, rig, law, short.x0, seed=rig.seed + 1).meas, c.meas)


def test_ideal_rig_follows_the_continuous_pd_closed_loop(short):
    """No noise, fine quantum, no delay, a linear thruster without dead zone: the sampled loop
    must approach the continuous plant + PD (true velocities), integrated by solve_ivp."""
    from scipy.integrate import solve_ivp

    from modelgen.controllers.pd_deadzone import SampledLaw
    from modelgen.model.instruments import Instrument
    from modelgen.model.thrusters import ThrusterCurve

    lin = ThrusterCurve((1000.0, 1500.0, 2000.0), (-2.0, 0.0, 2.0))  # 4 mN per us
    fine = Instrument("ideal", 500.0, 1e-5, 0.0)
    rig = dataclasses.replace(ex.rig(short), dt=2e-3, delay=LinkDelay(0), camera=fine,
                              depth=fine, curve=lin)  # fmt: skip
    fields = {**short.case("pd_2d").fields, "c1_x": 0.0, "c2_x": 0.0, "c1_z": 0.0, "c2_z": 0.0}
    run = ex.simulate(short, rig, SampledLaw.from_fields(fields, rig.b, rig.dt, lin), short.x0)
    mx, mz = 3.78, 3.98  # m - X_udot, m - Z_wdot of section 5.7 (E2)

    def ref(t):
        s = lambda a, t0, k=1.0: 1 / (1 + np.exp(-k * (t - t0)))  # noqa: E731
        r = np.array([1.2 * (s(0, 20, 0.15) - 1), 0.4 * (s(0, 10) - 1) - 0.4 * (s(0, 30) - 1)])
        ds = lambda t0, k=1.0: k * s(0, t0, k) * (1 - s(0, t0, k))  # noqa: E731
        return r, np.array([1.2 * ds(20, 0.15), 0.4 * ds(10) - 0.4 * ds(30)])

    def f(t, x):
        r, rd = ref(t)
        X = 0.1 * (r[0] - x[0]) + 0.5 * (rd[0] - x[2])
        Z = 3.5 * (r[1] - x[1]) + 0.05 * (rd[1] - x[3])
        return [x[2], x[3], (X - 0.05 * x[2]) / mx, (Z - 0.05 * x[3]) / mz]

    sol = solve_ivp(f, (0, 6), [0, 0, 0, 0], t_eval=run.t, rtol=1e-9, atol=1e-11)
    assert np.abs(sol.y[:2].T - run.x[:, :2]).max() < 0.02  # the STA's lag and 1 us rounding


def test_scenario_json_contract(short, tmp_path):
    from modelgen.verify.phases import ScenarioEnv

    report = {"scenarios": {short.name: {"cases": {}, "notes": []}}}
    env = ScenarioEnv(short.name, tmp_path, tmp_path, [], False, report, lambda _m: None, None)
    checks, runs = run_scenario(short, env, lambda _m: None)
    out = report["scenarios"][short.name]
    assert set(out["controllers"]) == {c.name for c in short.cases}
    m = out["controllers"]["pd_2d"]["metrics"]
    for key in ("rms_error_x", "peak_error_z", "pwm_activity_vertical_us", "dead_zone_s_port",
                "saturated_commands"):  # fmt: skip
        assert key in m
    assert set(out["sta"]["pd_2d"]["t_converged"]) == {"x", "z"}
    assert set(out["sta"]["pd_2d"]["chattering_rms"]) == {"x", "z"}
    assert out["claims"]["overall"] and all(c.passed for c in checks if "simulated" in c.id)
    assert ex.plots(short.name, {"pd_2d": runs["pd_2d"]}, tmp_path) == ["thesis-6.6-pd_2d.png"]


def test_sta_slope_follows_each_instruments_resolution_erratum_e37():
    from modelgen.controllers.sta import sigmoid_slope

    rig = ex.rig(load_scenario("thesis-6.6"))
    assert rig.b == (sigmoid_slope(1.8 / 640), sigmoid_slope(0.2 * 100 / 9810))
    assert rig.camera.resolution == pytest.approx(1.8 / 640)  # the step beats the 0.5 px jitter


def test_thesis_6_6_models_no_disturbance_erratum_e39():
    sc = load_scenario("thesis-6.6")
    assert [float(e) for e in sc.disturbance.exprs] == [0.0, 0.0]
    assert sc.parameter_values["X_u"] == sc.parameter_values["Z_w"] == -0.05


def test_a_scenario_with_a_non_monotonic_curve_file_is_refused_naming_file_and_row(tmp_path):
    from modelgen.errors import ModelgenError
    from modelgen.resources import scenarios_dir

    (tmp_path / "bad.csv").write_text("pulse_us,thrust_N\n1100,-5\n1200,-6\n1500,0\n1900,5\n")
    text = (scenarios_dir() / "thesis-6.6.toml").read_text()
    path = tmp_path / "thesis-6.6.toml"
    path.write_text(text.replace('thruster_curve = "t100"', 'thruster_curve = "bad.csv"'))
    with pytest.raises(ModelgenError, match=r"bad.csv:3: thrust -6 N at 1200 us"):
        ex.rig(load_scenario(path))
