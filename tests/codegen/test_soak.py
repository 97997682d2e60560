"""The soak harness (modelgen.codegen.soak): what it reports is what the generated step did.

The chapter 3 Riccati controller (one state block, cheap to generate) at its example values:
the harness's measurement stream is replayed in Python through the module's numpy ``step``
(the same arithmetic in double), and its norms must be the replay's to float's accuracy; a
stream too large for float must end the run at the step whose values stopped being finite.
The other controllers, the law without state and the AVR run are bench/soak.py's
(tests/bench/test_bench_soak.py).
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from modelgen.codegen.backends.numpy import load_numpy_module
from modelgen.codegen.controllers import build_targets
from modelgen.codegen.soak import run_host, soak_target

MODULE = "thesis_3_5_rde_stable"
STEPS = 300
MASK = (1 << 64) - 1

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")


@pytest.fixture(scope="module")
def target():
    return soak_target(build_targets()[MODULE])


def _stream(seed: int, bound: float):
    """The harness's draws (templates/soak/soak.c.jinja: xorshift64*, 24 bits, in float)."""
    state = (seed * 0x9E3779B97F4A7C15 + 1) & MASK
    while True:
        state ^= state >> 12
        state ^= (state << 25) & MASK
        state ^= state >> 27
        m = (((state * 2685821657736338717) & MASK) >> 40) - 8388608
        yield float(np.float32(np.float32(m) / np.float32(8388608) * np.float32(bound)))


def _replay(target, module, steps: int, seed: int, bound: float) -> dict[str, float]:
    """The largest norms of ``steps`` numpy steps on the harness's measurements."""
    f32 = lambda v: [float(np.float32(x)) for x in v]  # noqa: E731 - the harness's float values
    params = {name: np.array(f32(values)) for name, values in target.params}
    state, draws = module.init(params), _stream(seed, bound)
    worst = {"state": 0.0, "output": 0.0, **{b: 0.0 for b, _ in target.blocks}}
    for _ in range(steps):
        signals = [np.array([next(draws) for _ in range(size)]) for _, size, _ in target.signals]
        u = module.step(state, params, *signals, float(np.float32(target.dt)))
        norms = {b: float(np.sum(np.square(state[b]))) for b, _ in target.blocks}
        norms.update(output=float(np.sum(np.square(u))), state=sum(norms.values()))
        worst = {k: max(v, norms[k]) for k, v in worst.items()}
    return {k: math.sqrt(v) for k, v in worst.items()}


def test_the_reported_norms_are_those_of_the_generated_steps(target, tmp_path):
    got = run_host(target, tmp_path, STEPS, seed=7)
    assert (got.steps, got.status_1, got.finite) == (STEPS, 0, True)
    module = load_numpy_module(tmp_path / MODULE / "host-float" / f"{MODULE}.py")
    want = _replay(target, module, STEPS, seed=7, bound=1.0)
    assert got.max_state_norm == pytest.approx(want["state"], rel=1e-4)
    assert got.max_output_norm == pytest.approx(want["output"], rel=1e-4)
    assert got.block_norms == pytest.approx({"P": want["P"]}, rel=1e-4)
    assert 0 <= got.max_state_step < STEPS


def test_steps_whose_values_overflow_say_so_and_the_fault_policy_keeps_the_run_finite(
    target, tmp_path
):
    # measurements near the largest float: the law's gain times them overflows; the step's
    # fault policy holds its last good output and leaves its state untouched (docs/security.md,
    # "Bad measurements"), so the run goes on, finite, every such step with status 1
    got = run_host(target, tmp_path, STEPS, seed=7, bound=1e38)
    assert got.finite and got.steps == STEPS and got.first_nonfinite is None
    assert got.status_1 >= 1  # those steps said so: status 0 only with finite values
