"""examples/torpedo.toml: Fossen's torpedo written with the simulator's constructor formulas as
expressions and units, no precomputed number; every derived number matches the same formulas
evaluated here with numpy, and the derived 6-DOF model matches Kirchhoff's equations."""

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from modelgen.model.fossen import symbol
from modelgen.model.vehicle import read_vehicle
from tests.model.test_fossen import S, numeric_rhs, rigid_body_mass

FILE = Path(__file__).resolve().parents[2] / "examples" / "torpedo.toml"

# The constructor's constants: Fossen's Python Vehicle Simulator, vehicles/torpedo.py
# (torpedo.__init__) and lib/actuator.py (fin), github.com/cybergalactic/PythonVehicleSimulator
# at c717e07. SI units; the fin angles in degrees about x (0: port, 90: bottom).
RHO, G, L, DIAM, ZG = 1026.0, 9.81, 1.6, 0.19, 0.02
CD, R44 = 0.42, 0.3
T_SURGE, T_SWAY, T_YAW, ZETA_ROLL, ZETA_PITCH = 20.0, 20.0, 1.0, 0.3, 0.8
S_FIN, CL_RUDDER, CL_STERN, C_FIN = 0.00665, 0.5, 0.7, 0.1
FINS = {"dr_top": (270, CL_RUDDER), "dr_bottom": (90, CL_RUDDER), "ds_star": (180, CL_STERN),
        "ds_port": (0, CL_STERN)}  # fmt: skip
#: Every number the file may hold: the constants above (0.7: S is 70 % of L diam; 19 cm and
#: 2 cm are DIAM and ZG) and the formulas' own small integers.
ALLOWED = {RHO, G, L, 19, CD, R44, T_SURGE, T_SWAY, T_YAW, ZETA_ROLL, ZETA_PITCH, S_FIN,
           CL_RUDDER, CL_STERN, C_FIN, 0.7, *(a for a, _ in FINS.values()),
           0, 1, 2, 3, 4, 5}  # fmt: skip


def simulator():
    """The constructor's formulas (Fossen 2021, section 8.4.2), written out with numpy."""
    a, b = L / 2, DIAM / 2
    m = 4 / 3 * np.pi * RHO * a * b**2
    Ix, Iy = 2 / 5 * m * b**2, 1 / 5 * m * (a**2 + b**2)
    H = np.block([[np.eye(3), S([0, 0, ZG]).T], [np.zeros((3, 3)), np.eye(3)]])
    MRB = H.T @ np.diag([m, m, m, Ix, Iy, Iy]) @ H  # about the CO
    e = np.sqrt(1 - (b / a) ** 2)
    log = np.log((1 + e) / (1 - e))
    alpha0 = 2 * (1 - e**2) / e**3 * (0.5 * log - e)
    beta0 = 1 / e**2 - (1 - e**2) / (2 * e**3) * log
    k1, k2 = alpha0 / (2 - alpha0), beta0 / (2 - beta0)
    kp = e**4 * (beta0 - alpha0) / ((2 - e**2) * (2 * e**2 - (2 - e**2) * (beta0 - alpha0)))
    MA = np.diag([m * k1, m * k2, m * k2, R44 * Ix, kp * Iy, kp * Iy])
    M = MRB + MA
    W = m * G
    w_roll, w_pitch = np.sqrt(W * ZG / M[3, 3]), np.sqrt(W * ZG / M[4, 4])
    D = np.diag(
        [
            M[0, 0] / T_SURGE,
            M[1, 1] / T_SWAY,
            M[2, 2] / T_SWAY,
            M[3, 3] * 2 * ZETA_ROLL * w_roll,
            M[4, 4] * 2 * ZETA_PITCH * w_pitch,
            M[5, 5] / T_YAW,
        ]
    )  # fmt: skip  (at rest: exp(-3 U_r) = 1)
    area = 0.7 * L * DIAM
    CD0 = CD * np.pi * b**2 / area
    fins = {}
    for name, (angle, CL) in FINS.items():
        phi = np.deg2rad(angle)
        f = 0.5 * RHO * S_FIN * CL  # per u^2 and rad of deflection
        F = np.array([0, np.sin(phi) * f, -np.cos(phi) * f])
        R = np.array([-a, C_FIN * np.cos(phi), C_FIN * np.sin(phi)])
        fins[name] = np.concatenate([F, np.cross(R, F)])
    return dict(m=m, W=W, MRB=MRB, MA=MA, M=M, D=D, X_uu=-0.5 * RHO * area * CD0, fins=fins)


@pytest.fixture(scope="module")
def torpedo():
    return read_vehicle(FILE), simulator()


def test_the_file_holds_no_precomputed_number():
    data = tomllib.loads(FILE.read_text())
    numbers = []

    def walk(value):
        if isinstance(value, dict):
            for k, v in value.items():
                if k not in ("note", "unit"):  # text, and powers of units
                    walk(v)
        elif isinstance(value, list):
            for v in value:
                walk(v)
        elif isinstance(value, str):
            numbers.extend(float(x) for x in re.findall(r"(?<![\w.])\d+(?:\.\d+)?", value))
        elif isinstance(value, int | float) and not isinstance(value, bool):
            numbers.append(float(value))

    walk({k: v for k, v in data.items() if k not in ("vehicle", "models")})
    assert numbers and set(numbers) <= ALLOWED, set(numbers) - ALLOWED
    assert any(isinstance(v, str) for v in data["constants"].values())  # expressions
    assert data["constants"]["diam"]["unit"] == "cm" and data["constants"]["top"]["unit"] == "deg"


def test_the_mass_matrix_is_the_simulators(torpedo):
    vehicle, sim = torpedo
    subs = {symbol(k): v for k, v in vehicle.values.items()}
    M = np.array((vehicle.M_RB + vehicle.M_A).xreplace(subs).tolist(), dtype=float)
    np.testing.assert_allclose(M, sim["M"], rtol=1e-14, atol=1e-14 * np.abs(sim["M"]).max())
    assert vehicle.values["m"] == pytest.approx(sim["m"], rel=1e-15)
    assert vehicle.values["W"] == vehicle.values["B"] == pytest.approx(sim["W"], rel=1e-15)
    assert vehicle.values["zg"] == ZG


def test_the_damping_and_the_parasitic_drag_are_the_simulators(torpedo):
    vehicle, sim = torpedo
    subs = {symbol(k): v for k, v in vehicle.values.items()}
    at_rest = {symbol(n): 0 for n in "uvwpqr"}
    D = np.array(vehicle.D.xreplace(subs).xreplace(at_rest).tolist(), dtype=float)
    np.testing.assert_allclose(D, sim["D"], rtol=1e-14, atol=0)
    assert vehicle.values["X_uu"] == pytest.approx(sim["X_uu"], rel=1e-14)


def test_the_fin_forces_are_the_simulators_with_sin_of_pi_exactly_zero(torpedo):
    vehicle, sim = torpedo
    for fin in vehicle.fins:
        got = np.zeros(6)
        for row, parameter in fin.coefficients:
            got[row] = vehicle.values[parameter]
        np.testing.assert_allclose(got, sim["fins"][fin.name], rtol=1e-14, atol=1e-15)
    # numpy's sin(pi) is 1.2e-16; the file's exact expression gives 0
    assert vehicle.values["Y_uuds_star"] == 0 and vehicle.values["Z_uudr_top"] == 0


def test_the_derived_6dof_model_is_kirchhoffs_equations_of_the_simulators_matrices(torpedo):
    vehicle, sim = torpedo
    model = vehicle.model("torpedo_6dof")
    assert model.parameters == () and [s.name for s in model.inputs] == [
        "propeller", *FINS]  # fmt: skip
    rhs = sp.lambdify([*model.states, *model.inputs, *model.disturbances], list(model.rhs))
    rng = np.random.default_rng(34)
    inertia = dict(Ix=sim["MRB"][3, 3], Iy=sim["MRB"][4, 4], Iz=sim["MRB"][5, 5])
    P = dict(m=sim["m"], xg=0, yg=0, zg=ZG, xb=0, yb=0, zb=0, W=sim["W"], B=sim["W"], Ixy=0,
             Ixz=0, Iyz=0, **inertia)  # fmt: skip
    np.testing.assert_allclose(rigid_body_mass(P), sim["MRB"], rtol=1e-15, atol=1e-15)
    for _ in range(5):
        state = rng.uniform(-0.5, 0.5, 12)
        state[6] += 1.5  # cruising
        thrust, *deflections = rng.uniform(-0.2, 0.2, 5)
        u = state[6]
        tau = np.array([thrust, 0, 0, 0, 0, 0])
        tau += sum(d * u**2 * sim["fins"][n] for n, d in zip(FINS, deflections, strict=True))
        D = sim["D"] + np.diag([-sim["X_uu"] * abs(u), 0, 0, 0, 0, 0])
        want = numeric_rhs(state, tau, np.zeros(6), P, sim["MA"], D)
        got = np.array(rhs(*state, thrust, *deflections, *np.zeros(6)), dtype=float)
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-12)


def test_a_variant_drops_the_parasitic_drag_by_an_override(torpedo):
    vehicle, _ = torpedo
    base, linear = vehicle.model("torpedo_horizontal"), vehicle.model("torpedo_horizontal_linear")
    assert symbol("X_uu") in base.parameters and symbol("X_uu") not in linear.parameters
    assert set(linear.parameters) == set(base.parameters) - {symbol("X_uu")}
