"""Each model's numpy module carries its parameter names (PARAMETERS) and default values
(DEFAULT_P: () without parameters, None without a complete default set)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from modelgen.codegen.backends.numpy import load_numpy_module
from modelgen.codegen.render import bake_parameters, render_model
from modelgen.model.catalog import get_model, load_model
from modelgen.model.params import PhysicalityWarning, load_parameter_set
from modelgen.model.vehicle import read_vehicle

GENERATED = Path(__file__).resolve().parents[2] / "generated"


def _module_of(files: dict[str, str], name: str, tmp_path: Path):
    path = tmp_path / f"{name}.py"
    path.write_text(files[f"{name}/{name}.py"])
    return load_numpy_module(path)


@pytest.mark.parametrize(
    ("name", "default"),
    [("auv_body_3dof", "none needed"), ("auv_lateral_2dof", "thesis-5.7"),
     ("auv_earth_4dof_full", "thesis-5.7"), ("fossen_6dof", None)],
)  # fmt: skip
def test_generated_module_has_the_names_and_the_default_set(name, default):
    model = get_model(name)
    mod = load_numpy_module(GENERATED / name / f"{name}.py")
    assert mod.PARAMETERS == tuple(s.name for s in model.parameters)
    assert {"PARAMETERS", "DEFAULT_P"} <= set(mod.__all__)
    if default is None:  # fossen_6dof: parameters, no default set
        assert model.parameters and model.default_parameter_set is None
        assert mod.DEFAULT_P is None
    elif not model.parameters:
        assert mod.DEFAULT_P == ()
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PhysicalityWarning)  # the printed set's errata
            want = load_parameter_set(default).vector_for(model)
        assert mod.DEFAULT_P == tuple(float(v) for v in want)  # exact: round-trip decimals
        x = np.zeros(model.n_states)
        u, d = np.zeros(model.n_inputs), np.zeros(model.n_disturbances)
        assert np.all(np.isfinite(mod.rhs(x, u, d, mod.DEFAULT_P)))


@pytest.mark.filterwarnings("ignore:.*out of trim at rest")  # remus100 is buoyant, as built
def test_vehicle_file_module_carries_the_files_values(tmp_path):
    spec = "examples/remus100.toml#remus100_horizontal"
    root = Path(__file__).resolve().parents[2]
    model = load_model(str(root / spec))
    mod = _module_of(render_model(model).files, model.name, tmp_path)
    values = read_vehicle(root / "examples/remus100.toml").parameter_set("remus100_horizontal")
    assert mod.PARAMETERS == tuple(s.name for s in model.parameters)
    assert mod.DEFAULT_P == tuple(float(values.values[n]) for n in mod.PARAMETERS)


def test_baked_module_has_no_parameters(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicalityWarning)
        baked = bake_parameters(get_model("auv_lateral_2dof"), "thesis-5.7", True)
    mod = _module_of(render_model(baked).files, baked.name, tmp_path)
    assert mod.PARAMETERS == () and mod.DEFAULT_P == ()
