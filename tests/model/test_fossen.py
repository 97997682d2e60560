"""fossen_6dof against an independent numerical construction of Fossen's equations."""

import numpy as np
import pytest
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model import fossen
from modelgen.model.catalog import get_model
from modelgen.model.reduce import position_velocity_model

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


def rigid_body_mass(P):
    rg = np.array([P["xg"], P["yg"], P["zg"]])
    Io = np.array(
        [
            [P["Ix"], -P["Ixy"], -P["Ixz"]],
            [-P["Ixy"], P["Iy"], -P["Iyz"]],
            [-P["Ixz"], -P["Iyz"], P["Iz"]],
        ]
    )
    m = P["m"]
    return np.block([[m * np.eye(3), -m * S(rg)], [m * S(rg), Io]])


def diagonal_matrices(P):
    """M_A and D of the catalog's SNAME parameters (diagonal derivatives)."""
    MA = -np.diag([P[n] for n in ("X_udot", "Y_vdot", "Z_wdot", "K_pdot", "M_qdot", "N_rdot")])
    D = -np.diag([P[n] for n in ("X_u", "Y_v", "Z_w", "K_p", "M_q", "N_r")])
    return MA, D


def numeric_rhs(state, tau, tau_e, P, MA=None, D=None):
    """[eta_dot; nu_dot] with M nu_dot = tau + tau_E - C(nu) nu - D nu - g(eta), C by Kirchhoff.

    MA and D default to the diagonal SNAME matrices of P; given, they may be full.
    """
    eta, nu = state[:6], state[6:]
    if MA is None:
        MA, D = diagonal_matrices(P)
    rg = np.array([P["xg"], P["yg"], P["zg"]])
    rb = np.array([P["xb"], P["yb"], P["zb"]])
    M = rigid_body_mass(P) + MA
    # Kirchhoff's equations give the Coriolis-centripetal force of T = nu^T M nu / 2 directly.
    h = M @ nu
    coriolis = np.concatenate(
        [np.cross(nu[3:], h[:3]), np.cross(nu[3:], h[3:]) + np.cross(nu[:3], h[:3])]
    )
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


# -- full (non-diagonal) matrices -----------------------------------------------------------------
def random_full_matrices():
    """A symmetric positive-definite M_A and a dissipative D (x^T D x > 0), both full 6x6."""
    A = rng.normal(0, 1, (6, 6))
    MA = A @ A.T + np.diag(rng.uniform(0.1, 5, 6))
    B = rng.normal(0, 1, (6, 6))
    D = B @ B.T + np.diag(rng.uniform(0.1, 10, 6)) + 0.3 * (B - B.T)
    return MA, D


def exact(a):
    """A numpy matrix as exact SymPy rationals, so that the derivation adds no rounding."""
    return sp.Matrix(a.shape[0], a.shape[1], [sp.Rational(float(x)) for x in a.flat])


def derived_full_rhs(P, MA, D):
    """The derived 6-DOF model for numeric full M_A and D, lambdified in states and forces."""
    values = {fossen.P[n]: sp.Rational(float(v)) for n, v in P.items()}
    eq = fossen.equations_from_matrices(
        fossen.rigid_body_mass().xreplace(values),
        exact(MA),
        exact(D),
        fossen.restoring_forces().xreplace(values),
    )
    model = position_velocity_model(eq, "full")
    assert model.parameters == ()
    args = [*model.states, *model.inputs, *model.disturbances]
    return sp.lambdify(args, list(model.rhs), modules="numpy", cse=True)


def test_full_matrix_model_matches_kirchhoff_construction():
    """Full M_A and D, products of inertia, non-zero r_G and r_B: agreement to 1e-12."""
    worst = 0.0
    for _ in range(4):
        P = random_parameters()
        MA, D = random_full_matrices()
        rhs = derived_full_rhs(P, MA, D)
        for _ in range(5):
            state = np.concatenate(
                [rng.uniform(-5, 5, 3), rng.uniform(-1.2, 1.2, 3), rng.normal(0, 2, 6)]
            )
            tau, tau_e = rng.normal(0, 50, 6), rng.normal(0, 5, 6)
            got = np.array(rhs(*state, *tau, *tau_e), float)
            want = numeric_rhs(state, tau, tau_e, P, MA, D)
            worst = max(worst, np.max(np.abs(got - want) / (1 + np.abs(want))))
    assert worst < 1e-12


def test_coriolis_of_a_full_symmetric_mass_matrix_is_skew_symmetric():
    entries = sp.symbols("a0:21", real=True)
    M = sp.zeros(6, 6)
    upper = [(i, j) for i in range(6) for j in range(i, 6)]
    for entry, (i, j) in zip(entries, upper, strict=True):
        M[i, j] = M[j, i] = entry
    C = fossen.coriolis_from_mass(M)
    assert (C + C.T).expand() == sp.zeros(6, 6)
    nu = sp.Matrix(fossen.NU)
    # nu^T C(nu) nu = 0: the Coriolis-centripetal forces do no work.
    assert sp.expand((nu.T * C * nu)[0]) == 0


def test_equations_reject_a_matrix_that_is_not_6x6():
    with pytest.raises(ModelgenError, match="M_A must be 6x6, got 5x5"):
        fossen.equations_from_matrices(fossen.rigid_body_mass(), sp.eye(5), sp.eye(6))
