"""fossen_6dof against an independent numerical construction of Fossen's equations."""

import numpy as np
import pytest
import sympy as sp

from modelgen.model import fossen
from modelgen.model.catalog import get_model

rng = np.random.default_rng(20261213)


# -- an independent construction, in numpy, from the textbook formulas -------------------------
def S(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def Rzyx(phi, theta, psi):
    def Rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def Ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def Rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    return Rz(psi) @ Ry(theta) @ Rx(phi)


def Tzyx(phi, theta):
    # Euler-angle rates from body rates, by inverting the map from rates to body rates.
    E = np.array(
        [
            [1, 0, -np.sin(theta)],
            [0, np.cos(phi), np.cos(theta) * np.sin(phi)],
            [0, -np.sin(phi), np.cos(theta) * np.cos(phi)],
        ]
    )
    return np.linalg.inv(E)


def numeric_rhs(state, tau, tau_e, P):
    eta, nu = state[:6], state[6:]
    rg = np.array([P["xg"], P["yg"], P["zg"]])
    rb = np.array([P["xb"], P["yb"], P["zb"]])
    Io = np.array(
        [
            [P["Ix"], -P["Ixy"], -P["Ixz"]],
            [-P["Ixy"], P["Iy"], -P["Iyz"]],
            [-P["Ixz"], -P["Iyz"], P["Iz"]],
        ]
    )
    m = P["m"]
    MRB = np.block([[m * np.eye(3), -m * S(rg)], [m * S(rg), Io]])
    MA = -np.diag([P[n] for n in ("X_udot", "Y_vdot", "Z_wdot", "K_pdot", "M_qdot", "N_rdot")])
    M = MRB + MA
    # Kirchhoff's equations give the Coriolis-centripetal force of T = nu^T M nu / 2 directly.
    h = M @ nu
    coriolis = np.concatenate(
        [np.cross(nu[3:], h[:3]), np.cross(nu[3:], h[3:]) + np.cross(nu[:3], h[:3])]
    )
    D = -np.diag([P[n] for n in ("X_u", "Y_v", "Z_w", "K_p", "M_q", "N_r")])
    R = Rzyx(*eta[3:])
    fg = R.T @ np.array([0, 0, P["W"]])
    fb = -R.T @ np.array([0, 0, P["B"]])
    g = -np.concatenate([fg + fb, np.cross(rg, fg) + np.cross(rb, fb)])
    J = np.block([[R, np.zeros((3, 3))], [np.zeros((3, 3)), Tzyx(*eta[3:5])]])
    nu_dot = np.linalg.solve(M, tau + tau_e - coriolis - D @ nu - g)
    return np.concatenate([J @ nu, nu_dot])


def random_parameters():
    P = {
        "m": rng.uniform(10, 50), "xg": rng.uniform(-0.1, 0.1), "yg": rng.uniform(-0.1, 0.1),
        "zg": rng.uniform(-0.1, 0.1), "Ix": rng.uniform(1, 3), "Iy": rng.uniform(3, 6),
        "Iz": rng.uniform(3, 6), "Ixy": rng.uniform(-0.1, 0.1), "Ixz": rng.uniform(-0.1, 0.1),
        "Iyz": rng.uniform(-0.1, 0.1), "W": rng.uniform(200, 400), "xb": rng.uniform(-0.1, 0.1),
        "yb": rng.uniform(-0.1, 0.1), "zb": rng.uniform(-0.2, 0.0),
    }  # fmt: skip
    P["B"] = P["W"] * rng.uniform(0.9, 1.1)
    for n in ("X_udot", "Y_vdot", "Z_wdot", "K_pdot", "M_qdot", "N_rdot"):
        P[n] = -rng.uniform(0.1, 10)
    for n in ("X_u", "Y_v", "Z_w", "K_p", "M_q", "N_r"):
        P[n] = -rng.uniform(0.1, 20)
    return P


@pytest.fixture(scope="module")
def fossen_rhs():
    model = get_model("fossen_6dof")
    args = [*model.states, *model.inputs, *model.disturbances, *model.parameters]
    return model, sp.lambdify(args, list(model.rhs), modules="numpy", cse=True)


def test_fossen_6dof_matches_independent_construction(fossen_rhs):
    model, rhs = fossen_rhs
    worst = 0.0
    for _ in range(25):
        P = random_parameters()
        state = np.concatenate(
            [rng.uniform(-5, 5, 3), rng.uniform(-1.2, 1.2, 3), rng.normal(0, 2, 6)]
        )
        tau, tau_e = rng.normal(0, 50, 6), rng.normal(0, 5, 6)
        got = np.array(rhs(*state, *tau, *tau_e, *(P[s.name] for s in model.parameters)), float)
        want = numeric_rhs(state, tau, tau_e, P)
        worst = max(worst, np.max(np.abs(got - want) / (1 + np.abs(want))))
    assert worst < 1e-9


def test_mass_matrix_is_symmetric_and_coriolis_skew_symmetric():
    M = fossen.rigid_body_mass() + fossen.added_mass()
    assert M == M.T
    C = fossen.coriolis_from_mass(fossen.rigid_body_mass()) + fossen.coriolis_from_mass(
        fossen.added_mass()
    )
    assert sp.simplify(C + C.T) == sp.zeros(6, 6)


def test_J_is_the_printed_rotation_and_attitude_transform():
    phi, theta, psi = rng.uniform(-1.2, 1.2, 3)
    sym = {fossen.symbol("phi"): phi, fossen.symbol("theta"): theta, fossen.symbol("psi"): psi}
    J = np.array(fossen.velocity_transform().subs(sym).evalf(), float)
    np.testing.assert_allclose(J[:3, :3], Rzyx(phi, theta, psi), atol=1e-14)
    np.testing.assert_allclose(J[3:, 3:], Tzyx(phi, theta), atol=1e-12)


def test_quadratic_damping_is_an_option():
    D = fossen.damping(quadratic=True)
    u = fossen.symbol("u")
    assert D[0, 0] == -fossen.P["X_u"] - fossen.P["X_uu"] * sp.Abs(u)
    assert fossen.damping()[0, 0] == -fossen.P["X_u"]
