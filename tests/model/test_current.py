"""Ocean currents: the relative-velocity form against an independent numpy construction, the
still-water pins of every catalog model and example vehicle, and the one-line errors."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model import fossen
from modelgen.model.catalog import catalog_model_in_current, get_model, model_names
from modelgen.model.current import current_values, parse_current, with_current
from modelgen.model.reduce import position_velocity_model
from modelgen.model.vehicle import is_vehicle_file, read_vehicle

rng = np.random.default_rng(20261222)
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


# -- Fossen's functions, written here from the published equations (Fossen 2021, ch. 2-3) ------
def Smtrx(a):
    """S(a), the cross-product matrix."""
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def Rzyx(phi, theta, psi):
    """R_z(psi) R_y(theta) R_x(phi), written out (Fossen's Rzyx)."""
    cphi, sphi, cth, sth, cpsi, spsi = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                                        np.cos(psi), np.sin(psi))  # fmt: skip
    return np.array([
        [cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth],
        [spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi],
        [-sth, cth * sphi, cth * cphi],
    ])  # fmt: skip


def Tzyx(phi, theta):
    """T(Theta), Euler-angle rates from body rates."""
    sphi, cphi, cth, sth = np.sin(phi), np.cos(phi), np.cos(theta), np.sin(theta)
    return np.array([[1, sphi * sth / cth, cphi * sth / cth], [0, cphi, -sphi],
                     [0, sphi / cth, cphi / cth]])  # fmt: skip


def m2c(M, nu):
    """Fossen's C(nu) of a 6x6 mass matrix (Theorem 3.2: the skew-symmetric parametrisation)."""
    M = (M + M.T) / 2
    nu1, nu2 = nu[:3], nu[3:]
    a = M[:3, :3] @ nu1 + M[:3, 3:] @ nu2
    b = M[3:, :3] @ nu1 + M[3:, 3:] @ nu2
    return np.block([[np.zeros((3, 3)), -Smtrx(a)], [-Smtrx(a), -Smtrx(b)]])


def crb_linear_velocity_independent(m, r_g, I_o, nu):
    """C_RB(nu) parametrised independently of the linear velocity (Fossen 2011 section 3.3): a
    different matrix than m2c(M_RB), the same force, so the comparison tests Property 10.1."""
    w = nu[3:]
    return np.block([[m * Smtrx(w), -m * Smtrx(w) @ Smtrx(r_g)],
                     [m * Smtrx(r_g) @ Smtrx(w), -Smtrx(I_o @ w)]])  # fmt: skip


def gvect(W, B, theta, phi, r_g, r_b):
    """g(eta) for weight W at r_g and buoyancy B at r_b (Fossen's gvect; Fossen 2002 eq. 4.6)."""
    sth, cth, sphi, cphi = np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi)
    return np.array([
        (W - B) * sth,
        -(W - B) * cth * sphi,
        -(W - B) * cth * cphi,
        -(r_g[1] * W - r_b[1] * B) * cth * cphi + (r_g[2] * W - r_b[2] * B) * cth * sphi,
        (r_g[2] * W - r_b[2] * B) * sth + (r_g[0] * W - r_b[0] * B) * cth * cphi,
        -(r_g[0] * W - r_b[0] * B) * cth * sphi - (r_g[1] * W - r_b[1] * B) * sth,
    ])  # fmt: skip


def random_vehicle():
    """A random full-matrix vehicle: r_G, r_B, products of inertia, full M_A and D, |nu| drag."""
    m = rng.uniform(10, 50)
    r_g, r_b = rng.uniform(-0.1, 0.1, 3), rng.uniform(-0.1, 0.1, 3)
    A = rng.normal(0, 0.3, (3, 3))
    I_o = np.diag(rng.uniform(2, 6, 3)) + (A + A.T) / 2
    MRB = np.block([[m * np.eye(3), -m * Smtrx(r_g)], [m * Smtrx(r_g), I_o]])
    A = rng.normal(0, 1, (6, 6))
    MA = A @ A.T + np.diag(rng.uniform(0.1, 5, 6))
    B = rng.normal(0, 1, (6, 6))
    Dl = B @ B.T + np.diag(rng.uniform(0.1, 10, 6)) + 0.3 * (B - B.T)
    Dq = rng.uniform(0.5, 20, 6)  # D_n = diag(Dq |nu_r|)
    W = rng.uniform(200, 400)
    return dict(m=m, r_g=r_g, r_b=r_b, I_o=I_o, MRB=MRB, MA=MA, Dl=Dl, Dq=Dq, W=W,
                B=W * rng.uniform(0.9, 1.1))  # fmt: skip


def reference_rhs(v, state, tau, V_c, beta_c, alpha_c):
    """[eta_dot; nu_dot] from M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r +
    D(nu_r) nu_r + g(eta) = tau: the rigid-body terms in nu itself (no Property 10.1), the current
    from the flow axes, nu_c_dot = [-omega x v_c; 0] for a current constant in NED."""
    eta, nu = state[:6], state[6:]
    phi, theta, psi = eta[3:]
    R = Rzyx(phi, theta, psi)
    v_n = V_c * np.array([np.cos(alpha_c) * np.cos(beta_c), np.sin(beta_c),
                          np.sin(alpha_c) * np.cos(beta_c)])  # fmt: skip
    v_c = R.T @ v_n
    nu_r = nu - np.concatenate([v_c, np.zeros(3)])
    nu_c_dot = np.concatenate([-np.cross(nu[3:], v_c), np.zeros(3)])
    D = v["Dl"] + np.diag(v["Dq"] * np.abs(nu_r))
    force = (tau - crb_linear_velocity_independent(v["m"], v["r_g"], v["I_o"], nu) @ nu
             - m2c(v["MA"], nu_r) @ nu_r - D @ nu_r
             - gvect(v["W"], v["B"], theta, phi, v["r_g"], v["r_b"]))  # fmt: skip
    # M_A nu_r_dot = M_A (nu_dot - nu_c_dot): the added mass moves with the water
    nu_dot = np.linalg.solve(v["MRB"] + v["MA"], force + v["MA"] @ nu_c_dot)
    J = np.block([[R, np.zeros((3, 3))], [np.zeros((3, 3)), Tzyx(phi, theta)]])
    return np.concatenate([J @ nu, nu_dot])


def exact(a):
    """Numbers as exact rationals, so that the derivation adds no rounding."""
    a = np.atleast_2d(a)
    return sp.Matrix(a.shape[0], a.shape[1], [sp.Rational(float(x)) for x in a.flat])


def derived_rhs(v, form="general"):
    """modelgen's 6-DOF model of the vehicle ``v`` in a current, lambdified (states, tau, p)."""
    values = {fossen.P["W"]: exact(v["W"])[0], fossen.P["B"]: exact(v["B"])[0]}
    values.update(
        {fossen.P[n]: exact(x)[0] for n, x in zip(("xg", "yg", "zg"), v["r_g"], strict=True)}
    )
    values.update(
        {fossen.P[n]: exact(x)[0] for n, x in zip(("xb", "yb", "zb"), v["r_b"], strict=True)}
    )
    Dq = sp.diag(*(exact(d)[0] * sp.Abs(n) for d, n in zip(v["Dq"], fossen.NU, strict=True)))
    eq = fossen.equations_from_matrices(
        exact(v["MRB"]), exact(v["MA"]), exact(v["Dl"]) + Dq,
        fossen.restoring_forces().xreplace(values),
    )  # fmt: skip
    model = position_velocity_model(with_current(form)(eq), "current")
    expected = ("V_c", "beta_c", "alpha_c") if form == "general" else ("V_c", "beta_c")
    assert tuple(s.name for s in model.parameters) == expected
    args = [*model.states, *model.inputs, *model.disturbances, *model.parameters]
    return sp.lambdify(args, list(model.rhs), modules="numpy", cse=True)


def random_state():
    return np.concatenate([rng.uniform(-5, 5, 3), rng.uniform(-1.2, 1.2, 3), rng.normal(0, 2, 6)])


@pytest.fixture(scope="module")
def vehicle_and_rhs():
    v = random_vehicle()
    return v, derived_rhs(v)


def test_random_full_matrix_vehicle_in_a_current_matches_the_independent_construction(
    vehicle_and_rhs,
):
    """The done-when test: 1e-12, with the rigid-body terms written in nu by the reference."""
    v, rhs = vehicle_and_rhs
    worst = 0.0
    for _ in range(20):
        state, tau = random_state(), rng.normal(0, 50, 6)
        V_c, beta_c, alpha_c = rng.uniform(0, 2), rng.uniform(-np.pi, np.pi), rng.uniform(-0.5, 0.5)
        got = np.array(rhs(*state, *tau, *np.zeros(6), V_c, beta_c, alpha_c), float)
        want = reference_rhs(v, state, tau, V_c, beta_c, alpha_c)
        worst = max(worst, np.max(np.abs(got - want) / (1 + np.abs(want))))
    assert worst < 1e-12


def test_a_current_changes_the_motion_and_still_water_is_zero_speed(vehicle_and_rhs):
    v, rhs = vehicle_and_rhs
    state, tau = random_state(), rng.normal(0, 50, 6)
    still = np.array(rhs(*state, *tau, *np.zeros(6), 0.0, 0.3, 0.2), float)
    moving = np.array(rhs(*state, *tau, *np.zeros(6), 1.0, 0.3, 0.2), float)
    assert np.allclose(still, reference_rhs(v, state, tau, 0, 0, 0), rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(moving - still)) > 1e-2


def simulator_horizontal_rhs(v, state, tau, V_c, beta_c):
    """The Python Vehicle Simulator's yaw-only current: nu_c = V_c [cos(beta_c - psi),
    sin(beta_c - psi), 0], nu_c_dot = [r v_c, -r u_c, 0, ...], all in nu_r (its dynamics())."""
    eta, nu = state[:6], state[6:]
    phi, theta, psi = eta[3:]
    u_c, v_c = V_c * np.cos(beta_c - psi), V_c * np.sin(beta_c - psi)
    nu_r = nu - np.array([u_c, v_c, 0, 0, 0, 0])
    nu_c_dot = np.array([nu[5] * v_c, -nu[5] * u_c, 0, 0, 0, 0])
    D = v["Dl"] + np.diag(v["Dq"] * np.abs(nu_r))
    C = m2c(v["MRB"], nu_r) + m2c(v["MA"], nu_r)
    g = gvect(v["W"], v["B"], theta, phi, v["r_g"], v["r_b"])
    nu_dot = nu_c_dot + np.linalg.solve(v["MRB"] + v["MA"], tau - C @ nu_r - D @ nu_r - g)
    R = Rzyx(phi, theta, psi)
    J = np.block([[R, np.zeros((3, 3))], [np.zeros((3, 3)), Tzyx(phi, theta)]])
    return np.concatenate([J @ nu, nu_dot])


def test_horizontal_form_is_the_simulators_and_the_general_one_when_level(vehicle_and_rhs):
    """Level (phi = theta = 0) the two nu_c agree; their rates agree when p = q = 0 as well (the
    general form's heave rate q u_c - p v_c is what the yaw-only form leaves out)."""
    v, general = vehicle_and_rhs
    horizontal = derived_rhs(v, "horizontal")
    for _ in range(10):
        state, tau = random_state(), rng.normal(0, 50, 6)
        V_c, beta_c = rng.uniform(0.1, 2), rng.uniform(-np.pi, np.pi)
        got = np.array(horizontal(*state, *tau, *np.zeros(6), V_c, beta_c), float)
        want = simulator_horizontal_rhs(v, state, tau, V_c, beta_c)
        assert np.max(np.abs(got - want) / (1 + np.abs(want))) < 1e-12
        b = np.array(general(*state, *tau, *np.zeros(6), V_c, beta_c, 0.0), float)
        assert np.max(np.abs(got - b)) > 1e-3  # tilted, they differ
        state[[3, 4, 9, 10]] = 0.0  # level, no roll or pitch rate
        a = np.array(horizontal(*state, *tau, *np.zeros(6), V_c, beta_c), float)
        b = np.array(general(*state, *tau, *np.zeros(6), V_c, beta_c, 0.0), float)
        assert np.max(np.abs(a - b) / (1 + np.abs(b))) < 1e-12


# -- still water: every catalog model and every example vehicle, symbolically --------------------
def same_model(a, b) -> bool:
    """The same states, inputs, disturbances, outputs and f, G, E, h, with V_c = 0."""
    still = {s: 0 for s in fossen.CURRENT}
    rest = tuple(s for s in a.parameters if s not in still)
    if (a.states, a.inputs, a.disturbances, a.outputs, rest) != (
        b.states, b.inputs, b.disturbances, b.outputs, b.parameters,
    ):  # fmt: skip
        return False
    return all(
        sp.expand(x - y) == 0
        for mat, ref in ((a.f, b.f), (a.G, b.G), (a.E, b.E), (a.h, b.h))
        for x, y in zip(mat.xreplace(still), ref, strict=True)
    )


@pytest.mark.parametrize("name", model_names())
@pytest.mark.parametrize("form", ["general", "horizontal"])
def test_every_catalog_model_in_still_water_is_todays(name, form):
    base = get_model(name)
    if base.name.startswith("auv_body_3dof"):  # body frame keeping the heading: no psi state
        with pytest.raises(ModelgenError, match="depends on psi.*frame position-velocity"):
            catalog_model_in_current(name, form)
        return
    model = catalog_model_in_current(name, form)
    assert {"V_c", "beta_c"} <= {s.name for s in model.parameters}
    assert same_model(model, base)


def example_choices():
    for path in sorted(p for p in EXAMPLES.glob("*.toml") if is_vehicle_file(p)):
        vehicle = read_vehicle(path)
        for choice in vehicle.models:
            yield pytest.param(path, choice.name, id=f"{path.stem}#{choice.name}")


@pytest.mark.filterwarnings("ignore::modelgen.model.vehicle.TrimWarning")
@pytest.mark.parametrize(("path", "name"), list(example_choices()))
def test_every_example_vehicle_model_in_still_water_is_todays(path, name):
    """Each model of each example file, derived in a current, is at V_c = 0 the same model
    derived without one (fins, refused under a current, left out of both)."""
    vehicle = read_vehicle(path)
    choice = next(c for c in vehicle.models if c.name == name)

    def derived(current):
        chosen = dataclasses.replace(choice, current=current, fins=())
        return dataclasses.replace(vehicle, models=(chosen,)).model(name)

    keeps_angle = any(d in choice.dofs for d in ("p", "q", "r"))
    if choice.frame == "body" and keeps_angle:
        with pytest.raises(ModelgenError, match="frame position-velocity or earth"):
            derived("general")
        return
    assert same_model(derived("general"), derived(None))
    if not choice.fins and choice.current is None:  # today's model itself, as the file gives it
        assert same_model(derived("general"), vehicle.model(name))


# -- values and one-line errors ----------------------------------------------------------------
def test_current_values_convert_degrees_and_refuse_bad_input():
    assert current_values(0.5, 90) == (0.5, math.pi / 2)
    assert current_values(0.5, 1.0, "rad") == (0.5, 1.0)
    assert parse_current("0.1,180") == (0.1, math.pi)
    for args, message in [
        ((-0.1, 0), "speed must be finite and >= 0"),
        ((math.inf, 0), "speed must be finite"),
        ((math.nan, 0), "speed must be finite"),
        ((0.1, math.nan), "direction must be finite"),
        ((0.1, 0, "m/s"), "unit must be an angle unit"),
        (("fast", 0), "speed must be a number"),
    ]:
        with pytest.raises(ValueError, match=message):
            current_values(*args)
    for text in ("0.1", "0.1,2,3", "a,b", "-1,0", "1,nan"):
        with pytest.raises(ModelgenError, match="^--current"):
            parse_current(text)


# -- the vehicle file: current_model and coriolis -------------------------------------------------
THESIS = (EXAMPLES / "thesis_auv.toml").read_text()
SIX_DOF = (
    'description = "Fossen\'s 6-DOF model of the thesis AUV, states [eta, nu] (thesis eq. 2.5)"'
)


def vehicle_with(tmp_path, lines: str) -> Path:
    """The thesis AUV with ``lines`` added to its first model's table (thesis_6dof)."""
    assert SIX_DOF in THESIS
    path = tmp_path / "v.toml"
    path.write_text(THESIS.replace(SIX_DOF + "\n", SIX_DOF + "\n" + lines + "\n", 1))
    return path


def line_of(path: Path, needle: str) -> int:
    return next(i for i, line in enumerate(path.read_text().splitlines(), 1) if needle in line)


MUNK = [[4, 0], [0, 4], [4, 2], [2, 4], [5, 0], [0, 5], [5, 1], [1, 5]]


@pytest.mark.filterwarnings("ignore::modelgen.model.vehicle.TrimWarning")
@pytest.mark.parametrize(
    ("choice", "drop"),
    [("rigid-body", "all"), ("none", "C"), (MUNK, MUNK)],
    ids=["rigid-body", "none", "munk-list"],
)
def test_coriolis_choice_drops_exactly_the_chosen_terms(tmp_path, choice, drop):
    """The numeric C(nu) of the file's 6-DOF model against m2c written here: C_RB + C_A with
    C_A zeroed entirely, everything zeroed, or the listed C_A entries zeroed."""
    text = f"coriolis = {choice!r}".replace("'", '"') if isinstance(choice, str) else (
        f"coriolis = {choice}"
    )  # fmt: skip
    vehicle = read_vehicle(vehicle_with(tmp_path, text))
    fm = vehicle.matrices("thesis_6dof")
    nu = rng.normal(0, 1, 6)
    point = dict(zip(fossen.VELOCITY_NAMES, nu, strict=True))
    got = fm.at(point, vehicle.values).numeric()["C"]
    symbols = {fossen.symbol(k): sp.Rational(repr(v)) for k, v in vehicle.values.items()}
    MRB = np.array(vehicle.M_RB.xreplace(symbols), float)
    MA = np.array(vehicle.M_A.xreplace(symbols), float)
    C_A = m2c(MA, nu)
    if drop == "all":
        C_A[:] = 0
    elif drop != "C":
        for i, j in drop:
            C_A[i, j] = 0
    want = np.zeros((6, 6)) if drop == "C" else m2c(MRB, nu) + C_A
    assert np.max(np.abs(got - want)) < 1e-12
    assert any("coriolis" in a for a in fm.assumptions)


@pytest.mark.parametrize(
    ("lines", "key", "message"),
    [
        ('current_model = "sideways"', "current_model", "must be one of general, horizontal"),
        ('coriolis = "some"', "coriolis", "must be one of full, rigid-body, none"),
        ("coriolis = [[6, 0]]", "coriolis", "0-based indices 0..5"),
        ("coriolis = [[1, 2], [1, 2]]", "coriolis", "names an entry twice"),
        ('dofs = ["u", "v", "r"]\nframe = "body"\ncurrent_model = "general"', "current_model",
         "depends on psi"),
    ],
)  # fmt: skip
def test_bad_current_or_coriolis_is_one_line_naming_file_line_and_key(tmp_path, lines, key,
                                                                      message):  # fmt: skip
    path = vehicle_with(tmp_path, lines)
    with pytest.raises(ModelgenError) as err:
        read_vehicle(path)
    text = str(err.value)
    assert "\n" not in text and message in text
    assert text.startswith(f"{path}:{line_of(path, key + ' =')}: models.thesis_6dof.{key}:")


def test_a_body_frame_model_without_an_angle_may_carry_a_current(tmp_path):
    path = vehicle_with(tmp_path, 'dofs = ["u", "w"]\nframe = "body"\ncurrent_model = "general"')
    model = read_vehicle(path).model("thesis_6dof")
    assert [s.name for s in model.states] == ["u", "w"]
    assert {"V_c", "beta_c", "alpha_c"} <= {s.name for s in model.parameters}
