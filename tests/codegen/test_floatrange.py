"""Numbers outside the float range are a build error naming the number, its file and its line:
parameter values near 3.4e38 build, beyond it they are refused, in a float build only."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from modelgen.codegen.backends.c import CConfig
from modelgen.codegen.build import BuildOptions, run_build
from modelgen.codegen.floatrange import FLT_MAX, outside_float
from modelgen.codegen.render import render_model
from modelgen.errors import ModelgenError
from modelgen.model.catalog import load_model
from modelgen.model.spec import load_spec

REPO = Path(__file__).resolve().parents[2]
THESIS = (REPO / "examples" / "thesis_auv.toml").read_text()
#: D_l[0][0] = -X_u of the thesis AUV (0.05), on the first row of its D_l matrix
X_U_ROW = "    [0.05, 0.0,  0.0,  0.0,  0.0,  0.0],\n    [0.0,  0.05"
FLOAT = CConfig(precision="float")


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MODELGEN_CACHE_DIR", str(tmp_path / "modelgen-cache"))


def vehicle(tmp_path: Path, x_u_damping: str) -> Path:
    assert X_U_ROW in THESIS
    path = tmp_path / "vehicle.toml"
    path.write_text(THESIS.replace(X_U_ROW, X_U_ROW.replace("0.05", x_u_damping, 1), 1))
    return path


def spec(tmp_path: Path, parameters: str, equation: str) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(
        textwrap.dedent(f"""\
        name = "ranged"
        states = ["x"]

        [parameters]
        {parameters}

        [equations]
        x = "{equation}"
        """)
    )
    return path


def line_of(path: Path, text: str) -> int:
    return next(k for k, line in enumerate(path.read_text().splitlines(), 1) if text in line)


def test_the_edges_of_the_float_range():
    assert not outside_float(FLT_MAX) and not outside_float(-3.4e38)
    assert outside_float(3.5e38) and outside_float(-1e39)
    assert outside_float(1e-46) and not outside_float(1e-45) and not outside_float(0.0)
    assert not outside_float(1e-46, underflow=False)


def test_a_vehicle_value_near_the_float_range_builds(tmp_path):
    path = vehicle(tmp_path, "3.0e38")
    result = run_build(BuildOptions(out_dir=tmp_path / "gen", precision="float",
                                    models=(f"{path}#thesis_lateral_2dof",)))  # fmt: skip
    report = result.accuracy["thesis_lateral_2dof"]
    assert report["measured"] and report["worst"]["bits_lost"] < 12
    assert "-3e+38f" in (tmp_path / "gen" / "thesis_lateral_2dof" / "main.c").read_text()


def test_a_vehicle_value_beyond_the_float_range_is_one_line_naming_file_line_and_key(tmp_path):
    path = vehicle(tmp_path, "1.0e39")
    model = load_model(f"{path}#thesis_lateral_2dof")
    render_model(model)  # a double build holds it
    with pytest.raises(ModelgenError) as err:
        render_model(model, FLOAT)
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(f"{path}:{line_of(path, 'D_l = ')}: damping.D_l: X_u = -1e+39 is "
                           "outside the float range (|x| <= 3.40282e+38)")  # fmt: skip
    # avr-gcc's double is a float: its double build is refused alike
    with pytest.raises(ModelgenError, match="X_u = -1e\\+39 is outside the float range"):
        render_model(model, CConfig(target="atmega2560", precision="double"))


def test_a_prepared_value_beyond_the_float_range_names_its_parameters(tmp_path):
    path = spec(tmp_path, "a = 2.0e38\nb = 4.0", "a*b*x")
    with pytest.raises(ModelgenError) as err:
        render_model(load_spec(path), FLOAT)
    text = str(err.value)
    assert text.startswith("model 'ranged': the prepared value k[0] = a*b is 8e+38 at the "
                           "parameter values, outside the float range")  # fmt: skip
    assert text.endswith(f"from a = 2e+38 ({path}:{line_of(path, 'a = ')}: parameters.a), "
                         f"b = 4 ({path}:{line_of(path, 'b = ')}: parameters.b)")  # fmt: skip
    render_model(load_spec(spec(tmp_path, "a = 2.0e37\nb = 4.0", "a*b*x")), FLOAT)  # 8e37: fine


def test_an_intermediate_of_prepare_beyond_the_range_is_refused_unless_prepare_is_double(
    tmp_path,
):
    # a^2 / (a + b) is about 1e30, but the float prepare squares 1e30 first
    path = spec(tmp_path, "a = 1.0e30\nb = 1.0", "a**2/(a + b)*x")
    with pytest.raises(ModelgenError, match=r"ranged_prepare computes a\*\*2 = 1e\+60 at the "
                       r"parameter values.*from a = 1e\+30 \("):  # fmt: skip
        render_model(load_spec(path), FLOAT)
    render_model(load_spec(path), CConfig(precision="float", combine_coefficients=True))


def test_a_constant_beyond_the_float_range_names_its_equation(tmp_path):
    path = spec(tmp_path, "a = 1.0", "1e39*a*x")
    model = load_spec(path)
    render_model(model)
    with pytest.raises(ModelgenError) as err:
        render_model(model, FLOAT)
    assert str(err.value).startswith(f"{path}:{line_of(path, 'x = ')}: [equations] x: the "
                                     "constant 1e+39 is outside the float range")  # fmt: skip


def test_a_baked_value_beyond_the_float_range_names_its_set_file(tmp_path):
    path = spec(tmp_path, "a = 1.0e39", "a*x")
    with pytest.raises(ModelgenError) as err:
        run_build(BuildOptions(out_dir=tmp_path / "gen", precision="float", models=(str(path),),
                               bake_params=str(path)))  # fmt: skip
    assert str(err.value).startswith(f"{path}:{line_of(path, 'a = ')}: parameters.a: a = 1e+39")
