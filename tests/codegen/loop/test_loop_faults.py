"""The loop driver's sampled-data method with injected faults and the fault policy
(``<module>_simulate_faults``, templates/c/loop_driver.h.jinja), on the plug-in toy's filtered
PD (a state block f, parameters, a disturbance, a reference of t).

Each fault is compared with the fault-free run of the same driver: the rows before its window
are the same numbers, and what changes is what the header says. A NaN burst without the policy
is what main's driver does with it (the loop goes non-finite); with the policy the loop finishes
with its blocks finite and the record counts the burst. None of it exists on main before
issue 35 part 4 (no ``*_simulate_faults``).
"""

from __future__ import annotations

import numpy as np
import pytest

from modelgen.controllers.faults import FaultsTable, FaultWindow, policy_for
from modelgen.verify import closed_loop as cl

DT = 1e-3
HOLD = 20


@pytest.fixture(scope="module")
def toy(toy_builds):
    """The toy's compiled (staged) loop, its p, z0, output rows, inputs and a policy whose
    bounds its fault-free run keeps (a range of +-3 m and 50 m/s on the positions)."""
    setup, case, builds = toy_builds
    loop = builds[True][1]
    L = loop.loop.layout
    states = list(L.z_names[: L.n_states])
    table = FaultsTable(hold_samples=HOLD, ranges={"x": (-3.0, 3.0), "z": (-3.0, 3.0)},
                        rates={"x": 50.0, "z": 50.0})  # fmt: skip
    policy = policy_for([("x", states)], L.n_inputs, table, "toy")
    p, z0 = cl.loop_parameters(setup, case), cl.loop_initial_state(setup, case)
    t_out = np.arange(0, 2001, 10) * DT  # the toy's 2 s
    inputs = [s.name for s in setup.model.inputs]

    def run(windows=(), pol=policy):
        return loop.simulate_faults(p, z0, t_out, windows=windows, policy=pol,
                                    input_names=inputs, dt=DT)  # fmt: skip

    return loop, L, run, loop.simulate(p, z0, t_out, method="sampled", dt=DT)


def _rows_before(run, start: float) -> slice:
    return slice(0, int(np.searchsorted(run.t, start - 0.5 * DT)))


def test_the_policy_leaves_a_healthy_loop_bit_for_bit(toy):
    _, _, run, plain = toy
    free = run()
    assert free.status == plain.status == "ok"
    np.testing.assert_array_equal(free.z, plain.z)
    assert free.faults["bad"] == 0 and free.faults["first_bad"] == -1.0
    assert np.max(np.abs(plain.z[:, :2])) < 3.0  # the policy's range holds the run


def test_a_nan_burst_without_the_policy_poisons_the_loop_and_with_it_is_held(toy):
    _, L, run, plain = toy
    n = 2 * HOLD + 10
    w = FaultWindow("nan", "nan", "x", 0.5, n * DT)
    bare = run([w], None)
    assert bare.status == "non_finite" and bare.t_end <= 0.5 + 2 * DT
    held = run([w])
    assert held.status == "ok" and np.all(np.isfinite(held.z))
    assert held.faults["bad"] == held.faults["longest"] == n
    assert held.faults["at_fault"] == n - HOLD
    assert held.faults["flags"] == 1  # non-finite, nothing else
    np.testing.assert_allclose(held.faults["first_bad"], 0.5, atol=1e-12)
    before = _rows_before(plain, 0.5)
    np.testing.assert_array_equal(held.z[before], plain.z[before])
    # the filter block f stood still over the burst (it read no sample)
    f = slice(L.n_states + L.n_reference, L.n_z)
    rows = (held.t > 0.5 + 5 * DT) & (held.t < 0.5 + (n - 5) * DT)
    assert np.ptp(held.z[rows][:, f], axis=0).max() == 0.0
    # and the loop comes back to the fault-free run by the end of the 2 s
    assert np.max(np.abs(held.z[-1, :2] - plain.z[-1, :2])) < 0.05


def test_a_stuck_sensor_changes_the_loop_from_its_window_on(toy):
    _, _, run, plain = toy
    stuck = run([FaultWindow("stuck", "stuck", "x", 0.5, 0.2)])
    same = run([FaultWindow("one", "scale", "x", 0.5, 0.2, factor=1.0)])
    np.testing.assert_array_equal(same.z, plain.z)  # a window that changes no reading
    before = _rows_before(plain, 0.5)
    np.testing.assert_array_equal(stuck.z[before], plain.z[before])
    assert not np.allclose(stuck.z[before.stop + 10], plain.z[before.stop + 10])
    assert stuck.faults["bad"] <= 1  # no bound sees a stuck reading (at most its release)


def test_a_10x_spike_is_rejected_and_without_the_policy_read(toy):
    _, _, run, plain = toy
    w = FaultWindow("spike", "scale", "x", 1.0, DT, factor=10.0)
    held, bare = run([w]), run([w], None)
    assert held.faults["bad"] == 1 and held.faults["flags"] & 2  # outside the range
    dev = {
        k: np.max(np.abs(r.z[:, :2] - plain.z[:, :2])) for k, r in [("held", held), ("bare", bare)]
    }
    assert dev["held"] < dev["bare"]  # one held sample moves the vehicle less than the spike


def test_a_dropped_actuator_is_no_sensor_fault(toy):
    _, _, run, plain = toy
    drop = run([FaultWindow("drop", "drop", "X", 0.5, 0.1)])
    assert drop.status == "ok" and drop.faults["bad"] == 0
    before = _rows_before(plain, 0.5)
    np.testing.assert_array_equal(drop.z[before], plain.z[before])
    assert not np.allclose(drop.z[before.stop + 10], plain.z[before.stop + 10])
