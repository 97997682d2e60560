"""A vehicle file's values: any unit pint knows, expressions over [constants], and per-model
overrides; each reads as the plain SI file it stands for, and each mistake is one line."""

import warnings
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model.fossen import symbol
from modelgen.model.params import load_parameter_set, parameters_for
from modelgen.model.vehicle import read_vehicle

ROOT = Path(__file__).resolve().parents[2]
THESIS = (ROOT / "examples" / "thesis_auv.toml").read_text()
REMUS = (ROOT / "examples" / "remus100.toml").read_text()
MASS = 'm = { value = 4.28, unit = "kg" }'
WEIGHT = 'W = { value = 41.9868, unit = "N" }'
R_B = 'r_B = { value = [0.0, 0.0, -0.01], unit = "m" }'
INERTIA = "inertia = { value = [[0.02, 0.0, 0.0], [0.0, 0.04, 0.0], [0.0, 0.0, 0.04]], unit = "


def write(tmp_path: Path, text: str, *edits: tuple[str, str], name="v.toml") -> Path:
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / name
    path.write_text(text)
    return path


def line_of(path: Path, needle: str) -> int:
    return next(i for i, line in enumerate(path.read_text().splitlines(), 1) if needle in line)


def test_a_file_in_grams_centimetres_and_kilogram_force_reads_as_the_si_file(tmp_path):
    si = read_vehicle(write(tmp_path, THESIS, name="si.toml")).values
    other = write(
        tmp_path,
        THESIS,
        (MASS, 'm = { value = 4280, unit = "g" }'),
        (R_B, 'r_B = { value = [0, 0, -1], unit = "cm" }'),
        (INERTIA + '"kg m^2"', INERTIA.replace("0.02", "2e5").replace("0.04", "4e5") + '"g cm^2"'),
        (WEIGHT, 'W = { value = "41.9868/9.80665", unit = "kgf" }'),
    )
    assert read_vehicle(other).values == si  # exact: each value rounded once, from the exact one


def test_expressions_of_constants_give_the_numbers_they_stand_for(tmp_path):
    si = read_vehicle(write(tmp_path, THESIS, name="si.toml")).values
    path = write(
        tmp_path,
        THESIS,
        ("[rigid_body]", '[constants]\nmass = 4.28\ng = 9.81\nh = "mass*g"\n\n[rigid_body]'),
        (MASS, 'm = { value = "mass", unit = "kg" }'),
        (WEIGHT, 'W = { value = "h", unit = "N" }'),
        ('B = { value = 41.9868, unit = "N" }', 'B = { value = "mass*g", unit = "N" }'),
        (R_B, 'r_B = { value = [0, "0", "-1/100"], unit = "m" }'),
    )
    values = read_vehicle(path).values
    assert values == si
    assert "mass" not in values and "h" not in values  # constants are not model parameters


def test_a_fin_coefficient_per_degree_is_converted_to_per_radian(tmp_path):
    base = read_vehicle(write(tmp_path, REMUS, name="si.toml")).values["Y_uudr"]
    old = f'Y = {{ value = {base!r}, unit = "kg/m/rad" }}'
    path = write(tmp_path, REMUS, (old, f'Y = {{ value = "{base!r}*pi/180", unit = "kg/m/deg" }}'))
    assert read_vehicle(path).values["Y_uudr"] == base


@pytest.mark.parametrize(
    "old, new, key, message",
    [
        (MASS, 'm = { value = 4.28, unit = "kgs" }', "rigid_body.m", "unknown unit 'kgs'"),
        (MASS, 'm = { value = 4.28, unit = "lbf" }', "rigid_body.m",
         "unit 'lbf' does not match the quantity (expected 'kg')"),
        (MASS, 'm = { value = "rho*4", unit = "kg" }', "rigid_body.m", "undeclared name 'rho'"),
        (MASS, 'm = { value = "4.28/(1-1)", unit = "kg" }', "rigid_body.m",
         "is undefined (division by zero?)"),
        (WEIGHT, 'W = { value = "exp(1000)", unit = "N" }', "rigid_body.W", "is not finite"),
        (R_B, 'r_B = { value = [0, 0, "open(1)"], unit = "m" }', "rigid_body.r_B",
         "unknown function 'open'"),
        ("[rigid_body]", '[constants]\nrho = "1/0"\n[rigid_body]', "constants.rho", "is undefined"),
    ],
)  # fmt: skip
def test_a_bad_unit_or_expression_is_one_line_with_file_line_and_key(
    tmp_path, old, new, key, message
):
    path = write(tmp_path, THESIS, (old, new))
    with pytest.raises(ModelgenError) as err:
        read_vehicle(path)
    line = line_of(path, new.splitlines()[1] if "\n" in new else new)
    text = str(err.value)
    assert text.startswith(f"{path}:{line}: {key}: ") and message in text and "\n" not in text


# -- [models.NAME.overrides] ----------------------------------------------------------------------
VARIANTS = """
[models.damped_6dof]
description = "the 6-DOF model with ten times the surge damping and no Y_rdot coupling"

[models.damped_6dof.overrides]
X_u = "-10*0.05"
Y_rdot = 0
"""
#: The thesis file with an added-mass coupling Y_rdot (M_A[1][5] = M_A[5][1] = -Y_rdot).
COUPLED = (("[0.0, 0.22, 0.0, 0.0,  0.0,  0.0]", "[0.0, 0.22, 0.0, 0.0,  0.0,  0.03]"),
           ("[0.0, 0.0,  0.0, 0.0,  0.0,  0.4]", "[0.0, 0.03, 0.0, 0.0,  0.0,  0.4]"))  # fmt: skip


def test_an_override_changes_one_model_and_a_zero_drops_its_term(tmp_path):
    vehicle = read_vehicle(write(tmp_path, THESIS + VARIANTS, *COUPLED))
    base, variant = vehicle.model("thesis_6dof"), vehicle.model("damped_6dof")
    assert symbol("Y_rdot") in base.parameters and symbol("Y_rdot") not in variant.parameters
    # the variant is the file without the coupling, symbolically
    plain = read_vehicle(write(tmp_path, THESIS, name="plain.toml")).model("thesis_6dof")
    assert sp.simplify(variant.f - plain.f) == sp.zeros(12, 1) and variant.G == plain.G
    # its values: its default parameter set is FILE#MODEL, the other models keep the file's
    assert variant.default_parameter_set == f"{vehicle.path}#damped_6dof"
    assert parameters_for(variant)["X_u"] == -0.5
    assert parameters_for(base)["X_u"] == -0.05 and vehicle.values["X_u"] == -0.05
    assert load_parameter_set(f"{vehicle.path}#damped_6dof").values["Y_rdot"] == 0


def test_an_override_in_a_numeric_model_is_its_value_substituted(tmp_path):
    numeric = '\nparameters = "numeric"\n'
    variant = VARIANTS.replace('coupling"\n', 'coupling"' + numeric)
    vehicle = read_vehicle(write(tmp_path, THESIS + variant, *COUPLED))
    by_hand = THESIS.replace("[0.05, 0.0,", "[0.5, 0.0,", 1) + variant.replace(
        'X_u = "-10*0.05"\n', ""
    )
    changed = read_vehicle(write(tmp_path, by_hand, *COUPLED, name="c.toml"))
    assert vehicle.model("damped_6dof").parameters == ()
    assert vehicle.model("damped_6dof").f == changed.model("damped_6dof").f


@pytest.mark.parametrize(
    "entry, key, message",
    [
        ("X_uu = 1", "models.damped_6dof.overrides.X_uu",
         "'X_uu' is not a parameter of this vehicle (did you mean 'X_u'?)"),
        ("m = -1", "models.damped_6dof.overrides.m", "mass must be > 0, got -1"),
        ("X_udot = 10", "models.damped_6dof.overrides",
         "M = M_RB + M_A is not positive definite"),
        ('X_u = { value = -1, unit = "kg" }', "models.damped_6dof.overrides.X_u",
         "unit 'kg' does not match the quantity (expected 'kg/s')"),
        ('X_u = "-c"', "models.damped_6dof.overrides.X_u", "undeclared name 'c'"),
    ],
)  # fmt: skip
def test_a_bad_override_is_one_line_with_file_line_and_key(tmp_path, entry, key, message):
    path = write(tmp_path, THESIS + VARIANTS.replace('X_u = "-10*0.05"', entry), *COUPLED)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ModelgenError) as err:
            read_vehicle(path)
    line = line_of(path, entry if key.endswith(entry.split()[0]) else "damped_6dof.overrides]")
    text = str(err.value)
    assert text.startswith(f"{path}:{line}: {key}: ") and message in text and "\n" not in text


def test_an_override_with_a_unit_is_converted(tmp_path):
    entry = 'X_u = { value = -500, unit = "g/s" }'
    path = write(tmp_path, THESIS + VARIANTS.replace('X_u = "-10*0.05"', entry), *COUPLED)
    assert np.isclose(load_parameter_set(f"{path}#damped_6dof").values["X_u"], -0.5, rtol=0)
