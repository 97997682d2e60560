"""PDC LMI baselines: designed gains are certified independently of cvxpy and stabilise."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from modelgen.controllers import pdc
from modelgen.errors import ModelgenError

# Section 3.5 local models and printed gains (thesis numbers are the thing being checked).
A35 = [
    np.array([[0, 1, 1], [-1, 0, -2], [0, 0, 0.0]]),
    np.array([[0, 1, 0.5], [-1, 0, -1], [0, 0, 0.0]]),
    np.array([[0, 2, 0.8], [-2, 0, -0.5], [0, 0, 0.0]]),
    np.array([[0, 5.3, 1.2], [-5.3, 0, -3.5], [0, 0, 0.0]]),
]
B35 = np.array([[1, 0], [0, 0], [0, 1.0]])
K_PRINTED = [
    np.array([[14.6662, -2.5125, 7.6231], [6.5240, -5.3162, 9.3338]]),
    np.array([[9.9085, 3.6972, 6.7541], [5.8949, -1.3966, 6.0915]]),
    np.array([[20.8259, -11.8471, 9.7919], [7.4068, -8.2994, 11.1741]]),
    np.array([[18.3649, -9.4606, 7.8695], [5.7556, -7.8510, 11.6351]]),
]


def lyapunov_blocks_P_form(A, B, K, P, a):
    """Independent restatement in P-form: (G^T P + P G) + 2 a P for G = A_i - B_i K_j.

    Congruent (by P) to the X-form the solver uses, written here without touching pdc.py.
    """
    r = len(A)
    G = [[A[i] - B @ K[j] for j in range(r)] for i in range(r)]
    out = []
    for i in range(r):
        out.append(G[i][i].T @ P + P @ G[i][i] + 2 * a * P)
        for j in range(i + 1, r):
            H = 0.5 * (G[i][j] + G[j][i])
            out.append(H.T @ P + P @ H + 2 * a * P)
    return out


def test_tanaka_wang_gains_satisfy_the_lmis_by_numpy_eigenvalues():
    res = pdc.solve_pdc(A35, [B35], decay_rate=0.5)
    assert res.feasible and res.status == "feasible" and res.solver in ("CLARABEL", "SCS")
    P = res.lyapunov
    assert np.allclose(P, P.T) and np.linalg.eigvalsh(P).min() > 0
    for L in lyapunov_blocks_P_form(A35, B35, res.gains, P, 0.5):
        assert np.linalg.eigvalsh(0.5 * (L + L.T)).max() < 0
    assert res.decay_rate >= 0.5 - 1e-6


def test_designed_gains_stabilise_every_local_model():
    res = pdc.max_decay_pdc(A35, [B35], gain_bound=30.0)
    assert res.feasible and res.decay_rate > 0.5
    for A, K in zip(A35, res.gains, strict=True):
        assert np.linalg.eigvals(A - B35 @ K).real.max() < -res.decay_rate + 1e-6
    assert max(np.linalg.norm(K, 2) for K in res.gains) <= 30.0 + 1e-4


def test_tuan_relaxation_gains_satisfy_the_relaxed_lmis():
    res = pdc.solve_pdc(A35, [B35], decay_rate=1.0, relaxation="tuan2001", gain_bound=30.0)
    assert res.feasible
    r = len(A35)
    X = np.linalg.inv(res.lyapunov)
    M = [K @ X for K in res.gains]

    def gam(i, j):
        S = A35[i] @ X - B35 @ M[j]
        return S + S.T + 2.0 * X

    for i in range(r):
        assert np.linalg.eigvalsh(gam(i, i)).max() < 0
        for j in range(r):
            if i != j:
                L = 2 / (r - 1) * gam(i, i) + gam(i, j) + gam(j, i)
                assert np.linalg.eigvalsh(0.5 * (L + L.T)).max() < 0


def test_printed_gains_certified_only_with_the_minus_sign():
    plus = pdc.certify_gains(A35, [B35], [-K for K in K_PRINTED], maximise_decay=False)
    assert not plus.feasible and plus.status == "infeasible"  # tau = +K Delta as printed
    minus = pdc.certify_gains(A35, [B35], K_PRINTED)
    assert minus.feasible and minus.decay_rate > 0
    for L in lyapunov_blocks_P_form(A35, B35, K_PRINTED, minus.lyapunov, minus.decay_rate):
        assert np.linalg.eigvalsh(0.5 * (L + L.T)).max() < 1e-9
    # The reported decay rate is the closed form at the returned P; the bisection (tol 1e-3)
    # found a = requested_decay_rate feasible with margin, and 2 a-steps above it infeasible
    # for every P, so the closed form at this P lies in [a, a + tol * max(1, a)].
    a = minus.requested_decay_rate
    closed = pdc.certified_decay_rate(A35, [B35], K_PRINTED, minus.lyapunov)
    assert a > 0 and a <= closed <= a + 1e-3 * max(1.0, a)
    # and it is the largest a for which the P-form blocks (independent of pdc.py) stay < 0
    worst = [np.linalg.eigvalsh(L).max()
             for L in lyapunov_blocks_P_form(A35, B35, K_PRINTED, minus.lyapunov, closed * 1.001)]
    assert max(worst) > 0


def test_infeasible_problem_is_a_reported_result():
    # an unstable mode the input cannot reach: no gain can stabilise it
    A = [np.array([[1.0, 0.0], [0.0, -1.0]])]
    B = [np.array([[0.0], [1.0]])]
    res = pdc.solve_pdc(A, B)
    assert not res.feasible and res.status == "infeasible" and res.gains is None
    assert res.to_dict()["status"] == "infeasible"


def test_observer_gains_from_the_dual_conditions():
    C = np.array([[0, 1, 0], [0, 0, 1.0]])  # outputs q, w (auv_body_3dof_output)
    res = pdc.solve_observer(A35, [C], decay_rate=0.3)
    assert res.feasible
    P = res.lyapunov
    G = [A - L @ C for A, L in zip(A35, res.gains, strict=True)]  # error dynamics per rule
    for i in range(len(A35)):
        assert np.linalg.eigvalsh(G[i].T @ P + P @ G[i] + 0.6 * P).max() < 0
        for j in range(i + 1, len(A35)):  # the pair conditions, restated in P-form
            H = G[i] + G[j]
            assert np.linalg.eigvalsh(H.T @ P + P @ H + 1.2 * P).max() < 0
        assert np.linalg.eigvals(G[i]).real.max() < 0


def test_bad_input_names_the_item():
    with pytest.raises(ModelgenError, match="relaxation"):
        pdc.solve_pdc(A35, [B35], relaxation="nope")
    with pytest.raises(ModelgenError, match=r"B\[1\]"):
        pdc.solve_pdc(A35, [np.ones((2, 2))])
    with pytest.raises(ModelgenError, match="gains"):
        pdc.certify_gains(A35, [B35], K_PRINTED[:2])
    with pytest.raises(ModelgenError, match="decay rate"):
        pdc.solve_pdc(A35, [B35], decay_rate=-1.0)
    with pytest.raises(ModelgenError, match="decay rate"):
        pdc.solve_observer(A35, [np.eye(3)], decay_rate=-1.0)


def test_pdc_law_takes_the_gains_at_run_time():
    """gain(x, gains) = sum_i alpha_i(x) K_i and control(x, xr, gains) = -K(x) (x - xr), with
    the gains stacked K_1..K_r as an (r m) x n row-major run-time input; feed-forward adds
    B+ xrdot."""
    from modelgen.analysis.takagi_sugeno import thesis_3_5_fuzzy_model
    from modelgen.codegen.controllers import symbolic_functions

    ts = thesis_3_5_fuzzy_model()
    ctrl = pdc.PDCController(ts, K_PRINTED)
    stacked = ctrl.gain_values().reshape(-1)
    assert np.array_equal(stacked, np.concatenate([k.reshape(-1) for k in K_PRINTED]))
    fns = {f.name: f for f in symbolic_functions(ctrl.functions())}
    assert [a.name for a in fns["control"].inputs] == ["x", "xr", "gains"]
    ff = {f.name: f for f in symbolic_functions(
        pdc.PDCController(ts, feedforward=True).functions())}
    assert [a.name for a in ff["control"].inputs] == ["x", "xr", "xrdot", "gains"]
    f_alpha = sp.lambdify([list(ctrl.x)], list(ts.alpha_exprs))
    rng = np.random.default_rng(5)
    for _ in range(3):
        x, xr, xrdot = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
        K = sum(a * k for a, k in zip(f_alpha(x), K_PRINTED, strict=True))
        got = _lam(fns["gain"])(x, stacked)
        assert np.allclose(got.reshape(2, 3), K, rtol=1e-12)
        assert np.allclose(_lam(fns["control"])(x, xr, stacked), -K @ (x - xr), rtol=1e-12)
        v = np.linalg.lstsq(B35, xrdot, rcond=None)[0]  # B+ xrdot (eq. 3.11)
        assert np.allclose(_lam(ff["control"])(x, xr, xrdot, stacked), -K @ (x - xr) + v,
                           rtol=1e-12)


def _lam(fn):
    """sympy.lambdify of a SymbolicFunction's single output, intermediates substituted."""
    (full,) = fn.expanded_outputs()
    f = sp.lambdify([list(a.flat) for a in fn.inputs], list(full))
    return lambda *args: np.asarray(f(*args), dtype=float)
