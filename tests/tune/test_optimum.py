"""The tuner finds a known optimum: the toy PD's gains minimising a quadratic cost whose value
is computed here in closed form (a Lyapunov equation), independently of the tuner's loop."""

import numpy as np
import scipy.linalg as sl
import scipy.optimize as so

# thesis-5.7's parameters (modelgen/model/params): the x axis is (m - X_udot) x'' = X_u x' + X
M, X_U, TAU, W = 4.28 - 0.5, -0.05, 0.05, 0.1


def closed_form_cost(kp: float, kd: float) -> float:
    """int_0^inf p^2 + v^2 + W u^2 dt from p = 1 for u = -kp p + kd f, f' = (-v - f)/TAU."""
    A = np.array([[0, 1, 0], [-kp / M, X_U / M, kd / M], [0, -1 / TAU, -1 / TAU]])
    if np.max(np.linalg.eigvals(A).real) >= 0:
        return np.inf
    c = np.array([-kp, 0, kd])
    P = sl.solve_continuous_lyapunov(A.T, -(np.diag([1.0, 1.0, 0.0]) + W * np.outer(c, c)))
    return float(P[0, 0])


def test_the_toy_pd_is_tuned_to_the_closed_form_optimum(toy_spec):
    from modelgen.tune.optimise import run_tune

    best = so.minimize(lambda k: closed_form_cost(*np.exp(k)), np.log([1.0, 1.0]),
                       method="Nelder-Mead", options={"xatol": 1e-9, "fatol": 1e-12})  # fmt: skip
    kp, kd = np.exp(best.x)
    result = run_tune(toy_spec(budget=96, seed=0))
    tuned = result.best["fields"]
    # the cost is flat at its minimum (10 % off a gain costs 0.5 % more): the tolerance is
    # 0.5 % of the cost (the 12 s horizon and the 2 ms sampled-data loop differ by < 0.1 %),
    # and 10 % on each gain
    assert abs(result.best["train"]["objective"] / best.fun - 1) < 5e-3
    assert abs(tuned["kp"] / kp - 1) < 0.1
    assert abs(tuned["kd"] / kd - 1) < 0.1
    # and the start (kp = kd = 1) was well away from it
    assert result.initial["train"]["objective"] > 1.2 * best.fun
