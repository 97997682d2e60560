"""The PDC, pole-placement and Riccati designs cross-checked by python-control on the same local
models (the T-S models' local models as control.StateSpace)."""

from __future__ import annotations

import control  # in the test extra: CI fails loudly without it
import numpy as np
import pytest

from modelgen.analysis.modes import modes
from modelgen.controllers.pdc import PDCController, max_decay_pdc
from modelgen.controllers.rde_tracking import are_solution
from modelgen.controllers.scenario import load_scenario


def _context(name: str):
    sc = load_scenario(name)
    return sc, sc.design_context()


def _case(sc, name: str):
    return next(c for c in sc.cases if c.name == name)


def _state_feedback_loop(local, K: np.ndarray):
    """python-control's own closed loop u = -K x: the plant with y = x, fed back through K."""
    plant = local.to_statespace()
    full = control.ss(plant.A, plant.B, np.eye(plant.nstates), 0)
    return control.feedback(full, K)  # negative feedback: x' = (A - B K) x


def _sorted(poles) -> np.ndarray:
    return np.sort_complex(np.round(np.asarray(poles, dtype=complex), 9))


def test_local_closed_loop_poles_under_the_lmi_pdc_gains():
    sc, ctx = _context("thesis-3.5")
    locals_ = ctx.ts_model.local_models
    res = max_decay_pdc([lm.to_statespace().A for lm in locals_],
                        [lm.to_statespace().B for lm in locals_], gain_bound=30.0)  # fmt: skip
    assert res.feasible
    for local, K in zip(locals_, res.gains, strict=True):
        poles = _state_feedback_loop(local, K).poles()
        num = local.numeric()
        ours = [
            lam
            for md in modes(num["A"] - num["B"] @ K, list(local.states)).modes
            for lam in ({md.eigenvalue, md.eigenvalue.conjugate()})
        ]  # a pair is one mode
        np.testing.assert_allclose(_sorted(poles), _sorted(ours), atol=1e-8)
        assert poles.real.max() < -res.decay_rate + 1e-6  # what the LMI certificate promises


def test_printed_thesis_4_5_gains_place_the_poles_the_docs_report():
    # docs/verification.md, thesis-4.5: every A^i - B K_i has its poles at exactly {-5, -6, -7}
    sc, ctx = _context("thesis-4.5")
    gains = [np.asarray(k, dtype=float) for k in _case(sc, "thesis_output_pdc").fields["gains"]]
    for local, K in zip(ctx.ts_model.local_models, gains, strict=True):
        poles = _state_feedback_loop(local, K).poles()
        np.testing.assert_allclose(_sorted(poles), [-7, -6, -5], atol=1e-3)


# place_poles' robustness iteration stops short of its tolerance on the double poles; the poles
# themselves are checked below (pdc.py silences the same warning for the same reason)
@pytest.mark.filterwarnings("ignore:Convergence was not reached:UserWarning")
def test_pole_placement_case_against_control_place():
    sc, ctx = _context("thesis-5.7")
    spec = _case(sc, "pdc")
    ctrl = PDCController.from_case(spec.name, spec.fields, ctx)
    reported = [np.asarray(k) for k in ctrl.design_result["gains"]]
    wanted = _sorted(spec.fields["poles"])
    for local, K in zip(ctx.ts_model.local_models, reported, strict=True):
        plant = local.to_statespace()
        theirs = control.place(plant.A, plant.B, spec.fields["poles"])
        scale = np.abs(theirs).max()
        np.testing.assert_allclose(K, theirs, rtol=0, atol=1e-8 * scale)
        poles = _state_feedback_loop(local, K).poles()
        np.testing.assert_allclose(_sorted(poles), wanted, rtol=1e-6)


@pytest.mark.parametrize("case", ["rde_stable", "rde_as_printed"])
def test_eq_3_26_riccati_against_control_lqr(case):
    # eq. 3.26: A2^T P2 + P2 A2 - P2 R2 P2 + Q2 = 0 is the LQR equation with B = I, R = R2^-1
    sc, _ = _context("thesis-3.5")
    fields = _case(sc, case).fields
    A2, Q2, R2 = (np.diag(np.asarray(fields[k], dtype=float)) for k in ("A2", "Q2", "R2"))
    n = len(A2)
    K, S, E = control.lqr(control.ss(A2, np.eye(n), np.eye(n), 0), Q2, np.linalg.inv(R2))
    P2 = are_solution(A2, Q2, R2)
    np.testing.assert_allclose(P2, S, rtol=1e-10)
    np.testing.assert_allclose(R2 @ P2, K, rtol=1e-10)  # K = R^-1 B^T S
    np.testing.assert_allclose(_sorted(np.linalg.eigvals(A2 - R2 @ P2)), _sorted(E), rtol=1e-9)
