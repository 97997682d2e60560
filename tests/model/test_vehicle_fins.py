"""Control surfaces in vehicle files: a fin deflection delta gives the force c_i u^2 delta in
each row i it names (Prestero's Y_uudr), an input beside the forces or thrusters."""

import re

import numpy as np
import pytest
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.vehicle import read_vehicle
from tests.model.test_vehicle import THESIS_TEXT, THRUSTERS

FINS = """
[fins.dr]
Y = { value = 2.0, unit = "kg/m/rad" }
N = { value = -1.5, unit = "kg/rad" }

[models.finned]
assumptions = ["A2", "A3", "A4"]
frame = "body"
thrusters = true
fins = ["dr"]
"""


def write(tmp_path, text: str):
    path = tmp_path / "vehicle.toml"
    path.write_text(text)
    return path


def test_a_fin_is_an_input_whose_column_is_m_inverse_c_u_squared(tmp_path):
    vehicle = read_vehicle(write(tmp_path, THESIS_TEXT + THRUSTERS + FINS))
    finned, forces = vehicle.model("finned"), vehicle.model("by_forces")
    assert [s.name for s in finned.inputs] == ["port", "starboard", "vertical", "dr"]
    assert finned.unit_map["dr"] == "rad" and vehicle.values["N_uudr"] == -1.5
    u0 = 0.7
    point = {sp.Symbol("u", real=True): u0}
    values = {s: vehicle.values[s.name] for s in (*finned.parameters, *forces.parameters)}
    G_fin = np.array(finned.G.xreplace(values).xreplace(point), float)[:, -1]
    G_tau = np.array(forces.G.xreplace(values), float)  # columns X, Y, Z, N (A3 drops K, M)
    want = G_tau @ np.array([0.0, 2.0, 0.0, -1.5]) * u0**2  # rows X, Y, Z, N of c u^2
    np.testing.assert_allclose(G_fin, want, rtol=1e-14)
    # the thruster columns are those of the thruster model without the fin
    np.testing.assert_allclose(
        np.array(finned.G.xreplace(values).xreplace(point), float)[:, :3],
        np.array(vehicle.model("by_thrusters").G.xreplace(values), float),
        rtol=1e-14,
    )


def test_a_model_without_the_fin_takes_the_file_values_too(tmp_path):
    vehicle = read_vehicle(write(tmp_path, THESIS_TEXT + THRUSTERS + FINS))
    model = vehicle.model("by_forces")
    assert vehicle.parameter_set().vector_for(model)  # N_uudr may be given, unused


@pytest.mark.parametrize(
    "old, new, key, message",
    [
        ('fins = ["dr"]', 'fins = ["rudder"]', "models.finned.fins", "'rudder' is not one of dr"),
        ('frame = "body"\nthrusters = true\nfins',
         'frame = "earth"\nthrusters = true\nfins', "models.finned.fins",
         "fins need u as a state"),
        ('assumptions = ["A2", "A3", "A4"]\nframe = "body"\nthrusters = true\nfins',
         'assumptions = ["A2", "A3", "A4"]\ndofs = ["v", "r"]\nframe = "body"\nthrusters = true'
         "\nfins", "models.finned.fins", "needs the surge speed u"),
        ("[fins.dr]", "[fins.port]", "fins.port", "names no state, force, parameter or thruster"),
        ('N = { value = -1.5, unit = "kg/rad" }', 'N = { value = -1.5, unit = "kg/m" }',
         "fins.dr.N", "unit 'kg/m' does not match the quantity (expected 'kg')"),
        ('Y = { value = 2.0, unit = "kg/m/rad" }\nN = { value = -1.5, unit = "kg/rad" }\n', "",
         "fins.dr", "gives no force"),
    ],
)  # fmt: skip
def test_bad_fin_input_is_one_line_naming_file_and_key(tmp_path, old, new, key, message):
    text = THESIS_TEXT + THRUSTERS + FINS
    assert old in text
    path = write(tmp_path, text.replace(old, new, 1))
    with pytest.raises(ModelgenError) as err:
        read_vehicle(path).model("finned")
    line = str(err.value)
    assert "\n" not in line and re.match(rf"{re.escape(str(path))}:\d+: ", line), line
    assert f" {key}: " in line and message in line, line
