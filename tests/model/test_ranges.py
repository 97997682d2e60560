"""The optional ``[ranges]`` table of spec and vehicle files (the operating box a float build's
accuracy report samples), and where each parameter value is written (file, line, key)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from modelgen.errors import ModelgenError
from modelgen.model.params import load_parameter_set
from modelgen.model.spec import load_spec
from modelgen.model.vehicle import load_vehicle, read_vehicle

REPO = Path(__file__).resolve().parents[2]
LATERAL = REPO / "examples" / "thesis_auv.toml"

SPEC = """\
name = "ranged"
states = ["x", "v"]
inputs = ["f"]
disturbances = ["d"]

[parameters]
k = 2.0
c = { value = 0.5, unit = "kg/s" }

[equations]
x = "v"
v = "f + d - k*x - c*v"

[ranges]
x = [-2.0, 2.0]
f = [0, 10]
"""


def write(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_a_spec_gives_its_ranges_to_the_model_in_file_order(tmp_path):
    model = load_spec(write(tmp_path, SPEC))
    assert model.ranges == (("x", -2.0, 2.0), ("f", 0.0, 10.0))
    # the box is not part of the mathematics: the same model without it hashes the same
    plain = load_spec(write(tmp_path, SPEC.split("[ranges]")[0], "plain.toml"))
    assert plain.ranges == () and plain.content_hash == model.content_hash


BAD_RANGES = {
    "a parameter": ("k = [0, 1]", "'k' is not a state, input or disturbance"),
    "a typo": ("vv = [0, 1]", "(did you mean 'v'?)"),
    "one number": ("v = 3.0", "a range must be [low, high], got a number"),
    "three numbers": ("v = [1, 2, 3]", "a range must be [low, high], got 3 values"),
    "reversed": ("v = [2, 1]", "low <= high, got [2.0, 1.0]"),
    "not finite": ("v = [0, inf]", "value must be finite"),
    "a string": ('v = ["0", 1]', "value must be a number, got a string"),
}


@pytest.mark.parametrize("case", BAD_RANGES)
def test_a_bad_spec_range_is_one_line_naming_file_line_and_key(tmp_path, case):
    entry, message = BAD_RANGES[case]
    path = write(tmp_path, SPEC + entry + "\n")
    line = len(SPEC.splitlines()) + 1
    with pytest.raises(ModelgenError) as err:
        load_spec(path)
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(f"{path}:{line}: [ranges] {entry.split()[0]}: ")
    assert message in text


def test_a_vehicle_range_goes_to_each_model_that_has_the_signal(tmp_path):
    text = LATERAL.read_text() + "\n[ranges]\nu = [0.5, 2.0]\nxdot = [-1, 1]\nX = [-20, 20]\n"
    path = write(tmp_path, text, "vehicle.toml")
    vehicle = read_vehicle(path)
    assert vehicle.ranges == (("u", 0.5, 2.0), ("xdot", -1.0, 1.0), ("X", -20.0, 20.0))
    # the 6-DOF model has u and X; the earth-frame lateral model has xdot and X, not u
    assert load_vehicle(path).ranges == (("u", 0.5, 2.0), ("X", -20.0, 20.0))
    lateral = load_vehicle(path, "thesis_lateral_2dof")
    assert lateral.ranges == (("xdot", -1.0, 1.0), ("X", -20.0, 20.0))


def test_a_bad_vehicle_range_is_one_line_naming_file_line_and_key(tmp_path):
    base = LATERAL.read_text() + "\n[ranges]\n"
    path = write(tmp_path, base + "m = [1, 2]\n", "vehicle.toml")
    with pytest.raises(ModelgenError) as err:
        read_vehicle(path)
    line = len(base.splitlines()) + 1
    assert str(err.value).startswith(f"{path}:{line}: ranges.m: 'm' is not a state, input")


def test_vehicle_values_know_the_line_and_key_that_give_them():
    pset = load_parameter_set(str(REPO / "examples" / "remus100.toml"))
    lines = (REPO / "examples" / "remus100.toml").read_text().splitlines()

    def line_of(prefix: str) -> int:
        return next(k for k, text in enumerate(lines, 1) if text.startswith(prefix))

    path = REPO / "examples" / "remus100.toml"
    assert pset.where("m") == f"{path}:{line_of('m = ')}: rigid_body.m"
    assert pset.where("Iz") == f"{path}:{line_of('inertia = ')}: rigid_body.inertia"
    drag, fin, cross = line_of('"X_u|u|"'), line_of("Y = "), line_of("Y_rdot")
    assert pset.where("X_uu") == f"{path}:{drag}: damping.derivatives.X_u|u|"
    assert pset.where("Y_uudr") == f"{path}:{fin}: fins.dr.Y"
    # N_vdot and Y_rdot give the same entry of M_A: the first of them is named
    assert pset.where("Y_rdot") == f"{path}:{cross}: added_mass.derivatives.Y_rdot"


def test_spec_and_parameter_file_values_know_their_lines(tmp_path):
    spec = load_parameter_set(str(write(tmp_path, SPEC)))
    assert spec.where("c") == f"{tmp_path / 'spec.toml'}:8: parameters.c"
    plain = write(tmp_path, "name = 'set'\n[parameters]\nm = 1.0\nIz = { value = 2.0 }\n", "s.toml")
    assert load_parameter_set(str(plain)).where("Iz") == f"{plain}:4: parameters.Iz"
