"""The driver's events on a monitored block, against the numpy loop's eigenvalue decisions.

The C decides escape and positive definiteness by Cholesky factorisations, and skips the
escape's own factorisation where a positive definite block's trace is below half the escape
norm; numpy decides both by eigenvalues. Started on crafted blocks, every run stops (or not) at
t0 with the same finding on both, on each side of the shortcut's threshold (one sample time:
the runs classify the start and take no step).
"""

from __future__ import annotations

import numpy as np

from modelgen.codegen.loop.module import ESCAPE_NORM
from modelgen.verify import closed_loop as cl

E = ESCAPE_NORM
#: Packed 3 x 3 blocks (upper triangle row by row) and the finding at t0.
BLOCKS = [
    ([1.0, 0.1, 0.0, 2.0, 0.0, 3.0], "ok"),  # positive definite, small trace
    ([0.4 * E, 0.0, 0.0, 0.4 * E, 0.0, 1e3], "ok"),  # trace above E / 2, lambda_max below E
    ([0.9 * E, 0.0, 0.0, 0.1 * E, 0.0, 0.1 * E], "ok"),  # trace E.1, lambda_max below E
    ([1.2 * E, 0.0, 0.0, 1.0, 0.0, 1.0], "finite_escape"),  # lambda_max above E
    ([1.0, 0.0, 0.0, -1.0, 0.0, 1.0], "lost_positive_definiteness"),
    ([1.0, 2.0, 0.0, 1.0, 0.0, 1.0], "lost_positive_definiteness"),  # indefinite, trace 3
    ([1.2 * E, 0.0, 0.0, -1.0, 0.0, 1.0], "finite_escape"),  # both: the escape first
    ([1.0, 0.0, np.nan, 1.0, 0.0, 1.0], "finite_escape"),  # not finite
    ([1.0, 0.0, 0.0, 1.0, 0.0, np.inf], "finite_escape"),
]


def test_the_drivers_block_events_are_the_eigenvalues_decisions(thesis_3_5_builds):
    setup, case, builds = thesis_3_5_builds
    P = cl.case_loop(setup, case).layout.block("P")
    z0 = cl.loop_initial_state(setup, case)
    Z = np.tile(z0, (len(BLOCKS), 1))
    Z[:, P.offset : P.offset + P.size] = [b for b, _ in BLOCKS]
    p = np.tile(cl.loop_parameters(setup, case), (len(BLOCKS), 1))
    t_out = [0.0]
    want = tuple(w for _, w in BLOCKS)
    for staged in (True, False):
        _, compiled, numpy_loop = builds[staged]
        for engine in (compiled, numpy_loop):
            run = engine.simulate_batch(p, Z, t_out, method="sampled", dt=2e-3)
            assert run.status_names == want
            stopped = [k for k, w in enumerate(want) if w != "ok"]
            assert np.all(run.t_end == 0.0) and {run.what[k] for k in stopped} == {"P"}
    for method in ("rk4", "dopri5"):
        runs = [compiled.simulate(p[k], Z[k], t_out, method=method, dt=2e-3)
                for k in range(len(BLOCKS))]  # fmt: skip
        assert tuple(r.status for r in runs) == want
