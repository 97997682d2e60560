"""The CLI takes a vehicle file (or FILE.toml#MODEL) wherever it takes a model name or spec."""

import json
import subprocess
import tomllib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from modelgen.cli import main
from tests.codegen.conftest import STRICT_FLAGS, require_compiler
from tests.model.test_remus100 import CRUISE, prestero_horizontal

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "thesis_auv.toml"
LATERAL = f"{EXAMPLE}#thesis_lateral_2dof"


def run(*args):
    return CliRunner().invoke(main, list(args))


def test_show_gives_the_vehicle_model_with_the_file_values():
    result = run("show", LATERAL, "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["name"] == "thesis_lateral_2dof"
    assert data["inputs"] == ["X", "Z"]
    M_A = tomllib.loads(EXAMPLE.read_text())["added_mass"]["M_A"]["value"]
    assert data["parameters"]["X_udot"] == -M_A[0][0]


def test_linearize_accepts_a_vehicle_model():
    result = run("linearize", LATERAL, "--at", "xdot=0.5", "--json")
    assert result.exit_code == 0, result.output
    assert len(json.loads(result.stdout)["A"]) == 4


def test_an_unknown_model_of_a_vehicle_file_is_one_line():
    result = run("show", f"{EXAMPLE}#nope")
    assert result.exit_code != 0
    assert result.output.strip().count("\n") == 0
    assert "no model 'nope'" in result.output and "thesis_lateral_2dof" in result.output


@pytest.fixture
def unphysical(tmp_path):
    path = tmp_path / "auv.toml"
    text = EXAMPLE.read_text()
    path.write_text(
        text.replace("[0.0, 0.0,  0.0, 0.0,  0.0,  0.4]", "[0.0, 0.0,  0.0, 0.0,  0.0, -0.4]")
    )
    return f"{path}#thesis_lateral_2dof", path


def test_bad_vehicle_file_exits_non_zero_with_one_line_naming_file_and_key(unphysical):
    ref, path = unphysical
    result = run("show", ref)
    assert result.exit_code != 0
    lines = result.output.strip().splitlines()
    assert len(lines) == 1
    assert str(path) in lines[0] and "added_mass.M_A" in lines[0]
    assert "not positive definite" in lines[0]


def test_allow_unphysical_warns_and_goes_on(unphysical):
    ref, _ = unphysical
    result = run("show", ref, "--allow-unphysical", "--json")
    assert result.exit_code == 0, result.output
    assert "warning" in result.stderr and "M = M_RB + M_A" in result.stderr


def test_build_writes_strict_c99_for_a_vehicle_model(tmp_path):
    require_compiler("gcc")
    result = run("build", "--model", LATERAL, "--out", str(tmp_path))
    assert result.exit_code == 0, result.output
    src = tmp_path / "thesis_lateral_2dof"
    cmd = [
        "gcc",
        *STRICT_FLAGS,
        "-c",
        str(src / "thesis_lateral_2dof.c"),
        "-o",
        str(tmp_path / "m.o"),
    ]
    subprocess.run(cmd, check=True, capture_output=True)


def test_build_of_a_missing_vehicle_file_names_it():
    result = run("build", "--model", "missing.toml#thesis_6dof", "--out", "/nonexistent")
    assert result.exit_code != 0
    assert "spec file 'missing.toml' does not exist" in result.output


def test_a_thruster_direction_that_is_not_a_unit_vector_exits_non_zero(tmp_path):
    path = tmp_path / "auv.toml"
    thruster = '\n[thrusters.aft]\nposition = { value = [-0.3, 0, 0], unit = "m" }\n'
    path.write_text(EXAMPLE.read_text() + thruster + "direction = [2.0, 0.0, 0.0]\n")
    result = run("show", str(path))
    assert result.exit_code != 0
    (line,) = result.output.strip().splitlines()
    assert str(path) in line and "thrusters.aft.direction: must be a unit vector" in line


@pytest.mark.parametrize(
    "vehicle, name",
    [
        ("bluerov2_heavy.toml", "bluerov2_6dof"),
        ("bluerov2_heavy.toml", "bluerov2_body_4dof"),
        ("remus100.toml", "remus100_6dof"),  # its horizontal model: tests/verify/
    ],
)
def test_build_writes_strict_c99_for_the_published_vehicles(tmp_path, vehicle, name):
    require_compiler("gcc")
    result = run("build", "--model", f"{EXAMPLE.parent / vehicle}#{name}", "--out", str(tmp_path))
    assert result.exit_code == 0, result.output
    src = tmp_path / name / f"{name}.c"
    cmd = ["gcc", *STRICT_FLAGS, "-c", str(src), "-o", str(tmp_path / "m.o")]
    subprocess.run(cmd, check=True, capture_output=True)


def test_linearize_takes_a_reduced_model_whose_file_has_cross_terms():
    """The REMUS file gives Z_qdot, N_v|v|, ... that its horizontal model drops: still valid."""
    remus = EXAMPLE.parent / "remus100.toml"
    result = run("linearize", f"{remus}#remus100_horizontal", "--at", f"u={CRUISE}", "--json")
    assert result.exit_code == 0, result.output
    A = np.array(json.loads(result.stdout)["A"], float)
    np.testing.assert_allclose(A, prestero_horizontal(CRUISE), atol=1e-12)


def test_show_of_a_vehicle_out_of_trim_warns_one_line_per_finding_and_still_shows(tmp_path):
    path = tmp_path / "auv.toml"
    path.write_text(EXAMPLE.read_text().replace("B = { value = 41.9868", "B = { value = 43.0"))
    result = run("show", f"{path}#thesis_lateral_2dof")
    assert result.exit_code == 0, result.output
    line = next(n for n, t in enumerate(path.read_text().splitlines(), 1) if t.startswith("B ="))
    assert result.stderr.splitlines() == [
        f"modelgen: warning: {path}:{line}: rigid_body.B: out of trim at rest: net Z (heave force) "
        "= W - B = -1.0132 N (g(0) has 1.0132; W != B: buoyant, it rises)"
    ]
    assert "thesis_lateral_2dof" in result.stdout


def test_a_vehicle_declared_trimmed_but_out_of_trim_is_one_line_and_nothing_shown(tmp_path):
    path = tmp_path / "auv.toml"
    text = EXAMPLE.read_text().replace("B = { value = 41.9868", "B = { value = 43.0")
    path.write_text(text.replace('name = "thesis_auv"', 'name = "thesis_auv"\ntrimmed = true'))
    result = run("show", f"{path}#thesis_lateral_2dof")
    assert result.exit_code == 1
    assert result.stdout == ""
    line = next(n for n, t in enumerate(path.read_text().splitlines(), 1) if t.startswith("B ="))
    assert result.stderr.startswith(f"modelgen: error: {path}:{line}: rigid_body.B: [vehicle] trim")
    assert result.stderr.count("\n") == 1


@pytest.mark.parametrize(
    "old, new, key, message",
    [
        ('m = { value = 4.28, unit = "kg" }', 'm = { value = 4.28, unit = "kgs" }',
         "rigid_body.m", "unknown unit 'kgs'"),
        ('W = { value = 41.9868, unit = "N" }', 'W = { value = 41.9868, unit = "kgf/s" }',
         "rigid_body.W", "unit 'kgf/s' does not match the quantity (expected 'N')"),
        ('m = { value = 4.28, unit = "kg" }', 'm = { value = "4.28*rho", unit = "kg" }',
         "rigid_body.m", "undeclared name 'rho'"),
        ('m = { value = 4.28, unit = "kg" }', 'm = { value = "4.28/0", unit = "kg" }',
         "rigid_body.m", "is undefined (division by zero?)"),
        ('W = { value = 41.9868, unit = "N" }', 'W = { value = "10**400", unit = "N" }',
         "rigid_body.W", "is not finite"),
    ],
)  # fmt: skip
def test_a_bad_unit_or_value_is_one_line_and_the_build_writes_nothing(
    tmp_path, old, new, key, message
):
    path = tmp_path / "auv.toml"
    path.write_text(EXAMPLE.read_text().replace(old, new))
    line = next(i for i, t in enumerate(path.read_text().splitlines(), 1) if new in t)
    out = tmp_path / "gen"
    result = run("build", "--model", f"{path}#thesis_lateral_2dof", "--out", str(out))
    assert result.exit_code == 1
    (text,) = result.output.strip().splitlines()
    assert f"{path}:{line}: {key}: " in text and message in text
    assert not out.exists()


def test_a_variant_of_one_file_linearizes_with_its_overrides(tmp_path):
    """[models.NAME.overrides] X_u = ten times the file's: the surge mode is ten times faster."""
    text = EXAMPLE.read_text()
    lateral = text[text.index("[models.thesis_lateral_2dof]") :]
    variant = lateral.replace("thesis_lateral_2dof]", "damped_lateral]")
    path = tmp_path / "auv.toml"
    path.write_text(f'{text}\n{variant}\n[models.damped_lateral.overrides]\nX_u = "10*-0.05"\n')
    a_base, a_variant = (
        json.loads(run("linearize", f"{path}#{m}", "--json").stdout)["A"]
        for m in ("thesis_lateral_2dof", "damped_lateral")
    )
    surge = 2  # states x, z, xdot, zdot
    assert a_variant[surge][surge] == pytest.approx(10 * a_base[surge][surge], rel=1e-12)
    assert a_base[surge][surge] == pytest.approx(-0.05 / (4.28 + 0.5), rel=1e-12)
    assert a_variant[3] == a_base[3]  # heave untouched
    # the variant's values are a parameter set of their own: FILE#MODEL
    base, variant_set = f"{path}#thesis_lateral_2dof", f"{path}#damped_lateral"
    by_params = run("linearize", base, "--params", variant_set, "--json")
    assert json.loads(by_params.stdout)["A"] == a_variant
