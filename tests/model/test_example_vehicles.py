"""The published example vehicles: allocation as published, plausible linearised modes."""

import tomllib
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from modelgen.model.vehicle import read_vehicle

BLUEROV = Path(__file__).resolve().parents[2] / "examples" / "bluerov2_heavy.toml"
DATA = tomllib.loads(BLUEROV.read_text())

#: The thrust configuration matrix as printed by von Benzon et al. (2022), to four digits.
PUBLISHED_T = [
    [0.7071, 0.7071, -0.7071, -0.7071, 0, 0, 0, 0],
    [-0.7071, 0.7071, -0.7071, 0.7071, 0, 0, 0, 0],
    [0, 0, 0, 0, -1, -1, -1, -1],
    [0, 0, 0, 0, 0.218, 0.218, -0.218, -0.218],
    [0, 0, 0, 0, 0.12, -0.12, 0.12, -0.12],
    [-0.1888, 0.1888, 0.1888, -0.1888, 0, 0, 0, 0],
]


@pytest.fixture(scope="module")
def bluerov():
    return read_vehicle(BLUEROV)


@pytest.fixture(scope="module")
def body_4dof(bluerov):
    return bluerov.model("bluerov2_body_4dof")


def test_bluerov_allocation_matrix_is_the_published_one(bluerov):
    T = np.array(bluerov.allocation_matrix(), float)
    np.testing.assert_allclose(T, PUBLISHED_T, atol=5e-5)


def eigenvalues(model, values, u0):
    point = {s: 0 for s in (*model.states, *model.inputs)}
    point[model.states[0]] = u0
    A = model.rhs.jacobian(list(model.states)).xreplace(values).xreplace(point)
    return np.linalg.eigvals(np.array(A, float))


def coefficients():
    """Mass and damping per DOF straight from the file (u, v, w, r)."""
    MA = np.diag(DATA["added_mass"]["M_A"]["value"])
    DL = np.diag(DATA["damping"]["D_l"]["value"])
    quad = DATA["damping"]["quadratic"]["value"]
    m, Iz = DATA["rigid_body"]["m"]["value"], DATA["rigid_body"]["inertia"]["value"][2][2]
    return m, Iz, MA, DL, quad


@pytest.mark.parametrize("u0", [0.0, 0.5])
def test_bluerov_surge_and_heave_modes_are_damped_as_the_coefficients_say(bluerov, body_4dof, u0):
    values = {s: bluerov.values[s.name] for s in body_4dof.parameters}
    got = eigenvalues(body_4dof, values, u0)
    m, _, MA, DL, quad = coefficients()
    # d/du of -(d_u + d_uu |u|) u at u0 is -(d_u + 2 d_uu |u0|); heave is linear at w = 0.
    surge = -(DL[0] + 2 * quad[0] * abs(u0)) / (m + MA[0])
    heave = -DL[2] / (m + MA[2])
    for want in (surge, heave):
        assert np.min(np.abs(got - want)) < 1e-9
    assert surge < 0 and heave < 0


def test_bluerov_sway_yaw_is_marginal_in_hover_and_a_munk_saddle_at_cruise(bluerov, body_4dof):
    """The source gives no linear sway or yaw damping: at hover the sway and yaw modes are 0;
    at cruise the Munk moment (Y_vdot - X_udot) u v couples them into a saddle,
    lambda^2 = u0^2 (m + A11)(A22 - A11) / ((m + A22)(Iz + A66))."""
    values = {s: bluerov.values[s.name] for s in body_4dof.parameters}
    m, Iz, MA, _, _ = coefficients()
    hover = eigenvalues(body_4dof, values, 0.0)
    assert np.sum(np.abs(hover) < 1e-12) == 2 and np.max(hover.real) <= 1e-12
    u0 = 0.5
    lam = u0 * np.sqrt((m + MA[0]) * (MA[1] - MA[0]) / ((m + MA[1]) * (Iz + MA[5])))
    cruise = eigenvalues(body_4dof, values, u0)
    for want in (lam, -lam):
        assert np.min(np.abs(cruise - want)) < 1e-9


def test_bluerov_models_take_the_eight_thruster_forces(bluerov, body_4dof):
    assert [s.name for s in body_4dof.inputs] == [f"T{i}" for i in range(1, 9)]
    assert sp.Matrix(body_4dof.G).shape == (4, 8)


# -- BlueROV2 with Wu's (2018) coefficients: linear damping in every DOF -------------------------
WU = BLUEROV.parent / "bluerov2_wu2018.toml"
WU_DATA = tomllib.loads(WU.read_text())


@pytest.fixture(scope="module")
def wu():
    vehicle = read_vehicle(WU)
    return vehicle, vehicle.model("bluerov2_wu_body_4dof")


def wu_coefficients():
    """m, Iz and per DOF u, v, w, r: added mass A = -X_udot, ..., damping d = -X_u, ...,
    quadratic d2 = -X_u|u|, ..., straight from the file."""
    rb, am = WU_DATA["rigid_body"], WU_DATA["added_mass"]["derivatives"]
    dm = WU_DATA["damping"]["derivatives"]
    pick = lambda table, names: np.array([-table[n]["value"] for n in names])  # noqa: E731
    A = pick(am, ["X_udot", "Y_vdot", "Z_wdot", "N_rdot"])
    d = pick(dm, ["X_u", "Y_v", "Z_w", "N_r"])
    d2 = pick(dm, ["X_u|u|", "Y_v|v|", "Z_w|w|", "N_r|r|"])
    return rb["m"]["value"], rb["inertia"]["value"][2][2], A, d, d2


def test_wu_bluerov_hover_modes_are_all_damped(wu):
    vehicle, model = wu
    values = {s: vehicle.values[s.name] for s in model.parameters}
    m, Iz, A, d, _ = wu_coefficients()
    want = -d / (np.array([m, m, m, Iz]) + A)  # each DOF on its own: -d_i / (m_i + A_i)
    got = eigenvalues(model, values, 0.0)
    np.testing.assert_allclose(np.sort(got.real), np.sort(want), rtol=1e-12)
    assert np.all(want < 0) and np.allclose(got.imag, 0)


def test_wu_bluerov_sway_yaw_turns_into_a_munk_saddle_above_a_few_cm_per_s(wu):
    """Linear damping holds the Munk moment (A22 - A11) u v only while
    d_v d_r > u^2 (m + A11)(A22 - A11): up to u_c = 6 cm/s with N_r = -0.07 N m s."""
    vehicle, model = wu
    values = {s: vehicle.values[s.name] for s in model.parameters}
    m, Iz, A, d, d2 = wu_coefficients()
    u_c = np.sqrt(d[1] * d[3] / ((m + A[0]) * (A[1] - A[0])))
    assert 0.05 < u_c < 0.07
    for u0, stable in ((0.5 * u_c, True), (2 * u_c, False), (0.5, False)):
        M = np.diag([m + A[1], Iz + A[3]])
        K = np.array([[-d[1], -(m + A[0]) * u0], [-(A[1] - A[0]) * u0, -d[3]]])
        sway_yaw = np.linalg.eigvals(np.linalg.solve(M, K))
        surge = -(d[0] + 2 * d2[0] * u0) / (m + A[0])
        got = eigenvalues(model, values, u0)
        for want in (*sway_yaw, surge):
            assert np.min(np.abs(got - want)) < 1e-9
        assert (np.max(got.real) < 0) == stable
