"""Model sources by registry: each reference goes to the source that accepts it, a loaded
model comes with its file's values, and a source name is taken once."""

from __future__ import annotations

from pathlib import Path

import pytest

from modelgen.errors import ModelgenError
from modelgen.model import sources
from modelgen.model.catalog import load_model
from modelgen.model.params import load_parameter_set

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = str(ROOT / "examples" / "thesis_auv.toml")
SPEC = str(ROOT / "examples" / "planar_vehicle.toml")


@pytest.mark.parametrize("reference, source", [
    ("auv_body_3dof", "catalog"),
    (VEHICLE, "vehicle"),
    (f"{VEHICLE}#thesis_lateral_2dof", "vehicle"),
    (SPEC, "spec"),
])  # fmt: skip
def test_a_reference_goes_to_the_source_that_accepts_it(reference, source):
    assert sources.source_for(reference).name == source


def test_a_vehicle_model_comes_with_its_files_values():
    ref = f"{VEHICLE}#thesis_lateral_2dof"
    loaded = sources.load(ref)
    assert loaded.model == load_model(ref)
    assert loaded.parameter_set.values == load_parameter_set(ref).values
    assert set(loaded.parameter_set.values) >= {s.name for s in loaded.model.parameters}


def test_a_spec_model_comes_with_its_declared_values():
    loaded = sources.load(SPEC)
    assert loaded.parameter_set.values == load_parameter_set(SPEC).values
    assert loaded.parameter_set.name == loaded.model.name


def test_a_catalog_model_names_its_default_set_instead():
    loaded = sources.load("auv_earth_4dof")
    assert loaded.parameter_set is None and loaded.model.default_parameter_set == "thesis-5.7"


def test_a_source_name_already_taken_is_refused_naming_both():
    def load(reference, choice, allow):  # defined here: another module than the spec's
        raise AssertionError("never called")

    taken = sources.ModelSource("spec", accepts=lambda ref: False, load=load)
    with pytest.raises(ModelgenError) as err:
        sources.register_source(taken)
    assert str(err.value) == (
        f"model source 'spec' is registered twice (modelgen.model.spec and {__name__})"
    )
    assert sources.model_sources()["spec"].load.__module__ == "modelgen.model.spec"
