"""Vehicle files with added mass and damping as SNAME derivatives: the same model as the matrices,
quadratic cross, |nu_k| and lift terms as a numpy construction gives them, bad names and units
one line naming the file and the key."""

import re

import numpy as np
import pytest
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.fossen import FORCE_NAMES, VELOCITY_NAMES
from modelgen.model.vehicle import load_vehicle, read_vehicle
from tests.model.test_fossen import numeric_rhs, random_full_matrices, random_parameters
from tests.model.test_vehicle import (
    EXAMPLE,
    MATHEMATICS,
    REPRODUCES,
    THESIS_TEXT,
    full_vehicle_text,
    worst_error,
)

#: The thesis file's [added_mass] and [damping] sections, written as SNAME derivatives
#: (derivative = minus the matrix entry: X_udot = -M_A[0][0], X_u = -D_l[0][0]).
THESIS_DERIVATIVES = """[added_mass.derivatives]
X_udot = { value = -0.5, unit = "kg" }
Y_vdot = { value = -0.22, unit = "kg" }
Z_wdot = { value = -0.3, unit = "kg" }
K_pdot = { value = -0.01, unit = "kg m^2/rad" }
M_qdot = { value = -0.02, unit = "kg m^2" }
N_rdot = { value = -0.4, unit = "kg m^2" }

[damping.derivatives]
X_u = { value = -0.05, unit = "kg/s" }
Y_v = { value = -0.05, unit = "N s/m" }
Z_w = { value = -0.05, unit = "kg/s" }
K_p = { value = -0.05, unit = "N m s" }
M_q = { value = -0.05, unit = "kg m^2/s" }
N_r = { value = -0.05, unit = "kg m^2/s" }

"""


def with_sections(text: str, sections: str) -> str:
    """``text`` with its [added_mass] and [damping] sections replaced by ``sections``."""
    start, end = text.index("[added_mass]"), text.index("[models.")
    return text[:start] + sections + text[end:]


def write(tmp_path, text: str, name: str = "vehicle.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", REPRODUCES)
def test_thesis_auv_as_sname_derivatives_is_the_matrix_file_symbolically(tmp_path, name):
    matrices = read_vehicle(EXAMPLE)
    derivatives = read_vehicle(write(tmp_path, with_sections(THESIS_TEXT, THESIS_DERIVATIVES)))
    assert derivatives.values == matrices.values
    mine, theirs = derivatives.model(name), matrices.model(name)
    for part in MATHEMATICS:
        assert getattr(mine, part) == getattr(theirs, part), part


# -- a full vehicle with quadratic cross, |nu_k| and product terms -------------------------------
def quantity(name: str, value: float, unit: str) -> str:
    return f'"{name}" = {{ value = {float(value)!r}, unit = "{unit}" }}\n'


def quadratic_unit(i: int, j: int, k: int) -> str:
    """Units of force i per nu_j nu_k, mixed blocks as kg (kg/m * m) by the blocks of j and k."""
    rot = (j >= 3) + (k >= 3)
    return [["kg/m", "kg", "kg m"], ["kg", "kg m", "kg m^2"]][i >= 3][rot]


def random_quadratic_terms(rng) -> list[tuple[int, int, int, bool, float]]:
    """Cross-flow terms nu_j |nu_j| for every force, some nu_j |nu_k| and products nu_j nu_k."""
    terms = [(i, j, j, True, -rng.uniform(0.1, 5)) for i in range(6) for j in range(6)]
    for _ in range(8):
        i, j, k = rng.integers(0, 6, 3)
        if j != k:
            terms.append((int(i), int(j), int(k), bool(rng.integers(0, 2)), rng.normal(0, 3)))
    unique = {}
    for i, j, k, absolute, c in terms:  # one coefficient per term (u v and v u are the same)
        unique[(i, *(sorted((j, k)) if not absolute else (j, k)), absolute)] = c
    return [(i, j, k, a, c) for (i, j, k, a), c in unique.items()]


def derivative_sections(MA: np.ndarray, D: np.ndarray, terms) -> str:
    F, V = FORCE_NAMES, VELOCITY_NAMES
    blocks = {(0, 0): ("kg", "kg/s"), (0, 1): ("kg m", "kg m/s"), (1, 1): ("kg m^2", "kg m^2/s")}
    text = "[added_mass.derivatives]\n"
    for i in range(6):
        for j in range(6):
            mass_unit, _ = blocks[tuple(sorted((i >= 3, j >= 3)))]
            text += quantity(f"{F[i]}_{V[j]}dot", -float(MA[i, j]), mass_unit)
    text += "\n[damping.derivatives]\n"
    for i in range(6):
        for j in range(6):
            _, damping_unit = blocks[tuple(sorted((i >= 3, j >= 3)))]
            text += quantity(f"{F[i]}_{V[j]}", -float(D[i, j]), damping_unit)
    for i, j, k, absolute, c in terms:
        name = f"{F[i]}_{V[j]}|{V[k]}|" if absolute else f"{F[i]}_{V[j]}{V[k]}"
        text += quantity(name, float(c), quadratic_unit(i, j, k))
    return text + "\n"


def quadratic_force(nu: np.ndarray, terms) -> np.ndarray:
    """The hydrodynamic force of the quadratic terms, c nu_j |nu_k| or c nu_j nu_k, summed."""
    force = np.zeros(6)
    for i, j, k, absolute, c in terms:
        force[i] += c * nu[j] * (abs(nu[k]) if absolute else nu[k])
    return force


def test_full_sname_vehicle_with_quadratic_terms_matches_numpy_construction(tmp_path):
    rng = np.random.default_rng(1616)
    worst = 0.0
    for trial in range(2):
        P = random_parameters()
        MA, D = random_full_matrices()
        MA = (MA + MA.T) / 2
        terms = random_quadratic_terms(rng)
        text = with_sections(full_vehicle_text(P, MA, D), derivative_sections(MA, D, terms))
        model = load_vehicle(write(tmp_path, text, f"full{trial}.toml"))

        def want(x, tau, tau_e):  # the quadratic terms' force enters beside tau
            return numeric_rhs(x, tau + quadratic_force(x[6:], terms), tau_e, P, MA, D)  # noqa: B023

        worst = max(worst, worst_error(model, want, rng, 4))
    assert worst < 1e-12


def test_quadratic_table_is_the_same_as_its_derivatives(tmp_path):
    Q = np.zeros((6, 6))
    Q[np.diag_indices(6)] = [1.62, 131.0, 131.0, 0.13, 9.4, 9.4]
    Q[1, 5], Q[5, 1] = -0.632, 3.18  # Prestero's Y_r|r| = 0.632 and N_v|v| = -3.18
    rows = ", ".join("[" + ", ".join(repr(float(x)) for x in row) + "]" for row in Q)
    table = THESIS_TEXT.replace(
        "\n# The models,",
        f'quadratic = {{ unit = ["kg/m", "kg m", "kg", "kg m^2"], value = [{rows}] }}\n'
        "\n# The models,",
    )
    names = ["X_u|u|", "Y_v|v|", "Z_w|w|", "K_p|p|", "M_q|q|", "N_r|r|"]
    units = ["kg/m"] * 3 + ["kg m^2"] * 3
    quad = "".join(
        quantity(n, -Q[k, k], u) for k, (n, u) in enumerate(zip(names, units, strict=True))
    )
    quad += quantity("Y_r|r|", 0.632, "kg m/rad^2") + quantity("N_v|v|", -3.18, "kg")
    sections = THESIS_DERIVATIVES.rstrip() + "\n" + quad + "\n"
    by_table = read_vehicle(write(tmp_path, table, "table.toml"))
    by_names = read_vehicle(write(tmp_path, with_sections(THESIS_TEXT, sections), "names.toml"))
    assert by_names.values == by_table.values
    assert by_names.values["N_vv"] == -3.18 and by_names.values["Y_rr"] == 0.632
    assert by_names.model("thesis_6dof").rhs == by_table.model("thesis_6dof").rhs


def test_lift_product_enters_as_the_product_and_low_speed_removes_it(tmp_path):
    sections = THESIS_DERIVATIVES.replace(
        'N_r = { value = -0.05, unit = "kg m^2/s" }\n',
        'N_r = { value = -0.05, unit = "kg m^2/s" }\n"N_uv" = { value = 10.57, unit = "kg" }\n',
    )
    vehicle = read_vehicle(write(tmp_path, with_sections(THESIS_TEXT, sections)))
    u, v = sp.symbols("u v", real=True)
    N_uv = sp.Symbol("N_uv", real=True)
    D = vehicle.D
    assert D[5, 1] == -N_uv * u  # D(nu) nu holds -N_uv u v in the yaw row
    assert vehicle.values["N_uv"] == 10.57
    assert "N_uv" not in {s.name for s in vehicle.model("thesis_earth_4dof").parameters}  # A1


# -- bad input -----------------------------------------------------------------------------------
BAD = {
    "non-symmetric pair": (
        'N_rdot = { value = -0.4, unit = "kg m^2" }\n',
        'N_rdot = { value = -0.4, unit = "kg m^2" }\nY_rdot = { value = 1.93, unit = "kg m" }\n'
        'N_vdot = { value = 1.5, unit = "kg m" }\n',
        "added_mass.derivatives.N_vdot",
        "M_A must be symmetric: N_vdot = 1.5 but Y_rdot = 1.93",
    ),
    "kg for an added inertia": (
        'N_rdot = { value = -0.4, unit = "kg m^2" }',
        'N_rdot = { value = -0.4, unit = "kg" }',
        "added_mass.derivatives.N_rdot",
        "unit 'kg' does not match the quantity (expected 'kg m^2')",
    ),
    "not a derivative": (
        "X_udot =",
        "X_uddot =",
        "added_mass.derivatives.X_uddot",
        "not an added-mass derivative",
    ),
    "a square": (
        'X_u = { value = -0.05, unit = "kg/s" }',
        '"Y_vv" = { value = -1.0, unit = "kg/m" }',
        "damping.derivatives.Y_vv",
        "Y_vv would be a square; write Y_v|v| for v|v|",
    ),
    "one term twice": (
        'X_u = { value = -0.05, unit = "kg/s" }',
        '"Y_uv" = { value = 1.0, unit = "kg/m" }\n"Y_vu" = { value = 2.0, unit = "kg/m" }',
        "damping.derivatives.Y_vu",
        "the same term as Y_uv",
    ),
    "wrong lift unit": (
        'X_u = { value = -0.05, unit = "kg/s" }',
        '"N_uv" = { value = 1.0, unit = "kg/m" }',
        "damping.derivatives.N_uv",
        "unit 'kg/m' does not match the quantity (expected 'kg')",
    ),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_derivative_is_one_line_naming_file_and_key(tmp_path, case):
    old, new, key, message = BAD[case]
    assert old in THESIS_DERIVATIVES
    text = with_sections(THESIS_TEXT, THESIS_DERIVATIVES.replace(old, new, 1))
    path = write(tmp_path, text)
    with pytest.raises(ModelgenError) as err:
        read_vehicle(path)
    text = str(err.value)
    assert "\n" not in text and re.match(rf"{re.escape(str(path))}:\d+: ", text), text
    assert f" {key}: " in text and message in text, text


@pytest.mark.parametrize(
    "sections, key, message",
    [
        ('[added_mass]\nM_A = { value = 1, unit = "kg" }\n' + THESIS_DERIVATIVES,
         "added_mass", "gives both M_A and derivatives"),
        ("[added_mass]\n[damping]\n", "added_mass", "needs one of M_A and derivatives"),
    ],
)  # fmt: skip
def test_added_mass_is_a_matrix_or_derivatives_not_both(tmp_path, sections, key, message):
    path = write(tmp_path, with_sections(THESIS_TEXT, sections))
    with pytest.raises(ModelgenError, match=re.escape(f" {key}: {message}")):
        read_vehicle(path)


def test_a_linear_derivative_besides_the_matrix_is_refused(tmp_path):
    text = THESIS_TEXT.replace(
        "\n# The models,", '\n[damping.derivatives]\nN_v = { value = 0.1, unit = "kg m/s" }\n'
        "\n# The models,",
    )  # fmt: skip
    with pytest.raises(ModelgenError, match="damping.derivatives.N_v: a linear derivative"):
        read_vehicle(write(tmp_path, text))
