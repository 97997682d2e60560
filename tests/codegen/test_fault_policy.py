"""The fault policy of a generated controller step (docs/security.md, "Faults").

The shipped thesis-5.7 neuro-fuzzy module (generated/controllers/thesis_5_7_neuro_fuzzy: fuzzy
memberships, adaptive weights W, a Riccati state P1) is compiled from its committed C and loaded
with its committed numpy, and stepped on a sequence of measurements with one fault in it:

* a NaN burst longer than the policy's hold count: every state block stays as it was (finite),
  the output is the last good one, the status turns to 2 after ``hold_samples`` bad samples and
  back to 0 with the first good one, which advances the state again;
* a 10x spike (outside the declared range): that one sample is held and flagged ``range``;
* a jump within the range but beyond the rate bound: held and flagged ``rate``.

Without the policy (main before issue 35 part 4) the NaN reaches the states and the spike is
stepped like any reading, so each test fails there. The bounds are read from the module's
policy (:func:`modelgen.codegen.controllers.recipe_policy`), not restated.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest

from modelgen.codegen.backends.numpy import load_numpy_module
from modelgen.codegen.compile import compile_shared
from modelgen.codegen.controllers import build_targets, controller_structure, recipe_policy
from modelgen.codegen.faults import state_struct
from modelgen.controllers.base import initial_value_field
from modelgen.controllers.faults import FAULT_STATUS, FLAGS
from modelgen.verify.stepping import step_points
from tests.codegen.conftest import require_compiler

MODULE = "thesis_5_7_neuro_fuzzy"
SRC = Path(__file__).resolve().parents[2] / "generated" / "controllers" / MODULE
DT = 1e-3


class Step:
    """The module's C step through ctypes and its numpy step, side by side, from one point
    of :func:`~modelgen.verify.stepping.step_points` (finite parameters, states, signals)."""

    def __init__(self, lib_path: Path) -> None:
        self.ctrl = controller_structure(build_targets()[MODULE])
        self.policy = recipe_policy(build_targets()[MODULE])
        self.point = step_points(self.ctrl, seed=3)[0]
        real = ctypes.c_double
        self.State = state_struct(self.ctrl, real)
        fields = [(a.name, real * a.size) for a in self.ctrl.parameters]
        fields += [(initial_value_field(b.name), real * b.size) for b in self.ctrl.state_blocks]
        Params = type("Params", (ctypes.Structure,), {"_fields_": fields})
        self.params = Params()
        for a in self.ctrl.parameters:
            getattr(self.params, a.name)[:] = [float(v) for v in self.point["params"][a.name]]
        for b in self.ctrl.state_blocks:
            field = initial_value_field(b.name)
            getattr(self.params, field)[:] = [float(v) for v in self.point["state"][b.name]]
        self.lib = ctypes.CDLL(str(lib_path))
        self.lib[f"{MODULE}_step"].restype = ctypes.c_int
        self.state = self.State()
        self.lib[f"{MODULE}_init"](ctypes.byref(self.state), ctypes.byref(self.params))
        self.np = load_numpy_module(SRC / f"{MODULE}.py")
        inits = {initial_value_field(k): v for k, v in self.point["state"].items()}
        self.np_params = {**self.point["params"], **inits}
        self.np_state = self.np.init(self.np_params)

    def signals(self, **entries: float) -> list[np.ndarray]:
        """The point's signals with measured entries (by name) replaced."""
        sig = {s.arg.name: np.array(self.point["signals"][s.arg.name], dtype=float)
               for s in self.ctrl.signals}  # fmt: skip
        names = [e.name for e in self.policy.measured[0].entries]
        for name, v in entries.items():
            sig[self.policy.measured[0].signal][names.index(name)] = v
        return [sig[s.arg.name] for s in self.ctrl.signals]

    def __call__(self, **entries: float) -> tuple[int, np.ndarray]:
        """One step in C and in numpy; the C status and output (numpy's agrees)."""
        ptr = ctypes.POINTER(ctypes.c_double)
        sig = [np.ascontiguousarray(a) for a in self.signals(**entries)]
        u = np.zeros(self.ctrl.output.size)
        status = self.lib[f"{MODULE}_step"](ctypes.byref(self.state), ctypes.byref(self.params),
                                            *[a.ctypes.data_as(ptr) for a in sig],
                                            ctypes.c_double(DT), u.ctypes.data_as(ptr))  # fmt: skip
        u_np = np.asarray(self.np.step(self.np_state, self.np_params, *sig, DT), dtype=float)
        np.testing.assert_allclose(u_np, u, rtol=1e-10, atol=1e-12)
        for name, got in self.blocks().items():
            np.testing.assert_allclose(np.asarray(self.np_state[name], dtype=float).ravel(), got,
                                       rtol=1e-10, atol=1e-12)  # fmt: skip
        return int(status), u

    def blocks(self) -> dict[str, np.ndarray]:
        return {b.name: np.array(getattr(self.state, b.name)[:]) for b in self.ctrl.state_blocks}

    @property
    def flags(self) -> int:
        return int(self.state.fault.flags)


@pytest.fixture(scope="module")
def lib_path(tmp_path_factory) -> Path:
    require_compiler("gcc")
    out = tmp_path_factory.mktemp("policy") / f"lib{MODULE}.so"
    compile_shared([SRC / f"{MODULE}.c"], out, compiler="gcc")
    return out


def test_the_module_declares_a_bounded_measured_entry():
    # the tests below need a range and a rate bound on x's first entries
    entries = recipe_policy(build_targets()[MODULE]).measured[0].entries
    assert all(e.has_range and e.has_rate for e in entries[:3])


def test_a_nan_burst_holds_the_output_and_never_reaches_the_states(lib_path):
    step = Step(lib_path)
    hold = step.policy.hold_samples
    status, u_good = step(**{})
    assert status == 0
    before = step.blocks()
    assert all(np.all(np.isfinite(v)) for v in before.values())
    statuses = []
    for _ in range(hold + 5):
        status, u = step(z=float("nan"))
        statuses.append(status)
        np.testing.assert_array_equal(u, u_good)  # the last good output
        for name, v in step.blocks().items():  # not advanced, so finite
            np.testing.assert_array_equal(v, before[name])
        assert step.flags & FLAGS["non_finite"]
    assert statuses == [0] * hold + [FAULT_STATUS] * 5
    status, _ = step(**{})  # the first good sample ends the fault and steps the law again
    assert status == 0 and step.flags == 0
    assert any(not np.array_equal(v, before[k]) for k, v in step.blocks().items())


def test_a_10x_spike_outside_the_range_is_held_for_its_sample(lib_path):
    step = Step(lib_path)
    x_entry = step.policy.measured[0].entries[0]
    spike = 10.0 * x_entry.hi  # ten times a reading at the top of its range
    assert not x_entry.lo <= spike <= x_entry.hi
    _, u_good = step(**{})
    before = step.blocks()
    status, u = step(x=spike)
    assert status == 0 and step.flags & FLAGS["range"]  # (and its rate bound)
    np.testing.assert_array_equal(u, u_good)
    for name, v in step.blocks().items():
        np.testing.assert_array_equal(v, before[name])
    step(**{})
    assert step.flags == 0


def test_a_jump_beyond_the_rate_bound_is_held_then_the_allowance_grows(lib_path):
    step = Step(lib_path)
    y_entry = step.policy.measured[0].entries[1]
    jump = float(step.signals()[0][1]) + 1.5 * y_entry.rate * DT  # 1.5 samples' allowance
    assert y_entry.lo <= jump <= y_entry.hi
    _, u_good = step(**{})
    status, u = step(y=jump)
    assert status == 0 and step.flags == FLAGS["rate"]
    np.testing.assert_array_equal(u, u_good)
    # one sample missed: the allowance is two samples' now, and the same reading is taken
    status, u = step(y=jump)
    assert status == 0 and step.flags == 0
    assert not np.array_equal(u, u_good)
