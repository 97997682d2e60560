"""Parameter sets: thesis sets reproduced as printed, with warnings; user sets checked."""

import pytest

from modelgen.errors import ModelgenError
from modelgen.model.catalog import get_model
from modelgen.model.params import (
    PhysicalityWarning,
    load_parameter_set,
    parameter_set_names,
    parameters_for,
    physical_violations,
)


def test_shipped_sets():
    assert {"thesis-5.7", "thesis-appD"} <= set(parameter_set_names())


def test_erratum_e2_section_5_7_is_printed_with_negative_yaw_inertia():
    with pytest.warns(PhysicalityWarning, match="Iz - N_rdot"):
        pset = load_parameter_set("thesis-5.7")
    assert pset.values["Iz"] - pset.values["N_rdot"] == pytest.approx(0.04 - 0.4)
    assert "Iz - N_rdot" in physical_violations(pset.values)
    # as printed, untouched
    assert pset.values["X_udot"] == 0.5 and pset.values["X_u"] == -0.05
    assert pset.values["W"] - pset.values["B"] == 0.0


def test_erratum_e3_e4_appendix_d_buoyancy_and_damping_signs():
    with pytest.warns(PhysicalityWarning) as record:
        pset = load_parameter_set("thesis-appD")
    text = str(record[0].message)
    assert "B > W" in text and "injects energy" in text
    assert pset.values["W"] - pset.values["B"] == pytest.approx(41.95)
    assert {"X_u", "N_r"} <= set(physical_violations(pset.values))


def write_set(tmp_path, body):
    path = tmp_path / "mine.toml"
    path.write_text('name = "mine"\n[parameters]\n' + body)
    return path


def test_unphysical_user_set_is_an_error_unless_allowed(tmp_path):
    path = write_set(tmp_path, "m = 1.0\nX_udot = 2.0\n")
    with pytest.raises(ModelgenError, match=r"m - X_udot = 1 - 2 = -1 must be > 0"):
        load_parameter_set(path)
    with pytest.warns(PhysicalityWarning):
        assert load_parameter_set(path, allow_unphysical=True).values["X_udot"] == 2.0


def test_physical_user_set_loads_silently(tmp_path, recwarn):
    path = write_set(tmp_path, 'm = { value = 30.0, unit = "kg" }\nX_udot = -1.5\nX_u = -3\n')
    assert load_parameter_set(path).values == {"m": 30.0, "X_udot": -1.5, "X_u": -3.0}
    assert not [w for w in recwarn if issubclass(w.category, PhysicalityWarning)]


@pytest.mark.parametrize(
    "body, message",
    [
        ("m = 'heavy'\n", "needs a numeric 'value'"),
        ("m = { value = 'heavy' }\n", "must be a number"),
        ("m = { valu = 1 }\n", "needs a numeric 'value'"),
        ("m = { value = 1, colour = 'red' }\n", "unknown key"),
        ("m = [1\n", "invalid TOML"),
    ],
)
def test_malformed_sets_name_the_problem(tmp_path, body, message):
    with pytest.raises(ModelgenError, match=message):
        load_parameter_set(write_set(tmp_path, body))


def test_unknown_set():
    with pytest.raises(ModelgenError, match="unknown parameter set 'nope'"):
        load_parameter_set("nope")


def test_values_follow_the_model_parameter_order():
    model = get_model("auv_lateral_2dof")
    with pytest.warns(PhysicalityWarning):
        values = parameters_for(model)
    assert list(values) == [s.name for s in model.parameters]


def test_a_set_missing_a_parameter_names_it():
    with pytest.warns(PhysicalityWarning), pytest.raises(ModelgenError, match="no value for xg"):
        parameters_for(get_model("fossen_6dof"), "thesis-5.7")


@pytest.mark.parametrize(
    "body, message",
    [
        ("m = nan\n", "must be finite"),
        ("m = inf\n", "must be finite"),
        ("m = { value = -inf }\n", "must be finite"),
        ("m = 1e999\n", "must be finite"),
        ('m = { value = 1, note = "two\\nlines" }\n', "printable"),
        ('m = { value = 1, unit = "' + "k" * 65 + '" }\n', "longer than 64"),
    ],
)
def test_a_set_holds_finite_numbers_and_printable_text(tmp_path, body, message):
    with pytest.raises(ModelgenError, match=message):
        load_parameter_set(write_set(tmp_path, body), allow_unphysical=True)


def test_a_set_naming_a_parameter_the_model_lacks_is_refused_with_a_suggestion(tmp_path):
    model = get_model("auv_lateral_2dof")
    with pytest.warns(PhysicalityWarning):
        values = dict(parameters_for(model))
    body = "".join(f"{k} = {v}\n" for k, v in values.items()) + "Y_vdott = 1.0\n"
    with pytest.raises(ModelgenError, match=r"'Y_vdott' \(did you mean 'Y_vdot'\?\)"):
        parameters_for(model, str(write_set(tmp_path, body)), allow_unphysical=True)


def test_a_set_whose_unit_disagrees_with_the_models_is_refused(tmp_path):
    model = get_model("auv_lateral_2dof")
    with pytest.warns(PhysicalityWarning):
        values = dict(parameters_for(model))
    body = "".join(f"{k} = {v}\n" for k, v in values.items() if k != "m")
    body += 'm = { value = 4280.0, unit = "g" }\n'
    with pytest.raises(ModelgenError, match=r"gives m in 'g', but model .* has it in 'kg'"):
        parameters_for(model, str(write_set(tmp_path, body)), allow_unphysical=True)


@pytest.mark.parametrize(
    "text, line, message",
    [
        ('name = "mine"\n[parameters]\nm = 1.0\nX_udot = "heavy"\n', 4,
         "parameters.X_udot: needs a numeric 'value'"),
        ('name = "mine"\n[parameters]\nm = 1.0\nX_udot = 2.0\n', 4,
         "parameter set 'mine' is unphysical: m - X_udot = 1 - 2 = -1 must be > 0"),
        ('name = "mine"\ncolour = "red"\n[parameters]\nm = 1.0\n', 2,
         "unknown top-level key 'colour'"),
        ('name = "mine"\ndocumented_unphysical = 1\n[parameters]\nm = 1.0\n', 2,
         "documented_unphysical must be a table"),
        ('name = "mine"\n[parameters]\nm = { value = 1.0, note = "a\\tb" }\n', 3, "printable"),
        ('name = 7\n[parameters]\nm = 1.0\n', 1, "name: must be a string"),
    ],
)  # fmt: skip
def test_a_rejection_names_the_file_and_the_line(tmp_path, text, line, message):
    """Until the parser fuzz test (tests/model/test_parser_fuzz.py), a set's rejections named
    the file but never the line, and an unphysical set not even the file."""
    path = tmp_path / "mine.toml"
    path.write_text(text)
    with pytest.raises(ModelgenError) as err:
        load_parameter_set(path)
    assert str(err.value).startswith(f"{path}:{line}: "), str(err.value)
    assert message in str(err.value)


def test_a_set_that_is_not_utf8_says_so_in_one_line(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_bytes(b'name = "mine"\n[parameters]\nm = 1.0 # \xff\n')
    with pytest.raises(ModelgenError, match=r"mine.toml: not UTF-8 text \(invalid start byte"):
        load_parameter_set(path)
