"""The manifest records where a file model came from, and ``build --check`` still passes."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

from modelgen.codegen.build import BuildOptions, check_build, run_build
from modelgen.codegen.manifest import source_entry, source_path

PLANAR = Path(__file__).resolve().parents[2] / "examples" / "planar_vehicle.toml"


def test_a_file_model_records_its_file_relative_to_the_folder_and_its_hash(tmp_path):
    vehicle = tmp_path / "files" / "planar.toml"
    vehicle.parent.mkdir()
    shutil.copy(PLANAR, vehicle)
    out = tmp_path / "gen"
    options = BuildOptions(out_dir=out, models=(str(vehicle), "auv_lateral_2dof"))
    run_build(options)
    models = json.loads((out / "manifest.json").read_text())["models"]
    (name,) = set(models) - {"auv_lateral_2dof"}
    assert models[name]["source"] == "../files/planar.toml"
    assert models[name]["source_sha256"] == hashlib.sha256(vehicle.read_bytes()).hexdigest()
    assert source_path(out, models[name]) == vehicle
    assert "source" not in models["auv_lateral_2dof"]  # the catalog is its own reference
    assert check_build(options) == []


def test_a_catalog_name_has_no_source_entry(tmp_path):
    assert source_entry("fossen_6dof", tmp_path) == {}
    assert source_path(tmp_path, {}) is None
