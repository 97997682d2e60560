"""REMUS 100 (examples/remus100.toml): the derived model reproduces Prestero's (2001) combined
coefficients at cruise, and the linearisation says what the numbers say: directionally unstable."""

from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from modelgen.model.vehicle import read_vehicle

REMUS = Path(__file__).resolve().parents[2] / "examples" / "remus100.toml"
CRUISE = 1.5  # m/s, Prestero's nominal speed

#: Prestero's combined coefficients (his Appendix C, as listed in DSTO-TR-2576), which hold the
#: added-mass (Munk) parts that modelgen derives from M_A itself.
PRESTERO = {
    "m": 30.48, "Iy": 3.45, "Iz": 3.45, "zg": 0.0196, "W": 299.0, "B": 306.0,
    "X_udot": -0.93, "Y_vdot": -35.5, "Z_wdot": -35.5, "M_qdot": -4.88, "N_rdot": -4.88,
    "Y_rdot": 1.93, "N_vdot": 1.93, "Z_qdot": -1.93, "M_wdot": -1.93, "X_uu": -1.62,
    "Y_uv": -28.6, "Y_ur": 5.22, "N_uv": -24.0, "N_ur": -2.0,
    "Z_uw": -28.6, "Z_uq": -5.22, "M_uw": 24.0, "M_uq": -2.0,
}  # fmt: skip


@pytest.fixture(scope="module")
def remus():
    return read_vehicle(REMUS)


def jacobian_at_cruise(vehicle, name: str, u0: float = CRUISE) -> np.ndarray:
    model = vehicle.model(name)
    values = {s: vehicle.values[s.name] for s in model.parameters}
    point = {s: 0 for s in (*model.states, *model.inputs, *model.disturbances)}
    point[sp.Symbol("u", real=True)] = u0
    A = model.rhs.jacobian(list(model.states)).xreplace(values).xreplace(point)
    return np.array(A, float)


def prestero_horizontal(u0: float) -> np.ndarray:
    """Prestero's linearised surge, sway and yaw (x_G = y_G = 0) at u0, states (u, v, r):
    the mass matrix and the forces from his rigid-body equations and combined coefficients."""
    P = PRESTERO
    M = np.array(
        [
            [P["m"] - P["X_udot"], 0, 0],
            [0, P["m"] - P["Y_vdot"], -P["Y_rdot"]],
            [0, -P["N_vdot"], P["Iz"] - P["N_rdot"]],
        ]
    )
    F = u0 * np.array(
        [
            [2 * P["X_uu"], 0, 0],
            [0, P["Y_uv"], P["Y_ur"] - P["m"]],  # - m u r: the rigid body's Coriolis force
            [0, P["N_uv"], P["N_ur"]],
        ]
    )
    return np.linalg.solve(M, F)


def prestero_vertical(u0: float) -> np.ndarray:
    """The same for x, z, theta, u, w, q: r_G = (0, 0, z_G) couples surge and pitch in M, the
    weight and buoyancy give the pitch restoring -z_G W theta and the surge force (B - W) theta."""
    P = PRESTERO
    m, zg = P["m"], P["zg"]
    M = np.array(
        [
            [m - P["X_udot"], 0, m * zg],
            [0, m - P["Z_wdot"], -P["Z_qdot"]],
            [m * zg, -P["M_wdot"], P["Iy"] - P["M_qdot"]],
        ]
    )
    F = np.array(  # columns theta, u, w, q
        [
            [P["B"] - P["W"], 2 * P["X_uu"] * u0, 0, 0],
            [0, 0, P["Z_uw"] * u0, (P["Z_uq"] + m) * u0],  # + m u q: rigid-body Coriolis
            [-zg * P["W"], 0, P["M_uw"] * u0, P["M_uq"] * u0],
        ]
    )
    kinematics = np.zeros((3, 6))
    kinematics[0, 3] = 1  # x_dot = u cos(theta) + w sin(theta)
    kinematics[1, 2], kinematics[1, 4] = -u0, 1  # z_dot = -u sin(theta) + w cos(theta)
    kinematics[2, 5] = 1  # theta_dot = q
    dynamics = np.zeros((3, 6))
    dynamics[:, 2:] = np.linalg.solve(M, F)
    return np.vstack([kinematics, dynamics])


def test_file_values_are_prestero_combined_minus_the_added_mass_parts(remus):
    v = remus.values
    assert v["Y_rdot"] == PRESTERO["Y_rdot"]  # N_vdot = Y_rdot: one symmetric entry
    assert v["N_uv"] == pytest.approx(PRESTERO["N_uv"] - (PRESTERO["Y_vdot"] - PRESTERO["X_udot"]))
    assert v["Y_ur"] == pytest.approx(PRESTERO["Y_ur"] - PRESTERO["X_udot"])


def test_horizontal_plane_linearisation_is_prestero_at_cruise(remus):
    np.testing.assert_allclose(
        jacobian_at_cruise(remus, "remus100_horizontal"), prestero_horizontal(CRUISE), atol=1e-12
    )


def test_vertical_plane_linearisation_is_prestero_at_cruise(remus):
    np.testing.assert_allclose(
        jacobian_at_cruise(remus, "remus100_vertical"), prestero_vertical(CRUISE), atol=1e-12
    )


def test_remus_is_directionally_unstable_at_cruise_as_its_coefficients_say(remus):
    """Sway-yaw is a saddle: the Munk moment (Y_vdot - X_udot) u v = -34.6 u v outweighs the
    stabilising body and fin lift (+10.6 u v), as Y_v N_r - N_v (Y_r - m) < 0 says; surge is
    damped by the axial drag.  The sign of the unstable root does not depend on the speed."""
    A = jacobian_at_cruise(remus, "remus100_horizontal")
    eig = np.sort(np.linalg.eigvals(A).real)
    P = PRESTERO
    criterion = P["Y_uv"] * P["N_ur"] - P["N_uv"] * (P["Y_ur"] - P["m"])
    assert criterion < 0
    assert eig[-1] > 0 and eig[0] < 0
    surge = 2 * P["X_uu"] * CRUISE / (P["m"] - P["X_udot"])
    assert np.min(np.abs(eig - surge)) < 1e-12


def test_vertical_plane_is_stable_slowly_and_an_unstable_oscillation_at_cruise(remus):
    """The pitch restoring z_G W = 5.9 N m holds the Munk pitch moment at low speed only."""
    slow = np.linalg.eigvals(jacobian_at_cruise(remus, "remus100_vertical", 0.5))
    fast = np.linalg.eigvals(jacobian_at_cruise(remus, "remus100_vertical"))
    nonzero = lambda e: e[np.abs(e) > 1e-9]  # noqa: E731 (x and z are integrators)
    assert np.all(nonzero(slow).real < 0)
    assert np.max(nonzero(fast).real) > 0 and np.max(np.abs(nonzero(fast).imag)) > 0


def input_jacobian_at_cruise(vehicle, name: str, u0: float = CRUISE) -> np.ndarray:
    model = vehicle.model(name)
    values = {s: vehicle.values[s.name] for s in model.parameters}
    point = {s: 0 for s in (*model.states, *model.inputs, *model.disturbances)}
    point[sp.Symbol("u", real=True)] = u0
    return np.array(model.rhs.jacobian(list(model.inputs)).xreplace(values).xreplace(point), float)


def test_the_inputs_are_the_propeller_force_and_the_fins_as_prestero_gives_them(remus):
    """B = M^-1 [e_X, (Y_uudr, N_uudr) u0^2] with Prestero's fin coefficients 9.64 and -6.15."""
    P = PRESTERO
    M = np.array(
        [
            [P["m"] - P["X_udot"], 0, 0],
            [0, P["m"] - P["Y_vdot"], -P["Y_rdot"]],
            [0, -P["N_vdot"], P["Iz"] - P["N_rdot"]],
        ]
    )
    fin = np.array([0, 9.64, -6.15]) * CRUISE**2
    want = np.linalg.solve(M, np.column_stack([[1, 0, 0], fin]))
    model = remus.model("remus100_horizontal")
    assert [s.name for s in model.inputs] == ["X", "dr"]
    np.testing.assert_allclose(input_jacobian_at_cruise(remus, "remus100_horizontal"), want,
                               atol=1e-14)  # fmt: skip
    # positive rudder: the tail is pushed to starboard and the nose turns to port (r_dot < 0)
    assert want[2, 1] < 0
