"""Injected faults (modelgen.verify.faults, docs/verification.md "Faults").

On thesis-6.6-faults' generated experiment in C (instruments, link delay, the firmware step with
its fault policy, the thruster chain), each fault of its ``[faults] inject`` list does what
templates/c/experiment.h.jinja says, sample by sample against the fault-free run of the same
noise seed, and the C run is the Python reference loop's with the same fault. Then the recovery
rule on small synthetic traces, the scenarios' policies against their parents', and the
``does_not_recover`` key. None of this exists on main before issue 35 part 4.
"""

from __future__ import annotations

import shutil
import tomllib

import numpy as np
import pytest

from modelgen.controllers.faults import FaultWindow, parse_faults
from modelgen.controllers.scenario import load_scenario
from modelgen.errors import ModelgenError
from modelgen.verify import experiment as ex
from modelgen.verify import experiment_compiled as ec
from modelgen.verify.faults import Trace, fault_cases, fault_metrics, recovery_time

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


@pytest.fixture(scope="module")
def rig66(tmp_path_factory):
    """thesis-6.6-faults' first fault case: scenario, rig, law, builds and its fault-free run."""
    sc = load_scenario("thesis-6.6-faults")
    rig = ex.rig(sc)
    spec = sc.case(fault_cases(sc)[0])
    law = ex.case_law(sc, spec, rig)
    builds = ec.ExperimentBuilds(sc, rig, tmp_path_factory.mktemp("faults"), ["gcc"])
    free = builds.run(spec, law, sc.x0)
    return sc, rig, spec, law, builds, free


def _faulted(rig66, kind: str):
    """The scenario's window of this kind, its run in C, and the rows it covers as the step
    reads them (a sensor window's readings arrive link_delay samples later)."""
    sc, rig, spec, law, builds, free = rig66
    (w,) = [w for w in sc.faults.inject if w.kind == kind]
    run = builds.run(spec, law, sc.x0, faults=[w])
    ok, detail, _ = ec.compare_runs(run, ex.simulate(sc, rig, law, sc.x0, faults=[w]), rig.dt)
    assert ok, detail  # the C loop is the reference loop with the same fault
    first, stop = w.samples(rig.dt, len(free.t))
    shift = rig.delay.samples if w.on_sensor else 0
    return w, run, slice(first + shift, stop + shift)


def _missed(law, run, channel: int) -> np.ndarray:
    """The firmware's bad samples in a row on a measured channel, per sample."""
    fields = list(law.firmware().state_fields)
    return run.ctrl[:, fields.index(f"fault.missed[{channel}]")]


@needs_gcc
def test_a_nan_burst_reaches_the_step_and_no_state(rig66):
    _, _, _, law, _, free = rig66
    w, run, rows = _faulted(rig66, "nan")
    c = law.measured.index(w.signal)
    assert np.all(np.isfinite(free.meas)) and run.status == "ok"
    assert np.all(np.isnan(run.meas[rows, c]))
    assert np.count_nonzero(np.isnan(run.meas)) == rows.stop - rows.start
    assert np.all(np.isfinite(run.ctrl)) and np.all(np.isfinite(run.force))
    missed = _missed(law, run, c)
    assert missed.max() == rows.stop - rows.start and missed[rows.stop] == 0
    assert law.fault_policy.hold_samples < missed.max()  # long enough to reach the fault status


@needs_gcc
def test_a_stuck_sensor_repeats_its_last_reading(rig66):
    _, _, _, law, _, free = rig66
    w, run, rows = _faulted(rig66, "stuck")
    c = law.measured.index(w.signal)
    before = run.meas[rows.start - 1, c]
    assert np.all(run.meas[rows, c] == before)
    assert np.ptp(free.meas[rows, c]) > 0  # the healthy sensor moves over the window
    np.testing.assert_array_equal(run.meas[: rows.start], free.meas[: rows.start])


@needs_gcc
def test_a_10x_spike_is_read_and_its_force_held(rig66):
    _, _, _, law, _, free = rig66
    w, run, rows = _faulted(rig66, "scale")
    c = law.measured.index(w.signal)
    np.testing.assert_array_equal(run.meas[rows, c], w.factor * free.meas[rows, c])
    np.testing.assert_array_equal(run.meas[: rows.start], free.meas[: rows.start])
    assert np.all(_missed(law, run, c)[rows] >= 1)  # the firmware flagged it
    # the channel's force is the last good one over the spike (the law's force columns
    # follow its measured channels)
    held = np.full(rows.stop - rows.start, run.force[rows.start - 1, c])
    np.testing.assert_array_equal(run.force[rows, c], held)


@needs_gcc
def test_a_dropped_thruster_delivers_nothing_while_commanded(rig66):
    _, _, _, law, _, free = rig66
    w, run, rows = _faulted(rig66, "drop")
    a = law.actuators.index(w.signal)
    assert np.all(run.thrust[rows, a] == 0.0) and np.any(free.thrust[rows, a] != 0.0)
    np.testing.assert_array_equal(run.pulses[: rows.start], free.pulses[: rows.start])
    assert not np.array_equal(run.x[rows.stop :], free.x[rows.stop :])  # the vehicle felt it


# -- the recovery rule ----------------------------------------------------------------------


def _trace(pos, dt=0.5, status="ok") -> Trace:
    pos = np.asarray(pos, dtype=float)[:, None]
    return Trace(np.arange(len(pos)) * dt, pos, -pos, np.zeros((len(pos), 1)), status)


def test_recovery_is_the_time_from_which_the_run_stays_in_the_band():
    free = _trace([0, 0, 0, 0, 0, 0, 0])
    run = _trace([0, 0, 0.9, 0.3, 0.05, 0.02, 0.0])  # the fault clears at t = 1.5
    assert recovery_time(run, free, 1.5, 0.1) == 2.0 - 1.5  # in the band from t = 2.0 on
    assert recovery_time(_trace([0, 0, 0.9, 0.3, 0.05, 0.02, 0.5]), free, 1.5, 0.1) is None
    assert recovery_time(_trace([0, 0, 0.9, 0.05, 0, 0, 0]), free, 1.0, 0.1) == 0.5
    assert recovery_time(_trace([0, 0, 0, np.nan, 0, 0, 0]), free, 1.0, 0.1) == 1.0  # NaN: out


def test_a_fault_recovers_only_within_its_span_and_a_finished_run():
    free = _trace([0] * 9)
    w = FaultWindow("f", "nan", "x", 1.0, 0.5)
    late = _trace([0, 0, 1, 1, 1, 1, 1, 0, 0])  # back at t = 3.5: 2 s after it cleared
    assert fault_metrics(late, free, w, 0.1, 3.0)["recovered"]
    assert not fault_metrics(late, free, w, 0.1, 1.0)["recovered"]
    stopped = _trace([0] * 9, status="non_finite")
    assert not fault_metrics(stopped, free, w, 0.1, 3.0)["recovered"]
    m = fault_metrics(late, free, w, 0.1, 3.0)
    assert m["peak_deviation"] == 1.0 and m["peak_error_during"] == 1.0


# -- the scenarios ---------------------------------------------------------------------------


def _table(name: str) -> dict:
    from modelgen.resources import scenarios_dir

    return tomllib.loads((scenarios_dir() / f"{name}.toml").read_text())["faults"]


@pytest.mark.parametrize("parent", ["thesis-6.6", "thesis-5.7"])
def test_the_fault_scenarios_run_their_parents_policy(parent):
    mine, theirs = _table(f"{parent}-faults"), _table(parent)
    for key in ("hold_samples", "range", "rate", "safe_output"):
        assert mine.get(key) == theirs.get(key), key
    assert "inject" not in theirs and len(parse_faults(mine).inject) == 4
    kinds = {w.kind for w in parse_faults(mine).inject}
    assert kinds == {"nan", "stuck", "scale", "drop"}


def test_does_not_recover_must_name_a_fault_case(tmp_path):
    from modelgen.resources import scenarios_dir

    text = (scenarios_dir() / "thesis-5.7-faults.toml").read_text()
    path = tmp_path / "thesis-5.7-faults.toml"
    path.write_text(text.replace('does_not_recover = ["neuro_fuzzy_corrected"]',
                                 'does_not_recover = ["no_such_case"]'))  # fmt: skip
    with pytest.raises(ModelgenError, match="no_such_case"):
        fault_cases(load_scenario(path))
    table = parse_faults(_table("thesis-5.7-faults"))
    assert table.window("stuck_sensor").does_not_recover == ("neuro_fuzzy_corrected", "pdc")


def test_the_report_table_says_plainly_which_fault_did_not_recover():
    from modelgen.verify.faults import faults_markdown

    free = _trace([0] * 9)
    ok = fault_metrics(_trace([0] * 9), free, FaultWindow("ok", "nan", "x", 1.0, 0.5), 0.1, 3.0)
    lost = _trace([0, 0, 1, 1, 1, 1, 1, 1, 1])
    bad = fault_metrics(lost, free, FaultWindow("bad", "stuck", "x", 1.0, 0.5), 0.1, 3.0)

    def rows(expected: bool) -> dict[str, str]:
        bad["recovery_expected"] = expected
        lines = faults_markdown({"cases": {"c": {"faults": {"ok": ok, "bad": bad}}}})
        return {line.split("|")[2].strip(): line for line in lines if line.startswith("| c |")}

    documented = rows(False)
    assert "recovered (in the band as it cleared)" in documented["ok"]
    assert "**does not recover**" in documented["bad"] and "unexpected" not in documented["bad"]
    assert "**does not recover** (unexpected)" in rows(True)["bad"]


def test_a_committed_step_with_its_scenarios_policy_is_up_to_date_everywhere():
    """The manifest's hash of a controller module covers its step's fault policy (the
    scenario's [faults] numbers): the verifier's up-to-date check and the fuzzer's target
    hash must count the same policy, or a fresh build reads as stale."""
    import json

    from modelgen.codegen.controllers import (
        build_targets,
        controller_functions,
        controller_structure,
        recipe_policy,
    )
    from modelgen.codegen.fuzz import controller_target
    from modelgen.resources import repository_root
    from modelgen.verify.equivalence_phase import _up_to_date

    module = "thesis_5_7_neuro_fuzzy"
    recipe = build_targets()[module]
    ctrl = controller_structure(recipe)
    assert recipe_policy(recipe) != ctrl.fault_policy()  # thesis-5.7 declares its own numbers
    manifest = json.loads((repository_root() / "generated" / "manifest.json").read_text())
    entry = manifest["controllers"][module]
    fns = controller_functions(recipe)
    assert _up_to_date(entry, module, recipe, fns, ctrl, "rk4").passed
    assert controller_target(recipe, "rk4").input_hash == entry["input_hash"]
