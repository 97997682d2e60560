"""`modelgen verify --model FILE.toml#MODEL`: a vehicle model's generated code against its
symbolic reference, as catalog models are checked."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from modelgen.cli import main
from modelgen.codegen.build import BuildOptions, run_build
from modelgen.model.vehicle import load_vehicle
from modelgen.verify.runner import VerifyOptions, run_verify
from tests.codegen.conftest import require_compiler

REMUS = Path(__file__).resolve().parents[2] / "examples" / "remus100.toml"
NAME = "remus100_horizontal"


def numeric_remus(tmp_path: Path, text: str | None = None) -> Path:
    """The REMUS file with its horizontal model's values baked in (small and quick to build)."""
    text = text or REMUS.read_text()
    header = f"[models.{NAME}]\n"
    path = tmp_path / "remus.toml"
    path.write_text(text.replace(header, header + 'parameters = "numeric"\n'))
    return path


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[Path, Path]:
    require_compiler("gcc")
    tmp = tmp_path_factory.mktemp("remus")
    vehicle = numeric_remus(tmp)
    out = tmp / "generated"
    run_build(BuildOptions(out_dir=out, models=(f"{vehicle}#{NAME}",), use_cache=False))
    return out, vehicle


def verify(gen: Path, *references) -> dict:
    options = VerifyOptions(generated_dir=gen, compilers=("gcc",), float_builds=False,
                            skip_scenarios=True, references=references)  # fmt: skip
    return run_verify(options)


def test_a_vehicle_model_passes_against_its_symbolic_reference(built):
    gen, vehicle = built
    report = verify(gen, load_vehicle(vehicle, NAME))
    checks = {c["id"]: c for c in report["checks"]}
    assert report["passed"], [c for c in checks.values() if not c["passed"]]
    for fn in ("rhs", "rhs_jac_x", "rhs_jac_u", "output"):
        for impl in ("c:gcc", "numpy"):
            assert checks[f"equivalence/generated/{NAME}.{fn}/{impl}/double"]["passed"]
    # rhs_jac_x at x = 0 sits on the kink of u|u|, where the reference's central differences
    # are first order: their step must be small enough (1e-12 erred by 2e-11 here).
    jac = [e for e in report["equivalence"] if e["function"] == "rhs_jac_x"]
    assert jac and max(e["worst_error"] for e in jac) <= 1e-12


def test_without_model_the_manifest_names_the_file_that_is_the_reference(built):
    """The build recorded the vehicle file (relative to the folder) and its hash."""
    gen, vehicle = built
    entry = json.loads((gen / "manifest.json").read_text())["models"][NAME]
    assert (gen / entry["source"]).resolve() == vehicle.resolve()
    assert entry["source_sha256"] == hashlib.sha256(vehicle.read_bytes()).hexdigest()
    report = verify(gen)
    checks = {c["id"]: c for c in report["checks"]}
    assert report["passed"], [c for c in checks.values() if not c["passed"]]
    assert checks[f"generated/{NAME}/source"]["passed"]
    assert checks[f"equivalence/generated/{NAME}.rhs/c:gcc/double"]["passed"]


def test_a_source_file_edited_since_the_build_fails_its_source_check(built, tmp_path):
    gen, vehicle = built
    copy = tmp_path / "generated"
    shutil.copytree(gen, copy)
    moved = tmp_path / vehicle.name
    moved.write_text(vehicle.read_text() + "# an edit\n")
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["models"][NAME]["source"] = os.path.relpath(moved, copy)
    (copy / "manifest.json").write_text(json.dumps(manifest))
    checks = {c["id"]: c for c in verify(copy)["checks"]}
    assert not checks[f"generated/{NAME}/source"]["passed"]
    assert "changed since the build" in checks[f"generated/{NAME}/source"]["detail"]


def test_without_its_file_the_vehicle_model_has_no_reference_and_fails(built, tmp_path):
    gen, _ = built
    copy = tmp_path / "generated"
    shutil.copytree(gen, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["models"][NAME]["source"] = "no/such/file.toml"
    (copy / "manifest.json").write_text(json.dumps(manifest))
    report = verify(copy)
    (check,) = [c for c in report["checks"] if c["id"] == f"generated/{NAME}/reference"]
    assert not report["passed"] and not check["passed"]
    assert "is not a file" in check["detail"] and "--model FILE.toml[#MODEL]" in check["detail"]


def test_verify_model_builds_a_missing_model_and_checks_it_alone(built, tmp_path):
    """`verify --model FILE#MODEL` with a folder that lacks it: built into a temporary folder,
    checked there, and nothing else (no other model, no controller, no scenario)."""
    _, vehicle = built
    empty = tmp_path / "empty"
    result = CliRunner().invoke(main, ["verify", "--model", f"{vehicle}#{NAME}", "--generated",
                                       str(empty), "--compiler", "gcc", "--no-float",
                                       "--json", str(tmp_path / "r.json")])  # fmt: skip
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["passed"] and report["built"] == [NAME] and report["scenarios"] == {}
    ids = [c["id"] for c in report["checks"]]
    assert all(
        NAME in i
        for i in ids
        if i.startswith(("generated/", "equivalence/")) and i != "generated/present"
    ), ids
    assert not any("controllers" in i for i in ids)
    assert f"equivalence/generated/{NAME}.rhs/numpy/double" in ids
    assert f"built {NAME} into a temporary folder" in result.output
    assert not empty.exists()


def test_verify_model_of_a_generated_model_checks_that_one_only(built, tmp_path):
    """A folder with two models: naming one checks that one, in place (nothing is built)."""
    gen, vehicle = built
    both = tmp_path / "generated"
    shutil.copytree(gen, both)
    run_build(BuildOptions(out_dir=both, models=("auv_lateral_2dof",)))
    options = VerifyOptions(generated_dir=both, compilers=("gcc",), float_builds=False,
                            skip_scenarios=True, references=(load_vehicle(vehicle, NAME),),
                            model_specs=(f"{vehicle}#{NAME}",), named_only=True)  # fmt: skip
    report = run_verify(options)
    ids = [c["id"] for c in report["checks"]]
    assert report["passed"] and report["built"] == []
    assert any(NAME in i for i in ids) and not any("auv_lateral_2dof" in i for i in ids)


def test_a_reference_with_another_lift_coefficient_refutes_the_code(built, tmp_path):
    gen, vehicle = built
    other = numeric_remus(tmp_path, REMUS.read_text().replace("value = 10.57", "value = 1.0", 1))
    report = verify(gen, load_vehicle(other, NAME))
    checks = {c["id"]: c["passed"] for c in report["checks"]}
    assert not report["passed"]
    assert checks[f"generated/{NAME}/up_to_date"] is False
    assert checks[f"equivalence/generated/{NAME}.rhs/c:gcc/double"] is False


def test_a_named_model_that_was_not_generated_is_a_failure(built):
    gen, _ = built
    report = verify(gen, load_vehicle(REMUS, "remus100_vertical"))
    (check,) = [c for c in report["checks"] if c["id"] == "generated/remus100_vertical/present"]
    assert not check["passed"] and "not among the generated models" in check["detail"]
