"""Vehicle files: the thesis AUV reproduces the catalog, full matrices match Kirchhoff, bad input
is one line naming the file and the key."""

import re
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model
from modelgen.model.params import PhysicalityWarning
from modelgen.model.sources import split_model_reference
from modelgen.model.vehicle import load_vehicle, read_vehicle
from tests.model.test_fossen import numeric_rhs, random_full_matrices, random_parameters

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "thesis_auv.toml"
THESIS_TEXT = EXAMPLE.read_text()

#: The example's models and the catalog models they must reproduce.
REPRODUCES = {
    "thesis_6dof": "fossen_6dof",
    "thesis_earth_4dof": "auv_earth_4dof",
    "thesis_earth_4dof_full": "auv_earth_4dof_full",
    "thesis_lateral_2dof": "auv_lateral_2dof",
}
MATHEMATICS = ("states", "inputs", "disturbances", "parameters", "f", "G", "E", "h", "units")


@pytest.fixture(scope="module")
def thesis():
    return read_vehicle(EXAMPLE)


@pytest.mark.parametrize("mine", REPRODUCES)
def test_thesis_auv_file_reproduces_the_catalog_model(thesis, mine):
    model, catalog = thesis.model(mine), get_model(REPRODUCES[mine])
    for part in MATHEMATICS:
        assert getattr(model, part) == getattr(catalog, part), part


def test_values_are_minus_the_matrix_entries_in_sname_convention(thesis):
    data = tomllib.loads(THESIS_TEXT)
    MA, DL = data["added_mass"]["M_A"]["value"], data["damping"]["D_l"]["value"]
    assert thesis.values["X_udot"] == -MA[0][0]
    assert thesis.values["N_rdot"] == -MA[5][5]
    assert thesis.values["Y_v"] == -DL[1][1]
    assert thesis.values["zb"] == data["rigid_body"]["r_B"]["value"][2]


def test_first_model_is_the_default_and_a_hash_selects_another():
    assert load_vehicle(EXAMPLE).name == "thesis_6dof"
    assert split_model_reference(f"{EXAMPLE}#thesis_lateral_2dof") == (
        str(EXAMPLE),
        "thesis_lateral_2dof",
    )
    assert split_model_reference("fossen_6dof") == ("fossen_6dof", None)


# -- full matrices, against the independent construction of test_fossen -------------------------
def _matrix_text(A: np.ndarray) -> str:
    return "[" + ", ".join("[" + ", ".join(repr(float(x)) for x in row) + "]" for row in A) + "]"


def full_vehicle_text(P: dict, MA: np.ndarray, D: np.ndarray) -> str:
    I_o = np.array(
        [
            [P["Ix"], -P["Ixy"], -P["Ixz"]],
            [-P["Ixy"], P["Iy"], -P["Iyz"]],
            [-P["Ixz"], -P["Iyz"], P["Iz"]],
        ]
    )
    return f"""
[vehicle]
name = "random_full"
[rigid_body]
m = {{ value = {P["m"]!r}, unit = "kg" }}
inertia = {{ value = {_matrix_text(I_o)}, unit = "kg m^2", about = "origin" }}
r_G = {{ value = [{P["xg"]!r}, {P["yg"]!r}, {P["zg"]!r}], unit = "m" }}
r_B = {{ value = [{P["xb"]!r}, {P["yb"]!r}, {P["zb"]!r}], unit = "m" }}
W = {{ value = {P["W"]!r}, unit = "N" }}
B = {{ value = {P["B"]!r}, unit = "N" }}
[added_mass]
M_A = {{ value = {_matrix_text(MA)}, unit = ["kg", "kg m", "kg m^2"] }}
[damping]
D_l = {{ value = {_matrix_text(D)}, unit = ["N s/m", "N s", "N m s"] }}
[models.full]
parameters = "numeric"
"""


def test_full_matrix_vehicle_file_matches_kirchhoff_construction(tmp_path):
    path = tmp_path / "full.toml"
    worst = 0.0
    rng = np.random.default_rng(16)
    for _ in range(3):
        P = random_parameters()
        MA, D = random_full_matrices()
        MA = (MA + MA.T) / 2  # exactly symmetric in floating point
        path.write_text(full_vehicle_text(P, MA, D))
        model = load_vehicle(path)
        want = lambda x, tau, tau_e: numeric_rhs(x, tau, tau_e, P, MA, D)  # noqa: B023, E731
        worst = max(worst, worst_error(model, want, rng, 5))
    assert worst < 1e-12


def worst_error(model, want, rng, points: int) -> float:
    """The worst relative error of the 6-DOF ``model``'s rhs against ``want(x, tau, tau_E)`` at
    random states, forces and disturbances."""
    args = [*model.states, *model.inputs, *model.disturbances]
    rhs = sp.lambdify(args, list(model.rhs), modules="numpy", cse=True)
    worst = 0.0
    for _ in range(points):
        state = np.concatenate(
            [rng.uniform(-5, 5, 3), rng.uniform(-1.2, 1.2, 3), rng.normal(0, 2, 6)]
        )
        tau, tau_e = rng.normal(0, 50, 6), rng.normal(0, 5, 6)
        got = np.array(rhs(*state, *tau, *tau_e), float)
        expected = want(state, tau, tau_e)
        worst = max(worst, np.max(np.abs(got - expected) / (1 + np.abs(expected))))
    return worst


def test_inertia_about_the_cg_is_moved_to_the_origin(tmp_path):
    text = THESIS_TEXT.replace("r_G = { value = [0.0, 0.0, 0.0]", "r_G = { value = [0.1, 0.0, 0.0]")
    at_origin = read_vehicle(_write(tmp_path, text))
    at_cg = read_vehicle(_write(tmp_path, text.replace('about = "origin"', 'about = "cg"')))
    # Huygens-Steiner: moving r_G = (0.1, 0, 0) off adds m * 0.1^2 to Iy and Iz, nothing to Ix.
    m = at_cg.values["m"]
    assert at_cg.values["Ix"] == pytest.approx(at_origin.values["Ix"])
    assert at_cg.values["Iy"] == pytest.approx(at_origin.values["Iy"] + m * 0.1**2)
    assert at_cg.values["Iz"] == pytest.approx(at_origin.values["Iz"] + m * 0.1**2)


def test_a_zero_cross_term_is_a_structural_zero_and_a_non_zero_one_a_parameter(tmp_path):
    text = THESIS_TEXT.replace(
        "[0.0, 0.22, 0.0, 0.0,  0.0,  0.0]", "[0.0, 0.22, 0.0, 0.0,  0.0,  0.03]"
    ).replace("[0.0, 0.0,  0.0, 0.0,  0.0,  0.4]", "[0.0, 0.03, 0.0, 0.0,  0.0,  0.4]")
    vehicle = read_vehicle(_write(tmp_path, text))
    assert vehicle.values["Y_rdot"] == -0.03
    assert "X_vdot" not in vehicle.values
    assert vehicle.M_A[1, 5] == vehicle.M_A[5, 1] == -sp.Symbol("Y_rdot", real=True)
    # A2 (symmetry about three planes) removes the cross term again.
    assert "Y_rdot" not in {s.name for s in vehicle.model("thesis_earth_4dof").parameters}


# -- bad input: one line naming the file and the key ---------------------------------------------
def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "vehicle.toml"
    path.write_text(text)
    return path


BAD = {
    "non-symmetric M_A": (
        ("[0.0, 0.22, 0.0, 0.0,  0.0,  0.0]", "[0.0, 0.22, 0.0, 0.0,  0.0,  0.03]"),
        "added_mass.M_A",
        "must be symmetric: entry [1][5] = 0.03 but [5][1] = 0",
    ),
    "5x5 matrix": (
        ("    [0.0, 0.0,  0.0, 0.0,  0.0,  0.4],\n", ""),
        "added_mass.M_A",
        "must be 6x6 matrix, got 5 rows",
    ),
    "kg for an inertia": (
        ('unit = "kg m^2", about', 'unit = "kg", about'),
        "rigid_body.inertia",
        "unit 'kg' does not match the quantity (expected 'kg m^2')",
    ),
    "keeps a DOF it assumes zero": (
        ('dofs = ["u", "w"]', 'dofs = ["u", "w", "p"]'),
        "models.thesis_lateral_2dof.dofs",
        "keeps p, which assumption A3 sets to zero",
    ),
    "unknown key": (
        ("[added_mass]\n", "[added_mass]\nM_AA = 1\n"),
        "added_mass.M_AA",
        "unknown key",
    ),
    "vehicle name not an identifier": (
        ('name = "thesis_auv"', 'name = "thesis auv"'),
        "vehicle.name",
        "'thesis auv' must be a letter followed by letters, digits or underscores",
    ),
    "unknown assumption": (
        ('assumptions = ["A1", "A2", "A3", "A4"]\ndofs = ["u", "w"]',
         'assumptions = ["A1", "A5"]\ndofs = ["u", "w"]'),
        "models.thesis_lateral_2dof.assumptions",
        "'A5' is not one of A1, A2, A3, A4",
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", BAD)
def test_bad_input_is_one_line_naming_file_and_key(tmp_path, case):
    (old, new), key, message = BAD[case]
    assert old in THESIS_TEXT
    path = _write(tmp_path, THESIS_TEXT.replace(old, new, 1))
    with pytest.raises(ModelgenError) as err:
        read_vehicle(path)
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(f"{path}:")
    assert f" {key}: " in text
    assert message in text


def unphysical_text() -> tuple[str, float]:
    """The thesis file with N_rdot printed as +0.4 (erratum E2), and M's smallest eigenvalue."""
    text = THESIS_TEXT.replace(
        "[0.0, 0.0,  0.0, 0.0,  0.0,  0.4]", "[0.0, 0.0,  0.0, 0.0,  0.0, -0.4]"
    )
    data = tomllib.loads(text)
    rb = data["rigid_body"]
    M = np.zeros((6, 6))
    M[:3, :3] = rb["m"]["value"] * np.eye(3)  # r_G = 0: M_RB is block diagonal
    M[3:, 3:] = rb["inertia"]["value"]
    M += np.array(data["added_mass"]["M_A"]["value"])
    return text, float(np.min(np.linalg.eigvalsh(M)))


def test_mass_matrix_not_positive_definite_is_an_error(tmp_path):
    text, smallest = unphysical_text()
    path = _write(tmp_path, text)
    with pytest.raises(ModelgenError) as err:
        read_vehicle(path)
    assert str(err.value).startswith(f"{path}:")
    assert "added_mass.M_A: M = M_RB + M_A is not positive definite" in str(err.value)
    assert f"smallest eigenvalue {smallest:.6g}" in str(err.value)


def test_allow_unphysical_turns_it_into_a_warning_naming_the_matrix(tmp_path):
    text, smallest = unphysical_text()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        vehicle = read_vehicle(_write(tmp_path, text), allow_unphysical=True)
    (warning,) = [w for w in caught if issubclass(w.category, PhysicalityWarning)]
    assert "M = M_RB + M_A" in str(warning.message)
    assert f"smallest eigenvalue {smallest:.6g}" in str(warning.message)
    assert vehicle.values["N_rdot"] == 0.4


def test_the_documented_example_is_the_shipped_example():
    doc = (EXAMPLE.parents[1] / "docs" / "vehicle.md").read_text()
    block = re.search(r"```toml\n(.*?)```", doc, re.S)
    assert block, "docs/vehicle.md has no toml example"
    assert block.group(1) == THESIS_TEXT


# -- thrusters -----------------------------------------------------------------------------------
THRUSTERS = """
[thrusters.port]
position = { value = [-0.3, -0.1, 0.0], unit = "m" }
direction = [1.0, 0.0, 0.0]

[thrusters.starboard]
position = { value = [-0.3, 0.1, 0.0], unit = "m" }
direction = [1.0, 0.0, 0.0]

[thrusters.vertical]
position = { value = [0.2, 0.0, 0.05], unit = "m" }
direction = [0.0, 0.6, 0.8]

[models.by_thrusters]
assumptions = ["A1", "A2", "A3", "A4"]
frame = "body"
thrusters = true

[models.by_forces]
assumptions = ["A1", "A2", "A3", "A4"]
frame = "body"
"""


def test_thruster_forces_act_through_the_allocation_matrix(tmp_path):
    vehicle = read_vehicle(_write(tmp_path, THESIS_TEXT + THRUSTERS))
    data = tomllib.loads(THRUSTERS)["thrusters"]
    # tau = T f with column [d; r x d], built here with numpy's cross product.
    T = np.array(
        [
            np.concatenate([t["direction"], np.cross(t["position"]["value"], t["direction"])])
            for t in data.values()
        ]
    ).T
    by_thrusters, by_forces = vehicle.model("by_thrusters"), vehicle.model("by_forces")
    assert [s.name for s in by_thrusters.inputs] == list(data)
    assert [s.name for s in by_forces.inputs] == ["X", "Y", "Z", "N"]
    values = {s: vehicle.values[s.name] for s in by_forces.parameters}
    G_forces = np.array(by_forces.G.xreplace(values), float)
    G_thrusters = np.array(by_thrusters.G.xreplace(values), float)
    kept = [0, 1, 2, 5]  # X, Y, Z, N: A3 drops the roll and pitch moments with their equations
    np.testing.assert_allclose(G_thrusters, G_forces @ T[kept], rtol=1e-14)
    assert by_thrusters.unit_map["vertical"] == "N"


@pytest.mark.parametrize(
    "old, new, key, message",
    [
        ("direction = [0.0, 0.6, 0.8]", "direction = [0.0, 0.6, 0.7]",
         "thrusters.vertical.direction", "must be a unit vector, got length 0.921954"),
        ("thrusters = true", "thrusters = true\ninputs = [\"X\"]",
         "models.by_thrusters.inputs", "with thrusters = true the inputs are the thruster forces"),
        ('position = { value = [0.2, 0.0, 0.05], unit = "m" }',
         'position = { value = [0.2, 0.0, 0.05], unit = "kg" }',
         "thrusters.vertical.position", "unit 'kg' does not match the quantity (expected 'm')"),
        ("[thrusters.port]", "[thrusters.t1]", "thrusters.t1",
         "clashes with the generated code's temporaries"),
    ],
)  # fmt: skip
def test_bad_thruster_input_is_one_line_naming_file_and_key(tmp_path, old, new, key, message):
    path = _write(tmp_path, THESIS_TEXT + THRUSTERS.replace(old, new, 1))
    with pytest.raises(ModelgenError) as err:
        read_vehicle(path)
    text = str(err.value)
    assert "\n" not in text and text.startswith(f"{path}:")
    assert f" {key}: " in text and message in text


#: Found by tests/model/test_parser_fuzz.py: each escaped the reader as another exception, or
#: was rejected without its line. (old, new) text, the key, the message, the reported line's
#: start.
FUZZ_FINDINGS = {
    "an integer too large for a double (OverflowError)": (
        ('m = { value = 4.28, unit = "kg" }', 'm = { value = ' + "9" * 400 + ', unit = "kg" }'),
        "rigid_body.m", "value must be finite, got an integer of 1329 bits", "m = ",
    ),
    # with r_G off the origin and the inertia given about the CG, Huygens-Steiner moves it
    "an inertia moved from the CG that overflows (LinAlgError: no convergence)": (
        ('m = { value = 4.28, unit = "kg" }', 'm = { value = 1e308, unit = "kg" }'),
        ('r_G = { value = [0.0, 0.0, 0.0]', 'r_G = { value = [1e200, 0.0, 0.0]'),
        ('about = "origin"', 'about = "cg"'),
        "rigid_body.inertia", "the inertia tensor about the origin overflows at these values",
        "inertia = ",
    ),
    "a model's description of the wrong type (no line)": (
        ('description = "Earth-frame 2-DOF lateral model (x, z) (thesis eqs. 2.12-2.13)"',
         "description = 1"),
        "models.thesis_lateral_2dof.description", "must be a string", "description = 1",
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", FUZZ_FINDINGS)
def test_the_readers_fuzz_findings_are_one_line_with_the_line(tmp_path, case):
    *edits, key, message, start = FUZZ_FINDINGS[case]
    text = THESIS_TEXT
    for old, new in edits:
        assert old in text
        text = text.replace(old, new, 1)
    path = _write(tmp_path, text)
    with pytest.raises(ModelgenError) as err:
        read_vehicle(path, allow_unphysical=True)
    number = 1 + next(k for k, ln in enumerate(text.splitlines()) if ln.startswith(start))
    line = re.match(rf"{re.escape(str(path))}:(\d+): {re.escape(key)}: (.*)$", str(err.value))
    assert line, str(err.value)
    assert message in line.group(2) and int(line.group(1)) == number


def test_a_mass_near_the_largest_double_is_read(tmp_path):
    """m = 1e308 made (M + M^T) / 2 infinite and LAPACK raise LinAlgError (found by the fuzz
    test); the symmetric part is now taken without overflowing, and M is positive definite."""
    text = THESIS_TEXT.replace(
        'm = { value = 4.28, unit = "kg" }', 'm = { value = 1e308, unit = "kg" }'
    )
    assert read_vehicle(_write(tmp_path, text)).values["m"] == 1e308


def _documented_split():
    """The ``split_rigid_body`` of docs/vehicle.md, run from the docs' own code block."""
    doc = (EXAMPLE.parents[1] / "docs" / "vehicle.md").read_text()
    section = doc.split("### From a 6x6 M_RB to m, r_G and inertia", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    scope: dict = {}
    exec(code, scope)  # noqa: S102 (the repository's own documentation)
    return scope["split_rigid_body"]


def test_the_documented_split_of_a_6x6_M_RB_gives_back_m_r_G_and_the_inertia(tmp_path):
    split = _documented_split()
    P = random_parameters()
    MA, D = random_full_matrices()
    path = tmp_path / "full.toml"
    path.write_text(full_vehicle_text(P, (MA + MA.T) / 2, D))
    vehicle = read_vehicle(path)
    subs = {sp.Symbol(k, real=True): v for k, v in vehicle.values.items()}
    M_RB = np.array(vehicle.M_RB.xreplace(subs).tolist(), dtype=float)
    m, r_G, I_o = split(M_RB)
    assert m == pytest.approx(P["m"])
    np.testing.assert_allclose(r_G, [P["xg"], P["yg"], P["zg"]], rtol=1e-12)
    want = [[P["Ix"], -P["Ixy"], -P["Ixz"]], [-P["Ixy"], P["Iy"], -P["Iyz"]],
            [-P["Ixz"], -P["Iyz"], P["Iz"]]]  # fmt: skip
    np.testing.assert_allclose(I_o, want, rtol=1e-12)
    with pytest.raises(ValueError, match="added mass"):
        split(M_RB - np.diag([0.5, 0, 0, 0, 0, 0]))  # X_udot mixed into the rigid body
